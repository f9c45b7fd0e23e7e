"""Model selection for force models: held-out instances, library comparison, ablation, bootstrap.

Every comparison here is made on *held-out herding instances*. The individuals are the same
animals in every instance (identified by id), so a model with ``grouping="shared"`` (one
coefficient vector per individual) or ``"pooled"`` (one for everybody), fitted on the other
instances, predicts the held-out one; ``"specific"`` coefficients (one vector per instance)
cannot, and are refused.

The folds come from any scikit-learn group splitter with the instance labels as groups
(:class:`~sklearn.model_selection.LeaveOneGroupOut` by default, ``cv=k`` for
:class:`~sklearn.model_selection.GroupKFold`). On every held-out instance the model is judged
three ways:

``rmse``
    Rollout position RMSE per individual (thesis eq. 4.8 with the mean over time,
    :func:`forcefit.metrics.rollout_rmse`), the followers rolled forward together from the first
    frame with the herder taken from the data (:meth:`forcefit.model.ForceModel.simulate`),
    averaged over the rolled individuals of the fold. The rolled individuals are those that
    move in the held-out instance (at least 2 BL from their start, as in fits); resting ones
    are replayed from the data, as the thesis leaves them out. Lower is better.
``directional_error``
    ``1 - cos`` between the rolled and the observed velocity (eq. 4.9), averaged over the moving
    frames of the rolled individuals. Lower is better.
``r2``
    R² of the one-step velocity predictions from the observed states
    (:meth:`~forcefit.model.ForceModel.predict_velocity`) on the moving frames, both axes
    together (:func:`forcefit.metrics.velocity_r2`). Higher is better.
``step_directional_error``
    Directional error of the one-step predictions on the moving frames: the held-out metric of
    the heading target (constant-speed species), where ``1 - score``. Lower is better.

The two rollout metrics need a rollout per held-out instance; they are on by default for the
velocity target and off for the heading target (``rollout=``). All held-out rollouts of one
model are computed in a single batched :meth:`~forcefit.model.ForceModel.simulate` call: each
(fold, held-out instance) pair becomes one relabelled instance with that fold's coefficients.

What the functions return
-------------------------
:func:`cross_validate_model`
    One row per fold (or per fold and individual).
:func:`compare_libraries`
    One row per candidate library: mean and standard error over folds of every metric, the
    paired difference to the best candidate, in-sample AIC/BIC (:func:`in_sample_criteria`) and
    a rank.
:func:`ablation`
    One row per (term, metric): the model refitted without the term against the full model on
    the same folds, with percentile bootstrap intervals over folds (instances) of the change.
:func:`bootstrap_coefficients`
    Percentile intervals of every individual's coefficients over instances resampled with
    replacement.

Grid search
-----------
A :class:`~forcefit.model.ForceModel` is a scikit-learn estimator whose ``fit`` takes a list of
:class:`~forcefit.data.Trajectories` (scikit-learn indexes a list by position), so
:class:`~sklearn.model_selection.GridSearchCV` works on it directly with instance-grouped
folds::

    search = GridSearchCV(
        ForceModel(library=harem(width=1.0), regressor=NonNegativeRidge(), grouping="shared"),
        tie_parameters(
            {"regressor__alpha": [0.0, 10.0, 100.0], "library__repulsion__radius": [3.5, 4.0, 4.5]},
            {"library__attraction__inner": "library__repulsion__radius"},
        ),
        cv=LeaveOneGroupOut(),
    )
    search.fit(list(data), groups=instance_labels(data))

Give the model its ``library`` and ``regressor`` explicitly (a nested parameter such as
``regressor__alpha`` cannot be set on the default ``None``). The default scoring is
:meth:`ForceModel.score` on the held-out instances (velocity R², or ``1 - directional error``
for the heading target); :func:`rollout_rmse_scorer` and :func:`rollout_directional_error_scorer`
score held-out rollouts instead (negated, so that larger is better).

In the harem preset the attraction zone starts where repulsion ends (``attraction.inner ==
repulsion.radius``). A grid over ``library__repulsion__radius`` alone would move the repulsion
edge and leave a gap or an overlap; :func:`tie_parameters` makes the attraction's inner edge
follow it (a list of sub-grids, which ``GridSearchCV`` accepts).

Parallelism and randomness
--------------------------
``n_jobs`` runs candidates (and fold fits) through joblib, one BLAS thread per worker; the work
is split the same way whatever the worker count, so the numbers do not depend on it. Bootstrap
resamples are drawn up front from ``np.random.default_rng(seed)`` (or a given Generator).
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd
from joblib import Parallel, delayed
from sklearn.base import clone
from sklearn.model_selection import GroupKFold, LeaveOneGroupOut
from threadpoolctl import threadpool_limits

from forcefit.data import Trajectories, TrajectorySet
from forcefit.library import DesignMatrix, ForceLibrary, as_trajectory_set, harem, instance_frames
from forcefit.metrics import directional_error, information_criteria, velocity_r2
from forcefit.model import ForceModel, simulate_models
from forcefit.validation import (
    is_integer,
    nonzero_int,
    number,
    one_of,
    optional,
    positive_int,
    random_generator,
)

#: every held-out metric, and whether larger values are better
METRICS: dict[str, bool] = {
    "rmse": False,
    "directional_error": False,
    "r2": True,
    "step_directional_error": False,
}
ROLLOUT_METRICS = ("rmse", "directional_error")

Data = TrajectorySet | Sequence[Trajectories]


# ----------------------------------------------------------------------------------------------
# input checks
# ----------------------------------------------------------------------------------------------


def instance_labels(data: Data) -> np.ndarray:
    """The instance label of every item of ``data``: the ``groups`` of a grouped splitter.

    Parameters
    ----------
    data : TrajectorySet or list of Trajectories

    Returns
    -------
    ndarray of str, shape (n_instances,)
    """
    return np.asarray(as_trajectory_set(data).instances, dtype=object)


def _check_model(model: Any, what: str = "model") -> ForceModel:
    if not isinstance(model, ForceModel):
        raise TypeError(f"{what} must be a forcefit.model.ForceModel, got {type(model).__name__}")
    if model.grouping == "specific":
        raise ValueError(
            f"{what} has grouping='specific' (one coefficient vector per instance), which cannot "
            "predict a held-out or resampled instance; use grouping='shared' or 'pooled'"
        )
    return model


def _check_data(data: Any, at_least: int = 2) -> TrajectorySet:
    data = as_trajectory_set(data)
    if len(data) < at_least:
        raise ValueError(
            f"data must hold at least {at_least} instances to hold some out, got {len(data)}"
        )
    return data


#: the level of an interval
_confidence = number(0, 1, low_open=True, high_open=True)


def _splits(cv: Any, data: TrajectorySet, groups: Any) -> list[tuple[np.ndarray, np.ndarray]]:
    """Folds as (train positions, test positions) over the instances of ``data``."""
    if groups is None:
        groups = instance_labels(data)
    groups = np.asarray(groups, dtype=object)
    if groups.shape != (len(data),):
        raise ValueError(
            f"groups must have one label per instance ({len(data)},), got shape {groups.shape}"
        )
    if cv is None:
        cv = LeaveOneGroupOut()
    elif is_integer(cv):
        if cv < 2:
            raise ValueError(f"cv must be at least 2 folds, got {cv}")
        cv = GroupKFold(n_splits=int(cv))
    elif isinstance(cv, str) or not hasattr(cv, "split"):
        raise TypeError(
            "cv must be None, a number of folds or a scikit-learn splitter with split(X, y, "
            f"groups), got {type(cv).__name__}"
        )
    folds = []
    for k, (train, test) in enumerate(cv.split(list(data), None, groups)):
        train, test = np.asarray(train, dtype=np.intp), np.asarray(test, dtype=np.intp)
        if train.size == 0 or test.size == 0:
            raise ValueError(f"fold {k} of cv has an empty training or test set")
        folds.append((train, test))
    if not folds:
        raise ValueError("cv produced no folds")
    return folds


def _n_jobs(n_jobs: Any) -> int:
    """joblib's workers: None is 1."""
    jobs = optional(nonzero_int)(n_jobs, "n_jobs")
    return 1 if jobs is None else jobs


