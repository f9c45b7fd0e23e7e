"""Chapter 4 of the thesis: the force model of mares herded by a stallion, end to end.

::

    python -m studies.harem [--data FILE.csv [--fps FPS]] [--out DIR] [--width BL] [--lowpass HZ]
                            [--seed N] [--quick] [--instance-variation SD] [--linkage METHOD]
                            [--no-one-mode] [--quiet]

Without ``--data`` the study runs on the toolkit's synthetic harem
(:func:`forcefit.datasets.load_harem`: 12 instances, six mares and a stallion, 30 fps, body
lengths), whose true coefficients are known, and also reports how well the fit recovers them.
With ``--data`` it runs on a long CSV (``instance,frame,id,role,x,y[,fps]``, positions in body
lengths) with one herder and at least two followers in every instance.

Every step writes a figure or a table to ``--out`` (default ``results/harem``):

=================================  ========================================================
thesis                             files
=================================  ========================================================
section 4.4.1 (the data)           ``data_summary.csv``
specific coefficients              ``coefficients_specific.csv``
Fig. 4.4 / Fig. 4.5                ``fig4_4_rmse_specific.png``, ``fig4_5_trajectories_specific.png``
Table 4.1                          ``table4_1_shared_coefficients.csv`` (and ``coefficients_shared.csv``)
Fig. 4.6 / Fig. 4.7                ``fig4_6_rmse_shared.png``, ``fig4_7_trajectories_shared.png``
Fig. 4.8                           ``fig4_8_directional_error.png``
Fig. 4.9                           ``fig4_9_pca.png``, ``pca.csv``
Fig. 4.10                          ``fig4_10_dendrogram.png``, ``clustering.csv``
Fig. 4.11 / Table 4.2              ``fig4_11_rmse_without_attraction.png``,
                                   ``table4_2_shared_without_attraction.csv``
(beyond the thesis) every term     ``ablation.csv``, ``ablation_rmse.png``
per mare and instance              ``errors.csv`` (RMSE and directional errors of every model)
(synthetic data) truth             ``recovery.csv``, ``recovery.png``
all numbers                        ``summary.json``, ``run.json``, ``report.md``
=================================  ========================================================

The RMSE (eq. 4.8 with the mean over time), the moving mares (2 BL from the start, 0.2 BL/s),
the directional errors (eq. 4.9, of rollouts and one step ahead) and the PCA of the coefficient
vectors are defined in :data:`NOTES`, which ``summary.json`` and ``report.md`` repeat; the study
page (``docs/studies/harem.md``) has them in full. The in-sample ablation drops each term in turn
(``library.without(name)``), refits both groupings and rolls every model in one batch
(:func:`forcefit.model.simulate_models`: a model without a term rolls in the full library with
that coefficient at 0, the same motion up to rounding).
"""

from __future__ import annotations

import math
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import pandas as pd
from matplotlib import colormaps
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from scipy.cluster.hierarchy import dendrogram, linkage
from scipy.spatial.distance import pdist
from sklearn.decomposition import PCA

from forcefit.data import TrajectorySet
from forcefit.datasets import HAREM_SEED, load_harem
from forcefit.library import ForceLibrary
from forcefit.library import harem as harem_library
from forcefit.metrics import directional_error
from forcefit.model import ForceModel, Rollout, simulate_models
from forcefit.preprocess import lowpass as butterworth
from forcefit.synthetic import HaremTruth
from forcefit.synthetic import harem as synthetic_harem
from forcefit.synthetic import summary as data_summary
from studies._common import (
    Progress,
    Result,
    StudyConfig,
    StudyDefinition,
    data_setting,
    finish,
    fmt,
    fps_setting,
    json_ready,
    non_negative_int,
    non_negative_number,
    optional,
    positive_number,
    read_data_csv,
    setting,
    start,
)

#: the thesis's numbers (sections 4.4 and 4.5); Tables 4.1 and 4.2 are images in the thesis,
#: so their values are not reproduced here
THESIS: dict[str, Any] = {
    "rmse_specific_mean": 0.90,
    "rmse_specific_sd": 0.81,
    "rmse_shared_mean": 1.68,
    "rmse_shared_sd": 1.04,
    "directional_error_mean": 0.031,
    "rmse_without_attraction_mean": 1.68,
    "rmse_without_attraction_sd": 1.03,
    "n_instances": 12,
    "duration_range_s": [4.67, 23.3],
    "duration_mean_s": 14.48,
    "duration_sd_s": 6.82,
    "initial_mean_pairwise_range_bl": [3.671, 31.779],
    "attraction_coefficients": "zero for four mares, below 0.03 for the other two",
    "clustering": "two mares have similar coefficient vectors, the other four differ",
    "source": "C. K. Go, Modelling Collective Behaviour in Shepherding and Horse Herding, ch. 4",
}

#: the thesis's zone radii (BL): repulsion, attraction, herder, synchronisation (section 4.3.1)
RADII = {"repulsion": 4.0, "attraction": 7.0, "herder": 9.0, "synchronisation": 10.0}

#: durations (s) of the three instances of the ``quick`` synthetic harem
QUICK_DURATIONS = (6.0, 8.0, 10.0)

#: the linkage methods of the clustering (:func:`scipy.cluster.hierarchy.linkage`)
LINKAGES = ("single", "complete", "average", "weighted", "ward")

#: tolerance of the recovery check: relative for non-zero true coefficients, absolute for zeros
RECOVERY_RELATIVE_TOLERANCE = 0.10
RECOVERY_ABSOLUTE_TOLERANCE = 0.02

NOTES = {
    "rmse": (
        "position RMSE per mare per instance of a rollout (all fitted mares simulated together, "
        "stallion and non-moving mares from the data), thesis eq. 4.8 with the mean over time: "
        "the printed formula sums over time without dividing by the number of frames; mean and "
        "SD (ddof=1) over (mare, instance) pairs"
    ),
    "moving": (
        "a mare counts in an instance when she moves at least 2 BL from her start (thesis "
        "4.2.1); her frames count when her speed is at least 0.2 BL/s. Only these mares are "
        "rolled, so the specific and the shared model cover the same (mare, instance) pairs"
    ),
    "directional_error_mean": (
        "eq. 4.9, 1 - cos between the shared model's rollout velocity and the observed velocity, "
        "mean over all moving frames of all moving mares in all instances (as the thesis)"
    ),
    "directional_error_one_step": (
        "the same mean for velocities predicted one step ahead from the observed state of each "
        "frame (no rollout): how well the fitted forces point, free of accumulated drift"
    ),
    "pca": (
        "scikit-learn PCA of the raw coefficient vectors (BL/s; every feature is a unit vector "
        "or a mean of unit vectors, so the coefficients share a scale), fitted on the shared "
        "vectors and the specific vectors whose every term is identified (its design column has "
        f"an RMS >= min_activity = {ForceModel().min_activity:g} over the fit's rows); a "
        "specific vector with a term left out of its fit (never acting, or only in a few "
        "grazing frames: coefficient 0) is projected onto the same axes"
    ),
}


