"""Zone radii fitted together with the coefficients: velocity matching with casadi and IPOPT.

The linear fits of :mod:`forcefit.model` take the zone radii as given (the thesis identified 4,
7, 9 and 10 BL by hand). :func:`fit_radii` frees them: it minimises the residual sum of squares
of the design rows of :meth:`forcefit.library.ForceLibrary.design` (moving frames of moving
individuals) over the non-negative coefficients *and* the radii, from several starting points,
with bounds that keep the radii positive and constraints that keep the zones ordered
(``repulsion + margin <= attraction``).

Which radii are fitted
    Every radius parameter of a term that states its formula on :mod:`forcefit.geometry`, the
    built-ins and any ``@force_term`` (:func:`forcefit.nonlinear.symbolic.library_radii_spec`).
    The built-ins' radii are named as the arguments of :func:`forcefit.library.harem`
    (``repulsion``, ``attraction``, ``herder``, ``synchronisation``; ``attraction_inner`` for an
    inner edge that is not the repulsion radius), others ``<term>__<parameter>``. A term whose
    feature only numpy can compute keeps its radii, with a warning, and enters as a constant
    column, like the terms without radii.
The design as a function of the radii
    The casadi design is the terms' own formulas evaluated on the rows' geometry
    (:class:`~forcefit.nonlinear.symbolic.RowGeometry`), the data constant and the radii
    symbolic; :func:`radii_design` exposes it to check it against
    :meth:`~forcefit.library.ForceLibrary.design`. Given the radii the objective is quadratic in
    the coefficients, so the graph computes each fit group's Gram matrix ``X_g^T X_g`` and
    ``X_g^T y_g`` as functions of the radii, and IPOPT uses the exact Hessian. The zone means'
    normaliser ``max(1, sum g)`` is kept as the terms define it (a smooth surrogate would fit a
    different model from the one that is simulated), although it is not differentiable where
    the summed weight crosses 1.
Nearest moving neighbour
    Synchronisation's "nearest" is a discrete choice; in the velocity fit the positions are
    data, so the nearest moving neighbour's identity and distance are constants and only the
    gate of that distance depends on the radius.
Starts
    The objective has local optima. Each start is first moved by ``scan`` sweeps of
    one-dimensional grid scans of the profile objective (the coefficients re-fitted by NNLS at
    every grid point) before IPOPT refines radii and coefficients together; each start's
    coefficients begin at the NNLS solution for its radii. After the starts, profile sweeps
    through the best optimum restart IPOPT from any profile point that is lower, until none is
    (a weak term otherwise leaves IPOPT on a plateau).
Intervals
    Every fitted radius gets a profile interval (an F threshold on the RSS with the residuals'
    correlation time counted) and a flag when its profile does not rise on both sides (the
    data do not identify it); the rule is in :func:`fit_radii`'s notes.
"""

from __future__ import annotations

import copy
import math
import time
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import casadi as ca
import numpy as np
import pandas as pd
import scipy.sparse as sp

from forcefit._typing import FloatArray
from forcefit.data import Trajectories, TrajectorySet
from forcefit.library import (
    DesignMatrix,
    ForceLibrary,
    as_trajectory_set,
    harem,
)
from forcefit.model import ALL, ForceModel
from forcefit.nonlinear.intervals import (
    _intervals,
    _profiles,
    residual_correlation_time,
)
from forcefit.nonlinear.symbolic import (
    LibraryRadii,
    RowConstants,
    RowData,
    RowGeometry,
    library_radii_spec,
)
from forcefit.regressors import NonNegativeLeastSquares, SolverError, solve_many
from forcefit.validation import (
    integer,
    is_integer,
    non_negative_number,
    number,
    positive_int,
    positive_number,
    random_generator,
)

Grouping = Literal["specific", "shared", "pooled"]

#: IPOPT return statuses accepted as a converged solve
CONVERGED = ("Solve_Succeeded", "Solved_To_Acceptable_Level")


def library_radii(library: ForceLibrary) -> dict[str, float]:
    """The fittable zone radii of a library, by name (see :func:`fit_radii`).

    Parameters
    ----------
    library : ForceLibrary

    Returns
    -------
    dict
        ``{"repulsion": 4.0, "attraction": 7.0, "herder": 9.0, "synchronisation": 10.0}`` for
        :func:`forcefit.library.harem`.
    """
    return {r.name: r.value for r in library_radii_spec(library).radii}


def with_radii(library: ForceLibrary, radii: Mapping[str, float]) -> ForceLibrary:
    """A copy of ``library`` with some zone radii replaced (names as in :func:`library_radii`).

    Parameters
    ----------
    library : ForceLibrary
    radii : mapping of str to float

    Returns
    -------
    ForceLibrary
        A new library; ``library`` is not modified.
    """
    specs = {r.name: r for r in library_radii_spec(library).radii}
    unknown = sorted(set(radii) - set(specs))
    if unknown:
        raise ValueError(f"unknown radii {unknown}; the library's radii are {sorted(specs)}")
    out = copy.deepcopy(library)
    by_term: dict[str, dict[str, float]] = {}
    for name, value in radii.items():
        for term, param in specs[name].targets:
            by_term.setdefault(term, {})[param] = float(value)
    # all of a term's radii at once, so that inner < outer is checked on the final values only
    for name, values in by_term.items():
        out[name].set_params(**values)
    return out


# ---------------------------------------------------------------------------------------------
# velocity matching with the radii free