def _parallel(n_jobs: int, tasks: list[Callable[[], Any]]) -> list[Any]:
    """Run the tasks in order through joblib; one BLAS thread in each worker."""
    if n_jobs == 1 or len(tasks) <= 1:
        return [task() for task in tasks]
    return Parallel(n_jobs=n_jobs)(delayed(_one_thread)(task) for task in tasks)


def _one_thread(task: Callable[[], Any]) -> Any:
    with threadpool_limits(limits=1):
        return task()


# ----------------------------------------------------------------------------------------------
# held-out evaluation of one model
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _FoldTask:
    """Fit a clone of ``model`` on the training instances of one fold (picklable)."""

    model: ForceModel
    data: TrajectorySet
    train: np.ndarray

    def __call__(self) -> ForceModel:
        data = self.data
        return clone(self.model).fit(TrajectorySet(data[int(i)] for i in self.train))


def _step_arrays(
    model: ForceModel, data: TrajectorySet
) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, tuple[str, ...]]]:
    """Per instance: predicted and observed velocities on the moving frames, and the mask."""
    predicted = model.predict_velocity(data)
    out = []
    for traj, pred in zip(data, predicted, strict=True):
        frames = instance_frames(
            traj, min_speed=model.min_speed, min_displacement=model.min_displacement
        )
        p = pred[frames.frames]
        mask = (
            frames.fit_mask
            & np.isfinite(p).all(axis=-1)
            & np.isfinite(frames.velocity).all(axis=-1)
        )
        out.append((p, frames.velocity, mask, frames.ids))
    return out


def _nanmean(values: np.ndarray) -> float:
    values = np.asarray(values, dtype=float)
    ok = np.isfinite(values)
    return float(values[ok].mean()) if ok.any() else float("nan")


@dataclass(frozen=True)
class _Evaluation:
    folds: pd.DataFrame
    individuals: pd.DataFrame


