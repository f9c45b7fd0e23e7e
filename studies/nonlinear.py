"""Fitted zone radii and trajectory matching on the synthetic harem (casadi + IPOPT).

::

    python -m studies.nonlinear [--out DIR] [--quick] [--starts 8] [--seed 0] [--scans 0 1]
                                [--horizon 30] [--stride 60] [--test 0 3 6 9]
                                [--literal] [--quiet]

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

import argparse
import json
import math
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from forcefit.data import TrajectorySet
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
from studies._common import log, read_cell, run_cells, write_json_atomically, write_summary

#: the radii in the order of the tables
RADII = ("repulsion", "attraction", "herder", "synchronisation")
#: the generator's zone edge width (BL)
WIDTH = 1.0


@dataclass(frozen=True)
class NonlinearConfig:
    """Settings of the nonlinear study.

    Parameters
    ----------
    out : str or Path, default "results/nonlinear"
    starts : int, default 8
        Random starts of the radius search, per strategy.
    seed : int, default 0
        Seed of the starts.
    scans : tuple of int, default (0, 1)
        Start strategies: sweeps of grid scans before IPOPT (see :func:`fit_radii`).
    horizon : int, default 30
        Frames per matching window (1 s at 30 fps).
    stride : int, default 60
        Frames between the starts of the training windows (every other window).
    test : tuple of str, default ("0", "3", "6", "9")
        Held-out instances.
    literal : bool, default False
        Also match with windows started from the data alone.
    quick : bool, default False
        A small harem (4 instances of 6 s), 2 starts, one strategy: for tests.
    n_jobs : int, default 1
        joblib workers over the start strategies (the results do not depend on it).
    verbose : bool, default True
    """

    out: str | Path = "results/nonlinear"
    starts: int = 8
    seed: int = 0
    scans: tuple[int, ...] = (0, 1)
    horizon: int = 30
    stride: int = 60
    test: tuple[str, ...] = ("0", "3", "6", "9")
    literal: bool = False
    quick: bool = False
    n_jobs: int = 1
    verbose: bool = True

    def effective(self) -> NonlinearConfig:
        """The settings actually run (``quick`` applied), checked."""
        self.validate()
        if not self.quick:
            return self
        return replace(self, starts=min(self.starts, 2), scans=(1,), horizon=20, stride=20, test=("3",))

    def validate(self) -> None:
        """Raise ValueError naming the setting that is out of range."""
        for name in ("starts", "horizon", "stride"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {self.seed!r}")
        if not self.scans or any(isinstance(s, bool) or not isinstance(s, int) or s < 0 for s in self.scans):
            raise ValueError(f"scans must be a non-empty sequence of non-negative integers, got {self.scans!r}")
        if not self.test:
            raise ValueError("test must name at least one held-out instance")
        if isinstance(self.n_jobs, bool) or not isinstance(self.n_jobs, int) or self.n_jobs == 0:
            raise ValueError(f"n_jobs must be a non-zero integer, got {self.n_jobs!r}")


@dataclass
class NonlinearResult:
    """What :func:`run` produced: tables, figure paths, the summary and the run time."""

    config: NonlinearConfig
    out: Path
    tables: dict[str, pd.DataFrame] = field(default_factory=dict)
    figures: dict[str, Path] = field(default_factory=dict)
    summary: dict[str, Any] = field(default_factory=dict)
    seconds: float = 0.0


def _log(config: NonlinearConfig, message: str) -> None:
    log("nonlinear", config.verbose, message)


def _description(config: NonlinearConfig) -> str:
    if config.quick:
        return f"synthetic harem, 4 instances of 6 s, seed {HAREM_SEED}"
    return f"forcefit.datasets.load_harem() (12 instances, seed {HAREM_SEED})"


def _data(config: NonlinearConfig) -> tuple[TrajectorySet, HaremTruth]:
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
           "width": WIDTH, "version": 2}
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
    }
    _store(path, key, content)
    return {"key": key, **content, "scan": scan, "cached": False, "seconds": time.perf_counter() - began}


def starts_agreeing(starts: pd.DataFrame, tolerance: float = 0.05) -> int:
    """How many starts ended within ``tolerance`` BL (every radius) of the best start."""
    best = starts.loc[starts["rss"].idxmin(), list(RADII)].to_numpy(dtype=float)
    ends = starts[list(RADII)].to_numpy(dtype=float)
    return int((np.abs(ends - best).max(axis=1) <= tolerance).sum())


def profile_figure(profiles: dict[str, pd.DataFrame], fitted: dict[str, float], true: dict[str, float]) -> Figure:
    """Profile RSS along each radius (the others at the optimum), true and fitted marked."""
    figure = Figure(figsize=(10, 7))
    axes = figure.subplots(2, 2).ravel()
    for ax, name in zip(axes, RADII, strict=True):
        table = profiles[name]
        ax.plot(table[name], table["rss"], marker=".", lw=1)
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
        _log(config, f"{variant}: reusing {path}")
        return stored
    _log(config, f"{variant}: matching rollouts of {config.horizon} frames every {config.stride} frames")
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
    _log(config, f"{variant}: {result.status} after {result.iterations} iterations, "
         f"{result.solve_seconds:.0f} s")
    return {"key": key, **content}


def _with_coef(model: ForceModel, coef: Sequence[Sequence[float]]) -> ForceModel:
    table = model.coefficients_.copy()
    table["value"] = np.asarray(coef, dtype=float).reshape(-1)
    return ForceModel.from_coefficients(table, library=model.library_)


def matching_figure(rollouts: pd.DataFrame, coefficients: pd.DataFrame) -> Figure:
    """Held-out rollout RMSE per instance and fit; fitted coefficients against the truth."""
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
    for k, fit in enumerate(fits):
        right.scatter(shown["truth"], shown[fit], s=14, color=f"C{k}", label=fit)
    top = float(np.nanmax(shown[["truth", *fits]].to_numpy(dtype=float))) * 1.05
    right.plot([0, top], [0, top], color="k", lw=0.8)
    right.set_xlabel("true coefficient (BL/s)")
    right.set_ylabel("fitted coefficient (BL/s)")
    right.set_title("Shared per-mare coefficients (identified ones)")
    right.legend(loc="upper left", fontsize=8)
    figure.tight_layout()
    return figure


# ---------------------------------------------------------------------------------------------
# report


def _markdown(result: NonlinearResult, description: str) -> str:
    summary = result.summary
    radii = result.tables["radii"]
    matching = result.tables["matching"]
    lines = [
        "# Fitted zone radii and trajectory matching",
        "",
        f"Data: {description}; mares move by the thesis's six-term model with radii 4, 7, 9 and "
        f"10 BL and {WIDTH:g} BL zone edges, which the fits use too.",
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
            f"| {row.scan} | {row.radius} | {row.true:g} | {row.fitted:.4f} | {row.error:+.4f} | "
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
            f"{row.heldout_rollout_rmse:.4f} | {row.coefficient_error:.4f} | {iterations} | {seconds} |"
        )
    change = summary["matching"]["heldout_rollout_change"]
    verdict = "lowers" if change < 0 else "does not lower"
    lines += [
        "",
        f"Trajectory matching {verdict} the held-out rollout RMSE: "
        f"{summary['matching']['heldout_rollout_rmse_velocity_fit']:.4f} -> "
        f"{summary['matching']['heldout_rollout_rmse_matched']:.4f} BL ({100 * change:+.1f} %), "
        f"lower in {summary['matching']['heldout_instances_lower']} of "
        f"{summary['matching']['heldout_instances']} held-out instances. "
        "The generator puts white noise on the mares' velocities, for which the velocity fit is "
        "the least-squares estimator of the true coefficients; window rollouts also integrate "
        "that noise.",
        "",
        "![matching](matching.png)",
        "",
    ]
    return "\n".join(lines)


def run(config: NonlinearConfig | None = None) -> NonlinearResult:
    """Run the study (see the module docstring) and write its files."""
    started = time.perf_counter()
    config = (NonlinearConfig() if config is None else config).effective()
    out = Path(config.out)
    out.mkdir(parents=True, exist_ok=True)
    cells = out / "cells"
    data, truth = _data(config)
    description = _description(config)
    unknown = [i for i in config.test if i not in data.instances]
    if unknown:
        raise ValueError(f"test names unknown instances {unknown}; the data have {list(data.instances)}")
    _log(config, f"data: {description}")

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
                    "true": truth.radii[name],
                    "fitted": cell["radii"][name],
                    "error": cell["radii"][name] - truth.radii[name],
                    "starts_at_best": agreeing,
                    "starts": len(starts),
                }
            )
        shown = ", ".join(f"{n} {cell['radii'][n]:.3f}" for n in RADII)
        _log(config, f"radii, {scan} scan sweep(s): {shown}; {agreeing}/{len(starts)} starts at the best")
    starts_table = pd.concat(start_tables, ignore_index=True)
    radii_table = pd.DataFrame(radius_rows)
    starts_table.to_csv(out / "radii_starts.csv", index=False)
    radii_table.to_csv(out / "radii.csv", index=False)
    best_scan = max(config.scans)
    best_radii = fits[best_scan]["radii"]
    _log(config, "profiles of the objective along each radius")
    profiles = _profiles(config, data, best_radii)
    figure = profile_figure(profiles, best_radii, truth.radii)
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
    true = np.array([truth.coefficients(key[1]) for key in velocity_fit.groups_])
    rows = []
    rollout_tables = []
    coefficient_table = velocity_fit.coefficients_[["individual", "term", "identified"]].copy()
    coefficient_table["truth"] = true.reshape(-1)
    identified = np.asarray(velocity_fit.identified_, dtype=bool)
    for name, model in models.items():
        _log(config, f"{name}: evaluating")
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
                "coefficient_error": float(np.abs(model.coef_ - true)[identified].mean()),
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
    seconds = time.perf_counter() - started
    by_fit = matching_table.set_index("fit")
    before = float(by_fit.loc["velocity fit", "heldout_rollout_rmse"])
    after = float(by_fit.loc["matched", "heldout_rollout_rmse"])
    summary = {
        "config": {k: (str(v) if isinstance(v, Path) else v) for k, v in asdict(config).items()},
        "data": description,
        "blas_threads": "as set by the environment (OPENBLAS_NUM_THREADS)",
        "radii": {
            "true": truth.radii,
            "fitted": {str(scan): fits[scan]["radii"] for scan in config.scans},
            "errors": {
                str(scan): {n: fits[scan]["radii"][n] - truth.radii[n] for n in RADII}
                for scan in config.scans
            },
            "max_abs_error": max(
                abs(fits[scan]["radii"][n] - truth.radii[n]) for scan in config.scans for n in RADII
            ),
            "within_0.25_bl": all(
                abs(fits[scan]["radii"][n] - truth.radii[n]) < 0.25 for scan in config.scans for n in RADII
            ),
            "starts_at_best": {
                str(scan): starts_agreeing(starts_table[starts_table["scan"] == scan]) for scan in config.scans
            },
            "starts": config.starts,
            "solve_seconds_median": float(np.median(solve_seconds)),
            "solve_seconds_min": float(np.min(solve_seconds)),
            "solve_seconds_max": float(np.max(solve_seconds)),
            "scan_seconds_median": float(np.median(scan_seconds)) if scan_seconds else math.nan,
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
    write_summary(out, summary)
    result = NonlinearResult(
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
    (out / "report.md").write_text(_markdown(result, description))
    if config.verbose:
        print(radii_table.to_string(index=False, float_format=lambda v: f"{v:.4f}"))
        print(matching_table.to_string(index=False, float_format=lambda v: f"{v:.4f}"))
    _log(config, f"done in {seconds:.1f} s; files in {out}")
    return result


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


def reproduce(out: Path, quick: bool = False, n_jobs: int = 1, verbose: bool = True) -> NonlinearResult:
    """The study as ``python -m studies reproduce`` runs it, into ``out / "nonlinear"``."""
    return run(NonlinearConfig(out=Path(out) / "nonlinear", quick=quick, n_jobs=n_jobs, verbose=verbose))


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m studies.nonlinear",
        description="Zone radii fitted with the coefficients, and trajectory matching, on the synthetic harem.",
    )
    defaults = NonlinearConfig()
    parser.add_argument("--out", default=str(defaults.out), metavar="DIR")
    parser.add_argument("--quick", action="store_true", help="a small harem, 2 starts: for tests")
    parser.add_argument("--starts", type=int, default=defaults.starts)
    parser.add_argument("--seed", type=int, default=defaults.seed)
    parser.add_argument("--scans", type=int, nargs="+", default=list(defaults.scans), metavar="SWEEPS")
    parser.add_argument("--horizon", type=int, default=defaults.horizon, metavar="FRAMES")
    parser.add_argument("--stride", type=int, default=defaults.stride, metavar="FRAMES")
    parser.add_argument("--test", nargs="+", default=list(defaults.test), metavar="INSTANCE")
    parser.add_argument("--literal", action="store_true",
                        help="also match with windows started from the data alone")
    parser.add_argument("--quiet", action="store_true", help="do not print progress")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Command-line entry point; returns the exit status (2 on refused input)."""
    args = build_parser().parse_args(argv)
    config = NonlinearConfig(
        out=args.out,
        starts=args.starts,
        seed=args.seed,
        scans=tuple(args.scans),
        horizon=args.horizon,
        stride=args.stride,
        test=tuple(str(t) for t in args.test),
        literal=args.literal,
        quick=args.quick,
        verbose=not args.quiet,
    )
    try:
        run(config)
    except ValueError as error:
        print(f"studies.nonlinear: error: {error}", file=sys.stderr)
        return 2
    return 0


__all__ = [
    "NonlinearConfig",
    "NonlinearResult",
    "build_parser",
    "main",
    "matching_figure",
    "profile_figure",
    "reproduce",
    "run",
    "starts_agreeing",
]

if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