class _VelocityProblem:
    """Constant geometry of the design rows, and the design as casadi functions of the radii.

    Built once per data set and library: the rows of :meth:`ForceLibrary.design` (a moving
    follower at a frame), the constant columns (terms without fitted radii, computed by the
    library itself), and the rows' geometry for the terms' formulas
    (:class:`~forcefit.nonlinear.symbolic.RowConstants`).
    """

    def __init__(
        self,
        data: TrajectorySet,
        library: ForceLibrary,
        grouping: str,
        min_speed: float | None,
        min_displacement: float,
        what: str = "fit_radii",
    ) -> None:
        if grouping not in ("specific", "shared", "pooled"):
            raise ValueError(
                f"grouping must be 'specific', 'shared' or 'pooled', got {grouping!r}"
            )
        self.what = what
        self.library = library
        self.spec: LibraryRadii = library_radii_spec(library, what)
        self.radii = self.spec.radii
        if not self.radii:
            raise ValueError(
                f"the library has no zone radii to fit; its terms are {list(library.names)}"
            )
        for name, values in self.spec.held:
            shown = ", ".join(f"{k}={v}" for k, v in values.items())
            reason = self.spec.no_form[library.names.index(name)]
            warnings.warn(
                f"{what}: the term {name!r} has no symbolic form ({reason}); its radii are held "
                f"at {shown}",
                UserWarning,
                stacklevel=3,
            )
        self.names = [r.name for r in self.radii]
        library.check_data(data)
        self.n_terms = len(library)
        #: the columns with fitted radii, and which radius each of their parameters is
        self.symbolic = {k: mine for k, mine in enumerate(self.spec.of_term) if mine}
        parts = [
            self._instance(library.frames(t, min_speed=min_speed, min_displacement=min_displacement))
            for t in data
        ]
        parts = [p for p in parts if p["n"] > 0]
        if not parts:
            raise ValueError(
                "no moving frames: no follower moves in these data (every individual stays "
                f"within min_displacement={min_displacement} of its start, or no frame reaches "
                "min_speed)"
            )
        self.constants = RowConstants([p["rows"] for p in parts])
        cat = {k: np.concatenate([p[k] for p in parts]) for k in parts[0] if k not in ("n", "rows")}
        self.constant = cat["constant"]  # (M, 2, K), NaN in the columns with fitted radii
        self.velocity = cat["velocity"]  # (M, 2)
        self.instance = cat["instance"]
        self.frame = cat["frame"]
        self.agent = cat["agent"]
        self.n_focal = int(self.velocity.shape[0])
        if grouping == "specific":
            keys_raw = list(zip(self.instance.tolist(), self.agent.tolist(), strict=True))
        elif grouping == "shared":
            keys_raw = [(ALL, a) for a in self.agent.tolist()]
        else:
            keys_raw = [(ALL, ALL)] * self.n_focal
        codes: dict[tuple[str, str], int] = {}
        self.group = np.fromiter(
            (codes.setdefault(k, len(codes)) for k in keys_raw), dtype=np.intp, count=self.n_focal
        )
        self.keys = list(codes)
        self.grouping = grouping
        self._functions: dict[str, Any] = {}

    # -- constants ----------------------------------------------------------------------------
    def _instance(self, frames: Any) -> dict[str, Any]:
        library = self.library
        features = library.compute(library.scene(frames))  # (n, N, 2, K)
        velocity = frames.velocity
        ok = (
            frames.fit_mask
            & np.isfinite(features).all(axis=(2, 3))
            & np.isfinite(velocity).all(axis=2)
        )
        t_idx, a_idx = np.nonzero(ok)  # the row order of ForceLibrary.design
        m = t_idx.shape[0]
        constant = np.full((m, 2, self.n_terms), np.nan)
        for k in range(self.n_terms):
            if k not in self.symbolic:
                constant[:, :, k] = features[t_idx, a_idx, :, k]
        ids = np.asarray(frames.ids, dtype=object)
        rows = RowData(
            positions=frames.positions,
            previous_velocity=frames.previous_velocity,
            herder=frames.herder,
            moving_before=frames.moving_before,
            t=t_idx,
            a=a_idx,
            followers=frames.followers,
            followers_previous_velocity=frames.followers_previous_velocity,
        )
        return {
            "n": m,
            "rows": rows,
            "constant": constant,
            "velocity": velocity[t_idx, a_idx],
            "instance": np.full(m, frames.instance, dtype=object),
            "frame": frames.frames[t_idx],
            "agent": ids[a_idx],
        }

    # -- the design as a function of the radii ------------------------------------------------
    def features(self, radii: Sequence[Any]) -> tuple[list[Any], list[Any]]:
        """x and y components of every column, each a (1, M) casadi expression of the radii."""
        value = dict(zip(self.names, radii, strict=True))
        geometry = RowGeometry(self.constants, self.what)
        fx: list[Any] = []
        fy: list[Any] = []
        for k, term in enumerate(self.library):
            if k in self.symbolic:
                geometry.term = term.name
                p = term.values(**{param: value[name] for param, name in self.symbolic[k].items()})
                feature = term.forces(geometry, p)
                fx.append(feature.x)
                fy.append(feature.y)
            else:
                fx.append(ca.DM(self.constant[None, :, 0, k]))
                fy.append(ca.DM(self.constant[None, :, 1, k]))
        return fx, fy

    def design_function(self) -> ca.Function:
        """casadi Function radii (n_radii,) -> design X of shape (2 M, K), rows (x, y) per focal."""
        if "design" not in self._functions:
            r = ca.MX.sym("r", len(self.names))
            fx, fy = self.features([r[i] for i in range(len(self.names))])
            Fx = ca.vertcat(*fx)  # (K, M)
            Fy = ca.vertcat(*fy)
            self._functions["design"] = ca.Function("design", [r], [Fx, Fy])
        return self._functions["design"]

    def design(self, radii: Sequence[float]) -> FloatArray:
        """Numeric design matrix (2 M, K) at the given radii, rows x, y per focal row."""
        Fx, Fy = self.design_function()(np.asarray(radii, dtype=float))
        X = np.empty((2 * self.n_focal, self.n_terms))
        X[0::2] = np.asarray(Fx).T
        X[1::2] = np.asarray(Fy).T
        return X

    @property
    def target(self) -> FloatArray:
        return self.velocity.reshape(-1)

    def columns_of(self, name: str) -> list[int]:
        """The design columns that depend on the radius ``name``."""
        spec = {r.name: r for r in self.radii}[name]
        terms = {t for t, _ in spec.targets}
        return [k for k, term in enumerate(self.library) if term.name in terms]

    def column_function(self, name: str) -> ca.Function:
        """casadi Function radii -> the columns that depend on ``name`` (x and y, (n, M))."""
        key = f"columns_{name}"
        if key not in self._functions:
            r = ca.MX.sym("r", len(self.names))
            fx, fy = self.features([r[i] for i in range(len(self.names))])
            cols = self.columns_of(name)
            self._functions[key] = ca.Function(
                f"columns_{self.names.index(name)}",  # casadi names allow no "__"
                [r],
                [ca.vertcat(*[fx[k] for k in cols]), ca.vertcat(*[fy[k] for k in cols])],
            )
        return self._functions[key]

    def scan(
        self,
        radii: Sequence[float],
        bounds: Mapping[str, tuple[float, float]],
        margin: float,
        step: float,
    ) -> tuple[FloatArray, float]:
        """One sweep of one-dimensional grid scans of the profile RSS, radius by radius.

        Each radius in turn is set to the best value on a grid of spacing ``step`` over its
        bounds (the coefficients re-fitted by NNLS at every grid point, the other radii at their
        current values, the ordering kept).
        """
        r = np.asarray(radii, dtype=float).copy()
        X = self.design(r)
        best = self.nnls_design(X)[2]
        for k, name in enumerate(self.names):
            grid = self.grid(name, bounds, step, r[k])
            rss = self.profile_rss(r, k, grid, margin, X)
            if np.isfinite(rss).any() and np.nanmin(rss) < best:
                i = int(np.nanargmin(rss))
                best, r[k] = float(rss[i]), grid[i]
            self._replace_columns(X, r, name)
        return r, best

    def grid(
        self, name: str, bounds: Mapping[str, tuple[float, float]], step: float, current: float
    ) -> FloatArray:
        """The scan's grid of one radius: spacing ``step`` over its bounds, and ``current``."""
        low, high = bounds[name]
        grid = np.arange(low, high + 0.5 * step, step)
        return np.unique(np.clip(np.append(grid, current), low, high))

    def _replace_columns(self, X: FloatArray, radii: FloatArray, name: str) -> None:
        """Set the columns of ``X`` that depend on ``name`` to their values at ``radii``."""
        cols = self.columns_of(name)
        Fx, Fy = self.column_function(name)(radii)
        X[0::2, cols] = np.asarray(Fx).T
        X[1::2, cols] = np.asarray(Fy).T

    def profile_rss(
        self,
        radii: Sequence[float],
        k: int,
        values: FloatArray,
        margin: float,
        X: FloatArray | None = None,
    ) -> FloatArray:
        """RSS (coefficients by NNLS) with radius ``k`` at each of ``values``, the others at
        ``radii``; NaN where the ordering (``inner + margin <= outer``) breaks.

        ``X`` is the design at ``radii`` when the caller has it (its other columns are reused).
        """
        r = np.asarray(radii, dtype=float)
        X = self.design(r) if X is None else X
        name = self.names[k]
        pairs = [(self.names.index(i), self.names.index(o)) for i, o in self.ordered()]
        out = np.full(len(values), np.nan)
        Xt = X.copy()
        for j, value in enumerate(values):
            trial = r.copy()
            trial[k] = value
            if any(trial[i] + margin > trial[o] for i, o in pairs):
                continue
            self._replace_columns(Xt, trial, name)
            out[j] = self.nnls_design(Xt)[2]
        return out

    def nnls(self, radii: Sequence[float]) -> tuple[FloatArray, FloatArray, float]:
        """Coefficients (G, K) by NNLS at fixed radii, their identified mask, and the RSS."""
        return self.nnls_design(self.design(radii))

    def nnls_design(self, X: FloatArray) -> tuple[FloatArray, FloatArray, float]:
        """Coefficients (G, K) by NNLS on a design (2 M, K), the identified mask, and the RSS."""
        y = self.target
        rows, members = self._group_rows()
        blocks = [(X[m], y[m]) for m in members]
        result = solve_many(
            NonNegativeLeastSquares(),
            blocks,
            feature_names=list(self.library.names),
            zero_columns="drop",
        )
        coef = np.asarray(result.coef, dtype=float)
        rss = float(np.sum((y - np.einsum("rk,rk->r", X, coef[rows])) ** 2))
        return coef, ~np.asarray(result.dropped, dtype=bool), rss

    def _group_rows(self) -> tuple[np.ndarray, list[np.ndarray]]:
        """The fit group of every design row, and the rows of every group (computed once)."""
        if "group_rows" not in self._functions:
            rows = np.repeat(self.group, 2)
            self._functions["group_rows"] = (
                rows, [np.flatnonzero(rows == g) for g in range(len(self.keys))]
            )
        return self._functions["group_rows"]

    # -- the NLP ------------------------------------------------------------------------------
    def solver(self, margin: float, max_iter: int, tol: float) -> tuple[ca.Function, Any]:
        key = f"solver-{margin}-{max_iter}-{tol}"
        if key in self._functions:
            return self._functions[key]
        n_r = len(self.names)
        K = self.n_terms
        G = len(self.keys)
        M = self.n_focal
        r = ca.MX.sym("r", n_r)
        fx, fy = self.features([r[i] for i in range(n_r)])
        vx = ca.DM(self.velocity[None, :, 0])
        vy = ca.DM(self.velocity[None, :, 1])
        pairs = [(k, m) for k in range(K) for m in range(k, K)]
        rows = [fx[k] * fx[m] + fy[k] * fy[m] for k, m in pairs]
        rows += [fx[k] * vx + fy[k] * vy for k in range(K)]
        E = ca.DM(sp.csc_matrix((np.ones(M), (np.arange(M), self.group)), shape=(M, G)))
        stats = ca.mtimes(ca.vertcat(*rows), E)  # (K(K+1)/2 + K, G): Gram and X^T y per group
        C = ca.MX.sym("c", K, G)
        quad = 0
        for q, (k, m) in enumerate(pairs):
            factor = 1.0 if k == m else 2.0
            quad = quad + factor * ca.dot(stats[q, :], C[k, :] * C[m, :])
        lin = ca.dot(stats[len(pairs) :, :], C)
        yy = float(np.sum(self.velocity**2))
        n_rows = 2 * M
        objective = (quad - 2.0 * lin + yy) / n_rows
        x = ca.vertcat(r, ca.vec(C))
        constraints = [
            r[self.names.index(outer)] - r[self.names.index(inner)] for inner, outer in self.ordered()
        ]
        nlp = {"x": x, "f": objective, "g": ca.vertcat(*constraints) if constraints else ca.MX(0, 1)}
        options = {
            "print_time": False,
            "ipopt.print_level": 0,
            "ipopt.sb": "yes",
            "ipopt.max_iter": int(max_iter),
            "ipopt.tol": float(tol),
        }
        solver = ca.nlpsol("radii", "ipopt", nlp, options)
        result = (solver, len(constraints))
        self._functions[key] = result
        return result

    def ordered(self) -> list[tuple[str, str]]:
        """(inner, outer) pairs of radii that must stay ordered."""
        return list(self.spec.order)

    def default_margin(self) -> float:
        """The narrowest gate width of the first ordered pair of radii (0 without one)."""
        if not self.spec.order:
            return 0.0
        inner, outer = self.spec.order[0]
        width = min(self.spec[inner].width, self.spec[outer].width)
        return width if math.isfinite(width) else 0.0

    def default_scan_step(self, bounds: Mapping[str, tuple[float, float]]) -> float:
        """Half the narrowest gate width (1/40 of the narrowest bounds without gates)."""
        width = min(r.width for r in self.radii)
        if math.isfinite(width):
            return 0.5 * width
        return min(high - low for low, high in bounds.values()) / 40.0


