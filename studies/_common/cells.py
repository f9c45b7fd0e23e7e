"""Finished work on disk and sweeps of cells: a settings-keyed cache, cached cells, the cell runner."""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import joblib

from studies._common.output import json_ready, write_json_atomically
from studies._common.progress import log, reporter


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


def cached_cell(
    path: Path,
    key: Any,
    compute: Callable[[], dict[str, Any]],
    field: str = "key",
    files: Sequence[Path] = (),
) -> dict[str, Any]:
    """The cell cached at ``path`` for ``key`` (:func:`read_cell`), or ``compute()``, timed and cached.

    ``compute()`` returns the cell's results, a JSON-ready dict, and writes the cell's other
    files, ``files`` (a cell counts as cached only when they exist too). The cell written to
    ``path`` is ``{field: key, **results, "seconds": ..., "cpu_seconds": ...}`` (wall and CPU
    time of ``compute``); the one returned adds ``"cached"``, as :func:`run_cells` expects.
    """
    stored = read_cell(path, key, field) if all(Path(f).is_file() for f in files) else None
    if stored is not None:
        return {**stored, "cached": True}
    started, cpu = time.perf_counter(), time.process_time()
    cell = {field: key, **compute()}
    cell.update(seconds=time.perf_counter() - started, cpu_seconds=time.process_time() - cpu)
    write_json_atomically(Path(path), cell)
    return {**cell, "cached": False}


class _OneThread:
    """``function(*args)`` with one BLAS/OpenMP thread: the same bits in any process layout."""

    def __init__(self, function: Callable[..., Any]) -> None:
        self.function = function

    def __call__(self, *args: Any) -> Any:
        from threadpoolctl import threadpool_limits

        with threadpool_limits(1):
            return self.function(*args)


class _Numbered:
    """``(index, function(*args))``: lets unordered results be put back in order."""

    def __init__(self, function: Callable[..., Any]) -> None:
        self.function = function

    def __call__(self, index: int, args: tuple[Any, ...]) -> tuple[int, Any]:
        return index, self.function(*args)



def episodes_cell(
    path: Path,
    key: Any,
    policy: Any,
    n_sheep: int,
    n_episodes: int,
    seed: int,
    task: Any,
    say: Callable[[str], None],
    label: str,
    every: float = 10.0,
) -> dict[str, Any]:
    """The success and steps of a batch of episodes under ``policy``, cached (:func:`cached_cell`).

    The episodes are :func:`dogsim.runner.run`'s, of ``n_sheep`` sheep under the task ``task``
    (a :class:`dogsim.env.HerdingConfig`); while they run, ``say`` gets a line at most every
    ``every`` seconds: ``"<label>: step t/max_steps, k episodes running"``. The cell holds
    ``success`` and ``steps`` (one per episode) beside ``key`` and its times.
    """
    from dogsim.runner import run

    def compute() -> dict[str, Any]:
        last = [time.perf_counter()]

        def progress(step: int, running: int) -> None:
            now = time.perf_counter()
            if now - last[0] > every:
                last[0] = now
                say(f"{label}: step {step}/{task.max_steps}, {running} episodes running")

        result = run(policy, n_sheep, n_episodes, seed, config=task, progress=progress)
        return {"success": [bool(s) for s in result.success], "steps": [int(s) for s in result.steps]}

    return cached_cell(path, key, compute)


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
