"""Sheep-coefficient recovery: forcefit's Strömbom library fitted to dogsim's sheep, truth known.

::

    python -m studies.sheep_recovery [--out DIR] [--quick] [--sizes 5 25 50 100]
        [--noise 0.1 0.3 0.6 1.0] [--noise-sheep 25] [--replicates 5] [--episodes 4]
        [--max-steps 250] [--seed 0] [--n-jobs 1] [--quiet]

dogsim's sheep (:mod:`dogsim.flock`) step a constant ``delta`` along
``unit(h H_prev + c C + rho_a R_a + rho_s R_s + e eps)`` (thesis eq. 2.5) with the weights of
:class:`dogsim.flock.FlockParams` (h, c, rho_a, rho_s, e = 0.5, 1.05, 2, 1, 0.3). Only the
direction of a step carries information, so forcefit's sheep library
(:func:`forcefit.library.sheep`) is fitted with the ``"heading"`` target and inertia as the
reference, and the coefficients it returns are the ratios c/h = 2.1, rho_a/h = 4 and
rho_s/h = 2. The study measures how well they come back.

Cells. One cell is (flock size N, noise e, replicate k): episodes ``k E .. (k + 1) E - 1`` of the
root seed (``E = --episodes``) under the heuristic dog (:func:`dogsim.runner.run`, at most
``--max-steps`` steps each), turned into forcefit trajectories
(:func:`dogsim.datasets.recording_to_trajectories`) and fitted three ways by
:class:`forcefit.model.ForceModel`, one pooled coefficient vector each (``min_speed=0.5``,
``min_displacement=0``: lengths are metres, a sheep steps 1 m or stands):

``heading``
    the default heading fit: linear (perpendicular) start, then the cosine refinement
    (``heading_loss="cosine"``);
``perpendicular``
    the linear fit alone (``heading_loss="perpendicular"``), biased by errors in variables;
``heading_dog_of_step``
    the default fit of the trajectories paired as the sheep responded to them
    (``pairing="response"`` of :func:`~dogsim.datasets.recording_to_trajectories`: the dog moves
    first, so the sheep's step from frame t answers the dog of frame t + 1), where the recorded
    pairing gives the sheep of frame t the dog of frame t. This diagnostic fit shows what that
    one-frame offset costs.

Two sweeps: flock sizes ``--sizes`` at the default noise, and noise levels ``--noise`` at
``--noise-sheep`` sheep (the two share their common cell). Every replicate's ratios go into
``cells.csv``; per sweep point and fit, ``estimates.csv`` has the mean over the replicates with a
95 % Student-t interval across replicates, the relative error against the truth, and the
fraction of design rows in which each term acts (``activity.csv`` per replicate).

Convergence. The cosine refinement starts from the linear solution; every cosine fit is also
refined from the true ratios (:func:`forcefit.model.refine_heading` over the same terms). When
that ends higher, the default fit stalled below a better point (``convergence.csv``); the
objective is the mean cosine between observed heading and predicted force, one minus the mean
:func:`forcefit.metrics.directional_error`, and the smallest predicted force over the rows at
the fit (``min_force``) shows whether it stopped where a row's force passes through zero, a kink
of the objective.

Files in ``--out`` (default ``results/sheep_recovery``): ``cells.csv``, ``estimates.csv``,
``activity.csv``, ``convergence.csv``, ``recovery.png`` (recovered ratio per term against the
truth, across flock sizes and noise levels, for the three fits), ``relative_error.png`` (the two
cosine fits' relative errors, zoomed in), ``summary.json`` (settings, truth, the thesis's
statement, the estimates, the headline), ``run.json`` (times, directory), ``report.md``;
``cache/`` holds one JSON file per cell, so an interrupted run resumes and a changed setting
recomputes only the cells it touches.

The study has no ``--data``: what it measures is the error against coefficients the simulator
was given, across flock sizes and noise levels it sets; a recording of real sheep has neither.
Fit one with ``forcefit fit --library sheep FILE.csv`` (or :class:`~forcefit.model.ForceModel`
with :func:`forcefit.library.sheep` and ``target="heading"``).

The thesis (section 2.1, eqs. 2.1-2.6) states the model but none of its numbers: the weights
"are heuristically chosen". The truth used here is therefore dogsim's ``FlockParams``, the values
of Strömbom et al. (2014).
"""

from __future__ import annotations

import math
import shlex
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from dogsim.datasets import recording_to_trajectories
from dogsim.env import HerdingConfig
from dogsim.flock import FlockParams
from dogsim.runner import run as run_episodes
from forcefit.library import DesignMatrix, sheep
from forcefit.metrics import mean_directional_error
from forcefit.model import ForceModel, refine_heading
from studies._common import (
    Progress,
    Result,
    StudyConfig,
    StudyDefinition,
    digest,
    finish,
    integer_at_least,
    json_ready,
    markdown_table,
    non_negative_int,
    non_negative_number,
    positive_int,
    read_cell,
    records,
    run_cells,
    sequence_of,
    setting,
    start,
    write_json_atomically,
)