def _check_bounds(
    problem: _VelocityProblem, bounds: Mapping[str, Sequence[float]] | None, margin: float
) -> dict[str, tuple[float, float]]:
    out = {r.name: r.default_bounds for r in problem.radii}
    if bounds is not None:
        if not isinstance(bounds, Mapping):
            raise TypeError(f"bounds must be a mapping of radius name to (low, high), got {bounds!r}")
        unknown = sorted(set(bounds) - set(problem.names))
        if unknown:
            raise ValueError(f"bounds name unknown radii {unknown}; the radii are {problem.names}")
        for name, pair in bounds.items():
            try:
                low, high = (float(v) for v in pair)
            except (TypeError, ValueError):
                raise ValueError(
                    f"bounds[{name!r}] must be a pair (low, high) of numbers, got {pair!r}"
                ) from None
            if not (0.0 < low < high and math.isfinite(high)):
                raise ValueError(
                    f"bounds[{name!r}] must satisfy 0 < low < high < inf, got ({low}, {high})"
                )
            out[name] = (low, high)
    for inner, outer in problem.ordered():
        if out[inner][0] + margin > out[outer][1]:
            raise ValueError(
                f"the bounds leave no room for {inner} + margin <= {outer}: {inner} >= "
                f"{out[inner][0]}, {outer} <= {out[outer][1]}, margin {margin}"
            )
    return out


