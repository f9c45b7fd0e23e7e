"""The benchmarks of the toolkit's hot paths, and their commands (``python -m studies.performance sim|fit|bc|all``).

Each benchmark is an entry of :data:`BENCHMARKS` (its settings, ``run(settings) -> dict``, its
table) and a subcommand of the same name with the options of its settings (:class:`SimSettings`,
:class:`FitSettings`, :class:`BCSettings`); ``all`` runs every one of them with its defaults.
With ``--json`` the output is one JSON object (``{"sim": {...}}`` for ``all``), else a readable
table.

``sim`` (:func:`bench_sim`): the Strömbom simulator as users run it: :func:`dogsim.runner.run`
under the heuristic dog, with the fused engine (:mod:`dogsim.fused`) and, alternating with it
run by run, the reference step (``speedup_vs_reference``), ``--episodes`` episodes batched, the first ``--steps`` steps of each
episode from its seeded start (episodes that reach the goal earlier stop, and only the
sheep-steps actually simulated are counted). For every flock size N the median of ``--runs``
runs (seeds 0, 1, ...) of sheep-steps per second (wall clock) is reported, with the rate per
second of this process's CPU time (which other processes on a shared machine do not inflate),
the wall time per batched step, the number of neighbour pairs within r_a per sheep at the end of
the runs (the repulsion's work grows with it), and the log-log slope of the cost per step
against N (1 is linear; the slope a cost growing as N log N has over the same sizes beside it).

``fit`` (:func:`bench_fit`): the thesis-sized force-model fits (design matrix, NNLS by the
exact path, by cvxpy and CLARABEL and by a scipy loop, the time-varying fit of
:func:`bench_time_varying`).

``bc`` (:func:`bench_bc`): behavioural cloning of the dog as ``dogsim train`` and ``dogsim
evaluate`` run it, per encoding: 125 demonstrations with 25 sheep, training, one 125-episode
evaluation (the issue's budget: at most 60 s), with the heuristic's success on the same
episodes.

The packages each benchmark times are imported inside it, so that the study
(:mod:`studies.performance`) can load them before it limits the thread pools.
"""

from __future__ import annotations

import json
import math
import os
import platform
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from studies._common import (
    Check,
    Mode,
    check_settings,
    integer_at_least,
    non_negative_int,
    optional,
    positive_int,
    positive_ints,
    sequence_of,
    setting,
)