#: bump when a cell's computation changes (invalidates the cache)
CELL_VERSION = 2
#: the fitted ratios: forcefit term name -> (Strömbom weight, its symbol)
TERMS = {
    "centre_attraction": ("c", "c/h"),
    "repulsion": ("rho_a", "rho_a/h"),
    "dog_repulsion": ("rho_s", "rho_s/h"),
}
#: the three fits of every cell: name -> description
FITS = {
    "heading": "heading target, cosine refinement (the default)",
    "perpendicular": "heading target, perpendicular component only (linear)",
    "heading_dog_of_step": "heading target, cosine refinement, dog one frame later (the position the sheep saw)",
}
#: the fit thresholds: the simulator's lengths are metres, a sheep steps 1 m or stands
MIN_SPEED = 0.5
MIN_DISPLACEMENT = 0.0
#: a cosine fit whose objective is below the one reached from the truth by more than this stalled
GAP_TOLERANCE = 1e-7
#: what the thesis says about the sheep model's numbers
THESIS = {
    "section": "2.1 (Sheep Model), eqs. 2.1-2.6",
    "equation": "H_i = h H^_i + c C^_i + rho_A R^A_i + rho_S R^S_i + e eps_i (eq. 2.5); A'_i = A_i + delta H^_i (eq. 2.4)",
    "values": None,
    "statement": (
        "The coefficients h, c, rho_A, rho_S, and e, which refer to the strengths of their "
        "corresponding forces, are heuristically chosen."
    ),
    "stated_numbers": (
        "field 300 m x 300 m, sheep start uniformly in [75, 150]^2 (section 2.1); dog 1.5 times "
        "as fast as a sheep while collecting and 0.6 times while driving, collecting threshold "
        "r = 2 N^(2/3), driving point 2 sqrt(N) from the centre on the goal-centre line, beyond the centre (section 2.2). No value of h, c, "
        "rho_A, rho_S, e, delta, r_a or r_s."
    ),
}
DEFAULT_SIZES = (5, 25, 50, 100)
DEFAULT_NOISE = (0.1, 0.3, 0.6, 1.0)


@dataclass(frozen=True)
class SheepRecoveryConfig(StudyConfig):
    """Settings of the sheep-coefficient recovery study (each field's help is its option's in ``--help``).

    Parameters
    ----------
    flock_sizes : tuple of int, default (5, 25, 50, 100)
        Flock sizes of the size sweep (at the default noise, e = 0.3); at least 2 sheep each
        (``--sizes``; quick (10, 25, 50)).
    noise_levels : tuple of float, default (0.1, 0.3, 0.6, 1.0)
        Noise weights e of the noise sweep; empty to skip it (``--noise``; quick (0.1, 0.3, 1.0)).
    noise_sheep : int, default 25
        Flock size of the noise sweep.
    n_replicates : int, default 5
        Independent replicates per sweep point (at least 2: the intervals are across them;
        ``--replicates``; quick 3).
    n_episodes : int, default 4
        Episodes per replicate; replicate k runs episodes ``k * n_episodes ..`` of ``seed``
        (``--episodes``; quick 2).
    max_steps : int, default 250
        Time limit of an episode (at least 3: a fitted row needs a step before and after it;
        quick 150).
    seed : int, default 0
        Root seed of the episodes (:func:`dogsim.runner.run`).
    out, quick, n_jobs, verbose
        As in :class:`~studies._common.StudyConfig` (``out`` default ``results/sheep_recovery``);
        the ``n_jobs`` workers run the cells.
    """

    study: ClassVar[str] = "sheep_recovery"

    flock_sizes: tuple[int, ...] = setting(
        DEFAULT_SIZES, option="--sizes", metavar="N", quick=(10, 25, 50), check=sequence_of(integer_at_least(2)),
        help="flock sizes of the size sweep, at the default noise",
    )
    noise_levels: tuple[float, ...] = setting(
        DEFAULT_NOISE, option="--noise", metavar="E", nargs="*", quick=(0.1, 0.3, 1.0),
        check=sequence_of(non_negative_number, empty=True), help="noise weights e of the noise sweep; none to skip it",
    )
    noise_sheep: int = setting(25, metavar="N", check=integer_at_least(2), help="flock size of the noise sweep")
    n_replicates: int = setting(5, option="--replicates", quick=3, check=integer_at_least(2),
                                help="independent replicates per sweep point; the intervals are across them")
    n_episodes: int = setting(4, option="--episodes", quick=2, check=positive_int, help="episodes per replicate")
    max_steps: int = setting(250, quick=150, check=integer_at_least(3), help="time limit of an episode")
    seed: int = setting(0, check=non_negative_int, help="root seed of the episodes")


# -- truth ----------------------------------------------------------------------------------------
def truth(params: FlockParams | None = None) -> dict[str, float]:
    """The ratios the heading fit should return: c/h, rho_a/h, rho_s/h by forcefit term name.

    Parameters
    ----------
    params : dogsim.flock.FlockParams, optional
        The defaults when not given.

    Returns
    -------
    dict of str to float
    """
    params = FlockParams() if params is None else params
    return {term: getattr(params, weight) / params.h for term, (weight, _) in TERMS.items()}


# -- one cell -------------------------------------------------------------------------------------
def model(params: FlockParams, heading_loss: str = "cosine") -> ForceModel:
    """The study's force model of dogsim's sheep: the Strömbom library of ``params``, heading target.

    Pooled, inertia the reference, the study's thresholds (:data:`MIN_SPEED`,
    :data:`MIN_DISPLACEMENT`); ``heading_loss`` ``"cosine"`` or ``"perpendicular"``.
    """
    return ForceModel(
        library=sheep(r_a=params.r_a, r_s=params.r_s, n_neighbours=params.n_neighbours),
        target="heading",
        heading_loss=heading_loss,
        grouping="pooled",
        min_speed=MIN_SPEED,
        min_displacement=MIN_DISPLACEMENT,
    )


def _objective(design: DesignMatrix, coef: np.ndarray) -> tuple[float, float]:
    """The cosine refinement's objective at ``coef`` (the mean cosine), and the smallest predicted force."""
    force = np.einsum("rak,k->ra", design.features, coef)
    return 1.0 - mean_directional_error(force, design.headings), float(np.linalg.norm(force, axis=-1).min())


