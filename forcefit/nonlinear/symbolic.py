"""The force terms' formulas on casadi expressions: the two symbolic geometries, and the radii.

A term's :meth:`~forcefit.terms.ForceTerm.forces` is written once on
:class:`forcefit.geometry.Geometry`. This module evaluates it with casadi:

:class:`RowGeometry`
    The design rows of a velocity fit (one focal follower at one frame per row, as
    :meth:`forcefit.library.ForceLibrary.design` has them), with the data as constants and the
    zone radii as symbols: :func:`forcefit.nonlinear.fit_radii`. Quantities per row are
    ``(1, M)`` matrices, pair quantities ``(n_neighbours, M)``, padded with neighbours that are
    far away.
:class:`StateGeometry`
    One frame of N followers as symbols (positions, previous velocities, the herder, the
    nearest-moving-neighbour selection): the rollouts of trajectory matching. Quantities per
    agent are ``(N, 1)`` columns; pair quantities are :class:`PairField` values, each unordered
    pair computed once.

The gates are the smooth ones of :func:`forcefit.geometry.zone_gate` (``width > 0``), written
with the same operations; a hard gate, or an infinite radius, has no derivative to follow and is
refused with a message that names the term. Lengths are floored at 1e-12 (``sqrt(max(n2,
1e-24))``) and directions of vectors shorter than that are zero, so derivatives stay finite when
two agents meet.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from forcefit._typing import FloatArray
from forcefit.geometry import Geometry, Neighbours, NoSymbolicForm, PairVector, Scene, Vector
from forcefit.neighbours import unit_vectors

#: distance standing in for "no neighbour here" (every gate of a bounded radius is 0 there)
FAR = 1.0e6
#: squared-norm threshold of the unit vectors (forcefit.neighbours.unit_vectors uses |v| > 1e-12)
EPS2 = 1.0e-24


class SmoothGateError(ValueError):
    """A symbolic evaluation met a gate it cannot differentiate (hard edge, infinite radius)."""


def smootherstep(s: Any) -> Any:
    """casadi form of :func:`forcefit.geometry.smootherstep` (same operations, same order)."""
    s = ca.fmin(ca.fmax(s, 0.0), 1.0)
    return s * s * s * (s * (6.0 * s - 15.0) + 10.0)


def smooth_gate(distance: Any, radius: Any, width: float) -> Any:
    """casadi form of :func:`forcefit.geometry.zone_gate` for ``width > 0``."""
    return smootherstep((radius + 0.5 * width - distance) / width)


def safe_inverse_norm(n2: Any) -> Any:
    """``1 / sqrt(n2)`` where ``n2 > 1e-24`` and 0 elsewhere (unit vectors of zero are zero)."""
    return ca.if_else(n2 > EPS2, 1.0 / ca.sqrt(ca.fmax(n2, EPS2)), 0.0)


def _is_symbol(value: Any) -> bool:
    return isinstance(value, ca.SX | ca.MX)


# ---------------------------------------------------------------------------------------------
# pair quantities of N symbolic agents


class PairField:
    """A value per ordered pair (i, j), i != j, of N agents, for :class:`StateGeometry`.

    Stored per unordered pair (i < j) with a parity (+1: the value of (j, i) is that of (i, j);
    -1: its negative), so that a distance, a gate or a unit offset is computed once per pair and
    enters both agents' sums, or per ordered pair (``parity=None``) when no parity holds.
    """

    __slots__ = ("n", "values", "parity")

    def __init__(self, n: int, values: dict[tuple[int, int], Any], parity: int | None) -> None:
        self.n = n
        self.values = values
        self.parity = parity

    __array_ufunc__ = None

    def pairs(self) -> list[tuple[int, int]]:
        return list(self.values)

    def ordered(self) -> dict[tuple[int, int], Any]:
        """The value of every ordered pair."""
        if self.parity is None:
            return self.values
        out: dict[tuple[int, int], Any] = {}
        for (i, j), v in self.values.items():
            out[i, j] = v
            out[j, i] = v if self.parity == 1 else -v
        return out

    def map(self, function: Any) -> PairField:
        """``function`` of every value (a function f with f(-v) unrelated to f(v))."""
        if self.parity == -1:
            return PairField(self.n, {k: function(v) for k, v in self.ordered().items()}, None)
        return PairField(self.n, {k: function(v) for k, v in self.values.items()}, self.parity)

    def _combine(self, other: Any, op: Any, parity_of: Any, reflected: bool = False) -> PairField:
        if isinstance(other, PairField):
            if self.parity is not None and other.parity is not None:
                parity = parity_of(self.parity, other.parity)
                if parity is not None:
                    pairs = self.values
                    if reflected:
                        return PairField(self.n, {k: op(other.values[k], v) for k, v in pairs.items()}, parity)
                    return PairField(self.n, {k: op(v, other.values[k]) for k, v in pairs.items()}, parity)
            a, b = self.ordered(), other.ordered()
            if reflected:
                return PairField(self.n, {k: op(b[k], a[k]) for k in a}, None)
            return PairField(self.n, {k: op(a[k], b[k]) for k in a}, None)
        if isinstance(other, Vector):
            return NotImplemented
        _check_constant(other)
        parity = parity_of(self.parity, 0) if self.parity is not None else None
        values = self.values if parity is not None else self.ordered()
        if reflected:
            return PairField(self.n, {k: op(other, v) for k, v in values.items()}, parity)
        return PairField(self.n, {k: op(v, other) for k, v in values.items()}, parity)

    # parity rules: 0 stands for a constant (the same for (i, j) and (j, i))
    @staticmethod
    def _product(a: int, b: int) -> int:
        return a if b == 0 else a * b

    @staticmethod
    def _sum(a: int, b: int) -> int | None:
        if b == 0:
            return a if a == 1 else None
        return a if a == b else None

    def __mul__(self, other: Any) -> Any:
        return self._combine(other, lambda a, b: a * b, self._product)

    def __rmul__(self, other: Any) -> Any:
        return self._combine(other, lambda a, b: a * b, self._product, reflected=True)

    def __truediv__(self, other: Any) -> Any:
        return self._combine(other, lambda a, b: a / b, self._product)

    def __rtruediv__(self, other: Any) -> Any:
        return self._combine(other, lambda a, b: a / b, self._product, reflected=True)

    def __add__(self, other: Any) -> Any:
        return self._combine(other, lambda a, b: a + b, self._sum)

    def __radd__(self, other: Any) -> Any:
        return self._combine(other, lambda a, b: a + b, self._sum, reflected=True)

    def __sub__(self, other: Any) -> Any:
        return self._combine(other, lambda a, b: a - b, self._sum)

    def __rsub__(self, other: Any) -> Any:
        return self._combine(other, lambda a, b: a - b, self._sum, reflected=True)

    def __neg__(self) -> PairField:
        return PairField(self.n, {k: -v for k, v in self.values.items()}, self.parity)


def _check_constant(value: Any) -> None:
    """A number or a 1 x 1 expression: the same for every pair (a per-agent column is not)."""
    if isinstance(value, int | float | np.integer | np.floating) and not isinstance(value, bool):
        return
    if isinstance(value, ca.SX | ca.MX | ca.DM) and value.shape == (1, 1):
        return
    raise TypeError(
        "a pair quantity combines with pair quantities and numbers only, got "
        f"{type(value).__name__} of shape {getattr(value, 'shape', '?')} (sum pair values over the "
        "neighbours with nb.sum before combining them with per-agent quantities)"
    )


def _column(values: list[Any]) -> Any:
    return ca.vertcat(*[v if isinstance(v, ca.SX) else ca.SX(v) for v in values])


def _elementwise(function: Any, *args: Any) -> Any:
    """``function`` applied to scalars, matrices or :class:`PairField` values alike."""
    fields = [a for a in args if isinstance(a, PairField)]
    if not fields:
        return function(*args)
    n = fields[0].n
    for a in args:
        if not isinstance(a, PairField):
            _check_constant(a)
    ordered = [a.ordered() if isinstance(a, PairField) else None for a in args]
    keys = next(o for o in ordered if o is not None)
    return PairField(
        n,
        {k: function(*[o[k] if o is not None else a for o, a in zip(ordered, args, strict=True)]) for k in keys},
        None,
    )


# ---------------------------------------------------------------------------------------------
# the common part of the two symbolic geometries


class CasadiGeometry(Geometry):
    """What both symbolic geometries share: lengths, directions, gates and scalar functions."""

    symbolic = True

    def __init__(self, what: str, term: str = "term") -> None:
        super().__init__(term)
        #: the caller named in errors ("fit_radii", "match_trajectories")
        self.what = what
        self._gates: dict[tuple[int, Any, float], tuple[Any, Any, Any]] = {}

    def gate_widths(self) -> dict[int, float]:
        """The narrowest width of the gates evaluated so far at each symbolic radius (by id)."""
        widths: dict[int, float] = {}
        for (_, radius_key, width), (_, _, radius) in self._gates.items():
            if _is_symbol(radius):
                widths[radius_key] = min(widths.get(radius_key, math.inf), width)
        return widths

    def _squared(self, v: PairVector) -> Any:
        if "n2" not in v.cache:
            v.cache["n2"] = v.x * v.x + v.y * v.y
        return v.cache["n2"]

    def norm(self, v: Vector) -> Any:
        v = _as_pair_vector(v)
        if "norm" not in v.cache:
            v.cache["norm"] = _elementwise(lambda n2: ca.sqrt(ca.fmax(n2, EPS2)), self._squared(v))
        return v.cache["norm"]

    def unit(self, v: Vector, scale: Any = None) -> PairVector:
        v = _as_pair_vector(v)
        if "unit" in v.cache:
            ux, uy = v.cache["unit"]
            return PairVector(ux, uy) if scale is None else PairVector(scale * ux, scale * uy)
        if "inverse" not in v.cache:
            v.cache["inverse"] = _elementwise(safe_inverse_norm, self._squared(v))
        inverse = v.cache["inverse"]
        if scale is None:
            return PairVector(v.x * inverse, v.y * inverse)
        return PairVector((scale * v.x) * inverse, (scale * v.y) * inverse)

    def gate(self, distance: Any, radius: Any, width: float) -> Any:
        width = float(width)
        if not (width > 0 and math.isfinite(width)):
            raise SmoothGateError(
                f"{self.what} needs smooth zone edges, but the term {self.term!r} has width="
                f"{width!r}; build the library with a positive width, e.g. "
                "forcefit.library.harem(width=1.0)"
            )
        if not _is_symbol(radius):
            radius = float(radius)
            if not math.isfinite(radius):
                raise SmoothGateError(
                    f"{self.what} needs finite zone radii, the term {self.term!r} has a radius of "
                    f"{radius!r}"
                )
        key = (id(distance), radius if isinstance(radius, float) else id(radius), width)
        if key not in self._gates:
            # the distance and radius objects are kept alive with the gate, so that their ids
            # are not reused while the memo holds them
            if isinstance(distance, PairField):
                value = distance.map(lambda d: smooth_gate(d, radius, width))
            else:
                value = smooth_gate(distance, radius, width)
            self._gates[key] = (value, distance, radius)
        return self._gates[key][0]

    def vector(self, x: Any, y: Any) -> PairVector:
        return PairVector(x, y)

    def maximum(self, a: Any, b: Any) -> Any:
        return _elementwise(ca.fmax, a, b)

    def minimum(self, a: Any, b: Any) -> Any:
        return _elementwise(ca.fmin, a, b)

    def sqrt(self, a: Any) -> Any:
        return _elementwise(ca.sqrt, a)

    def exp(self, a: Any) -> Any:
        return _elementwise(ca.exp, a)

    def where(self, condition: Any, a: Any, b: Any) -> Any:
        return _elementwise(ca.if_else, condition, a, b)


def _as_pair_vector(v: Any) -> PairVector:
    if isinstance(v, PairVector):
        return v
    raise NoSymbolicForm(f"expected a vector of the symbolic geometry, got {type(v).__name__}")


class _KnownNeighbours(Neighbours):
    """Symbolic neighbours whose offsets, distances and unit offsets are built up front."""

    def __init__(self, offset: PairVector, distance: Any, unit: PairVector) -> None:
        self._offset = offset
        self._distance = distance
        self._unit = unit

    @property
    def offset(self) -> PairVector:
        return self._offset

    @property
    def distance(self) -> Any:
        return self._distance

    @property
    def unit(self) -> PairVector:
        return self._unit


# ---------------------------------------------------------------------------------------------
# one frame of N symbolic agents (trajectory matching)


class _StateNeighbours(_KnownNeighbours):
    def __init__(self, geometry: StateGeometry) -> None:
        N = geometry.n_agents
        X = geometry.X
        x = [X[i, 0] for i in range(N)]
        y = [X[i, 1] for i in range(N)]
        pairs = [(i, j) for i in range(N) for j in range(i + 1, N)]
        ox, oy, d, ux, uy = {}, {}, {}, {}, {}
        for i, j in pairs:
            dx = x[i] - x[j]
            dy = y[i] - y[j]
            n2 = dx * dx + dy * dy
            inverse = safe_inverse_norm(n2)
            # fmax keeps the derivative of sqrt finite for coincident agents
            ox[i, j], oy[i, j] = dx, dy
            d[i, j] = ca.sqrt(ca.fmax(n2, EPS2))
            ux[i, j], uy[i, j] = dx * inverse, dy * inverse
        super().__init__(
            PairVector(PairField(N, ox, -1), PairField(N, oy, -1)),
            PairField(N, d, 1),
            PairVector(PairField(N, ux, -1), PairField(N, uy, -1)),
        )
        self.n = N
        self._pairs = pairs
        self._geometry = geometry

    @property
    def previous_velocity(self) -> PairVector:
        Vp = self._geometry.Vp
        keys = [(i, j) for i in range(self.n) for j in range(self.n) if j != i]
        return PairVector(
            PairField(self.n, {(i, j): Vp[j, 0] for i, j in keys}, None),
            PairField(self.n, {(i, j): Vp[j, 1] for i, j in keys}, None),
        )

    def sum(self, values: Any) -> Any:
        if isinstance(values, PairVector):
            return PairVector(self.sum(values.x), self.sum(values.y))
        if not isinstance(values, PairField):
            values = PairField(self.n, {k: values for k in self._pairs}, 1)
        total: list[Any] = [0] * self.n
        if values.parity is None:
            for (i, _j), v in sorted(values.values.items()):
                total[i] = total[i] + v
        else:
            for (i, j), v in values.values.items():
                total[i] = total[i] + v
                total[j] = total[j] + v if values.parity == 1 else total[j] - v
        return _column(total)


class StateGeometry(CasadiGeometry):
    """One frame of N followers as casadi symbols, for the rollouts of trajectory matching.

    Parameters
    ----------
    X, Vp : casadi SX of shape (N, 2)
        Positions and previous velocities.
    Hd : casadi SX of shape (1, 2)
        The herder's position.
    Sel : casadi SX of shape (N, N)
        One-hot rows selecting each follower's nearest moving neighbour (a zero row: none).
    what : str
        The caller, named in errors.
    """

    def __init__(self, X: Any, Vp: Any, Hd: Any, Sel: Any, what: str) -> None:
        super().__init__(what)
        self.X = X
        self.Vp = Vp
        self.Hd = Hd
        self.Sel = Sel
        self.n_agents = int(X.shape[0])
        self._neighbours: _StateNeighbours | None = None

    @property
    def positions(self) -> PairVector:
        return PairVector(self.X[:, 0], self.X[:, 1])

    @property
    def previous_velocity(self) -> PairVector:
        return PairVector(self.Vp[:, 0], self.Vp[:, 1])

    def herder_offset(self) -> PairVector:
        return PairVector(self.X[:, 0] - self.Hd[0], self.X[:, 1] - self.Hd[1])

    def centre(self) -> PairVector:
        N = self.n_agents
        return PairVector(ca.sum1(self.X[:, 0]) / N, ca.sum1(self.X[:, 1]) / N)

    def neighbours(self, reach: float) -> _StateNeighbours:
        if self._neighbours is None:
            self._neighbours = _StateNeighbours(self)
        return self._neighbours

    def furthest_follower(self) -> tuple[Any, PairVector]:
        # a max over the agents by a chain of if_else (ties to the lower index, as numpy's argmax)
        centre = self.centre()
        X = self.X
        best_d = best_x = best_y = None
        for i in range(self.n_agents):
            dx, dy = X[i, 0] - centre.x, X[i, 1] - centre.y
            d = ca.sqrt(ca.fmax(dx * dx + dy * dy, EPS2))
            if best_d is None:
                best_d, best_x, best_y = d, X[i, 0], X[i, 1]
                continue
            take = d > best_d
            best_d = ca.if_else(take, d, best_d)
            best_x = ca.if_else(take, X[i, 0], best_x)
            best_y = ca.if_else(take, X[i, 1], best_y)
        return best_d, PairVector(best_x, best_y)

    def group_heading(self) -> PairVector:
        return self.unit(PairVector(ca.sum1(self.Vp[:, 0]), ca.sum1(self.Vp[:, 1])))

    def rearmost_follower(self, goal: Sequence[float] | None = None) -> PairVector:
        if goal is None:
            forward = self.group_heading()
        else:
            centre = self.centre()
            forward = self.unit(PairVector(float(goal[0]) - centre.x, float(goal[1]) - centre.y))
        X = self.X
        best_a = best_x = best_y = None
        for i in range(self.n_agents):
            a = X[i, 0] * forward.x + X[i, 1] * forward.y
            if best_a is None:
                best_a, best_x, best_y = a, X[i, 0], X[i, 1]
                continue
            take = a < best_a
            best_a = ca.if_else(take, a, best_a)
            best_x = ca.if_else(take, X[i, 0], best_x)
            best_y = ca.if_else(take, X[i, 1], best_y)
        return PairVector(best_x, best_y)

    def nearest_moving(self, reach: float) -> tuple[Any, PairVector]:
        N = self.n_agents
        Sel = self.Sel
        d = self.neighbours(reach).distance.values
        distance = [[0 if i == j else d[min(i, j), max(i, j)] for j in range(N)] for i in range(N)]
        ds = _column([sum(Sel[i, j] * distance[i][j] for j in range(N) if j != i) for i in range(N)])
        has = ca.sum2(Sel)
        heading = self.unit(PairVector(ca.mtimes(Sel, self.Vp[:, 0]), ca.mtimes(Sel, self.Vp[:, 1])))
        # no selected neighbour: far away (the heading is zero there too)
        return ds + (1.0 - has) * FAR, heading


# ---------------------------------------------------------------------------------------------
# design rows with symbolic radii (velocity matching)


@dataclass(frozen=True)
class RowData:
    """The frames and rows of one instance that a :class:`RowGeometry` reads."""

    positions: FloatArray  # (n, N, 2)
    previous_velocity: FloatArray  # (n, N, 2)
    herder: FloatArray | None  # (n, 2)
    moving_before: np.ndarray  # (n, N)
    t: np.ndarray  # (m,) frame index of each row
    a: np.ndarray  # (m,) focal agent of each row
    #: a herder's rows: the followers (n, N, 2) and their previous velocities (None: the focal
    #: agents are the followers)
    followers: FloatArray | None = None
    followers_previous_velocity: FloatArray | None = None

    @property
    def group(self) -> FloatArray:
        """The followers' positions, (n, N, 2)."""
        return self.positions if self.followers is None else self.followers

    @property
    def group_velocity(self) -> FloatArray:
        """The followers' previous velocities, (n, N, 2)."""
        if self.followers is None:
            return self.previous_velocity
        if self.followers_previous_velocity is None:
            raise ValueError("a herder's rows need the followers' previous velocities")
        return self.followers_previous_velocity