def _evaluate(
    model: ForceModel,
    data: TrajectorySet,
    splits: Sequence[tuple[np.ndarray, np.ndarray]],
    rollout: bool,
    fitted: Sequence[ForceModel] | None = None,
) -> _Evaluation:
    """Held-out metrics of ``model`` on every fold (fits, then one batched rollout).

    Each fold's model predicts and rolls the individuals of its held-out instances that move in
    them (:func:`forcefit.model.simulate_models` with ``roll="fitted"``, all folds in one batch);
    the others are replayed from the data, as the thesis leaves resting horses out.
    """
    if fitted is None:
        fitted = [clone(model).fit(TrajectorySet(data[int(i)] for i in train)) for train, _ in splits]
    held = [TrajectorySet(data[int(j)] for j in test) for _, test in splits]
    steps = [_step_arrays(m, h) for m, h in zip(fitted, held, strict=True)]
    for k, (fold_steps, (_, test)) in enumerate(zip(steps, splits, strict=True)):
        if not any(mask.any() for _, _, mask, _ in fold_steps):
            labels = [data[int(j)].instance for j in test]
            raise ValueError(
                f"fold {k}: no moving individual of the held-out instance(s) {labels} was fitted "
                "on the training instances, so there is nothing to predict (check the ids, or "
                "use more training instances)"
            )
    rollouts = (
        simulate_models(dict(enumerate(fitted)), dict(enumerate(held)), roll="fitted")
        if rollout
        else {k: [None] * len(h) for k, h in enumerate(held)}
    )
    n_folds = len(splits)
    per_fold: dict[str, list[list[np.ndarray]]] = {
        "p": [[] for _ in range(n_folds)],
        "o": [[] for _ in range(n_folds)],
        "rmse": [[] for _ in range(n_folds)],
        "de": [[] for _ in range(n_folds)],
    }
    individual_rows: list[dict[str, Any]] = []
    for k in range(n_folds):
        for traj, (p, o, mask, ids), ro in zip(held[k], steps[k], rollouts[k], strict=True):
            per_fold["p"][k].append(p[mask])
            per_fold["o"][k].append(o[mask])
            step_err = np.full(mask.shape, np.nan)
            step_err[mask] = directional_error(p[mask], o[mask])
            instance = traj.instance
            rmse = ro.rmse() if ro is not None else None
            de = ro.directional_error() if ro is not None else None
            if ro is not None:
                per_fold["rmse"][k].append(rmse[ro.rolled])
                per_fold["de"][k].append(de[np.isfinite(de)])
            for n, ident in enumerate(ids):
                if not mask[:, n].any():
                    continue
                record: dict[str, Any] = {
                    "fold": k,
                    "instance": instance,
                    "individual": ident,
                    "r2": velocity_r2(p[mask[:, n], n], o[mask[:, n], n]),
                    "step_directional_error": _nanmean(step_err[:, n]),
                    "n_frames": int(mask[:, n].sum()),
                }
                if ro is not None:
                    record["rmse"] = float(rmse[n])
                    record["directional_error"] = _nanmean(de[:, n])
                individual_rows.append(record)
    fold_rows = []
    for k, (train, test) in enumerate(splits):
        p = np.concatenate(per_fold["p"][k])
        o = np.concatenate(per_fold["o"][k])
        record = {
            "fold": k,
            "instances": ",".join(data[int(j)].instance for j in test),
            "n_train": len(train),
            "n_individuals": len({r["individual"] for r in individual_rows if r["fold"] == k}),
            "n_frames": int(p.shape[0]),
        }
        if rollout:
            record["rmse"] = _nanmean(np.concatenate(per_fold["rmse"][k]))
            record["directional_error"] = _nanmean(np.concatenate(per_fold["de"][k]))
        record["r2"] = velocity_r2(p, o)
        record["step_directional_error"] = _nanmean(directional_error(p, o))
        fold_rows.append(record)
    return _Evaluation(pd.DataFrame(fold_rows), pd.DataFrame(individual_rows))


@dataclass(frozen=True)
class _EvaluateTask:
    model: ForceModel
    data: TrajectorySet
    splits: tuple[tuple[np.ndarray, np.ndarray], ...]
    rollout: bool

    def __call__(self) -> _Evaluation:
        return _evaluate(self.model, self.data, self.splits, self.rollout)


def _rollout_default(model: ForceModel, rollout: bool | None) -> bool:
    if rollout is None:
        return model.target == "velocity"
    if not isinstance(rollout, bool | np.bool_):
        raise ValueError(f"rollout must be True, False or None, got {rollout!r}")
    return bool(rollout)


def cross_validate_model(
    model: ForceModel,
    data: Data,
    cv: Any = None,
    *,
    groups: Sequence[Any] | None = None,
    rollout: bool | None = None,
    per_individual: bool = False,
    n_jobs: int | None = 1,
) -> pd.DataFrame:
    """Held-out metrics of ``model`` on every fold of instance-grouped cross-validation.

    Parameters
    ----------
    model : ForceModel
        With ``grouping="shared"`` or ``"pooled"``; a clone is fitted on every training set.
    data : TrajectorySet or list of Trajectories
        At least two instances; individuals are matched across instances by id.
    cv : None, int or scikit-learn splitter
        ``None``: :class:`~sklearn.model_selection.LeaveOneGroupOut` (leave one instance out);
        an integer k: :class:`~sklearn.model_selection.GroupKFold` with k folds; or any splitter
        whose ``split(X, y, groups)`` takes the instances as ``X``.
    groups : sequence of length n_instances, optional
        Group of every instance for the splitter; the instance labels by default (give, e.g.,
        the recording day to keep the instances of one day together).
    rollout : bool, optional
        Compute the rollout metrics (``rmse``, ``directional_error``); by default for the
        velocity target and not for the heading target.
    per_individual : bool, default False
        One row per fold, held-out instance and individual instead of one per fold.
    n_jobs : int, optional
        Fit the folds in parallel (joblib); the held-out rollouts then run in one batched call.

    Returns
    -------
    DataFrame
        Per fold: ``fold``, ``instances`` (held-out labels, comma-separated), ``n_train``
        (training instances), ``n_individuals`` and ``n_frames`` (moving frames predicted),
        ``rmse`` and ``directional_error`` (with ``rollout``), ``r2`` and
        ``step_directional_error`` (see the module docstring). Per individual: ``fold``,
        ``instance``, ``individual`` and the same metrics.
    """
    model = _check_model(model)
    data = _check_data(data)
    splits = _splits(cv, data, groups)
    rollout = _rollout_default(model, rollout)
    jobs = _n_jobs(n_jobs)
    fitted = _parallel(jobs, [_FoldTask(model, data, train) for train, _ in splits])
    result = _evaluate(model, data, splits, rollout, fitted=fitted)
    return result.individuals if per_individual else result.folds