def _fit(design: DesignMatrix, heading_loss: str, params: FlockParams) -> tuple[ForceModel, dict[str, Any]]:
    """One fit of a cell: the model's ratios, the objective at the fit and at the truth.

    A cosine fit is also refined from the true ratios (:func:`forcefit.model.refine_heading`, over
    the terms the fit identified): ``from_truth`` and its objective.
    """
    fitted = model(params, heading_loss).fit_design(design)
    names = list(fitted.terms_)
    coef, identified = fitted.coef_[0], fitted.identified_[0]
    result: dict[str, Any] = {
        "ratios": {t: (float(coef[names.index(t)]) if identified[names.index(t)] else None) for t in TERMS},
        "identified": {t: bool(identified[names.index(t)]) for t in TERMS},
        "n_rows": int(fitted.n_rows_[0]),
    }
    true = truth(params)
    at_truth = np.array([1.0 if name == fitted.reference else true[name] for name in names])
    result["mean_cosine"], result["min_force"] = _objective(design, coef)
    result["mean_cosine_at_truth"], _ = _objective(design, at_truth)
    if heading_loss == "cosine":
        start = np.where(identified, at_truth, coef)
        again, _ = refine_heading(design.features, design.headings, start, names.index(fitted.reference), identified)
        result["from_truth"] = {t: float(again[names.index(t)]) for t in TERMS}
        result["mean_cosine_from_truth"], _ = _objective(design, again)
    return fitted, result


def _activity(fitted: ForceModel) -> dict[str, dict[str, float]]:
    table = fitted.activity_.set_index("term")
    return {
        t: {"active_fraction": float(table.loc[t, "active_fraction"]), "rms": float(table.loc[t, "rms"])}
        for t in TERMS
    }


def recovery_cell(spec: dict[str, Any], cache: str) -> dict[str, Any]:
    """Simulate one replicate, fit it three ways, and cache the result (or read it back).

    Parameters
    ----------
    spec : dict
        JSON-ready: ``version``, ``n_sheep``, ``e``, ``replicate``, ``episodes`` (first, stop),
        ``seed``, ``max_steps``, ``flock`` (every :class:`~dogsim.flock.FlockParams` field),
        ``min_speed``, ``min_displacement``; it names the cache file.
    cache : str
        Directory of the cache files.

    Returns
    -------
    dict
        ``key`` (the spec), the episodes' ``steps`` and ``success``, ``fits`` (per fit: the
        ``ratios`` by term, None where the term is not identified, ``identified`` and
        ``n_rows``), ``activity`` (per design, ``"recorded"`` and ``"dog_of_step"``: per term the
        fraction of rows in which it acts and its RMS), ``seconds`` and ``cached``.
    """
    path = Path(cache) / f"cell_n{spec['n_sheep']}_e{spec['e']:g}_r{spec['replicate']}_{digest(spec)}.json"
    stored = read_cell(path, spec)
    if stored is not None:
        return {**stored, "cached": True}
    started = time.perf_counter()
    params = FlockParams(**spec["flock"])
    first, stop = spec["episodes"]
    result = run_episodes(
        "heuristic", spec["n_sheep"], seed=spec["seed"], episodes=list(range(first, stop)),
        config=HerdingConfig(flock=params), max_steps=spec["max_steps"], record=True,
    )
    designs = {  # the recorded pairing, and the dog of frame t + 1 that the sheep's step from t answered
        pairing: model(params).design(recording_to_trajectories(result.recording, result.episode_ids, pairing=pairing))
        for pairing in ("state", "response")
    }
    fits: dict[str, Any] = {}
    fitted, fits["heading"] = _fit(designs["state"], "cosine", params)
    activity = {"recorded": _activity(fitted)}
    _, fits["perpendicular"] = _fit(designs["state"], "perpendicular", params)
    fitted, fits["heading_dog_of_step"] = _fit(designs["response"], "cosine", params)
    activity["dog_of_step"] = _activity(fitted)
    record = {
        "key": spec,
        "steps": [int(s) for s in result.steps],
        "success": [bool(s) for s in result.success],
        "fits": fits,
        "activity": activity,
        "seconds": time.perf_counter() - started,
    }
    write_json_atomically(path, record)
    return {**record, "cached": False}


def sweep_points(config: SheepRecoveryConfig) -> list[tuple[str, int, float]]:
    """``(sweep, n_sheep, e)`` of both sweeps, in the order of the tables: flock sizes, then noise."""
    default_e = FlockParams().e
    points = [("flock_size", int(n), default_e) for n in config.flock_sizes]
    return points + [("noise", int(config.noise_sheep), float(e)) for e in config.noise_levels]


def cell_specs(config: SheepRecoveryConfig) -> list[dict[str, Any]]:
    """The cells of both sweeps, each once (the sweeps share the cell at the default noise).

    Parameters
    ----------
    config : SheepRecoveryConfig
        Effective settings.

    Returns
    -------
    list of dict
        JSON-ready specs for :func:`recovery_cell`, the most expensive (largest flocks) first.
    """
    specs: dict[str, dict[str, Any]] = {}
    for _, n_sheep, e in sweep_points(config):
        flock = json_ready(FlockParams(e=e).to_dict())
        for k in range(config.n_replicates):
            spec = {
                "version": CELL_VERSION,
                "n_sheep": n_sheep,
                "e": float(e),
                "replicate": k,
                "episodes": [k * config.n_episodes, (k + 1) * config.n_episodes],
                "seed": int(config.seed),
                "max_steps": int(config.max_steps),
                "flock": flock,
                "min_speed": MIN_SPEED,
                "min_displacement": MIN_DISPLACEMENT,
            }
            specs.setdefault(digest(spec), spec)
    return sorted(specs.values(), key=lambda s: (-s["n_sheep"], s["e"], s["replicate"]))


