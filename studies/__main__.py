"""``python -m studies``: run the registered studies.

::

    python -m studies reproduce [--out results] [--quick] [--only NAME ...]
    python -m studies list

Every study is an entry of :data:`STUDIES`: a name and ``"module:function"``, where
``function(out: Path, quick: bool)`` runs the study into ``out / <name>`` and returns a result
with ``out`` (its directory), ``summary`` (a JSON-ready dict) and ``seconds``; a study that
writes ``report.md`` into its directory gets it linked from the combined ``<out>/report.md``. A
later study registers itself by adding its entry (modules are imported only when run).
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

#: study name -> "module:function" (see the module docstring)
STUDIES: dict[str, str] = {
    "heuristic": "studies.heuristic:reproduce",
    "harem": "studies.harem:reproduce",
    "model_selection": "studies.model_selection:reproduce",
    "ablation": "studies.ablation:reproduce",
    "time_varying": "studies.time_varying:reproduce",
    "fish": "studies.fish:reproduce",
    "nonlinear": "studies.nonlinear:reproduce",
    "bc_learning_curve": "studies.bc_learning_curve:reproduce",
    "bc_generalisation": "studies.bc_generalisation:reproduce",
}


def _resolve(entry: str) -> Any:
    module, _, function = entry.partition(":")
    return getattr(importlib.import_module(module), function)


def reproduce(out: str | Path = "results", quick: bool = False, only: Sequence[str] | None = None) -> dict[str, Any]:
    """Run the studies (all, or those named in ``only``) into ``out``; write ``out/report.md``.

    Returns
    -------
    dict
        Study name -> its result.
    """
    names = list(STUDIES) if not only else list(only)
    unknown = [name for name in names if name not in STUDIES]
    if unknown:
        raise ValueError(f"unknown studies {unknown}; registered: {sorted(STUDIES)}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    results: dict[str, Any] = {}
    timings: dict[str, float] = {}
    started = time.perf_counter()
    for name in names:
        print(f"== study {name} ==", file=sys.stderr, flush=True)
        begun = time.perf_counter()
        results[name] = _resolve(STUDIES[name])(out, quick)
        timings[name] = time.perf_counter() - begun
    lines = ["# Reproduction of the thesis's studies", ""]
    if quick:
        lines += ["Quick mode: fewer episodes/instances than the thesis; numbers are indicative.", ""]
    lines += ["| study | directory | seconds |", "|---|---|---:|"]
    for name, result in results.items():
        directory = Path(result.out)
        try:
            shown = directory.relative_to(out)
        except ValueError:
            shown = directory
        report = directory / "report.md"
        link = f"[{shown}]({shown}/report.md)" if report.is_file() else str(shown)
        lines.append(f"| {name} | {link} | {timings[name]:.1f} |")
    lines.append("")
    (out / "report.md").write_text("\n".join(lines))
    index = {
        name: {"out": str(result.out), "seconds": timings[name], "summary": result.summary}
        for name, result in results.items()
    }
    (out / "studies.json").write_text(json.dumps(index, indent=2, default=str))
    print(f"all studies done in {time.perf_counter() - started:.1f} s; see {out / 'report.md'}", file=sys.stderr)
    return results


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m studies", description="Reproduce the thesis's studies.")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    run = commands.add_parser("reproduce", help="run the studies and write a report")
    run.add_argument("--out", default="results", metavar="DIR", help="output directory (default results)")
    run.add_argument("--quick", action="store_true", help="small, fast versions of the studies")
    run.add_argument("--only", nargs="+", metavar="NAME", help="run only these studies")
    commands.add_parser("list", help="list the registered studies")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.command == "list":
        for name, entry in STUDIES.items():
            print(f"{name}\t{entry}")
        return 0
    try:
        reproduce(args.out, args.quick, args.only)
    except ValueError as error:
        print(f"python -m studies: error: {error}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