# ----------------------------------------------------------------------------------------------
# in-sample information criteria
# ----------------------------------------------------------------------------------------------


def in_sample_criteria(model: ForceModel, data: Data) -> dict[str, float]:
    """Gaussian AIC and BIC of ``model`` fitted to all of ``data``.

    A clone of ``model`` is fitted to ``data``; the residual sum of squares is over its design
    rows (:meth:`ForceModel.design`): the velocity error for the velocity target (two rows per
    moving individual and frame), and for the heading target the sine of the angle between the
    observed heading and the predicted force (one row each; the raw perpendicular residual of
    the linear fit shrinks with the force and would favour models with weaker forces). ``k``
    counts the coefficients fitted:
    terms times fits (individuals for ``"shared"``), without the fixed reference term of the
    heading target and without terms that never act in a fit's rows.
    ``AIC = n log(RSS / n) + 2 k``, ``BIC = n log(RSS / n) + k log n``
    (:func:`forcefit.metrics.information_criteria`). Only differences between models fitted to
    the same rows mean anything: compare ``n_obs``.

    Parameters
    ----------
    model : ForceModel
    data : TrajectorySet or list of Trajectories

    Returns
    -------
    dict
        ``n_obs``, ``n_params``, ``rss``, ``aic``, ``bic``.
    """
    if not isinstance(model, ForceModel):
        raise TypeError(f"model must be a forcefit.model.ForceModel, got {type(model).__name__}")
    data = as_trajectory_set(data)
    design = model.design(data)
    fitted = clone(model).fit_design(design)
    keys, rows = design.group_rows(fitted.grouping)
    lookup = {key: g for g, key in enumerate(fitted.groups_)}
    n_params = 0
    residual = np.zeros(design.n_rows)
    for key, r in zip(keys, rows, strict=True):
        g = lookup[key]
        c = fitted.coef_[g]
        free = fitted.identified_[g].copy()
        if fitted.target == "velocity":
            residual[r] = design.y[r] - design.X[r] @ c
        else:
            # the sine of the angle between the observed heading and the predicted force: the
            # perpendicular residual scaled by the force, so that a model with weaker forces
            # does not look better (the raw perpendicular residual shrinks with |F c|)
            force = np.einsum("rak,k->ra", design.features[r], c)
            norm = np.linalg.norm(force, axis=1)
            u = design.headings[r]
            cross = u[:, 0] * force[:, 1] - u[:, 1] * force[:, 0]
            residual[r] = np.divide(cross, norm, out=np.ones_like(cross), where=norm > 0)
            free[fitted.terms_.index(fitted.reference)] = False
        n_params += int(free.sum())
    rss = float(np.sum(residual**2))
    criteria = information_criteria(rss, design.n_rows, n_params)
    return {"n_obs": design.n_rows, "n_params": n_params, "rss": rss, **criteria}


# ----------------------------------------------------------------------------------------------
# library comparison
# ----------------------------------------------------------------------------------------------


def _candidate_models(
    candidates: Mapping[str, ForceLibrary | ForceModel], model: ForceModel | None
) -> dict[str, ForceModel]:
    if not isinstance(candidates, Mapping):
        raise TypeError(
            "candidates must be a mapping of name -> ForceLibrary or ForceModel, got "
            f"{type(candidates).__name__}"
        )
    if len(candidates) == 0:
        raise ValueError("candidates must hold at least one library or model, got none")
    template = ForceModel(grouping="shared") if model is None else _check_model(model)
    out: dict[str, ForceModel] = {}
    for name, candidate in candidates.items():
        if isinstance(candidate, ForceLibrary):
            out[str(name)] = clone(template).set_params(library=clone(candidate))
        elif isinstance(candidate, ForceModel):
            out[str(name)] = _check_model(candidate, f"candidate {name!r}")
        else:
            raise TypeError(
                f"candidate {name!r} must be a ForceLibrary or a ForceModel, got "
                f"{type(candidate).__name__}"
            )
    return out


def _metric_columns(folds: pd.DataFrame) -> list[str]:
    return [m for m in METRICS if m in folds.columns]


def _signed(metric: str, values: np.ndarray) -> np.ndarray:
    """Values oriented so that larger is worse."""
    return -values if METRICS[metric] else values