@dataclass(frozen=True)
class HaremConfig(StudyConfig):
    """Settings of the harem study (each field's help is its option's in ``--help``).

    Parameters
    ----------
    quick : bool, default False
        A small synthetic harem (three instances of 6-10 s) for tests and demonstrations.
    data : str or Path, optional
        Long CSV (``instance,frame,id,role,x,y[,fps]``) in body lengths; the synthetic harem
        when not given. Not with ``quick`` or ``instance_variation``.
    fps : float, optional
        Frame rate of a ``data`` CSV without an ``fps`` column.
    width : float, default 1.0
        Width (BL) of the soft zone edges of the library (:func:`forcefit.library.harem`); 0 is
        the thesis's hard edges. The synthetic harem is generated with 1 BL edges.
    lowpass : float, optional
        Cutoff (Hz) of a Butterworth low-pass applied to the data before fitting; off by
        default (the synthetic harem is smoothed already, and most tracked data are too).
    seed : int, default 0
        Seed of the synthetic harem (seed 0 is :func:`forcefit.datasets.load_harem`) and of the
        jitter in the strip plots.
    instance_variation : float, default 0.0
        For the synthetic harem: log-normal spread of the mares' coefficients between instances
        (:func:`forcefit.synthetic.harem`). 0, the default harem, gives every mare the same
        coefficients in every instance.
    linkage : str, default "average"
        Linkage method of the hierarchical clustering (:data:`LINKAGES`); the thesis does not
        name its method.
    one_mode : bool, default True
        Also roll every mare alone, the others replayed from the data (``mode="one"``).
    out, n_jobs, verbose
        As in :class:`~studies._common.StudyConfig`; the study has no sweep, so ``n_jobs``
        changes nothing.
    """

    study: ClassVar[str] = "harem"

    quick: bool = setting(False, quick=True, help="a small synthetic harem of three short instances")
    # recorded at its default too (data: null), as before the setting came from studies._common
    data: str | Path | None = data_setting("in body lengths", "the synthetic harem", omit_default=False)
    fps: float | None = fps_setting(omit_default=False)
    width: float = setting(1.0, metavar="BL", check=non_negative_number,
                           help="soft zone-edge width; 0 for the thesis's hard edges")
    lowpass: float | None = setting(None, metavar="HZ", check=optional(positive_number),
                                    help="Butterworth low-pass the data first (off by default)")
    seed: int = setting(0, check=non_negative_int, help="seed of the synthetic harem")
    instance_variation: float = setting(0.0, metavar="SD", check=non_negative_number,
                                        help="synthetic harem: spread of the coefficients between instances")
    linkage: str = setting("average", choices=LINKAGES, help="linkage of the hierarchical clustering")
    one_mode: bool = setting(True, help="skip the rollouts of each mare alone")

    def check(self) -> None:
        if self.data is not None and self.quick:
            raise ValueError("quick selects the small synthetic harem; it cannot be used with data")
        if self.data is not None and self.instance_variation > 0:
            raise ValueError("instance_variation applies to the synthetic harem, not to data")


# -- data -----------------------------------------------------------------------------------------
def _check_harem_data(data: TrajectorySet) -> None:
    """Refuse data the harem model cannot be fitted to, naming the instance."""
    for traj in data:
        if traj.herder is None:
            raise ValueError(
                f"instance {traj.instance!r} has no herder; the harem study needs one herder "
                "(role 'herder', the stallion) in every instance"
            )
        followers = traj.follower_ids
        if len(followers) < 2:
            raise ValueError(
                f"instance {traj.instance!r} has {len(followers)} follower(s) {list(followers)}; "
                "the harem study needs at least two followers in every instance"
            )
        if traj.units != "BL":
            raise ValueError(
                f"instance {traj.instance!r} is in {traj.units!r}; the harem model's zone radii "
                "are in body lengths: convert with forcefit.preprocess.to_body_lengths"
            )


def load_data(
    config: HaremConfig, data: TrajectorySet | None = None
) -> tuple[TrajectorySet, HaremTruth | None, str]:
    """The study's data (``data`` if given), its truth (synthetic data only) and a description."""
    truth: HaremTruth | None = None
    if data is not None:
        description = f"trajectories given to run() ({len(data)} instances)"
    elif config.data is not None:
        data = read_data_csv(config.data, config.fps)
        description = f"{config.data} ({len(data)} instances)"
    elif config.seed == HAREM_SEED and config.instance_variation == 0 and not config.quick:
        data, truth = load_harem(return_truth=True)
        description = f"synthetic harem forcefit.datasets.load_harem() ({len(data)} instances)"
    else:
        sizes = {"n_instances": len(QUICK_DURATIONS), "durations": QUICK_DURATIONS} if config.quick else {}
        data, truth = synthetic_harem(seed=config.seed, instance_variation=config.instance_variation, **sizes)
        description = (
            f"{'quick ' if config.quick else ''}synthetic harem (seed {config.seed}, instance_variation "
            f"{config.instance_variation}, {len(data)} instances)"
        )
    _check_harem_data(data)
    if config.lowpass is not None:
        data = butterworth(data, cutoff=config.lowpass)
        description += f", low-pass {config.lowpass:g} Hz"
    return data, truth, description


# -- evaluation -----------------------------------------------------------------------------------
@dataclass
class Evaluation:
    """A fitted model and its errors on the data.

    Attributes
    ----------
    name : str
    model : ForceModel
        The fitted model.
    rollouts : list of Rollout
        ``mode="together"``, one per instance.
    errors : DataFrame
        Per (instance, individual): ``rmse`` (BL), ``rmse_one`` (BL, ``mode="one"``; NaN when
        not computed), ``directional_error`` (rollout) and ``directional_error_one_step``.
    directional_error_rollout, directional_error_one_step : float
        Means over all moving frames of all evaluated mares.
    """

    name: str
    model: ForceModel
    rollouts: list[Rollout]
    errors: pd.DataFrame
    directional_error_rollout: float
    directional_error_one_step: float

    @property
    def rmse(self) -> np.ndarray:
        """RMSE (BL) of every evaluated (mare, instance)."""
        return self.errors["rmse"].to_numpy()


ERROR_COLUMNS = [
    "model", "instance", "individual", "rmse", "rmse_one", "directional_error",
    "directional_error_one_step", "moving_frames",
]


def _finite_mean(values: np.ndarray) -> float:
    values = values[np.isfinite(values)]
    return float(values.mean()) if values.size else float("nan")