# -- tables ---------------------------------------------------------------------------------------
def cells_table(cells: list[dict[str, Any]]) -> pd.DataFrame:
    """One row per cell, fit and term: the replicate's ratio next to the truth.

    Parameters
    ----------
    cells : list of dict
        Records of :func:`recovery_cell`.

    Returns
    -------
    DataFrame
        Columns n_sheep, e, replicate, fit, term, ratio, truth, relative_error, identified,
        n_rows, mean_cosine (the heading objective at the fit), mean_cosine_at_truth,
        ratio_from_truth and mean_cosine_from_truth (cosine fits: the same objective maximised
        from the true ratios), objective_gap (the best of those objectives minus the fit's:
        positive when the fit stopped short of a higher point), min_force (smallest predicted
        force over the rows at the fit), n_episodes, n_success, mean_steps.
    """
    rows = []
    for cell in cells:
        spec = cell["key"]
        true = truth(FlockParams(**spec["flock"]))
        for fit in FITS:
            result = cell["fits"][fit]
            best = result.get("mean_cosine_from_truth", result["mean_cosine_at_truth"])
            for term in TERMS:
                value = result["ratios"][term]
                ratio = math.nan if value is None else float(value)
                again = result.get("from_truth", {}).get(term)
                again = math.nan if again is None or value is None else float(again)
                rows.append(
                    {
                        "n_sheep": spec["n_sheep"],
                        "e": spec["e"],
                        "replicate": spec["replicate"],
                        "fit": fit,
                        "term": term,
                        "ratio": ratio,
                        "truth": true[term],
                        "relative_error": ratio / true[term] - 1.0,
                        "identified": result["identified"][term],
                        "n_rows": result["n_rows"],
                        "mean_cosine": result["mean_cosine"],
                        "mean_cosine_at_truth": result["mean_cosine_at_truth"],
                        "ratio_from_truth": again,
                        "mean_cosine_from_truth": result.get("mean_cosine_from_truth", math.nan),
                        "objective_gap": best - result["mean_cosine"],
                        "min_force": result["min_force"],
                        "n_episodes": len(cell["steps"]),
                        "n_success": int(sum(cell["success"])),
                        "mean_steps": float(np.mean(cell["steps"])),
                    }
                )
    return pd.DataFrame(rows)


def activity_table(cells: list[dict[str, Any]]) -> pd.DataFrame:
    """One row per cell, design and term: the fraction of design rows in which the term acts.

    Parameters
    ----------
    cells : list of dict
        Records of :func:`recovery_cell`.

    Returns
    -------
    DataFrame
        Columns n_sheep, e, replicate, design (``recorded`` or ``dog_of_step``), term,
        active_fraction, rms.
    """
    rows = []
    for cell in cells:
        spec = cell["key"]
        for design, terms in cell["activity"].items():
            for term, values in terms.items():
                rows.append(
                    {
                        "n_sheep": spec["n_sheep"],
                        "e": spec["e"],
                        "replicate": spec["replicate"],
                        "design": design,
                        "term": term,
                        **values,
                    }
                )
    return pd.DataFrame(rows)


def estimate_table(
    cells: pd.DataFrame, activity: pd.DataFrame, points: list[tuple[str, int, float]]
) -> pd.DataFrame:
    """Mean ratio over the replicates per sweep point, fit and term, with a 95 % t interval.

    Parameters
    ----------
    cells : DataFrame
        From :func:`cells_table`.
    activity : DataFrame
        From :func:`activity_table`.
    points : list of (sweep, n_sheep, e)
        The sweep points, in the order of the table.

    Returns
    -------
    DataFrame
        Columns sweep, n_sheep, e, fit, term, symbol, truth, n_replicates (in which the term was
        identified), mean, sd, ci95_low, ci95_high, relative_error, rel_ci95_low, rel_ci95_high,
        truth_in_ci (bool), active_fraction (mean over the replicates, in the fit's design),
        mean_from_truth and relative_error_from_truth (cosine fits: the objective maximised from
        the true ratios), stalled (fraction of the replicates whose objective is below the best
        known point's by more than :data:`GAP_TOLERANCE`), mean_objective_gap.
    """
    from scipy.stats import t as student

    rows = []
    for sweep, n_sheep, e in points:
        here = cells[(cells["n_sheep"] == n_sheep) & np.isclose(cells["e"], e)]
        act = activity[(activity["n_sheep"] == n_sheep) & np.isclose(activity["e"], e)]
        for fit in FITS:
            design = "dog_of_step" if fit == "heading_dog_of_step" else "recorded"
            for term, (_, symbol) in TERMS.items():
                part = here[(here["fit"] == fit) & (here["term"] == term)]
                values = part["ratio"].to_numpy(dtype=float)
                values = values[np.isfinite(values)]
                again = part["ratio_from_truth"].to_numpy(dtype=float)
                again = again[np.isfinite(again)]
                true = float(part["truth"].iloc[0])
                k = values.size
                mean = float(values.mean()) if k else math.nan
                sd = float(values.std(ddof=1)) if k >= 2 else math.nan
                half = float(student.ppf(0.975, k - 1)) * sd / math.sqrt(k) if k >= 2 else math.nan
                active = act[(act["design"] == design) & (act["term"] == term)]["active_fraction"]
                gap = part["objective_gap"].to_numpy(dtype=float)
                rows.append(
                    {
                        "sweep": sweep,
                        "n_sheep": n_sheep,
                        "e": e,
                        "fit": fit,
                        "term": term,
                        "symbol": symbol,
                        "truth": true,
                        "n_replicates": k,
                        "mean": mean,
                        "sd": sd,
                        "ci95_low": mean - half,
                        "ci95_high": mean + half,
                        "relative_error": mean / true - 1.0,
                        "rel_ci95_low": (mean - half) / true - 1.0,
                        "rel_ci95_high": (mean + half) / true - 1.0,
                        "truth_in_ci": bool(mean - half <= true <= mean + half),
                        "active_fraction": float(active.mean()) if len(active) else math.nan,
                        "mean_from_truth": float(again.mean()) if again.size else math.nan,
                        "relative_error_from_truth": float(again.mean()) / true - 1.0 if again.size else math.nan,
                        "stalled": float(np.mean(gap > GAP_TOLERANCE)),
                        "mean_objective_gap": float(gap.mean()),
                    }
                )
    return pd.DataFrame(rows)


# -- figure ---------------------------------------------------------------------------------------
_STYLE = {
    "heading": {"color": "tab:blue", "marker": "o", "label": "heading, cosine (default)"},
    "perpendicular": {"color": "tab:red", "marker": "s", "label": "perpendicular only"},
    "heading_dog_of_step": {"color": "tab:green", "marker": "^", "label": "heading, dog of the step"},
}


