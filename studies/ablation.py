"""Which terms does a force model need? Every term ablated, with bootstrap intervals.

::

    python -m studies.ablation [--out DIR] [--quick] [--n-jobs N] [--seed N] [--no-sheep]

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

Bootstrap intervals over instances measure how much the coefficients vary between herding
instances. They do not contain the bias of the fit itself: on the synthetic harem, measurement
noise smoothed by the Butterworth filter biases some coefficients by more than that variation
(errors in the variables), so the intervals miss some true values; the coverage is reported.

Files in ``--out`` (default ``results/ablation``): ``harem_ablation.csv``,
``harem_ablation_folds.csv``, ``harem_coefficients.csv``, ``sheep_ablation.csv``,
``sheep_ablation_folds.csv``, ``sheep_coefficients.csv``, the figures ``harem_ablation.png``,
``harem_coefficients.png``, ``sheep_ablation.png``, ``sheep_coefficients.png``,
``summary.json`` and ``report.md``. Finished steps are cached in ``DIR/cache``; ``--fresh`` ignores the cache.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from forcefit.selection import METRICS, ablation, bootstrap_coefficients
from studies._common import Cache, Progress, fmt, json_ready, records, write_summary
from studies.model_selection import (
    harem_model,
    harem_setup,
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


@dataclass(frozen=True)
class Config:
    """Settings of the ablation study.

    Parameters
    ----------
    out : str or Path, default "results/ablation"
    quick : bool, default False
        Four 8 s harem instances, four short sheep episodes, fewer resamples.
    seed : int, default 0
        Seed of the bootstrap resamples, of the quick harem and of the sheep episodes.
    n_jobs : int, default 1
        joblib workers (the numbers do not depend on it).
    harem, sheep : bool, default True
    n_boot : int, optional
        Bootstrap resamples of the folds for the ablation intervals; default 2000 (quick 500).
    n_boot_coefficients : int, optional
        Bootstrap refits of the coefficients; default 200 (quick 100).
    confidence : float, default 0.95
    cache : bool, default True
    verbose : bool, default True
    """

    out: str | Path = "results/ablation"
    quick: bool = False
    seed: int = 0
    n_jobs: int = 1
    harem: bool = True
    sheep: bool = True
    n_boot: int | None = None
    n_boot_coefficients: int | None = None
    confidence: float = 0.95
    cache: bool = True
    verbose: bool = True

    def validate(self) -> None:
        """Raise ValueError naming the setting that is out of range."""
        if isinstance(self.n_jobs, bool) or not isinstance(self.n_jobs, int) or self.n_jobs == 0:
            raise ValueError(f"n_jobs must be a non-zero integer, got {self.n_jobs!r}")
        for name in ("n_boot", "n_boot_coefficients"):
            value = getattr(self, name)
            if value is not None and (isinstance(value, bool) or not isinstance(value, int) or value < 1):
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        if not (isinstance(self.confidence, float | int) and 0 < self.confidence < 1):
            raise ValueError(f"confidence must be in (0, 1), got {self.confidence!r}")

    @property
    def boot(self) -> int:
        return self.n_boot if self.n_boot is not None else (500 if self.quick else 2000)

    @property
    def boot_coefficients(self) -> int:
        if self.n_boot_coefficients is not None:
            return self.n_boot_coefficients
        return 100 if self.quick else 200

    def cache_settings(self, part: str) -> dict[str, Any]:
        settings = {k: v for k, v in asdict(self).items() if k not in ("out", "n_jobs", "cache", "verbose")}
        settings.update(part=part, n_boot=self.boot, n_boot_coefficients=self.boot_coefficients)
        return settings


@dataclass
class Result:
    """What :func:`run` produced: every table and figure, the summary, the wall time."""

    config: Config
    out: Path
    tables: dict[str, pd.DataFrame] = field(default_factory=dict)
    figures: dict[str, Path] = field(default_factory=dict)
    summary: dict[str, Any] = field(default_factory=dict)
    seconds: float = 0.0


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


def _largest(table: pd.DataFrame) -> dict[str, str]:
    return {
        metric: str(rows.loc[rows["degradation"].idxmax(), "term"])
        for metric, rows in table.groupby("metric", sort=False)
    }


def _needed(table: pd.DataFrame) -> dict[str, list[str]]:
    return {
        metric: rows.loc[rows["degrades"], "term"].tolist()
        for metric, rows in table.groupby("metric", sort=False)
    }


# -- the study ----------------------------------------------------------------------------------
def _harem_part(config: Config, cache: Cache, progress: Progress, result: Result) -> dict[str, Any]:
    out = result.out
    with progress.step("harem: data"):
        data, truth, description = harem_setup(config.quick, config.seed)
        library = truth.library
        model = harem_model(library)
    progress.say(f"{description}; ablating {len(library)} terms, leave one instance out")
    with progress.step(f"harem: ablation ({len(library) + 1} models, {config.boot} resamples)"):
        table, folds = cache.get(
            "harem_ablation",
            lambda: ablation(
                model, data, n_boot=config.boot, confidence=config.confidence,
                seed=config.seed, return_folds=True, n_jobs=config.n_jobs,
            ),
        )
    result.tables["harem_ablation"] = table
    result.tables["harem_ablation_folds"] = folds
    result.figures["harem_ablation"] = save_figure(
        ablation_figure(table, f"Harem: each term ablated ({description})"), out / "harem_ablation.png"
    )
    with progress.step(f"harem: bootstrap of the coefficients ({config.boot_coefficients} refits)"):
        coefficients = cache.get(
            "harem_coefficients",
            lambda: bootstrap_coefficients(
                model, data, n_boot=config.boot_coefficients, confidence=config.confidence,
                seed=config.seed, n_jobs=config.n_jobs,
            ),
        )
    true_values = truth.shared.rename(columns={"value": "true"})[["individual", "term", "true"]]
    coefficients = coefficients.merge(true_values, on=["individual", "term"], how="left")
    coefficients["covered"] = (coefficients["low"] <= coefficients["true"]) & (
        coefficients["true"] <= coefficients["high"]
    )
    result.tables["harem_coefficients"] = coefficients
    result.figures["harem_coefficients"] = save_figure(
        coefficients_figure(coefficients, "Harem: shared coefficients, bootstrap over instances"),
        out / "harem_coefficients.png",
    )
    rmse = table[table["metric"] == "rmse"].set_index("term")
    attraction = rmse.loc["attraction"] if "attraction" in rmse.index else None
    nonzero = coefficients["true"] > 0
    return {
        "data": description,
        "model": "six-term library, shared coefficients (one vector per mare), NNLS",
        "folds": "leave one instance out",
        "interval": f"{config.confidence:.0%} percentile bootstrap over folds ({config.boot} resamples)",
        "full_model": {m: float(table.loc[table["metric"] == m, "full"].iloc[0]) for m in dict.fromkeys(table["metric"])},
        "largest_degradation": _largest(table),
        "needed_terms": _needed(table),
        "ablation": records(table),
        "attraction": None if attraction is None else {
            "rmse_full_bl": float(attraction["full"]),
            "rmse_without_bl": float(attraction["ablated"]),
            "change_bl": float(attraction["change"]),
            "interval_bl": [float(attraction["low"]), float(attraction["high"])],
            "thesis": THESIS,
        },
        "coefficients": {
            "n_boot": config.boot_coefficients,
            "coverage_all": float(coefficients["covered"].mean()),
            "coverage_nonzero_truth": float(coefficients.loc[nonzero, "covered"].mean()),
            "median_relative_error_nonzero": float(
                ((coefficients["estimate"] - coefficients["true"]).abs() / coefficients["true"])[nonzero].median()
            ),
            "note": (
                "intervals cover the variation between instances, not the bias of the fit from "
                "smoothed measurement noise (errors in the variables)"
            ),
        },
    }


def _sheep_part(config: Config, cache: Cache, progress: Progress, result: Result) -> dict[str, Any]:
    out = result.out
    with progress.step("sheep: data"):
        data, description = sheep_setup(config.quick, config.seed)
    if data is None:
        progress.say(f"sheep {description}")
        return {"skipped": description}
    model = sheep_model()
    progress.say(f"{description}; ablating 3 terms (inertia is the reference), leave one episode out")
    with progress.step(f"sheep: ablation (4 models, {config.boot} resamples)"):
        table, folds = cache.get(
            "sheep_ablation",
            lambda: ablation(
                model, data, n_boot=config.boot, confidence=config.confidence,
                seed=config.seed, return_folds=True, n_jobs=config.n_jobs,
            ),
        )
    result.tables["sheep_ablation"] = table
    result.tables["sheep_ablation_folds"] = folds
    result.figures["sheep_ablation"] = save_figure(
        ablation_figure(table, f"Sheep: each term ablated ({len(data)} episodes)"), out / "sheep_ablation.png"
    )
    with progress.step(f"sheep: bootstrap of the coefficients ({config.boot_coefficients} refits)"):
        coefficients = cache.get(
            "sheep_coefficients",
            lambda: bootstrap_coefficients(
                model, data, n_boot=config.boot_coefficients, confidence=config.confidence,
                seed=config.seed, n_jobs=config.n_jobs,
            ),
        )
    truth = strombom_truth()
    if truth is not None:
        coefficients["true"] = [truth.get(t, 1.0 if t == "inertia" else np.nan) for t in coefficients["term"]]
        coefficients["covered"] = (coefficients["low"] <= coefficients["true"]) & (
            coefficients["true"] <= coefficients["high"]
        )
    result.tables["sheep_coefficients"] = coefficients
    result.figures["sheep_coefficients"] = save_figure(
        coefficients_figure(
            coefficients[coefficients["term"] != "inertia"],
            "Sheep: pooled coefficients relative to inertia, bootstrap over episodes",
            "true" if truth is not None else None,
        ),
        out / "sheep_coefficients.png",
    )
    return {
        "data": description,
        "model": "Strömbom's four terms, pooled, target 'heading' (coefficients relative to inertia)",
        "folds": "leave one episode out",
        "interval": f"{config.confidence:.0%} percentile bootstrap over folds ({config.boot} resamples)",
        "full_model": {m: float(table.loc[table["metric"] == m, "full"].iloc[0]) for m in dict.fromkeys(table["metric"])},
        "largest_degradation": _largest(table),
        "needed_terms": _needed(table),
        "ablation": records(table),
        "coefficients": records(coefficients),
        "strombom_truth_relative_to_inertia": truth,
    }


def run(config: Config | None = None) -> Result:
    """Run the study, write every table, figure and ``summary.json`` to ``config.out``."""
    config = Config() if config is None else config
    config.validate()
    start = time.perf_counter()
    out = Path(config.out)
    out.mkdir(parents=True, exist_ok=True)
    progress = Progress(NAME, config.verbose)
    result = Result(config=config, out=out)
    summary: dict[str, Any] = {
        "study": NAME,
        "config": json_ready({k: v for k, v in asdict(config).items() if k != "verbose"}),
        "definitions": {
            "change": "ablated - full, mean over held-out folds (paired)",
            "degradation": "the change oriented so that positive means worse without the term (-change for r2)",
            "low_high": "percentile bootstrap interval of the degradation, folds resampled with replacement",
            "degrades": "low > 0: the model is worse without the term throughout the interval",
        },
        "thesis": THESIS,
    }
    cache_dir = out / "cache" if config.cache else None
    if config.harem:
        summary["harem"] = _harem_part(config, Cache(cache_dir, config.cache_settings("harem")), progress, result)
    if config.sheep:
        summary["sheep"] = _sheep_part(config, Cache(cache_dir, config.cache_settings("sheep")), progress, result)
    for name, table in result.tables.items():
        table.to_csv(out / f"{name}.csv", index=False)
    result.seconds = time.perf_counter() - start
    summary["timings_s"] = progress.timings
    summary["seconds"] = round(result.seconds, 2)
    summary["files"] = sorted([f"{n}.csv" for n in result.tables] + [p.name for p in result.figures.values()])
    summary["files"].append("report.md")
    write_summary(out, summary)
    (out / "report.md").write_text(report(json_ready(summary)))
    result.summary = summary
    progress.say(f"done in {result.seconds:.1f} s; wrote {out}")
    return result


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
        lines += [
            "",
            f"Coefficient intervals ({c['n_boot']} bootstrap refits over instances) cover "
            f"{c['coverage_all']:.0%} of the true values ({c['coverage_nonzero_truth']:.0%} of the "
            f"non-zero ones); median relative error of the estimates {c['median_relative_error_nonzero']:.1%}. "
            f"Note: {c['note']}.",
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


def reproduce(out: Path, quick: bool = False, n_jobs: int = 1, verbose: bool = True) -> Result:
    """The study as ``python -m studies reproduce`` runs it, into ``out / "ablation"``."""
    return run(Config(out=Path(out) / NAME, quick=quick, n_jobs=n_jobs, verbose=verbose))


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m studies.ablation",
        description="Ablate every term of the harem and sheep models, with bootstrap intervals.",
    )
    parser.add_argument("--out", default="results/ablation", metavar="DIR",
                        help="directory for tables, figures and summary.json (default results/ablation)")
    parser.add_argument("--quick", action="store_true", help="small data, fewer resamples")
    parser.add_argument("--seed", type=int, default=0, help="seed of the resamples and the data (0)")
    parser.add_argument("--n-jobs", type=int, default=1, help="joblib workers (default 1)")
    parser.add_argument("--n-boot", type=int, default=None, help="bootstrap resamples of the folds (2000)")
    parser.add_argument("--no-harem", action="store_true", help="skip the harem part")
    parser.add_argument("--no-sheep", action="store_true", help="skip the sheep part")
    parser.add_argument("--fresh", action="store_true", help="ignore the cache of finished steps")
    parser.add_argument("--quiet", action="store_true", help="do not print progress")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Command-line entry point; returns the exit status (2 on refused settings)."""
    args = build_parser().parse_args(argv)
    config = Config(
        out=args.out, quick=args.quick, seed=args.seed, n_jobs=args.n_jobs, n_boot=args.n_boot,
        harem=not args.no_harem, sheep=not args.no_sheep, cache=not args.fresh,
        verbose=not args.quiet,
    )
    try:
        run(config)
    except ValueError as exc:
        print(f"\nstudies.ablation: error: {exc}", file=sys.stderr)
        return 2
    return 0


__all__ = [
    "THESIS",
    "Config",
    "Result",
    "ablation_figure",
    "coefficients_figure",
    "main",
    "report",
    "reproduce",
    "run",
]

if __name__ == "__main__":
    raise SystemExit(main())
