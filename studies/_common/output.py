"""What a study writes: JSON-ready values, atomic files, ``summary.json`` and ``run.json``, tables."""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd


def json_ready(value: Any) -> Any:
    """Nested dicts and lists of plain JSON types (NaN -> None, paths -> str)."""
    if isinstance(value, dict):
        return {str(k): json_ready(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_ready(v) for v in value]
    if isinstance(value, np.ndarray):
        return json_ready(value.tolist())
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, Path):
        return str(value)
    return value


def records(table: pd.DataFrame, digits: int = 6) -> list[dict[str, Any]]:
    """A table as JSON-ready records, floats rounded."""
    out = []
    for row in table.to_dict(orient="records"):
        out.append(
            {k: (round(v, digits) if isinstance(v, float) and math.isfinite(v) else v) for k, v in row.items()}
        )
    return json_ready(out)


def fmt(value: Any, digits: int = 3) -> str:
    """A number for a report: ``digits`` decimals, ``n/a`` for None and non-finite values."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "n/a"
    return f"{value:.{digits}f}" if isinstance(value, float) else str(value)


def digest(spec: Any) -> str:
    """A short, stable hash of a JSON-ready ``spec`` (cache file names)."""
    return hashlib.sha1(json.dumps(spec, sort_keys=True).encode()).hexdigest()[:10]


def file_digest(path: str | Path) -> str:
    """The SHA-1 of a file's bytes: a cache key that changes when the file does."""
    return hashlib.sha1(Path(path).read_bytes()).hexdigest()


def write_json_atomically(path: Path, record: Any, indent: int | None = None) -> None:
    """Write ``record`` as JSON to ``path`` through a temporary file, so a killed run leaves no half file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_name(path.name + ".part")
    partial.write_text(json.dumps(record, indent=indent, ensure_ascii=False) + ("\n" if indent else ""))
    partial.replace(path)


#: keys of a summary that describe one run rather than its results: wall and CPU times (any key
#: containing "seconds" or starting with "timings"), where the files went, whether a cell came
#: from the cache, how many workers ran it and whether it printed progress
RUN_KEYS = ("seconds", "timings", "cached", "out", "n_jobs", "verbose")


def _is_run_key(key: str) -> bool:
    key = key.lower()
    return key in ("out", "cached", "n_jobs", "verbose") or "seconds" in key or key.startswith("timings")


def split_run_facts(value: Any) -> tuple[Any, Any]:
    """``(results, run)``: ``value`` without, and with only, the keys of :data:`RUN_KEYS`.

    Nested dicts and lists are split alike (a list's run facts are keyed by position).
    """
    if isinstance(value, dict):
        results: dict[str, Any] = {}
        run: dict[str, Any] = {}
        for key, item in value.items():
            if _is_run_key(str(key)):
                run[key] = item
                continue
            results[key], facts = split_run_facts(item)
            if facts:
                run[key] = facts
        return results, run
    if isinstance(value, list):
        pairs = [split_run_facts(item) for item in value]
        return [p[0] for p in pairs], {str(i): p[1] for i, p in enumerate(pairs) if p[1]}
    return value, None


def write_summary(directory: Path, summary: dict[str, Any]) -> Path:
    """Write a study's ``summary.json`` (its results) and ``run.json`` (times, paths), atomically.

    ``summary.json`` holds only what the configuration and the seeds determine, so a resumed run
    writes the same file as an uninterrupted one; the run's times and its output directory go to
    ``run.json`` beside it. Returns the path of ``summary.json``.
    """
    directory = Path(directory)
    results, run = split_run_facts(json_ready(summary))
    write_json_atomically(directory / "summary.json", results, indent=2)
    write_json_atomically(directory / "run.json", run or {}, indent=2)
    return directory / "summary.json"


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


def summary_differences(old: Any, new: Any, path: str = "") -> list[str]:
    """Where two JSON values differ, exactly (floats bit for bit): ``"path: old -> new"`` lines.

    Dicts are compared key by key, lists item by item (and by length); a value of another type
    or another value is a difference.

    >>> summary_differences({"a": [1.0, 2.0], "b": 1}, {"a": [1.0, 2.5], "c": 1})
    ['a[1]: 2.0 -> 2.5', 'b: missing in new', 'c: missing in old']
    """
    if isinstance(old, dict) and isinstance(new, dict):
        out = []
        for key in sorted(set(old) | set(new), key=str):
            where = f"{path}/{key}" if path else str(key)
            if key not in new:
                out.append(f"{where}: missing in new")
            elif key not in old:
                out.append(f"{where}: missing in old")
            else:
                out += summary_differences(old[key], new[key], where)
        return out
    if isinstance(old, list) and isinstance(new, list):
        out = [f"{path}: {len(old)} items -> {len(new)}"] if len(old) != len(new) else []
        for i, (a, b) in enumerate(zip(old, new, strict=False)):
            out += summary_differences(a, b, f"{path}[{i}]")
        return out
    if type(old) is not type(new) or old != new:
        return [f"{path}: {old!r} -> {new!r}"]
    return []


def compare_results(old: Path, new: Path, skip: Sequence[str] = ()) -> tuple[list[str], int]:
    """The differences between the ``summary.json`` files of two results directories.

    Every ``<study>/summary.json`` under ``old`` (studies in ``skip`` left out) is compared
    with the same file under ``new`` (:func:`summary_differences`). Returns the difference
    lines, each starting with the study's path, and the number of summaries compared.
    """
    old, new = Path(old), Path(new)
    files = sorted(p.relative_to(old) for p in old.rglob("summary.json") if p.relative_to(old).parts[0] not in skip)
    out = []
    for rel in files:
        where = str(rel.parent)
        if not (new / rel).exists():
            out.append(f"{where}: missing in new")
            continue
        out += [f"{where}/{line}" for line in summary_differences(
            json.loads((old / rel).read_text()), json.loads((new / rel).read_text())
        )]
    return out, len(files)