def thread_setting(blas_threads: int | None) -> dict[str, Any]:
    """The thread limit ``blas_threads``, the thread pools loaded (threadpoolctl) and the thread variables."""
    from threadpoolctl import threadpool_info

    return {
        "blas_threads_limit": blas_threads,
        "threadpools": [
            {"api": p.get("user_api"), "library": p.get("internal_api"), "threads": p.get("num_threads")}
            for p in threadpool_info()
        ],
        "env": {k: os.environ.get(k) for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")},
    }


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


# -- the benchmarks' settings: the options of their subcommands --------------------------------


def _json_setting() -> Any:
    return setting(False, option="--json", help="print one JSON object")


def _threads_setting() -> Any:
    return setting(1, check=non_negative_int,
                   help="limit BLAS/OpenMP thread pools to this many threads (default 1; 0: no limit)")


def _is_encoding(name: Any) -> bool:
    from dogsim.encodings import get_encoding

    try:
        get_encoding(name)
    except (KeyError, TypeError, ValueError):
        return False
    return True


#: the checker of behavioural-cloning encodings (names of ``dogsim.encodings``)
encodings_check = sequence_of(Check("an encoding name", _is_encoding), empty=True)


@dataclass(frozen=True)
class SimSettings:
    """Settings of ``python -m studies.performance sim`` (:func:`bench_sim`)."""

    sizes: tuple[int, ...] = setting((25, 100, 400, 1000, 2000), metavar="N", check=positive_ints, help="flock sizes N")
    episodes: int = setting(125, check=positive_int, help="episodes batched")
    steps: int = setting(100, check=positive_int, help="steps per episode")
    runs: int = setting(3, check=positive_int, help="runs per flock size; the median is reported")
    as_json: bool = _json_setting()
    blas_threads: int = _threads_setting()


@dataclass(frozen=True)
class FitSettings:
    """Settings of ``python -m studies.performance fit`` (:func:`bench_fit`)."""

    runs: int = setting(7, check=positive_int, help="repetitions; the median is reported")
    tv_frames: int = setting(10_000, check=integer_at_least(20), help="T of the time-varying fit")
    time_varying: bool = setting(True, help="skip the time-varying fit")
    as_json: bool = _json_setting()
    blas_threads: int = _threads_setting()


@dataclass(frozen=True)
class BCSettings:
    """Settings of ``python -m studies.performance bc`` (:func:`bench_bc`, one run per encoding)."""

    encodings: tuple[str, ...] = setting(("thesis", "relative"), check=encodings_check, help="one run per encoding")
    sheep: int = setting(25, check=positive_int, help="sheep of every episode")
    demos: int = setting(125, check=positive_int, help="demonstrations")
    episodes: int = setting(125, check=positive_int, help="evaluation episodes")
    epochs: int | None = setting(None, check=optional(positive_int),
                                 help="training epochs (default: dogsim.bc.DEFAULT_EPOCHS per encoding)")
    previous: bool = setting(True, help="skip training the previous defaults (PREVIOUS_TRAINING) in the same run")
    success_sizes: tuple[int, ...] = setting((25, 70, 100), check=sequence_of(positive_int, empty=True), nargs="*",
                                             help="flock sizes of the success comparison (not timed)")
    curve_every: int = setting(0, check=non_negative_int, metavar="K",
                               help="also train the current training again, evaluated every K epochs at the "
                                    "success sizes (not timed; 0: no curve)")
    as_json: bool = _json_setting()
    blas_threads: int = _threads_setting()


@dataclass(frozen=True)
class AllSettings:
    """Settings of ``python -m studies.performance all``: every benchmark with its defaults."""

    as_json: bool = _json_setting()
    blas_threads: int = _threads_setting()


#: the targets of the project's issues (the thesis reports no run times): sheep-steps per second
#: of the simulator at N = 100, wall seconds of one time-varying fit with T = 10,000 and K = 6,
#: wall seconds of behavioural cloning (demonstrations, training, one evaluation)
TARGETS = {"sim_sheep_steps_per_s": 1_000_000.0, "sim_n": 100, "tv_s": 1.5, "tv_frames": 10_000, "bc_s": 60.0}
#: timed fits of the time-varying benchmark after its warm-up
TV_RUNS = 3
#: the time limit of every behavioural-cloning episode, demonstration or evaluation (the thesis's)
BC_MAX_STEPS = 500
#: the training of :class:`dogsim.bc.BCPolicy` before issue 16 made it faster, per encoding: the
#: ``bc`` benchmark trains it too, in the same run, and reports the ratio of the times
PREVIOUS_TRAINING: dict[str, dict[str, Any]] = {
    "thesis": {"max_iter": 80, "lr_schedule": "constant", "learning_rate_init": 1e-3, "batch_size": 200,
               "early_stopping": False, "trainer": "sklearn"},
    "relative": {"max_iter": 20, "lr_schedule": "constant", "learning_rate_init": 1e-3, "batch_size": 200,
                 "early_stopping": False, "trainer": "sklearn"},
}


# -- sim ------------------------------------------------------------------------------------
def loglog_slope(sizes: Sequence[int], costs: Sequence[float]) -> float:
    """Slope of log(cost) against log(N) (NaN for fewer than two sizes)."""
    if len(sizes) < 2:
        return math.nan
    return float(np.polyfit(np.log(np.asarray(sizes, dtype=float)), np.log(np.asarray(costs, dtype=float)), 1)[0])


def n_log_n_exponent(sizes: Sequence[int]) -> float:
    """The log-log slope that a cost growing as N log N has over ``sizes`` (NaN if undefined)."""
    ns = np.asarray(sizes, dtype=float)
    if len(sizes) < 2 or ns.min() <= 1:
        return math.nan
    return loglog_slope(sizes, ns * np.log(ns))


def bench_sim(
    sizes: Sequence[int] = SimSettings.sizes,
    episodes: int = SimSettings.episodes,
    steps: int = SimSettings.steps,
    runs: int = SimSettings.runs,
    progress: bool = True,
) -> dict[str, Any]:
    """Sheep-steps per second of the batched simulator under the heuristic dog, fused and reference.

    Every run (seed r) is made twice in a row, with the fused engine (:mod:`dogsim.fused`, what
    :func:`dogsim.runner.run` uses by default) and with the reference step (the forcefit terms,
    ``engine="reference"``), so that the ratio of the two is measured under the same load even
    on a shared machine; the two must take the same steps (``same_steps``).

    Returns
    -------
    dict
        ``sheep_steps_per_s`` (fused, median per N, keys are str(N)), ``reference_sheep_steps_per_s``,
        ``speedup_vs_reference`` (median over the runs of fused rate / reference rate of the same
        seed), ``seconds_per_step`` (median wall time of one batched step, fused), ``exponent``
        (log-log slope of seconds_per_step vs N), ``pairs_per_sheep``, ``fused_threads`` and ``cores``,
        the raw ``timings`` and the settings.
    """
    from dogsim.fused import available_cores, get_threads
    from dogsim.runner import run
    from dogsim.shepherd import HeuristicDog
    from forcefit.neighbours import HAVE_NUMBA, find_pairs

    check_settings(SimSettings(tuple(sizes), episodes, steps, runs))
    for engine in ("fused", "reference"):  # compile / load the kernels first
        run(HeuristicDog(), 10, 2, seed=0, max_steps=3, engine=engine)
    rates: dict[str, float] = {}
    reference_rates: dict[str, float] = {}
    speedups: dict[str, float] = {}
    cpu_rates: dict[str, float] = {}
    per_step: dict[str, float] = {}
    cpu_per_step: dict[str, float] = {}
    pairs: dict[str, float] = {}
    same: dict[str, bool] = {}
    timings: dict[str, list[dict[str, float]]] = {}
    for n in sizes:
        records = []
        density = []
        for r in range(runs):
            record: dict[str, Any] = {"seed": r}
            results = {}
            for engine in ("fused", "reference"):
                wall, cpu = time.perf_counter(), time.process_time()
                result = run(HeuristicDog(), n, episodes, seed=r, max_steps=steps, engine=engine)
                wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
                results[engine] = result
                sheep_steps = int(result.steps.sum()) * n
                prefix = "" if engine == "fused" else "reference_"
                record.update({
                    f"{prefix}seconds": wall,
                    f"{prefix}cpu_seconds": cpu,
                    f"{prefix}sheep_steps_per_s": sheep_steps / wall,
                    f"{prefix}sheep_steps_per_cpu_s": sheep_steps / cpu if cpu > 0 else math.nan,
                })
                record["sheep_steps"] = sheep_steps
                record["batched_steps"] = int(result.steps.max())
            record["speedup_vs_reference"] = record["sheep_steps_per_s"] / record["reference_sheep_steps_per_s"]
            record["same_steps"] = bool(np.array_equal(results["fused"].steps, results["reference"].steps))
            records.append(record)
            final = results["fused"].final_state.sheep
            density.append(len(find_pairs(final, results["fused"].config.flock.r_a)) / final.shape[0] / n)
        key = str(n)
        timings[key] = records
        rates[key] = float(np.median([x["sheep_steps_per_s"] for x in records]))
        reference_rates[key] = float(np.median([x["reference_sheep_steps_per_s"] for x in records]))
        speedups[key] = float(np.median([x["speedup_vs_reference"] for x in records]))
        cpu_rates[key] = float(np.median([x["sheep_steps_per_cpu_s"] for x in records]))
        per_step[key] = float(np.median([x["seconds"] / x["batched_steps"] for x in records]))
        cpu_per_step[key] = float(np.median([x["cpu_seconds"] / x["batched_steps"] for x in records]))
        pairs[key] = float(np.mean(density))
        same[key] = all(x["same_steps"] for x in records)
        if progress:
            print(
                f"[sim] N={n}: {rates[key]:,.0f} sheep-steps/s fused, {reference_rates[key]:,.0f} reference, "
                f"speedup {speedups[key]:.2f}, {per_step[key] * 1e3:.2f} ms per step",
                file=sys.stderr,
                flush=True,
            )
    return {
        "sheep_steps_per_s": rates,
        "reference_sheep_steps_per_s": reference_rates,
        "speedup_vs_reference": speedups,
        "same_steps": same,
        "sheep_steps_per_cpu_s": cpu_rates,
        "seconds_per_step": per_step,
        "exponent": loglog_slope(sizes, [per_step[str(n)] for n in sizes]),
        "cpu_seconds_per_step": cpu_per_step,
        "exponent_cpu": loglog_slope(sizes, [cpu_per_step[str(n)] for n in sizes]),
        "exponent_of_n_log_n": n_log_n_exponent(sizes),
        "pairs_per_sheep": pairs,
        "episodes": episodes,
        "steps": steps,
        "runs": runs,
        "fused_threads": get_threads(),
        "cores": available_cores(),
        "engine": "fused (dogsim.fused, numba) against the reference step (forcefit terms)",
        "neighbour_search": "compiled cell list (numba)" if HAVE_NUMBA else "scipy cKDTree / dense",
        "timings": timings,
    }


def _table_sim(result: dict[str, Any]) -> str:
    lines = [
        f"Strömbom simulator under the heuristic dog: {result['episodes']} episodes batched, "
        f"first {result['steps']} steps, median of {result['runs']} runs, fused engine on "
        f"{result.get('fused_threads', 1)} threads ({result.get('cores', 1)} cores) against the reference step",
        "",
        f"{'N':>6} {'sheep-steps/s':>15} {'reference':>12} {'speedup':>8} {'per CPU s':>12} {'ms per step':>12} "
        f"{'pairs/sheep':>12}",
    ]
    for n, rate in result["sheep_steps_per_s"].items():
        lines.append(
            f"{n:>6} {rate:>15,.0f} {result['reference_sheep_steps_per_s'][n]:>12,.0f} "
            f"{result['speedup_vs_reference'][n]:>8.2f} {result['sheep_steps_per_cpu_s'][n]:>12,.0f} "
            f"{result['seconds_per_step'][n] * 1e3:>12.2f} {result['pairs_per_sheep'][n]:>12.2f}"
        )
    lines += [
        "",
        f"cost per step grows as N^{result['exponent']:.2f} (CPU time: N^{result['exponent_cpu']:.2f}; "
        f"N log N over these sizes: N^{result['exponent_of_n_log_n']:.2f})",
        "fused and reference took the same steps: "
        + ("yes" if all(result["same_steps"].values()) else f"NO {result['same_steps']}"),
    ]
    return "\n".join(lines)


def bench_fit(
    runs: int = FitSettings.runs, tv_frames: int = FitSettings.tv_frames, time_varying: bool = True, progress: bool = False
) -> dict[str, Any]:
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

    check_settings(FitSettings(runs, tv_frames))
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
        tv = bench_time_varying(tv_frames, progress=progress)
        result["time_varying_seconds"] = float(tv["seconds"])
        result["time_varying"] = tv
    return result


def bench_time_varying(frames: int = FitSettings.tv_frames, runs: int = TV_RUNS, progress: bool = False) -> dict[str, Any]:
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
            f"{result['time_varying'].get('cpu_seconds', float('nan')):.2f} s CPU (target {TARGETS['tv_s']:g} s)"
        )
    return "\n".join(lines)