def evaluate(
    models: Mapping[str, ForceModel],
    data: TrajectorySet,
    *,
    one_mode: bool | Sequence[str] = True,
) -> dict[str, Evaluation]:
    """Roll fitted models over ``data`` and measure their errors.

    Each model rolls the mares that move in an instance and have coefficients, the others
    replayed from the data. All models are rolled in one batched simulation
    (:func:`forcefit.model.simulate_models`), so they must share the target and the moving
    thresholds, and one model's library must hold every term of the others: a model with fewer
    terms (an ablation) is rolled in that library with the coefficient 0 for the terms it lacks.

    Parameters
    ----------
    models : mapping of name to ForceModel
        Fitted models (any grouping).
    data : TrajectorySet
    one_mode : bool or sequence of str
        Also roll each mare alone, the others from the data (``rmse_one``): every model, none,
        or the named ones.

    Returns
    -------
    dict of name to Evaluation
    """
    names = list(models)
    alone = set(names) if one_mode is True else set() if one_mode is False else set(one_mode)
    unknown = alone - set(names)
    if unknown:
        raise ValueError(f"one_mode names unknown models {sorted(unknown)}; the models are {names}")
    together = simulate_models(models, data, predict=True)
    one: dict[str, list[Rollout]] = {}
    if alone:
        # each mare alone, in the library the batch above rolled every model in
        library = max((models[name].library_ for name in names), key=len)
        picked = {name: models[name] for name in names if name in alone}
        one = simulate_models(picked, data, mode="one", library=library)
    results = {}
    for name in names:
        records = []
        roll_chunks, step_chunks = [], []
        for b, rollout in enumerate(together[name]):
            roll = rollout.directional_error()
            step = directional_error(
                rollout.predicted_velocity,
                rollout.observed_velocity,
                rollout.moving & rollout.rolled,
            )
            rmse = rollout.rmse()
            rmse_one = one[name][b].rmse() if name in one else np.full_like(rmse, np.nan)
            roll_chunks.append(roll.ravel())
            step_chunks.append(step.ravel())
            records.extend(
                {
                    "model": name,
                    "instance": rollout.instance,
                    "individual": rollout.ids[n],
                    "rmse": float(rmse[n]),
                    "rmse_one": float(rmse_one[n]),
                    "directional_error": _finite_mean(roll[:, n]),
                    "directional_error_one_step": _finite_mean(step[:, n]),
                    "moving_frames": int(np.isfinite(roll[:, n]).sum()),
                }
                for n in np.flatnonzero(rollout.rolled)
            )
        errors = pd.DataFrame(records, columns=ERROR_COLUMNS)
        if errors.empty:
            raise ValueError(f"no moving follower has coefficients in model {name!r}")
        results[name] = Evaluation(
            name=name,
            model=models[name],
            rollouts=together[name],
            errors=errors,
            directional_error_rollout=_finite_mean(np.concatenate(roll_chunks)),
            directional_error_one_step=_finite_mean(np.concatenate(step_chunks)),
        )
    return results


def _mean_sd(values: np.ndarray) -> tuple[float, float]:
    values = np.asarray(values, dtype=float)
    values = values[np.isfinite(values)]
    if values.size == 0:
        return float("nan"), float("nan")
    sd = float(values.std(ddof=1)) if values.size > 1 else 0.0
    return float(values.mean()), sd


def wide_coefficients(model: ForceModel, order: Sequence[str] | None = None) -> pd.DataFrame:
    """Shared coefficients as a table, one row per individual and one column per term.

    Rows follow ``order`` (individual ids; those without a fit are left out), else the fit's.
    """
    index = pd.Index([k[1] for k in model.groups_], name="individual")
    wide = pd.DataFrame(model.coef_, index=index, columns=list(model.terms_))
    return wide if order is None else wide.loc[[i for i in order if i in index]]


def recovery_table(model: ForceModel, truth: HaremTruth) -> pd.DataFrame:
    """Recovered (shared) against true coefficients, per mare and term, with the 10 % rule.

    Columns individual, term, true, recovered, abs_error, rel_error (NaN for a true zero),
    rule, within_tolerance.
    """
    on = ["individual", "term"]
    table = truth.shared[[*on, "value"]].rename(columns={"value": "true"}).merge(
        model.coefficients_[[*on, "value"]].rename(columns={"value": "recovered"}),
        on=on, how="left",
    )
    table["true"] = table["true"].astype(float)
    table["abs_error"] = (table["recovered"] - table["true"]).abs()
    nonzero = table["true"] > 0
    table["rel_error"] = table["abs_error"] / table["true"].where(nonzero)
    table["rule"] = np.where(nonzero, f"relative <= {RECOVERY_RELATIVE_TOLERANCE:.0%}",
                             f"absolute <= {RECOVERY_ABSOLUTE_TOLERANCE}")
    table["within_tolerance"] = np.where(nonzero, table["rel_error"] <= RECOVERY_RELATIVE_TOLERANCE,
                                         table["abs_error"] <= RECOVERY_ABSOLUTE_TOLERANCE)
    return table


# -- figures --------------------------------------------------------------------------------------
def mare_colours(ids: Sequence[str]) -> dict[str, Any]:
    """One colour per follower id, the same in every figure."""
    cmap = colormaps["tab10"] if len(ids) <= 10 else colormaps["tab20"]
    n = cmap.N
    return {ident: cmap(k % n) for k, ident in enumerate(ids)}


def _save(fig: Figure, path: Path) -> Path:
    fig.savefig(path, dpi=110)
    return path


def rmse_figure(
    errors: pd.DataFrame,
    colours: dict[str, Any],
    title: str,
    thesis: tuple[float, float] | None,
    rng: np.random.Generator,
) -> Figure:
    """RMSE per mare over instances: a box and the points of every instance (thesis Figs.
    4.4, 4.6, 4.11)."""
    fig = Figure(figsize=(7.5, 4.5), layout="constrained")
    ax = fig.add_subplot()
    ids = [i for i in colours if i in set(errors["individual"])]
    groups = [errors.loc[errors["individual"] == i, "rmse"].to_numpy() for i in ids]
    ax.boxplot(groups, positions=np.arange(len(ids)), widths=0.5, showfliers=False,
               medianprops={"color": "black"})
    for k, (ident, values) in enumerate(zip(ids, groups, strict=True)):
        x = k + rng.uniform(-0.15, 0.15, size=values.size)
        ax.scatter(x, values, color=colours[ident], edgecolor="black", linewidth=0.4, zorder=3,
                   s=28)
    mean, sd = _mean_sd(errors["rmse"].to_numpy())
    handles = [ax.axhline(mean, color="tab:red", lw=1.2, label=f"our mean {mean:.2f} ± {sd:.2f} BL")]
    if thesis is not None:
        handles.append(ax.axhline(thesis[0], color="grey", ls="--", lw=1.2,
                                  label=f"thesis mean {thesis[0]:.2f} ± {thesis[1]:.2f} BL"))
    ax.set_xticks(np.arange(len(ids)), ids)
    ax.set_xlabel("mare")
    ax.set_ylabel("rollout RMSE (BL)")
    ax.set_ylim(bottom=0)
    ax.set_title(title)
    handles.append(Line2D([], [], marker="o", ls="", color="lightgrey", markeredgecolor="black",
                          label="one herding instance"))
    ax.legend(handles=handles, loc="best", fontsize=8)
    return fig