def recovery_figure(estimates: pd.DataFrame, fits: Sequence[str] | None = None, relative: bool = False) -> Figure:
    """Recovered ratio per term (mean, 95 % t interval) against the truth.

    Parameters
    ----------
    estimates : DataFrame
        From :func:`estimate_table`.
    fits : sequence of str, optional
        The fits to draw (default all of :data:`FITS`).
    relative : bool, default False
        Draw the relative error ``estimate / truth - 1`` in per cent instead of the ratio.

    Returns
    -------
    Figure
        One row per sweep present (across flock sizes, log x axis; across noise levels), one
        column per term; the truth is the dashed line.
    """
    fits = list(FITS) if fits is None else list(fits)
    sweeps = [s for s in ("flock_size", "noise") if (estimates["sweep"] == s).any()]
    figure = Figure(figsize=(13, 3.9 * len(sweeps)))
    axes = np.atleast_2d(figure.subplots(len(sweeps), len(TERMS), squeeze=False))
    for row, sweep in enumerate(sweeps):
        part = estimates[estimates["sweep"] == sweep]
        x_name = "n_sheep" if sweep == "flock_size" else "e"
        for col, (term, (_, symbol)) in enumerate(TERMS.items()):
            ax = axes[row, col]
            rows = part[part["term"] == term]
            true = float(rows["truth"].iloc[0])
            ax.axhline(0.0 if relative else true, color="k", ls="--", lw=1, label="truth")
            for j, fit in enumerate(fits):
                fr = rows[rows["fit"] == fit].sort_values(x_name)
                x = fr[x_name].to_numpy(dtype=float)
                shift = j - (len(fits) - 1) / 2
                x = x * 1.07**shift if sweep == "flock_size" else x + 0.02 * shift
                mean, low, high = (fr[c].to_numpy(dtype=float) for c in ("mean", "ci95_low", "ci95_high"))
                if relative:
                    mean, low, high = (100.0 * (v / true - 1.0) for v in (mean, low, high))
                error = np.stack([mean - low, high - mean])
                style = _STYLE[fit]
                ax.errorbar(
                    x, mean, yerr=np.nan_to_num(error), marker=style["marker"], color=style["color"],
                    capsize=3, lw=1, ms=5, label=style["label"],
                )
            if sweep == "flock_size":
                ax.set_xscale("log")
                ticks = sorted(part["n_sheep"].unique())
                ax.set_xticks(ticks)
                ax.set_xticklabels([str(t) for t in ticks])
                ax.minorticks_off()
                ax.set_xlabel(f"number of sheep N (e = {part['e'].iloc[0]:g})")
            else:
                ax.set_xlabel(f"noise weight e (N = {int(part['n_sheep'].iloc[0])})")
            what = "relative error of" if relative else "recovered"
            ax.set_ylabel(f"{what} {symbol}{' (%)' if relative else ''}\n(mean, 95 % t interval)")
            ax.set_title(f"{symbol}: truth {true:g}", fontsize=10)
            if row == 0 and col == 0:
                ax.legend(fontsize=7, loc="best")
    title = "relative error of the ratios" if relative else "coefficient ratios"
    figure.suptitle(f"Strömbom sheep: {title} recovered by forcefit from dogsim trajectories")
    figure.tight_layout()
    return figure


def convergence_table(cells: pd.DataFrame) -> pd.DataFrame:
    """Per cosine fit: in how many cells the refinement stopped short of a higher point.

    A cell's fit stalled when the same objective maximised from the true ratios
    (:func:`forcefit.model.refine_heading`) ends more than :data:`GAP_TOLERANCE` higher than the default fit, which
    starts from the linear solution.

    Parameters
    ----------
    cells : DataFrame
        From :func:`cells_table`.

    Returns
    -------
    DataFrame
        One row per cosine fit: n_cells, stalled, fraction, median_gap and max_gap (over the
        stalled cells), max_ratio_change (over the stalled cells and terms: the largest
        ``|ratio_from_truth / ratio - 1|``), median_min_force_stalled and
        median_min_force_other (the smallest predicted force of a row at the fit).
    """
    rows = []
    for fit in FITS:
        part = cells[cells["fit"] == fit]
        if part["ratio_from_truth"].isna().all():
            continue  # not a cosine fit
        one = part.drop_duplicates(["n_sheep", "e", "replicate"])
        stalled = one["objective_gap"] > GAP_TOLERANCE
        keys = one.loc[stalled, ["n_sheep", "e", "replicate"]]
        moved = part.merge(keys, on=["n_sheep", "e", "replicate"])
        change = (moved["ratio_from_truth"] / moved["ratio"] - 1.0).abs()
        rows.append(
            {
                "fit": fit,
                "n_cells": int(len(one)),
                "stalled": int(stalled.sum()),
                "fraction": float(stalled.mean()),
                "median_gap": float(one.loc[stalled, "objective_gap"].median()) if stalled.any() else math.nan,
                "max_gap": float(one.loc[stalled, "objective_gap"].max()) if stalled.any() else math.nan,
                "max_ratio_change": float(change.max()) if stalled.any() else math.nan,
                "median_min_force_stalled": float(one.loc[stalled, "min_force"].median()) if stalled.any() else math.nan,
                "median_min_force_other": float(one.loc[~stalled, "min_force"].median()) if (~stalled).any() else math.nan,
            }
        )
    return pd.DataFrame(rows)


def _headline(estimates: pd.DataFrame, reference: tuple[int, float]) -> dict[str, Any]:
    """Per fit: the estimates at the reference point and the worst error over the size sweep."""
    out: dict[str, Any] = {}
    n_ref, e_ref = reference
    for fit in FITS:
        rows = estimates[(estimates["fit"] == fit)]
        at = rows[(rows["n_sheep"] == n_ref) & np.isclose(rows["e"], e_ref)].drop_duplicates("term")
        sizes = rows[rows["sweep"] == "flock_size"]
        worst = sizes.loc[sizes["relative_error"].abs().idxmax()] if not sizes.empty else None
        out[fit] = {
            "description": FITS[fit],
            "at_reference": {
                r.symbol: {
                    "mean": r.mean,
                    "ci95": [r.ci95_low, r.ci95_high],
                    "relative_error": r.relative_error,
                    "truth_in_ci": bool(r.truth_in_ci),
                }
                for r in at.itertuples()
            },
            "max_abs_relative_error_over_sizes": None if worst is None else abs(float(worst["relative_error"])),
            "worst": None if worst is None else {"symbol": worst["symbol"], "n_sheep": int(worst["n_sheep"])},
        }
    return out


