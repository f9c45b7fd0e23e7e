"""Small pieces that several studies share: progress, caches, JSON-ready values, tables.

Progress goes through one *reporter*: by default every message is a line on stderr (or the
stream a :class:`Progress` names); ``python -m studies reproduce`` installs progress bars with
:func:`reporting`, and the same messages then scroll above the bars.
"""

from __future__ import annotations

import hashlib
import json
import math
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from contextvars import ContextVar
from pathlib import Path
from typing import Any

import joblib
import numpy as np
import pandas as pd


class Reporter:
    """Where a study's progress goes; this base class prints each message as a line on stderr.

    ``stage(name, total)`` announces a sweep of ``total`` cells (``None``: a sequence of steps of
    unknown length) and ``advance()`` counts one finished cell or step.
    """

    def message(self, text: str) -> None:
        print(text, file=sys.stderr, flush=True)

    def stage(self, name: str, total: int | None) -> None:
        """A new stage of the running study."""

    def advance(self, n: int = 1) -> None:
        """``n`` more cells or steps of the current stage are done."""


_REPORTER: ContextVar[Reporter | None] = ContextVar("studies_reporter", default=None)


@contextmanager
def reporting(reporter: Reporter) -> Iterator[Reporter]:
    """Send the progress of every study run inside the block to ``reporter``."""
    token = _REPORTER.set(reporter)
    try:
        yield reporter
    finally:
        _REPORTER.reset(token)


def reporter() -> Reporter | None:
    """The reporter installed by :func:`reporting`, or ``None``."""
    return _REPORTER.get()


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
            sink = reporter()
            if sink is None:
                self._print(f"[{self.name}] {message}")
            else:
                sink.message(f"[{self.name}] {message}")

    @contextmanager
    def step(self, name: str) -> Iterator[None]:
        sink = reporter() if self.verbose else None
        if sink is not None:
            sink.stage(name, None)
        elif self.verbose:
            self._print(f"[{self.name}] {name} ...", end="")
        start = time.perf_counter()
        try:
            yield
        except BaseException:
            if sink is not None:
                sink.message(f"[{self.name}] {name} ... failed")
            elif self.verbose:
                self._print(" failed")
            raise
        seconds = time.perf_counter() - start
        self.timings[name] = round(seconds, 3)
        if sink is not None:
            sink.message(f"[{self.name}] {name} ... {seconds:.2f} s")
            sink.advance()
        elif self.verbose:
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
    """Report ``[study] message`` (a line on stderr without a reporter) when ``verbose``."""
    if verbose:
        (reporter() or Reporter()).message(f"[{study}] {message}")


class _OneThread:
    """``function(*args)`` with one BLAS/OpenMP thread: the same bits in any process layout."""

    def __init__(self, function: Callable[..., Any]) -> None:
        self.function = function

    def __call__(self, *args: Any) -> Any:
        from threadpoolctl import threadpool_limits

        with threadpool_limits(1):
            return self.function(*args)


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

    The workers are those of the active joblib backend (``joblib.parallel_config``: loky
    processes by default, a dask cluster under ``python -m studies reproduce --backend dask``).
    Every cell runs with one BLAS thread, so its numbers do not depend on the worker count.
    Results come back as they finish (a line of progress each, from ``describe(result)``, with
    ``"cached"`` or the cell's ``"seconds"``) and are returned in the order of
    ``argument_lists``; ``function`` must live in an importable module and return a dict with
    ``cached`` and ``seconds``.
    """
    from joblib import Parallel, delayed

    if not argument_lists:
        return []
    sink = reporter() if verbose else None
    if sink is not None:
        sink.stage(stage, len(argument_lists))
    log(study, verbose, f"{stage}: {len(argument_lists)} cells on {n_jobs} worker(s)")
    done: dict[int, dict[str, Any]] = {}
    cell = _Numbered(_OneThread(function))
    for index, record in Parallel(n_jobs=n_jobs, return_as="generator_unordered")(
        delayed(cell)(index, args) for index, args in enumerate(argument_lists)
    ):
        done[index] = record
        how = "cached" if record["cached"] else f"{record['seconds']:.0f} s"
        log(study, verbose, f"  [{len(done)}/{len(argument_lists)}] {describe(record)} ({how})")
        if sink is not None:
            sink.advance()
    return [done[index] for index in range(len(argument_lists))]


class _Numbered:
    """``(index, function(*args))``: lets unordered results be put back in order."""

    def __init__(self, function: Callable[..., Any]) -> None:
        self.function = function

    def __call__(self, index: int, args: tuple[Any, ...]) -> tuple[int, Any]:
        return index, self.function(*args)


def digest(spec: Any) -> str:
    """A short, stable hash of a JSON-ready ``spec`` (cache file names)."""
    return hashlib.sha1(json.dumps(spec, sort_keys=True).encode()).hexdigest()[:10]


def write_json_atomically(path: Path, record: Any, indent: int | None = None) -> None:
    """Write ``record`` as JSON to ``path`` through a temporary file, so a killed run leaves no half file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_name(path.name + ".part")
    partial.write_text(json.dumps(record, indent=indent, ensure_ascii=False) + ("\n" if indent else ""))
    partial.replace(path)


def read_cell(path: Path, key: Any, field: str = "key") -> dict[str, Any] | None:
    """The cell cached at ``path`` if it was computed for ``key`` (stored under ``field``), else None.

    A missing or unreadable file, or a cell of other settings, gives None: the cell is computed
    again (and the file replaced).
    """
    try:
        stored = json.loads(Path(path).read_text())
    except (FileNotFoundError, json.JSONDecodeError, UnicodeDecodeError):
        return None
    return stored if isinstance(stored, dict) and stored.get(field) == key else None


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