def trajectories_figure(rollouts: list[Rollout], colours: dict[str, Any], title: str) -> Figure:
    """Observed against model trajectories of every instance (thesis Figs. 4.5 and 4.7)."""
    n = len(rollouts)
    ncols = min(4, n)
    nrows = math.ceil(n / ncols)
    height = 3.8 * nrows + 1.1
    # a fixed layout: the constrained one doubles the drawing time of this many panels
    fig = Figure(figsize=(4.0 * ncols, height))
    axes = fig.subplots(nrows, ncols, squeeze=False)
    fig.subplots_adjust(left=0.22 / ncols, right=0.99, top=1 - 0.55 / height,
                        bottom=1.0 / height, wspace=0.3, hspace=0.35)
    for ax in axes.flat[n:]:
        ax.set_axis_off()
    for ax, r in zip(axes.flat, rollouts, strict=False):
        if r.herder is not None:
            ax.plot(r.herder[:, 0], r.herder[:, 1], color="black", ls=":", lw=1.0)
            ax.plot(*r.herder[0], marker="s", color="black", ms=4)
        for k, ident in enumerate(r.ids):
            c = colours[ident]
            obs = r.observed[:, k]
            if not r.rolled[k]:
                ax.plot(obs[:, 0], obs[:, 1], color=c, lw=0.8, alpha=0.5)
                ax.plot(*obs[0], marker="x", color=c, ms=5)
                continue
            ax.plot(obs[:, 0], obs[:, 1], color=c, lw=1.6)
            ax.plot(r.simulated[:, k, 0], r.simulated[:, k, 1], color=c, lw=1.3, ls="--")
            ax.plot(*obs[0], marker="o", color=c, ms=4)
        rmse = r.rmse()
        mean = np.nanmean(rmse) if np.isfinite(rmse).any() else np.nan
        ax.set_title(f"instance {r.instance}: {r.times[-1]:.1f} s, mean RMSE {mean:.2f} BL",
                     fontsize=9)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("x (BL)")
        ax.set_ylabel("y (BL)")
        ax.tick_params(labelsize=7)
    handles = [
        Line2D([], [], color="grey", lw=1.6, label="observed"),
        Line2D([], [], color="grey", lw=1.3, ls="--", label="model"),
        Line2D([], [], color="grey", marker="x", ls="", ms=5, label="not moving (from data)"),
        Line2D([], [], color="black", ls=":", marker="s", ms=4, label="stallion (from data)"),
        Line2D([], [], color="grey", ls="", marker="o", ms=4, label="start"),
    ]
    handles += [Line2D([], [], color=c, lw=3, label=i) for i, c in colours.items()]
    fig.legend(handles=handles, loc="lower center", ncol=min(len(handles), 6), fontsize=8,
               bbox_to_anchor=(0.5, 0.0))
    fig.suptitle(title)
    return fig


def directional_error_figure(rollout: Rollout, colours: dict[str, Any], title: str) -> Figure:
    """Directional error of every moving mare over one instance (thesis Fig. 4.8)."""
    fig = Figure(figsize=(8, 4.2), layout="constrained")
    ax = fig.add_subplot()
    err = rollout.directional_error()
    for k, ident in enumerate(rollout.ids):
        if not rollout.rolled[k] or not np.isfinite(err[:, k]).any():
            continue
        ax.plot(rollout.times, err[:, k], color=colours[ident], lw=1.2,
                label=f"{ident} (mean {np.nanmean(err[:, k]):.3f})")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("directional error 1 − cos θ")
    ax.set_ylim(bottom=0)
    ax.set_title(title)
    ax.legend(fontsize=8, loc="upper right")
    return fig


def _pca_scatter(ax: Any, scores: pd.DataFrame, colours: dict[str, Any]) -> None:
    has_pc2 = "pc2" in scores
    for ident, c in colours.items():
        mine = scores["individual"] == ident
        for kind, determined in (("specific", True), ("specific", False), ("shared", True)):
            part = scores[mine & (scores["kind"] == kind) & (scores["determined"] == determined)]
            if part.empty:
                continue
            y = part["pc2"] if has_pc2 else np.zeros(len(part))
            if kind == "shared":
                ax.scatter(part["pc1"], y, s=220, color=c, edgecolor="black", linewidth=1.2,
                           zorder=3)
            elif determined:
                ax.scatter(part["pc1"], y, s=30, color=c, alpha=0.8, edgecolor="black",
                           linewidth=0.5, zorder=2)
            else:
                ax.scatter(part["pc1"], y, s=30, facecolor="none", edgecolor=c, linewidth=1.2,
                           zorder=2)


def pca_figure(scores: pd.DataFrame, ratio: np.ndarray, colours: dict[str, Any]) -> Figure:
    """Coefficient vectors in their first two principal components (thesis Fig. 4.9).

    The axes are fitted on the shared vectors and the specific vectors whose every coefficient
    is identified (``VectorAnalysis.determined``); the other specific vectors are projected onto
    them and drawn hollow. When a few vectors lie far from the rest, a second panel zooms on the
    central 95 % of the points and every shared vector, and the first panel names the far ones.
    """
    has_pc2 = "pc2" in scores
    xy = np.column_stack([scores["pc1"], scores["pc2"] if has_pc2 else np.zeros(len(scores))])
    shared = (scores["kind"] == "shared").to_numpy()
    lo = np.minimum(np.percentile(xy, 2.5, axis=0), xy[shared].min(axis=0))
    hi = np.maximum(np.percentile(xy, 97.5, axis=0), xy[shared].max(axis=0))
    pad = 0.1 * np.maximum(hi - lo, 1e-9)
    lo, hi = lo - pad, hi + pad
    outside = ~((xy >= lo) & (xy <= hi)).all(axis=1)
    zoom = bool(outside.any())
    fig = Figure(figsize=(16 if zoom else 10, 5.5), layout="constrained")
    axes = fig.subplots(1, 2 if zoom else 1, squeeze=False)[0]
    for ax in axes:
        _pca_scatter(ax, scores, colours)
        ax.set_xlabel(f"PC1 ({ratio[0]:.1%} of variance; BL/s)")
        ax.set_ylabel(f"PC2 ({ratio[1]:.1%} of variance; BL/s)" if has_pc2 else "PC2 (none)")
    if zoom:
        axes[0].set_title("all coefficient vectors")
        far = np.flatnonzero(outside)
        far = far[np.argsort(-np.linalg.norm(xy[far] - np.median(xy, axis=0), axis=1))][:3]
        for k in far:
            row = scores.iloc[k]
            axes[0].annotate(f"{row['individual']}, instance {row['instance']}", xy[k],
                             xytext=(6, 6), textcoords="offset points", fontsize=8)
        axes[1].set_xlim(lo[0], hi[0])
        axes[1].set_ylim(lo[1], hi[1])
        axes[1].set_title(f"zoom: central 95 % and the shared vectors "
                          f"({int(outside.sum())} outside)")
    handles = [Line2D([], [], marker="o", ls="", color=c, markeredgecolor="black", label=i)
               for i, c in colours.items()]
    handles += [
        Line2D([], [], marker="o", ls="", color="lightgrey", markeredgecolor="black", ms=5,
               label="specific: one mare in one instance"),
        Line2D([], [], marker="o", ls="", markerfacecolor="none", markeredgecolor="grey", ms=5,
               label="specific with a term left out of its fit (projected)"),
        Line2D([], [], marker="o", ls="", color="lightgrey", markeredgecolor="black", ms=14,
               label="shared: one mare, all instances"),
    ]
    axes[-1].legend(handles=handles, fontsize=8, loc="upper left", bbox_to_anchor=(1.02, 1.0))
    fig.suptitle("Fig. 4.9: coefficient vectors after PCA, specific (small) and shared (large)")
    return fig