# -- bc -------------------------------------------------------------------------------------


def bench_bc(
    n_sheep: int = BCSettings.sheep,
    n_demos: int = BCSettings.demos,
    eval_episodes: int = BCSettings.episodes,
    epochs: int | None = BCSettings.epochs,
    encoding: str = "thesis",
    seed: int = 0,
    eval_seed: int = 1000,
    max_steps: int = BC_MAX_STEPS,
    previous: bool = False,
    success_sizes: Sequence[int] = (),
    curve_every: int = 0,
) -> dict[str, Any]:
    """Behavioural cloning as ``dogsim train`` and ``dogsim evaluate`` run it (issue target: <= 60 s).

    ``n_demos`` demonstrations of the snapped heuristic with ``n_sheep`` sheep (seed ``seed``), a
    :class:`dogsim.bc.BCPolicy` trained on them (``epochs``; default per encoding), one
    evaluation of ``eval_episodes`` episodes of ``eval_seed``; the heuristic's success on the
    same episodes is reported beside the policy's (not timed). The numba neighbour search is
    compiled before the clock starts. Every episode (demonstration or evaluation) lasts at most
    ``max_steps`` steps (the default 500 is the thesis's time limit and the target's setting).

    With ``previous``, the training of :data:`PREVIOUS_TRAINING` (the defaults before the faster
    training) runs too, on the same demonstrations, after the current one, with its own evaluation,
    and ``speedup_vs_previous`` is the ratio of the two totals (demonstrations + training +
    evaluation). ``success_sizes``: both policies' success (and the heuristic's) on
    ``eval_episodes`` episodes with each of these flock sizes (not timed). ``curve_every`` K > 0:
    the current training once more on the same demonstrations, K epochs at a time
    (``warm_start``: the same epochs as the timed fit), the dog evaluated after each K epochs at
    ``success_sizes`` (``n_sheep`` if empty), under ``"epoch_curve"`` (not timed).

    Returns
    -------
    dict
        Wall and CPU seconds of each stage and in total, success rates, samples, epochs, the
        load average before and after, and the BLAS thread setting; with ``previous`` the same
        for the previous training under ``"previous"``, and ``speedup_vs_previous``.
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
    extra: dict[str, Any] = {}
    if previous:
        ours = stages
        stages = {"demonstrations": ours["demonstrations"]}
        settings = PREVIOUS_TRAINING[encoding]
        old = timed("fit", lambda: BCPolicy(encoding=encoding, random_state=seed, **settings).fit(demos))
        old_result = timed("evaluate", lambda: evaluate(old, n_sheep, eval_episodes, eval_seed, max_steps))
        old_total = {k: sum(s[k] for s in stages.values()) for k in ("wall_s", "cpu_s")}
        extra["previous"] = {"settings": settings, "epochs": int(old.n_iter_), "stages": stages, "total": old_total,
                             "success_rate": old_result.success_rate}
        extra["speedup_vs_previous"] = old_total["wall_s"] / total["wall_s"]
        extra["cpu_speedup_vs_previous"] = old_total["cpu_s"] / total["cpu_s"]
        stages = ours
    if success_sizes:
        dogs = {"current": policy, "heuristic": "heuristic"}
        if previous:
            dogs["previous"] = old
        extra["success_by_size"] = {
            name: {str(n): evaluate(dog, n, eval_episodes, eval_seed, max_steps).success_rate for n in success_sizes}
            for name, dog in dogs.items()
        }
    if curve_every:
        extra["epoch_curve"] = _epoch_curve(demos, encoding, epochs, seed, curve_every,
                                            tuple(success_sizes) or (n_sheep,), eval_episodes, eval_seed, max_steps)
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
        "target_s": TARGETS["bc_s"],
        "within_target": total["wall_s"] <= TARGETS["bc_s"],
        "load_average_before": list(load_before),
        "load_average_after": list(os.getloadavg()),
        "cpu_count": os.cpu_count(),
        **extra,
    }


def _epoch_curve(demos: Any, encoding: str, epochs: int | None, seed: int, every: int, sizes: tuple[int, ...],
                 eval_episodes: int, eval_seed: int, max_steps: int) -> list[dict[str, Any]]:
    """The dog of :func:`bench_bc`'s training evaluated after every ``every`` of its epochs."""
    from dogsim.bc import BCPolicy, default_epochs
    from dogsim.evaluate import evaluate

    total = default_epochs(encoding) if epochs is None else int(epochs)
    policy = BCPolicy(encoding=encoding, random_state=seed, warm_start=True)
    curve, trained = [], 0
    while trained < total:
        chunk = min(every, total - trained)
        policy.set_params(max_iter=chunk).fit(demos)
        trained += chunk
        curve.append({"epochs": int(policy.n_iter_), "loss": float(policy.loss_curve_[-1]),
                      "success": {str(n): evaluate(policy, n, eval_episodes, eval_seed, max_steps).success_rate
                                  for n in sizes}})
    return curve