def compare_libraries(
    candidates: Mapping[str, ForceLibrary | ForceModel],
    data: Data,
    *,
    model: ForceModel | None = None,
    cv: Any = None,
    groups: Sequence[Any] | None = None,
    rollout: bool | None = None,
    rank_by: str | None = None,
    criteria: bool = True,
    return_folds: bool = False,
    n_jobs: int | None = 1,
) -> pd.DataFrame | tuple[pd.DataFrame, pd.DataFrame]:
    """Compare candidate libraries (or models) on the same held-out folds.

    Parameters
    ----------
    candidates : mapping of str to ForceLibrary or ForceModel
        A library is fitted as ``model`` with its library replaced; a model as it is.
    data : TrajectorySet or list of Trajectories
    model : ForceModel, optional
        The template of library candidates (regressor, grouping, target, thresholds); default
        ``ForceModel(grouping="shared")``.
    cv, groups, rollout
        As in :func:`cross_validate_model` (``rollout`` applies to every candidate; by default
        it follows the template's target).
    rank_by : str, optional
        The metric of the ranking: ``"rmse"`` (default with rollouts), ``"directional_error"``,
        ``"r2"``, ``"step_directional_error"`` (default without rollouts), ``"aic"`` or
        ``"bic"``.
    criteria : bool, default True
        Also fit every candidate to all of ``data`` for AIC and BIC (:func:`in_sample_criteria`).
    return_folds : bool, default False
        Also return the per-fold table of every candidate.
    n_jobs : int, optional
        Candidates in parallel (joblib).

    Returns
    -------
    table : DataFrame
        One row per candidate, best first: ``library``, ``terms`` (names joined by ``+``),
        ``n_terms``, ``n_folds``, for every metric ``<metric>_mean`` and ``<metric>_se`` (standard
        error over folds), ``delta`` and ``delta_se`` (paired difference to the best candidate in
        ``rank_by`` over the same folds, oriented so that positive is worse, and its standard
        error), with ``criteria`` ``n_obs``, ``n_params``, ``aic``, ``bic``, ``delta_aic``,
        ``delta_bic``; and ``rank`` (1 = best).
    folds : DataFrame
        With ``return_folds``: the per-fold tables, with a ``library`` column.
    """
    data = _check_data(data)
    models = _candidate_models(candidates, model)
    template = model if model is not None else next(iter(models.values()))
    do_rollout = _rollout_default(template, rollout)
    if rank_by is None:
        rank_by = "rmse" if do_rollout else "step_directional_error"
    allowed = [*(m for m in METRICS if do_rollout or m not in ROLLOUT_METRICS)]
    if criteria:
        allowed += ["aic", "bic"]
    one_of(allowed)(rank_by, "rank_by")
    splits = tuple(_splits(cv, data, groups))
    jobs = _n_jobs(n_jobs)
    tasks: list[Callable[[], Any]] = [
        _EvaluateTask(m, data, splits, do_rollout) for m in models.values()
    ]
    if criteria:
        tasks += [_CriteriaTask(m, data) for m in models.values()]
    results = _parallel(jobs, tasks)
    evaluations: list[_Evaluation] = results[: len(models)]
    infos: list[dict[str, float]] = results[len(models) :]

    n_folds = len(splits)
    rows = []
    for k, (name, m) in enumerate(models.items()):
        folds = evaluations[k].folds
        names = (m.library if m.library is not None else harem()).names
        row: dict[str, Any] = {
            "library": name,
            "terms": "+".join(names),
            "n_terms": len(names),
            "n_folds": n_folds,
        }
        for metric in _metric_columns(folds):
            values = folds[metric].to_numpy(dtype=float)
            row[f"{metric}_mean"] = float(values.mean())
            row[f"{metric}_se"] = float(values.std(ddof=1) / np.sqrt(n_folds)) if n_folds > 1 else np.nan
        if criteria:
            info = infos[k]
            row.update({key: info[key] for key in ("n_obs", "n_params", "aic", "bic")})
        rows.append(row)
    table = pd.DataFrame(rows)
    if criteria:
        table["delta_aic"] = table["aic"] - table["aic"].min()
        table["delta_bic"] = table["bic"] - table["bic"].min()
    # ranking and paired differences to the best
    if rank_by in ("aic", "bic"):
        badness = table[rank_by].to_numpy(dtype=float)
    else:
        badness = _signed(rank_by, table[f"{rank_by}_mean"].to_numpy(dtype=float))
    order = np.argsort(badness, kind="stable")
    rank = np.empty(len(order), dtype=int)
    rank[order] = np.arange(1, len(order) + 1)
    table["rank"] = rank
    if rank_by in METRICS:
        per_fold = np.stack(
            [_signed(rank_by, e.folds[rank_by].to_numpy(dtype=float)) for e in evaluations]
        )
        diff = per_fold - per_fold[order[0]]
        table["delta"] = diff.mean(axis=1)
        table["delta_se"] = diff.std(axis=1, ddof=1) / np.sqrt(n_folds) if n_folds > 1 else np.nan
    table = table.sort_values("rank", kind="stable").reset_index(drop=True)
    if not return_folds:
        return table
    fold_table = pd.concat(
        [e.folds.assign(library=name) for name, e in zip(models, evaluations, strict=True)],
        ignore_index=True,
    )
    return table, fold_table


@dataclass(frozen=True)
class _CriteriaTask:
    model: ForceModel
    data: TrajectorySet

    def __call__(self) -> dict[str, float]:
        return in_sample_criteria(self.model, self.data)


# ----------------------------------------------------------------------------------------------
# ablation
# ----------------------------------------------------------------------------------------------


def _percentiles(samples: np.ndarray, confidence: float, axis: int = -1) -> tuple[np.ndarray, np.ndarray]:
    tail = 50.0 * (1.0 - confidence)
    low = np.percentile(samples, tail, axis=axis)
    high = np.percentile(samples, 100.0 - tail, axis=axis)
    return low, high


