"""Time-varying coefficients: a mare that changes her behaviour mid-instance, and the solver's speed.

::

    python -m studies.time_varying [--out DIR] [--quick] [--seeds 0 1 2 ...] [--quiet]
    python -m studies.time_varying --benchmark [--json] [--frames 10000] [--terms 6] [--runs 3]
                                   [--methods clarabel cvxpy] [--penalties tv l2]

**Change-point demonstration.** :func:`forcefit.synthetic.harem` generates one 20 s herding
instance (30 fps) in which one mare (``mare2``) changes her coefficients at 10 s (by default
her inertia is halved: the term acts in every frame, so the change is observable whatever the
stallion does; a change of herder repulsion shows only while the stallion is within its zone).
Her rows of the thesis's six-term design (:func:`forcefit.library.harem` with the generator's
1 BL zone edges) are fitted with :class:`forcefit.regressors.TimeVaryingCoefficients`, with the
total-variation penalty (piecewise-constant coefficients) and with the squared-difference
penalty (smooth), each weight chosen by cross-validation over time blocks. The detected change
is the largest jump of the TV path (:meth:`~TimeVaryingCoefficients.change_points` with
``max_points=1``); its error is reported in seconds against the generator's first changed frame
(``truth.change_frame``). The first seed is drawn; every seed is a row of the table.

**Benchmark.** :func:`benchmark_time_varying` times one fit at a fixed penalty weight on a
synthetic problem of T frames with two rows (the x and y axes) each and K terms, with a
piecewise-constant truth; ``python -m studies.performance fit`` reports its headline as
``time_varying_seconds``.

Files in ``--out`` (default ``results/time_varying``):

=========================  ===============================================================
``paths.png``              TV and smooth coefficient paths per term against time (s), the
                           truth, the true and the detected change time (first seed)
``detections.csv``         one row per seed: true and detected change time, error (s), the
                           chosen weights, levels before and after against the truth
``paths.csv``              the first seed's paths: time, term, truth, tv, l2
``summary.json``           the configuration, the first seed's detection, the rows, timings
``report.md``              the table and the figure
``cells/``                 one finished seed per file; a rerun with the same settings reuses
                           them (delete the directory to recompute)
=========================  ===============================================================
"""

from __future__ import annotations

import json
import math
import os
import statistics
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from forcefit.library import harem as harem_library
from forcefit.regressors import NonNegativeLeastSquares, TimeVaryingCoefficients
from forcefit.synthetic import DEFAULT_COEFFICIENTS, CoefficientChange, harem
from studies._common import (
    Mode,
    Result,
    StudyConfig,
    StudyDefinition,
    finish,
    first,
    non_negative_ints,
    positive_number,
    read_cell,
    run_cells,
    setting,
    start,
    write_json_atomically,
)

#: the harem's terms, in library order
TERMS = harem_library().names


# ----------------------------------------------------------------------------------------------
# benchmark
# ----------------------------------------------------------------------------------------------


