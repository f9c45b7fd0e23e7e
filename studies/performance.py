"""Benchmarks of the toolkit's hot paths.

::

    python -m studies.performance sim [--json] [--sizes 25 100 400 1000] [--episodes 125]
                                      [--steps 100] [--runs 3] [--blas-threads 1]
    python -m studies.performance fit [--json] [--runs 7] [--tv-frames 10000] [--no-time-varying]
    python -m studies.performance bc [--json] [--encodings thesis relative] [--epochs E]
    python -m studies.performance all [--json]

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
from typing import Any

import numpy as np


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
    ns = np.array(sizes, dtype=float)
    def slope(costs: dict[str, float]) -> float:
        if len(sizes) < 2:
            return math.nan
        return float(np.polyfit(np.log(ns), np.log([costs[str(n)] for n in sizes]), 1)[0])

    nlogn = (
        float(np.polyfit(np.log(ns), np.log(ns * np.log(ns)), 1)[0]) if len(sizes) > 1 and ns.min() > 1 else math.nan
    )
    return {
        "sheep_steps_per_s": rates,
        "sheep_steps_per_cpu_s": cpu_rates,
        "seconds_per_step": per_step,
        "exponent": slope(per_step),
        "cpu_seconds_per_step": cpu_per_step,
        "exponent_cpu": slope(cpu_per_step),
        "exponent_of_n_log_n": nlogn,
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
        if progress:
            print(f"fit: time-varying TV fit, T = {tv_frames} ...", file=sys.stderr, flush=True)
        from studies.time_varying import benchmark_time_varying

        tv = benchmark_time_varying(T=tv_frames, K=6, seed=0, runs=3, penalties=("tv",))
        result["time_varying_seconds"] = float(tv["seconds"])
        result["time_varying"] = tv
    return result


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
) -> dict[str, Any]:
    """Behavioural cloning as ``dogsim train`` and ``dogsim evaluate`` run it (issue target: <= 60 s).

    ``n_demos`` demonstrations of the snapped heuristic with ``n_sheep`` sheep (seed ``seed``), a
    :class:`dogsim.bc.BCPolicy` trained on them (``epochs``; default per encoding), one
    evaluation of ``eval_episodes`` episodes of ``eval_seed``; the heuristic's success on the
    same episodes is reported beside the policy's (not timed). The numba neighbour search is
    compiled before the clock starts.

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
    demos = timed("demonstrations", lambda: collect_demonstrations(n_sheep, n_demos, seed, encoding=encoding))
    policy = timed("fit", lambda: BCPolicy(encoding=encoding, max_iter=epochs, random_state=seed).fit(demos))
    result = timed("evaluate", lambda: evaluate(policy, n_sheep, eval_episodes, eval_seed, 500))
    heuristic = evaluate("heuristic", n_sheep, eval_episodes, eval_seed, 500)
    total = {k: sum(s[k] for s in stages.values()) for k in ("wall_s", "cpu_s")}
    return {
        "n_sheep": n_sheep,
        "n_demos": n_demos,
        "eval_episodes": eval_episodes,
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


__all__ = ["BENCHMARKS", "bench_fit", "bench_sim", "build_parser", "main"]

if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