def _run_bc(settings: BCSettings) -> dict[str, Any]:
    return {"runs": {e: bench_bc(settings.sheep, settings.demos, settings.episodes, settings.epochs, e,
                                 previous=settings.previous, success_sizes=settings.success_sizes,
                                 curve_every=settings.curve_every)
                     for e in settings.encodings}}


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
        if "previous" in r:
            p = r["previous"]
            lines.append(
                f"  previous training ({p['epochs']} epochs, {p['settings']}): total {p['total']['wall_s']:.1f} s wall "
                f"({p['total']['cpu_s']:.1f} s CPU), success {p['success_rate']:.3f}; speedup_vs_previous "
                f"{r['speedup_vs_previous']:.2f} (CPU {r['cpu_speedup_vs_previous']:.2f})"
            )
        for name, rates in r.get("success_by_size", {}).items():
            lines.append(f"  success of the {name} dog: " + ", ".join(f"N={n}: {v:.3f}" for n, v in rates.items()))
        for point in r.get("epoch_curve", []):
            lines.append(f"  after {point['epochs']:>3} epochs: log-loss {point['loss']:.3f}, success "
                         + ", ".join(f"N={n}: {v:.3f}" for n, v in point["success"].items()))
    threads = [p["threads"] for p in result["threads"]["threadpools"]]
    lines.append(f"BLAS/OpenMP threads {threads} (limit {result['threads']['blas_threads_limit']})")
    return "\n".join(lines)


