"""The whole reproduction: every study, one report.

::

    python -m studies reproduce [--quick | --full] [--out results] [--jobs N] [--at-once K]
                                [--backend loky|dask] [--scheduler ADDRESS] [--only NAME ...]
                                [--quiet]
    python -m studies list
    python -m studies compare OLD NEW [--skip NAME ...]

Every study is an entry of :data:`STUDIES`: its ``"module:function"``, where
``function(out, quick, n_jobs, verbose)`` runs the study into ``out / <name>`` and returns a result
with ``out`` (its directory), ``summary`` and ``seconds``, having written ``summary.json`` (what
the configuration and seeds determine), ``run.json`` (times, paths), ``report.md`` and its
figures there. Every study follows the contract of :mod:`studies._common`: the function is the
``reproduce`` its :class:`~studies._common.StudyDefinition` generates, and the report's headline
rows are its ``headline_rows``. Modules are imported only when their study runs.

:func:`reproduce` runs the studies and writes ``<out>/report.md``, a self-contained
``<out>/report.html`` (figures embedded) and ``<out>/studies.json`` (with every study's wall and
CPU seconds):

- ``--at-once K`` studies run at the same time, each in a process of its own (default 2 with
  the loky backend and 2 or more ``--jobs``: one study's serial parts run beside another's), the
  longest first (:func:`run_order`); a study registered ``alone`` (``performance``, which
  measures times) runs with none beside it. The log shows each study's messages in one block,
  in the order the studies started, and the report is in registry order, whatever ran beside
  what; the numbers are the same as one study at a time.

- ``--quick`` (``make run``) runs reduced sizes, in under 10 minutes on 2 cores; ``--full`` (the
  default) the thesis's sizes (125 evaluation runs, 5-150 sheep, ...), 40-75 minutes on 2 cores.
- Sweeps go through joblib: ``--backend loky`` runs ``--jobs`` local processes, ``--backend dask``
  a dask.distributed cluster (``--scheduler ADDRESS``, or a ``LocalCluster`` of ``--jobs``
  single-threaded workers). Every cell is seeded by its own settings and runs with one BLAS
  thread, and results are put back in order, so the numbers do not depend on the worker count
  or the backend.
- Finished cells are cached in each study's directory with atomic writes, keyed by their
  settings; a killed run, started again, resumes and writes the same ``summary.json`` files.
- ``compare`` checks that a change changed no number: it compares every ``summary.json`` of two
  results directories value by value, floats bit for bit, prints each difference and exits 1 when
  there is one (``--skip performance``: its timings always differ).
- A study that fails is reported (with its traceback) and the others still run; the exit status
  is then 1.
"""

from __future__ import annotations

import argparse
import base64
import html
import importlib
import io
import mimetypes
import os
import platform
import re
import sys
import time
import traceback
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager, nullcontext, redirect_stderr, redirect_stdout
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from forcefit.validation import positive_int
from studies._common import Reporter, compare_results, json_ready, reporting, write_json_atomically


@dataclass(frozen=True)
class Study:
    """A registered study: where its entry point is and what of the thesis it reproduces.

    ``alone``: the study runs with no other beside it (its results are timings). ``cost``: how
    long it runs relative to the others, roughly (CPU seconds of ``--quick``), for
    :func:`run_order` alone; it changes no number.
    """

    entry: str
    thesis: str
    alone: bool = False
    cost: float = 0.0


#: study name -> its entry and the part of the thesis it reproduces (report order); the costs are
#: CPU seconds of ``--quick`` measured on 2 cores (Dec 2026), for the order the studies start in
STUDIES: dict[str, Study] = {
    "heuristic": Study("studies.heuristic:reproduce", "the heuristic dog of §2.2 (baseline of §3.4)", cost=20),
    "sheep_recovery": Study("studies.sheep_recovery:reproduce", "the Strömbom sheep model, eq. 2.5, fitted", cost=40),
    "harem": Study("studies.harem:reproduce", "chapter 4: Figs. 4.4-4.11, Tables 4.1-4.2", cost=9),
    "model_selection": Study("studies.model_selection:reproduce", "beyond: libraries ranked on held-out data", cost=15),
    "ablation": Study("studies.ablation:reproduce", "§4.3.4 (Fig. 4.11) for every term", cost=17),
    "time_varying": Study("studies.time_varying:reproduce", "beyond: coefficients that change in time", cost=18),
    "nonlinear": Study("studies.nonlinear:reproduce", "beyond: zone radii fitted, trajectory matching", cost=22),
    "fish": Study("studies.fish:reproduce", "beyond: a new species (zebrafish)", cost=25),
    "herder": Study("studies.herder:reproduce", "§5.2: the herder's own rules fitted (dog, stallion)", cost=85),
    "kernels": Study("studies.kernels:reproduce", "beyond: interaction kernels without assumed zones", cost=37),
    "bc_learning_curve": Study("studies.bc_learning_curve:reproduce", "§3.3: Figs. 3.2-3.3", cost=150),
    "bc_generalisation": Study("studies.bc_generalisation:reproduce", "§3.4: Figs. 3.4-3.6", cost=130),
    "bc_curriculum": Study("studies.bc_curriculum:reproduce", "beyond: chapter 3's own setup, curriculum learning", cost=20),
    "large_flocks": Study("studies.large_flocks:reproduce", "§5.2: large flocks, several dogs, limited vision", cost=18),
    "performance": Study("studies.performance:reproduce", "the toolkit's speed against its targets", alone=True, cost=14),
}