def dendrogram_figure(
    link: np.ndarray | None, ids: Sequence[str], colours: dict[str, Any], method: str
) -> Figure:
    """Hierarchical clustering of the shared coefficient vectors (thesis Fig. 4.10)."""
    fig = Figure(figsize=(7, 4.5), layout="constrained")
    ax = fig.add_subplot()
    if link is None:
        ax.text(0.5, 0.5, f"only {len(ids)} fitted individual(s): no clustering", ha="center",
                va="center", transform=ax.transAxes)
        ax.set_axis_off()
    else:
        dendrogram(link, labels=list(ids), ax=ax, color_threshold=0, above_threshold_color="black")
        for label in ax.get_xticklabels():
            label.set_color(colours.get(label.get_text(), "black"))
            label.set_fontweight("bold")
        ax.set_xlabel("mare")
        ax.set_ylabel(f"distance between coefficient vectors (BL/s, {method} linkage)")
    ax.set_title("Hierarchical clustering of the mares' shared coefficients")
    return fig


def ablation_figure(table: pd.DataFrame) -> Figure:
    """Mean ± SD rollout RMSE of the model without each term."""
    fig = Figure(figsize=(8.5, 4.5), layout="constrained")
    ax = fig.add_subplot()
    removed = list(dict.fromkeys(table["removed"]))
    x = np.arange(len(removed))
    for offset, grouping, colour in ((-0.2, "specific", "tab:blue"), (0.2, "shared", "tab:orange")):
        part = table[table["grouping"] == grouping].set_index("removed").loc[removed]
        ax.bar(x + offset, part["rmse_mean"], width=0.4, yerr=part["rmse_sd"], capsize=3,
               color=colour, label=f"{grouping} coefficients (mean ± SD)")
    ax.set_xticks(x, [("none (full model)" if r == "none" else r) for r in removed], rotation=20,
                  ha="right")
    ax.set_xlabel("term removed from the model")
    ax.set_ylabel("rollout RMSE (BL)")
    ax.set_ylim(bottom=0)
    ax.set_title("Ablation: the model refitted without each term")
    ax.legend(fontsize=8)
    return fig


def recovery_figure(table: pd.DataFrame, colours: dict[str, Any]) -> Figure:
    """Recovered (shared fit) against true coefficients."""
    fig = Figure(figsize=(6, 5.5), layout="constrained")
    ax = fig.add_subplot()
    top = float(max(table["true"].max(), table["recovered"].max())) * 1.08
    grid = np.linspace(0, top, 2)
    ax.fill_between(grid, grid * (1 - RECOVERY_RELATIVE_TOLERANCE),
                    grid * (1 + RECOVERY_RELATIVE_TOLERANCE), color="lightgrey",
                    label=f"±{RECOVERY_RELATIVE_TOLERANCE:.0%}")
    ax.plot(grid, grid, color="black", lw=0.8, label="recovered = true")
    markers = dict(zip(dict.fromkeys(table["term"]), "osD^vP*X", strict=False))
    for row in table.itertuples(index=False):
        ax.scatter(row.true, row.recovered, color=colours.get(row.individual, "grey"),
                   marker=markers[row.term], edgecolor="black", linewidth=0.4, s=36, zorder=3)
    handles, _ = ax.get_legend_handles_labels()
    handles += [Line2D([], [], marker=m, ls="", color="white", markeredgecolor="black", label=t)
                for t, m in markers.items()]
    handles += [Line2D([], [], marker="o", ls="", color=c, label=i) for i, c in colours.items()]
    ax.legend(handles=handles, fontsize=7, ncol=2, loc="upper left")
    ax.set_xlim(0, top)
    ax.set_ylim(0, top)
    ax.set_xlabel("true coefficient (BL/s)")
    ax.set_ylabel("recovered shared coefficient (BL/s)")
    zeros = table[table["true"] == 0]
    if len(zeros):
        ax.text(0.97, 0.03,
                f"{len(zeros)} true zeros (at the origin): largest recovered "
                f"{zeros['recovered'].max():.4f} BL/s\n(tolerance {RECOVERY_ABSOLUTE_TOLERANCE})",
                transform=ax.transAxes, ha="right", va="bottom", fontsize=8)
    ok = int(table["within_tolerance"].sum())
    ax.set_title(f"Recovered vs true coefficients: {ok} of {len(table)} within tolerance")
    return fig


# -- the analyses of the coefficient vectors -------------------------------------------------------
@dataclass
class VectorAnalysis:
    """The PCA (Fig. 4.9) and the clustering (Fig. 4.10) of the fitted coefficient vectors.

    ``scores`` has a row per vector (kind "specific" or "shared", instance, individual,
    determined: every term identified, in_fit: among the vectors the axes are fitted on, pc1[,
    pc2]); ``explained`` is the explained variance ratio of the axes and ``explained_all`` that
    of a PCA of every vector; ``determined`` says which specific fits have every term
    identified. ``within`` holds the distances (BL/s) of the determined specific vectors from
    their mare's shared vector, ``between`` those between the shared vectors. ``link`` is the
    linkage matrix of the shared vectors (None for fewer than two mares), ``clusters`` the same
    with every cluster's members, ``closest`` the two mares (or groups) joined first.
    """

    scores: pd.DataFrame
    explained: list[float]
    explained_all: list[float]
    determined: np.ndarray
    within: np.ndarray
    between: np.ndarray
    link: np.ndarray | None
    clusters: pd.DataFrame
    closest: list[str]

    @property
    def ratio(self) -> np.ndarray:
        """The explained variance ratio of two axes (0 for a missing second axis), shape (2,)."""
        ratio = np.zeros(2)
        ratio[: len(self.explained)] = self.explained
        return ratio


def analyse_vectors(specific: ForceModel, shared: ForceModel, method: str = "average") -> VectorAnalysis:
    """PCA of the specific and shared vectors and hierarchical clustering of the shared ones.

    The PCA axes are fitted on the shared vectors and the specific vectors whose every term is
    identified (all of them when fewer than three are); the clustering uses ``method`` linkage
    and Euclidean distances.
    """
    spec_coef, shared_coef = specific.coef_, shared.coef_
    determined = specific.identified_.all(axis=1)
    stacked = np.vstack([spec_coef, shared_coef])
    in_fit = np.concatenate([determined, np.ones(len(shared_coef), dtype=bool)])
    scores = pd.DataFrame(
        {
            "kind": ["specific"] * len(spec_coef) + ["shared"] * len(shared_coef),
            "instance": [k[0] for k in specific.groups_ + shared.groups_],
            "individual": [k[1] for k in specific.groups_ + shared.groups_],
            "determined": in_fit.copy(),
        }
    )
    if in_fit.sum() < 3:  # too few determined vectors to find axes: use them all
        in_fit[:] = True
    n_components = min(2, int(in_fit.sum()) - 1, stacked.shape[1])
    pca = PCA(n_components=n_components).fit(stacked[in_fit])
    projected = pca.transform(stacked)
    pca_all = PCA(n_components=min(2, len(stacked) - 1, stacked.shape[1])).fit(stacked)
    scores["in_fit"] = in_fit
    for c in range(n_components):
        scores[f"pc{c + 1}"] = projected[:, c]
    # how far the (determined) specific vectors lie from their mare's shared vector, against
    # how far the shared vectors lie from each other (coefficient space, BL/s)
    row_of = {k[1]: g for g, k in enumerate(shared.groups_)}
    own = shared_coef[[row_of[k[1]] for k in specific.groups_]]
    within = np.linalg.norm(spec_coef - own, axis=1)[determined]

    ids = [k[1] for k in shared.groups_]
    link, clusters, closest = None, pd.DataFrame(), []
    if len(ids) >= 2:
        link = linkage(shared_coef, method=method, metric="euclidean")
        clusters = pd.DataFrame(link, columns=["cluster_a", "cluster_b", "distance", "size"])

        def members(c: int) -> list[str]:
            if c < len(ids):
                return [ids[c]]
            row = link[c - len(ids)]
            return members(int(row[0])) + members(int(row[1]))

        clusters["members"] = [" ".join(sorted(members(len(ids) + k))) for k in range(len(link))]
        closest = members(int(link[0, 0])) + members(int(link[0, 1]))
    return VectorAnalysis(
        scores=scores, explained=[float(v) for v in pca.explained_variance_ratio_],
        explained_all=[float(v) for v in pca_all.explained_variance_ratio_],
        determined=determined, within=within, between=pdist(shared_coef), link=link,
        clusters=clusters, closest=closest,
    )


