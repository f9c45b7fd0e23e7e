"""How well a force model reproduces data: rollout RMSE, directional error, R², AIC and BIC.

All functions take plain arrays, so they apply to any model's output. Masks select the frames
that count; NaN entries never count.
"""

from __future__ import annotations

import numpy as np

from forcefit._typing import FloatArray
from forcefit.validation import non_negative_int, non_negative_number, positive_int


def _check_pair(a: np.ndarray, b: np.ndarray, names: tuple[str, str]) -> tuple[np.ndarray, np.ndarray]:
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if a.shape != b.shape:
        raise ValueError(f"{names[0]} and {names[1]} must have the same shape, got {a.shape} and {b.shape}")
    if a.ndim < 1 or a.shape[-1] != 2:
        raise ValueError(f"{names[0]} must end in an axis of length 2 (x, y), got shape {a.shape}")
    return a, b


def rollout_rmse(predicted: FloatArray, observed: FloatArray) -> FloatArray:
    """Position RMSE of a rollout per individual (thesis eq. 4.8, with the mean over time).

    ``RMSE_i = sqrt( mean_t |P̂_i(t) - P_i(t)|^2 )``. The printed eq. 4.8 sums over time without
    dividing by the number of frames, which would make the error grow with the length of an
    instance and contradicts the values the thesis reports in body lengths; this is the mean.

    Parameters
    ----------
    predicted, observed : ndarray of shape (n_frames, n_agents, 2)
        Frames where either is NaN are left out.

    Returns
    -------
    ndarray of shape (n_agents,)
        NaN for an agent with no frame where both are finite.

    Examples
    --------
    Two agents over three frames; the second drifts 0, 3 and 4 units off along x:

    >>> import numpy as np
    >>> observed = np.zeros((3, 2, 2))
    >>> predicted = observed.copy()
    >>> predicted[:, 1, 0] = [0.0, 3.0, 4.0]
    >>> rollout_rmse(predicted, observed).round(3)  # sqrt((0 + 9 + 16) / 3)
    array([0.   , 2.887])
    """
    predicted, observed = _check_pair(predicted, observed, ("predicted", "observed"))
    if predicted.ndim != 3:
        raise ValueError(f"predicted must have shape (n_frames, n_agents, 2), got {predicted.shape}")
    sq = np.sum((predicted - observed) ** 2, axis=-1)
    ok = np.isfinite(sq)
    count = ok.sum(axis=0)
    total = np.where(ok, sq, 0.0).sum(axis=0)
    out = np.full(count.shape, np.nan)
    np.divide(total, count, out=out, where=count > 0)
    return np.sqrt(out)


def directional_error(
    model_velocity: FloatArray, data_velocity: FloatArray, mask: np.ndarray | None = None
) -> FloatArray:
    """Directional error at every frame (thesis eq. 4.9): ``1 - cos`` of the angle between velocities.

    Parameters
    ----------
    model_velocity, data_velocity : ndarray of shape (..., 2)
    mask : ndarray of bool, shape (...), optional
        Frames that count (moving frames); the others are NaN.

    Returns
    -------
    ndarray of shape (...)
        In [0, 2]; NaN where either velocity is zero or missing, or the mask is false.

    Examples
    --------
    The same direction, a right angle, the opposite direction, and a zero velocity:

    >>> import numpy as np
    >>> model = np.array([[2.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, 0.0]])
    >>> data = np.array([[1.0, 0.0], [1.0, 0.0], [1.0, 0.0], [1.0, 0.0]])
    >>> directional_error(model, data)
    array([ 0.,  1.,  2., nan])
    """
    m, d = _check_pair(model_velocity, data_velocity, ("model_velocity", "data_velocity"))
    nm = np.linalg.norm(m, axis=-1)
    nd = np.linalg.norm(d, axis=-1)
    dot = np.einsum("...k,...k->...", m, d)
    denom = nm * nd
    out = np.full(dot.shape, np.nan)
    with np.errstate(invalid="ignore"):
        ok = np.isfinite(denom) & (denom > 0)
    if mask is not None:
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != out.shape:
            raise ValueError(f"mask must have shape {out.shape}, got {mask.shape}")
        ok &= mask
    np.divide(dot, denom, out=out, where=ok)
    out[ok] = 1.0 - np.clip(out[ok], -1.0, 1.0)
    return out


def mean_directional_error(
    model_velocity: FloatArray, data_velocity: FloatArray, mask: np.ndarray | None = None
) -> float:
    """Mean of :func:`directional_error` over the frames that count."""
    err = directional_error(model_velocity, data_velocity, mask)
    ok = np.isfinite(err)
    if not ok.any():
        raise ValueError("no frame with both velocities non-zero (and in the mask)")
    return float(err[ok].mean())


def velocity_r2(predicted: FloatArray, observed: FloatArray, mask: np.ndarray | None = None) -> float:
    """Coefficient of determination of velocities, both axes together.

    ``1 - sum |v̂ - v|^2 / sum |v - mean(v)|^2`` over the frames that count.
    """
    p, o = _check_pair(predicted, observed, ("predicted", "observed"))
    ok = np.isfinite(p).all(axis=-1) & np.isfinite(o).all(axis=-1)
    if mask is not None:
        ok &= np.asarray(mask, dtype=bool)
    if not ok.any():
        raise ValueError("no frame where both velocities are finite (and in the mask)")
    p, o = p[ok], o[ok]
    ss_res = float(np.sum((p - o) ** 2))
    ss_tot = float(np.sum((o - o.mean(axis=0)) ** 2))
    if ss_tot == 0.0:
        return 1.0 if ss_res == 0.0 else 0.0
    return 1.0 - ss_res / ss_tot


def information_criteria(rss: float, n_obs: int, n_params: int) -> dict[str, float]:
    """Gaussian AIC and BIC from a residual sum of squares.

    ``AIC = n log(RSS / n) + 2 k`` and ``BIC = n log(RSS / n) + k log n`` (constants dropped:
    only differences between models fitted to the same rows mean anything).
    """
    positive_int(n_obs, "n_obs")
    non_negative_int(n_params, "n_params")
    non_negative_number(rss, "rss")
    log_lik_term = n_obs * np.log(max(rss, np.finfo(float).tiny) / n_obs)
    return {
        "aic": float(log_lik_term + 2 * n_params),
        "bic": float(log_lik_term + n_params * np.log(n_obs)),
    }


__all__ = [
    "directional_error",
    "information_criteria",
    "mean_directional_error",
    "rollout_rmse",
    "velocity_r2",
]
