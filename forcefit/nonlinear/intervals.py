"""Profiles and profile intervals of fitted radii (the rule of :func:`forcefit.nonlinear.fit_radii`).

Every radius's residual sum of squares is profiled through an optimum (the other radii held, the
coefficients refitted), and its interval is where the profile stays below
``RSS_min (1 + F_0.95(1, nu) / nu)``, ``nu`` the rows' effective number
(:func:`residual_correlation_time`) less the fitted parameters. ``problem`` below is the radii
fit's problem (its names, ordering, design, scan grid and profile RSS).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
import pandas as pd

from forcefit._typing import FloatArray


def _feasible_range(
    problem: Any,
    radii: FloatArray,
    k: int,
    bounds: Mapping[str, tuple[float, float]],
    margin: float,
) -> tuple[float, float]:
    """The values radius ``k`` can take with the others at ``radii``: its bounds cut by the
    ordering (``inner + margin <= outer``)."""
    name = problem.names[k]
    low, high = bounds[name]
    for inner, outer in problem.ordered():
        if outer == name:
            low = max(low, float(radii[problem.names.index(inner)]) + margin)
        if inner == name:
            high = min(high, float(radii[problem.names.index(outer)]) - margin)
    return low, high


def _profiles(
    problem: Any,
    radii: FloatArray,
    bounds: Mapping[str, tuple[float, float]],
    margin: float,
    step: float,
) -> dict[str, tuple[FloatArray, FloatArray]]:
    """Every radius's profile through ``radii``: the scan grid of spacing ``step``, the current
    value and the ends of the feasible range, with the RSS at each (coefficients by NNLS)."""
    X = problem.design(radii)
    out = {}
    for k, name in enumerate(problem.names):
        low, high = _feasible_range(problem, radii, k, bounds, margin)
        grid = problem.grid(name, bounds, step, float(radii[k]))
        values = np.unique(np.concatenate([grid[(grid >= low) & (grid <= high)], [low, high]]))
        out[name] = (values, problem.profile_rss(radii, k, values, margin, X))
    return out


def residual_correlation_time(
    residuals: FloatArray, series: np.ndarray, frame: np.ndarray, max_lag: int = 1000
) -> float:
    """Integrated autocorrelation time of 2-d residuals along each series' frames.

    ``tau = 1 + 2 sum_k rho_k``, the pooled lag-``k`` autocorrelation ``rho_k`` (mean of
    ``e(t) . e(t + k)`` over the pairs of rows of one series ``k`` frames apart, over the mean
    of ``|e|^2``) summed from lag 1 while it stays positive (Geyer's initial positive
    sequence), at most ``max_lag`` lags. Serially correlated rows carry ``n / tau`` rows'
    worth of information; ``tau`` is 1 for white residuals.

    Parameters
    ----------
    residuals : ndarray of shape (n, 2)
    series : ndarray of int, shape (n,)
        The series (individual in an instance) of every row.
    frame : ndarray of int, shape (n,)
        The frame of every row (unique within a series).

    Returns
    -------
    float
        At least 1.
    """
    e = np.asarray(residuals, dtype=float)
    power = float(np.mean(np.sum(e**2, axis=1)))
    if not power > 0:
        return 1.0
    span = int(np.max(frame)) + max_lag + 1
    code = np.asarray(series, dtype=np.int64) * span + np.asarray(frame, dtype=np.int64)
    order = np.argsort(code, kind="stable")
    sorted_code = code[order]
    tau = 1.0
    for lag in range(1, max_lag + 1):
        at = np.searchsorted(sorted_code, code + lag)
        at = np.minimum(at, len(code) - 1)
        hit = sorted_code[at] == code + lag
        if not hit.any():
            break
        partner = order[at[hit]]
        rho = float(np.mean(np.sum(e[hit] * e[partner], axis=1))) / power
        if rho <= 0:
            break
        tau += 2.0 * rho
    return tau


def _crossing(values: FloatArray, rss: FloatArray, threshold: float, i: int, j: int) -> float:
    """Where the profile crosses the threshold between ``values[i]`` (above) and ``values[j]``."""
    if not np.isfinite(rss[i]):
        return float(values[j])
    w = (threshold - rss[j]) / (rss[i] - rss[j])
    return float(values[j] + w * (values[i] - values[j]))


def _intervals(
    problem: Any,
    radii: FloatArray,
    profiles: Mapping[str, tuple[FloatArray, FloatArray]],
    bounds: Mapping[str, tuple[float, float]],
    margin: float,
    objective: float,
    n_coefficients: int,
    tau: float,
    level: float,
) -> tuple[pd.DataFrame, float]:
    """Profile intervals of every radius (the rule is :func:`fit_radii`'s), and the threshold."""
    from scipy.stats import f as f_distribution

    dof = 2 * problem.n_focal / tau - n_coefficients - len(problem.names)
    if dof > 0:
        quantile = float(f_distribution.ppf(level, 1, dof))
        threshold = objective * (1.0 + quantile / dof)
    else:
        threshold = math.inf
    records = []
    for k, name in enumerate(problem.names):
        values, rss = profiles[name]
        low, high = _feasible_range(problem, radii, k, bounds, margin)
        inside = np.isfinite(rss) & (rss <= threshold)
        first, last = int(np.argmax(inside)), len(inside) - 1 - int(np.argmax(inside[::-1]))

        open_low = bool(values[first] <= low)
        open_high = bool(values[last] >= high)
        records.append(
            {
                "radius": name,
                "value": float(radii[k]),
                "low": low if open_low else _crossing(values, rss, threshold, first - 1, first),
                "high": high if open_high else _crossing(values, rss, threshold, last + 1, last),
                "identified": not (open_low or open_high),
                "unbounded": ("both" if open_low and open_high else "below" if open_low
                              else "above" if open_high else ""),
                "feasible_low": low,
                "feasible_high": high,
                "profile_rise": float(np.nanmax(rss) - objective),
            }
        )
    return pd.DataFrame(records), threshold
