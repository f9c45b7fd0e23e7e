"""The whole reproduction: every study, one report.

::

    python -m studies reproduce [--quick | --full] [--out results] [--jobs N]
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

:func:`reproduce` runs the studies in turn and writes ``<out>/report.md``, a self-contained
``<out>/report.html`` (figures embedded) and ``<out>/studies.json``:

- ``--quick`` (``make run``) runs reduced sizes, in under 10 minutes on 2 cores; ``--full`` (the
  default) the thesis's sizes (125 evaluation runs, 5-150 sheep, ...), about an hour.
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
import mimetypes
import os
import platform
import re
import sys
import time
import traceback
from collections.abc import Iterator, Sequence
from contextlib import contextmanager, nullcontext
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from forcefit.validation import positive_int
from studies._common import Reporter, compare_results, json_ready, reporting, write_json_atomically


@dataclass(frozen=True)
class Study:
    """A registered study: where its entry point is and what of the thesis it reproduces."""

    entry: str
    thesis: str


#: study name -> its entry and the part of the thesis it reproduces (report order)
STUDIES: dict[str, Study] = {
    "heuristic": Study("studies.heuristic:reproduce", "the heuristic dog of §2.2 (baseline of §3.4)"),
    "sheep_recovery": Study("studies.sheep_recovery:reproduce", "the Strömbom sheep model, eq. 2.5, fitted"),
    "harem": Study("studies.harem:reproduce", "chapter 4: Figs. 4.4-4.11, Tables 4.1-4.2"),
    "model_selection": Study("studies.model_selection:reproduce", "beyond: libraries ranked on held-out data"),
    "ablation": Study("studies.ablation:reproduce", "§4.3.4 (Fig. 4.11) for every term"),
    "time_varying": Study("studies.time_varying:reproduce", "beyond: coefficients that change in time"),
    "nonlinear": Study("studies.nonlinear:reproduce", "beyond: zone radii fitted, trajectory matching"),
    "fish": Study("studies.fish:reproduce", "beyond: a new species (zebrafish)"),
    "herder": Study("studies.herder:reproduce", "§5.2: the herder's own rules fitted (dog, stallion)"),
    "kernels": Study("studies.kernels:reproduce", "beyond: interaction kernels without assumed zones"),
    "bc_learning_curve": Study("studies.bc_learning_curve:reproduce", "§3.3: Figs. 3.2-3.3"),
    "bc_generalisation": Study("studies.bc_generalisation:reproduce", "§3.4: Figs. 3.4-3.6"),
    "bc_curriculum": Study("studies.bc_curriculum:reproduce", "beyond: chapter 3's own setup, curriculum learning"),
    "large_flocks": Study("studies.large_flocks:reproduce", "§5.2: large flocks, several dogs, limited vision"),
    "performance": Study("studies.performance:reproduce", "the toolkit's speed against its targets"),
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
class BarReporter(Reporter):
    """An overall bar over the studies and one bar for the running study's current stage (tqdm).

    Messages scroll above the bars. Where stderr is not a terminal the bars are off and every
    message, and each finished study, is a line.
    """

    def __init__(self, names: Sequence[str]) -> None:
        from tqdm.auto import tqdm

        self._tqdm = tqdm
        self.overall = tqdm(total=len(names), desc="studies", unit="study", position=0, file=sys.stderr,
                            disable=None, dynamic_ncols=True)
        self.bar: Any = None
        self.study = ""

    def start(self, name: str, index: int, total: int) -> None:
        self.study = name
        self.overall.set_postfix_str(name)
        self.message(f"== study {index}/{total}: {name} ==")
        self.bar = self._tqdm(total=None, desc=name, unit="task", position=1, leave=False, file=sys.stderr,
                              disable=None, dynamic_ncols=True)

    def finish(self, name: str, seconds: float, ok: bool) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None
        self.overall.update(1)
        self.message(f"== {name}: {'done' if ok else 'FAILED'} in {seconds:.1f} s ==")

    def message(self, text: str) -> None:
        self._tqdm.write(text, file=sys.stderr)

    def stage(self, name: str, total: int | None) -> None:
        if self.bar is not None:
            self.bar.reset(total=total)
            self.bar.set_description(f"{self.study}: {name}"[:60])

    def advance(self, n: int = 1) -> None:
        if self.bar is not None:
            self.bar.update(n)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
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
    """One study's run: its result (``None`` if it failed), time and error."""

    name: str
    seconds: float
    result: Any = None
    error: str | None = None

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


