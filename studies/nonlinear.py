"""Fitted zone radii and trajectory matching on the synthetic harem (casadi + IPOPT).

::

    python -m studies.nonlinear [--out DIR] [--quick] [--data FILE.csv [--fps FPS]] [--starts 8]
                                [--seed 0] [--scans 0 1] [--horizon 30] [--stride 60]
                                [--test 0 3 6 9] [--literal] [--n-jobs N] [--quiet]

**Radii.** The thesis identified the mares' zone radii by hand (repulsion 4, attraction 7,
herder detection 9, synchronisation 10 BL). :func:`forcefit.nonlinear.fit_radii` fits them
together with the shared per-mare coefficients on the default synthetic harem
(:func:`forcefit.datasets.load_harem`, generated with those radii and 1 BL zone edges), from
``--starts`` random starting points (seed ``--seed``), once per start strategy in ``--scans``
(0: IPOPT from the drawn radii; 1: each start first moved by one sweep of grid scans of the
profile objective). Every start's optimum is tabulated; the landscape figure shows the profile
residual sum of squares along each radius with the others at the best optimum.

**Trajectory matching.** The instances in ``--test`` are held out. A velocity fit (NNLS,
shared per-mare coefficients, the true radii) on the others is re-fitted by
:func:`forcefit.nonlinear.match_trajectories` so that rollouts of ``--horizon`` frames, started
every ``--stride`` frames, match the observed positions. Both fits are then rolled over the
held-out instances from their first frame (:meth:`forcefit.model.ForceModel.simulate`, thesis
eq. 4.8) and over held-out windows of ``--horizon`` frames (:func:`forcefit.nonlinear.window_rmse`).
``--literal`` also runs the variant that starts every window from the data alone (no fitted
window headings), as the issue first described it.

**Your data.** ``--data FILE.csv`` (a long CSV, :func:`forcefit.data.read_csv`, of a herder and
its followers in body lengths) is fitted instead of the synthetic harem, with the same library;
``--test`` names its held-out instances. There is no truth then: the true radii, their errors
and the coefficient errors are left out (n/a), and the coefficient panel draws the matched fit
against the velocity fit.

Files in ``--out`` (default ``results/nonlinear``):

==========================  ==============================================================
``radii_starts.csv``        every start of every strategy: start, scanned and final radii,
                            RSS, IPOPT status, iterations, seconds
``radii.csv``               fitted against true radii, per strategy
``radii_profile.png``       profile RSS along each radius (the others at the optimum)
``matching.csv``            per fit: in-sample objective RMSE (window rollouts with fitted
                            headings), in-sample and held-out window RMSE, held-out rollout
                            RMSE, mean absolute error of the identified coefficients against
                            the truth, solver figures
``heldout_rollouts.csv``    held-out rollout RMSE per instance, mare and fit
``coefficients.csv``        the coefficients of every fit beside the truth
``matching.png``            held-out rollout RMSE per instance; coefficients against the truth
``summary.json``            configuration, the headline numbers, timings
``report.md``               the tables and figures
``cells/``                  finished fits; a rerun with the same settings reuses them
==========================  ==============================================================
"""

from __future__ import annotations

import json
import math
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from forcefit.data import TrajectorySet, read_csv
from forcefit.datasets import HAREM_SEED, load_harem
from forcefit.library import harem as harem_library
from forcefit.model import ForceModel
from forcefit.nonlinear import (
    fit_radii,
    match_trajectories,
    radii_profile,
    rollout_errors,
    window_rmse,
)
from forcefit.synthetic import HaremTruth
from forcefit.synthetic import harem as synthetic_harem
from studies._common import (
    Result,
    StudyConfig,
    StudyDefinition,
    at_most,
    data_setting,
    file_digest,
    finish,
    fps_setting,
    non_negative_int,
    non_negative_ints,
    positive_int,
    read_cell,
    run_cells,
    setting,
    start,
    write_json_atomically,
)

#: the radii in the order of the tables
RADII = ("repulsion", "attraction", "herder", "synchronisation")
#: the generator's zone edge width (BL)
WIDTH = 1.0