class RowConstants:
    """The numeric geometry of the design rows of several instances, computed once when asked.

    Rows are concatenated over instances; pair quantities are padded to the largest instance
    with neighbours that are :data:`FAR` away.
    """

    def __init__(self, parts: Sequence[RowData]) -> None:
        self.parts = list(parts)
        self.n_rows = sum(len(p.t) for p in self.parts)
        self._cache: dict[str, Any] = {}

    def _per_row(self, name: str, function: Any) -> Any:
        if name not in self._cache:
            self._cache[name] = function()
        return self._cache[name]

    def _others(self, k: int) -> tuple[np.ndarray, FloatArray, np.ndarray, FloatArray]:
        """Of instance ``k``'s rows: the other followers (m, N - 1), the offsets to them (zero
        where absent), whether they are present, and the distances."""
        p = self.parts[k]
        n_agents = p.positions.shape[1]
        others = np.array(
            [[j for j in range(n_agents) if j != i] for i in range(n_agents)], dtype=np.intp
        ).reshape(n_agents, n_agents - 1)
        nb = others[p.a]  # (m, N - 1)
        offset = p.positions[p.t, p.a][:, None, :] - p.positions[p.t[:, None], nb]
        present = np.isfinite(offset).all(axis=-1)
        offset = np.where(present[..., None], offset, 0.0)
        d = np.sqrt(np.einsum("mjk,mjk->mj", offset, offset))
        return nb, offset, present, d

    def focal(self, attribute: str) -> FloatArray:
        """(M, 2) values of ``positions`` or ``previous_velocity`` at the rows."""
        return self._per_row(
            attribute, lambda: np.concatenate([getattr(p, attribute)[p.t, p.a] for p in self.parts])
        )

    def herder(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Offsets from the herder (M, 2), their lengths (M,) and unit vectors (M, 2)."""

        def compute() -> tuple[FloatArray, FloatArray, FloatArray]:
            offsets = []
            for p in self.parts:
                if p.herder is None:
                    raise ValueError("an instance without a herder cannot feed a herder term")
                offsets.append(p.positions[p.t, p.a] - p.herder[p.t])
            offset = np.concatenate(offsets)
            distance = np.sqrt(np.einsum("mk,mk->m", offset, offset))
            return offset, distance, unit_vectors(offset, distance)

        return self._per_row("herder", compute)

    def centre(self) -> FloatArray:
        """The followers' centre of mass at each row's frame, (M, 2)."""

        def compute() -> FloatArray:
            out = []
            for p in self.parts:
                positions = p.group[p.t]
                present = np.isfinite(positions).all(axis=-1)
                total = np.where(present[..., None], positions, 0.0).sum(axis=1)
                out.append(total / np.maximum(present.sum(axis=1), 1)[:, None])
            return np.concatenate(out)

        return self._per_row("centre", compute)

    def _scenes(self) -> list[Any]:
        """The rows' frames as numpy scenes of their followers (for the follower quantities)."""
        def compute() -> list[Any]:
            return [
                Scene(
                    p.positions[p.t],
                    herder=None,
                    followers=p.group[p.t],
                    followers_previous_velocity=p.group_velocity[p.t],
                )
                for p in self.parts
            ]

        return self._per_row("scenes", compute)

    def furthest_follower(self) -> tuple[FloatArray, FloatArray]:
        """Per row: the furthest follower's distance from the centre (M,) and position (M, 2)."""

        def compute() -> tuple[FloatArray, FloatArray]:
            found = [scene.furthest_follower() for scene in self._scenes()]
            return np.concatenate([f[0] for f in found]), np.concatenate([f[1] for f in found])

        return self._per_row("furthest", compute)

    def group_heading(self) -> FloatArray:
        """Per row: the unit of the followers' mean previous velocity, (M, 2)."""
        return self._per_row(
            "group_heading", lambda: np.concatenate([s.group_heading() for s in self._scenes()])
        )

    def rearmost_follower(self, goal: Sequence[float] | None) -> FloatArray:
        """Per row: the follower furthest back along the forward direction, (M, 2)."""
        key = f"rearmost-{None if goal is None else tuple(float(v) for v in goal)}"
        return self._per_row(
            key, lambda: np.concatenate([s.rearmost_follower(goal) for s in self._scenes()])
        )

    def pairs(self) -> dict[str, FloatArray]:
        """Per row and other follower (padded): offset, distance, unit offset, previous velocity."""

        def compute() -> dict[str, FloatArray]:
            blocks = []
            for k, p in enumerate(self.parts):
                nb, offset, present, d = self._others(k)
                u = unit_vectors(offset, d)
                velocity = np.where(present[..., None], p.previous_velocity[p.t[:, None], nb], 0.0)
                blocks.append(
                    {
                        "d": np.where(present, d, FAR),
                        "ox": offset[..., 0], "oy": offset[..., 1],
                        "ux": u[..., 0], "uy": u[..., 1],
                        "vx": velocity[..., 0], "vy": velocity[..., 1],
                    }
                )
            nn = max(b["d"].shape[1] for b in blocks)
            out = {}
            for key in blocks[0]:
                fill = FAR if key == "d" else 0.0
                padded = [
                    np.concatenate([b[key], np.full((b[key].shape[0], nn - b[key].shape[1]), fill)], axis=1)
                    if b[key].shape[1] < nn else b[key]
                    for b in blocks
                ]
                out[key] = np.concatenate(padded).T  # (nn, M)
            return out

        return self._per_row("pairs", compute)

    def nearest_moving(self) -> tuple[FloatArray, FloatArray]:
        """Distance to the nearest moving neighbour (FAR: none) and its previous heading, per row."""

        def compute() -> tuple[FloatArray, FloatArray]:
            distances, headings = [], []
            for k, p in enumerate(self.parts):
                m = len(p.t)
                nb, _, present, d = self._others(k)
                # nearest moving neighbour (moving over the previous step), ties to the lower index
                eligible = present & p.moving_before[p.t[:, None], nb]
                dd = np.where(eligible, d, np.inf)
                if m:
                    k_near = np.argmin(dd, axis=1)
                    d_near = dd[np.arange(m), k_near]
                    j_near = nb[np.arange(m), k_near]
                else:
                    d_near = np.zeros(0)
                    j_near = np.zeros(0, dtype=np.intp)
                has = np.isfinite(d_near)
                heading = unit_vectors(p.previous_velocity[p.t, j_near])
                distances.append(np.where(has, d_near, FAR))
                headings.append(np.where(has[:, None], heading, 0.0))
            return np.concatenate(distances), np.concatenate(headings)

        return self._per_row("nearest", compute)


def _row(values: FloatArray) -> ca.DM:
    """(M,) -> DM (1, M)."""
    return ca.DM(np.asarray(values, dtype=float)[None])


class _RowNeighbours(Neighbours):
    """The rows' neighbours: constant (n_neighbours, M) matrices, converted when a formula asks."""

    def __init__(self, constants: RowConstants) -> None:
        self._arrays = constants.pairs()

    def _pair(self, x: str, y: str) -> PairVector:
        return PairVector(ca.DM(self._arrays[x]), ca.DM(self._arrays[y]))

    @functools.cached_property
    def offset(self) -> PairVector:
        return self._pair("ox", "oy")

    @functools.cached_property
    def distance(self) -> Any:
        return ca.DM(self._arrays["d"])

    @functools.cached_property
    def unit(self) -> PairVector:
        return self._pair("ux", "uy")

    @functools.cached_property
    def previous_velocity(self) -> PairVector:
        return self._pair("vx", "vy")

    def sum(self, values: Any) -> Any:
        if isinstance(values, PairVector):
            return PairVector(ca.sum1(values.x), ca.sum1(values.y))
        return ca.sum1(values)


class RowGeometry(CasadiGeometry):
    """The design rows of a velocity fit, the data as constants and the radii as symbols.

    Quantities per row are ``(1, M)`` matrices (M rows); pair quantities ``(n_neighbours, M)``.
    One geometry serves one evaluation of a library (its gates are shared between the terms,
    such as the repulsion radius that is also the attraction zone's inner edge).
    """

    def __init__(self, constants: RowConstants, what: str) -> None:
        super().__init__(what)
        self.constants = constants
        self._neighbours: _RowNeighbours | None = None

    @property
    def positions(self) -> PairVector:
        values = self.constants.focal("positions")
        return PairVector(_row(values[:, 0]), _row(values[:, 1]))

    @property
    def previous_velocity(self) -> PairVector:
        values = self.constants.focal("previous_velocity")
        return PairVector(_row(values[:, 0]), _row(values[:, 1]))

    def herder_offset(self) -> PairVector:
        offset, distance, unit = self.constants.herder()
        cache = {"norm": _row(distance), "unit": (_row(unit[:, 0]), _row(unit[:, 1]))}
        return PairVector(_row(offset[:, 0]), _row(offset[:, 1]), cache)

    def centre(self) -> PairVector:
        centre = self.constants.centre()
        return PairVector(_row(centre[:, 0]), _row(centre[:, 1]))

    def neighbours(self, reach: float) -> _RowNeighbours:
        if self._neighbours is None:
            self._neighbours = _RowNeighbours(self.constants)
        return self._neighbours

    def furthest_follower(self) -> tuple[Any, PairVector]:
        distance, position = self.constants.furthest_follower()
        return _row(distance), PairVector(_row(position[:, 0]), _row(position[:, 1]))

    def group_heading(self) -> PairVector:
        heading = self.constants.group_heading()
        return PairVector(_row(heading[:, 0]), _row(heading[:, 1]))

    def rearmost_follower(self, goal: Sequence[float] | None = None) -> PairVector:
        rear = self.constants.rearmost_follower(goal)
        return PairVector(_row(rear[:, 0]), _row(rear[:, 1]))

    def nearest_moving(self, reach: float) -> tuple[Any, PairVector]:
        distance, heading = self.constants.nearest_moving()
        return _row(distance), PairVector(_row(heading[:, 0]), _row(heading[:, 1]))


# ---------------------------------------------------------------------------------------------
# which radii of a library are fitted


#: default bounds of the named radii (body lengths); other radii default to a quarter to four
#: times their value. Named radii come first in a fit, in this order.
DEFAULT_BOUNDS: dict[str, tuple[float, float]] = {
    "repulsion": (0.5, 15.0),
    "attraction": (0.5, 15.0),
    "attraction_inner": (0.5, 15.0),
    "herder": (1.0, 20.0),
    "synchronisation": (1.0, 20.0),
}


@dataclass(frozen=True)
class Radius:
    """One fitted radius, the term parameters it sets, and what a fit needs to know of it."""

    name: str
    targets: tuple[tuple[str, str], ...]  # (term name, parameter name)
    value: float
    #: the narrowest gate width it is used with
    width: float

    @property
    def default_bounds(self) -> tuple[float, float]:
        return DEFAULT_BOUNDS.get(self.name, (0.25 * self.value, 4.0 * self.value))


@dataclass(frozen=True)
class LibraryRadii:
    """The radii of a library as a fit sees them (:func:`library_radii_spec`)."""

    radii: tuple[Radius, ...]
    #: (inner, outer) pairs of radius names that must stay ordered
    order: tuple[tuple[str, str], ...]
    #: per term (by position): {parameter: radius name} of its fitted radii
    of_term: tuple[dict[str, str], ...]
    #: per term (by position): why it has no symbolic form (None: it has one)
    no_form: tuple[str | None, ...]
    #: terms with radius parameters but no symbolic form: (term name, {param: value})
    held: tuple[tuple[str, dict[str, float]], ...]

    @property
    def names(self) -> list[str]:
        return [r.name for r in self.radii]

    def __getitem__(self, name: str) -> Radius:
        for r in self.radii:
            if r.name == name:
                return r
        raise KeyError(name)


def probe(term: Any, what: str, radii: Mapping[str, Any] | None = None) -> dict[Any, float]:
    """Evaluate ``term``'s formula on a small symbolic state; return the widths of its gates.

    ``radii`` replaces parameters by symbols (their gates are recorded by symbol). Raises
    :class:`SmoothGateError` for a hard gate or an infinite radius, and
    :class:`~forcefit.geometry.NoSymbolicForm` (with the reason) where the formula does not
    evaluate on casadi expressions.
    """
    if not term.has_formula:
        raise NoSymbolicForm(
            f"{type(term).__name__} computes its feature with numpy only (it implements compute, "
            "not forces)"
        )
    if int(term.delay):
        raise NoSymbolicForm(
            f"the term reads the others' state {int(term.delay)} frame(s) away (delay), and the "
            "symbolic geometries hold one moment"
        )
    n = max(3, int(term.min_agents))
    g = StateGeometry(
        ca.SX.sym("x", n, 2), ca.SX.sym("vp", n, 2), ca.SX.sym("h", 1, 2), ca.SX.sym("sel", n, n), what
    )
    g.term = term.name
    try:
        value = term.forces(g, term.values(**(radii or {})))
    except SmoothGateError:
        raise
    except Exception as error:  # a formula that is numpy only fails on casadi expressions
        raise NoSymbolicForm(f"{type(error).__name__}: {error}") from error
    if not isinstance(value, PairVector):
        raise NoSymbolicForm(f"its formula returned {type(value).__name__}, not a vector of the geometry")
    return g.gate_widths()


def library_radii_spec(library: Any, what: str = "fit_radii") -> LibraryRadii:
    """Which radii of ``library`` a fit frees, and how they are named, tied and ordered.

    Every radius parameter of a term with a symbolic form is fitted, unless it is 0 (no zone).
    Its name is the term's short name for it (:attr:`~forcefit.terms.ForceTerm.radius_names`,
    ``"repulsion"``) when no other term claims the same, else ``<term>__<parameter>``; a
    parameter the term ties to another radius (:attr:`~forcefit.terms.ForceTerm.radius_ties`)
    of equal value is that radius. Terms with radius parameters but no symbolic form are held.
    """
    terms = list(library)
    aliases: dict[str, int] = {}
    for term in terms:
        for param in term.radius_params:
            alias = term.radius_names.get(param)
            if alias is not None:
                aliases[alias] = aliases.get(alias, 0) + 1
    found: dict[str, dict[str, Any]] = {}
    of_term: list[dict[str, str]] = []
    no_form: list[str | None] = []
    held: list[tuple[str, dict[str, float]]] = []
    pending_ties: list[tuple[int, str, str, float, float]] = []
    for k, term in enumerate(terms):
        mine: dict[str, str] = {}
        params = [p for p in term.radius_params if float(getattr(term, p)) != 0.0]
        symbols = {p: ca.SX.sym(p) for p in params}
        try:
            widths = probe(term, what, symbols)
            reason = None
        except NoSymbolicForm as error:
            reason = str(error)
            widths = {}
        except SmoothGateError as error:
            if params:
                raise
            reason = str(error)  # no radius to fit: a constant column here, not rollable
            widths = {}
        no_form.append(reason)
        of_term.append(mine)
        if reason is not None:
            if params:
                held.append((term.name, {p: float(getattr(term, p)) for p in params}))
            continue
        for param in params:
            value = float(getattr(term, param))
            if not math.isfinite(value):
                raise ValueError(
                    f"{what} needs finite zone radii, the term {term.name!r} has {param}={value!r}"
                )
            width = widths.get(id(symbols[param]), math.inf)
            tie = term.radius_ties.get(param)
            if tie is not None:
                pending_ties.append((k, param, tie, value, width))
                continue
            alias = term.radius_names.get(param)
            name = alias if alias is not None and aliases[alias] == 1 else f"{term.name}__{param}"
            found[name] = {"targets": [(term.name, param)], "value": value, "width": width}
            mine[param] = name
    for k, param, tie, value, width in pending_ties:
        term = terms[k]
        if tie in found and found[tie]["value"] == value:
            found[tie]["targets"].append((term.name, param))
            found[tie]["width"] = min(found[tie]["width"], width)
            of_term[k][param] = tie
            continue
        alias = term.radius_names.get(param)
        unique = alias is not None and aliases[alias] == 1 and alias not in found
        name = alias if unique else f"{term.name}__{param}"
        found[name] = {"targets": [(term.name, param)], "value": value, "width": width}
        of_term[k][param] = name
    named = [n for n in DEFAULT_BOUNDS if n in found]
    others = [n for n in found if n not in DEFAULT_BOUNDS]
    radii = tuple(
        Radius(n, tuple(found[n]["targets"]), float(found[n]["value"]), float(found[n]["width"]))
        for n in named + others
    )
    order = []
    for k, term in enumerate(terms):
        for inner, outer in term.radius_order:
            a, b = of_term[k].get(inner), of_term[k].get(outer)
            if a and b and (a, b) not in order:
                order.append((a, b))
    return LibraryRadii(radii, tuple(order), tuple(of_term), tuple(no_form), tuple(held))


__all__ = [
    "DEFAULT_BOUNDS",
    "EPS2",
    "FAR",
    "CasadiGeometry",
    "LibraryRadii",
    "PairField",
    "Radius",
    "RowConstants",
    "RowData",
    "RowGeometry",
    "SmoothGateError",
    "StateGeometry",
    "library_radii_spec",
    "probe",
    "safe_inverse_norm",
    "smooth_gate",
    "smootherstep",
]