def reproduce(
    out: str | Path = "results",
    quick: bool = False,
    only: Sequence[str] | None = None,
    jobs: int | None = None,
    backend_name: str = "loky",
    scheduler: str | None = None,
    verbose: bool = True,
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

    Returns
    -------
    Reproduction
    """
    names = list(STUDIES) if not only else [n for n in STUDIES if n in set(only)]
    unknown = sorted(set(only or ()) - set(STUDIES))
    if unknown:
        raise ValueError(f"unknown studies {unknown}; registered: {list(STUDIES)}")
    jobs = default_jobs() if jobs is None else jobs
    shown_out = Path(out)
    # absolute: the workers of a cluster write the cells' caches, whatever their working directory
    out = shown_out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    reproduction = Reproduction(out)
    started = time.perf_counter()
    bars = BarReporter(names) if verbose else None
    from threadpoolctl import threadpool_limits

    try:
        with backend(backend_name, jobs, scheduler) as setting, threadpool_limits(1):
            for index, name in enumerate(names, start=1):
                if bars is not None:
                    bars.start(name, index, len(names))
                begun = time.perf_counter()
                try:
                    with reporting(bars) if bars is not None else nullcontext():
                        result = _resolve(STUDIES[name].entry)(out, quick, setting["n_jobs"], bars is not None)
                    outcome = Outcome(name, time.perf_counter() - begun, result)
                except Exception:  # a failed study is reported; the others still run
                    outcome = Outcome(name, time.perf_counter() - begun, error=traceback.format_exc())
                    print(f"[{name}] failed:\n{outcome.error}", file=sys.stderr, flush=True)
                reproduction.outcomes[name] = outcome
                if bars is not None:
                    bars.finish(name, outcome.seconds, outcome.ok)
    finally:
        if bars is not None:
            bars.close()
    reproduction.seconds = time.perf_counter() - started
    run = {
        "mode": "quick" if quick else "full",
        "command": _command(quick, shown_out, only),
        **setting,
        "seconds": reproduction.seconds,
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
                "out": str(Path(o.result.out)) if o.ok else None,
                "seconds": o.seconds,
                "summary": o.result.summary if o.ok else None,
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
    headlines = [
        (name, row) for name, outcome in reproduction.outcomes.items() if outcome.ok
        for row in headline_rows(name, outcome.result.summary, getattr(outcome.result, "config", None))
    ]
    if headlines:
        lines += ["## The thesis's numbers beside ours", "", "| study | quantity | thesis | ours |", "|---|---|---|---|"]
        lines += [f"| [{name}](#{name}) | {q} | {t} | {o} |" for name, (q, t, o) in headlines]
        lines += ["", "Each study's section has the figures, the tables and the definitions.", ""]
    for name, outcome in reproduction.outcomes.items():
        lines += ["", f'<a id="{name}"></a>', ""]
        if not outcome.ok:
            lines += [f"## {name}: failed", "", "```", (outcome.error or "").rstrip(), "```", ""]
            continue
        directory = Path(outcome.result.out)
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
    size.add_argument("--full", action="store_true", help="the thesis's sizes (the default; about an hour)")
    run.add_argument("--out", default="results", metavar="DIR", help="output directory (default results)")
    run.add_argument("--jobs", type=int, default=None, metavar="N",
                     help=f"workers for the sweeps (default: the cores here, {default_jobs()})")
    run.add_argument("--backend", choices=BACKENDS, default="loky",
                     help="joblib backend of the sweeps: local processes or a dask cluster (default loky)")
    run.add_argument("--scheduler", metavar="ADDRESS",
                     help="dask scheduler to connect to (tcp://host:8786); without it --backend dask starts "
                     "a LocalCluster of --jobs workers")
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
            scheduler=args.scheduler, verbose=not args.quiet,
        )
    except (ValueError, ImportError) as error:
        print(f"python -m studies: error: {error}", file=sys.stderr)
        return 2
    return 0 if reproduction.ok else 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())


__all__ = ["STUDIES", "Study", "Reproduction", "Outcome", "reproduce", "backend", "report_markdown",
           "report_html", "missing_figures", "main", "build_parser", "BarReporter", "default_jobs"]