def command(config: SheepRecoveryConfig, with_out: bool = True) -> str:
    """The command line that regenerates the study with these (effective) settings.

    Parameters
    ----------
    config : SheepRecoveryConfig
    with_out : bool, default True
        Include ``--out``; without it the command does not depend on where the files went (for
        ``summary.json``).

    Returns
    -------
    str
    """
    parts = ["python", "-m", "studies.sheep_recovery", *(["--out", str(config.out)] if with_out else [])]
    parts += [
        "--sizes", *map(str, config.flock_sizes),
        "--noise", *(f"{e:g}" for e in config.noise_levels),
        "--noise-sheep", str(config.noise_sheep),
        "--replicates", str(config.n_replicates),
        "--episodes", str(config.n_episodes),
        "--max-steps", str(config.max_steps),
        "--seed", str(config.seed),
    ]
    return shlex.join(parts)


def _stalled_markdown(cells: pd.DataFrame) -> str:
    stalled = cells[cells["objective_gap"] > GAP_TOLERANCE]
    stalled = stalled[stalled["ratio_from_truth"].notna()]
    if stalled.empty:
        return "No cosine fit stalled."
    wide = stalled.pivot_table(
        index=["n_sheep", "e", "replicate", "fit"], columns="term", values=["ratio", "ratio_from_truth"], sort=True
    )
    facts = stalled.drop_duplicates(["n_sheep", "e", "replicate", "fit"]).set_index(["n_sheep", "e", "replicate", "fit"])
    lines = [
        "The stalled fits (default -> started from the truth):",
        "",
        "| N | e | replicate | fit | c/h | rho_a/h | rho_s/h | gap | min_force |",
        "|---:|---:|---:|---|---|---|---|---:|---:|",
    ]
    for key, row in wide.iterrows():
        n_sheep, e, replicate, fit = key
        moves = [f"{row[('ratio', t)]:.3f} -> {row[('ratio_from_truth', t)]:.3f}" for t in TERMS]
        fact = facts.loc[key]
        lines.append(
            f"| {n_sheep} | {e:g} | {replicate} | {fit} | " + " | ".join(moves)
            + f" | {fact['objective_gap']:.1e} | {fact['min_force']:.1e} |"
        )
    return "\n".join(lines)