@dataclass(frozen=True)
class NonlinearConfig(StudyConfig):
    """Settings of the nonlinear study (each field's help is its option's in ``--help``).

    Parameters
    ----------
    quick : bool, default False
        A small harem (4 instances of 6 s) and the quick values below: for tests.
    data : str or Path, optional
        A long CSV (``instance,frame,id,role,x,y[,fps]``, :func:`forcefit.data.read_csv`) of a
        herder and its followers in body lengths, fitted instead of the synthetic harem; the
        comparisons with the truth are then left out. Not with ``quick``.
    fps : float, optional
        Frame rate of a ``data`` CSV without an ``fps`` column.
    starts : int, default 8
        Random starts of the radius search, per strategy (quick: at most 2).
    seed : int, default 0
        Seed of the starts.
    scans : tuple of int, default (0, 1)
        Start strategies: sweeps of grid scans before IPOPT (see :func:`fit_radii`; quick (1,)).
    horizon : int, default 30
        Frames per matching window (1 s at 30 fps; quick 20).
    stride : int, default 60
        Frames between the starts of the training windows (every other window; quick 20).
    test : tuple of str, default ("0", "3", "6", "9")
        Held-out instances (quick ("3",)).
    literal : bool, default False
        Also match with windows started from the data alone.
    out, n_jobs, verbose
        As in :class:`~studies._common.StudyConfig`; the ``n_jobs`` workers run the start
        strategies.
    """

    study: ClassVar[str] = "nonlinear"

    quick: bool = setting(False, quick=True, help="a small harem (4 instances of 6 s), for tests")
    data: str | Path | None = data_setting(
        "of a herder and its followers in body lengths, fitted instead of the synthetic harem (--test names "
        "its held-out instances)", "the synthetic harem",
    )
    fps: float | None = fps_setting()
    starts: int = setting(8, quick=at_most(2), check=positive_int,
                          help="random starts of the radius search, per strategy")
    seed: int = setting(0, check=non_negative_int, help="seed of the starts")
    scans: tuple[int, ...] = setting(
        (0, 1), quick=(1,), metavar="SWEEPS", check=non_negative_ints,
        help="start strategies: sweeps of grid scans of the profile objective before IPOPT",
    )
    horizon: int = setting(30, quick=20, metavar="FRAMES", check=positive_int, help="frames per matching window")
    stride: int = setting(60, quick=20, metavar="FRAMES", check=positive_int,
                          help="frames between the starts of the training windows")
    test: tuple[str, ...] = setting(("0", "3", "6", "9"), quick=("3",), metavar="INSTANCE",
                                    help="held-out instances")
    literal: bool = setting(False, help="also match with windows started from the data alone")

    def check(self) -> None:
        if not self.test:
            raise ValueError("test must name at least one held-out instance")
        if self.data is not None and self.quick:
            raise ValueError("quick selects the small synthetic harem; it cannot be used with data")


def _description(config: NonlinearConfig) -> str:
    if config.data is not None:
        return f"{Path(config.data).name} (SHA-1 {file_digest(config.data)[:12]})"
    if config.quick:
        return f"synthetic harem, 4 instances of 6 s, seed {HAREM_SEED}"
    return f"forcefit.datasets.load_harem() (12 instances, seed {HAREM_SEED})"


def _data(config: NonlinearConfig) -> tuple[TrajectorySet, HaremTruth | None]:
    """The data fitted and what generated them (None for a user's CSV)."""
    if config.data is not None:
        return read_csv(config.data, fps=config.fps), None
    if config.quick:
        return synthetic_harem(n_instances=4, durations=[6.0] * 4, seed=HAREM_SEED)
    return load_harem(return_truth=True)


def _store(path: Path, key: dict[str, Any], content: dict[str, Any]) -> None:
    write_json_atomically(path, {"key": key, **content})


# ---------------------------------------------------------------------------------------------
# radii


def radii_cell(config: NonlinearConfig, data: TrajectorySet, scan: int, cells: Path) -> dict[str, Any]:
    """One start strategy of the radius search: from the cache, or fitted and cached."""
    key = {"data": _description(config), "starts": config.starts, "seed": config.seed, "scan": scan,
           "width": WIDTH, "version": 3}
    path = cells / f"radii_scan{scan}_s{config.starts}_seed{config.seed}.json"
    stored = read_cell(path, key)
    if stored is not None:
        return {**stored, "scan": scan, "cached": True, "seconds": 0.0}
    began = time.perf_counter()
    fit = fit_radii(
        data, harem_library(width=WIDTH), starts=config.starts, seed=config.seed, scan=scan,
        verbose=config.verbose,
    )
    content = {
        "radii": fit.radii,
        "objective": fit.objective,
        "status": fit.status,
        "setup_seconds": fit.setup_seconds,
        "starts": json.loads(fit.starts.to_json(orient="records")),
        "coefficients": json.loads(fit.coefficients.to_json(orient="records")),
        "intervals": json.loads(fit.intervals.to_json(orient="records")),
        "refinements": json.loads(fit.refinements.to_json(orient="records")),
        "interval_threshold": fit.threshold,
        "correlation_time": fit.correlation_time,
        "profile_seconds": fit.profile_seconds,
    }
    _store(path, key, content)
    return {"key": key, **content, "scan": scan, "cached": False, "seconds": time.perf_counter() - began}