def ablation(
    model: ForceModel,
    data: Data,
    *,
    terms: Iterable[str] | None = None,
    cv: Any = None,
    groups: Sequence[Any] | None = None,
    rollout: bool | None = None,
    n_boot: int = 2000,
    confidence: float = 0.95,
    seed: int | np.random.Generator | None = 0,
    return_folds: bool = False,
    n_jobs: int | None = 1,
) -> pd.DataFrame | tuple[pd.DataFrame, pd.DataFrame]:
    """Refit without each term and measure the held-out change, with bootstrap intervals.

    The full model and every ablated model (``library.without(term)``) are evaluated on the same
    folds (:func:`cross_validate_model`). The change of a metric is a paired difference per fold;
    its interval is the percentile bootstrap of the mean change over folds resampled with
    replacement (with leave-one-instance-out, over instances). The same resamples serve every
    term and metric.

    Parameters
    ----------
    model : ForceModel
        The full model, ``grouping="shared"`` or ``"pooled"``, with its library.
    data : TrajectorySet or list of Trajectories
    terms : iterable of str, optional
        The terms to ablate; by default every term (but the reference of the heading target,
        whose coefficient is fixed to 1).
    cv, groups, rollout
        As in :func:`cross_validate_model`.
    n_boot : int, default 2000
        Bootstrap resamples of the folds.
    confidence : float, default 0.95
        Coverage of the percentile intervals.
    seed : int or Generator, default 0
    return_folds : bool, default False
        Also return the per-fold metrics of the full (``term == "none"``) and every ablated model.
    n_jobs : int, optional
        Models in parallel (joblib).

    Returns
    -------
    table : DataFrame
        One row per ablated term and metric: ``term``, ``metric``, ``full`` and ``ablated``
        (mean over folds), ``change`` (``ablated - full``), ``degradation`` (the change oriented
        so that positive means the model without the term is worse: ``-change`` for ``r2``),
        ``low`` and ``high`` (bootstrap interval of ``degradation``), ``degrades`` (``low > 0``:
        the term is needed at this confidence) and ``n_folds``.
    folds : DataFrame
        With ``return_folds``.
    """
    model = _check_model(model)
    data = _check_data(data)
    confidence = _confidence(confidence, "confidence")
    n_boot = positive_int(n_boot, "n_boot")
    rng = random_generator(seed)
    library = model.library
    if not isinstance(library, ForceLibrary):
        raise ValueError("model.library must be set to the ForceLibrary to ablate, got None")
    if terms is None:
        names = [n for n in library.names if not (model.target == "heading" and n == model.reference)]
    else:
        names = [str(t) for t in terms]
        unknown = [n for n in names if n not in library.names]
        if unknown:
            raise ValueError(f"terms {unknown} are not in the library {list(library.names)}")
        if model.target == "heading" and model.reference in names:
            raise ValueError(
                f"the reference term {model.reference!r} of the heading target cannot be ablated "
                "(its coefficient is fixed to 1); choose another reference to ablate it"
            )
    if not names:
        raise ValueError("there is no term to ablate")
    do_rollout = _rollout_default(model, rollout)
    splits = tuple(_splits(cv, data, groups))
    models = [model] + [clone(model).set_params(library=library.without(n)) for n in names]
    jobs = _n_jobs(n_jobs)
    evaluations: list[_Evaluation] = _parallel(
        jobs, [_EvaluateTask(m, data, splits, do_rollout) for m in models]
    )
    full = evaluations[0].folds
    metrics = _metric_columns(full)
    n_folds = len(splits)
    resample = rng.integers(0, n_folds, size=(n_boot, n_folds))
    rows = []
    for name, evaluation in zip(names, evaluations[1:], strict=True):
        for metric in metrics:
            a = evaluation.folds[metric].to_numpy(dtype=float)
            f = full[metric].to_numpy(dtype=float)
            change = a - f
            degradation = _signed(metric, change)
            boot = degradation[resample].mean(axis=1)
            low, high = _percentiles(boot, confidence)
            rows.append(
                {
                    "term": name,
                    "metric": metric,
                    "full": float(f.mean()),
                    "ablated": float(a.mean()),
                    "change": float(change.mean()),
                    "degradation": float(degradation.mean()),
                    "low": float(low),
                    "high": float(high),
                    "degrades": bool(low > 0),
                    "n_folds": n_folds,
                }
            )
    table = pd.DataFrame(rows)
    if not return_folds:
        return table
    fold_table = pd.concat(
        [e.folds.assign(term=t) for t, e in zip(["none", *names], evaluations, strict=True)],
        ignore_index=True,
    )
    return table, fold_table