def _draw_starts(
    problem: _VelocityProblem,
    bounds: Mapping[str, tuple[float, float]],
    margin: float,
    n: int,
    rng: np.random.Generator,
) -> FloatArray:
    """n starting radii, uniform over the box of bounds cut by the ordering constraints."""
    low = np.array([bounds[name][0] for name in problem.names])
    high = np.array([bounds[name][1] for name in problem.names])
    pairs = [(problem.names.index(i), problem.names.index(o)) for i, o in problem.ordered()]
    starts = np.empty((0, len(problem.names)))
    while starts.shape[0] < n:
        draw = rng.uniform(low, high, size=(4 * n, len(problem.names)))
        keep = np.ones(draw.shape[0], dtype=bool)
        for i, o in pairs:
            keep &= draw[:, i] + margin <= draw[:, o]
        starts = np.concatenate([starts, draw[keep]])
    return starts[:n]


def _explicit_starts(
    problem: _VelocityProblem,
    starts: Sequence[Mapping[str, float]],
    bounds: Mapping[str, tuple[float, float]],
    margin: float,
) -> FloatArray:
    out = np.empty((len(starts), len(problem.names)))
    for i, start in enumerate(starts):
        if not isinstance(start, Mapping) or set(start) != set(problem.names):
            got = sorted(start) if isinstance(start, Mapping) else type(start).__name__
            raise ValueError(
                f"starts[{i}] must be a mapping with the radii {problem.names}, got {got}"
            )
        for k, name in enumerate(problem.names):
            value = float(start[name])
            low, high = bounds[name]
            if not low <= value <= high:
                raise ValueError(
                    f"starts[{i}][{name!r}] = {value} is outside its bounds [{low}, {high}]"
                )
            out[i, k] = value
        for inner, outer in problem.ordered():
            if start[inner] + margin > start[outer]:
                raise ValueError(
                    f"starts[{i}] must satisfy {inner} + margin <= {outer} (margin {margin}), "
                    f"got {inner}={start[inner]}, {outer}={start[outer]}"
                )
    return out


