"""Benchmarks of the toolkit's hot paths.

::

    python -m studies.performance sim [--json] [--sizes 25 100 400 1000] [--episodes 125]
                                      [--steps 100] [--runs 3] [--blas-threads 1]
    python -m studies.performance fit [--json] [--runs 7] [--tv-frames 10000] [--no-time-varying]
    python -m studies.performance bc [--json] [--encodings thesis relative] [--epochs E]
    python -m studies.performance all [--json]
    python -m studies.performance report [--out results/performance] [--quick] [--quiet]

Each benchmark is an entry of :data:`BENCHMARKS`: ``name -> (configure(parser), run(args) ->
dict, table(dict) -> str)``. ``all`` runs every one of them with its defaults. With ``--json``
the output is one JSON object (``{"sim": {...}}`` for ``all``), else a readable table.

``sim``: the Strömbom simulator as users run it: :func:`dogsim.runner.run` under the heuristic
dog, ``--episodes`` episodes batched, the first ``--steps`` steps of each episode from its
seeded start (episodes that reach the goal earlier stop, and only the sheep-steps actually
simulated are counted). For every flock size N the median of ``--runs`` runs (seeds 0, 1, ...)
of sheep-steps per second (wall clock) is reported, with the rate per second of this process's
CPU time (which other processes on a shared machine do not inflate), the wall time per batched
step, the number of neighbour pairs within r_a per sheep at the end of the runs (the
repulsion's work grows with it), and the log-log slope of the cost per step against N (1 is linear; N log N over
25..1000 has an effective slope of about 1.2).

``fit``: the thesis-sized force-model fits (design matrix, NNLS by the exact path, by cvxpy and
CLARABEL and by a scipy loop, the time-varying fit).

``bc``: behavioural cloning of the dog as ``dogsim train`` and ``dogsim evaluate`` run it, per
encoding: 125 demonstrations with 25 sheep, training, one 125-episode evaluation (the issue's
budget: at most 60 s), with the heuristic's success on the same episodes.

**The study** (``report``, and ``python -m studies reproduce --only performance``, through
:func:`reproduce`): :func:`run` runs the benchmarks above as cells, each inside
``threadpoolctl.threadpool_limits(1)`` (one BLAS/OpenMP thread, always; the thread pools seen
are recorded), and compares them with the targets of the project's issues (:data:`TARGETS`; the
thesis reports no run times): at least 1,000,000 sheep-steps/s at N = 100, at most 1.5 s for the
time-varying fit with T = 10,000 and K = 6, at most 60 s for behavioural cloning. Every cell
(``sim`` per flock size, ``fit``, ``tv``, ``bc`` per encoding) is stored in ``cache/`` under a
digest of its settings, the thread limit and the machine, so a killed run resumes where it
stopped and a changed setting measures only its own cell again.

Full mode runs the benchmarks' defaults (minutes: full-size behavioural cloning alone takes
one to several minutes per encoding). Quick mode (:meth:`PerformanceConfig.effective`, about
25 s, at most about a minute on a loaded 2-core machine) keeps the target sizes where they are
cheap, sim at N = 25 and 100 with 125 episodes and the TV fit at T = 10,000 (one timed fit),
runs one force-model fit, and clones behaviour at a tiny size (first encoding, 5
demonstrations, 5 epochs, 10 evaluation episodes) whose time is not comparable with the 60 s
target; the report marks such rows *smaller size*.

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

import argparse
import json
import math
import os
import platform
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from studies._common import (
    Progress,
    digest,
    fmt,
    json_ready,
    log,
    read_cell,
    write_json_atomically,
    write_summary,
)


def _thread_setting(blas_threads: int | None) -> dict[str, Any]:
    from threadpoolctl import threadpool_info

    return {
        "blas_threads_limit": blas_threads,
        "threadpools": [
            {"api": p.get("user_api"), "library": p.get("internal_api"), "threads": p.get("num_threads")}
            for p in threadpool_info()
        ],
        "env": {k: os.environ.get(k) for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")},
    }


# -- sim ------------------------------------------------------------------------------------


def _configure_sim(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--sizes", type=int, nargs="+", default=[25, 100, 400, 1000], metavar="N")
    parser.add_argument("--episodes", type=int, default=125)
    parser.add_argument("--steps", type=int, default=100, help="steps per episode (default 100)")
    parser.add_argument("--runs", type=int, default=3, help="runs per flock size; the median is reported")


def _loglog_slope(sizes: Sequence[int], costs: Sequence[float]) -> float:
    """Slope of log(cost) against log(N) (NaN for fewer than two sizes)."""
    if len(sizes) < 2:
        return math.nan
    return float(np.polyfit(np.log(np.asarray(sizes, dtype=float)), np.log(np.asarray(costs, dtype=float)), 1)[0])


def _n_log_n_exponent(sizes: Sequence[int]) -> float:
    """The log-log slope that a cost growing as N log N has over ``sizes`` (NaN if undefined)."""
    ns = np.asarray(sizes, dtype=float)
    if len(sizes) < 2 or ns.min() <= 1:
        return math.nan
    return _loglog_slope(sizes, ns * np.log(ns))


def bench_sim(
    sizes: Sequence[int] = (25, 100, 400, 1000),
    episodes: int = 125,
    steps: int = 100,
    runs: int = 3,
    progress: bool = True,
) -> dict[str, Any]:
    """Sheep-steps per second of the batched simulator under the heuristic dog.

    Returns
    -------
    dict
        ``sheep_steps_per_s`` (median per N, keys are str(N)), ``seconds_per_step`` (median
        wall time of one batched step), ``exponent`` (log-log slope of seconds_per_step vs N),
        ``pairs_per_sheep``, the raw ``timings`` and the settings.
    """
    from dogsim.runner import run
    from dogsim.shepherd import HeuristicDog
    from forcefit.neighbours import HAVE_NUMBA, find_pairs

    for name, value in (("episodes", episodes), ("steps", steps), ("runs", runs)):
        if value < 1:
            raise ValueError(f"{name} must be a positive integer, got {value}")
    if not sizes or min(sizes) < 1:
        raise ValueError(f"sizes must be positive integers, got {list(sizes)}")
    run(HeuristicDog(), 10, 2, seed=0, max_steps=3)  # compile / load the kernels first
    rates: dict[str, float] = {}
    cpu_rates: dict[str, float] = {}
    per_step: dict[str, float] = {}
    cpu_per_step: dict[str, float] = {}
    pairs: dict[str, float] = {}
    timings: dict[str, list[dict[str, float]]] = {}
    for n in sizes:
        records = []
        density = []
        for r in range(runs):
            wall, cpu = time.perf_counter(), time.process_time()
            result = run(HeuristicDog(), n, episodes, seed=r, max_steps=steps)
            wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
            sheep_steps = int(result.steps.sum()) * n
            batched_steps = int(result.steps.max())
            records.append(
                {
                    "seed": r,
                    "seconds": wall,
                    "cpu_seconds": cpu,
                    "sheep_steps": sheep_steps,
                    "batched_steps": batched_steps,
                    "sheep_steps_per_s": sheep_steps / wall,
                    "sheep_steps_per_cpu_s": sheep_steps / cpu if cpu > 0 else math.nan,
                }
            )
            final = result.final_state.sheep
            density.append(len(find_pairs(final, result.config.flock.r_a)) / final.shape[0] / n)
        timings[str(n)] = records
        rates[str(n)] = float(np.median([x["sheep_steps_per_s"] for x in records]))
        cpu_rates[str(n)] = float(np.median([x["sheep_steps_per_cpu_s"] for x in records]))
        per_step[str(n)] = float(np.median([x["seconds"] / x["batched_steps"] for x in records]))
        cpu_per_step[str(n)] = float(np.median([x["cpu_seconds"] / x["batched_steps"] for x in records]))
        pairs[str(n)] = float(np.mean(density))
        if progress:
            print(
                f"[sim] N={n}: {rates[str(n)]:,.0f} sheep-steps/s, {per_step[str(n)] * 1e3:.2f} ms per step",
                file=sys.stderr,
                flush=True,
            )
    return {
        "sheep_steps_per_s": rates,
        "sheep_steps_per_cpu_s": cpu_rates,
        "seconds_per_step": per_step,
        "exponent": _loglog_slope(sizes, [per_step[str(n)] for n in sizes]),
        "cpu_seconds_per_step": cpu_per_step,
        "exponent_cpu": _loglog_slope(sizes, [cpu_per_step[str(n)] for n in sizes]),
        "exponent_of_n_log_n": _n_log_n_exponent(sizes),
        "pairs_per_sheep": pairs,
        "episodes": episodes,
        "steps": steps,
        "runs": runs,
        "neighbour_search": "compiled cell list (numba)" if HAVE_NUMBA else "scipy cKDTree / dense",
        "timings": timings,
    }


def _run_sim(args: argparse.Namespace) -> dict[str, Any]:
    return bench_sim(args.sizes, args.episodes, args.steps, args.runs, progress=not args.json)


def _table_sim(result: dict[str, Any]) -> str:
    lines = [
        f"Strömbom simulator under the heuristic dog: {result['episodes']} episodes batched, "
        f"first {result['steps']} steps, median of {result['runs']} runs ({result['neighbour_search']})",
        "",
        f"{'N':>6} {'sheep-steps/s':>15} {'per CPU s':>12} {'ms per step':>12} {'pairs/sheep':>12}",
    ]
    for n, rate in result["sheep_steps_per_s"].items():
        lines.append(
            f"{n:>6} {rate:>15,.0f} {result['sheep_steps_per_cpu_s'][n]:>12,.0f} "
            f"{result['seconds_per_step'][n] * 1e3:>12.2f} {result['pairs_per_sheep'][n]:>12.2f}"
        )
    lines += [
        "",
        f"cost per step grows as N^{result['exponent']:.2f} (CPU time: N^{result['exponent_cpu']:.2f}; "
        f"N log N over these sizes: N^{result['exponent_of_n_log_n']:.2f})",
    ]
    return "\n".join(lines)


# -- fit ------------------------------------------------------------------------------------


def _configure_fit(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--runs", type=int, default=7, help="repetitions; the median is reported")
    parser.add_argument("--tv-frames", type=int, default=10_000, help="T of the time-varying fit")
    parser.add_argument(
        "--no-time-varying", action="store_true", help="skip the time-varying fit (it takes ~10 s)"
    )


def bench_fit(runs: int = 7, tv_frames: int = 10_000, time_varying: bool = True, progress: bool = False) -> dict[str, Any]:
    """The thesis-sized fit: 12 instances x 6 mares (about 435 frames each), 72 specific + 6 shared.

    Times the design matrix (:meth:`forcefit.library.ForceLibrary.design`), the fit phase
    (:func:`forcefit.regressors.solve_many` on the 72 per-mare-per-instance blocks and the 6
    per-mare blocks, default exact path, and the cvxpy/CLARABEL path), against a loop of
    :func:`scipy.optimize.nnls` on the same full matrices, and reports the largest coefficient
    difference; with ``time_varying`` also one :class:`forcefit.regressors.TimeVaryingCoefficients` fit (TV penalty)
    of ``tv_frames`` frames and 6 terms (:func:`studies.time_varying.benchmark_time_varying`).
    """
    from scipy.optimize import nnls

    from forcefit.model import ForceModel
    from forcefit.regressors import NonNegativeLeastSquares, solve_many
    from forcefit.synthetic import harem

    data, truth = harem(seed=0, resting_probability=0.0)
    library = truth.library
    n_frames = [t.n_frames for t in data]

    def median_time(function: Callable[[], Any]) -> tuple[float, Any]:
        times, value = [], None
        for _ in range(runs):
            start = time.perf_counter()
            value = function()
            times.append(time.perf_counter() - start)
        return float(np.median(times)), value

    if progress:
        print("fit: design matrix ...", file=sys.stderr, flush=True)
    design_seconds, design = median_time(lambda: library.design(data))
    blocks = []
    for grouping in ("specific", "shared"):
        _, rows = design.group_rows(grouping)
        blocks.append([(design.X[r], design.y[r]) for r in rows])
    n_fits = [len(b) for b in blocks]
    nnls_auto = NonNegativeLeastSquares()
    nnls_cvxpy = NonNegativeLeastSquares(method="cvxpy")

    def ours(regressor: Any) -> np.ndarray:
        return np.concatenate([solve_many(regressor, b, zero_columns="drop").coef for b in blocks])

    def scipy_loop() -> np.ndarray:
        return np.array([nnls(X, y)[0] for group in blocks for X, y in group])

    if progress:
        print("fit: solves ...", file=sys.stderr, flush=True)
    ours(nnls_cvxpy)  # compile the cvxpy problems once (cached per shape)
    fit_seconds, coef = median_time(lambda: ours(nnls_auto))
    cvxpy_seconds, coef_cvxpy = median_time(lambda: ours(nnls_cvxpy))
    scipy_seconds, coef_scipy = median_time(scipy_loop)
    model_seconds, _ = median_time(lambda: ForceModel(library=library, grouping="specific").fit(data))
    result: dict[str, Any] = {
        "instances": len(data),
        "mares": len(data.followers),
        "frames_per_instance_mean": float(np.mean(n_frames)),
        "design_rows": int(design.n_rows),
        "n_fits": {"specific": n_fits[0], "shared": n_fits[1]},
        "runs": runs,
        "design_seconds": design_seconds,
        "fit_seconds": fit_seconds,
        "fit_seconds_cvxpy": cvxpy_seconds,
        "scipy_seconds": scipy_seconds,
        "ratio_vs_scipy": fit_seconds / scipy_seconds,
        "ratio_vs_scipy_cvxpy": cvxpy_seconds / scipy_seconds,
        "max_coef_diff": float(np.abs(coef - coef_scipy).max()),
        "max_coef_diff_cvxpy": float(np.abs(coef_cvxpy - coef_scipy).max()),
        "forcemodel_fit_seconds": model_seconds,
    }
    if time_varying:
        tv = bench_time_varying(tv_frames, runs=3, progress=progress)
        result["time_varying_seconds"] = float(tv["seconds"])
        result["time_varying"] = tv
    return result


def bench_time_varying(frames: int = 10_000, runs: int = 3, progress: bool = False) -> dict[str, Any]:
    """One :class:`forcefit.regressors.TimeVaryingCoefficients` TV fit of ``frames`` frames and 6 terms.

    The issue's target: at most 1.5 s wall for T = 10,000, K = 6. A warm-up fit, then the median
    of ``runs`` timed fits (:func:`studies.time_varying.benchmark_time_varying`, seed 0, TV
    penalty only).

    Parameters
    ----------
    frames : int, default 10000
        T, frames of two rows each (at least 20).
    runs : int, default 3
        Timed fits after the warm-up.
    progress : bool, default False
        Print a line to stderr first.

    Returns
    -------
    dict
        The result of :func:`~studies.time_varying.benchmark_time_varying`: ``seconds`` (median
        wall time), ``cpu_seconds``, ``compile_seconds``, ``fits``, ...
    """
    if progress:
        print(f"fit: time-varying TV fit, T = {frames} ...", file=sys.stderr, flush=True)
    from studies.time_varying import benchmark_time_varying

    return benchmark_time_varying(T=frames, K=6, seed=0, runs=runs, penalties=("tv",))


def _run_fit(args: argparse.Namespace) -> dict[str, Any]:
    return bench_fit(args.runs, args.tv_frames, not args.no_time_varying, progress=not args.json)


def _table_fit(result: dict[str, Any]) -> str:
    n = result["n_fits"]
    lines = [
        f"Thesis-sized fit: {result['instances']} instances x {result['mares']} mares, "
        f"{result['frames_per_instance_mean']:.0f} frames on average, {result['design_rows']} design rows; "
        f"{n['specific']} specific + {n['shared']} shared NNLS fits, median of {result['runs']} runs",
        "",
        f"  design matrix                {result['design_seconds'] * 1e3:9.1f} ms",
        f"  fit, exact path (default)    {result['fit_seconds'] * 1e3:9.1f} ms   "
        f"{result['ratio_vs_scipy']:.2f}x scipy, max |diff| {result['max_coef_diff']:.1e}",
        f"  fit, cvxpy + CLARABEL        {result['fit_seconds_cvxpy'] * 1e3:9.1f} ms   "
        f"{result['ratio_vs_scipy_cvxpy']:.2f}x scipy, max |diff| {result['max_coef_diff_cvxpy']:.1e}",
        f"  scipy.optimize.nnls loop     {result['scipy_seconds'] * 1e3:9.1f} ms",
        f"  ForceModel.fit (specific)    {result['forcemodel_fit_seconds'] * 1e3:9.1f} ms (design + fit)",
    ]
    if "time_varying_seconds" in result:
        lines.append(
            f"  time-varying TV fit, T = {result['time_varying']['T']}, K = 6: "
            f"{result['time_varying_seconds']:.2f} s wall, "
            f"{result['time_varying'].get('cpu_seconds', float('nan')):.2f} s CPU (target 1.5 s)"
        )
    return "\n".join(lines)


# -- bc -------------------------------------------------------------------------------------


def _configure_bc(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--encodings", nargs="+", default=["thesis", "relative"], help="one run per encoding")
    parser.add_argument("--sheep", type=int, default=25)
    parser.add_argument("--demos", type=int, default=125)
    parser.add_argument("--episodes", type=int, default=125, help="evaluation episodes (default 125)")
    parser.add_argument(
        "--epochs", type=int, default=None, help="training epochs (default: dogsim.bc.DEFAULT_EPOCHS per encoding)"
    )


def bench_bc(
    n_sheep: int = 25,
    n_demos: int = 125,
    eval_episodes: int = 125,
    epochs: int | None = None,
    encoding: str = "thesis",
    seed: int = 0,
    eval_seed: int = 1000,
    max_steps: int = 500,
) -> dict[str, Any]:
    """Behavioural cloning as ``dogsim train`` and ``dogsim evaluate`` run it (issue target: <= 60 s).

    ``n_demos`` demonstrations of the snapped heuristic with ``n_sheep`` sheep (seed ``seed``), a
    :class:`dogsim.bc.BCPolicy` trained on them (``epochs``; default per encoding), one
    evaluation of ``eval_episodes`` episodes of ``eval_seed``; the heuristic's success on the
    same episodes is reported beside the policy's (not timed). The numba neighbour search is
    compiled before the clock starts. Every episode (demonstration or evaluation) lasts at most
    ``max_steps`` steps (the default 500 is the thesis's time limit and the target's setting).

    Returns
    -------
    dict
        Wall and CPU seconds of each stage and in total, success rates, samples, epochs, the
        load average before and after, and the BLAS thread setting.
    """
    from dogsim.bc import BCPolicy
    from dogsim.demos import collect_demonstrations
    from dogsim.evaluate import evaluate

    load_before = os.getloadavg()
    stages: dict[str, dict[str, float]] = {}

    def timed(name: str, function: Callable[[], Any]) -> Any:
        wall, cpu = time.perf_counter(), time.process_time()
        value = function()
        stages[name] = {"wall_s": time.perf_counter() - wall, "cpu_s": time.process_time() - cpu}
        return value

    collect_demonstrations(n_sheep, 1, seed + 1, encoding=encoding, max_steps=5)  # compile outside the clock
    demos = timed(
        "demonstrations",
        lambda: collect_demonstrations(n_sheep, n_demos, seed, encoding=encoding, max_steps=max_steps),
    )
    policy = timed("fit", lambda: BCPolicy(encoding=encoding, max_iter=epochs, random_state=seed).fit(demos))
    result = timed("evaluate", lambda: evaluate(policy, n_sheep, eval_episodes, eval_seed, max_steps))
    heuristic = evaluate("heuristic", n_sheep, eval_episodes, eval_seed, max_steps)
    total = {k: sum(s[k] for s in stages.values()) for k in ("wall_s", "cpu_s")}
    return {
        "n_sheep": n_sheep,
        "n_demos": n_demos,
        "eval_episodes": eval_episodes,
        "max_steps": max_steps,
        "encoding": encoding,
        "epochs": int(policy.n_iter_),
        "n_samples": len(demos),
        "success_rate": result.success_rate,
        "heuristic_success_rate": heuristic.success_rate,
        "stages": stages,
        "total": total,
        "target_s": 60.0,
        "within_target": total["wall_s"] <= 60.0,
        "load_average_before": list(load_before),
        "load_average_after": list(os.getloadavg()),
        "cpu_count": os.cpu_count(),
    }


def _run_bc(args: argparse.Namespace) -> dict[str, Any]:
    runs = {}
    for encoding in args.encodings:
        runs[encoding] = bench_bc(args.sheep, args.demos, args.episodes, args.epochs, encoding)
    return {"runs": runs, **_thread_setting(args.blas_threads)}


def _table_bc(result: dict[str, Any]) -> str:
    lines = []
    for encoding, r in result["runs"].items():
        t = r["total"]
        lines += [
            f"{encoding} encoding: {r['n_demos']} demonstrations with {r['n_sheep']} sheep ({r['n_samples']} states), "
            f"{r['epochs']} epochs, then {r['eval_episodes']} evaluation episodes",
            f"  {'stage':<16}{'wall s':>9}{'cpu s':>9}",
            *(f"  {name:<16}{s['wall_s']:>9.1f}{s['cpu_s']:>9.1f}" for name, s in r["stages"].items()),
            f"  {'total':<16}{t['wall_s']:>9.1f}{t['cpu_s']:>9.1f}   target {r['target_s']:.0f} s wall: "
            f"{'met' if r['within_target'] else 'MISSED'}",
            f"  success {r['success_rate']:.3f}, heuristic {r['heuristic_success_rate']:.3f} on the same episodes; "
            f"load average {r['load_average_before'][0]:.2f} before, {r['load_average_after'][0]:.2f} after",
        ]
    threads = [p["threads"] for p in result["threadpools"]]
    lines.append(f"BLAS/OpenMP threads {threads} (limit {result['blas_threads_limit']})")
    return "\n".join(lines)


# -- the study: python -m studies reproduce --only performance ----------------------------------

#: the study's name: its directory under ``python -m studies reproduce --out`` and its log prefix
NAME = "performance"
#: bumped when a cell's record changes, so that older cells are measured again
CELL_VERSION = 1
#: the study's benchmarks, in the order they run: ``fit`` is :func:`bench_fit` without its
#: time-varying part, which is the separate cell ``tv`` (:func:`bench_time_varying`)
STUDY_BENCHMARKS = ("sim", "fit", "tv", "bc")
#: the targets of the project's issues (the thesis reports no run times): sheep-steps per second
#: of the simulator at N = 100, wall seconds of one time-varying fit with T = 10,000 and K = 6,
#: wall seconds of behavioural cloning (demonstrations, training, one evaluation)
TARGETS = {"sim_sheep_steps_per_s": 1_000_000.0, "sim_n": 100, "tv_s": 1.5, "tv_frames": 10_000, "bc_s": 60.0}


def _positive_int(name: str, value: Any, minimum: int = 1) -> None:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")


@dataclass(frozen=True)
class PerformanceConfig:
    """Settings of the performance study; the defaults are those of the benchmarks' own CLI.

    Parameters
    ----------
    out : str or Path, default "results/performance"
        Directory for the report, figures, summary and ``cache/`` (created).
    benchmarks : tuple of str, default ("sim", "fit", "tv", "bc")
        The benchmarks to run (:data:`STUDY_BENCHMARKS`).
    sim_sizes : tuple of int, default (25, 100, 400, 1000)
        Flock sizes of :func:`bench_sim`, one cell each.
    sim_episodes, sim_steps, sim_runs : int, default 125, 100, 3
        Episodes batched, steps per episode, runs per size (the median is reported).
    fit_runs : int, default 7
        Repetitions of :func:`bench_fit` (thesis-sized force-model fits; median).
    tv_frames : int, default 10000
        T of :func:`bench_time_varying` (at least 20; the target is for 10,000).
    tv_runs : int, default 3
        Timed time-varying fits after the warm-up (median).
    bc_encodings : tuple of str, default ("thesis", "relative")
        One :func:`bench_bc` cell per encoding.
    bc_sheep, bc_demos, bc_eval_episodes : int, default 25, 125, 125
    bc_epochs : int or None, default None
        Training epochs; None: :data:`dogsim.bc.DEFAULT_EPOCHS` of the encoding.
    bc_max_steps : int, default 500
        Time limit of every demonstration and evaluation episode (the target's is 500).
    quick : bool, default False
        Smaller settings (see :meth:`effective`), at most about a minute in all.
    verbose : bool, default True
        Report progress.
    """

    out: str | Path = "results/performance"
    benchmarks: tuple[str, ...] = STUDY_BENCHMARKS
    sim_sizes: tuple[int, ...] = (25, 100, 400, 1000)
    sim_episodes: int = 125
    sim_steps: int = 100
    sim_runs: int = 3
    fit_runs: int = 7
    tv_frames: int = 10_000
    tv_runs: int = 3
    bc_encodings: tuple[str, ...] = ("thesis", "relative")
    bc_sheep: int = 25
    bc_demos: int = 125
    bc_eval_episodes: int = 125
    bc_epochs: int | None = None
    bc_max_steps: int = 500
    quick: bool = False
    verbose: bool = True

    def effective(self) -> PerformanceConfig:
        """The settings actually run, checked; with ``quick``, the smaller ones.

        Quick mode keeps what makes a target comparable and cuts what costs time: the flock
        sizes up to 100 (N = 100 is the target's, at the same 125 episodes and 100 steps; about
        5 s), one timed force-model fit (about 4 s), one timed time-varying fit still at
        T = 10,000 (warm-up plus one fit, about 7 s: the target's own size is affordable), and
        behavioural cloning for the first encoding only with at most 5 demonstrations, 10
        evaluation episodes and 5 epochs (about 4 s). Full-size cloning takes minutes (the thesis
        encoding trains 80 epochs on ~25,000 states), so in quick mode it is a smoke test of the
        pipeline whose time is not comparable with the 60 s target, and the report says so.
        The function is idempotent.
        """
        self.validate()
        if not self.quick:
            return self
        small = tuple(n for n in self.sim_sizes if n <= TARGETS["sim_n"]) or (min(self.sim_sizes),)
        return replace(
            self,
            sim_sizes=small,
            fit_runs=min(self.fit_runs, 1),
            tv_runs=min(self.tv_runs, 1),
            bc_encodings=self.bc_encodings[:1],
            bc_demos=min(self.bc_demos, 5),
            bc_eval_episodes=min(self.bc_eval_episodes, 10),
            bc_epochs=min(self.bc_epochs or 5, 5),
        )

    def validate(self) -> None:
        """Raise ValueError naming the setting that is out of range."""
        if isinstance(self.benchmarks, str) or not self.benchmarks or not set(self.benchmarks) <= set(STUDY_BENCHMARKS):
            raise ValueError(f"benchmarks must be a non-empty subset of {STUDY_BENCHMARKS}, got {self.benchmarks!r}")
        if isinstance(self.sim_sizes, str | int) or not self.sim_sizes:
            raise ValueError(f"sim_sizes must be a non-empty sequence of positive integers, got {self.sim_sizes!r}")
        for n in self.sim_sizes:
            _positive_int("sim_sizes", n)
        if len(set(self.sim_sizes)) != len(self.sim_sizes):
            raise ValueError(f"sim_sizes must not repeat a size, got {self.sim_sizes!r}")
        for name in ("sim_episodes", "sim_steps", "sim_runs", "fit_runs", "tv_runs", "bc_sheep", "bc_demos",
                     "bc_eval_episodes", "bc_max_steps"):
            _positive_int(name, getattr(self, name))
        _positive_int("tv_frames", self.tv_frames, 20)
        if self.bc_epochs is not None:
            _positive_int("bc_epochs", self.bc_epochs)
        if isinstance(self.bc_encodings, str) or ("bc" in self.benchmarks and not self.bc_encodings):
            raise ValueError(f"bc_encodings must be a non-empty sequence of encoding names, got {self.bc_encodings!r}")
        from dogsim.encodings import get_encoding

        for encoding in self.bc_encodings:
            try:
                get_encoding(encoding)
            except (KeyError, ValueError) as error:
                raise ValueError(f"bc_encodings: unknown encoding {encoding!r} ({error})") from None

    def settings(self) -> dict[str, Any]:
        """The measured settings as a JSON-ready dict (without ``out`` and ``verbose``)."""
        return {k: json_ready(v) for k, v in asdict(self).items() if k not in ("out", "verbose")}


@dataclass
class PerformanceResult:
    """What :func:`run` produced.

    Attributes
    ----------
    config : PerformanceConfig
        The settings run (``quick`` applied).
    out : Path
        The study's directory.
    summary : dict
        JSON-ready; ``summary.json`` is it without the run's facts (``run.json``).
    seconds : float
        Wall time of the run.
    cells : dict of str to dict
        Cell name -> its record (``measurement``, ``threads``, ``cached``, ...).
    figures : dict of str to Path
    """

    config: PerformanceConfig
    out: Path
    summary: dict[str, Any] = field(default_factory=dict)
    seconds: float = 0.0
    cells: dict[str, dict[str, Any]] = field(default_factory=dict)
    figures: dict[str, Path] = field(default_factory=dict)


def machine() -> dict[str, Any]:
    """Platform, processor, CPU count and Python version of this machine (part of every cell's key).

    Returns
    -------
    dict
        ``platform``, ``machine``, ``processor``, ``cpus``, ``python``.
    """
    return {
        "platform": platform.platform(),
        "machine": platform.machine(),
        "processor": platform.processor(),
        "cpus": os.cpu_count(),
        "python": platform.python_version(),
    }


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
                                                 **common}))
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
            threads = _thread_setting(1)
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
            "ms_per_step": ms,
            "cpu_ms_per_step": cpu_ms,
            "pairs_per_sheep": per_n("pairs_per_sheep"),
            "exponent": _loglog_slope(sizes, [ms[str(n)] for n in sizes]),
            "exponent_cpu": _loglog_slope(sizes, [cpu_ms[str(n)] for n in sizes]),
            "exponent_of_n_log_n": _n_log_n_exponent(sizes),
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
        at_size = config.sim_episodes == 125 and config.sim_steps == 100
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
        settings = (config.bc_sheep, config.bc_demos, config.bc_eval_episodes, config.bc_epochs, config.bc_max_steps)
        full = settings == (25, 125, 125, None, 500)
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
    started = time.perf_counter()
    config = (PerformanceConfig() if config is None else config).effective()
    out = Path(config.out)
    cache = out / "cache"
    cache.mkdir(parents=True, exist_ok=True)
    progress = Progress(NAME, config.verbose, stream="stderr")
    specs = _specs(config)
    log(NAME, config.verbose, f"{len(specs)} cells ({', '.join(name for name, _ in specs)}), one BLAS thread"
                              + (", quick" if config.quick else ""))
    cells = {name: _cell(name, key, cache, progress) for name, key in specs}
    views = _views(config, cells)
    targets = _targets(config, views)
    first = next(iter(cells.values()))
    pools: list[dict[str, Any]] = []
    for c in cells.values():  # every thread pool any benchmark saw, once
        pools += [p for p in c["threads"]["threadpools"] if p not in pools]
    summary: dict[str, Any] = {
        "config": config.settings(),
        "targets_source": "the project's issues (the thesis reports no run times)",
        "targets": targets,
        "machine": machine(),
        "threads": {**first["threads"], "threadpools": pools},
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
    (out / "report.md").write_text(_markdown(summary, figures))
    seconds = time.perf_counter() - started
    summary["timings"] = dict(progress.timings)
    summary["seconds"] = seconds
    write_summary(out, summary)
    for row in targets:
        log(NAME, config.verbose, f"{row['name']}: {_number(row['measured'], row['unit'])} "
                                  f"(target {row['comparison']} {_number(row['target'], row['unit'])}) {row['verdict']}"
                                  + ("" if row["at_target_size"] else " at a smaller size"))
    log(NAME, config.verbose, f"done in {seconds:.1f} s; files in {out}")
    return PerformanceResult(config, out, summary, seconds, cells, figures)


def reproduce(out: Path, quick: bool = False, n_jobs: int = 1, verbose: bool = True) -> PerformanceResult:
    """The study as ``python -m studies reproduce`` runs it, into ``out / "performance"``.

    Full mode runs the benchmarks' defaults (:class:`PerformanceConfig`: sim at N = 25, 100,
    400, 1000 with 125 episodes, 100 steps, 3 runs; 7 force-model fits; the TV fit at
    T = 10,000, 3 runs; behavioural cloning per encoding at 125 demonstrations, 25 sheep, 125
    evaluation episodes), several minutes; quick mode the smaller settings of
    :meth:`PerformanceConfig.effective` (about 25 s on an idle 2-core machine, at most about a
    minute).

    Parameters
    ----------
    out : Path
        The parent directory; the study writes into ``out / "performance"``.
    quick : bool, default False
    n_jobs : int, default 1
        Accepted for the common interface and checked, but the benchmarks always run one at a
        time: timings taken side by side would measure each other.
    verbose : bool, default True
        Report progress.

    Returns
    -------
    PerformanceResult
    """
    if isinstance(n_jobs, bool) or not isinstance(n_jobs, int) or n_jobs == 0:
        raise ValueError(f"n_jobs must be a non-zero integer, got {n_jobs!r}")
    return run(PerformanceConfig(out=Path(out) / NAME, quick=quick, verbose=verbose))


#: benchmark name -> (configure(parser), run(args) -> dict, table(dict) -> str)
BENCHMARKS: dict[
    str,
    tuple[Callable[[argparse.ArgumentParser], None], Callable[[argparse.Namespace], dict[str, Any]], Callable[[dict[str, Any]], str]],
] = {
    "sim": (_configure_sim, _run_sim, _table_sim),
    "fit": (_configure_fit, _run_fit, _table_fit),
    "bc": (_configure_bc, _run_bc, _table_bc),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m studies.performance", description="Benchmarks.")
    commands = parser.add_subparsers(dest="command", metavar="BENCHMARK", required=True)
    for name, (configure, _, _) in BENCHMARKS.items():
        sub = commands.add_parser(name, help=f"the {name} benchmark")
        configure(sub)
        _common(sub)
    _common(commands.add_parser("all", help="every benchmark with its defaults"))
    report = commands.add_parser(
        "report", help="the study: every benchmark, cached, with summary.json, report.md and figures"
    )
    report.add_argument("--out", default="results/performance", metavar="DIR",
                        help="the study's directory (default results/performance)")
    report.add_argument("--quick", action="store_true", help="smaller settings, about a minute")
    report.add_argument("--quiet", action="store_true", help="do not report progress")
    return parser


def _common(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument(
        "--blas-threads", type=int, default=1,
        help="limit BLAS/OpenMP thread pools to this many threads (default 1; 0: no limit)",
    )


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command == "report":
        try:
            result = run(PerformanceConfig(out=args.out, quick=args.quick, verbose=not args.quiet))
        except ValueError as error:
            print(f"studies.performance report: error: {error}", file=sys.stderr)
            return 2
        for row in result.summary["targets"]:
            print(f"{row['name']}: {_number(row['measured'], row['unit'])} (target {row['comparison']} "
                  f"{_number(row['target'], row['unit'])}) {row['verdict']}")
        print(f"report: {result.out / 'report.md'}")
        return 0
    from threadpoolctl import threadpool_limits

    limit = args.blas_threads if args.blas_threads > 0 else None
    names = list(BENCHMARKS) if args.command == "all" else [args.command]
    outputs: dict[str, dict[str, Any]] = {}
    with threadpool_limits(limits=limit):
        for name in names:
            configure, run_benchmark, _ = BENCHMARKS[name]
            if args.command == "all":  # defaults of the benchmark's own options
                sub = argparse.ArgumentParser()
                configure(sub)
                bench_args = sub.parse_args([])
                bench_args.json = args.json
            else:
                bench_args = args
            try:
                result = run_benchmark(bench_args)
            except ValueError as error:
                print(f"studies.performance {name}: error: {error}", file=sys.stderr)
                return 2
            result["threads"] = _thread_setting(limit)
            result["machine"] = {"cpus": os.cpu_count(), "processor": platform.processor(), "python": platform.python_version()}
            outputs[name] = result
    if args.json:
        print(json.dumps(outputs if args.command == "all" else outputs[args.command]))
    else:
        for name, result in outputs.items():
            print(BENCHMARKS[name][2](result))
            threads = result["threads"]
            print(f"threads: BLAS limit {threads['blas_threads_limit']}, environment {threads['env']}")
            print()
    return 0


__all__ = [
    "BENCHMARKS",
    "STUDY_BENCHMARKS",
    "TARGETS",
    "PerformanceConfig",
    "PerformanceResult",
    "bench_bc",
    "bench_fit",
    "bench_sim",
    "bench_time_varying",
    "build_parser",
    "headline_rows",
    "machine",
    "main",
    "reproduce",
    "run",
    "sim_figure",
    "targets_figure",
]

if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