# -- the benchmark commands -----------------------------------------------------------------


class Benchmark(NamedTuple):
    """A benchmark as its subcommand runs it: its settings, ``run(settings) -> dict``, its table."""

    settings: type
    run: Callable[[Any], dict[str, Any]]
    table: Callable[[dict[str, Any]], str]


#: the benchmark commands, by name
BENCHMARKS: dict[str, Benchmark] = {
    "sim": Benchmark(SimSettings, lambda s: bench_sim(s.sizes, s.episodes, s.steps, s.runs, progress=not s.as_json),
                     _table_sim),
    "fit": Benchmark(FitSettings, lambda s: bench_fit(s.runs, s.tv_frames, s.time_varying, progress=not s.as_json),
                     _table_fit),
    "bc": Benchmark(BCSettings, _run_bc, _table_bc),
}


def print_benchmarks(names: Sequence[str], settings: Any) -> None:
    """Run the benchmarks ``names`` within the thread limit of ``settings`` and print them.

    One benchmark runs with ``settings`` (its own); several (``all``) with their defaults. With
    ``settings.as_json`` one JSON object (keyed by benchmark for several), else the tables.
    """
    from threadpoolctl import threadpool_limits

    limit = settings.blas_threads if settings.blas_threads > 0 else None
    outputs: dict[str, dict[str, Any]] = {}
    with threadpool_limits(limits=limit):
        for name in names:
            benchmark = BENCHMARKS[name]
            own = settings if len(names) == 1 else benchmark.settings(as_json=settings.as_json)
            outputs[name] = {**benchmark.run(own), "threads": thread_setting(limit), "machine": machine()}
    if settings.as_json:
        print(json.dumps(outputs if len(names) > 1 else outputs[names[0]]))
        return
    for name, result in outputs.items():
        print(BENCHMARKS[name].table(result))
        threads = result["threads"]
        print(f"threads: BLAS limit {threads['blas_threads_limit']}, environment {threads['env']}")
        print()


#: the subcommands other than ``report``: one per benchmark, and ``all``
COMMANDS = (
    *(Mode(name, f"the {name} benchmark", b.settings, lambda s, c, name=name: print_benchmarks([name], s))
      for name, b in BENCHMARKS.items()),
    Mode("all", "every benchmark with its defaults", AllSettings, lambda s, c: print_benchmarks(list(BENCHMARKS), s)),
)



__all__ = [
    "BC_MAX_STEPS",
    "BENCHMARKS",
    "COMMANDS",
    "TARGETS",
    "TV_RUNS",
    "AllSettings",
    "BCSettings",
    "Benchmark",
    "FitSettings",
    "SimSettings",
    "PREVIOUS_TRAINING",
    "bench_bc",
    "bench_fit",
    "bench_sim",
    "bench_time_varying",
    "encodings_check",
    "loglog_slope",
    "machine",
    "n_log_n_exponent",
    "print_benchmarks",
    "thread_setting",
]