def typical_instance(evaluation: Evaluation) -> str:
    """The instance whose mean RMSE is the nearest to the median's (the one Fig. 4.8 shows)."""
    per_instance = evaluation.errors.groupby("instance", sort=False)["rmse"].mean()
    return str((per_instance - per_instance.median()).abs().idxmin())


def ablation_table(evaluations: Mapping[str, Evaluation], library: ForceLibrary) -> pd.DataFrame:
    """Mean ± SD rollout RMSE and directional errors of the full models and each without a term.

    ``evaluations`` holds ``"specific"``, ``"shared"`` and ``"<grouping>_without_<term>"`` for
    every term of ``library``; ``rmse_change`` is against the full model of the same grouping.
    """
    groupings = ("specific", "shared")
    runs = [("none", grouping, evaluations[grouping]) for grouping in groupings]
    runs += [(name, grouping, evaluations[f"{grouping}_without_{name}"])
             for name in library.names for grouping in groupings]
    table = pd.DataFrame(
        [(removed, grouping, *_mean_sd(ev.rmse), len(ev.rmse), ev.directional_error_rollout,
          ev.directional_error_one_step) for removed, grouping, ev in runs],
        columns=["removed", "grouping", "rmse_mean", "rmse_sd", "n", "directional_error",
                 "directional_error_one_step"],
    )
    full = table[table["removed"] == "none"].set_index("grouping")["rmse_mean"]
    table["rmse_change"] = table["rmse_mean"] - table["grouping"].map(full)
    return table


# -- the study ------------------------------------------------------------------------------------
def run(config: HaremConfig | None = None, *, data: TrajectorySet | None = None) -> Result:
    """Run the chapter-4 study and write every figure and table to ``config.out``.

    Parameters
    ----------
    config : HaremConfig, optional
        Defaults: the synthetic harem into ``results/harem``.
    data : TrajectorySet, optional
        Trajectories to use instead of ``config.data`` (positions in body lengths, one herder and
        at least two followers per instance).

    Returns
    -------
    Result
        Tables and figures by file stem (``"errors"``, ``"table4_1_shared_coefficients"``,
        ``"fig4_9_pca"`` ...).
    """
    config, out, clock = start(HaremConfig, config)
    progress = Progress("harem", config.verbose, stream="stderr")
    result = Result(config=config, out=out)
    tables, figures = result.tables, result.figures
    rng = np.random.default_rng(config.seed)

    with progress.step("load data"):
        data, truth, description = load_data(config, data)
        library = harem_library(width=config.width, **RADII)
        colours = mare_colours(data.followers)
        tables["data_summary"] = data_summary(data)

    with progress.step("fit specific and shared coefficients (Table 4.1)"):
        specific_model = ForceModel(library=library, grouping="specific").fit(data)
        shared_model = ForceModel(library=library, grouping="shared").fit(data)
        for name, model in (("specific", specific_model), ("shared", shared_model)):
            tables[f"coefficients_{name}"] = model.coefficients_.merge(
                model.activity_, on=["instance", "individual", "term"], how="left"
            )
        tables["table4_1_shared_coefficients"] = wide_coefficients(
            shared_model, data.followers
        ).reset_index()
    with progress.step("fit the model without each term (ablation)"):
        reduced_models = {
            f"{grouping}_without_{name}": ForceModel(
                library=library.without(name), grouping=grouping
            ).fit(data)
            for name in library.names
            for grouping in ("specific", "shared")
        }

    with progress.step("roll out every model in one batch" + (
            " (and each mare alone)" if config.one_mode else "")):
        models = {"specific": specific_model, "shared": shared_model, **reduced_models}
        evaluations = evaluate(
            models, data, one_mode=("specific", "shared") if config.one_mode else False
        )
        specific, shared = evaluations["specific"], evaluations["shared"]

    with progress.step("figures 4.4-4.8"):
        for ev, (rmse_no, path_no), scope in ((specific, (4, 5), "per instance"),
                                              (shared, (6, 7), "across instances")):
            rmse_name = f"fig4_{rmse_no}_rmse_{ev.name}"
            figures[rmse_name] = _save(
                rmse_figure(ev.errors, colours,
                            f"Fig. 4.{rmse_no}: rollout RMSE per mare, {ev.name} coefficients",
                            (THESIS[f"rmse_{ev.name}_mean"], THESIS[f"rmse_{ev.name}_sd"]), rng),
                out / f"{rmse_name}.png",
            )
            path_name = f"fig4_{path_no}_trajectories_{ev.name}"
            figures[path_name] = _save(
                trajectories_figure(ev.rollouts, colours,
                                    f"Fig. 4.{path_no}: observed vs model trajectories, {ev.name} "
                                    f"coefficients (each mare {scope})"),
                out / f"{path_name}.png",
            )
        typical = typical_instance(shared)
        rollout = next(r for r in shared.rollouts if r.instance == typical)
        err = rollout.directional_error()
        figures["fig4_8_directional_error"] = _save(
            directional_error_figure(
                rollout, colours,
                f"Fig. 4.8: directional error per mare, shared coefficients, instance {typical} "
                f"(median RMSE)\nmean {np.nanmean(err):.3f} here; "
                f"{shared.directional_error_rollout:.3f} over all instances "
                f"(thesis {THESIS['directional_error_mean']})",
            ),
            out / "fig4_8_directional_error.png",
        )

    with progress.step("PCA and hierarchical clustering of the coefficient vectors (Figs. 4.9, 4.10)"):
        vectors = analyse_vectors(specific_model, shared_model, config.linkage)
        tables["pca"] = vectors.scores
        figures["fig4_9_pca"] = _save(pca_figure(vectors.scores, vectors.ratio, colours), out / "fig4_9_pca.png")
        tables["clustering"] = vectors.clusters
        figures["fig4_10_dendrogram"] = _save(
            dendrogram_figure(vectors.link, [k[1] for k in shared_model.groups_], colours, config.linkage),
            out / "fig4_10_dendrogram.png",
        )

    with progress.step("ablation table and figures (Fig. 4.11, Table 4.2)"):
        ablation = tables["ablation"] = ablation_table(evaluations, library)
        without = evaluations["shared_without_attraction"]
        tables["table4_2_shared_without_attraction"] = wide_coefficients(
            without.model, data.followers
        ).reset_index()
        figures["fig4_11_rmse_without_attraction"] = _save(
            rmse_figure(without.errors, colours,
                        "Fig. 4.11: rollout RMSE per mare, shared coefficients, no attraction",
                        (THESIS["rmse_without_attraction_mean"],
                         THESIS["rmse_without_attraction_sd"]), rng),
            out / "fig4_11_rmse_without_attraction.png",
        )
        figures["ablation_rmse"] = _save(ablation_figure(ablation), out / "ablation_rmse.png")
    tables["errors"] = pd.concat(
        [specific.errors, shared.errors, *(evaluations[name].errors for name in reduced_models)],
        ignore_index=True,
    )

    summary = _summary(config, data, description, library, tables, evaluations, vectors, specific_model)
    if truth is not None:
        with progress.step("recovered vs true coefficients"):
            recovery = tables["recovery"] = recovery_table(shared_model, truth)
            figures["recovery"] = _save(recovery_figure(recovery, colours), out / "recovery.png")
            summary.update(_recovery_summary(recovery, library == truth.library))

    with progress.step("write tables"):
        for name, table in tables.items():
            table.to_csv(out / f"{name}.csv", index=False)
    result.seconds = clock()
    summary["seconds"] = round(result.seconds, 2)
    summary["timings_s"] = dict(progress.timings)
    summary["notes"] = NOTES
    summary["config"] = config.record()
    summary["thesis"] = THESIS
    summary = json_ready(summary)
    return finish(result, summary, report(summary, tables, figures))