def starts_agreeing(starts: pd.DataFrame, tolerance: float = 0.05) -> int:
    """How many starts ended within ``tolerance`` BL (every radius) of the best start."""
    best = starts.loc[starts["rss"].idxmin(), list(RADII)].to_numpy(dtype=float)
    ends = starts[list(RADII)].to_numpy(dtype=float)
    return int((np.abs(ends - best).max(axis=1) <= tolerance).sum())


def profile_figure(
    profiles: dict[str, pd.DataFrame], fitted: dict[str, float], true: dict[str, float] | None
) -> Figure:
    """Profile RSS along each radius (the others at the optimum), the fitted (and true) radii marked."""
    figure = Figure(figsize=(10, 7))
    axes = figure.subplots(2, 2).ravel()
    for ax, name in zip(axes, RADII, strict=True):
        table = profiles[name]
        ax.plot(table[name], table["rss"], marker=".", lw=1)
        if true is not None:
            ax.axvline(true[name], color="k", ls="--", lw=1, label=f"true {true[name]:g} BL")
        ax.axvline(fitted[name], color="C3", ls=":", lw=1.5, label=f"fitted {fitted[name]:.3f} BL")
        ax.set_yscale("log")
        ax.set_xlabel(f"{name} radius (BL)")
        ax.set_ylabel("residual sum of squares")
        ax.legend(loc="best", fontsize=8)
    figure.suptitle("Velocity-fit objective along each radius (coefficients re-fitted by NNLS)")
    figure.tight_layout()
    return figure


# ---------------------------------------------------------------------------------------------
# trajectory matching


def match_cell(
    config: NonlinearConfig,
    train: TrajectorySet,
    velocity_fit: ForceModel,
    variant: str,
    cells: Path,
) -> dict[str, Any]:
    """One trajectory-matching fit: from the cache, or fitted and cached."""
    free = variant == "matched"
    key = {"data": _description(config), "test": list(config.test), "horizon": config.horizon,
           "stride": config.stride, "free_headings": free, "version": 3,
           "start": velocity_fit.coef_.round(12).tolist()}
    path = cells / f"match_{variant}_h{config.horizon}_s{config.stride}.json"
    stored = read_cell(path, key)
    if stored is not None:
        config.log(f"{variant}: reusing {path}")
        return stored
    config.log(f"{variant}: matching rollouts of {config.horizon} frames every {config.stride} frames")
    result = match_trajectories(
        train, velocity_fit, horizon=config.horizon, stride=config.stride, free_headings=free,
    )
    content = {
        "coef": result.model.coef_.tolist(),
        "status": result.status,
        "iterations": result.iterations,
        "setup_seconds": result.setup_seconds,
        "solve_seconds": result.solve_seconds,
        "n_windows": result.n_windows,
        "objective_rmse_before": result.rmse_before,
        "objective_rmse_after": result.rmse_after,
        "passes": json.loads(result.passes.to_json(orient="records")),
    }
    _store(path, key, content)
    config.log(f"{variant}: {result.status} after {result.iterations} iterations, "
         f"{result.solve_seconds:.0f} s")
    return {"key": key, **content}


def _with_coef(model: ForceModel, coef: Sequence[Sequence[float]]) -> ForceModel:
    table = model.coefficients_.copy()
    table["value"] = np.asarray(coef, dtype=float).reshape(-1)
    return ForceModel.from_coefficients(table, library=model.library_)