def _convergence_markdown(convergence: pd.DataFrame) -> str:
    lines = [
        "| fit | cells | stalled | median gap | largest gap | largest ratio change | median min_force, stalled | median min_force, others |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    def sci(v: float) -> str:
        return "-" if not math.isfinite(v) else f"{v:.1e}"

    for r in convergence.itertuples():
        change = "-" if not math.isfinite(r.max_ratio_change) else f"{100 * r.max_ratio_change:.1f} %"
        lines.append(
            f"| {r.fit} | {r.n_cells} | {r.stalled} ({100 * r.fraction:.0f} %) | {sci(r.median_gap)} | "
            f"{sci(r.max_gap)} | {change} | {sci(r.median_min_force_stalled)} | {sci(r.median_min_force_other)} |"
        )
    return "\n".join(lines)


def _estimate_markdown(estimates: pd.DataFrame, sweep: str) -> str:
    part = estimates[estimates["sweep"] == sweep]
    x_name = "n_sheep" if sweep == "flock_size" else "e"
    lines = [
        f"| {'N' if sweep == 'flock_size' else 'e'} | fit | c/h | rho_a/h | rho_s/h | error c/h | error rho_a/h "
        "| error rho_s/h | from truth: c/h, rho_a/h, rho_s/h | stalled |",
        "|---:|---|---|---|---|---:|---:|---:|---|---:|",
    ]
    for x in sorted(part[x_name].unique()):
        for fit in FITS:
            rows = part[(part[x_name] == x) & (part["fit"] == fit)].set_index("term")
            cells = []
            for term in TERMS:
                r = rows.loc[term]
                cells.append(f"{r['mean']:.3f} [{r['ci95_low']:.3f}, {r['ci95_high']:.3f}]")
            errors = [f"{100 * rows.loc[t, 'relative_error']:+.1f} %" for t in TERMS]
            again = rows["mean_from_truth"]
            extra = [
                "-" if again.isna().all() else ", ".join(f"{again[t]:.3f}" for t in TERMS),
                "-" if again.isna().all() else f"{rows['stalled'].iloc[0]:.2f}",
            ]
            label = f"{x:g}" if sweep == "noise" else str(int(x))
            lines.append(f"| {label} | {fit} | " + " | ".join(cells + errors + extra) + " |")
    return "\n".join(lines)


def _markdown(config: SheepRecoveryConfig, cell_table: pd.DataFrame, estimates: pd.DataFrame, activity: pd.DataFrame,
              convergence: pd.DataFrame, summary: dict[str, Any], figure: str, error_figure: str) -> str:
    p = FlockParams()
    true = truth(p)
    reference = summary["reference_point"]
    head = summary["headline"]
    lines = [
        "# Sheep-coefficient recovery: forcefit's Strömbom library on dogsim's sheep",
        "",
        "dogsim's sheep step a constant 1 m along `unit(h H_prev + c C + rho_a R_a + rho_s R_s + e eps)` "
        "(thesis eq. 2.5); with the heading target and inertia as the reference, "
        "`forcefit.library.sheep()` returns the ratios c/h, rho_a/h, rho_s/h. "
        f"Each sweep point has {config.n_replicates} independent replicates of {config.n_episodes} "
        f"episodes (at most {config.max_steps} steps, heuristic dog, root seed {config.seed}; replicate k "
        f"runs episodes {config.n_episodes}k .. {config.n_episodes}(k+1)-1); one pooled fit per replicate; "
        "intervals are 95 % Student-t across the replicates.",
        "",
        "## Truth, the thesis, and what comes back",
        "",
        f"Reference point: N = {reference['n_sheep']}, e = {reference['e']:g}.",
        "",
        "| ratio | truth (dogsim `FlockParams`) | thesis (section 2.1, eq. 2.5) | heading (default) | error | "
        "perpendicular only | error | heading, dog of the step | error |",
        "|---|---:|---|---|---:|---|---:|---|---:|",
    ]
    for term, (weight, symbol) in TERMS.items():
        cells = [symbol, f"{true[term]:g} ({getattr(p, weight):g} / {p.h:g})", "not stated"]
        for fit in FITS:
            r = head[fit]["at_reference"][symbol]
            cells += [f"{r['mean']:.3f} [{r['ci95'][0]:.3f}, {r['ci95'][1]:.3f}]", f"{100 * r['relative_error']:+.1f} %"]
        lines.append("| " + " | ".join(cells) + " |")
    worst = {fit: head[fit]["max_abs_relative_error_over_sizes"] for fit in FITS}
    lines += [
        "",
        "Largest |relative error| of the mean over the flock sizes "
        f"{', '.join(map(str, config.flock_sizes))}: "
        + "; ".join(f"{fit} {100 * w:.1f} %" for fit, w in worst.items() if w is not None)
        + ".",
        "",
        f"The thesis: \"{THESIS['statement']}\" (section {THESIS['section']}). It prints no value "
        f"for them; the numbers it does give for the simulation are: {THESIS['stated_numbers']} "
        f"The truth here is dogsim's `FlockParams` (h = {p.h:g}, c = {p.c:g}, rho_a = {p.rho_a:g}, "
        f"rho_s = {p.rho_s:g}, e = {p.e:g}, r_a = {p.r_a:g} m, r_s = {p.r_s:g} m, delta = {p.delta:g} m, "
        f"p = {p.p:g}), the values of Strömbom et al. (2014); they could not be checked against that "
        "paper here. The thesis writes C = COM - A and R^S = A - S without normalising (eqs. 2.1, "
        "2.3) but uses their unit vectors in eq. 2.5, as dogsim and forcefit do.",
        "",
        f"![recovered ratios]({figure})",
        "",
        "## The three fits",
        "",
    ]
    lines += [f"* `{fit}`: {text}." for fit, text in FITS.items()]
    lines += [
        "",
        "The perpendicular fit is biased towards zero: the noisy heading enters both sides of the "
        "linear equation (errors in variables), and the bias grows with the noise e. The cosine "
        "refinement is consistent for noise symmetric about the force's direction. The third fit "
        "pairs each sheep's step t -> t + 1 with the dog of frame t + 1, the position the sheep "
        "responded to (dogsim moves the dog first); the recorded pairing (dog of frame t) is a small "
        "error in the regressors, whose effect is the difference between the first and the third rows.",
        "",
        "## Does the cosine refinement reach its maximum?",
        "",
        "The heading fit maximises the mean cosine between the observed heading and the predicted "
        "force, starting from the linear (perpendicular) solution. The same objective, maximised "
        "with the same L-BFGS-B settings from the true ratios, sometimes ends higher (by more than "
        f"{GAP_TOLERANCE:g}): the default fit then stalled below a better point. `min_force` is "
        "the smallest |F c| over the rows at the fit: where a row's predicted force passes through "
        "zero its direction turns over and the objective has a kink, on which L-BFGS-B can stop "
        "(a `min_force` far below the others' points to that; the remaining stalls are on smooth "
        "ground, a flat ridge or another local maximum, which this does not tell apart). "
        "The columns `from truth` of the tables below are the ratios of the fit started from the "
        "truth (a diagnostic, not an estimator: it needs the answer).",
        "",
        _convergence_markdown(convergence),
        "",
        _stalled_markdown(cell_table),
        "",
        "## Across flock sizes",
        "",
        f"![relative errors of the two cosine fits]({error_figure})",
        "",
        _estimate_markdown(estimates, "flock_size"),
        "",
    ]
    if (estimates["sweep"] == "noise").any():
        lines += ["## Across noise levels", "", _estimate_markdown(estimates, "noise"), ""]
    mean_activity = (
        activity[activity["design"] == "recorded"]
        .groupby(["n_sheep", "e", "term"], sort=True)["active_fraction"]
        .mean()
        .unstack("term")[list(TERMS)]
        .reset_index()
    )
    mean_activity.columns = ["N", "e", *(TERMS[t][1] for t in TERMS)]
    mean_activity["N"] = mean_activity["N"].astype(int).astype(str)
    mean_activity["e"] = mean_activity["e"].map(lambda v: f"{v:g}")
    lines += [
        "## Term activity",
        "",
        "Fraction of the fitted rows (recorded design) in which each term is non-zero, mean over the "
        "replicates. rho_s/h acts only while the dog is within r_s; rho_a/h only when another sheep is "
        "within r_a.",
        "",
        markdown_table(mean_activity),
        "",
        "## Regenerate",
        "",
        "```bash",
        command(config),
        "```",
        "",
        "Files: `cells.csv` (every replicate), `estimates.csv`, `activity.csv`, `convergence.csv`, "
        "`recovery.png`, `relative_error.png`, "
        "`summary.json`, `run.json` (times), `cache/` (one JSON per cell).",
        "",
    ]
    return "\n".join(lines)


# -- the study ------------------------------------------------------------------------------------
def run(config: SheepRecoveryConfig | None = None) -> Result:
    """Run the study (see the module docstring) and write its files.

    Parameters
    ----------
    config : SheepRecoveryConfig, optional
        The defaults when not given.

    Returns
    -------
    Result
        Tables ``"cells"`` (one row per cell, fit and term), ``"estimates"`` (per sweep point,
        fit and term), ``"activity"`` (per cell and term) and ``"convergence"``; figures
        ``"recovery"`` and ``"relative_error"``.

    Raises
    ------
    ValueError
        A setting out of range (the message names it).
    """
    config, out, clock = start(SheepRecoveryConfig, config)
    cache = out / "cache"  # the cells' files create it
    progress = Progress(config.study, config.verbose, stream="stderr")
    specs = cell_specs(config)
    config.log(
        f"sizes {list(config.flock_sizes)}, noise {list(config.noise_levels)} at N={config.noise_sheep}; "
        f"{config.n_replicates} replicates x {config.n_episodes} episodes, <= {config.max_steps} steps, seed {config.seed}",
    )

    def describe(record: dict[str, Any]) -> str:
        spec, fit = record["key"], record["fits"]["heading"]["ratios"]
        values = ", ".join(f"{TERMS[t][1]} {'n/a' if v is None else f'{v:.2f}'}" for t, v in fit.items())
        return f"N={spec['n_sheep']} e={spec['e']:g} replicate {spec['replicate']}: {values}"

    records_ = run_cells(
        config.study, recovery_cell, [(s, str(cache)) for s in specs], config.n_jobs, config.verbose,
        "simulate and fit", describe,
    )
    by_key = {digest(r["key"]): r for r in records_}
    ordered = [by_key[digest(s)] for s in sorted(specs, key=lambda s: (s["n_sheep"], s["e"], s["replicate"]))]
    with progress.step("tables"):
        cells = cells_table(ordered)
        activity = activity_table(ordered)
        estimates = estimate_table(cells, activity, sweep_points(config))
        convergence = convergence_table(cells)
        tables = {"cells": cells, "estimates": estimates, "activity": activity, "convergence": convergence}
        for name in ("cells", "convergence", "estimates", "activity"):
            tables[name].to_csv(out / f"{name}.csv", index=False)
    with progress.step("figures"):
        figures = {"recovery": out / "recovery.png", "relative_error": out / "relative_error.png"}
        recovery_figure(estimates).savefig(figures["recovery"], dpi=110)
        recovery_figure(estimates, ["heading", "heading_dog_of_step"], relative=True).savefig(
            figures["relative_error"], dpi=110
        )
    default_e = FlockParams().e
    n_ref = 25 if 25 in config.flock_sizes else int(config.flock_sizes[0])
    headline = _headline(estimates, (n_ref, default_e))
    computed = [r for r in records_ if not r["cached"]]
    summary = {
        # the study's own settings under "settings", as before the study contract
        "settings": {k: v for k, v in config.record().items() if k not in ("out", "quick", "n_jobs", "verbose")},
        "fit": {"target": "heading", "reference": "inertia", "grouping": "pooled",
                "min_speed": MIN_SPEED, "min_displacement": MIN_DISPLACEMENT, "fits": FITS},
        "flock_params": FlockParams().to_dict(),
        "truth": {TERMS[t][1]: v for t, v in truth().items()},
        "thesis": THESIS,
        "reference_point": {"n_sheep": n_ref, "e": default_e},
        "headline": headline,
        "interval": "95% Student-t across replicates",
        "estimates": records(estimates),
        "convergence": records(convergence),
        "n_cells": len(records_),
        "command": command(config, with_out=False) + " [--out DIR]",
        "out": str(out),
        "seconds": 0.0,
        "timings": {
            "stages": progress.timings,
            "n_jobs": config.n_jobs,
            "cells_computed": len(computed),
            "cells_from_cache": len(records_) - len(computed),
            "cell_seconds": float(sum(r["seconds"] for r in computed)),
        },
    }
    with progress.step("report"):
        report = _markdown(config, cells, estimates, activity, convergence, summary,
                           figures["recovery"].name, figures["relative_error"].name)
    summary["seconds"] = seconds = clock()
    for fit in FITS:
        at = headline[fit]["at_reference"]
        text = ", ".join(f"{s} {v['mean']:.3f} ({100 * v['relative_error']:+.1f} %)" for s, v in at.items())
        config.log(f"N={n_ref}, e={default_e:g}, {fit}: {text}")
    return finish(Result(config, out, tables, figures, seconds=seconds), summary, report)


def headline_rows(summary: dict[str, Any]) -> list[tuple[str, str, str]]:
    """``(quantity, thesis, ours)`` rows for the combined report of ``python -m studies reproduce``.

    The thesis states no value of the coefficients (eq. 2.5, "heuristically chosen"), so its
    column gives the simulator's truth; ours are the recovered ratios at the reference point.
    """
    point = summary["reference_point"]
    rows = []
    for fit in ("heading", "perpendicular"):
        at = summary["headline"][fit]["at_reference"]
        ours = ", ".join(f"{symbol} {v['mean']:.2f} ({v['relative_error']:+.1%})" for symbol, v in at.items())
        rows.append((
            f"sheep ratios recovered, {fit} fit (N={point['n_sheep']}, e={point['e']})",
            "none stated; truth " + ", ".join(f"{k} {v:g}" for k, v in summary["truth"].items()),
            ours,
        ))
    return rows


#: the study's definition: its command line and ``python -m studies reproduce`` entry
STUDY = StudyDefinition(
    SheepRecoveryConfig, run, headline_rows,
    description="How well forcefit recovers the Strömbom sheep's coefficient ratios from dogsim trajectories.",
)
main = STUDY.main
reproduce = STUDY.reproduce


__all__ = [
    "FITS",
    "STUDY",
    "TERMS",
    "THESIS",
    "SheepRecoveryConfig",
    "activity_table",
    "cell_specs",
    "cells_table",
    "command",
    "convergence_table",
    "estimate_table",
    "headline_rows",
    "main",
    "model",
    "recovery_cell",
    "recovery_figure",
    "reproduce",
    "run",
    "sweep_points",
    "truth",
]

if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
