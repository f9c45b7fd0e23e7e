"""Forecasts over a horizon: each individual rolled forward alone, its neighbours from the data.

A one-step error says little at 30 frames per second, where the next heading is almost the last
one. The field judges a model of collective motion by what it predicts further ahead (Heras et
al. 2019, PLoS Comput Biol 15:e1007354: does the fish turn left or right in the next second?).
:func:`forecast_headings` starts a rollout at every frame of the data (or every ``stride``-th):
the focal individual moves by the fitted model from its observed state (its position and its
last step) for the longest horizon, while every other individual (and the herder) replays its
observed track, as in :meth:`forcefit.model.ForceModel.simulate` with ``mode="one"`` (it uses
that method's stepping). Its heading change at each horizon is compared with the observed one:

heading change
    ``Delta_k = wrap(theta(s + k) - theta(s))``, with ``theta(t)`` the direction of the step
    that ends at frame ``t`` (``x(t) - x(t - 1)``) and ``s`` the start frame; a horizon of
    ``h`` seconds is ``k = max(1, round(h * fps))`` frames. :func:`heading_errors` scores the
    circular error ``|wrap(Delta_predicted - Delta_observed)|`` (radians, 0 to pi).
turn
    Left (counter-clockwise, ``Delta > 0``) or right over a horizon. :func:`turn_accuracy`
    counts a predicted turn of the observed side as correct; a model that predicts no turn at
    all (``|Delta_predicted| < 1e-9`` rad, inertia alone: it keeps its heading) scores one half,
    the expected accuracy of a coin flip between the sides.

The intervals are percentile bootstraps over clusters of consecutive start frames (all
individuals of ``cluster_seconds`` of one instance in a cluster): forecasts that start a frame
apart share most of their future, and the individuals of a group turn together, so single rows
are far from independent. The models of one comparison are scored on the rows they all predict
and resampled with the same draws (paired).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from forcefit._typing import FloatArray
from forcefit.data import Trajectories, TrajectorySet
from forcefit.library import as_trajectory_set, instance_frames
from forcefit.model import ForceModel
from forcefit.validation import number, positive_int, random_generator, sequence_of

#: a predicted heading change smaller than this (radians) is no turn (ties score one half)
NO_TURN = 1e-9
#: the horizons of Heras et al.'s comparison and the fish study (seconds)
HORIZONS = (0.1, 0.25, 0.5, 1.0)

_KEYS = ["instance", "start", "agent", "horizon"]


def wrap_angle(angle: FloatArray) -> FloatArray:
    """Angles wrapped to ``[-pi, pi)``.

    Parameters
    ----------
    angle : ndarray

    Returns
    -------
    ndarray
        Of the same shape.
    """
    return (np.asarray(angle, dtype=float) + np.pi) % (2.0 * np.pi) - np.pi


@dataclass(frozen=True)
class Forecast:
    """Heading changes predicted by a model and observed, by :func:`forecast_headings`.

    Attributes
    ----------
    table : DataFrame
        One row per (instance, start frame, individual, horizon): ``instance``, ``start``
        (frame ``s``), ``agent`` (id), ``horizon`` (seconds asked), ``frames`` (``k``),
        ``seconds`` (``k / fps``), ``observed`` and ``predicted`` heading change (radians,
        ``[-pi, pi)``).
    horizons : tuple of float
        The horizons (seconds).
    """

    table: pd.DataFrame
    horizons: tuple[float, ...]


def _check_horizons(horizons: Any) -> tuple[float, ...]:
    values = sequence_of(number(0, None, low_open=True))(horizons, "horizons")
    return tuple(float(v) for v in values)


def horizon_frames(horizon: float, fps: float) -> int:
    """Frames of a horizon of ``horizon`` seconds at ``fps``: ``max(1, round(horizon * fps))``."""
    return max(1, int(round(float(horizon) * float(fps))))


def forecast_headings(
    model: ForceModel,
    data: TrajectorySet | Trajectories | Sequence[Trajectories],
    horizons: Sequence[float] = HORIZONS,
    *,
    stride: int = 1,
    chunk: int = 2048,
) -> Forecast:
    """Roll every moving individual forward alone from many start frames; score its headings.

    From each start frame ``s`` (every ``stride``-th frame from which the longest horizon fits
    in the instance) every follower that the model has coefficients for, that moves in the
    instance and that moves at ``s`` (its last step ``x(s) - x(s - 1)`` at least the model's
    ``min_speed``) is rolled forward by the model for the longest horizon, the other
    individuals (and the herder) replaying the data (module docstring). A (start, individual,
    horizon) is scored when the observed step that ends at the horizon is moving too and the
    prediction is finite.

    Parameters
    ----------
    model : ForceModel
        Fitted. For the heading target the rolled individual moves at its observed speed (the
        model predicts directions), as in :meth:`ForceModel.simulate`.
    data : TrajectorySet, Trajectories or list of Trajectories
        Held-out data, in the model's units.
    horizons : sequence of float, default (0.1, 0.25, 0.5, 1.0)
        Seconds ahead.
    stride : int, default 1
        Frames between start frames.
    chunk : int, default 2048
        Rollouts computed at once (memory).

    Returns
    -------
    Forecast

    Raises
    ------
    ValueError
        A horizon that is not positive, or the longest horizon longer than every instance
        (naming the frames it needs and the longest instance's). Instances too short for the
        longest horizon are skipped.
    """
    if not isinstance(model, ForceModel):
        raise TypeError(f"model must be a fitted ForceModel, got {type(model).__name__}")
    model._check_fitted()
    horizons = _check_horizons(horizons)
    stride = positive_int(stride, "stride")
    chunk = positive_int(chunk, "chunk")
    data = as_trajectory_set(data)
    model.library_.check_data(data)
    longest = max(horizons)
    need = {t.instance: horizon_frames(longest, t.fps) + 2 for t in data}
    if all(t.n_frames < need[t.instance] for t in data):
        widest = max(data, key=lambda t: t.n_frames)
        raise ValueError(
            f"horizons must fit in an instance: the longest horizon, {longest:g} s, needs "
            f"{need[widest.instance]} frames (the step before the start and "
            f"{need[widest.instance] - 2} ahead), but the longest instance, "
            f"{widest.instance!r}, has {widest.n_frames}"
        )
    tables = [
        _forecast_instance(model, traj, horizons, stride, chunk)
        for traj in data
        if traj.n_frames >= need[traj.instance]
    ]
    table = pd.concat(tables, ignore_index=True) if tables else _empty()
    return Forecast(table=table, horizons=horizons)


def _empty() -> pd.DataFrame:
    return pd.DataFrame(
        {
            "instance": pd.Series(dtype=object),
            "start": pd.Series(dtype=np.int64),
            "agent": pd.Series(dtype=object),
            "horizon": pd.Series(dtype=float),
            "frames": pd.Series(dtype=np.int64),
            "seconds": pd.Series(dtype=float),
            "observed": pd.Series(dtype=float),
            "predicted": pd.Series(dtype=float),
        }
    )


def _forecast_instance(
    model: ForceModel, traj: Trajectories, horizons: tuple[float, ...], stride: int, chunk: int
) -> pd.DataFrame:
    frames = instance_frames(traj, min_speed=model.min_speed, min_displacement=model.min_displacement)
    threshold = frames.min_speed
    followers = np.asarray(traj.followers, dtype=np.intp)
    n = len(followers)
    ks = np.array([horizon_frames(h, traj.fps) for h in horizons])
    K = int(ks.max())
    positions = traj.positions[:, followers]
    velocity = traj.velocities()[:, followers]
    with np.errstate(invalid="ignore"):
        moving = np.linalg.norm(velocity, axis=-1) >= threshold  # (T, n); NaN -> False
    coef = model._coef_grid(traj)  # (n, K_terms), NaN: no coefficients
    focal_ok = np.isfinite(coef).all(axis=1) & frames.moving_individuals
    starts = np.arange(1, traj.n_frames - K, stride)  # s - 1 >= 0 and s + K <= T - 1
    offsets = np.arange(-1, K + 1)  # window frames s - 1 ... s + K
    # candidate (start, focal) rollouts: the focal moves at its last step and its track is whole
    window = starts[:, None] + offsets[None, :]  # (S, K + 2)
    whole = np.isfinite(positions[window]).all(axis=(1, 3))  # (S, n)
    candidate = whole & moving[starts - 1] & focal_ok[None, :]
    s_idx, a_idx = np.nonzero(candidate)
    ids = np.asarray(traj.ids, dtype=object)[followers]
    herder_track = None if traj.herder is None else traj.positions[:, traj.herder]
    parts = []
    coef0 = np.nan_to_num(coef)
    for lo in range(0, len(s_idx), chunk):
        s_c, a_c = s_idx[lo : lo + chunk], a_idx[lo : lo + chunk]
        w = window[s_c]  # (R, K + 2)
        R = len(s_c)
        pos = positions[w].copy()  # (R, K + 2, n, 2)
        vel = velocity[w].copy()
        herder = None if herder_track is None or not model.library_.requires_herder else herder_track[w].copy()
        rolled = np.zeros((R, n), dtype=bool)
        rolled[np.arange(R), a_c] = True
        speed = np.linalg.norm(vel, axis=-1)
        ok = np.isfinite(speed)
        count = ok.sum(axis=1)
        mean_speed = np.where(count > 0, np.where(ok, speed, 0).sum(axis=1) / np.maximum(count, 1), 0.0)
        _, sim_vel = model._roll(
            pos, vel, herder, np.broadcast_to(coef0, (R, n, coef0.shape[1])),
            rolled, np.full(R, traj.fps), np.full(R, threshold), mean_speed,
        )
        rows = np.arange(R)
        v0 = vel[rows, 0, a_c]  # the focal's last observed step, x(s) - x(s - 1)
        theta0 = np.arctan2(v0[:, 1], v0[:, 0])
        for h, k in zip(horizons, ks, strict=True):
            vo = vel[rows, k, a_c]  # the observed step that ends at frame s + k
            vp = sim_vel[rows, k, a_c]
            observed = wrap_angle(np.arctan2(vo[:, 1], vo[:, 0]) - theta0)
            predicted = wrap_angle(np.arctan2(vp[:, 1], vp[:, 0]) - theta0)
            keep = moving[starts[s_c] + k - 1, a_c] & np.isfinite(vp).all(axis=1) & (
                np.linalg.norm(vp, axis=1) > 0
            )
            parts.append(
                pd.DataFrame(
                    {
                        "instance": traj.instance,
                        "start": starts[s_c][keep].astype(np.int64),
                        "agent": ids[a_c][keep],
                        "horizon": float(h),
                        "frames": int(k),
                        "seconds": float(k) / traj.fps,
                        "observed": observed[keep],
                        "predicted": predicted[keep],
                    }
                )
            )
    if not parts:
        return _empty()
    return pd.concat(parts, ignore_index=True).sort_values(_KEYS, ignore_index=True)


def _common_rows(forecasts: Mapping[str, Forecast]) -> dict[str, pd.DataFrame]:
    """Every model's rows restricted to the (instance, start, agent, horizon) all of them have."""
    if not isinstance(forecasts, Mapping) or not forecasts:
        raise ValueError(
            f"forecasts must be a non-empty mapping of model name to Forecast, got {forecasts!r}"
        )
    for name, fc in forecasts.items():
        if not isinstance(fc, Forecast):
            raise TypeError(f"forecasts[{name!r}] must be a Forecast, got {type(fc).__name__}")
        if fc.table.empty:
            raise ValueError(f"forecasts[{name!r}] has no scored rows")
    keys = None
    for fc in forecasts.values():
        k = pd.MultiIndex.from_frame(fc.table[_KEYS])
        keys = k if keys is None else keys.intersection(k)
    assert keys is not None
    if len(keys) == 0:
        raise ValueError("the forecasts have no (instance, start, agent, horizon) in common")
    keys = keys.sort_values()
    return {
        name: fc.table.set_index(_KEYS).loc[keys].reset_index() for name, fc in forecasts.items()
    }


def _clusters(table: pd.DataFrame, cluster_frames: Mapping[str, int]) -> np.ndarray:
    """Cluster code of every row: (instance, start // cluster frames)."""
    size = table["instance"].map(cluster_frames).to_numpy(dtype=np.int64)
    block = table["start"].to_numpy(dtype=np.int64) // size
    return pd.MultiIndex.from_arrays([table["instance"].to_numpy(), block]).factorize()[0]


def _bootstrap(
    values: Mapping[str, FloatArray],
    clusters: np.ndarray,
    n_boot: int,
    rng: np.random.Generator,
) -> dict[str, FloatArray]:
    """Means of every model's values over ``n_boot`` cluster resamples (the same for all)."""
    n_clusters = int(clusters.max()) + 1
    draws = rng.integers(0, n_clusters, size=(n_boot, n_clusters))
    weight = np.zeros((n_boot, n_clusters))
    np.add.at(weight, (np.repeat(np.arange(n_boot), n_clusters), draws.ravel()), 1.0)
    count = np.bincount(clusters, minlength=n_clusters).astype(float)
    out = {}
    for name, v in values.items():
        sums = np.bincount(clusters, weights=v, minlength=n_clusters)
        with np.errstate(invalid="ignore", divide="ignore"):
            out[name] = (weight @ sums) / (weight @ count)
    return out


def _check_scoring(level: Any, n_boot: Any, cluster_seconds: Any) -> tuple[float, int, float]:
    level = float(number(0, 1, low_open=True, high_open=True)(level, "level"))
    n_boot = positive_int(n_boot, "n_boot")
    cluster_seconds = float(number(0, None, low_open=True)(cluster_seconds, "cluster_seconds"))
    return level, n_boot, cluster_seconds


def _cluster_frames(table: pd.DataFrame, cluster_seconds: float) -> dict[str, int]:
    """Start frames per cluster in every instance (its fps from the rows' frames / seconds)."""
    fps = (table["frames"] / table["seconds"]).groupby(table["instance"]).first()
    return {inst: max(1, int(round(cluster_seconds * f))) for inst, f in fps.items()}


def heading_errors(
    forecasts: Mapping[str, Forecast],
    *,
    reference: str | None = None,
    level: float = 0.95,
    n_boot: int = 2000,
    cluster_seconds: float = 1.0,
    seed: int | np.random.Generator | None = 0,
) -> pd.DataFrame:
    """Mean circular error of the heading change per model and horizon, with intervals.

    Parameters
    ----------
    forecasts : mapping of name to Forecast
        The models' forecasts of the same data; scored on the rows all of them have.
    reference : str, optional
        A model (a key of ``forecasts``, inertia alone say) to give every model's difference
        from (``reference - model``: positive when the model errs less).
    level : float, default 0.95
        Of the percentile bootstrap intervals.
    n_boot : int, default 2000
        Bootstrap resamples of the clusters (module docstring).
    cluster_seconds : float, default 1.0
        Length of the clusters of consecutive start frames.
    seed : int or Generator, default 0

    Returns
    -------
    DataFrame
        One row per model and horizon: ``model``, ``horizon`` (s), ``seconds`` (the frames'
        own), ``error`` (mean radians), ``low``, ``high``, ``n`` (rows), ``clusters``, and with
        a reference ``improvement``, ``improvement_low``, ``improvement_high``.
    """
    level, n_boot, cluster_seconds = _check_scoring(level, n_boot, cluster_seconds)
    rows = _common_rows(forecasts)
    if reference is not None and reference not in rows:
        raise ValueError(f"reference must be one of the forecasts {list(rows)}, got {reference!r}")
    rng = random_generator(seed)
    first = next(iter(rows.values()))
    sizes = _cluster_frames(first, cluster_seconds)
    alpha = (1.0 - level) / 2.0
    records = []
    for h in sorted(first["horizon"].unique()):
        mask = (first["horizon"] == h).to_numpy()
        clusters = pd.factorize(_clusters(first[mask], sizes))[0]
        values = {
            name: np.abs(wrap_angle(t["predicted"].to_numpy()[mask] - t["observed"].to_numpy()[mask]))
            for name, t in rows.items()
        }
        if reference is not None:
            values.update({f"{name}\0gain": values[reference] - v for name, v in list(values.items())})
        boot = _bootstrap(values, clusters, n_boot, rng)
        for name in rows:
            v = values[name]
            record = {
                "model": name,
                "horizon": float(h),
                "seconds": float(first.loc[mask, "seconds"].mean()),
                "error": float(v.mean()),
                "low": float(np.nanquantile(boot[name], alpha)),
                "high": float(np.nanquantile(boot[name], 1 - alpha)),
                "n": int(mask.sum()),
                "clusters": int(clusters.max()) + 1,
            }
            if reference is not None:
                g = values[f"{name}\0gain"]
                record.update(
                    improvement=float(g.mean()),
                    improvement_low=float(np.nanquantile(boot[f"{name}\0gain"], alpha)),
                    improvement_high=float(np.nanquantile(boot[f"{name}\0gain"], 1 - alpha)),
                )
            records.append(record)
    return pd.DataFrame(records)


def turn_labels(change: FloatArray) -> np.ndarray:
    """Side of a heading change: +1 left (counter-clockwise), -1 right, 0 no turn (``|change|
    < NO_TURN``).

    Parameters
    ----------
    change : ndarray
        Heading changes (radians).

    Returns
    -------
    ndarray of int8
    """
    change = np.asarray(change, dtype=float)
    return np.where(np.abs(change) < NO_TURN, 0, np.sign(change)).astype(np.int8)


def turn_accuracy(
    forecasts: Mapping[str, Forecast],
    horizon: float = 1.0,
    *,
    level: float = 0.95,
    n_boot: int = 2000,
    cluster_seconds: float = 1.0,
    seed: int | np.random.Generator | None = 0,
) -> pd.DataFrame:
    """How often each model predicts the side (left or right) of the turn over a horizon.

    A row scores 1 when the predicted heading change at ``horizon`` has the sign of the
    observed one, 0 when the opposite, and 1/2 when the model predicts no turn (inertia);
    rows whose observed change is no turn are left out. Chance is 1/2.

    Parameters
    ----------
    forecasts : mapping of name to Forecast
        The models' forecasts of the same data (each with ``horizon`` among its horizons);
        scored on the rows all of them have.
    horizon : float, default 1.0
        Seconds.
    level, n_boot, cluster_seconds, seed
        As in :func:`heading_errors`.

    Returns
    -------
    DataFrame
        One row per model: ``model``, ``horizon``, ``accuracy``, ``low``, ``high`` (the
        bootstrap interval), ``n`` (rows), ``clusters``, ``no_turn`` (share of rows where the
        model predicts no turn), ``left`` (share of observed left turns).
    """
    level, n_boot, cluster_seconds = _check_scoring(level, n_boot, cluster_seconds)
    horizon = float(number(0, None, low_open=True)(horizon, "horizon"))
    rows = _common_rows(forecasts)
    first = next(iter(rows.values()))
    mask = np.isclose(first["horizon"].to_numpy(), horizon)
    if not mask.any():
        raise ValueError(
            f"horizon must be one of the forecasts' horizons {sorted(float(h) for h in first['horizon'].unique())}, "
            f"got {horizon:g}"
        )
    observed = turn_labels(first["observed"].to_numpy()[mask])
    turned = observed != 0
    table = first[mask][turned]
    clusters = pd.factorize(_clusters(table, _cluster_frames(first, cluster_seconds)))[0]
    values = {}
    shares = {}
    for name, t in rows.items():
        predicted = turn_labels(t["predicted"].to_numpy()[mask])[turned]
        values[name] = np.where(predicted == 0, 0.5, (predicted == observed[turned]).astype(float))
        shares[name] = float(np.mean(predicted == 0)) if len(predicted) else float("nan")
    boot = _bootstrap(values, clusters, n_boot, random_generator(seed))
    alpha = (1.0 - level) / 2.0
    return pd.DataFrame(
        [
            {
                "model": name,
                "horizon": horizon,
                "accuracy": float(v.mean()),
                "low": float(np.nanquantile(boot[name], alpha)),
                "high": float(np.nanquantile(boot[name], 1 - alpha)),
                "n": int(len(v)),
                "clusters": int(clusters.max()) + 1,
                "no_turn": shares[name],
                "left": float(np.mean(observed[turned] > 0)),
            }
            for name, v in values.items()
        ]
    )


__all__ = [
    "HORIZONS",
    "NO_TURN",
    "Forecast",
    "forecast_headings",
    "heading_errors",
    "horizon_frames",
    "turn_accuracy",
    "turn_labels",
    "wrap_angle",
]