def _summary(config: HaremConfig, data: TrajectorySet, description: str, library: ForceLibrary,
             tables: dict[str, pd.DataFrame], evaluations: Mapping[str, Evaluation], vectors: VectorAnalysis,
             specific_model: ForceModel) -> dict[str, Any]:
    """The numbers of ``summary.json`` (without the notes, the configuration and the thesis)."""
    specific, shared = evaluations["specific"], evaluations["shared"]
    durations = tables["data_summary"]["duration_s"]
    spreads = tables["data_summary"]["initial_mean_pairwise_bl"]
    summary: dict[str, Any] = {
        "data": description,
        "library": repr(library),
        "zone_width_bl": config.width,
        "radii_bl": RADII,
        "n_instances": len(data),
        "n_followers": len(data.followers),
        "n_moving_mare_instances": len(specific.errors),
        "duration_range_s": [float(durations.min()), float(durations.max())],
        "duration_mean_s": float(durations.mean()),
        "initial_mean_pairwise_range_bl": [float(spreads.min()), float(spreads.max())],
    }
    for label, ev in (("specific", specific), ("shared", shared)):
        summary[f"rmse_{label}_mean"], summary[f"rmse_{label}_sd"] = _mean_sd(ev.errors["rmse"].to_numpy())
        if config.one_mode:
            mean, sd = _mean_sd(ev.errors["rmse_one"].to_numpy())
            summary[f"rmse_{label}_one_mean"], summary[f"rmse_{label}_one_sd"] = mean, sd
    summary["specific_below_shared"] = bool(summary["rmse_specific_mean"] < summary["rmse_shared_mean"])
    summary["directional_error_mean"] = shared.directional_error_rollout
    summary["directional_error_specific_mean"] = specific.directional_error_rollout
    summary["directional_error_one_step_shared_mean"] = shared.directional_error_one_step
    summary["directional_error_one_step_specific_mean"] = specific.directional_error_one_step
    summary["directional_error_instance"] = typical_instance(shared)
    for key, grouping in (("rmse_without_attraction", "shared"), ("rmse_specific_without_attraction", "specific")):
        summary[f"{key}_mean"], summary[f"{key}_sd"] = _mean_sd(evaluations[f"{grouping}_without_attraction"].rmse)
    summary["attraction_shared"] = {
        str(i): float(v)
        for i, v in tables["table4_1_shared_coefficients"].set_index("individual")["attraction"].items()
    }
    summary["pca_explained_variance_ratio"] = vectors.explained
    summary["pca_explained_variance_ratio_all_vectors"] = vectors.explained_all
    summary["specific_fits_determined"] = int(vectors.determined.sum())
    summary["specific_fits"] = len(vectors.determined)
    summary["specific_to_shared_distance_median"] = float(np.median(vectors.within)) if vectors.within.size else None
    summary["shared_pairwise_distance_median"] = float(np.median(vectors.between)) if vectors.between.size else None
    spec_table = tables["coefficients_specific"]
    summary["min_activity"] = specific_model.min_activity
    summary["specific_coefficients_not_identified"] = int((~spec_table["identified"]).sum())
    top = spec_table.loc[spec_table["value"].idxmax()]
    summary["largest_specific_coefficient"] = {
        "instance": top["instance"], "individual": top["individual"], "term": top["term"],
        "value": float(top["value"]), "rms": float(top["rms"]),
    }
    summary["clustering_linkage"] = config.linkage
    summary["clustering_closest_pair"] = sorted(vectors.closest)
    summary["ablation"] = {
        f"{row.grouping}_without_{row.removed}" if row.removed != "none" else row.grouping: {
            "rmse_mean": row.rmse_mean, "rmse_sd": row.rmse_sd
        }
        for row in tables["ablation"].itertuples(index=False)
    }
    return summary


def _recovery_summary(recovery: pd.DataFrame, library_matches_truth: bool) -> dict[str, Any]:
    """The recovery numbers of ``summary.json``: largest errors, the rule, the worst terms."""
    nonzero = recovery["true"] > 0
    columns = ["individual", "term", "true", "recovered", "abs_error", "rel_error"]
    return {
        "recovery_max_relative_error": float(recovery.loc[nonzero, "rel_error"].max()),
        "recovery_max_abs_error_zero_terms": (
            float(recovery.loc[~nonzero, "abs_error"].max()) if (~nonzero).any() else 0.0
        ),
        "recovery_within_tolerance": bool(recovery["within_tolerance"].all()),
        "recovery_rule": (
            f"relative error <= {RECOVERY_RELATIVE_TOLERANCE:.0%} for non-zero true "
            f"coefficients, absolute error <= {RECOVERY_ABSOLUTE_TOLERANCE} for zeros"
        ),
        "library_matches_truth": library_matches_truth,
        "recovery_worst_relative": recovery[nonzero].sort_values("rel_error", ascending=False)
        .head(3)[columns].to_dict(orient="records"),
        "recovery_worst_zero_term": recovery[~nonzero].sort_values("abs_error", ascending=False)
        .head(1)[columns].to_dict(orient="records"),
    }


