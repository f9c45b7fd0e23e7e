"""Small pieces that several studies share: progress lines, cache files, Markdown tables."""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path
from typing import Any

import pandas as pd


def log(study: str, verbose: bool, message: str) -> None:
    """Print ``[study] message`` on stderr (progress of a long run) when ``verbose``."""
    if verbose:
        print(f"[{study}] {message}", file=sys.stderr, flush=True)


def digest(spec: Any) -> str:
    """A short, stable hash of a JSON-ready ``spec`` (cache file names)."""
    return hashlib.sha1(json.dumps(spec, sort_keys=True).encode()).hexdigest()[:10]


def write_json_atomically(path: Path, record: Any) -> None:
    """Write ``record`` as JSON to ``path`` through a temporary file, so a killed run leaves no half file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_suffix(".part")
    partial.write_text(json.dumps(record))
    partial.replace(path)


def markdown_table(frame: pd.DataFrame, index: bool = False, empty: str = "(not run)") -> str:
    """``frame`` as a Markdown table, floats to three decimals (``empty`` when it has no rows)."""
    if frame.empty:
        return empty
    columns = ([str(frame.index.name or "")] if index else []) + [str(c) for c in frame.columns]
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    for label, row in frame.iterrows():
        values = [f"{v:.3f}" if isinstance(v, float) else str(v) for v in row.to_numpy()]
        lines.append("| " + " | ".join(([str(label)] if index else []) + values) + " |")
    return "\n".join(lines)
