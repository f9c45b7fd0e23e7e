"""Small pieces that several studies share: progress, caches, JSON-ready values, tables."""

from __future__ import annotations

import hashlib
import json
import math
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import joblib
import numpy as np
import pandas as pd


class Progress:
    """Print every step of a study with its duration, and keep the timings.

    ``stream`` is ``"stdout"`` or ``"stderr"``, looked up when printing (so captured output
    works). A step that raises is reported as failed, and the error goes on.
    """

    def __init__(self, name: str, verbose: bool = True, stream: str = "stdout") -> None:
        if stream not in ("stdout", "stderr"):
            raise ValueError(f"stream must be 'stdout' or 'stderr', got {stream!r}")
        self.name = name
        self.verbose = verbose
        self.stream = stream
        self.timings: dict[str, float] = {}

    def _print(self, text: str, end: str = "\n") -> None:
        print(text, end=end, file=getattr(sys, self.stream), flush=True)

    def say(self, message: str) -> None:
        if self.verbose:
            self._print(f"[{self.name}] {message}")

    @contextmanager
    def step(self, name: str) -> Iterator[None]:
        if self.verbose:
            self._print(f"[{self.name}] {name} ...", end="")
        start = time.perf_counter()
        try:
            yield
        except BaseException:
            if self.verbose:
                self._print(" failed")
            raise
        seconds = time.perf_counter() - start
        self.timings[name] = round(seconds, 3)
        if self.verbose:
            self._print(f" {seconds:.2f} s")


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


class Cache:
    """Finished steps on disk, keyed by the settings that produce them.

    ``Cache(directory, settings).get(name, compute)`` returns the stored value of ``name`` when
    it was computed with the same settings, and otherwise computes, stores and returns it.
    ``directory=None`` caches nothing.
    """

    def __init__(self, directory: Path | None, settings: dict[str, Any]) -> None:
        self.directory = directory
        self.key = hashlib.sha1(json.dumps(json_ready(settings), sort_keys=True).encode()).hexdigest()[:12]

    def path(self, name: str) -> Path | None:
        return None if self.directory is None else self.directory / f"{name}-{self.key}.joblib"

    def get(self, name: str, compute: Callable[[], Any]) -> Any:
        path = self.path(name)
        if path is not None and path.exists():
            return joblib.load(path)
        value = compute()
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            partial = path.with_suffix(".partial")
            joblib.dump(value, partial)
            partial.replace(path)
        return value


def log(study: str, verbose: bool, message: str) -> None:
    """Print ``[study] message`` on stderr (progress of a long run) when ``verbose``."""
    if verbose:
        print(f"[{study}] {message}", file=sys.stderr, flush=True)


def run_cells(
    study: str,
    function: Callable[..., dict[str, Any]],
    argument_lists: list[tuple[Any, ...]],
    n_jobs: int,
    verbose: bool,
    stage: str,
    describe: Callable[[dict[str, Any]], str],
) -> list[dict[str, Any]]:
    """``function(*arguments)`` for every entry of ``argument_lists`` on ``n_jobs`` joblib workers.

    Results come back as they finish (a line of progress each, from ``describe(result)``, with
    ``"cached"`` or the cell's ``"seconds"``); ``function`` must live in an importable module and
    return a dict with ``cached`` and ``seconds``.
    """
    from joblib import Parallel, delayed

    if not argument_lists:
        return []
    log(study, verbose, f"{stage}: {len(argument_lists)} cells on {n_jobs} worker(s)")
    results: list[dict[str, Any]] = []
    for record in Parallel(n_jobs=n_jobs, return_as="generator_unordered")(
        delayed(function)(*args) for args in argument_lists
    ):
        results.append(record)
        how = "cached" if record["cached"] else f"{record['seconds']:.0f} s"
        log(study, verbose, f"  [{len(results)}/{len(argument_lists)}] {describe(record)} ({how})")
    return results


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
