"""Kernel bases and terms: the basis functions on knots, the kernel columns (one ForceTerm per basis
function) and :class:`Kernel`, the user's description of one interaction kernel.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from types import SimpleNamespace
from typing import Any

import numpy as np

from forcefit._typing import FloatArray
from forcefit.geometry import Geometry, NoSymbolicForm, Vector
from forcefit.library import ForceLibrary
from forcefit.terms import ForceTerm
from forcefit.validation import non_negative_int, one_of

KINDS = ("herder", "neighbours", "alignment", "centre")
BASES = ("hat", "bspline", "step")
NORMALISATIONS = ("mean", "count", "unit", "sum")
BEARINGS = ("all", "front", "back")
#: the roughness penalties of a kernel's coefficients (:class:`KernelRegression`)
PENALTIES = ("second_difference", "total_variation")
_SIGNS = {"+": 1.0, "positive": 1.0, "-": -1.0, "negative": -1.0}
_MONOTONE = {"increasing": 1.0, "decreasing": -1.0}
#: the smoothing of |x| in the total variation of the cosine refinement
_TV_EPS = 1e-4


# ---------------------------------------------------------------------------------------------
# bases


def check_knots(knots: Any, name: str = "knots") -> tuple[float, ...]:
    """Knots as a tuple of floats: at least two, finite, non-negative, strictly increasing."""
    try:
        values = np.asarray(list(knots), dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a sequence of numbers, got {knots!r}") from None
    if values.ndim != 1 or values.size < 2:
        raise ValueError(f"{name} must hold at least two distances, got {knots!r}")
    if not np.isfinite(values).all() or (values < 0).any():
        raise ValueError(f"{name} must be finite non-negative distances, got {values.tolist()}")
    steps = np.diff(values)
    if (steps <= 0).any():
        k = int(np.flatnonzero(steps <= 0)[0])
        raise ValueError(
            f"{name} must be strictly increasing, got {values.tolist()} "
            f"({values[k]:g} is followed by {values[k + 1]:g})"
        )
    return tuple(float(v) for v in values)


def basis_size(knots: Sequence[float], basis: str) -> int:
    """Number of basis functions (design columns) of a basis on ``knots``."""
    one_of(BASES)(basis, "basis")
    return len(knots) + 1 if basis == "bspline" else len(knots) - 1


def _bspline_knots(knots: Sequence[float]) -> np.ndarray:
    k = np.asarray(knots, dtype=float)
    return np.concatenate([np.repeat(k[0], 3), k, np.repeat(k[-1], 3)])


def basis_matrix(distance: Any, knots: Sequence[float], basis: str = "hat") -> FloatArray:
    """Every basis function at ``distance``: an array of shape (n, n_basis); 0 outside the range.

    Parameters
    ----------
    distance : array-like of shape (n,)
    knots : sequence of float
        Strictly increasing (:func:`check_knots`).
    basis : {"hat", "bspline", "step"}
    """
    knots = check_knots(knots)
    d = np.asarray(distance, dtype=float).reshape(-1)
    k = np.asarray(knots)
    inside = (d >= k[0]) & (d < k[-1])
    n_basis = basis_size(knots, basis)
    out = np.zeros((d.size, n_basis))
    if basis == "step":
        bins = np.searchsorted(k, d, side="right") - 1
        rows = np.flatnonzero(inside)
        out[rows, bins[rows]] = 1.0
    elif basis == "hat":
        for b in range(n_basis):
            out[:, b] = _hat(d, k, b)
        out[~inside] = 0.0
    else:
        from scipy.interpolate import BSpline

        rows = np.flatnonzero(inside)
        if rows.size:
            full = BSpline.design_matrix(d[rows], _bspline_knots(knots), 3).toarray()
            out[rows] = full[:, :n_basis]
    return out


def _hat(d: np.ndarray, k: np.ndarray, b: int) -> np.ndarray:
    fall = (k[b + 1] - d) / (k[b + 1] - k[b])
    if b == 0:
        value = np.clip(fall, 0.0, 1.0)
    else:
        rise = (d - k[b - 1]) / (k[b] - k[b - 1])
        value = np.clip(np.minimum(rise, fall), 0.0, 1.0)
    with np.errstate(invalid="ignore"):
        return np.where((d >= k[0]) & (d < k[-1]), value, 0.0)


def constraint_grid(knots: Sequence[float], basis: str) -> FloatArray:
    """The distances at which sign and monotone constraints hold.

    The knots below the maximum range for hats (a piecewise-linear kernel keeps its sign and
    monotony between them), the bins' left edges for steps, and four points per knot interval
    for B-splines.
    """
    k = np.asarray(knots, dtype=float)
    if basis == "bspline":
        return np.concatenate(
            [np.linspace(a, b, 4, endpoint=False) for a, b in zip(k[:-1], k[1:], strict=True)]
        )
    return k[:-1].copy()


def difference_matrix(kernel: Kernel, penalty: str) -> FloatArray:
    """The rows of a kernel's roughness penalty: differences of its coefficients.

    Second differences for ``"second_difference"``, first differences for
    ``"total_variation"``; for hats and B-splines the coefficients are followed by the 0 the
    kernel takes at its maximum range, so the penalty sees the last step down to 0.
    """
    one_of(PENALTIES)(penalty, "penalty")
    n = kernel.n_basis + (0 if kernel.basis == "step" else 1)
    order = 2 if penalty == "second_difference" else 1
    return np.diff(np.eye(n), order, axis=0)[:, : kernel.n_basis]


# ---------------------------------------------------------------------------------------------
# the columns: one force term per basis function


class KernelColumn(ForceTerm):
    """One basis function of a kernel: an ordinary force term (one design column).

    Made by :class:`Kernel`; see the module docstring for the features of each kind.

    Parameters
    ----------
    kind : {"herder", "neighbours", "alignment", "centre"}
    knots : tuple of float
    index : int
        Which basis function.
    basis : {"hat", "bspline", "step"}
    bearing : {"all", "front", "back"}
        Neighbours (or the herder) anywhere, in front of the agent, or behind it.
    normalise : {"mean", "unit", "sum"}
        For neighbour kinds: the weighted mean, its unit vector, or the plain sum.
    kernel : str
        The name of the kernel the column belongs to.
    """

    default_name = "kernel_column"

    def __init__(
        self,
        kind: str = "neighbours",
        knots: tuple[float, ...] = (0.0, 1.0),
        index: int = 0,
        basis: str = "hat",
        bearing: str = "all",
        normalise: str = "mean",
        kernel: str = "kernel",
        *,
        name: str | None = None,
    ) -> None:
        self._set_parameters(locals())

    def _validate(self) -> None:
        one_of(KINDS)(self.kind, "kind")
        one_of(BASES)(self.basis, "basis")
        one_of(BEARINGS)(self.bearing, "bearing")
        one_of(NORMALISATIONS)(self.normalise, "normalise")
        knots = check_knots(self.knots)
        n = basis_size(knots, self.basis)
        index = non_negative_int(self.index, "index")
        if index >= n:
            raise ValueError(f"index must be below the {n} basis functions, got {self.index}")

    @property
    def requires_herder(self) -> bool:  # type: ignore[override]
        return self.kind in ("herder", "centre")

    @property
    def min_agents(self) -> int:  # type: ignore[override]
        return 1 if self.kind in ("herder", "centre") else 2

    @property
    def interaction_radius(self) -> float:
        return 0.0 if self.kind in ("herder", "centre") else float(self.knots[-1])

    def weight(self, g: Geometry, distance: Any) -> Any:
        """The basis function at ``distance`` (numpy, or casadi for hats and steps)."""
        k = [float(v) for v in self.knots]
        b = int(self.index)
        if self.basis == "step":
            weight = g.gate(distance, k[b + 1], 0.0)
            if k[b] > 0:
                weight = weight * (1.0 - g.gate(distance, k[b], 0.0))
            return weight
        if self.basis == "bspline":
            if g.symbolic:
                raise NoSymbolicForm(
                    f"the kernel column {self.name!r} (B-spline) has no symbolic form"
                )
            return basis_matrix(np.asarray(distance).reshape(-1), k, "bspline")[:, b].reshape(
                np.shape(distance)
            )
        if not g.symbolic:
            return _hat(np.asarray(distance, dtype=float), np.asarray(k), b)
        fall = (k[b + 1] - distance) / (k[b + 1] - k[b])
        value = fall if b == 0 else g.minimum((distance - k[b - 1]) / (k[b] - k[b - 1]), fall)
        value = g.minimum(g.maximum(value, 0.0), 1.0)
        return value if k[0] == 0 else g.where(distance >= k[0], value, 0.0)

    def _bearing_mask(self, g: Geometry, offset: np.ndarray, focal: np.ndarray) -> np.ndarray:
        # the other (neighbour or herder) is in front when (x_other - x_i) . v_i > 0
        ahead = -np.einsum("...k,...k->...", offset, focal) > 0
        return (ahead if self.bearing == "front" else ~ahead).astype(float)

    def forces(self, g: Geometry, p: SimpleNamespace) -> Vector:
        if self.bearing != "all" and g.symbolic:
            raise NoSymbolicForm(
                f"the kernel column {self.name!r} (split by bearing) has no symbolic form"
            )
        if self.kind in ("herder", "centre"):
            offset = g.herder_offset()
            weight = self.weight(g, g.norm(offset))
            if self.bearing != "all":
                velocity = g.scene.require("previous_velocity", self.name)
                weight = weight * self._bearing_mask(g, offset.array, velocity)  # type: ignore[attr-defined]
            if self.kind == "centre":
                return g.unit(g.centre() - g.positions, scale=weight)
            return g.unit(offset, scale=weight)
        nb = g.neighbours(self.interaction_radius)
        weight = self.weight(g, nb.distance)
        if self.bearing != "all":
            pairs = nb.pairs  # type: ignore[attr-defined]
            velocity = g.scene.require("previous_velocity", self.name)
            weight = weight * self._bearing_mask(g, pairs.offset, velocity[pairs.batch, pairs.i])
        direction = nb.unit if self.kind == "neighbours" else g.unit(nb.previous_velocity)
        total = nb.sum(weight * direction)
        count = nb.sum(weight)
        if self.normalise == "unit":
            return g.unit(total) * g.minimum(count, 1.0)
        if self.normalise == "sum":
            return total
        if self.normalise == "count":
            within = nb.sum(g.gate(nb.distance, float(self.knots[-1]), 0.0))
            return total / g.maximum(within, 1.0)
        return total / g.maximum(count, 1.0)


# ---------------------------------------------------------------------------------------------
# kernels


class Kernel:
    """One kind of interaction whose strength is a function of distance, on a basis.

    Parameters
    ----------
    kind : {"herder", "neighbours", "alignment", "centre"}
        See the module docstring.
    knots : sequence of float
        Strictly increasing distances; the last is the maximum range (the kernel is 0 beyond).
    basis : {"hat", "bspline", "step"}, default "hat"
    bearing : bool, default False
        Two sets of columns, for the other in front of the agent and behind it.
    normalise : {"mean", "unit", "sum"}, default "mean"
        How a neighbour kernel combines its neighbours (ignored for the herder).
    name : str, optional
        The kernel's name (and its columns' prefix); ``kind`` by default.

    Examples
    --------
    >>> from forcefit.kernels import Kernel
    >>> kernel = Kernel("neighbours", knots=[0, 2, 4, 7])
    >>> kernel.columns
    ('neighbours_0', 'neighbours_1', 'neighbours_2')
    >>> Kernel("herder", knots=[0, 9], basis="step", bearing=True).columns
    ('herder_front_0', 'herder_back_0')
    """

    def __init__(
        self,
        kind: str,
        knots: Iterable[float],
        basis: str = "hat",
        bearing: bool = False,
        normalise: str = "mean",
        *,
        name: str | None = None,
    ) -> None:
        one_of(KINDS)(kind, "kind")
        one_of(BASES)(basis, "basis")
        one_of(NORMALISATIONS)(normalise, "normalise")
        if not isinstance(bearing, bool | np.bool_):
            raise ValueError(f"bearing must be True or False, got {bearing!r}")
        name = kind if name is None else name
        if not isinstance(name, str) or not name.isidentifier() or "__" in name:
            raise ValueError(f"name must be a Python identifier without '__', got {name!r}")
        self.kind = kind
        self.knots = check_knots(knots)
        self.basis = basis
        self.bearing = bool(bearing)
        self.normalise = normalise
        self.name = name

    @property
    def n_basis(self) -> int:
        """Basis functions per bearing."""
        return basis_size(self.knots, self.basis)

    @property
    def max_range(self) -> float:
        return self.knots[-1]

    @property
    def bearings(self) -> tuple[str, ...]:
        return ("front", "back") if self.bearing else ("all",)

    def block_columns(self, bearing: str = "all") -> tuple[str, ...]:
        """The column names of one bearing's basis functions."""
        one_of(self.bearings)(bearing, "bearing")
        prefix = self.name if bearing == "all" else f"{self.name}_{bearing}"
        return tuple(f"{prefix}_{b}" for b in range(self.n_basis))

    @property
    def columns(self) -> tuple[str, ...]:
        """Every column name, bearing by bearing."""
        return tuple(c for bearing in self.bearings for c in self.block_columns(bearing))

    @property
    def terms(self) -> list[KernelColumn]:
        """The kernel's columns as force terms, in the order of :attr:`columns`."""
        return [
            KernelColumn(
                self.kind,
                self.knots,
                b,
                self.basis,
                bearing,
                self.normalise,
                self.name,
                name=column,
            )
            for bearing in self.bearings
            for b, column in enumerate(self.block_columns(bearing))
        ]

    def evaluate(self, coef: Any, distance: Any) -> FloatArray:
        """The kernel ``f(d) = sum_b coef_b phi_b(d)`` of one bearing's coefficients."""
        coef = np.asarray(coef, dtype=float)
        if coef.shape != (self.n_basis,):
            raise ValueError(f"coef must have shape ({self.n_basis},), got {coef.shape}")
        return basis_matrix(distance, self.knots, self.basis) @ coef

    def __repr__(self) -> str:
        return (
            f"Kernel({self.kind!r}, knots={list(self.knots)}, basis={self.basis!r}, "
            f"bearing={self.bearing}, normalise={self.normalise!r}, name={self.name!r})"
        )

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Kernel) and repr(self) == repr(other)

    def __hash__(self) -> int:
        return hash(repr(self))


def kernel_library(kernels: Sequence[Kernel], typed: Sequence[ForceTerm] = ()) -> ForceLibrary:
    """A :class:`~forcefit.library.ForceLibrary` of typed terms followed by the kernels' columns."""
    kernels = _check_kernels(kernels)
    return ForceLibrary([*typed, *(term for kernel in kernels for term in kernel.terms)])


def _check_kernels(kernels: Any) -> list[Kernel]:
    if isinstance(kernels, Kernel):
        kernels = [kernels]
    kernels = list(kernels)
    if not kernels or not all(isinstance(k, Kernel) for k in kernels):
        raise ValueError(f"kernels must be a non-empty sequence of Kernel, got {kernels!r}")
    names = [k.name for k in kernels]
    if len(set(names)) != len(names):
        raise ValueError(f"kernels must have distinct names, got {names}")
    return kernels