def matching_figure(rollouts: pd.DataFrame, coefficients: pd.DataFrame) -> Figure:
    """Held-out rollout RMSE per instance and fit; fitted coefficients against the truth.

    Without a truth (a ``truth`` column of NaN), the other fits' coefficients are drawn against
    the first fit's.
    """
    figure = Figure(figsize=(11, 4.5))
    left, right = figure.subplots(1, 2)
    fits = list(dict.fromkeys(rollouts["fit"]))
    means = rollouts.groupby(["instance", "fit"])["rmse"].mean().unstack("fit")[fits]
    x = np.arange(len(means.index))
    width = 0.8 / max(len(fits), 1)
    for k, fit in enumerate(fits):
        left.bar(x + (k - (len(fits) - 1) / 2) * width, means[fit].to_numpy(), width, label=fit)
    left.set_xticks(x, [f"instance {i}" for i in means.index])
    left.set_ylabel("rollout RMSE (BL), mean over moving mares")
    left.set_title("Held-out instances rolled from the first frame")
    left.legend(loc="best")
    shown = coefficients[coefficients["identified"]]
    reference = "truth" if shown["truth"].notna().any() else fits[0]
    for k, fit in enumerate(fits):
        if fit != reference:
            right.scatter(shown[reference], shown[fit], s=14, color=f"C{k}", label=fit)
    top = float(np.nanmax(shown[list(dict.fromkeys(["truth", *fits]))].to_numpy(dtype=float))) * 1.05
    right.plot([0, top], [0, top], color="k", lw=0.8)
    right.set_xlabel("true coefficient (BL/s)" if reference == "truth" else f"{reference} coefficient (BL/s)")
    right.set_ylabel("fitted coefficient (BL/s)")
    right.set_title("Shared per-mare coefficients (identified ones)")
    right.legend(loc="upper left", fontsize=8)
    figure.tight_layout()
    return figure


# ---------------------------------------------------------------------------------------------
# report