@dataclass(frozen=True)
class RadiiFit:
    """Zone radii and coefficients fitted together by :func:`fit_radii`.

    Attributes
    ----------
    radii : dict
        The fitted radii by name (``repulsion``, ``attraction``, ``herder``,
        ``synchronisation`` for the harem library), in body lengths.
    coefficients : DataFrame
        Tidy table with columns instance, individual, term, value, identified, as
        :attr:`forcefit.model.ForceModel.coefficients_` (``"*"`` for "all").
    objective : float
        Residual sum of squares of the design rows at the optimum ((units/s)^2), with the
        coefficients re-solved exactly by NNLS at the fitted radii.
    n_rows : int
        Design rows (two per moving follower and frame).
    starts : DataFrame
        One row per start: the starting radii (``<name>_start``), the radii after the grid
        scans (``<name>_scan``), the radii IPOPT ended at, the residual sum of squares there
        (``rss``, coefficients by NNLS at those radii; ``rss_ipopt`` with IPOPT's own), IPOPT's
        status and iterations, the seconds of the scans and of the IPOPT solve, and whether it
        is the best (the start that the profile restarts, ``refinements``, began from).
    library : ForceLibrary
        The library with the fitted radii (usable in :class:`~forcefit.model.ForceModel`).
    status : str
        IPOPT's return status of the returned optimum (the best start's, or the last accepted
        restart's; ``"profile point"`` when a profile point was kept).
    grouping : str
    setup_seconds : float
        Time to build the geometry and the casadi problem.
    bounds : dict
        The bounds of every radius.
    min_speed, min_displacement : float
        As given to :func:`fit_radii`.
    intervals : DataFrame
        One row per radius: ``radius``, the fitted ``value``, the profile interval ``low`` -
        ``high`` (the rule is in :func:`fit_radii`'s notes), ``identified`` (the profile
        crosses the threshold on both sides inside the feasible range), ``unbounded``
        (``"below"``, ``"above"``, ``"both"`` or ``""``: where the data do not bound it),
        the feasible range ``feasible_low`` - ``feasible_high`` (bounds cut by the ordering,
        the other radii at the optimum) and ``profile_rise`` (the highest profile RSS above
        the optimum; near 0 for a flat profile).
    refinements : DataFrame
        The restarts from profile points: ``round``, the radius ``profiled``, the radii before
        (``<name>_from``), at the profile point (``<name>_profile``) and after (``<name>``),
        the RSS at each (``rss_from``, ``rss_profile``, ``rss``), IPOPT's status, whether its
        optimum was kept (``accepted``; else the profile point) and its seconds. Empty when the
        best start's optimum was already the lowest point of its profiles.
    profiles : dict of str to DataFrame
        The profile of every radius through the returned optimum (columns the radius and
        ``rss``), on which the intervals are read.
    threshold : float
        The RSS bound of the intervals.
    correlation_time : float
        ``tau``, the integrated autocorrelation time of the residuals (frames).
    level : float
        The intervals' confidence level.
    profile_seconds : float
        Time of the profile sweeps, restarts and intervals.
    margin : float
        The smallest gap kept between ordered radii.
    """

    radii: dict[str, float]
    coefficients: pd.DataFrame
    objective: float
    n_rows: int
    starts: pd.DataFrame
    library: ForceLibrary
    status: str
    grouping: str
    setup_seconds: float
    bounds: dict[str, tuple[float, float]]
    min_speed: float | None = None
    min_displacement: float = 2.0
    intervals: pd.DataFrame | None = None
    refinements: pd.DataFrame | None = None
    profiles: dict[str, pd.DataFrame] = field(default_factory=dict, repr=False)
    threshold: float = math.nan
    correlation_time: float = math.nan
    level: float = 0.95
    profile_seconds: float = 0.0
    margin: float = 0.0
    _problem: Any = field(default=None, repr=False, compare=False)

    @property
    def identified(self) -> dict[str, bool]:
        """Whether the data bound each radius (its profile interval ends inside the feasible
        range on both sides; see :func:`fit_radii`)."""
        if self.intervals is None:
            return {}
        return dict(zip(self.intervals["radius"], self.intervals["identified"].astype(bool), strict=True))

    @property
    def model(self) -> ForceModel:
        """A fitted :class:`~forcefit.model.ForceModel` with these coefficients and radii."""
        return ForceModel.from_coefficients(
            self.coefficients,
            library=self.library,
            min_speed=self.min_speed,
            min_displacement=self.min_displacement,
        )

    def profile(self, name: str, values: Sequence[float] | FloatArray) -> pd.DataFrame:
        """Residual sum of squares along one radius, the others at the optimum.

        At each value the coefficients are re-fitted by NNLS (a profile of the objective over
        the coefficients), so the curve is the landscape that the radius search sees.

        Parameters
        ----------
        name : str
            One of the fitted radii.
        values : sequence of float
            Values of that radius.

        Returns
        -------
        DataFrame
            Columns ``name`` (the radius value) and ``rss``; values that break the ordering
            constraint of the fit (``inner + margin <= outer``) are left out.
        """
        problem: _VelocityProblem | None = self._problem
        if problem is None:
            raise ValueError("this RadiiFit keeps no problem to profile (it was not made by fit_radii)")
        return _profile(problem, self.radii, name, values, self.margin)


def _profile(
    problem: _VelocityProblem,
    radii: Mapping[str, float],
    name: str,
    values: Sequence[float] | FloatArray,
    margin: float | None = None,
) -> pd.DataFrame:
    """The profile along ``name``; values with ``inner >= outer`` (``inner + margin > outer``
    with a margin) are left out."""
    if name not in problem.names:
        raise ValueError(f"name must be one of the fitted radii {problem.names}, got {name!r}")
    missing = sorted(set(problem.names) - set(radii))
    if missing:
        raise ValueError(f"radii must give every radius of the library; missing {missing}")
    values = np.asarray(values, dtype=float)
    if values.ndim != 1 or values.size == 0 or not np.isfinite(values).all() or (values <= 0).any():
        raise ValueError(f"values must be a non-empty 1-d array of positive numbers, got {values!r}")
    records = []
    for v in values:
        trial = dict(radii, **{name: float(v)})
        if margin is None and any(trial[i] >= trial[o] for i, o in problem.ordered()):
            continue
        if margin is not None and any(trial[i] + margin > trial[o] for i, o in problem.ordered()):
            continue
        _, _, rss = problem.nnls([trial[n] for n in problem.names])
        records.append((float(v), rss))
    return pd.DataFrame(records, columns=[name, "rss"])


