"""Which terms does a force model need? Every term ablated, with bootstrap intervals.

::

    python -m studies.ablation [--out DIR] [--quick] [--data FILE.csv [--fps FPS]] [--n-jobs N]
                               [--seed N] [--n-boot N] [--no-harem] [--no-sheep] [--fresh]

The thesis ablated one term by eye (the mares' medium-range attraction, section 4.5: the
shared-coefficient RMSE stayed at 1.68 BL without it). This study refits the model without each
of its terms in turn and measures, on held-out instances, how much worse it gets
(:func:`forcefit.selection.ablation`): the change of each metric is a paired difference over the
leave-one-instance-out folds, and its 95 % interval the percentile bootstrap over instances
resampled with replacement. It also gives every coefficient a bootstrap interval over instances
(:func:`forcefit.selection.bootstrap_coefficients`) and checks it against the generating truth.

Harem (:func:`forcefit.datasets.load_harem`; ``--quick``: four 8 s instances)
    the six-term model with shared coefficients; metrics held-out rollout RMSE, rollout
    directional error and one-step velocity R².
Sheep (``dogsim.datasets.herding_trajectories``; skipped with a message when not available)
    Strömbom's four terms, pooled coefficients relative to inertia (``target="heading"``); the
    held-out metric is the one-step directional error. Inertia is the reference term (its
    coefficient is 1), so the three other terms are ablated.

Your data: ``--data FILE.csv`` (a long CSV, :func:`forcefit.data.read_csv`; ``--fps`` for one
without an fps column) replaces the built-in data of every part that runs, its instances the
folds, as in :mod:`studies.model_selection`: ``--no-sheep`` ablates the harem model on it (a
herder and followers in body lengths), ``--no-harem`` Strömbom's sheep model (the simulator's
radii in m). The generating coefficients are then unknown, so no coverage of the truth is
reported; ``--quick`` only takes fewer resamples.

Bootstrap intervals over instances measure how much the coefficients vary between herding
instances, not the bias of the fit itself (see the study page, ``docs/studies/ablation.md``).

Files in ``--out`` (default ``results/ablation``): ``harem_ablation.csv``,
``harem_ablation_folds.csv``, ``harem_coefficients.csv``, ``sheep_ablation.csv``,
``sheep_ablation_folds.csv``, ``sheep_coefficients.csv``, the figures ``harem_ablation.png``,
``harem_coefficients.png``, ``sheep_ablation.png``, ``sheep_coefficients.png``,
``summary.json``, ``run.json`` and ``report.md``. Finished steps are cached in ``DIR/cache``
(keyed by the settings and the data file's content); ``--fresh`` ignores the cache.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from forcefit.data import TrajectorySet
from forcefit.model import ForceModel
from forcefit.selection import METRICS, ablation, bootstrap_coefficients
from forcefit.validation import number
from studies._common import (
    Cache,
    Progress,
    Result,
    StudyConfig,
    StudyDefinition,
    data_setting,
    file_digest,
    fmt,
    fps_setting,
    non_negative_int,
    optional,
    positive_int,
    read_data_csv,
    records,
    setting,
    start,
)
from studies.model_selection import (
    cache_settings,
    harem_model,
    harem_setup,
    run_parts,
    save_figure,
    sheep_model,
    sheep_setup,
    strombom_truth,
)

NAME = "ablation"

THESIS = {
    "rmse_shared_mean_bl": 1.68,
    "rmse_without_attraction_mean_bl": 1.68,
    "conclusion": (
        "the medium-range attraction took values of zero for four mares and below 0.03 for two; "
        "without it the RMSE was still 1.68 BL, so it can be removed (section 4.5)"
    ),
}

METRIC_LABELS = {
    "rmse": "held-out rollout RMSE (BL)",
    "directional_error": "held-out rollout directional error",
    "r2": "held-out one-step velocity R²",
    "step_directional_error": "held-out one-step directional error",
}

#: bootstrap resamples of the folds and refits of the coefficients: (default, quick)
N_BOOT = (2000, 500)
N_BOOT_COEFFICIENTS = (200, 100)


@dataclass(frozen=True)
class Config(StudyConfig):
    """Settings of the ablation study (each field's help is its option's in ``--help``).

    Parameters
    ----------
    quick : bool, default False
        Four 8 s harem instances, four short sheep episodes, fewer resamples.
    data : str or Path, optional
        A long CSV (``instance,frame,id,role,x,y[,fps]``) that replaces the built-in data of
        every part that runs (``harem=False`` or ``sheep=False`` to ablate one model only).
    fps : float, optional
        Frame rate of a ``data`` CSV without an ``fps`` column.
    seed : int, default 0
        Seed of the bootstrap resamples, of the quick harem and of the sheep episodes.
    harem, sheep : bool, default True
        Which parts to run.
    n_boot : int, optional
        Bootstrap resamples of the folds for the ablation intervals; default 2000 (quick 500).
    n_boot_coefficients : int, optional
        Bootstrap refits of the coefficients; default 200 (quick 100).
    confidence : float, default 0.95
        Level of the percentile intervals.
    cache : bool, default True
        Reuse finished steps from ``out/cache``.
    out, n_jobs, verbose
        As in :class:`~studies._common.StudyConfig`; the ``n_jobs`` workers run the refits.
    """

    study: ClassVar[str] = NAME

    quick: bool = setting(False, quick=True, help="small data, fewer resamples")
    data: str | Path | None = data_setting(
        "whose instances replace the built-in data of every part that runs (--no-sheep: ablate the harem "
        "model only)", "the built-in data",
    )
    fps: float | None = fps_setting()
    seed: int = setting(0, check=non_negative_int, help="seed of the resamples and the data")
    harem: bool = setting(True, help="skip the harem part")
    sheep: bool = setting(True, help="skip the sheep part")
    n_boot: int | None = setting(None, check=optional(positive_int),
                                 help=f"bootstrap resamples of the folds (default {N_BOOT[0]}; quick {N_BOOT[1]})")
    n_boot_coefficients: int | None = setting(
        None, check=optional(positive_int),
        help=f"bootstrap refits of the coefficients (default {N_BOOT_COEFFICIENTS[0]}; quick {N_BOOT_COEFFICIENTS[1]})",
    )
    confidence: float = setting(0.95, check=number(0, 1, low_open=True, high_open=True),
                                help="level of the bootstrap intervals")
    cache: bool = setting(True, option="--fresh", help="ignore the cache of finished steps")

    @property
    def boot(self) -> int:
        """The resamples of the folds run: ``n_boot``, or the default of the mode."""
        return self.n_boot if self.n_boot is not None else N_BOOT[self.quick]

    @property
    def boot_coefficients(self) -> int:
        """The refits of the coefficients run: ``n_boot_coefficients``, or the default of the mode."""
        if self.n_boot_coefficients is not None:
            return self.n_boot_coefficients
        return N_BOOT_COEFFICIENTS[self.quick]

    def cache_settings(self, part: str) -> dict[str, Any]:
        """What the cached steps of ``part`` depend on (:func:`studies.model_selection.cache_settings`),
        with the resamples run."""
        return cache_settings(self, part=part, n_boot=self.boot, n_boot_coefficients=self.boot_coefficients)


# -- figures ------------------------------------------------------------------------------------
def ablation_figure(table: pd.DataFrame, title: str) -> Figure:
    """Degradation (positive = worse without the term) with its bootstrap interval, per metric."""
    metrics = [m for m in METRICS if m in set(table["metric"])]
    terms = list(dict.fromkeys(table["term"]))
    fig = Figure(figsize=(4.0 * len(metrics), 0.5 * len(terms) + 1.6))
    axes = fig.subplots(1, len(metrics), sharey=True, squeeze=False)[0]
    y = np.arange(len(terms))[::-1]
    for ax, metric in zip(axes, metrics, strict=True):
        rows = table[table["metric"] == metric].set_index("term").loc[terms]
        value = rows["degradation"].to_numpy(dtype=float)
        err = np.vstack([value - rows["low"].to_numpy(dtype=float), rows["high"].to_numpy(dtype=float) - value])
        colours = ["tab:red" if d else "tab:grey" for d in rows["degrades"]]
        ax.barh(y, value, xerr=err, color=colours, alpha=0.85, capsize=3)
        ax.axvline(0.0, color="k", lw=0.8)
        ax.set_xlabel(f"worse without the term:\n{METRIC_LABELS[metric]}")
        ax.grid(axis="x", alpha=0.3)
    axes[0].set_yticks(y, terms)
    fig.suptitle(title)
    return fig


def coefficients_figure(table: pd.DataFrame, title: str, truth_column: str | None = "true") -> Figure:
    """Every coefficient with its bootstrap interval (and the true value), one panel per term."""
    terms = list(dict.fromkeys(table["term"]))
    individuals = list(dict.fromkeys(table["individual"]))
    ncols = min(3, len(terms))
    nrows = math.ceil(len(terms) / ncols)
    fig = Figure(figsize=(4.0 * ncols, 2.8 * nrows + 0.6))
    axes = np.atleast_1d(fig.subplots(nrows, ncols, squeeze=False)).ravel()
    x = np.arange(len(individuals))
    for ax, term in zip(axes, terms, strict=False):
        rows = table[table["term"] == term].set_index("individual").loc[individuals]
        est = rows["estimate"].to_numpy(dtype=float)
        low, high = rows["low"].to_numpy(dtype=float), rows["high"].to_numpy(dtype=float)
        # a percentile interval need not contain the estimate: draw both, not error bars
        ax.vlines(x, low, high, color="tab:blue", lw=2, alpha=0.6, label="95 % bootstrap interval")
        ax.plot(x, est, "o", color="tab:blue", label="fit to all data")
        if truth_column is not None and truth_column in rows:
            ax.plot(x, rows[truth_column].to_numpy(dtype=float), "rx", ms=8, label="truth")
        ax.set_xticks(x, individuals, rotation=45 if len(individuals) > 1 else 0)
        ax.set_title(term)
        ax.grid(alpha=0.3)
    for ax in axes[len(terms):]:
        ax.set_visible(False)
    axes[0].legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    return fig


# -- the study ----------------------------------------------------------------------------------
def _ablate(
    part: str, model: ForceModel, data: TrajectorySet, config: Config, cache: Cache, progress: Progress,
    result: Result,
) -> tuple[pd.DataFrame, pd.DataFrame, dict[str, Any]]:
    """Every term of ``model`` ablated on ``data`` and its coefficients bootstrapped, cached.

    Returns the ablation table, the coefficient intervals and the part's common summary keys;
    ``<part>_ablation`` and ``<part>_ablation_folds`` are added to the result's tables.
    """
    n_models = len([t for t in model.library.names if t != model.reference]) + 1
    with progress.step(f"{part}: ablation ({n_models} models, {config.boot} resamples)"):
        table, folds = cache.get(
            f"{part}_ablation",
            lambda: ablation(
                model, data, n_boot=config.boot, confidence=config.confidence,
                seed=config.seed, return_folds=True, n_jobs=config.n_jobs,
            ),
        )
    result.tables[f"{part}_ablation"] = table
    result.tables[f"{part}_ablation_folds"] = folds
    with progress.step(f"{part}: bootstrap of the coefficients ({config.boot_coefficients} refits)"):
        coefficients = cache.get(
            f"{part}_coefficients",
            lambda: bootstrap_coefficients(
                model, data, n_boot=config.boot_coefficients, confidence=config.confidence,
                seed=config.seed, n_jobs=config.n_jobs,
            ),
        )
    metrics = dict.fromkeys(table["metric"])
    summary = {
        "interval": f"{config.confidence:.0%} percentile bootstrap over folds ({config.boot} resamples)",
        "full_model": {m: float(table.loc[table["metric"] == m, "full"].iloc[0]) for m in metrics},
        "largest_degradation": {
            metric: str(rows.loc[rows["degradation"].idxmax(), "term"])
            for metric, rows in table.groupby("metric", sort=False)
        },
        "needed_terms": {
            metric: rows.loc[rows["degrades"], "term"].tolist() for metric, rows in table.groupby("metric", sort=False)
        },
        "ablation": records(table),
    }
    return table, coefficients, summary


def _covered(coefficients: pd.DataFrame) -> pd.Series:
    return (coefficients["low"] <= coefficients["true"]) & (coefficients["true"] <= coefficients["high"])


def _harem_part(
    config: Config, user: TrajectorySet | None, cache: Cache, progress: Progress, result: Result
) -> dict[str, Any]:
    with progress.step("harem: data"):
        if user is None:
            data, truth, description = harem_setup(config.quick, config.seed)
            model = harem_model(truth.library)
        else:
            data, truth, description = user, None, _described(config, user)
            model = harem_model()
    progress.say(f"{description}; ablating {len(model.library)} terms, leave one instance out")
    table, coefficients, common = _ablate("harem", model, data, config, cache, progress, result)
    result.figures["harem_ablation"] = save_figure(
        ablation_figure(table, f"Harem: each term ablated ({description})"), result.out / "harem_ablation.png"
    )
    intervals: dict[str, Any] = {"n_boot": config.boot_coefficients}
    if truth is not None:
        true_values = truth.shared.rename(columns={"value": "true"})[["individual", "term", "true"]]
        coefficients = coefficients.merge(true_values, on=["individual", "term"], how="left")
        coefficients["covered"] = _covered(coefficients)
        nonzero = coefficients["true"] > 0
        relative = (coefficients["estimate"] - coefficients["true"]).abs() / coefficients["true"]
        intervals.update(
            coverage_all=float(coefficients["covered"].mean()),
            coverage_nonzero_truth=float(coefficients.loc[nonzero, "covered"].mean()),
            median_relative_error_nonzero=float(relative[nonzero].median()),
        )
    intervals["note"] = (
        "intervals cover the variation between instances, not the bias of the fit from "
        "smoothed measurement noise (errors in the variables)"
    )
    result.tables["harem_coefficients"] = coefficients
    result.figures["harem_coefficients"] = save_figure(
        coefficients_figure(coefficients, "Harem: shared coefficients, bootstrap over instances"),
        result.out / "harem_coefficients.png",
    )
    rmse = table[table["metric"] == "rmse"].set_index("term")
    attraction = rmse.loc["attraction"] if "attraction" in rmse.index else None
    return {
        "data": description,
        "model": "six-term library, shared coefficients (one vector per mare), NNLS",
        "folds": "leave one instance out",
        **common,
        "attraction": None if attraction is None else {
            "rmse_full_bl": float(attraction["full"]),
            "rmse_without_bl": float(attraction["ablated"]),
            "change_bl": float(attraction["change"]),
            "interval_bl": [float(attraction["low"]), float(attraction["high"])],
            "thesis": THESIS,
        },
        "coefficients": intervals,
    }


def _sheep_part(
    config: Config, user: TrajectorySet | None, cache: Cache, progress: Progress, result: Result
) -> dict[str, Any]:
    with progress.step("sheep: data"):
        data, description = sheep_setup(config.quick, config.seed) if user is None else (user, _described(config, user))
    if data is None:
        progress.say(f"sheep {description}")
        return {"skipped": description}
    model = sheep_model()
    progress.say(f"{description}; ablating 3 terms (inertia is the reference), leave one episode out")
    table, coefficients, common = _ablate("sheep", model, data, config, cache, progress, result)
    result.figures["sheep_ablation"] = save_figure(
        ablation_figure(table, f"Sheep: each term ablated ({len(data)} episodes)"), result.out / "sheep_ablation.png"
    )
    truth = strombom_truth() if user is None else None
    if truth is not None:
        coefficients["true"] = [truth.get(t, 1.0 if t == "inertia" else np.nan) for t in coefficients["term"]]
        coefficients["covered"] = _covered(coefficients)
    result.tables["sheep_coefficients"] = coefficients
    result.figures["sheep_coefficients"] = save_figure(
        coefficients_figure(
            coefficients[coefficients["term"] != "inertia"],
            "Sheep: pooled coefficients relative to inertia, bootstrap over episodes",
            "true" if truth is not None else None,
        ),
        result.out / "sheep_coefficients.png",
    )
    return {
        "data": description,
        "model": "Strömbom's four terms, pooled, target 'heading' (coefficients relative to inertia)",
        "folds": "leave one episode out",
        **common,
        "coefficients": records(coefficients),
        "strombom_truth_relative_to_inertia": truth,
    }


def _described(config: Config, data: TrajectorySet) -> str:
    return f"{Path(config.data).name} (SHA-1 {file_digest(config.data)[:12]}): {len(data)} instances"


def run(config: Config | None = None) -> Result:
    """Run the study, write every table, figure and ``summary.json`` to ``config.out``.

    Returns
    -------
    Result
        Tables ``harem_ablation``, ``harem_ablation_folds``, ``harem_coefficients`` and their
        ``sheep_`` counterparts (of the parts run), and their figures.
    """
    config, _, clock = start(Config, config)
    summary: dict[str, Any] = {
        "study": NAME,
        "config": config.record(),
        "definitions": {
            "change": "ablated - full, mean over held-out folds (paired)",
            "degradation": "the change oriented so that positive means worse without the term (-change for r2)",
            "low_high": "percentile bootstrap interval of the degradation, folds resampled with replacement",
            "degrades": "low > 0: the model is worse without the term throughout the interval",
        },
        "thesis": THESIS,
    }
    user = read_data_csv(config.data, config.fps) if config.data is not None else None
    parts = {"harem": partial(_harem_part, config, user), "sheep": partial(_sheep_part, config, user)}
    return run_parts(config, clock, summary, parts, report)


def _ablation_lines(part: dict[str, Any]) -> list[str]:
    lines = [
        "| term | metric | full | without | worse by | interval | needed |",
        "|---|---|---:|---:|---:|---|---|",
    ]
    for r in part["ablation"]:
        lines.append(
            f"| {r['term']} | {r['metric']} | {fmt(r['full'], 4)} | {fmt(r['ablated'], 4)} | "
            f"{fmt(r['degradation'], 4)} | {fmt(r['low'], 4)} to {fmt(r['high'], 4)} | "
            f"{'yes' if r['degrades'] else 'no'} |"
        )
    return lines


def report(summary: dict[str, Any]) -> str:
    """``report.md``: the ablation tables, the coefficient intervals, the figures."""
    lines = ["# Every term ablated, with bootstrap intervals", ""]
    harem = summary.get("harem")
    if harem:
        lines += [f"Harem: {harem['data']}; {harem['model']}; {harem['folds']}; {harem['interval']}.", ""]
        lines += _ablation_lines(harem)
        attraction = harem.get("attraction")
        if attraction:
            lines += [
                "",
                f"Without the attraction the held-out RMSE goes from {fmt(attraction['rmse_full_bl'], 2)} "
                f"to {fmt(attraction['rmse_without_bl'], 2)} BL (change {fmt(attraction['change_bl'], 2)}, "
                f"interval {fmt(attraction['interval_bl'][0], 2)} to {fmt(attraction['interval_bl'][1], 2)}); "
                f"the thesis: {THESIS['rmse_shared_mean_bl']} to {THESIS['rmse_without_attraction_mean_bl']} BL "
                "(in-sample, on its own data).",
            ]
        c = harem["coefficients"]
        coverage = (
            f"cover {c['coverage_all']:.0%} of the true values ({c['coverage_nonzero_truth']:.0%} of the "
            f"non-zero ones); median relative error of the estimates {c['median_relative_error_nonzero']:.1%}"
            if "coverage_all" in c else "are in harem_coefficients.csv (no truth to cover for these data)"
        )
        lines += [
            "",
            f"Coefficient intervals ({c['n_boot']} bootstrap refits over instances) {coverage}. Note: {c['note']}.",
            "",
            "![harem ablation](harem_ablation.png)",
            "",
            "![harem coefficients](harem_coefficients.png)",
            "",
        ]
    sheep = summary.get("sheep")
    if sheep and "skipped" in sheep:
        lines += [f"Sheep: {sheep['skipped']}", ""]
    elif sheep:
        lines += [f"Sheep: {sheep['data']}; {sheep['model']}; {sheep['folds']}; {sheep['interval']}.", ""]
        lines += _ablation_lines(sheep)
        lines += ["", "| term | estimate | interval | Strömbom |", "|---|---:|---|---:|"]
        for r in sheep["coefficients"]:
            lines.append(
                f"| {r['term']} | {fmt(r['estimate'])} | {fmt(r['low'])} to {fmt(r['high'])} | "
                f"{fmt(r.get('true'))} |"
            )
        lines += ["", "![sheep ablation](sheep_ablation.png)", "", "![sheep coefficients](sheep_coefficients.png)", ""]
    lines += [f"Run time {summary['seconds']} s.", ""]
    return "\n".join(lines)


def headline_rows(summary: dict[str, Any]) -> list[tuple[str, str, str]]:
    """The combined report's row: the harem terms that held-out rollouts need."""
    needed = summary["harem"]["needed_terms"]["rmse"]
    return [("harem terms needed (held-out RMSE)", "attraction removable (§4.5)", ", ".join(needed))]


#: the study's definition: its command line and ``python -m studies reproduce`` entry
STUDY = StudyDefinition(
    Config, run, headline_rows,
    description="Ablate every term of the harem and sheep models, with bootstrap intervals.",
)
main = STUDY.main
reproduce = STUDY.reproduce


__all__ = [
    "N_BOOT",
    "N_BOOT_COEFFICIENTS",
    "STUDY",
    "THESIS",
    "Config",
    "ablation_figure",
    "coefficients_figure",
    "headline_rows",
    "main",
    "report",
    "reproduce",
    "run",
]

if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
