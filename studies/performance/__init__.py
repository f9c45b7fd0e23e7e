"""The toolkit's hot paths timed against the targets set for them: the benchmarks, and the study.

::

    python -m studies.performance sim [--json] [--sizes 25 100 400 1000] [--episodes 125]
                                      [--steps 100] [--runs 3] [--blas-threads 1]
    python -m studies.performance fit [--json] [--runs 7] [--tv-frames 10000] [--no-time-varying]
    python -m studies.performance bc [--json] [--encodings thesis relative] [--epochs E]
    python -m studies.performance all [--json]
    python -m studies.performance report [--out results/performance] [--quick] [--quiet]

The benchmarks and their commands (``sim``, ``fit``, ``bc``, ``all``) are
:mod:`studies.performance.benchmarks`; their names are re-exported here.

**The study** (``report``, and ``python -m studies reproduce --only performance``): :func:`run`
runs the benchmarks as cells, each inside ``threadpoolctl.threadpool_limits(1)`` (one
BLAS/OpenMP thread, always; the thread pools seen are recorded), and compares them with the
targets of the project's issues (:data:`TARGETS`; the thesis reports no run times): at least
1,000,000 sheep-steps/s at N = 100, at most 1.5 s for the time-varying fit with T = 10,000 and
K = 6, at most 60 s for behavioural cloning. Every cell (``sim`` per flock size, ``fit``, ``tv``,
``bc`` per encoding) is stored in ``cache/`` under a digest of its settings, the thread limit and
the machine, so a killed run resumes where it stopped and a changed setting measures only its own
cell again. The benchmarks always run one at a time (``--n-jobs`` is accepted and checked, as
every study's, but timings taken side by side would measure each other).

Full mode runs the benchmarks' defaults. Quick mode (the quick values of
:class:`PerformanceConfig`) keeps the target sizes where they are cheap, sim at N = 25 and 100
with 125 episodes and the TV fit at T = 10,000 (one timed fit), runs one force-model fit, and
clones behaviour at a tiny size (first encoding, 5 demonstrations, 5 epochs, 10 evaluation
episodes) whose time is not comparable with the 60 s target; the report marks such rows
*smaller size*. The study's page (``docs/studies/performance.md``) has what each takes.

Files in the study's directory (default ``results/performance``):

=========================  ===============================================================
``report.md``              each target beside its measurement (MET/MISSED), the tables, the
                           thread setting, the machine, the command that regenerates it
``targets.png``            measured against target, one panel per target; the NNLS fits
``sim_throughput.png``     sheep-steps/s against N with the 1M line; ms per step against N
``summary.json``           settings, machine, threads, targets and every benchmark's numbers
``run.json``               the run's wall times and which cells came from the cache
``cache/``                 one measurement per file; delete it to measure everything again
=========================  ===============================================================
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from studies._common import (
    Commands,
    Progress,
    Result,
    StudyConfig,
    StudyDefinition,
    at_most,
    digest,
    finish,
    first,
    fmt,
    integer_at_least,
    items_of,
    json_ready,
    optional,
    positive_int,
    positive_ints,
    read_cell,
    setting,
    start,
    write_json_atomically,
)
from studies.performance.benchmarks import (
    BC_MAX_STEPS,
    BENCHMARKS,
    COMMANDS,
    TARGETS,
    TV_RUNS,
    AllSettings,
    BCSettings,
    Benchmark,
    FitSettings,
    SimSettings,
    bench_bc,
    bench_fit,
    bench_sim,
    bench_time_varying,
    encodings_check,
    loglog_slope,
    machine,
    n_log_n_exponent,
    print_benchmarks,
    thread_setting,
)

#: bumped when a cell's record changes, so that older cells are measured again
CELL_VERSION = 1
#: the study's benchmarks, in the order they run: ``fit`` is :func:`bench_fit` without its
#: time-varying part, which is the separate cell ``tv`` (:func:`bench_time_varying`)
STUDY_BENCHMARKS = ("sim", "fit", "tv", "bc")


class _Quick:
    """A quick value: ``function(value)``, shown in ``--help`` as ``text``."""

    def __init__(self, function: Callable[[Any], Any], text: str) -> None:
        self.function, self.text = function, text

    def __call__(self, value: Any) -> Any:
        return self.function(value)

    def __repr__(self) -> str:
        return self.text


#: quick mode's flock sizes: those up to the target's N (else the smallest)
_cheap_sizes = _Quick(lambda sizes: tuple(n for n in sizes if n <= TARGETS["sim_n"]) or (min(sizes),),
                      f"those up to {TARGETS['sim_n']}")


@dataclass(frozen=True)
class PerformanceConfig(StudyConfig):
    """Settings of the performance study; the defaults are those of the benchmarks' commands.

    Parameters
    ----------
    benchmarks : tuple of str, default ("sim", "fit", "tv", "bc")
        The benchmarks to run (:data:`STUDY_BENCHMARKS`).
    sim_sizes : tuple of int, default (25, 100, 400, 1000)
        Flock sizes of :func:`bench_sim`, one cell each (quick: those up to 100).
    sim_episodes, sim_steps, sim_runs : int, default 125, 100, 3
        Episodes batched, steps per episode, runs per size (the median is reported).
    fit_runs : int, default 7
        Repetitions of :func:`bench_fit` (thesis-sized force-model fits; median; quick 1).
    tv_frames : int, default 10000
        T of :func:`bench_time_varying` (at least 20; the target is for 10,000).
    tv_runs : int, default 3
        Timed time-varying fits after the warm-up (median; quick 1).
    bc_encodings : tuple of str, default ("thesis", "relative")
        One :func:`bench_bc` cell per encoding (quick: the first).
    bc_sheep, bc_demos, bc_eval_episodes : int, default 25, 125, 125
        Quick: at most 5 demonstrations and 10 evaluation episodes.
    bc_epochs : int or None, default None
        Training epochs; None: :data:`dogsim.bc.DEFAULT_EPOCHS` of the encoding (quick: at most 5).
    bc_max_steps : int, default 500
        Time limit of every demonstration and evaluation episode (the target's is 500).
    quick : bool, default False
        Smaller settings (the quick values above); the report says which rows are not at their
        target's size.
    out, n_jobs, verbose
        As in :class:`~studies._common.StudyConfig` (``out`` default ``results/performance``);
        ``n_jobs`` is checked but the benchmarks run one at a time.
    """

    study: ClassVar[str] = "performance"

    quick: bool = setting(False, quick=True,
                          help="smaller settings: the target sizes where they are cheap, cloning at a tiny size")
    benchmarks: tuple[str, ...] = setting(STUDY_BENCHMARKS, choices=STUDY_BENCHMARKS, check=items_of(STUDY_BENCHMARKS),
                                          help="the benchmarks to run")
    sim_sizes: tuple[int, ...] = setting(SimSettings.sizes, metavar="N", quick=_cheap_sizes, check=positive_ints,
                                         help="flock sizes of the sim benchmark, one cell each")
    sim_episodes: int = setting(SimSettings.episodes, check=positive_int, help="episodes batched in the sim benchmark")
    sim_steps: int = setting(SimSettings.steps, check=positive_int, help="steps per episode of the sim benchmark")
    sim_runs: int = setting(SimSettings.runs, check=positive_int, help="runs per flock size; the median is reported")
    fit_runs: int = setting(FitSettings.runs, quick=at_most(1), check=positive_int,
                            help="repetitions of the force-model fits; the median is reported")
    tv_frames: int = setting(FitSettings.tv_frames, check=integer_at_least(20), help="T of the time-varying fit")
    tv_runs: int = setting(TV_RUNS, quick=at_most(1), check=positive_int,
                           help="timed time-varying fits after the warm-up; the median is reported")
    bc_encodings: tuple[str, ...] = setting(BCSettings.encodings, quick=first(1), check=encodings_check, nargs="*",
                                            help="one behavioural-cloning cell per encoding")
    bc_sheep: int = setting(BCSettings.sheep, check=positive_int, help="sheep of every cloning episode")
    bc_demos: int = setting(BCSettings.demos, quick=at_most(5), check=positive_int, help="demonstrations")
    bc_eval_episodes: int = setting(BCSettings.episodes, quick=at_most(10), check=positive_int,
                                    help="evaluation episodes")
    bc_epochs: int | None = setting(BCSettings.epochs, quick=_Quick(lambda e: min(e or 5, 5), "at most 5"),
                                    check=optional(positive_int),
                                    help="training epochs (default: dogsim.bc.DEFAULT_EPOCHS per encoding)")
    bc_max_steps: int = setting(BC_MAX_STEPS, check=positive_int,
                                help="time limit of every demonstration and evaluation episode")

    def check(self) -> None:
        if len(set(self.sim_sizes)) != len(self.sim_sizes):
            raise ValueError(f"sim_sizes must not repeat a size, got {self.sim_sizes!r}")
        if "bc" in self.benchmarks and not self.bc_encodings:
            raise ValueError(f"bc_encodings must name an encoding when the benchmarks include bc, got {self.bc_encodings!r}")


@dataclass
class PerformanceResult(Result):
    """What :func:`run` produced: the common :class:`~studies._common.Result`, and the cells.

    Attributes
    ----------
    cells : dict of str to dict
        Cell name -> its record (``measurement``, ``threads``, ``cached``, ...).
    """

    cells: dict[str, dict[str, Any]] = field(default_factory=dict)


def _specs(config: PerformanceConfig) -> list[tuple[str, dict[str, Any]]]:
    """``(cell name, key)`` of every measurement; the key holds everything the number depends on."""
    common = {"version": CELL_VERSION, "blas_threads": 1, "machine": machine()}
    cells: list[tuple[str, dict[str, Any]]] = []
    for benchmark in STUDY_BENCHMARKS:
        if benchmark not in config.benchmarks:
            continue
        if benchmark == "sim":
            for n in config.sim_sizes:
                cells.append((f"sim-n{n}", {"benchmark": "sim", "n_sheep": int(n), "episodes": config.sim_episodes,
                                            "steps": config.sim_steps, "runs": config.sim_runs, **common}))
        elif benchmark == "fit":
            cells.append(("fit", {"benchmark": "fit", "runs": config.fit_runs, **common}))
        elif benchmark == "tv":
            cells.append(("tv", {"benchmark": "tv", "frames": config.tv_frames, "terms": 6, "runs": config.tv_runs,
                                 **common}))
        else:
            for encoding in config.bc_encodings:
                cells.append((f"bc-{encoding}", {"benchmark": "bc", "encoding": encoding, "n_sheep": config.bc_sheep,
                                                 "n_demos": config.bc_demos, "eval_episodes": config.bc_eval_episodes,
                                                 "epochs": config.bc_epochs, "max_steps": config.bc_max_steps,
                                                 "trainer": "numpy", **common}))  # dogsim.bc's trainer since issue 16
    return cells


#: modules a benchmark loads, imported before the thread limit is set (threadpoolctl limits only
#: the thread pools already loaded)
_PRELOAD = {
    "sim": ("dogsim.runner", "dogsim.shepherd", "forcefit.neighbours"),
    "fit": ("scipy.optimize", "cvxpy", "forcefit.model", "forcefit.regressors", "forcefit.synthetic"),
    "tv": ("studies.time_varying",),
    "bc": ("sklearn.neural_network", "dogsim.bc", "dogsim.demos", "dogsim.evaluate"),
}


def _measure(key: dict[str, Any]) -> dict[str, Any]:
    """Run the benchmark that ``key`` names with its settings."""
    kind = key["benchmark"]
    if kind == "sim":
        return bench_sim((key["n_sheep"],), key["episodes"], key["steps"], key["runs"], progress=False)
    if kind == "fit":
        return bench_fit(key["runs"], time_varying=False)
    if kind == "tv":
        return bench_time_varying(key["frames"], key["runs"])
    return bench_bc(key["n_sheep"], key["n_demos"], key["eval_episodes"], key["epochs"], key["encoding"],
                    max_steps=key["max_steps"])


def _cell(name: str, key: dict[str, Any], cache: Path, progress: Progress) -> dict[str, Any]:
    """One measurement: the stored record when its key matches, else measured (one BLAS thread) and stored."""
    import importlib

    from threadpoolctl import threadpool_limits

    path = cache / f"{name}-{digest(key)}.json"
    stored = read_cell(path, key)
    if stored is not None:
        progress.say(f"{name}: reusing {path.name}")
        return {**stored, "cached": True}
    for module in _PRELOAD[key["benchmark"]]:
        importlib.import_module(module)
    with progress.step(f"{name}: measuring"):
        load_before = os.getloadavg()
        started = time.perf_counter()
        with threadpool_limits(limits=1):
            measurement = _measure(key)
            threads = thread_setting(1)
        seconds = time.perf_counter() - started
    record = {
        "name": name,
        "key": key,
        "measurement": measurement,
        "threads": threads,
        "load_average_before": list(load_before),
        "load_average_after": list(os.getloadavg()),
        "seconds": seconds,
    }
    record = json.loads(json.dumps(json_ready(record)))  # exactly what a rerun reads back
    write_json_atomically(path, record, indent=1)
    return {**record, "cached": False}


def _verdict(measured: float | None, target: float, comparison: str) -> str:
    if measured is None:
        return "not run"
    return "MET" if (measured >= target if comparison == ">=" else measured <= target) else "MISSED"


def _views(config: PerformanceConfig, cells: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """The summary's view of the measurements: per benchmark, without keys that name seconds."""
    views: dict[str, Any] = {}
    sims = [cells[name] for name, key in _specs(config) if key["benchmark"] == "sim"]
    if sims:
        sizes = [c["key"]["n_sheep"] for c in sims]

        def per_n(field_name: str, scale: float = 1.0) -> dict[str, float]:
            return {str(n): c["measurement"][field_name][str(n)] * scale for n, c in zip(sizes, sims, strict=True)}

        ms = per_n("seconds_per_step", 1e3)
        cpu_ms = per_n("cpu_seconds_per_step", 1e3)
        views["sim"] = {
            "sizes": sizes,
            "episodes": config.sim_episodes,
            "steps": config.sim_steps,
            "runs": config.sim_runs,
            "neighbour_search": sims[0]["measurement"]["neighbour_search"],
            "sheep_steps_per_s": per_n("sheep_steps_per_s"),
            "sheep_steps_per_cpu_s": per_n("sheep_steps_per_cpu_s"),
            "reference_sheep_steps_per_s": per_n("reference_sheep_steps_per_s"),
            "speedup_vs_reference": per_n("speedup_vs_reference"),
            "fused_threads": sims[0]["measurement"].get("fused_threads"),
            "ms_per_step": ms,
            "cpu_ms_per_step": cpu_ms,
            "pairs_per_sheep": per_n("pairs_per_sheep"),
            "exponent": loglog_slope(sizes, [ms[str(n)] for n in sizes]),
            "exponent_cpu": loglog_slope(sizes, [cpu_ms[str(n)] for n in sizes]),
            "exponent_of_n_log_n": n_log_n_exponent(sizes),
        }
    if "fit" in cells:
        m = cells["fit"]["measurement"]
        views["fit"] = {
            **{k: m[k] for k in ("instances", "mares", "frames_per_instance_mean", "design_rows", "n_fits", "runs")},
            "design_ms": m["design_seconds"] * 1e3,
            "nnls_exact_ms": m["fit_seconds"] * 1e3,
            "nnls_cvxpy_ms": m["fit_seconds_cvxpy"] * 1e3,
            "scipy_nnls_loop_ms": m["scipy_seconds"] * 1e3,
            "forcemodel_fit_ms": m["forcemodel_fit_seconds"] * 1e3,
            **{k: m[k] for k in ("ratio_vs_scipy", "ratio_vs_scipy_cvxpy", "max_coef_diff", "max_coef_diff_cvxpy")},
        }
    if "tv" in cells:
        m = cells["tv"]["measurement"]
        head = m["fits"][m["headline"]]
        views["time_varying"] = {
            **{k: m[k] for k in ("T", "K", "rows", "runs", "headline")},
            "wall_s": m["seconds"],
            "cpu_s": m["cpu_seconds"],
            "warm_up_s": m["compile_seconds"],
            **{k: head.get(k) for k in ("alpha", "iterations", "coef_mae", "coef_max_error", "change_point_errors")},
        }
    bcs = {c["key"]["encoding"]: c["measurement"] for name, c in cells.items() if c["key"]["benchmark"] == "bc"}
    if bcs:
        views["bc"] = bcs
    return views


def _targets(config: PerformanceConfig, views: dict[str, Any]) -> list[dict[str, Any]]:
    """Each target beside its measurement, with its verdict and whether the settings were the target's."""
    rows: list[dict[str, Any]] = []

    def add(name: str, measured: float | None, unit: str, target: float, comparison: str, at_size: bool,
            conditions: str) -> None:
        rows.append({"name": name, "measured": measured, "target": target, "unit": unit, "comparison": comparison,
                     "verdict": _verdict(measured, target, comparison), "at_target_size": at_size,
                     "conditions": conditions})

    n = TARGETS["sim_n"]
    if "sim" in config.benchmarks:
        sim = views.get("sim", {})
        at_size = (config.sim_episodes, config.sim_steps) == (SimSettings.episodes, SimSettings.steps)
        add(f"simulator throughput at N = {n}", sim.get("sheep_steps_per_s", {}).get(str(n)), "sheep-steps/s",
            TARGETS["sim_sheep_steps_per_s"], ">=", at_size,
            f"{config.sim_episodes} episodes batched, first {config.sim_steps} steps, median of {config.sim_runs} runs"
            + ("" if str(n) in sim.get("sheep_steps_per_s", {}) else f"; N = {n} not among sim_sizes"))
    if "tv" in config.benchmarks:
        tv = views["time_varying"]
        add(f"time-varying TV fit, T = {TARGETS['tv_frames']:,}, K = 6", tv["wall_s"], "s", TARGETS["tv_s"], "<=",
            config.tv_frames == TARGETS["tv_frames"],
            f"T = {config.tv_frames:,}, K = 6, median of {config.tv_runs} fit(s) after a warm-up")
    if "bc" in config.benchmarks:
        names = ("bc_sheep", "bc_demos", "bc_eval_episodes", "bc_epochs", "bc_max_steps")
        full = all(getattr(config, n) == getattr(PerformanceConfig, n) for n in names)  # the defaults are the target's
        for encoding, bc in views["bc"].items():
            add(f"behavioural cloning ({encoding}): demonstrations + training + evaluation", bc["total"]["wall_s"],
                "s", TARGETS["bc_s"], "<=", full,
                f"{bc['n_demos']} demonstrations with {bc['n_sheep']} sheep, {bc['epochs']} epochs, "
                f"{bc['eval_episodes']} evaluation episodes, at most {config.bc_max_steps} steps each")
    return rows


def _number(value: float | None, unit: str) -> str:
    if value is None:
        return "n/a"
    if unit == "sheep-steps/s":
        return f"{value:,.0f} {unit}"
    return f"{value:.2f} {unit}"


def sim_figure(sim: dict[str, Any]) -> Any:
    """Sheep-steps per second against N with the 1M target line (left); ms per step against N (right).

    Parameters
    ----------
    sim : dict
        The summary's ``sim`` view.

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib.figure import Figure

    sizes = sim["sizes"]
    figure = Figure(figsize=(10, 4))
    left, right = figure.subplots(1, 2)
    left.plot(sizes, [sim["sheep_steps_per_s"][str(n)] / 1e6 for n in sizes], "o-", label="per wall-clock second")
    left.plot(sizes, [sim["sheep_steps_per_cpu_s"][str(n)] / 1e6 for n in sizes], "s--", label="per CPU second")
    left.axhline(TARGETS["sim_sheep_steps_per_s"] / 1e6, color="tab:red", linestyle=":",
                 label=f"target at N = {TARGETS['sim_n']}: 1M sheep-steps/s")
    left.axvline(TARGETS["sim_n"], color="0.7", linewidth=0.8)
    left.set_xlabel("number of sheep N")
    left.set_ylabel("million sheep-steps per second")
    left.set_title(f"Simulator throughput ({sim['episodes']} episodes batched)")
    left.set_ylim(bottom=0)
    left.legend(loc="best", fontsize=8)
    right.loglog(sizes, [sim["ms_per_step"][str(n)] for n in sizes], "o-", label="wall")
    right.loglog(sizes, [sim["cpu_ms_per_step"][str(n)] for n in sizes], "s--", label="CPU")
    for ax in (left, right):
        ax.set_xscale("log")
        ax.minorticks_off()
        ax.set_xticks(sizes, [str(n) for n in sizes])
    right.set_xlabel("number of sheep N")
    right.set_ylabel("ms per batched step")
    exponent = sim["exponent"]
    right.set_title("Cost per step" + ("" if exponent is None or not math.isfinite(exponent) else f" ~ N^{exponent:.2f}"))
    right.legend(loc="best", fontsize=8)
    figure.tight_layout()
    return figure


def targets_figure(targets: list[dict[str, Any]], fit: dict[str, Any] | None = None) -> Any:
    """One panel per target: the measurement beside the target; and the force-model fits (no target).

    Parameters
    ----------
    targets : list of dict
        The summary's ``targets``.
    fit : dict, optional
        The summary's ``fit`` view: exact, cvxpy and scipy NNLS times.

    Returns
    -------
    matplotlib.figure.Figure
    """
    import textwrap

    from matplotlib.figure import Figure

    panels = len(targets) + (fit is not None)
    figure = Figure(figsize=(3.2 * max(panels, 1), 3.8))
    axes = np.atleast_1d(figure.subplots(1, max(panels, 1)))
    colours = {"MET": "tab:green", "MISSED": "tab:red", "not run": "0.6"}
    for ax, row in zip(axes, targets, strict=False):
        scale, unit = (1e6, "million sheep-steps/s") if row["unit"] == "sheep-steps/s" else (1.0, row["unit"])
        measured = (row["measured"] or 0.0) / scale
        ax.bar([0, 1], [measured, row["target"] / scale], color=[colours[row["verdict"]], "0.75"])
        ax.set_xticks([0, 1], ["measured", f"target ({row['comparison']})"])
        ax.set_ylabel(unit)
        ax.set_title("\n".join(textwrap.wrap(row["name"], 28)), fontsize=8)
        label = row["verdict"] + ("" if row["at_target_size"] else "\n(smaller size)")
        ax.text(0, measured, label, ha="center", va="bottom", fontsize=8)
    if fit is not None:
        ax = axes[len(targets)]
        names = ["exact", "cvxpy", "scipy loop"]
        values = [fit["nnls_exact_ms"], fit["nnls_cvxpy_ms"], fit["scipy_nnls_loop_ms"]]
        ax.bar(range(3), values, color=["tab:blue", "tab:cyan", "0.6"])
        ax.set_xticks(range(3), names)
        ax.set_ylabel("ms")
        ax.set_title(f"thesis-sized NNLS fits\n({fit['n_fits']['specific']} + {fit['n_fits']['shared']}; no target)",
                     fontsize=8)
    figure.tight_layout()
    return figure


def _markdown(summary: dict[str, Any], figures: dict[str, Path]) -> str:
    """``report.md`` from the summary (without the run's times: it is the same for a resumed run)."""
    config = summary["config"]
    lines = ["# Performance of the toolkit's hot paths", ""]
    if config["quick"]:
        lines += ["Quick mode: fewer sizes and repetitions, behavioural cloning at a tiny size; "
                  "rows marked *smaller size* are not comparable with their target.", ""]
    lines += [
        "The thesis reports no run times; the targets come from the project's issues: at least "
        "1,000,000 sheep-steps per second of the simulator at N = 100, at most 1.5 s for one "
        "time-varying (TV) fit with T = 10,000 frames and K = 6 terms, at most 60 s for behavioural "
        "cloning (125 demonstrations with 25 sheep, training, one 125-episode evaluation).",
        "",
        "## Targets",
        "",
        "| target | measured | target | verdict | settings |",
        "|---|---:|---:|---|---|",
    ]
    for row in summary["targets"]:
        size = "" if row["at_target_size"] else " (smaller size)"
        lines.append(f"| {row['name']} | {_number(row['measured'], row['unit'])} | {row['comparison']} "
                     f"{_number(row['target'], row['unit'])} | **{row['verdict']}**{size} | {row['conditions']} |")
    if "targets" in figures:
        lines += ["", f"![measured against the targets]({figures['targets'].name})"]
    sim = summary.get("sim")
    if sim:
        lines += [
            "", "## Simulator", "",
            f"`dogsim.runner.run` under the heuristic dog, {sim['episodes']} episodes batched, the first "
            f"{sim['steps']} steps, median of {sim['runs']} runs (seeds 0, 1, ...); neighbour search: "
            f"{sim['neighbour_search']}.", "",
            "| N | sheep-steps/s | per CPU s | ms per step | pairs per sheep |", "|---:|---:|---:|---:|---:|",
        ]
        for n in sim["sizes"]:
            k = str(n)
            lines.append(f"| {n} | {sim['sheep_steps_per_s'][k]:,.0f} | {sim['sheep_steps_per_cpu_s'][k]:,.0f} | "
                         f"{sim['ms_per_step'][k]:.2f} | {sim['pairs_per_sheep'][k]:.2f} |")
        if len(sim["sizes"]) > 1:
            lines += ["", f"Cost per step grows as N^{fmt(sim['exponent'], 2)} (CPU time N^{fmt(sim['exponent_cpu'], 2)}; "
                          f"N log N over these sizes: N^{fmt(sim['exponent_of_n_log_n'], 2)})."]
        if "sim" in figures:
            lines += ["", f"![simulator throughput]({figures['sim'].name})"]
    fit = summary.get("fit")
    if fit:
        lines += [
            "", "## Force-model fits", "",
            f"Thesis-sized: {fit['instances']} instances x {fit['mares']} mares, {fit['frames_per_instance_mean']:.0f} "
            f"frames on average, {fit['design_rows']} design rows; {fit['n_fits']['specific']} specific + "
            f"{fit['n_fits']['shared']} shared NNLS fits, median of {fit['runs']} run(s). No target.", "",
            "| step | ms | vs scipy | max coefficient difference |", "|---|---:|---:|---:|",
            f"| design matrix | {fit['design_ms']:.1f} | | |",
            f"| NNLS, exact path (default) | {fit['nnls_exact_ms']:.1f} | {fit['ratio_vs_scipy']:.2f}x | "
            f"{fit['max_coef_diff']:.1e} |",
            f"| NNLS, cvxpy + CLARABEL | {fit['nnls_cvxpy_ms']:.1f} | {fit['ratio_vs_scipy_cvxpy']:.2f}x | "
            f"{fit['max_coef_diff_cvxpy']:.1e} |",
            f"| scipy.optimize.nnls loop | {fit['scipy_nnls_loop_ms']:.1f} | 1.00x | |",
            f"| ForceModel.fit (design + fit) | {fit['forcemodel_fit_ms']:.1f} | | |",
        ]
    tv = summary.get("time_varying")
    if tv:
        errors = tv.get("change_point_errors") or []
        found = (f"; distance from each of the {len(errors)} true changes to the nearest detected one: median "
                 f"{np.median(errors):g}, largest {max(errors)} frames") if errors else ""
        lines += [
            "", "## Time-varying fit", "",
            f"`TimeVaryingCoefficients` ({tv['headline']}, fixed weight {fmt(tv['alpha'], 1)}), T = {tv['T']:,} "
            f"frames x 2 rows, K = {tv['K']}: {tv['wall_s']:.2f} s wall, {tv['cpu_s']:.2f} s CPU (median of "
            f"{tv['runs']} after a {tv['warm_up_s']:.2f} s warm-up); {tv['iterations']} iterations, coefficient "
            f"MAE {fmt(tv['coef_mae'])}{found}.",
        ]
    bc = summary.get("bc")
    if bc:
        lines += ["", "## Behavioural cloning", "",
                  "As `dogsim train` and `dogsim evaluate` run it; the heuristic's success on the same "
                  "episodes is not timed.", "",
                  "| encoding | demonstrations (states) | epochs | demonstrations s | training s | evaluation s | "
                  "total s (CPU s) | success (heuristic) |",
                  "|---|---:|---:|---:|---:|---:|---:|---:|"]
        for encoding, r in bc.items():
            s = r["stages"]
            lines.append(
                f"| {encoding} | {r['n_demos']} ({r['n_samples']}) | {r['epochs']} | {s['demonstrations']['wall_s']:.1f} | "
                f"{s['fit']['wall_s']:.1f} | {s['evaluate']['wall_s']:.1f} | {r['total']['wall_s']:.1f} "
                f"({r['total']['cpu_s']:.1f}) | {r['success_rate']:.3f} ({r['heuristic_success_rate']:.3f}) |"
            )
    threads = summary["threads"]
    pools = ", ".join(f"{p['library']} ({p['api']}) {p['threads']}" for p in threads["threadpools"]) or "none"
    env = ", ".join(f"{k}={v}" for k, v in threads["env"].items())
    m = summary["machine"]
    loads = ", ".join(f"{name} {fmt(c['load_average_before'][0], 2)}" for name, c in summary["cells"].items())
    lines += [
        "", "## How it was measured", "",
        "- Threads: every benchmark ran inside `threadpoolctl.threadpool_limits(1)`, one BLAS/OpenMP "
        f"thread; thread pools: {pools}; environment {env}.",
        f"- Machine: {m['platform']}, {m['machine']} ({m['processor'] or 'processor unknown'}), {m['cpus']} CPUs, "
        f"Python {m['python']}.",
        f"- Load average (1 min) before each measurement: {loads}.",
        "- Timings vary with the machine's load: other processes on a shared machine slow the wall "
        "clock (the CPU-time figures less so), and with the machine; a verdict near its line may "
        "flip between runs.",
        "- Every measurement is a cell in `cache/`, keyed by its settings, the thread limit and the "
        "machine: a rerun reuses it (a killed run resumes), a changed setting measures only its "
        "cell again. Delete `cache/` to measure everything again, e.g. after a code change.",
        "", "Regenerate with", "", "```",
        f"python -m studies reproduce --only performance {'--quick' if config['quick'] else '--full'}",
        f"python -m studies.performance report --out results/performance{' --quick' if config['quick'] else ''}",
        "```",
        "",
        "or print single benchmarks with `python -m studies.performance sim|fit|bc|all`.",
        "",
    ]
    return "\n".join(lines)


def headline_rows(summary: dict[str, Any]) -> list[tuple[str, str, str]]:
    """``(quantity, thesis, ours)`` rows for the combined report of ``python -m studies reproduce``.

    Parameters
    ----------
    summary : dict
        The study's summary.

    Returns
    -------
    list of tuple of str
        One row per target: the thesis has no such number, so its column names the target.
    """
    rows = []
    for row in summary["targets"]:
        # a measurement at a smaller size than the target's says nothing about the target
        verdict = row["verdict"] if row["at_target_size"] else "no verdict (smaller size)"
        rows.append((row["name"], f"not in the thesis; target {row['comparison']} {_number(row['target'], row['unit'])}",
                     f"{_number(row['measured'], row['unit'])}: {verdict}"))
    return rows




def run(config: PerformanceConfig | None = None) -> PerformanceResult:
    """Run the benchmarks as a study (cells cached in ``out/cache``) and write its files.

    Files in ``config.out``: ``summary.json`` (settings, machine, thread setting, the targets
    with their measurements and verdicts, a view of every benchmark; the measured times are
    this study's results, so they are kept there under names in ms or ``_s``), ``run.json``
    (the run's own times, which cells came from the cache), ``report.md``, ``targets.png``,
    ``sim_throughput.png`` (with ``sim``) and ``cache/<cell>-<digest>.json`` (one measurement
    each: the benchmark's full result, its thread pools, the load average).

    Parameters
    ----------
    config : PerformanceConfig, optional
        Default: :class:`PerformanceConfig` ().

    Returns
    -------
    PerformanceResult

    Raises
    ------
    ValueError
        A setting out of range (the message names it).
    """
    config, out, clock = start(PerformanceConfig, config)
    cache = out / "cache"  # the cells' files create it
    progress = Progress(config.study, config.verbose, stream="stderr")
    specs = _specs(config)
    config.log(f"{len(specs)} cells ({', '.join(name for name, _ in specs)}), one BLAS thread"
               + (", quick" if config.quick else ""))
    cells = {name: _cell(name, key, cache, progress) for name, key in specs}
    views = _views(config, cells)
    targets = _targets(config, views)
    first_cell = next(iter(cells.values()))
    pools: list[dict[str, Any]] = []
    for c in cells.values():  # every thread pool any benchmark saw, once
        pools += [p for p in c["threads"]["threadpools"] if p not in pools]
    summary: dict[str, Any] = {
        "config": config.record(),
        "targets_source": "the project's issues (the thesis reports no run times)",
        "targets": targets,
        "machine": machine(),
        "threads": {**first_cell["threads"], "threadpools": pools},
        **views,
        "cells": {
            name: {"file": f"cache/{name}-{digest(c['key'])}.json",
                   "threads": [p["threads"] for p in c["threads"]["threadpools"]],
                   "load_average_before": c["load_average_before"]}
            for name, c in cells.items()
        },
        "cached": {name: c["cached"] for name, c in cells.items()},
        "out": str(out),
    }
    figures: dict[str, Path] = {"targets": out / "targets.png"}
    targets_figure(targets, views.get("fit")).savefig(figures["targets"], dpi=110)
    if "sim" in views:
        figures["sim"] = out / "sim_throughput.png"
        sim_figure(views["sim"]).savefig(figures["sim"], dpi=110)
    report = _markdown(summary, figures)
    summary["timings"] = dict(progress.timings)
    summary["seconds"] = seconds = clock()
    for row in targets:
        config.log(f"{row['name']}: {_target_line(row)}" + ("" if row["at_target_size"] else " at a smaller size"))
    return finish(PerformanceResult(config, out, figures=figures, seconds=seconds, cells=cells), summary, report)


def _target_line(row: dict[str, Any]) -> str:
    return (f"{_number(row['measured'], row['unit'])} (target {row['comparison']} "
            f"{_number(row['target'], row['unit'])}) {row['verdict']}")


def _print_targets(result: PerformanceResult) -> None:
    """What ``report`` prints when it is done: each target's line, and where the report is."""
    for row in result.summary["targets"]:
        print(f"{row['name']}: {_target_line(row)}")
    print(f"report: {result.out / 'report.md'}")


#: the study's definition: its command line (``report`` and a subcommand per benchmark) and
#: ``python -m studies reproduce`` entry
STUDY = StudyDefinition(
    PerformanceConfig, run, headline_rows,
    description="Benchmarks of the toolkit's hot paths, and the study of them against their targets.",
    modes=COMMANDS, finish=_print_targets,
    commands=Commands("report", "the study: every benchmark, cached, with summary.json, report.md and figures",
                      metavar="BENCHMARK"),
)
main = STUDY.main
reproduce = STUDY.reproduce


__all__ = [
    "BC_MAX_STEPS",
    "BENCHMARKS",
    "CELL_VERSION",
    "COMMANDS",
    "STUDY",
    "STUDY_BENCHMARKS",
    "TARGETS",
    "TV_RUNS",
    "AllSettings",
    "BCSettings",
    "Benchmark",
    "FitSettings",
    "PerformanceConfig",
    "PerformanceResult",
    "SimSettings",
    "bench_bc",
    "bench_fit",
    "bench_sim",
    "bench_time_varying",
    "headline_rows",
    "machine",
    "main",
    "print_benchmarks",
    "reproduce",
    "run",
    "sim_figure",
    "targets_figure",
]