def benchmark_problem(
    T: int = 10_000, K: int = 6, seed: int = 0, *, noise: float = 0.3, n_changes: int = 3
) -> dict[str, Any]:
    """A synthetic time-varying problem with a piecewise-constant truth.

    Every frame has two rows (the x and y axes of one individual) with standard normal
    features; every term has ``n_changes`` change points at random frames (at least 5 % of the
    series from either end) and levels drawn uniformly from [0.2, 1.5], one term in two starting
    at zero until its first change (so the constraint ``c >= 0`` binds).

    Returns
    -------
    dict
        ``X`` (2 T, K), ``y`` (2 T,), ``time`` (2 T,), ``truth`` (T, K), ``changes`` (sorted
        frames at which some term changes), ``noise``.
    """
    if T < 20 or K < 1:
        raise ValueError(f"the benchmark needs T >= 20 frames and K >= 1 terms, got T={T}, K={K}")
    rng = np.random.default_rng(seed)
    truth = np.empty((T, K))
    changes: list[int] = []
    margin = max(1, T // 20)
    for k in range(K):
        at = np.sort(rng.choice(np.arange(margin, T - margin), size=n_changes, replace=False))
        levels = rng.uniform(0.2, 1.5, size=n_changes + 1)
        if k % 2 == 1:
            levels[0] = 0.0
        edges = np.concatenate([[0], at, [T]])
        for j in range(n_changes + 1):
            truth[edges[j] : edges[j + 1], k] = levels[j]
        changes.extend(int(a) for a in at)
    time_index = np.repeat(np.arange(T), 2)
    X = rng.normal(size=(2 * T, K))
    y = np.einsum("rk,rk->r", X, truth[time_index]) + noise * rng.normal(size=2 * T)
    return {
        "X": X,
        "y": y,
        "time": time_index,
        "truth": truth,
        "changes": np.array(sorted(set(changes))),
        "noise": noise,
    }


#: fixed penalty weights of the benchmark problem (noise 0.3), near what the estimator's own
#: cross-validation chooses on problems of the same kind (the study page has the choices)
BENCHMARK_ALPHAS = {"tv": 6.0, "l2": 400.0}


def benchmark_alpha(penalty: str) -> float:
    """The fixed penalty weight of the benchmark (see :data:`BENCHMARK_ALPHAS`)."""
    if penalty not in BENCHMARK_ALPHAS:
        raise ValueError(f"penalty must be one of {sorted(BENCHMARK_ALPHAS)}, got {penalty!r}")
    return BENCHMARK_ALPHAS[penalty]


def _time_fit(model: TimeVaryingCoefficients, problem: dict[str, Any]) -> tuple[float, float]:
    wall, cpu = time.perf_counter(), time.process_time()
    model.fit(problem["X"], problem["y"], time=problem["time"])
    return time.perf_counter() - wall, time.process_time() - cpu


def benchmark_time_varying(
    T: int = 10_000,
    K: int = 6,
    seed: int = 0,
    *,
    runs: int = 3,
    penalties: Sequence[str] = ("tv", "l2"),
    methods: Sequence[str] = ("clarabel",),
    progress: bool = False,
) -> dict[str, Any]:
    """Time one :class:`TimeVaryingCoefficients` fit at a fixed weight (no cross-validation).

    For every penalty and method: one warm-up fit (reported as ``compile_seconds``: imports,
    cvxpy's canonicalisation of a new problem), then ``runs`` timed fits, whose median wall and
    CPU times are reported. Every fit builds its problem afresh, as a user's fit does. Accuracy
    against the truth of :func:`benchmark_problem`: mean and largest absolute coefficient error,
    and for TV the distance (frames) from each true change to the nearest detected one among as
    many largest jumps as there are true changes.

    Parameters
    ----------
    T, K : int
        Frames (two rows each) and terms.
    seed : int
    runs : int
        Timed fits after the warm-up; the median is reported.
    penalties : sequence of {"tv", "l2"}
    methods : sequence of {"clarabel", "cvxpy"}
    progress : bool
        Print one line per fit to stderr.

    Returns
    -------
    dict
        ``seconds`` (the headline: median wall time of the TV fit on the first method),
        ``cpu_seconds``, ``compile_seconds``, and ``fits``: one entry per penalty and method
        with ``seconds``, ``cpu_seconds``, ``compile_seconds``, ``times`` (every run),
        ``iterations``, ``objective``, ``alpha``, ``coef_mae``, ``coef_max_error`` and, for TV,
        ``change_point_errors`` (frames); ``agreement``: the largest coefficient difference
        between the methods per penalty; the problem's size and the thread setting.
    """
    if runs < 1:
        raise ValueError(f"runs must be a positive integer, got {runs}")
    problem = benchmark_problem(T, K, seed)
    truth = problem["truth"]
    fits: dict[str, dict[str, Any]] = {}
    coefs: dict[str, dict[str, np.ndarray]] = {}
    for penalty in penalties:
        alpha = benchmark_alpha(penalty)
        for method in methods:
            model = TimeVaryingCoefficients(penalty, alpha=alpha, method=method)
            compile_wall, _ = _time_fit(model, problem)
            walls, cpus = [], []
            for _ in range(runs):
                wall, cpu = _time_fit(model, problem)
                walls.append(wall)
                cpus.append(cpu)
            error = np.abs(model.coef_ - truth)
            entry: dict[str, Any] = {
                "penalty": penalty,
                "method": method,
                "alpha": alpha,
                "seconds": statistics.median(walls),
                "cpu_seconds": statistics.median(cpus),
                "compile_seconds": compile_wall,
                "times": walls,
                "iterations": int(model.n_iter_),
                "objective": float(model.objective_),
                "coef_mae": float(error.mean()),
                "coef_max_error": float(error.max()),
            }
            if penalty == "tv":
                true_changes = problem["changes"]
                found = model.change_points(max_points=len(true_changes))
                distance = np.abs(true_changes[:, None] - found[None, :]).min(axis=1)
                entry["change_point_errors"] = [int(d) for d in distance]
            fits[f"{penalty}/{method}"] = entry
            coefs.setdefault(penalty, {})[method] = model.coef_
            if progress:
                print(
                    f"[time_varying] {penalty}/{method}: {entry['seconds']:.3f} s wall, "
                    f"{entry['cpu_seconds']:.3f} s CPU (median of {runs}), compile "
                    f"{compile_wall:.3f} s, {entry['iterations']} iterations",
                    file=sys.stderr,
                    flush=True,
                )
    agreement = {
        penalty: float(np.abs(paths[methods[0]] - paths[m]).max())
        for penalty, paths in coefs.items()
        for m in methods[1:]
    }
    head = fits.get(f"tv/{methods[0]}") or next(iter(fits.values()))
    return {
        "T": T,
        "K": K,
        "rows": int(problem["X"].shape[0]),
        "seed": seed,
        "runs": runs,
        "seconds": head["seconds"],
        "cpu_seconds": head["cpu_seconds"],
        "compile_seconds": head["compile_seconds"],
        "headline": f"{head['penalty']}/{head['method']}",
        "fits": fits,
        "agreement": agreement,
        "threads": {k: os.environ.get(k) for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS")},
    }


def benchmark_table(result: dict[str, Any]) -> str:
    """The benchmark as a readable table."""
    lines = [
        f"TimeVaryingCoefficients, one fit at a fixed weight: T = {result['T']} frames x 2 rows, "
        f"K = {result['K']} terms (median of {result['runs']} runs after a warm-up)",
        "",
        f"{'fit':<14} {'wall s':>8} {'CPU s':>8} {'warm-up s':>10} {'iter':>5} {'coef MAE':>9} "
        f"{'max err':>8}  change-point errors (frames)",
    ]
    for name, fit in result["fits"].items():
        errors = fit.get("change_point_errors")
        lines.append(
            f"{name:<14} {fit['seconds']:>8.3f} {fit['cpu_seconds']:>8.3f} "
            f"{fit['compile_seconds']:>10.3f} {fit['iterations']:>5} {fit['coef_mae']:>9.4f} "
            f"{fit['coef_max_error']:>8.3f}  {'' if errors is None else errors}"
        )
    for penalty, gap in result["agreement"].items():
        lines.append(f"largest coefficient difference between the methods, {penalty}: {gap:.2e}")
    lines.append(f"threads: {result['threads']}")
    return "\n".join(lines)


# ----------------------------------------------------------------------------------------------
# the change-point demonstration
# ----------------------------------------------------------------------------------------------


#: the mares of the synthetic harem, one of which changes
MARES = tuple(f"mare{m + 1}" for m in range(len(DEFAULT_COEFFICIENTS)))


@dataclass(frozen=True)
class TimeVaryingConfig(StudyConfig):
    """Settings of the change-point demonstration (each field's help is its option's in ``--help``).

    Parameters
    ----------
    seeds : tuple of int, default (0, 1, ..., 9)
        One harem instance per seed; the first is drawn. Quick mode runs the first three.
    duration : float, default 20.0
        Length of the instance (s).
    change_at : float, default 10.0
        Time of the change (s), inside the instance.
    individual : str, default "mare2"
        The mare that changes.
    factors : tuple of float, default (0.5, 1, 1, 1, 1, 1)
        Her coefficients after the change, as multiples of her defaults (library order).
    fps : float, default 30.0
    out, quick, n_jobs, verbose
        As in :class:`~studies._common.StudyConfig`; the ``n_jobs`` workers run the seeds.
    """

    study: ClassVar[str] = "time_varying"

    seeds: tuple[int, ...] = setting(tuple(range(10)), quick=first(3), metavar="SEED", check=non_negative_ints,
                                     help="one harem instance per seed; the first is drawn")
    duration: float = setting(20.0, metavar="S", check=positive_number, help="length of the instance, seconds")
    change_at: float = setting(10.0, metavar="S", help="time of the change, seconds")
    individual: str = setting("mare2", choices=MARES, help="the mare that changes")
    factors: tuple[float, ...] = setting(
        (0.5, 1.0, 1.0, 1.0, 1.0, 1.0), metavar="F",
        help=f"her coefficients after the change, as multiples of her defaults ({', '.join(TERMS)})",
    )
    fps: float = setting(30.0, check=positive_number, help="frame rate")

    def check(self) -> None:
        if not 0 < self.change_at < self.duration:
            raise ValueError(
                f"change_at must lie inside the instance (0, {self.duration}), got {self.change_at}"
            )
        if len(self.factors) != len(TERMS) or any(
            not math.isfinite(f) or f < 0 for f in self.factors
        ):
            raise ValueError(
                f"factors must be {len(TERMS)} non-negative numbers (one per term), got "
                f"{self.factors!r}"
            )


def change_scenario(config: TimeVaryingConfig, seed: int) -> dict[str, Any]:
    """One harem instance with the change, and the changed mare's rows of the design.

    Returns
    -------
    dict
        ``X`` (n_rows, 6), ``y``, ``frame`` (n_rows,), ``before`` and ``after`` (6,) her true
        coefficients, ``change_frame``, ``fps``.
    """
    index = int(config.individual.removeprefix("mare")) - 1
    before = DEFAULT_COEFFICIENTS[index]
    after = before * np.asarray(config.factors)
    change = CoefficientChange(0, config.individual, at=config.change_at, coefficients=list(after))
    data, truth = harem(
        n_instances=1, durations=[config.duration], fps=config.fps, seed=seed, change=change
    )
    design = harem_library(width=1.0).design(data)
    rows = design.agent == config.individual
    return {
        "X": design.X[rows],
        "y": design.y[rows],
        "frame": design.frame[rows],
        "names": tuple(design.feature_names),
        "before": before,
        "after": after,
        "change_frame": int(truth.change_frame),
        "fps": float(config.fps),
    }


def _cell(config: TimeVaryingConfig, seed: int, cells: Path) -> dict[str, Any]:
    """The TV and l2 fits of one seed: from the cache, or computed and cached."""
    key = {
        "seed": seed,
        "duration": config.duration,
        "change_at": config.change_at,
        "individual": config.individual,
        "factors": list(config.factors),
        "fps": config.fps,
        "estimator": repr(TimeVaryingCoefficients()),
    }
    path = cells / f"seed{seed}.json"
    stored = read_cell(path, key)
    if stored is not None:
        return {**stored, "cached": True}
    started = time.perf_counter()
    scenario = change_scenario(config, seed)
    X, y, frame = scenario["X"], scenario["y"], scenario["frame"]
    names = scenario["names"]
    # a term that never acts on her in this instance (no mare ever within the repulsion zone,
    # say) has an identically zero column: it is left out and its path reported as zero
    acts = (X != 0).any(axis=0)
    design = pd.DataFrame(X[:, acts], columns=[n for n, a in zip(names, acts, strict=True) if a])
    fits = {}
    for penalty in ("tv", "l2"):
        began = time.perf_counter()
        model = TimeVaryingCoefficients(penalty).fit(design, y, time=frame)
        coef = np.zeros((model.coef_.shape[0], len(names)))
        coef[:, acts] = model.coef_
        fits[penalty] = {
            "alpha": model.alpha_,
            "times": model.times_.tolist(),
            "coef": coef.tolist(),
            "cv_alphas": model.cv_results_["alphas"].tolist(),
            "cv_mean_test_mse": model.cv_results_["mean_test_mse"].tolist(),
            "seconds": time.perf_counter() - began,
        }
        if penalty == "tv":
            found = model.change_points(max_points=1)
            fits[penalty]["detected_frame"] = int(found[0]) if found.size else None
    # the oracle: NNLS told where the change is (the changed terms split at the true change
    # frame, the others shared), the best a fit can do with this design and its biases
    late = frame >= scenario["change_frame"]
    changed = scenario["after"] != scenario["before"]
    split = np.column_stack(
        [X[:, ~changed], X[:, changed] * ~late[:, None], X[:, changed] * late[:, None]]
    )
    keep = (split != 0).any(axis=0)
    oracle = np.zeros(split.shape[1])
    oracle[keep] = NonNegativeLeastSquares().fit(split[:, keep], y).coef_
    n_same, n_changed = int((~changed).sum()), int(changed.sum())
    oracle_before = np.zeros(len(names))
    oracle_before[~changed] = oracle[:n_same]
    oracle_after = oracle_before.copy()
    oracle_before[changed] = oracle[n_same : n_same + n_changed]
    oracle_after[changed] = oracle[n_same + n_changed :]
    cell = {
        "key": key,
        "individual": config.individual,
        "names": list(scenario["names"]),
        "oracle_before": oracle_before.tolist(),
        "oracle_after": oracle_after.tolist(),
        "before": scenario["before"].tolist(),
        "after": scenario["after"].tolist(),
        "change_frame": scenario["change_frame"],
        "fps": scenario["fps"],
        "n_rows": int(X.shape[0]),
        "dropped": [n for n, a in zip(names, acts, strict=True) if not a],
        "fits": fits,
        "seconds": time.perf_counter() - started,
    }
    write_json_atomically(path, cell)
    return {**cell, "cached": False}


def detection_row(seed: int, cell: dict[str, Any]) -> dict[str, Any]:
    """One row of the detections table from a finished cell."""
    fps = cell["fps"]
    tv = cell["fits"]["tv"]
    times = np.asarray(tv["times"])
    coef = np.asarray(tv["coef"])
    change = cell["change_frame"]
    detected = tv["detected_frame"]
    margin = int(round(fps))  # levels are read a second away from the change
    before = coef[times < change - margin].mean(axis=0)
    after = coef[times >= change + margin].mean(axis=0)
    true_before, true_after = np.asarray(cell["before"]), np.asarray(cell["after"])
    moved = int(np.argmax(np.abs(true_after - true_before)))
    row = {
        "seed": seed,
        "true_change_s": change / fps,
        "detected_change_s": math.nan if detected is None else detected / fps,
        "error_s": math.nan if detected is None else (detected - change) / fps,
        "tv_alpha": tv["alpha"],
        "l2_alpha": cell["fits"]["l2"]["alpha"],
        "term": cell["names"][moved],
        "true_before": float(true_before[moved]),
        "oracle_before": float(cell["oracle_before"][moved]),
        "fitted_before": float(before[moved]),
        "true_after": float(true_after[moved]),
        "oracle_after": float(cell["oracle_after"][moved]),
        "fitted_after": float(after[moved]),
        "max_level_error_vs_oracle": float(
            max(
                np.abs(before - np.asarray(cell["oracle_before"])).max(),
                np.abs(after - np.asarray(cell["oracle_after"])).max(),
            )
        ),
        "n_rows": cell["n_rows"],
        "dropped_terms": " ".join(cell["dropped"]),
    }
    return row


def paths_table(cell: dict[str, Any]) -> pd.DataFrame:
    """The fitted and true paths of one cell in long form: time_s, term, truth, tv, l2."""
    fps = cell["fps"]
    times = np.asarray(cell["fits"]["tv"]["times"])
    truth = np.where(
        (times >= cell["change_frame"])[:, None], np.asarray(cell["after"]), cell["before"]
    )
    tv = np.asarray(cell["fits"]["tv"]["coef"])
    l2 = np.asarray(cell["fits"]["l2"]["coef"])
    names = cell["names"]
    T, K = tv.shape
    return pd.DataFrame(
        {
            "time_s": np.repeat(times / fps, K),
            "term": np.tile(names, T),
            "truth": truth.ravel(),
            "tv": tv.ravel(),
            "l2": l2.ravel(),
        }
    )


def paths_figure(cell: dict[str, Any]) -> Figure:
    """One panel per term: TV and smooth paths, the truth, the true and detected change time."""
    table = paths_table(cell)
    names = cell["names"]
    fps = cell["fps"]
    figure = Figure(figsize=(12, 7))
    axes = figure.subplots(2, 3, sharex=True).ravel()
    true_s = cell["change_frame"] / fps
    detected = cell["fits"]["tv"]["detected_frame"]
    times = np.asarray(cell["fits"]["tv"]["times"]) / fps
    late = times >= true_s
    oracle = np.where(late[:, None], cell["oracle_after"], cell["oracle_before"])
    for k, (axis, name) in enumerate(zip(axes, names, strict=True)):
        rows = table[table["term"] == name]
        axis.plot(rows["time_s"], rows["truth"], color="black", lw=2.0, label="truth")
        axis.plot(times, oracle[:, k], color="grey", lw=1.0, ls="-.", label="oracle (NNLS)")
        axis.plot(rows["time_s"], rows["tv"], color="tab:red", lw=1.2, label="total variation")
        axis.plot(rows["time_s"], rows["l2"], color="tab:blue", lw=1.0, alpha=0.8, label="smooth (l2)")
        axis.axvline(true_s, color="black", ls="--", lw=0.8, label="true change")
        if detected is not None:
            axis.axvline(detected / fps, color="tab:red", ls=":", lw=1.2, label="detected change")
        top = max(rows["truth"].max(), rows["tv"].max(), rows["l2"].max(), oracle[:, k].max())
        axis.set_ylim(0.0, 1.15 * top if top > 0 else 1.0)
        axis.set_title(name)
        axis.set_ylabel("coefficient")
    for axis in axes[3:]:
        axis.set_xlabel("time (s)")
    axes[0].legend(loc="lower left", fontsize=7)
    error = "n/a" if detected is None else f"{(detected - cell['change_frame']) / fps:+.3f} s"
    figure.suptitle(
        f"{cell.get('individual', 'the mare')}: coefficients change at {true_s:.2f} s; detected "
        f"error {error}\nTV alpha {cell['fits']['tv']['alpha']:.3g}, l2 alpha "
        f"{cell['fits']['l2']['alpha']:.3g} (chosen by cross-validation over time blocks); "
        "oracle: NNLS told where the change is",
        fontsize=10,
    )
    figure.tight_layout()
    return figure


def _markdown(table: pd.DataFrame, figure: str, config: TimeVaryingConfig) -> str:
    lines = [
        "# Time-varying coefficients: a change point in a mare's behaviour",
        "",
        f"One {config.duration:g} s synthetic harem instance per seed ({config.fps:g} fps); "
        f"{config.individual}'s coefficients are multiplied by {list(config.factors)} at "
        f"{config.change_at:g} s. Total-variation and smooth fits of her six-term design, "
        "weights chosen by cross-validation over time blocks; the detected change is the TV "
        "path's largest jump. Levels are averages of the TV path more than 1 s from the change; "
        "the oracle is NNLS told where the change is (the changed term split at the true "
        "change, the others shared): what least squares can tell from this design when told the "
        "change, with whatever bias the design itself has against the generator's truth.",
        "",
        "| seed | true (s) | detected (s) | error (s) | term | before: true / oracle / TV | "
        "after: true / oracle / TV |",
        "|---:|---:|---:|---:|---|---|---|",
    ]
    for row in table.itertuples():
        lines.append(
            f"| {row.seed} | {row.true_change_s:.3f} | {row.detected_change_s:.3f} | "
            f"{row.error_s:+.3f} | {row.term} | {row.true_before:.3f} / {row.oracle_before:.3f} / "
            f"{row.fitted_before:.3f} | {row.true_after:.3f} / {row.oracle_after:.3f} / "
            f"{row.fitted_after:.3f} |"
        )
    errors = table["error_s"].abs()
    lines += [
        "",
        f"Largest absolute error {errors.max():.3f} s, median {errors.median():.3f} s "
        f"({int((errors <= 0.5).sum())} of {len(table)} seeds within 0.5 s).",
        "",
        f"![coefficient paths]({figure})",
        "",
    ]
    return "\n".join(lines)


def run(config: TimeVaryingConfig | None = None) -> Result:
    """Run the change-point demonstration (see the module docstring) and write its files.

    Returns
    -------
    Result
        Tables ``"detections"`` (one row per seed) and ``"paths"`` (the first seed's paths, long
        form); figures ``"paths"``.
    """
    config, out, clock = start(TimeVaryingConfig, config)
    config.log(
        f"{len(config.seeds)} seeds; {config.individual} x {list(config.factors)} at "
        f"{config.change_at:g} s of {config.duration:g} s",
    )
    records = run_cells(
        "time_varying", _cell, [(config, int(seed), out / "cells") for seed in config.seeds], config.n_jobs,
        config.verbose, "TV and l2 fits per seed",
        lambda cell: f"seed {cell['key']['seed']}: true change at frame {cell['change_frame']}, detected at "
        f"{cell['fits']['tv']['detected_frame']} (TV alpha {cell['fits']['tv']['alpha']:.3g})",
    )
    cells = {int(seed): cell for seed, cell in zip(config.seeds, records, strict=True)}
    table = pd.DataFrame([detection_row(seed, cell) for seed, cell in cells.items()])
    table.to_csv(out / "detections.csv", index=False)
    first = cells[int(config.seeds[0])]
    paths = paths_table(first)
    paths.to_csv(out / "paths.csv", index=False)
    figure_path = out / "paths.png"
    paths_figure(first).savefig(figure_path, dpi=120)
    seconds = clock()
    head = table.iloc[0]
    errors = table["error_s"].abs()
    summary = {
        "config": config.record(),
        "estimator": repr(TimeVaryingCoefficients()),
        "true_change_s": float(head["true_change_s"]),
        "detected_change_s": float(head["detected_change_s"]),
        "change_error_s": float(head["error_s"]),
        "max_abs_change_error_s": float(errors.max()),
        "median_abs_change_error_s": float(errors.median()),
        "seeds_within_0.5_s": int((errors <= 0.5).sum()),
        "rows": json.loads(table.to_json(orient="records")),
        "seconds": seconds,
        "fit_seconds": {str(s): c["seconds"] for s, c in cells.items()},
    }
    result = Result(config, out, {"detections": table, "paths": paths}, {"paths": figure_path}, seconds=seconds)
    return finish(result, summary, _markdown(table, figure_path.name, config),
                  shown=[table.to_string(index=False, float_format=lambda v: f"{v:.3f}")])


def headline_rows(summary: dict[str, Any]) -> list[tuple[str, str, str]]:
    """The combined report's row: how far from the true change the detected ones are."""
    return [("change point recovered (max error over seeds, s)", "not in the thesis",
             f"{summary['max_abs_change_error_s']:.3f} ({summary['seeds_within_0.5_s']} of "
             f"{len(summary['rows'])} seeds within 0.5 s)")]


@dataclass(frozen=True)
class BenchmarkSettings:
    """Settings of ``python -m studies.time_varying --benchmark`` (:func:`benchmark_time_varying`)."""

    as_json: bool = setting(False, option="--json", help="print the benchmark as JSON")
    frames: int = setting(10_000, metavar="T", help="frames T of the problem, two rows each")
    terms: int = setting(6, metavar="K", help="terms K")
    runs: int = setting(3, help="timed fits after the warm-up; the median is reported")
    seed: int = setting(0, help="seed of the benchmark problem")
    methods: tuple[str, ...] = setting(("clarabel", "cvxpy"), choices=("clarabel", "cvxpy"), help="solvers timed")
    penalties: tuple[str, ...] = setting(("tv", "l2"), choices=("tv", "l2"), help="penalties timed")


def _benchmark(settings: BenchmarkSettings, config: TimeVaryingConfig) -> None:
    result = benchmark_time_varying(
        settings.frames, settings.terms, settings.seed, runs=settings.runs, penalties=settings.penalties,
        methods=settings.methods, progress=config.verbose,
    )
    print(json.dumps(result) if settings.as_json else benchmark_table(result))


#: the study's definition: its command line (with ``--benchmark``) and ``python -m studies
#: reproduce`` entry
STUDY = StudyDefinition(
    TimeVaryingConfig, run, headline_rows,
    description="Change-point recovery with time-varying coefficients, and their benchmark.",
    modes=(Mode("benchmark", "time the fit instead", BenchmarkSettings, _benchmark),),
)
main = STUDY.main
reproduce = STUDY.reproduce


__all__ = [
    "BENCHMARK_ALPHAS",
    "MARES",
    "STUDY",
    "TERMS",
    "BenchmarkSettings",
    "TimeVaryingConfig",
    "benchmark_alpha",
    "benchmark_problem",
    "benchmark_table",
    "benchmark_time_varying",
    "change_scenario",
    "detection_row",
    "headline_rows",
    "main",
    "paths_figure",
    "paths_table",
    "reproduce",
    "run",
]

if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