def _markdown(result: Result, description: str) -> str:
    summary = result.summary
    radii = result.tables["radii"]
    matching = result.tables["matching"]
    lines = [
        "# Fitted zone radii and trajectory matching",
        "",
        f"Data: {description}; "
        + (f"mares move by the thesis's six-term model with radii 4, 7, 9 and 10 BL and {WIDTH:g} BL zone "
           "edges, which the fits use too." if summary["radii"]["true"] is not None else
           f"the fits use the thesis's six-term library with {WIDTH:g} BL zone edges."),
        "",
        "## Radii fitted with the coefficients",
        "",
        f"{result.config.starts} random starts per strategy (seed {result.config.seed}); "
        "'scan sweeps' = grid sweeps of the profile objective before IPOPT.",
        "",
        "| scan sweeps | radius | true (BL) | fitted (BL) | error (BL) | starts at the best optimum |",
        "|---:|---|---:|---:|---:|---:|",
    ]
    for row in radii.itertuples():
        lines.append(
            f"| {row.scan} | {row.radius} | {_number(row.true, 'g')} | {row.fitted:.4f} | "
            f"{_number(row.error, '+.4f')} | "
            f"{row.starts_at_best}/{row.starts} |"
        )
    lines += [
        "",
        f"Seconds per IPOPT solve: median {summary['radii']['solve_seconds_median']:.1f}, "
        f"range {summary['radii']['solve_seconds_min']:.1f}-{summary['radii']['solve_seconds_max']:.1f}; "
        f"per scan sweep: median {summary['radii']['scan_seconds_median']:.1f}. "
        "Every start is in `radii_starts.csv`.",
        "",
        "![profiles](radii_profile.png)",
        "",
        "## Trajectory matching",
        "",
        f"Held out: instances {', '.join(result.config.test)}. Velocity fit: NNLS with shared "
        f"per-mare coefficients on the other instances. Matching windows: {result.config.horizon} "
        f"frames every {result.config.stride} frames. RMSE in BL. 'In-sample objective': the "
        "matching objective, window rollouts from the observed positions with the fitted window "
        "headings (for the velocity fit, the observed ones); 'windows': rollouts of the same "
        "length started from the data alone (held out: every window); 'rollouts': each held-out "
        "instance rolled from its first frame (eq. 4.8); 'coefficient error': mean absolute "
        "error of the identified coefficients against the truth.",
        "",
        "| fit | in-sample objective | in-sample windows | held-out windows | held-out rollouts | coefficient error | iterations | seconds |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for row in matching.itertuples():
        iterations = "" if math.isnan(row.iterations) else f"{int(row.iterations)}"
        seconds = "" if math.isnan(row.solve_seconds) else f"{row.solve_seconds:.0f}"
        lines.append(
            f"| {row.fit} | {row.insample_objective_rmse:.4f} | {row.insample_window_rmse:.4f} | "
            f"{row.heldout_window_rmse:.4f} | "
            f"{row.heldout_rollout_rmse:.4f} | {_number(row.coefficient_error, '.4f')} | {iterations} | {seconds} |"
        )
    change = summary["matching"]["heldout_rollout_change"]
    verdict = "lowers" if change < 0 else "does not lower"
    lines += [
        "",
        f"Trajectory matching {verdict} the held-out rollout RMSE: "
        f"{summary['matching']['heldout_rollout_rmse_velocity_fit']:.4f} -> "
        f"{summary['matching']['heldout_rollout_rmse_matched']:.4f} BL ({100 * change:+.1f} %), "
        f"lower in {summary['matching']['heldout_instances_lower']} of "
        f"{summary['matching']['heldout_instances']} held-out instances."
        + (" The generator puts white noise on the mares' velocities, for which the velocity fit is "
           "the least-squares estimator of the true coefficients; window rollouts also integrate "
           "that noise." if summary["radii"]["true"] is not None else ""),
        "",
        "![matching](matching.png)",
        "",
    ]
    return "\n".join(lines)


def run(config: NonlinearConfig | None = None) -> Result:
    """Run the study (see the module docstring) and write its files.

    Returns
    -------
    Result
        Tables ``radii``, ``radii_starts``, ``matching``, ``heldout_rollouts``,
        ``coefficients``; figures ``radii_profile`` and ``matching``.
    """
    config, out, clock = start(NonlinearConfig, config)
    cells = out / "cells"
    data, truth = _data(config)
    description = _description(config)
    unknown = [i for i in config.test if i not in data.instances]
    if unknown:
        raise ValueError(f"test names unknown instances {unknown}; the data have {list(data.instances)}")
    config.log(f"data: {description}")

    # -- radii ------------------------------------------------------------------------------------
    start_tables = []
    radius_rows = []
    fits = {}
    solve_seconds: list[float] = []
    scan_seconds: list[float] = []
    radii_cells = run_cells(
        "nonlinear", radii_cell, [(config, data, scan, cells) for scan in config.scans], config.n_jobs,
        config.verbose, f"radii from {config.starts} starts per strategy",
        lambda cell: f"radii, {cell['scan']} scan sweep(s)",
    )
    for scan, cell in zip(config.scans, radii_cells, strict=True):
        starts = pd.DataFrame(cell["starts"])
        starts.insert(0, "scan", scan)
        start_tables.append(starts)
        solve_seconds += list(starts["seconds"])
        if scan > 0:
            scan_seconds += list(starts["scan_seconds"] / scan)
        agreeing = starts_agreeing(starts)
        fits[scan] = cell
        for name in RADII:
            radius_rows.append(
                {
                    "scan": scan,
                    "radius": name,
                    "true": math.nan if truth is None else truth.radii[name],
                    "fitted": cell["radii"][name],
                    "error": math.nan if truth is None else cell["radii"][name] - truth.radii[name],
                    "starts_at_best": agreeing,
                    "starts": len(starts),
                }
            )
        shown = ", ".join(f"{n} {cell['radii'][n]:.3f}" for n in RADII)
        config.log(f"radii, {scan} scan sweep(s): {shown}; {agreeing}/{len(starts)} starts at the best")
    starts_table = pd.concat(start_tables, ignore_index=True)
    radii_table = pd.DataFrame(radius_rows)
    starts_table.to_csv(out / "radii_starts.csv", index=False)
    radii_table.to_csv(out / "radii.csv", index=False)
    best_scan = max(config.scans)
    best_radii = fits[best_scan]["radii"]
    config.log("profiles of the objective along each radius")
    profiles = _profiles(config, data, best_radii)
    true_radii = None if truth is None else truth.radii
    figure = profile_figure(profiles, best_radii, true_radii)
    profile_path = out / "radii_profile.png"
    figure.savefig(profile_path, dpi=120)

    # -- trajectory matching ------------------------------------------------------------------------
    train = data.subset([i for i in data.instances if i not in config.test])
    test = data.subset(list(config.test))
    velocity_fit = ForceModel(harem_library(width=WIDTH), grouping="shared").fit(train)
    models = {"velocity fit": velocity_fit}
    solver: dict[str, dict[str, Any]] = {}
    variants = ["matched"] + (["matched, data headings"] if config.literal else [])
    for variant in variants:
        cell = match_cell(config, train, velocity_fit, variant, cells)
        models[variant] = _with_coef(velocity_fit, cell["coef"])
        solver[variant] = cell
    if truth is None:
        true = np.full(velocity_fit.coef_.shape, math.nan)
    else:
        true = np.array([truth.coefficients(key[1]) for key in velocity_fit.groups_])
    rows = []
    rollout_tables = []
    coefficient_table = velocity_fit.coefficients_[["individual", "term", "identified"]].copy()
    coefficient_table["truth"] = true.reshape(-1)
    identified = np.asarray(velocity_fit.identified_, dtype=bool)
    for name, model in models.items():
        config.log(f"{name}: evaluating")
        errors = rollout_errors(model, test)
        errors.insert(0, "fit", name)
        rollout_tables.append(errors)
        coefficient_table[name] = model.coef_.reshape(-1)
        cell = solver.get(name, {})
        objective = (
            cell["objective_rmse_after"] if cell else solver["matched"]["objective_rmse_before"]
        )
        rows.append(
            {
                "fit": name,
                "insample_objective_rmse": objective,
                "insample_window_rmse": window_rmse(model, train, config.horizon, stride=config.stride),
                "heldout_window_rmse": window_rmse(model, test, config.horizon),
                "heldout_rollout_rmse": float(errors["rmse"].mean()),
                "coefficient_error": math.nan if truth is None else float(np.abs(model.coef_ - true)[identified].mean()),
                "iterations": float(cell.get("iterations", math.nan)),
                "solve_seconds": float(cell.get("solve_seconds", math.nan)),
                "status": cell.get("status", "nnls"),
            }
        )
    matching_table = pd.DataFrame(rows)
    rollouts = pd.concat(rollout_tables, ignore_index=True)
    matching_table.to_csv(out / "matching.csv", index=False)
    rollouts.to_csv(out / "heldout_rollouts.csv", index=False)
    coefficient_table.to_csv(out / "coefficients.csv", index=False)
    figure = matching_figure(rollouts, coefficient_table)
    matching_path = out / "matching.png"
    figure.savefig(matching_path, dpi=120)

    # -- summary ----------------------------------------------------------------------------------
    per_instance = rollouts.groupby(["instance", "fit"])["rmse"].mean().unstack("fit")
    seconds = clock()
    by_fit = matching_table.set_index("fit")
    before = float(by_fit.loc["velocity fit", "heldout_rollout_rmse"])
    after = float(by_fit.loc["matched", "heldout_rollout_rmse"])
    summary = {
        "config": config.record(),
        "data": description,
        "blas_threads": "as set by the environment (OPENBLAS_NUM_THREADS)",
        "radii": {
            "true": true_radii,
            "fitted": {str(scan): fits[scan]["radii"] for scan in config.scans},
            **_radius_errors(fits, true_radii, config.scans),
            "starts_at_best": {
                str(scan): starts_agreeing(starts_table[starts_table["scan"] == scan]) for scan in config.scans
            },
            "starts": config.starts,
            "solve_seconds_median": float(np.median(solve_seconds)),
            "solve_seconds_min": float(np.min(solve_seconds)),
            "solve_seconds_max": float(np.max(solve_seconds)),
            "scan_seconds_median": float(np.median(scan_seconds)) if scan_seconds else math.nan,
            # profile intervals (F rule with the residuals' correlation time, fit_radii's notes)
            "intervals": {
                str(scan): {row["radius"]: {k: row[k] for k in ("low", "high", "identified", "unbounded")}
                            for row in fits[scan]["intervals"]}
                for scan in config.scans
            },
            "profile_restarts": {str(scan): len(fits[scan]["refinements"]) for scan in config.scans},
            "objective_before_restarts": {
                str(scan): (fits[scan]["refinements"][0]["rss_from"] if fits[scan]["refinements"]
                            else fits[scan]["objective"])
                for scan in config.scans
            },
            "objective": {str(scan): fits[scan]["objective"] for scan in config.scans},
        },
        "matching": {
            "train": list(train.instances),
            "test": list(config.test),
            "horizon": config.horizon,
            "stride": config.stride,
            "rows": json.loads(matching_table.to_json(orient="records")),
            "heldout_rollout_rmse_velocity_fit": before,
            "heldout_rollout_rmse_matched": after,
            "heldout_rollout_change": after / before - 1.0,
            "lowers_heldout_rollout_rmse": after < before,
            "heldout_instances_lower": int((per_instance["matched"] < per_instance["velocity fit"]).sum()),
            "heldout_instances": int(len(per_instance)),
            "solver": {k: {kk: v[kk] for kk in ("status", "iterations", "solve_seconds", "setup_seconds", "n_windows", "passes")} for k, v in solver.items()},
        },
        "seconds": seconds,
    }
    result = Result(
        config,
        out,
        {
            "radii": radii_table,
            "radii_starts": starts_table,
            "matching": matching_table,
            "heldout_rollouts": rollouts,
            "coefficients": coefficient_table,
        },
        {"radii_profile": profile_path, "matching": matching_path},
        summary,
        seconds,
    )
    shown = [t.to_string(index=False, float_format=lambda v: f"{v:.4f}") for t in (radii_table, matching_table)]
    return finish(result, summary, _markdown(result, description), shown=shown)


def _radius_errors(
    fits: dict[int, dict[str, Any]], true: dict[str, float] | None, scans: Sequence[int]
) -> dict[str, Any]:
    """The fitted radii against the true ones (None without a truth)."""
    if true is None:
        return {"errors": None, "max_abs_error": None, "within_0.25_bl": None}
    errors = {str(scan): {n: fits[scan]["radii"][n] - true[n] for n in RADII} for scan in scans}
    return {
        "errors": errors,
        "max_abs_error": max(abs(fits[scan]["radii"][n] - true[n]) for scan in scans for n in RADII),
        "within_0.25_bl": all(abs(fits[scan]["radii"][n] - true[n]) < 0.25 for scan in scans for n in RADII),
    }


def _number(value: float, spec: str) -> str:
    return "n/a" if math.isnan(value) else format(value, spec)


def _profiles(config: NonlinearConfig, data: TrajectorySet, radii: dict[str, float]) -> dict[str, pd.DataFrame]:
    """Profile RSS along each radius, the others at ``radii`` (cached)."""
    step = 1.0 if config.quick else 0.25
    grids = {
        "repulsion": np.arange(0.5, 15.0 + 1e-9, step),
        "attraction": np.arange(0.5, 15.0 + 1e-9, step),
        "herder": np.arange(1.0, 20.0 + 1e-9, step),
        "synchronisation": np.arange(1.0, 20.0 + 1e-9, step),
    }
    key = {"data": _description(config), "radii": radii, "step": step, "version": 1}
    path = Path(config.out) / "cells" / "profiles.json"
    stored = read_cell(path, key)
    if stored is not None:
        return {name: pd.DataFrame(stored[name]) for name in RADII}
    library = harem_library(width=WIDTH)
    out = {}
    for name in RADII:
        values = np.unique(np.append(grids[name], radii[name]))
        out[name] = radii_profile(data, library, radii, name, values)
    _store(path, key, {name: json.loads(out[name].to_json(orient="records")) for name in RADII})
    return out


def headline_rows(summary: dict[str, Any]) -> list[tuple[str, str, str]]:
    """The combined report's rows: the radii of the last strategy, and what matching does held out."""
    radii = summary["radii"]
    fitted = radii["fitted"][max(radii["fitted"], key=int)]
    ours = ", ".join(f"{k} {v:.2f}" for k, v in fitted.items())
    rows = [("zone radii (BL)", "4, 7, 9, 10 by hand (§4.3.1)", ours)]
    matching = {row["fit"]: row for row in summary["matching"]["rows"]}
    if "matched" in matching:
        before = matching["velocity fit"]["heldout_rollout_rmse"]
        after = matching["matched"]["heldout_rollout_rmse"]
        rows.append(("held-out rollout RMSE, velocity fit -> trajectory matching (BL)", "not in the thesis",
                     f"{before:.3f} -> {after:.3f}"))
    return rows


#: the study's definition: its command line and ``python -m studies reproduce`` entry
STUDY = StudyDefinition(
    NonlinearConfig, run, headline_rows,
    description="Zone radii fitted with the coefficients, and trajectory matching, on the synthetic harem.",
)
main = STUDY.main
reproduce = STUDY.reproduce


__all__ = [
    "STUDY",
    "NonlinearConfig",
    "headline_rows",
    "main",
    "matching_figure",
    "profile_figure",
    "reproduce",
    "run",
    "starts_agreeing",
]

if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