def radii_profile(
    data: TrajectorySet | Trajectories | Sequence[Trajectories],
    library: ForceLibrary,
    radii: Mapping[str, float],
    name: str,
    values: Sequence[float] | FloatArray,
    *,
    grouping: Grouping = "shared",
    min_speed: float | None = None,
    min_displacement: float = 2.0,
) -> pd.DataFrame:
    """Residual sum of squares of the velocity fit along one radius, the others fixed.

    At each value the coefficients are fitted by NNLS (the profile of the objective of
    :func:`fit_radii` over the coefficients); :meth:`RadiiFit.profile` is the same around a fit.

    Parameters
    ----------
    data : trajectories
    library : ForceLibrary
        With smooth zone edges.
    radii : mapping
        Every radius of the library (names as in :func:`library_radii`).
    name : str
        The radius that varies.
    values : sequence of float
    grouping : {"shared", "specific", "pooled"}

    Returns
    -------
    DataFrame
        Columns ``name`` and ``rss``; values that break the ordering of the zones are left out.
    """
    problem = _VelocityProblem(
        as_trajectory_set(data), library, grouping, min_speed, min_displacement
    )
    return _profile(problem, radii, name, values)


def fit_radii(
    data: TrajectorySet | Trajectories | Sequence[Trajectories],
    library: ForceLibrary | None = None,
    grouping: Grouping = "shared",
    *,
    starts: int | Sequence[Mapping[str, float]] = 8,
    seed: int | np.random.Generator | None = 0,
    bounds: Mapping[str, Sequence[float]] | None = None,
    margin: float | None = None,
    scan: int = 1,
    scan_step: float | None = None,
    min_speed: float | None = None,
    min_displacement: float = 2.0,
    max_iter: int = 200,
    tol: float = 1e-8,
    refine: int = 10,
    profile_step: float | None = None,
    level: float = 0.95,
    verbose: bool = False,
) -> RadiiFit:
    """Fit the zone radii together with the non-negative coefficients (velocity matching).

    Minimises the residual sum of squares of the design rows of
    :meth:`forcefit.library.ForceLibrary.design` (velocity target; moving frames of moving
    followers) over the coefficients ``c >= 0`` (one vector per fit group) and the zone radii,
    common to all groups, with IPOPT from several starting points; the best converged optimum
    is returned and every start's optimum is reported.

    Parameters
    ----------
    data : TrajectorySet, Trajectories or list of Trajectories
        Positions in body lengths (or the units of the bounds).
    library : ForceLibrary, default ``harem(width=1.0)``
        Every radius parameter of a term with a formula on :mod:`forcefit.geometry` (the
        built-ins, ``@force_term`` terms) is fitted; such terms need smooth gates
        (``width > 0``), whose widths stay fixed. Its radii are not used as a start (see
        ``starts``). Terms without radii (inertia, centre attraction) are computed by the
        library and enter as constant columns, and so do terms that only numpy can compute,
        their radii held (with a warning).
    grouping : {"shared", "specific", "pooled"}, default "shared"
        Coefficients per individual across instances, per individual per instance, or one
        vector for all.
    starts : int or sequence of mappings, default 8
        Number of random starting points (uniform within the bounds and the ordering), or
        explicit starting radii (each a mapping with every radius). Each start's coefficients
        begin at the NNLS solution for its radii.
    seed : int or Generator, default 0
        Seed of the random starts.
    bounds : mapping, optional
        ``{name: (low, high)}`` for some radii; the rest keep
        :data:`~forcefit.nonlinear.symbolic.DEFAULT_BOUNDS` (repulsion and attraction 0.5-15,
        herder and synchronisation 1-20 BL), and radii not named there a quarter to four times
        their value.
    margin : float, optional
        Smallest gap between radii that must stay ordered (the repulsion radius, which is the
        attraction zone's inner edge, and the attraction radius); the narrowest gate width of
        the first such pair by default.
    scan : int, default 1
        Sweeps of one-dimensional grid scans that move each start before IPOPT: every radius in
        turn goes to the best point of a grid over its bounds for the profile objective (the
        coefficients by NNLS at each point, the other radii fixed). 0 starts IPOPT at the drawn
        radii.
    scan_step : float, optional
        Spacing of the scan grid; half the narrowest gate width by default (a fortieth of the
        narrowest bounds when no radius is used in a gate).
    min_speed, min_displacement : float
        As in :meth:`forcefit.library.ForceLibrary.design`.
    max_iter : int, default 200
        IPOPT iteration limit per start.
    tol : float, default 1e-8
        IPOPT's convergence tolerance.
    refine : int, default 10
        Most restarts from profile points (see "Profile sweeps" below); 0 keeps the best
        start's optimum as it is (its profiles are still computed, for the intervals).
    profile_step : float, optional
        Spacing of the profile grids; ``scan_step`` by default.
    level : float, default 0.95
        Confidence level of the profile intervals.
    verbose : bool
        Print one line per start and per restart.

    Returns
    -------
    RadiiFit

    Raises
    ------
    SolverError
        When no start converges; the message lists IPOPT's statuses.

    Notes
    -----
    Profile sweeps
        IPOPT stops at a local optimum, and with a weak term it can stop on a plateau (a radius
        pinned at the ordering constraint while the profile of that radius is lower elsewhere).
        So after the starts the profile of every radius through the best optimum is computed
        (the radius on a grid of spacing ``profile_step`` over its bounds cut by the ordering,
        the others fixed, the coefficients by NNLS at every point). When a profile point is
        lower than the optimum (by more than ``tol * n_rows``, IPOPT's tolerance on the RSS,
        or a relative 1e-9), IPOPT restarts from it (and when IPOPT ends higher than the
        point, or does not converge, the point itself is kept); this repeats until no profile
        through the optimum finds a lower objective (at most ``refine`` restarts, with a warning
        when that is not enough). ``RadiiFit.refinements`` lists the restarts.
    Profile intervals
        Every radius gets the interval of the values its profile keeps within an F threshold
        of the optimum: ``RSS(r) <= RSS_min (1 + F_level(1, nu) / nu)`` with
        ``nu = n_rows / tau - p``, ``p`` the identified coefficients plus the radii and
        ``tau`` the integrated autocorrelation time of the residuals along each individual's
        frames (:func:`residual_correlation_time`; successive frames are not independent, and
        ``n_rows / tau`` rows count as independent). It is the F test of one parameter with
        the effective number of rows; the profile holds the other radii at the optimum
        (the coefficients are re-fitted). The interval is the hull of the grid values within
        the threshold, its ends interpolated where the profile crosses it. A radius is
        *identified* when the profile crosses the threshold on both sides within the feasible
        range; when it stays below on one side up to a bound or to the ordering constraint,
        the data do not bound the radius there and it is flagged (``identified`` False,
        ``unbounded`` says on which side); a flat profile is unbounded on both.
    """
    t0 = time.perf_counter()
    data = as_trajectory_set(data)
    library = harem(width=1.0) if library is None else library
    if not isinstance(library, ForceLibrary):
        raise TypeError(f"library must be a ForceLibrary, got {type(library).__name__}")
    positive_int(max_iter, "max_iter")
    positive_number(tol, "tol")
    problem = _VelocityProblem(data, library, grouping, min_speed, min_displacement)
    if margin is None:
        margin = problem.default_margin()
    margin = non_negative_number(margin, "margin")
    box = _check_bounds(problem, bounds, margin)
    integer(0, kind="a non-negative integer (sweeps)")(scan, "scan")
    if scan_step is None:
        scan_step = problem.default_scan_step(box)
    scan_step = positive_number(scan_step, "scan_step")
    integer(0, kind="a non-negative integer (restarts)")(refine, "refine")
    profile_step = scan_step if profile_step is None else positive_number(profile_step, "profile_step")
    level = float(number(0, 1, low_open=True, high_open=True)(level, "level"))
    if is_integer(starts):
        if starts < 1:
            raise ValueError(f"starts must be a positive integer or a list of radii, got {starts}")
        rng = random_generator(seed)
        start_radii = _draw_starts(problem, box, margin, int(starts), rng)
    elif isinstance(starts, Sequence) and not isinstance(starts, str) and len(starts) > 0:
        start_radii = _explicit_starts(problem, starts, box, margin)
    else:
        raise ValueError(f"starts must be a positive integer or a list of radii, got {starts!r}")
    solver, n_g = problem.solver(margin, int(max_iter), float(tol))
    setup = time.perf_counter() - t0
    n_r = len(problem.names)
    K = problem.n_terms
    G = len(problem.keys)
    lbx = np.concatenate([[box[n][0] for n in problem.names], np.zeros(K * G)])
    ubx = np.concatenate([[box[n][1] for n in problem.names], np.full(K * G, np.inf)])
    n_rows = 2 * problem.n_focal
    def solve(r0: FloatArray) -> tuple[FloatArray, dict[str, Any], float, float]:
        """IPOPT from the radii ``r0`` (coefficients from NNLS there): x, stats, RSS, seconds."""
        t1 = time.perf_counter()
        c0, _, _ = problem.nnls(r0)
        x0 = np.concatenate([r0, c0.T.reshape(-1, order="F")])
        result = solver(x0=x0, lbx=lbx, ubx=ubx, lbg=np.full(n_g, margin), ubg=np.full(n_g, np.inf))
        x = np.asarray(result["x"], dtype=float).ravel()
        stats = dict(solver.stats(), rss_ipopt=float(result["f"]) * n_rows)
        rss = problem.nnls(x[:n_r])[2] if np.isfinite(x).all() else math.inf
        return x, stats, rss, time.perf_counter() - t1

    records = []
    solutions = []
    for s, r0 in enumerate(start_radii):
        t1 = time.perf_counter()
        r_scan = r0
        for _ in range(scan):
            r_scan = problem.scan(r_scan, box, margin, scan_step)[0]
        scan_seconds = time.perf_counter() - t1
        x, stats, rss, seconds = solve(np.asarray(r_scan, dtype=float))
        status = str(stats["return_status"])
        record = {"start": s}
        record.update({f"{n}_start": float(v) for n, v in zip(problem.names, r0, strict=True)})
        if scan:
            record.update({f"{n}_scan": float(v) for n, v in zip(problem.names, r_scan, strict=True)})
        record.update({n: float(v) for n, v in zip(problem.names, x[:n_r], strict=True)})
        record.update(
            {
                "rss": rss,
                "rss_ipopt": stats["rss_ipopt"],
                "status": status,
                "iterations": int(stats["iter_count"]),
                "scan_seconds": scan_seconds,
                "seconds": seconds,
            }
        )
        records.append(record)
        solutions.append(x)
        if verbose:
            shown = ", ".join(f"{n}={v:.3f}" for n, v in zip(problem.names, x[:n_r], strict=True))
            print(f"  start {s}: {status} after {stats['iter_count']} iterations, {seconds:.1f} s "
                  f"(scans {scan_seconds:.1f} s): {shown}, rss={rss:.6g}")
    table = pd.DataFrame(records)
    ok = table["status"].isin(CONVERGED).to_numpy()
    if not ok.any():
        raise SolverError(
            "IPOPT did not converge from any start; statuses: "
            + ", ".join(f"start {s}: {st}" for s, st in zip(table["start"], table["status"], strict=True))
        )
    rss = np.where(ok, table["rss"].to_numpy(), np.inf)
    best = int(np.argmin(rss))
    table["best"] = np.arange(len(table)) == best
    r_best = solutions[best][:n_r].copy()
    rss_best = float(rss[best])
    status = str(table.loc[best, "status"])
    # profile sweeps through the optimum: restart from a profile point that is lower, until none is
    t1 = time.perf_counter()
    steps = []
    profiles = _profiles(problem, r_best, box, margin, profile_step)
    # a profile point counts as lower when it beats the optimum by more than IPOPT's tolerance
    # (``tol`` is on the objective RSS / n_rows)
    slack = float(tol) * n_rows
    for round_ in range(refine + 1):
        lowest = {name: float(np.nanmin(v[1])) for name, v in profiles.items()}
        name = min(lowest, key=lambda n: lowest[n])
        if not lowest[name] < rss_best - max(slack, 1e-9 * rss_best):
            break
        if round_ == refine:
            warnings.warn(
                f"fit_radii: the profile of {name!r} through the optimum still finds a lower "
                f"objective ({lowest[name]:.6g} < {rss_best:.6g}) after refine={refine} "
                "restarts; raise refine",
                UserWarning,
                stacklevel=2,
            )
            break
        k = problem.names.index(name)
        values, curve = profiles[name]
        r_profile = r_best.copy()
        r_profile[k] = values[int(np.nanargmin(curve))]
        x, stats, rss_new, seconds = solve(r_profile)
        new_status = str(stats["return_status"])
        accepted = new_status in CONVERGED and rss_new <= lowest[name]
        step = {"round": round_ + 1, "profiled": name}
        step.update({f"{n}_from": float(v) for n, v in zip(problem.names, r_best, strict=True)})
        step.update({f"{n}_profile": float(v) for n, v in zip(problem.names, r_profile, strict=True)})
        r_best = x[:n_r].copy() if accepted else r_profile
        rss_step = rss_new if accepted else lowest[name]
        step.update({n: float(v) for n, v in zip(problem.names, r_best, strict=True)})
        step.update({"rss_from": rss_best, "rss_profile": lowest[name], "rss": rss_step,
                     "status": new_status, "accepted": accepted, "seconds": seconds})
        steps.append(step)
        rss_best = rss_step
        status = new_status if accepted else "profile point"
        if verbose:
            print(f"  profile of {name}: {step['rss_from']:.6g} -> {rss_step:.6g} ({status})")
        profiles = _profiles(problem, r_best, box, margin, profile_step)
    refinements = pd.DataFrame(steps)
    radii = {n: float(v) for n, v in zip(problem.names, r_best, strict=True)}
    fitted_library = with_radii(library, radii)
    # the coefficients at the fitted radii are a convex problem: report its exact solution
    # (IPOPT's own agree to its tolerance)
    X = problem.design(r_best)
    coef, active, objective = problem.nnls_design(X)
    rows, _ = problem._group_rows()
    residuals = (problem.target - np.einsum("rk,rk->r", X, coef[rows])).reshape(-1, 2)
    series = pd.MultiIndex.from_arrays([problem.instance, problem.agent]).factorize()[0]
    tau = residual_correlation_time(residuals, series, problem.frame.astype(np.int64))
    intervals, threshold = _intervals(
        problem, r_best, profiles, box, margin, objective, int(active.sum()), tau, level
    )
    profile_seconds = time.perf_counter() - t1
    coefficients = pd.DataFrame(
        {
            "instance": np.repeat([k[0] for k in problem.keys], K),
            "individual": np.repeat([k[1] for k in problem.keys], K),
            "term": np.tile(np.asarray(library.names, dtype=object), G),
            "value": coef.reshape(-1),
            "identified": active.reshape(-1),
        }
    )
    return RadiiFit(
        radii=radii,
        coefficients=coefficients,
        objective=objective,
        n_rows=n_rows,
        starts=table,
        library=fitted_library,
        status=status,
        grouping=grouping,
        setup_seconds=setup,
        bounds=box,
        min_speed=min_speed,
        min_displacement=min_displacement,
        intervals=intervals,
        refinements=refinements,
        profiles={n: pd.DataFrame({n: v, "rss": c}).dropna() for n, (v, c) in profiles.items()},
        threshold=threshold,
        correlation_time=tau,
        level=level,
        profile_seconds=profile_seconds,
        margin=margin,
        _problem=problem,
    )


