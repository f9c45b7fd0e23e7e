"""Refresh the figures of the study pages (docs/studies/*.md) from a run of the studies.

::

    python docs/_tools/study_figures.py [RESULTS]     # default results/full (make full)

Every image a study page shows as ``figures/<study>/<name>.png`` is copied from
``RESULTS/<study>/<name>.png``, at most 1000 px wide and reduced to 256 colours (the pages stay
light; the full-size figures are in the run's own directory). Exits 1 naming the figures the run
does not have.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

from PIL import Image

DOCS = Path(__file__).resolve().parents[1] / "studies"
FIGURE = re.compile(r"!\[[^\]]*\]\(figures/([^/)]+)/([^)]+\.png)\)")
MAX_WIDTH = 1000


def shrink(source: Path, target: Path) -> None:
    image = Image.open(source).convert("RGB")
    if image.width > MAX_WIDTH:
        image = image.resize((MAX_WIDTH, round(image.height * MAX_WIDTH / image.width)), Image.LANCZOS)
    target.parent.mkdir(parents=True, exist_ok=True)
    image.quantize(colors=256, method=Image.Quantize.MEDIANCUT).save(target, optimize=True)


def main(argv: list[str]) -> int:
    results = Path(argv[0] if argv else "results/full")
    missing = []
    copied = 0
    for page in sorted(DOCS.glob("*.md")):
        for study, name in FIGURE.findall(page.read_text(encoding="utf-8")):
            source = results / study / name
            if not source.is_file():
                missing.append(str(source))
                continue
            shrink(source, DOCS / "figures" / study / name)
            copied += 1
    print(f"{copied} figures refreshed from {results}")
    if missing:
        print("missing: " + ", ".join(missing), file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