BACKENDS = ("loky", "dask")


def _resolve(entry: str) -> Any:
    module, _, function = entry.partition(":")
    return getattr(importlib.import_module(module), function)


def default_jobs() -> int:
    """The cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not on Linux
        return os.cpu_count() or 1


# -- progress ------------------------------------------------------------------------------------
class InOrder:
    """Lines of several studies, written study by study in the order the studies started.

    The lines of the earliest-started unfinished study are written as they come; a study running
    beside it has its lines held until every study started before it has finished. The log then
    reads as if the studies had run one after the other, whatever ran beside what.

    Parameters
    ----------
    write : callable
        ``write(stream, text)`` writes one line on ``"stdout"`` or ``"stderr"``.
    """

    def __init__(self, write: Callable[[str, str], None]) -> None:
        self.write = write
        self.order: list[str] = []
        self.finished: set[str] = set()
        self.held: dict[str, list[tuple[str, str]]] = {}
        self.shown = 0

    def start(self, name: str) -> None:
        self.order.append(name)

    def line(self, name: str, text: str, stream: str = "stderr") -> None:
        if self.shown < len(self.order) and self.order[self.shown] == name:
            self.write(stream, text)
        else:
            self.held.setdefault(name, []).append((stream, text))

    def finish(self, name: str) -> None:
        self.finished.add(name)
        while self.shown < len(self.order) and self.order[self.shown] in self.finished:
            self.shown += 1
            if self.shown < len(self.order):
                for stream, text in self.held.pop(self.order[self.shown], []):
                    self.write(stream, text)

    def close(self) -> None:
        """Write what is still held (of studies that never finished), in order."""
        for name in self.order[self.shown:]:
            for stream, text in self.held.pop(name, []):
                self.write(stream, text)
        self.shown = len(self.order)


class BarReporter(Reporter):
    """An overall bar over the studies and one bar per running study's current stage (tqdm).

    Messages scroll above the bars, each study's in one block (:class:`InOrder`). Where stderr
    is not a terminal the bars are off and every message, and each finished study, is a line.
    The :class:`~studies._common.Reporter` methods (``message``, ``stage``, ``advance``) go to the
    study started last; ``say``, ``stage_of`` and ``advance_of`` name the study.
    """

    def __init__(self, names: Sequence[str]) -> None:
        from tqdm.auto import tqdm

        self._tqdm = tqdm
        self.overall = tqdm(total=len(names), desc="studies", unit="study", position=0, file=sys.stderr,
                            disable=None, dynamic_ncols=True)
        self.bars: dict[str, Any] = {}
        self.lines = InOrder(lambda stream, text: tqdm.write(text, file=getattr(sys, stream)))
        self.study = ""

    def start(self, name: str, index: int, total: int) -> None:
        self.study = name
        self.lines.start(name)
        self.overall.set_postfix_str(", ".join(self.bars.keys() | {name}))
        taken = {bar.pos for bar in self.bars.values()}
        position = min(p for p in range(1, len(taken) + 2) if p not in taken)
        self.bars[name] = self._tqdm(total=None, desc=name, unit="task", position=position, leave=False,
                                     file=sys.stderr, disable=None, dynamic_ncols=True)
        self.say(name, f"== study {index}/{total}: {name} ==")

    def finish(self, name: str, seconds: float, ok: bool) -> None:
        bar = self.bars.pop(name, None)
        if bar is not None:
            bar.close()
        self.overall.update(1)
        self.overall.set_postfix_str(", ".join(self.bars))
        self.say(name, f"== {name}: {'done' if ok else 'FAILED'} in {seconds:.1f} s ==")
        self.lines.finish(name)

    def say(self, study: str, text: str, stream: str = "stderr") -> None:
        """A line of ``study`` (on ``stream``), in its turn."""
        self.lines.line(study, text, stream)

    def stage_of(self, study: str, name: str, total: int | None) -> None:
        bar = self.bars.get(study)
        if bar is not None:
            bar.reset(total=total)
            bar.set_description(f"{study}: {name}"[:60])

    def advance_of(self, study: str, n: int = 1) -> None:
        bar = self.bars.get(study)
        if bar is not None:
            bar.update(n)

    def message(self, text: str) -> None:
        self.say(self.study, text)

    def stage(self, name: str, total: int | None) -> None:
        self.stage_of(self.study, name, total)

    def advance(self, n: int = 1) -> None:
        self.advance_of(self.study, n)

    def close(self) -> None:
        for bar in self.bars.values():
            bar.close()
        self.bars.clear()
        self.lines.close()
        self.overall.close()


# -- backends ------------------------------------------------------------------------------------
@contextmanager
def backend(name: str = "loky", jobs: int = 1, scheduler: str | None = None) -> Iterator[dict[str, Any]]:
    """The joblib backend every sweep inside the block runs on.

    Parameters
    ----------
    name : {"loky", "dask"}
        ``"loky"``: ``jobs`` local worker processes. ``"dask"``: the dask.distributed cluster at
        ``scheduler``, or a ``LocalCluster`` of ``jobs`` single-threaded worker processes when
        ``scheduler`` is None.
    jobs : int
        Local workers (loky), or the workers of the local cluster (dask).
    scheduler : str, optional
        Address of a running dask scheduler (``tcp://host:8786``); only with ``name="dask"``.

    Yields
    ------
    dict
        ``backend``, ``n_jobs`` (what the studies are given), ``workers`` and, for dask,
        ``scheduler``.
    """
    from joblib import parallel_config

    if name not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {name!r}")
    positive_int(jobs, "jobs")
    if scheduler is not None and name != "dask":
        raise ValueError(f"scheduler is only used with backend 'dask', got backend {name!r}")
    if name == "loky":
        with parallel_config(backend="loky"):
            yield {"backend": "loky", "n_jobs": jobs, "workers": jobs}
        return
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError as error:  # pragma: no cover - dask is in the dev extra
        raise ImportError(
            "backend 'dask' needs dask.distributed: pip install 'herding[dask]'"
        ) from error
    cluster = None
    if scheduler is None:
        cluster = LocalCluster(n_workers=jobs, threads_per_worker=1, processes=True, dashboard_address=None)
    try:
        with Client(scheduler or cluster) as client, parallel_config(backend="dask"):
            workers = sum(client.nthreads().values())
            yield {"backend": "dask", "n_jobs": max(workers, 1), "workers": workers,
                   "scheduler": scheduler or client.scheduler.address}
    finally:
        if cluster is not None:
            cluster.close()


# -- running -------------------------------------------------------------------------------------
@dataclass
class Outcome:
    """One study's run: where its files are, its summary and headline rows, its times, or its error.

    ``result`` is the study's :class:`~studies._common.Result` when the study ran in this process
    (one study at a time), else ``None``; ``cpu_seconds`` is the CPU time (user and system) of
    the process that ran the study and of its sweep workers while it ran.
    """

    name: str
    seconds: float
    result: Any = None
    error: str | None = None
    out: Path | None = None
    summary: dict[str, Any] | None = None
    headlines: list[tuple[str, str, str]] = field(default_factory=list)
    cpu_seconds: float | None = None

    @property
    def ok(self) -> bool:
        return self.error is None


@dataclass
class Reproduction:
    """What :func:`reproduce` did: the outcomes per study and where the report went."""

    out: Path
    outcomes: dict[str, Outcome] = field(default_factory=dict)
    seconds: float = 0.0
    missing_figures: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return all(o.ok for o in self.outcomes.values()) and not self.missing_figures

    def __getitem__(self, name: str) -> Any:
        return self.outcomes[name].result

    def __iter__(self) -> Iterator[str]:
        return iter(self.outcomes)


def cpu_seconds() -> float:
    """CPU seconds (user and system) of this process and of every process under it, finished or not."""
    import resource

    own = resource.getrusage(resource.RUSAGE_SELF)
    reaped = resource.getrusage(resource.RUSAGE_CHILDREN)
    total = own.ru_utime + own.ru_stime + reaped.ru_utime + reaped.ru_stime
    try:
        entries = os.listdir("/proc")
    except OSError:  # pragma: no cover - not on Linux: the finished children only
        return total
    tick = os.sysconf("SC_CLK_TCK")
    children: dict[int, list[tuple[int, float]]] = {}
    for entry in entries:
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat", encoding="ascii") as stat:
                fields = stat.read().rpartition(")")[2].split()
        except OSError:  # gone meanwhile
            continue
        # ppid, then utime, stime, cutime, cstime (fields 4 and 14-17 of proc(5))
        seconds = sum(int(v) for v in fields[11:15]) / tick
        children.setdefault(int(fields[1]), []).append((int(entry), seconds))
    below = [os.getpid()]
    while below:
        for pid, seconds in children.get(below.pop(), ()):
            total += seconds
            below.append(pid)
    return total


def _run_here(name: str, entry: str, out: Path, quick: bool, n_jobs: int, verbose: bool) -> Outcome:
    """Study ``name`` (its :attr:`Study.entry`) run in this process, timed; a failure is its traceback."""
    begun, cpu = time.perf_counter(), cpu_seconds()
    try:
        result = _resolve(entry)(out, quick, n_jobs, verbose)
        outcome = Outcome(name, time.perf_counter() - begun, result, out=Path(result.out),
                          summary=result.summary,
                          headlines=headline_rows(name, result.summary, getattr(result, "config", None)))
    except Exception:  # a failed study is reported; the others still run
        outcome = Outcome(name, time.perf_counter() - begun, error=traceback.format_exc())
    outcome.cpu_seconds = cpu_seconds() - cpu
    return outcome


def reproduce(
    out: str | Path = "results",
    quick: bool = False,
    only: Sequence[str] | None = None,
    jobs: int | None = None,
    backend_name: str = "loky",
    scheduler: str | None = None,
    verbose: bool = True,
    at_once: int | None = None,
) -> Reproduction:
    """Run the studies (all, or those in ``only``) into ``out`` and write the combined report.

    Parameters
    ----------
    out : str or Path, default "results"
    quick : bool, default False
        Reduced sizes (``make run``); else the thesis's sizes.
    only : sequence of str, optional
        Names of :data:`STUDIES` to run (in registry order).
    jobs : int, optional
        Workers for the sweeps (default: the cores of this machine).
    backend_name : {"loky", "dask"}, default "loky"
    scheduler : str, optional
        A dask scheduler's address (with ``backend_name="dask"``).
    verbose : bool, default True
        Progress bars and messages on stderr.
    at_once : int, optional
        Studies run at the same time, each in a worker process of its own (:func:`run_order`
        says which start first; a study registered ``alone`` runs with none beside it). Default:
        2 with the loky backend and 2 or more ``jobs``, else 1 (one after the other in this
        process); with the dask backend always 1. Each study's sweeps still get ``jobs`` workers,
        and its numbers are the same either way.

    Returns
    -------
    Reproduction
        The outcomes in registry order, whatever order the studies ran in.
    """
    names = list(STUDIES) if not only else [n for n in STUDIES if n in set(only)]
    unknown = sorted(set(only or ()) - set(STUDIES))
    if unknown:
        raise ValueError(f"unknown studies {unknown}; registered: {list(STUDIES)}")
    jobs = default_jobs() if jobs is None else jobs
    positive_int(jobs, "jobs")
    if at_once is None:
        at_once = 2 if backend_name == "loky" and jobs >= 2 else 1
    positive_int(at_once, "at_once")
    if at_once > 1 and backend_name != "loky":
        raise ValueError(f"at_once must be 1 with backend {backend_name!r} (its cluster runs the sweeps), got {at_once}")
    at_once = min(at_once, len(names))
    shown_out = Path(out)
    # absolute: the workers of a cluster write the cells' caches, whatever their working directory
    out = shown_out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    reproduction = Reproduction(out)
    started = time.perf_counter()
    order = run_order(names)
    from threadpoolctl import threadpool_limits

    with backend(backend_name, jobs, scheduler) as setting:
        bars = BarReporter(names) if verbose else None
        try:
            if at_once > 1:
                outcomes = _run_side_by_side(order, out, quick, setting["n_jobs"], at_once, bars)
            else:
                outcomes = {}
                with threadpool_limits(1):
                    for index, name in enumerate(order, start=1):
                        if bars is not None:
                            bars.start(name, index, len(order))
                        with reporting(bars) if bars is not None else nullcontext():
                            outcome = _run_here(name, STUDIES[name].entry, out, quick, setting["n_jobs"], bars is not None)
                        if not outcome.ok:
                            _say_failed(bars, name, outcome.error)
                        outcomes[name] = outcome
                        if bars is not None:
                            bars.finish(name, outcome.seconds, outcome.ok)
        finally:
            if bars is not None:
                bars.close()
    reproduction.outcomes = {name: outcomes[name] for name in names}
    reproduction.seconds = time.perf_counter() - started
    run = {
        "mode": "quick" if quick else "full",
        "command": _command(quick, shown_out, only),
        **setting,
        "at_once": at_once,
        "seconds": reproduction.seconds,
        "cpu_seconds": sum(o.cpu_seconds or 0.0 for o in reproduction.outcomes.values()),
        "finished": datetime.now(UTC).isoformat(timespec="seconds"),
        "machine": f"{platform.machine()}, {default_jobs()} cores, {platform.system()} {platform.release()}",
        "python": platform.python_version(),
    }
    text = report_markdown(reproduction, run)
    reproduction.missing_figures = missing_figures(text, out)
    if reproduction.missing_figures:
        text = text.replace(
            "\n## Contents",
            "\n**Missing figures:** " + ", ".join(f"`{m}`" for m in reproduction.missing_figures) + "\n\n## Contents",
            1,
        )
    _write_text(out / "report.md", text)
    _write_text(out / "report.html", report_html(text, out, title="Reproduction of the thesis"))
    index = {
        "run": run,
        "studies": {
            name: {
                "ok": o.ok,
                "out": str(o.out) if o.ok else None,
                "seconds": o.seconds,
                "cpu_seconds": o.cpu_seconds,
                "summary": o.summary if o.ok else None,
                "error": o.error,
            }
            for name, o in reproduction.outcomes.items()
        },
        "missing_figures": reproduction.missing_figures,
    }
    write_json_atomically(out / "studies.json", json_ready(index), indent=2)
    if verbose:
        status = "all studies done" if reproduction.ok else "finished with problems"
        print(f"{status} in {_duration(reproduction.seconds)}; see {shown_out / 'report.md'} and "
              f"{shown_out / 'report.html'}",
              file=sys.stderr, flush=True)
    return reproduction


def _say_failed(bars: BarReporter | None, name: str, error: str | None) -> None:
    text = f"[{name}] failed:\n{error}"
    if bars is None:
        print(text, file=sys.stderr, flush=True)
    else:
        bars.say(name, text)


# -- studies side by side ------------------------------------------------------------------------
def run_order(names: Sequence[str]) -> list[str]:
    """The order in which the studies ``names`` start: the longest first, those run ``alone`` last.

    The order is fixed (it does not depend on timings), so that the log of a run, study by
    study in this order (:class:`InOrder`), is the same every time.
    """
    ranked = sorted(names, key=lambda n: (STUDIES[n].alone, -STUDIES[n].cost, names.index(n)))
    return ranked


#: in a worker process of :func:`_run_side_by_side`: the queue its studies' progress goes to
_EVENTS: Any = None


def _start_worker(events: Any) -> None:
    from multiprocessing.util import Finalize

    global _EVENTS
    _EVENTS = events
    # before the exiting process waits for its children: its sweeps' idle loky workers among them
    Finalize(None, _stop_sweep_workers, exitpriority=10)


def _stop_sweep_workers() -> None:
    """Shut down this process's loky workers of the sweeps (and remove their temporary files)."""
    from joblib.externals.loky import reusable_executor

    executor = getattr(reusable_executor, "_executor", None)
    if executor is not None:  # idle: the studies are done
        executor.shutdown(wait=True, kill_workers=True)


class _Relay(Reporter):
    """A worker's reporter: the study's messages, stages and steps go to the parent process."""

    def __init__(self, events: Any, study: str) -> None:
        self.events = events
        self.study = study

    def message(self, text: str) -> None:
        self.events.put((self.study, "message", text))

    def stage(self, name: str, total: int | None) -> None:
        self.events.put((self.study, "stage", (name, total)))

    def advance(self, n: int = 1) -> None:
        self.events.put((self.study, "advance", n))


class _Lines(io.TextIOBase):
    """A text stream of a worker whose every line goes to the parent process as a line of ``stream``."""

    def __init__(self, events: Any, study: str, stream: str) -> None:
        self.events, self.study, self.stream = events, study, stream
        self.part = ""

    def writable(self) -> bool:
        return True

    def write(self, text: str) -> int:
        self.part += text
        while "\n" in self.part:
            line, _, self.part = self.part.partition("\n")
            self.events.put((self.study, self.stream, line))
        return len(text)

    def close(self) -> None:
        if self.part:
            self.events.put((self.study, self.stream, self.part))
            self.part = ""
        super().close()


def _run_in_worker(name: str, entry: str, out: str, quick: bool, n_jobs: int, verbose: bool) -> Outcome:
    """Study ``name`` in a worker process of :func:`_run_side_by_side`, its lines sent to the parent.

    The returned outcome holds no :class:`~studies._common.Result`: its summary is JSON-ready,
    its headline rows are read here, where the study's module is imported.
    """
    from joblib import parallel_config
    from threadpoolctl import threadpool_limits

    events = _EVENTS
    streams = _Lines(events, name, "stdout"), _Lines(events, name, "stderr")
    try:
        with parallel_config(backend="loky"), threadpool_limits(1), redirect_stdout(streams[0]), \
                redirect_stderr(streams[1]), reporting(_Relay(events, name)) if verbose else nullcontext():
            outcome = _run_here(name, entry, Path(out), quick, n_jobs, verbose)
    finally:
        for stream in streams:
            stream.close()
        events.put((name, "end", None))
    outcome.result = None
    outcome.summary = json_ready(outcome.summary)
    return outcome


def _run_side_by_side(order: list[str], out: Path, quick: bool, n_jobs: int, at_once: int,
                      bars: BarReporter | None) -> dict[str, Outcome]:
    """The studies of ``order`` run ``at_once`` at a time, each in a worker process, started in that order.

    Their messages and printed lines come back through a queue and are shown study by study
    (:class:`InOrder`); a study registered ``alone`` waits for the running ones to finish and
    runs with none beside it. A worker process that dies fails its study, and the others go on.
    """
    import multiprocessing
    import queue
    from concurrent.futures import Future, ProcessPoolExecutor
    from concurrent.futures.process import BrokenProcessPool

    context = multiprocessing.get_context("spawn")
    events = context.Queue()
    quiet = InOrder(lambda stream, text: print(text, file=getattr(sys, stream), flush=True))
    lines: Any = bars.lines if bars is not None else quiet

    def pool() -> ProcessPoolExecutor:
        return ProcessPoolExecutor(at_once, mp_context=context, initializer=_start_worker, initargs=(events,))

    def handle(study: str, kind: str, payload: Any) -> None:
        if kind == "end":
            ended.add(study)
        elif kind in ("stdout", "stderr"):
            lines.line(study, payload, kind)
        elif bars is not None and kind == "message":
            bars.say(study, payload)
        elif bars is not None and kind == "stage":
            bars.stage_of(study, *payload)
        elif bars is not None and kind == "advance":
            bars.advance_of(study, payload)

    outcomes: dict[str, Outcome] = {}
    waiting = list(order)
    running: dict[Future[Outcome], tuple[str, float]] = {}
    ended: set[str] = set()
    executor = pool()
    try:
        while waiting or running:
            while waiting and len(running) < at_once and not (
                running and (STUDIES[waiting[0]].alone or any(STUDIES[n].alone for n, _ in running.values()))
            ):
                name = waiting.pop(0)
                if bars is not None:
                    bars.start(name, order.index(name) + 1, len(order))
                else:
                    quiet.start(name)
                future = executor.submit(_run_in_worker, name, STUDIES[name].entry, str(out), quick, n_jobs,
                                         bars is not None)
                running[future] = (name, time.perf_counter())
            try:
                handle(*events.get(timeout=0.2))
                while True:
                    handle(*events.get_nowait())
            except queue.Empty:
                pass
            broken = False
            for future in [f for f in running if f.done()]:
                name, begun = running[future]
                error = future.exception()
                if error is None and name not in ended:
                    continue  # its last lines are still on their way
                del running[future]
                if error is None:
                    outcome = future.result()
                else:
                    broken = broken or isinstance(error, BrokenProcessPool)
                    outcome = Outcome(name, time.perf_counter() - begun, error="".join(
                        traceback.format_exception(error)))
                if not outcome.ok:
                    lines.line(name, f"[{name}] failed:\n{outcome.error}")
                outcomes[name] = outcome
                if bars is not None:
                    bars.finish(name, outcome.seconds, outcome.ok)
                else:
                    quiet.finish(name)
            if broken:  # a worker died: its pool is of no more use
                executor.shutdown(wait=False, cancel_futures=True)
                executor = pool()
    finally:
        executor.shutdown(wait=True, cancel_futures=True)
        quiet.close()
    return outcomes


def _command(quick: bool, out: Path, only: Sequence[str] | None) -> str:
    parts = ["python -m studies reproduce", "--quick" if quick else "--full", f"--out {out}"]
    if only:
        parts.append("--only " + " ".join(only))
    return " ".join(parts)


def _duration(seconds: float) -> str:
    minutes, rest = divmod(round(seconds), 60)
    return f"{minutes} min {rest:02d} s" if minutes else f"{seconds:.1f} s"


def _write_text(path: Path, text: str) -> None:
    partial = path.with_name(path.name + ".part")
    partial.write_text(text, encoding="utf-8")
    partial.replace(path)


# -- the report ----------------------------------------------------------------------------------
_LINK = re.compile(r"(!?\[[^\]]*\])\(([^)\s]+)\)")


def _relocate(markdown: str, prefix: str) -> str:
    """A study's report as a section of the combined one: headings one level down, links under ``prefix``."""
    lines = []
    fenced = False
    for line in markdown.splitlines():
        if line.lstrip().startswith("```"):
            fenced = not fenced
        elif not fenced and re.match(r"#{1,5} ", line):
            line = "#" + line
        lines.append(line)

    def move(match: re.Match[str]) -> str:
        target = match.group(2)
        if re.match(r"[a-z][a-z0-9+.-]*:", target, re.IGNORECASE) or target.startswith(("#", "/")):
            return match.group(0)
        return f"{match.group(1)}({prefix}/{target})"

    return _LINK.sub(move, "\n".join(lines))


def report_markdown(reproduction: Reproduction, run: dict[str, Any]) -> str:
    """The combined ``report.md``: a contents table, then each study's own report."""
    out = reproduction.out
    mode = run["mode"]
    lines = [
        "# Reproduction of C. K. Go's thesis, *Modelling Collective Behaviour in Shepherding and Horse Herding*",
        "",
        f"Mode **{mode}**"
        + (" (reduced sizes: the numbers are indicative; `--full` runs the thesis's sizes)" if mode == "quick" else
           " (the thesis's sizes)")
        + f". Ran in **{_duration(run['seconds'])}** on {run['machine']}, Python {run['python']}, "
        f"backend {run['backend']} with {run['workers']} worker(s), finished {run['finished']}.",
        "",
        f"Regenerate everything: `{run['command']}`"
        + (" (`make run`)." if mode == "quick" else " (`make full`)."),
        "Each section below is the study's own `report.md`, with the thesis's figures and numbers beside "
        "ours; finished cells are cached under each study's directory, so running the command again "
        "only recomputes what changed.",
        "",
        "## Contents",
        "",
        "| study | reproduces | status | time | regenerate |",
        "|---|---|---|---:|---|",
    ]
    flag = " --quick" if mode == "quick" else ""
    for name, outcome in reproduction.outcomes.items():
        status = "ok" if outcome.ok else "**failed**"
        lines.append(
            f"| [{name}](#{name}) | {STUDIES[name].thesis} | {status} | {_duration(outcome.seconds)} | "
            f"`python -m studies reproduce --only {name}{flag}` |"
        )
    lines.append("")
    headlines = [(name, row) for name, outcome in reproduction.outcomes.items() if outcome.ok
                 for row in outcome.headlines]
    if headlines:
        lines += ["## The thesis's numbers beside ours", "", "| study | quantity | thesis | ours |", "|---|---|---|---|"]
        lines += [f"| [{name}](#{name}) | {q} | {t} | {o} |" for name, (q, t, o) in headlines]
        lines += ["", "Each study's section has the figures, the tables and the definitions.", ""]
    for name, outcome in reproduction.outcomes.items():
        lines += ["", f'<a id="{name}"></a>', ""]
        if not outcome.ok:
            lines += [f"## {name}: failed", "", "```", (outcome.error or "").rstrip(), "```", ""]
            continue
        directory = Path(outcome.out or out / name)
        try:
            prefix = directory.relative_to(out).as_posix()
        except ValueError:
            prefix = directory.as_posix()
        own = directory / "report.md"
        body = own.read_text(encoding="utf-8") if own.is_file() else f"# {name}\n\n(no report.md)\n"
        lines += [
            _relocate(body, prefix).rstrip(),
            "",
            f"*Regenerate:* `python -m studies reproduce --only {name}{flag}`; files in `{prefix}/`.",
            "",
        ]
    return "\n".join(lines) + "\n"


# -- headline numbers: the thesis's beside ours, read from each study's summary ------------------
def headline_rows(name: str, summary: dict[str, Any], config: Any = None) -> list[tuple[str, str, str]]:
    """``(quantity, thesis, ours)`` rows of a study for the combined report.

    The reader is the ``headline_rows(summary)`` of the study's module: the module of
    ``config`` (the result's configuration) when given, else of the study's entry in
    :data:`STUDIES`. No rows when the summary lacks the numbers.
    """
    if config is not None:
        module = type(config).__module__
    else:
        module = STUDIES[name].entry.partition(":")[0] if name in STUDIES else ""
    reader = getattr(sys.modules.get(module), "headline_rows", None)
    if reader is None:
        return []
    try:
        return [tuple(str(v) for v in row) for row in reader(summary)]
    except (KeyError, IndexError, TypeError, ValueError):
        return []


def missing_figures(markdown: str, out: Path) -> list[str]:
    """The images ``markdown`` shows that do not exist under ``out``."""
    missing = []
    for match in _LINK.finditer(markdown):
        label, target = match.groups()
        if label.startswith("!") and "://" not in target and not (out / target).is_file():
            missing.append(target)
    return missing


_CSS = """
body { font-family: system-ui, -apple-system, "Segoe UI", sans-serif; max-width: 1100px;
       margin: 2em auto; padding: 0 1em; line-height: 1.5; color: #222; }
h1, h2, h3 { line-height: 1.25; } h2 { border-bottom: 1px solid #ddd; padding-bottom: .2em; margin-top: 2em; }
table { border-collapse: collapse; margin: 1em 0; font-size: .9em; display: block; overflow-x: auto; }
th, td { border: 1px solid #ccc; padding: .25em .6em; } th { background: #f3f3f3; }
tr:nth-child(even) td { background: #fafafa; }
img { max-width: 100%; height: auto; display: block; margin: 1em 0; }
code { background: #f3f3f3; padding: 0 .25em; border-radius: 3px; }
pre { background: #f6f6f6; padding: .8em; overflow-x: auto; }
"""


def report_html(markdown_text: str, base: Path, title: str) -> str:
    """``markdown_text`` as one HTML page, its local images embedded (``data:`` URIs, read from ``base``)."""
    import markdown

    body = markdown.markdown(markdown_text, extensions=["tables", "fenced_code", "sane_lists"], output_format="html")

    def embed(match: re.Match[str]) -> str:
        source = html.unescape(match.group(2))
        path = base / source
        if "://" in source or source.startswith("data:") or not path.is_file():
            return match.group(0)
        kind = mimetypes.guess_type(path.name)[0] or "application/octet-stream"
        data = base64.b64encode(path.read_bytes()).decode("ascii")
        return f'{match.group(1)}"data:{kind};base64,{data}"'

    body = re.sub(r'(<img[^>]*?\bsrc=)"([^"]+)"', embed, body)
    return (
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
        f"<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n<title>{html.escape(title)}</title>\n"
        f"<style>{_CSS}</style>\n</head>\n<body>\n{body}\n</body>\n</html>\n"
    )


# -- command line --------------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m studies", description="Reproduce the thesis's studies.")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    run = commands.add_parser("reproduce", help="run the studies and write results/report.md and report.html")
    size = run.add_mutually_exclusive_group()
    size.add_argument("--quick", action="store_true", help="reduced sizes, under 10 minutes on 2 cores (make run)")
    size.add_argument("--full", action="store_true", help="the thesis's sizes (the default; 40-75 minutes on 2 cores)")
    run.add_argument("--out", default="results", metavar="DIR", help="output directory (default results)")
    run.add_argument("--jobs", type=int, default=None, metavar="N",
                     help=f"workers for the sweeps (default: the cores here, {default_jobs()})")
    run.add_argument("--backend", choices=BACKENDS, default="loky",
                     help="joblib backend of the sweeps: local processes or a dask cluster (default loky)")
    run.add_argument("--scheduler", metavar="ADDRESS",
                     help="dask scheduler to connect to (tcp://host:8786); without it --backend dask starts "
                     "a LocalCluster of --jobs workers")
    run.add_argument("--at-once", type=int, default=None, metavar="K",
                     help="studies run at the same time, each in a process of its own (default 2 with "
                     "the loky backend and --jobs 2 or more, else 1)")
    run.add_argument("--only", nargs="+", metavar="NAME", help="run only these studies")
    run.add_argument("--quiet", action="store_true", help="no progress bars or messages")
    commands.add_parser("list", help="list the registered studies")
    compare = commands.add_parser(
        "compare", help="compare every summary.json of two results directories, exactly"
    )
    compare.add_argument("old", metavar="OLD", help="results directory of the earlier run")
    compare.add_argument("new", metavar="NEW", help="results directory of the later run")
    compare.add_argument("--skip", nargs="+", default=[], metavar="NAME",
                         help="studies left out (performance: its timings always differ)")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Command-line entry point: 0 when every study ran and every figure is there, 1 otherwise, 2 on bad input."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command == "list":
        for name, study in STUDIES.items():
            print(f"{name}\t{study.entry}\t{study.thesis}")
        return 0
    if args.command == "compare":
        differences, compared = compare_results(Path(args.old), Path(args.new), skip=args.skip)
        print("\n".join([*differences, f"{len(differences)} difference(s) in {compared} summaries"]))
        return 1 if differences or not compared else 0
    if args.scheduler and args.backend != "dask":
        parser.error("--scheduler needs --backend dask")
    try:
        reproduction = reproduce(
            args.out, quick=args.quick, only=args.only, jobs=args.jobs, backend_name=args.backend,
            scheduler=args.scheduler, verbose=not args.quiet, at_once=args.at_once,
        )
    except (ValueError, ImportError) as error:
        print(f"python -m studies: error: {error}", file=sys.stderr)
        return 2
    return 0 if reproduction.ok else 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())


__all__ = ["STUDIES", "Study", "Reproduction", "Outcome", "reproduce", "backend", "report_markdown",
           "report_html", "missing_figures", "main", "build_parser", "BarReporter", "InOrder",
           "cpu_seconds", "default_jobs", "run_order"]