def radii_design(
    data: TrajectorySet | Trajectories | Sequence[Trajectories],
    library: ForceLibrary,
    radii: Mapping[str, float] | None = None,
    *,
    min_speed: float | None = None,
    min_displacement: float = 2.0,
) -> DesignMatrix:
    """The velocity design matrix as :func:`fit_radii` computes it, through its casadi gates.

    Equals ``with_radii(library, radii).design(data)`` (the tests check it to 1e-12); exposed
    to check the one definition of each force and to inspect the fitted problem.

    Parameters
    ----------
    data : trajectories
    library : ForceLibrary
        With smooth zone edges (``width > 0``).
    radii : mapping, optional
        Radii to evaluate at (names as in :func:`library_radii`); the library's own by default.

    Returns
    -------
    DesignMatrix
    """
    data = as_trajectory_set(data)
    problem = _VelocityProblem(data, library, "specific", min_speed, min_displacement)
    values = library_radii(library)
    if radii is not None:
        unknown = sorted(set(radii) - set(values))
        if unknown:
            raise ValueError(f"unknown radii {unknown}; the library's radii are {sorted(values)}")
        values.update({k: float(v) for k, v in radii.items()})
    X = problem.design([values[n] for n in problem.names])
    return DesignMatrix(
        X=X,
        y=problem.target.copy(),
        feature_names=tuple(library.names),
        target="velocity",
        reference=None,
        instance=np.repeat(problem.instance, 2),
        frame=np.repeat(problem.frame, 2),
        agent=np.repeat(problem.agent, 2),
        axis=np.tile(np.array(["x", "y"], dtype=object), problem.n_focal),
    )


__all__ = [
    "CONVERGED",
    "RadiiFit",
    "fit_radii",
    "library_radii",
    "radii_design",
    "radii_profile",
    "residual_correlation_time",
    "with_radii",
]