def report(summary: dict[str, Any], tables: dict[str, pd.DataFrame], figures: dict[str, Path]) -> str:
    """``report.md``: every figure and table beside its thesis counterpart and numbers."""
    t = summary["thesis"]
    s = summary
    top = s["largest_specific_coefficient"]

    def pm(prefix: str, source: dict[str, Any], digits: int = 2) -> str:
        return f"{fmt(source[prefix + '_mean'], digits)} ± {fmt(source[prefix + '_sd'], digits)}"

    lines = [
        "# Chapter 4: the harem force model",
        "",
        f"Data: {s['data']}. Library: the thesis's six terms, radii "
        f"{', '.join(f'{k} {v:g}' for k, v in s['radii_bl'].items())} BL, zone edges "
        f"{s['zone_width_bl']:g} BL wide. Run time {s['seconds']:.1f} s.",
        "",
        "| thesis | ours | file |",
        "|---|---|---|",
        f"| 4.4.1: {t['n_instances']} instances of {t['duration_range_s'][0]}-"
        f"{t['duration_range_s'][1]} s (mean {t['duration_mean_s']} s), spreads "
        f"{t['initial_mean_pairwise_range_bl'][0]}-{t['initial_mean_pairwise_range_bl'][1]} BL "
        f"| {s['n_instances']} instances of {fmt(s['duration_range_s'][0], 2)}-"
        f"{fmt(s['duration_range_s'][1], 2)} s (mean {fmt(s['duration_mean_s'], 2)} s), spreads "
        f"{fmt(s['initial_mean_pairwise_range_bl'][0], 2)}-"
        f"{fmt(s['initial_mean_pairwise_range_bl'][1], 2)} BL | data_summary.csv |",
        f"| Fig. 4.4: RMSE specific {pm('rmse_specific', t)} BL | {pm('rmse_specific', s)} BL "
        f"({s['n_moving_mare_instances']} mare-instances) | fig4_4_rmse_specific.png, errors.csv |",
        "| Fig. 4.5: trajectories, specific | all instances | fig4_5_trajectories_specific.png |",
        "| Table 4.1: shared coefficients | per mare | table4_1_shared_coefficients.csv |",
        f"| Fig. 4.6: RMSE shared {pm('rmse_shared', t)} BL | {pm('rmse_shared', s)} BL "
        f"| fig4_6_rmse_shared.png, errors.csv |",
        "| Fig. 4.7: trajectories, shared | all instances | fig4_7_trajectories_shared.png |",
        f"| Fig. 4.8: directional error {t['directional_error_mean']} | shared rollout "
        f"{fmt(s['directional_error_mean'], 3)} (specific "
        f"{fmt(s['directional_error_specific_mean'], 3)}; one-step shared "
        f"{fmt(s['directional_error_one_step_shared_mean'], 4)}), figure: instance "
        f"{s['directional_error_instance']} | fig4_8_directional_error.png |",
        f"| Fig. 4.9: PCA, large variation of the specific vectors | explained variance "
        f"{', '.join(f'{v:.0%}' for v in s['pca_explained_variance_ratio'])}; specific vectors "
        f"lie a median {fmt(s['specific_to_shared_distance_median'], 2)} BL/s from their shared "
        f"vector, shared vectors a median {fmt(s['shared_pairwise_distance_median'], 2)} BL/s apart; "
        f"{s['specific_fits'] - s['specific_fits_determined']} of {s['specific_fits']} specific "
        f"fits leave a term out (design column RMS < {s['min_activity']:g}: "
        f"{s['specific_coefficients_not_identified']} coefficients at 0; drawn hollow); largest "
        f"specific coefficient {top['value']:.1f} for {top['term']}, {top['individual']} in "
        f"instance {top['instance']} | fig4_9_pca.png, pca.csv |",
        f"| Fig. 4.10: {t['clustering']} | closest pair "
        f"{' & '.join(s['clustering_closest_pair'])} ({s['clustering_linkage']} linkage) "
        f"| fig4_10_dendrogram.png, clustering.csv |",
        f"| Fig. 4.11: RMSE without attraction {pm('rmse_without_attraction', t)} BL "
        f"| {pm('rmse_without_attraction', s)} BL | fig4_11_rmse_without_attraction.png |",
        "| Table 4.2: shared coefficients without attraction | per mare "
        "| table4_2_shared_without_attraction.csv |",
        f"| section 4.5: attraction {t['attraction_coefficients']} | "
        + ", ".join(f"{k} {v:.3f}" for k, v in s["attraction_shared"].items())
        + " | table4_1_shared_coefficients.csv |",
        "| (beyond the thesis) every term removed in turn | see below | ablation.csv, "
        "ablation_rmse.png |",
    ]
    if "recovery_within_tolerance" in s:
        lines.append(
            f"| (synthetic) recovered vs true | max relative error "
            f"{s['recovery_max_relative_error']:.1%}, max absolute error on zero terms "
            f"{s['recovery_max_abs_error_zero_terms']:.4f}; all within tolerance: "
            f"{s['recovery_within_tolerance']} | recovery.csv, recovery.png |"
        )
    lines += ["", "## Ablation (rollout RMSE, BL, mean ± SD)", "", "| removed | specific | shared |",
              "|---|---|---|"]
    ab = tables["ablation"]
    for removed in dict.fromkeys(ab["removed"]):
        cells = []
        for grouping in ("specific", "shared"):
            row = ab[(ab["removed"] == removed) & (ab["grouping"] == grouping)].iloc[0]
            cells.append(f"{row.rmse_mean:.2f} ± {row.rmse_sd:.2f}")
        lines.append(f"| {removed} | {cells[0]} | {cells[1]} |")
    lines += ["", "## Definitions", ""]
    lines += [f"- **{k}**: {v}" for k, v in s["notes"].items()]
    lines += ["", "## Files", ""]
    lines += [f"- {p.name}" for p in figures.values()]
    lines += [f"- {name}.csv" for name in tables]
    lines += ["- summary.json", ""]
    return "\n".join(lines)


def headline_rows(summary: dict[str, Any]) -> list[tuple[str, str, str]]:
    """The combined report's rows: the rollout RMSEs and the directional error beside the thesis's."""
    t = summary["thesis"]

    def pm(prefix: str, source: dict[str, Any]) -> str:
        return f"{fmt(source[prefix + '_mean'], 2)} ± {fmt(source[prefix + '_sd'], 2)}"

    return [
        ("rollout RMSE, specific coefficients (BL)", pm("rmse_specific", t), pm("rmse_specific", summary)),
        ("rollout RMSE, shared coefficients (BL)", pm("rmse_shared", t), pm("rmse_shared", summary)),
        ("shared, without attraction (BL)", pm("rmse_without_attraction", t),
         pm("rmse_without_attraction", summary)),
        ("directional error, shared rollout", fmt(t["directional_error_mean"], 3),
         fmt(summary["directional_error_mean"], 3)),
    ]


#: the study's definition: its command line and ``python -m studies reproduce`` entry
STUDY = StudyDefinition(
    HaremConfig, run, headline_rows,
    description="Chapter 4 of the thesis: fit, roll out, compare and ablate the mare model.",
    refused=(ValueError, FileNotFoundError, KeyError),
    finish=lambda result: print("\n".join(f"{q}: {ours} (thesis {thesis})"
                                           for q, thesis, ours in headline_rows(result.summary))),
)
main = STUDY.main
reproduce = STUDY.reproduce


__all__ = [
    "LINKAGES",
    "STUDY",
    "THESIS",
    "Evaluation",
    "HaremConfig",
    "VectorAnalysis",
    "ablation_table",
    "analyse_vectors",
    "evaluate",
    "headline_rows",
    "load_data",
    "main",
    "recovery_table",
    "report",
    "reproduce",
    "run",
    "typical_instance",
    "wide_coefficients",
]

if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