# ----------------------------------------------------------------------------------------------
# bootstrap of the coefficients
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _WeightedFit:
    """Refit the coefficients of every group from a design with instance counts as weights.

    An integer row weight equals repeating the row (:meth:`ForceModel.fit_design`), so weighting
    each instance's rows by how often it was drawn is the same as refitting on the resampled
    instances, without rebuilding the design. The refit is the model's own (cosine refinement of
    the heading target and ``min_activity`` included).
    """

    model: ForceModel
    design: DesignMatrix
    instance_code: np.ndarray
    groups: tuple[tuple[str, str], ...]

    def __call__(self, counts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Coefficients (n_groups, n_terms) of one resample and the groups present in it.

        NaN marks a group absent from the resample and a term that never acts in a group's
        resampled rows (it is not estimated there).
        """
        weights = counts[self.instance_code].astype(float)
        fitted = clone(self.model).fit_design(self.design, sample_weight=weights)
        index = {key: g for g, key in enumerate(fitted.groups_)}
        coef = np.full((len(self.groups), len(fitted.terms_)), np.nan)
        present = np.zeros(len(self.groups), dtype=bool)
        for g, key in enumerate(self.groups):
            h = index.get(key)
            if h is None:
                continue
            present[g] = True
            coef[g] = np.where(fitted.identified_[h], fitted.coef_[h], np.nan)
        return coef, present


@dataclass(frozen=True)
class _BootstrapChunk:
    fit: _WeightedFit
    counts: np.ndarray  # (n_chunk, n_instances)

    def __call__(self) -> tuple[np.ndarray, np.ndarray]:
        results = [self.fit(c) for c in self.counts]
        return np.stack([r[0] for r in results]), np.stack([r[1] for r in results])


def bootstrap_coefficients(
    model: ForceModel,
    data: Data,
    *,
    n_boot: int = 200,
    confidence: float = 0.95,
    seed: int | np.random.Generator | None = 0,
    return_samples: bool = False,
    n_jobs: int | None = 1,
) -> pd.DataFrame | tuple[pd.DataFrame, np.ndarray]:
    """Percentile bootstrap intervals of the coefficients over instances.

    Every replicate draws ``n_instances`` instances with replacement and refits the model's
    coefficients on them (the design is built once; the instances' rows are weighted by how
    often they were drawn, which for the non-negative regressors is the same as repeating them).
    An individual that does not move in any drawn instance has no coefficients in that replicate.

    Parameters
    ----------
    model : ForceModel
        ``grouping="shared"`` or ``"pooled"``, with a regressor of :mod:`forcefit.regressors`.
    data : TrajectorySet or list of Trajectories
        At least two instances.
    n_boot : int, default 200
    confidence : float, default 0.95
    seed : int or Generator, default 0
    return_samples : bool, default False
        Also return the replicates, an array of shape (n_boot, n_groups, n_terms), groups in the
        order of the table.
    n_jobs : int, optional
        Replicates in parallel (joblib), in chunks that do not depend on ``n_jobs``.

    Returns
    -------
    table : DataFrame
        One row per individual and term: ``instance`` (``"*"``), ``individual``, ``term``,
        ``estimate`` (the fit to all of ``data``), ``identified`` (whether the term acts in the
        individual's rows of ``data``: when not, ``estimate`` is 0 and carries no information),
        ``mean``, ``std``, ``low`` and ``high`` (over
        the replicates in which the term is estimated for the individual), ``n_boot`` (the
        replicates in which the individual is present) and ``identified_fraction`` (of those,
        the fraction in which the term acts in the individual's rows: a term whose zone is never
        occupied in a resample is not estimated there, and does not count as a zero).
    samples : ndarray of shape (n_boot, n_groups, n_terms)
        With ``return_samples``; NaN where the individual is absent or the term not estimated.
    """
    model = _check_model(model)
    data = _check_data(data)
    n_boot = positive_int(n_boot, "n_boot")
    confidence = _confidence(confidence, "confidence")
    rng = random_generator(seed)
    jobs = _n_jobs(n_jobs)
    design = model.design(data)
    fitted = clone(model).fit_design(design)
    codes = {label: k for k, label in enumerate(data.instances)}
    instance_code = np.fromiter(
        (codes[label] for label in design.instance), dtype=np.intp, count=design.n_rows
    )
    weighted = _WeightedFit(
        model=clone(model), design=design, instance_code=instance_code, groups=tuple(fitted.groups_)
    )
    n_instances = len(data)
    draws = rng.integers(0, n_instances, size=(n_boot, n_instances))
    counts = np.stack([np.bincount(d, minlength=n_instances) for d in draws])
    chunk = 25
    tasks = [
        _BootstrapChunk(weighted, counts[start : start + chunk]) for start in range(0, n_boot, chunk)
    ]
    parts = _parallel(jobs, tasks)
    samples = np.concatenate([p[0] for p in parts])  # (n_boot, n_groups, n_terms)
    present = np.concatenate([p[1] for p in parts])  # (n_boot, n_groups)
    tail = 50.0 * (1.0 - confidence)
    records = []
    for g, key in enumerate(fitted.groups_):
        n_present = int(present[:, g].sum())
        for k, term in enumerate(fitted.terms_):
            values = samples[:, g, k]
            values = values[np.isfinite(values)]
            if values.size:
                low, high = np.percentile(values, [tail, 100.0 - tail])
                mean = float(values.mean())
                std = float(values.std(ddof=1)) if values.size > 1 else 0.0
            else:
                low = high = mean = std = float("nan")
            records.append(
                {
                    "instance": key[0],
                    "individual": key[1],
                    "term": term,
                    "estimate": float(fitted.coef_[g, k]),
                    "identified": bool(fitted.identified_[g, k]),
                    "mean": mean,
                    "std": std,
                    "low": float(low),
                    "high": float(high),
                    "n_boot": n_present,
                    "identified_fraction": values.size / n_present if n_present else float("nan"),
                }
            )
    table = pd.DataFrame(records)
    return (table, samples) if return_samples else table


# ----------------------------------------------------------------------------------------------
# grid search helpers
# ----------------------------------------------------------------------------------------------


def _rollout_values(estimator: ForceModel, X: Any, which: str) -> np.ndarray:
    rollouts = simulate_models({"estimator": estimator}, as_trajectory_set(X), roll="fitted")
    values = []
    for ro in rollouts["estimator"]:
        if which == "rmse":
            values.append(ro.rmse()[ro.rolled])
        else:
            err = ro.directional_error()
            values.append(err[np.isfinite(err)])
    out = np.concatenate(values) if values else np.zeros(0)
    out = out[np.isfinite(out)]
    if out.size == 0:
        raise ValueError(
            "no moving individual of X has coefficients in the fitted model (with "
            "grouping='specific' held-out instances have none; use 'shared' or 'pooled')"
        )
    return out


def rollout_rmse_scorer(estimator: ForceModel, X: Any, y: None = None) -> float:
    """Scorer for GridSearchCV: minus the mean rollout RMSE of the individuals of ``X``.

    ``X`` is a list of Trajectories (the held-out instances of a fold); every individual that
    moves in an instance and has coefficients is rolled (:meth:`ForceModel.simulate`; the
    others are replayed from the data) and its position RMSE (eq. 4.8) averaged. Negated, so
    that larger is better.
    """
    return -float(_rollout_values(estimator, X, "rmse").mean())


def rollout_directional_error_scorer(estimator: ForceModel, X: Any, y: None = None) -> float:
    """Scorer for GridSearchCV: minus the mean rollout directional error (eq. 4.9) over the
    moving frames of the rolled individuals of ``X``."""
    return -float(_rollout_values(estimator, X, "directional_error").mean())


def model_scorer(estimator: ForceModel, X: Any, y: None = None) -> float:
    """Scorer for GridSearchCV: :meth:`ForceModel.score` (for multi-metric ``scoring`` dicts)."""
    return float(estimator.score(X))


def tie_parameters(
    param_grid: Mapping[str, Sequence[Any]] | Sequence[Mapping[str, Sequence[Any]]],
    ties: Mapping[str, str],
) -> list[dict[str, list[Any]]]:
    """A parameter grid in which some parameters follow others (for ``GridSearchCV``).

    Parameters
    ----------
    param_grid : dict of str to sequence, or a list of such dicts
        As for :class:`~sklearn.model_selection.GridSearchCV`.
    ties : dict of str to str
        ``follower -> leader``: the follower takes the leader's value in every candidate, e.g.
        ``{"library__attraction__inner": "library__repulsion__radius"}``. A leader must be in
        every grid; a follower must not.

    Returns
    -------
    list of dict
        One sub-grid per combination of the leaders' values, with each leader and its followers
        fixed to that value and every other parameter left as a list.
    """
    grids = [param_grid] if isinstance(param_grid, Mapping) else list(param_grid)
    if not isinstance(ties, Mapping):
        raise TypeError(f"ties must be a dict follower -> leader, got {type(ties).__name__}")
    out: list[dict[str, list[Any]]] = []
    for grid in grids:
        if not isinstance(grid, Mapping):
            raise TypeError(f"param_grid must be a dict or a list of dicts, got {type(grid).__name__}")
        for follower, leader in ties.items():
            if leader not in grid:
                raise ValueError(f"the tied parameter {follower!r} follows {leader!r}, which is not in the grid")
            if follower in grid:
                raise ValueError(
                    f"{follower!r} follows {leader!r}; leave it out of the grid (it is set from {leader!r})"
                )
        leaders = list(dict.fromkeys(ties.values()))
        others = {k: list(v) for k, v in grid.items() if k not in leaders}
        for values in itertools.product(*(list(grid[name]) for name in leaders)):
            sub = dict(others)
            for name, value in zip(leaders, values, strict=True):
                sub[name] = [value]
                for follower, leader in ties.items():
                    if leader == name:
                        sub[follower] = [value]
            out.append(sub)
    return out


def grid_search(
    model: ForceModel,
    param_grid: Mapping[str, Sequence[Any]] | Sequence[Mapping[str, Sequence[Any]]],
    data: Data,
    *,
    cv: Any = None,
    groups: Sequence[Any] | None = None,
    scoring: Any = None,
    refit: bool | str = True,
    n_jobs: int | None = 1,
) -> Any:
    """``GridSearchCV`` over a ForceModel with instance-grouped folds, fitted on ``data``.

    A shortcut for ``GridSearchCV(model, param_grid, cv=cv, scoring=scoring, refit=refit,
    n_jobs=n_jobs).fit(list(data), groups=instance_labels(data))`` with ``cv`` as in
    :func:`cross_validate_model`; ``error_score="raise"``, so that a failing candidate is never
    silently NaN.

    With ``n_jobs`` other than 1 the candidates run in joblib's process workers, one BLAS thread
    each.

    Returns
    -------
    sklearn.model_selection.GridSearchCV
        Fitted: ``best_params_``, ``cv_results_``, ``best_estimator_`` (refitted on all data).
    """
    from sklearn.model_selection import GridSearchCV

    model = _check_model(model)
    data = _check_data(data)
    grids = [param_grid] if isinstance(param_grid, Mapping) else list(param_grid)
    for grid in grids:
        for key in grid:
            owner, nested, _ = str(key).partition("__")
            if nested and getattr(model, owner, None) is None:
                raise ValueError(
                    f"param_grid sets {key!r} but model.{owner} is None; give the model its "
                    f"{owner} explicitly (e.g. ForceModel(library=harem(), "
                    "regressor=NonNegativeRidge()))"
                )
    if groups is None:
        groups = instance_labels(data)
    if cv is None:
        cv = LeaveOneGroupOut()
    elif is_integer(cv):
        cv = GroupKFold(n_splits=int(cv))
    jobs = _n_jobs(n_jobs)
    search = GridSearchCV(
        model,
        param_grid,
        scoring=scoring,
        cv=cv,
        refit=refit,
        n_jobs=jobs,
        error_score="raise",
    )
    return search.fit(list(data), groups=np.asarray(groups, dtype=object))


__all__ = [
    "METRICS",
    "ablation",
    "bootstrap_coefficients",
    "compare_libraries",
    "cross_validate_model",
    "grid_search",
    "in_sample_criteria",
    "instance_labels",
    "model_scorer",
    "rollout_directional_error_scorer",
    "rollout_rmse_scorer",
    "tie_parameters",
]
