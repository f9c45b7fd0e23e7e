"""Interaction kernels: forces whose strength is a function of distance, learned from the tracks.

The typed terms of :mod:`forcefit.terms` assume zones (repulsion within 4 BL, attraction to 7);
a kernel assumes no shape. Its strength ``f(d)`` is a combination of basis functions of the
distance ``d`` on a grid of knots up to a maximum range (Lu, Zhong, Tang and Maggioni, PNAS
116:14424, 2019; the force maps of Katz et al. 2011), and ``f`` is fitted from the data with the
shape constraints the user chooses.

A :class:`Kernel` is one kind of interaction:

================  =======================================================================
kind              the column of basis function b (per focal agent)
================  =======================================================================
``"herder"``      ``phi_b(|x_i - H|) unit(x_i - H)``: away from the herder
``"neighbours"``  ``sum_j phi_b(d_ij) unit(x_i - x_j) / max(1, sum_j phi_b(d_ij))``: the
                  mean unit offset from the neighbours, weighted by the basis function
``"alignment"``   ``sum_j phi_b(d_ij) unit(v_j(t-1)) / max(1, sum_j phi_b(d_ij))``: the
                  neighbours' previous headings
``"centre"``      ``phi_b(|x_i - H|) unit(COM - x_i)``: towards the followers' centre of
                  mass, with a strength that is a function of the herder's distance (a
                  sheep attracted to the flock only while the dog is near, Strömbom's threat
                  response)
================  =======================================================================

so ``f > 0`` pushes away (repulsion) and ``f < 0`` pulls towards (attraction); for alignment
``f > 0`` turns the agent towards its neighbours' headings, for the centre ``f > 0`` pulls it
towards the centre. ``normalise="unit"`` scales a
neighbour sum to a unit vector (Strömbom's repulsion), ``"sum"`` leaves it a sum. The bases:

=============  ==========================================================================
basis          functions on knots ``k_0 < ... < k_m`` (``k_m`` the maximum range)
=============  ==========================================================================
``"hat"``      piecewise-linear hats centred on ``k_0 .. k_{m-1}``; ``f(k_b) = c_b`` and
               ``f(k_m) = 0``
``"bspline"``  cubic B-splines on the clamped knots, the last one dropped (``f(k_m) = 0``)
``"step"``     the indicator of each bin ``[k_b, k_{b+1})``: the typed terms' hard zones
=============  ==========================================================================

and ``f = 0`` outside ``[k_0, k_m)``. With ``bearing=True`` a kernel has two sets of columns, for
neighbours (or the herder) in front of the agent and behind it (the sign of the offset along
the agent's previous velocity).

Each basis function is an ordinary :class:`~forcefit.terms.ForceTerm` (a
:class:`KernelColumn`, named ``<kernel>_<b>`` or ``<kernel>_front_<b>``), so a kernel enters a
:class:`~forcefit.library.ForceLibrary` beside typed terms and walls, builds designs, and a
fitted kernel model rolls forward as a :class:`~forcefit.model.ForceModel`
(:meth:`KernelFit.model`). With the step basis and one bin per zone, the columns are the typed
terms' columns (``-attraction`` for an attraction bin).

:class:`KernelRegression` fits the columns (scikit-learn estimator, cvxpy and CLARABEL): least
squares plus ``smoothness`` times the squared second differences of each kernel's
coefficients, ``sparsity`` times their absolute values, sign constraints on distance ranges
(``signs={"neighbours": [(0, 4, "+"), (4, 7, "-")]}``), monotone ranges, and non-negative
coefficients for the typed columns. :func:`fit_kernels` chooses ``smoothness`` by grouped
cross-validation (instances held out), refits, and bootstraps the instances for bands; the
:class:`KernelFit` gives the kernels as a tidy table, a plot, and zones (:func:`kernel_zones`:
where each kernel changes sign and where it vanishes).

Examples
--------
A neighbour kernel on hats every 1 BL up to 8 BL beside typed inertia and herder repulsion,
fitted to synthetic mares, and read back as zones:

>>> from forcefit.kernels import Kernel, fit_kernels, kernel_library
>>> from forcefit.synthetic import harem
>>> from forcefit.terms import HerderRepulsion, Inertia
>>> data, truth = harem(n_instances=4, n_mares=4, seed=1, zone_width=0.0)
>>> neighbours = Kernel("neighbours", knots=range(0, 9))
>>> library = kernel_library([neighbours], typed=[Inertia(), HerderRepulsion()])
>>> library.names[:4]
('inertia', 'herder_repulsion', 'neighbours_0', 'neighbours_1')
>>> fit = fit_kernels(library.design(data), [neighbours], smoothness=[1e-3, 1e-2], cv=2, n_bootstrap=0)
>>> table = fit.table()
>>> list(table.columns)
['kernel', 'bearing', 'distance', 'value', 'lower', 'upper']
>>> sorted(fit.zones().columns)
['bearing', 'first_zone_ends', 'kernel', 'sign_change', 'tolerance', 'vanishes_beyond']
>>> model = fit.model(library)   # a ForceModel: rollouts, predictions
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from types import SimpleNamespace
from typing import Any

import numpy as np
import pandas as pd
from sklearn.base import BaseEstimator, RegressorMixin
from sklearn.utils.validation import check_is_fitted

from forcefit._typing import FloatArray
from forcefit.geometry import Geometry, NoSymbolicForm, Vector
from forcefit.library import DesignMatrix, ForceLibrary
from forcefit.terms import ForceTerm
from forcefit.validation import non_negative_int, non_negative_number, one_of, positive_number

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


# ---------------------------------------------------------------------------------------------
# the fit


def _ranges(
    spec: Any, kernels: list[Kernel], what: str, choices: Mapping[str, float]
) -> dict[str, list]:
    """``{kernel: [(low, high, word), ...]}`` checked against the kernels."""
    if spec is None:
        return {}
    if not isinstance(spec, Mapping):
        raise ValueError(f"{what} must be a mapping of kernel name to ranges, got {spec!r}")
    names = [k.name for k in kernels]
    out: dict[str, list] = {}
    for key, ranges in spec.items():
        if key not in names:
            raise ValueError(
                f"{what} names the kernel {key!r}, which is not among the kernels {names}"
            )
        if isinstance(ranges, tuple) and len(ranges) == 3 and isinstance(ranges[2], str):
            ranges = [ranges]
        checked = []
        for item in ranges:
            if not (isinstance(item, Sequence) and len(item) == 3):
                raise ValueError(
                    f"{what}[{key!r}] must hold (low, high, {'|'.join(choices)}) triples, got {item!r}"
                )
            low, high, word = item
            low = non_negative_number(low, f"{what}[{key!r}] low")
            high = float(high)
            if not high > low:
                raise ValueError(f"{what}[{key!r}] needs low < high, got ({low}, {high})")
            one_of(tuple(choices))(word, f"{what}[{key!r}] direction")
            checked.append((low, high, choices[word]))
        out[key] = checked
    return out


@dataclass
class _Stats:
    """Sufficient statistics of a least-squares problem: ``X'WX``, ``X'Wy``, ``y'Wy``, ``sum W``."""

    gram: FloatArray
    cross: FloatArray
    yy: float
    weight: float

    @classmethod
    def of(cls, X: FloatArray, y: FloatArray, w: FloatArray | None = None) -> _Stats:
        Xw = X if w is None else X * w[:, None]
        return cls(
            Xw.T @ X,
            Xw.T @ y,
            float((y if w is None else y * w) @ y),
            float(len(y) if w is None else w.sum()),
        )

    def __add__(self, other: _Stats) -> _Stats:
        return _Stats(
            self.gram + other.gram,
            self.cross + other.cross,
            self.yy + other.yy,
            self.weight + other.weight,
        )

    def __sub__(self, other: _Stats) -> _Stats:
        return _Stats(
            self.gram - other.gram,
            self.cross - other.cross,
            self.yy - other.yy,
            self.weight - other.weight,
        )

    def mse(self, coef: FloatArray) -> float:
        return float((coef @ self.gram @ coef - 2.0 * self.cross @ coef + self.yy) / self.weight)


class KernelRegression(RegressorMixin, BaseEstimator):
    """Least squares on kernel columns and typed columns, with shape penalties and constraints.

    Minimises, over the coefficients ``c``,

    ``||y - X c||^2_W / sum(W) + smoothness * sum_k P(c_k) + sparsity * sum_k |c_k|_1``

    where ``c_k`` are one kernel's coefficients (one bearing at a time; for hats the kernel's
    values at the knots, with the 0 at the maximum range) and the roughness penalty ``P`` is
    ``||D2 c_k||^2`` (squared second differences, ``penalty="second_difference"``: a smooth
    kernel) or ``||D1 c_k||_1`` (the total variation, ``penalty="total_variation"``: a
    piecewise-constant kernel, whose jumps it keeps; the standard estimator for hard zones, where
    the squared second differences smear a jump into an overshoot and a tail of the other sign),
    subject to the kernels' sign and monotone constraints on distance ranges
    (:func:`constraint_grid`) and ``c >= 0`` for the typed columns (``nonnegative``). Solved with
    cvxpy and CLARABEL; a failure raises :class:`~forcefit.regressors.SolverError` with the
    solver's status.

    Parameters
    ----------
    kernels : sequence of Kernel
    columns : sequence of str, optional
        The names of the columns of ``X`` (a design's ``feature_names``); the kernels' columns
        only by default. Columns that belong to no kernel are typed.
    smoothness : float, default 0.0
        The strength of the roughness penalty.
    sparsity : float, default 0.0
    signs : mapping, optional
        ``{kernel name: [(low, high, "+" or "-"), ...]}``: the kernel is positive (repulsive)
        or negative (attractive) at the grid distances in ``[low, high]``.
    monotone : mapping, optional
        ``{kernel name: [(low, high, "increasing" or "decreasing"), ...]}``.
    nonnegative : bool, default True
        Typed columns' coefficients are non-negative (forcefit's convention).
    tol : float, default 1e-9
        CLARABEL's tolerances.
    solver_options : dict, optional
    penalty : {"second_difference", "total_variation"}, default "second_difference"
        The roughness penalty (:func:`difference_matrix`).

    Attributes
    ----------
    coef_ : ndarray of shape (n_columns,)
    kernel_coef_ : dict of (kernel, bearing) -> ndarray of shape (n_basis,)
    n_features_in_ : int
    """

    def __init__(
        self,
        kernels: Sequence[Kernel] = (),
        columns: Sequence[str] | None = None,
        smoothness: float = 0.0,
        sparsity: float = 0.0,
        signs: Mapping[str, Any] | None = None,
        monotone: Mapping[str, Any] | None = None,
        nonnegative: bool = True,
        tol: float = 1e-9,
        solver_options: dict | None = None,
        penalty: str = "second_difference",
    ) -> None:
        self.kernels = kernels
        self.columns = columns
        self.smoothness = smoothness
        self.sparsity = sparsity
        self.signs = signs
        self.monotone = monotone
        self.nonnegative = nonnegative
        self.tol = tol
        self.solver_options = solver_options
        self.penalty = penalty

    # -- structure --------------------------------------------------------------------------
    def _layout(self) -> tuple[list[Kernel], tuple[str, ...], dict[tuple[str, str], np.ndarray]]:
        kernels = _check_kernels(self.kernels)
        own = tuple(c for k in kernels for c in k.columns)
        columns = own if self.columns is None else tuple(str(c) for c in self.columns)
        index = {c: j for j, c in enumerate(columns)}
        if len(index) != len(columns):
            raise ValueError(f"columns must be distinct, got {list(columns)}")
        blocks: dict[tuple[str, str], np.ndarray] = {}
        for kernel in kernels:
            for bearing in kernel.bearings:
                names = kernel.block_columns(bearing)
                missing = [c for c in names if c not in index]
                if missing:
                    raise ValueError(
                        f"columns lack the kernel {kernel.name!r}'s columns {missing} "
                        "(build the design from kernel_library(kernels, ...))"
                    )
                blocks[(kernel.name, bearing)] = np.array([index[c] for c in names])
        return kernels, columns, blocks

    def _check(self) -> None:
        non_negative_number(self.smoothness, "smoothness")
        non_negative_number(self.sparsity, "sparsity")
        positive_number(self.tol, "tol")
        one_of(PENALTIES)(self.penalty, "penalty")

    # -- fitting ----------------------------------------------------------------------------
    def fit(self, X: Any, y: Any, sample_weight: Any = None) -> KernelRegression:
        """Fit the coefficients.

        Parameters
        ----------
        X : array-like of shape (n_rows, n_columns)
            The columns named by ``columns``.
        y : array-like of shape (n_rows,)
        sample_weight : array-like of shape (n_rows,), optional

        Raises
        ------
        ValueError
            Bad input; a kernel whose outer basis functions no pair reaches in these data.
        SolverError
            The solver did not reach an optimal solution.
        """
        _, columns, _ = self._layout()
        X, y, w = _checked(X, y, sample_weight, columns)
        self._check_reach(X, columns)
        return self._fit_stats(_Stats.of(X, y, w))

    def _check_reach(self, X: FloatArray, columns: tuple[str, ...]) -> None:
        kernels, _, blocks = self._layout()
        for kernel in kernels:
            for bearing in kernel.bearings:
                used = (X[:, blocks[(kernel.name, bearing)]] != 0).any(axis=0)
                if not used.any():
                    raise ValueError(
                        f"kernel {kernel.name!r} ({bearing}): no pair is closer than its maximum "
                        f"range {kernel.max_range:g} in these data (every column is zero)"
                    )
                last = int(np.flatnonzero(used)[-1])
                if last < kernel.n_basis - 1:
                    k = np.asarray(kernel.knots)
                    reach = k[min(last + 1, len(k) - 1)]
                    raise ValueError(
                        f"the maximum range of kernel {kernel.name!r} ({bearing}) is "
                        f"{kernel.max_range:g}, but no pair reaches its basis functions beyond "
                        f"about {reach:g} in these data; end its knots there"
                    )

    def _fit_stats(self, stats: _Stats) -> KernelRegression:
        import cvxpy as cp

        from forcefit.regressors import solve_clarabel

        self._check()
        kernels, columns, blocks = self._layout()
        signs = _ranges(self.signs, kernels, "signs", _SIGNS)
        monotone = _ranges(self.monotone, kernels, "monotone", _MONOTONE)
        p = len(columns)
        if stats.gram.shape != (p, p):
            raise ValueError(
                f"X must have {p} columns ({list(columns)}), got {stats.gram.shape[0]}"
            )
        G = stats.gram / stats.weight
        b = stats.cross / stats.weight
        values, vectors = np.linalg.eigh(0.5 * (G + G.T))
        keep = values > max(values.max(), 0.0) * 1e-13
        R = np.sqrt(values[keep])[:, None] * vectors[:, keep].T
        z = (vectors[:, keep].T @ b) / np.sqrt(values[keep])
        c = cp.Variable(p)
        objective = cp.sum_squares(R @ c - z)
        constraints = []
        kernel_columns = np.zeros(p, dtype=bool)
        by_name = {k.name: k for k in kernels}
        for (name, _bearing), cols in blocks.items():
            kernel = by_name[name]
            kernel_columns[cols] = True
            ck = c[cols]
            if self.smoothness > 0:
                # hats and B-splines end at 0 on the maximum range: the penalty sees that 0
                D = difference_matrix(kernel, self.penalty)
                if D.shape[0]:
                    rough = (
                        cp.sum_squares(D @ ck)
                        if self.penalty == "second_difference"
                        else cp.norm1(D @ ck)
                    )
                    objective = objective + float(self.smoothness) * rough
            if self.sparsity > 0:
                objective = objective + float(self.sparsity) * cp.norm1(ck)
            grid = constraint_grid(kernel.knots, kernel.basis)
            B = basis_matrix(grid, kernel.knots, kernel.basis)
            for low, high, sign in signs.get(name, []):
                rows = (grid >= low) & (grid <= high)
                if rows.any():
                    constraints.append(sign * (B[rows] @ ck) >= 0)
            for low, high, direction in monotone.get(name, []):
                rows = np.flatnonzero((grid >= low) & (grid <= high))
                if rows.size >= 2:
                    constraints.append(direction * (np.diff(B[rows], axis=0) @ ck) >= 0)
        typed = np.flatnonzero(~kernel_columns)
        if self.nonnegative and typed.size:
            constraints.append(c[typed] >= 0)
        problem = cp.Problem(cp.Minimize(objective), constraints)
        solve_clarabel(
            problem, tol=float(self.tol), solver_options=self.solver_options, what="the kernel fit"
        )
        if c.value is None or not np.isfinite(c.value).all():
            from forcefit.regressors import SolverError

            raise SolverError(
                f"CLARABEL returned no finite coefficients (status {problem.status!r})"
            )
        coef = np.asarray(c.value, dtype=float)
        # the solver's tolerance may leave constrained values a hair on the wrong side
        if self.nonnegative and typed.size:
            coef[typed] = np.maximum(coef[typed], 0.0)
        self.coef_ = coef
        self.kernel_coef_ = {key: coef[cols].copy() for key, cols in blocks.items()}
        self.columns_ = columns
        self.n_features_in_ = p
        self.objective_ = float(problem.value)
        self.loss_ = "squared"
        return self

    def _cosine_bounds_and_penalty(self) -> tuple[list[tuple[Any, Any]], FloatArray]:
        """Bounds of every coefficient and the stacked penalty rows, for the cosine loss.

        Sign constraints become bounds, which needs them on hat or step kernels (whose
        coefficients are the kernel's values at the grid); monotone ranges and sparsity are
        squared-loss options only.
        """
        kernels, columns, blocks = self._layout()
        signs = _ranges(self.signs, kernels, "signs", _SIGNS)
        if _ranges(self.monotone, kernels, "monotone", _MONOTONE) or self.sparsity > 0:
            raise ValueError(
                "the cosine loss takes sign constraints and smoothness only (no monotone, no sparsity)"
            )
        p = len(columns)
        bounds: list[tuple[Any, Any]] = [(None, None)] * p
        kernel_columns = np.zeros(p, dtype=bool)
        rows = []
        by_name = {k.name: k for k in kernels}
        for (name, _bearing), cols in blocks.items():
            kernel = by_name[name]
            kernel_columns[cols] = True
            if signs.get(name) and kernel.basis == "bspline":
                raise ValueError(
                    f"the cosine loss takes sign constraints on hat or step kernels only, not on {name!r} (B-spline)"
                )
            grid = constraint_grid(kernel.knots, kernel.basis)
            for low, high, sign in signs.get(name, []):
                for j in np.flatnonzero((grid >= low) & (grid <= high)):
                    bounds[cols[j]] = (0.0, None) if sign > 0 else (None, 0.0)
            for row in difference_matrix(kernel, self.penalty):
                full = np.zeros(p)
                full[cols] = row
                rows.append(full)
        if self.nonnegative:
            for j in np.flatnonzero(~kernel_columns):
                bounds[j] = (0.0, None)
        return bounds, np.array(rows).reshape(len(rows), p)

    def _refine_cosine(
        self,
        features: FloatArray,
        headings: FloatArray,
        k_ref: int,
        weights: FloatArray | None = None,
    ) -> KernelRegression:
        """Refine a fitted heading model to maximise the mean cosine ``u . unit(F c)``.

        From ``coef_`` (the squared-loss fit), by L-BFGS-B with the reference term's coefficient
        held at 1, minimising ``-mean cos + smoothness P(c)`` within the sign bounds; the total
        variation's ``|x|`` is smoothed to ``sqrt(x^2 + eps^2) - eps`` with ``eps = 1e-4`` (a
        differentiable objective for L-BFGS-B; it differs from ``|x|`` by less than ``eps``).
        ``features`` are every term's 2-vectors (the reference at ``k_ref``), as in a heading
        design.
        """
        from scipy.optimize import minimize

        check_is_fitted(self)
        bounds, P = self._cosine_bounds_and_penalty()
        Fx = np.ascontiguousarray(np.delete(features[:, 0, :], k_ref, axis=1))
        Fy = np.ascontiguousarray(np.delete(features[:, 1, :], k_ref, axis=1))
        rx, ry = features[:, 0, k_ref], features[:, 1, k_ref]
        ux, uy = headings[:, 0], headings[:, 1]
        w = np.full(len(ux), 1.0 / len(ux)) if weights is None else weights / weights.sum()
        lam = float(self.smoothness)
        total_variation = self.penalty == "total_variation"

        def loss(c: np.ndarray) -> tuple[float, np.ndarray]:
            fx, fy = Fx @ c + rx, Fy @ c + ry
            norm = np.sqrt(fx * fx + fy * fy) + 1e-12
            cos = (ux * fx + uy * fy) / norm
            scale = w / norm
            gx, gy = (ux - cos * fx / norm) * scale, (uy - cos * fy / norm) * scale
            pc = P @ c
            if total_variation:
                root = np.sqrt(pc * pc + _TV_EPS**2)
                rough, drough = float(np.sum(root - _TV_EPS)), pc / root
            else:
                rough, drough = float(pc @ pc), 2.0 * pc
            value = -float(w @ cos) + lam * rough
            grad = -(Fx.T @ gx + Fy.T @ gy) + lam * (P.T @ drough)
            return value, grad

        start = np.array(
            [
                min(max(v, lo if lo is not None else -np.inf), hi if hi is not None else np.inf)
                for v, (lo, hi) in zip(self.coef_, bounds, strict=True)
            ]
        )
        result = minimize(
            loss,
            start,
            jac=True,
            method="L-BFGS-B",
            bounds=bounds,
            options={"maxiter": 5000, "gtol": 1e-7, "ftol": 1e-10},
        )
        if not np.isfinite(result.x).all() or (
            not result.success and "ABNORMAL" not in str(result.message)
        ):
            raise RuntimeError(f"the cosine refinement of the kernel fit failed: {result.message}")
        coef = np.asarray(result.x, dtype=float)
        _, _, blocks = self._layout()
        self.coef_ = coef
        self.kernel_coef_ = {key: coef[cols].copy() for key, cols in blocks.items()}
        self.objective_ = float(result.fun)
        self.loss_ = "cosine"
        return self

    def predict(self, X: Any) -> FloatArray:
        """``X @ coef_``."""
        check_is_fitted(self)
        X = np.asarray(X, dtype=float)
        if X.ndim != 2 or X.shape[1] != self.n_features_in_:
            raise ValueError(f"X must have shape (n_rows, {self.n_features_in_}), got {X.shape}")
        return X @ self.coef_


def _checked(
    X: Any, y: Any, w: Any, columns: tuple[str, ...]
) -> tuple[FloatArray, FloatArray, FloatArray | None]:
    X = np.asarray(X, dtype=float)
    y = np.asarray(y, dtype=float)
    if X.ndim != 2 or X.shape[1] != len(columns):
        raise ValueError(
            f"X must have shape (n_rows, {len(columns)}) for the columns {list(columns)}, got {X.shape}"
        )
    if y.shape != (X.shape[0],):
        raise ValueError(f"y must have shape ({X.shape[0]},), got {y.shape}")
    if X.shape[0] == 0:
        raise ValueError("X has no rows")
    if not (np.isfinite(X).all() and np.isfinite(y).all()):
        raise ValueError("X and y must be finite")
    if w is not None:
        w = np.asarray(w, dtype=float)
        if w.shape != y.shape or not np.isfinite(w).all() or (w < 0).any() or w.sum() <= 0:
            raise ValueError(
                f"sample_weight must be {len(y)} non-negative finite numbers, not all 0"
            )
    return X, y, w


# ---------------------------------------------------------------------------------------------
# zones


def kernel_zones(
    distance: Any,
    value: Any,
    tolerance: float = 0.1,
    lower: Any = None,
    upper: Any = None,
) -> dict[str, float]:
    """Where a kernel changes sign and where it vanishes, by a stated tolerance rule.

    The rule: the kernel counts as zero at a distance where ``|f|`` is at most ``tolerance``
    times its largest ``|f|``, or where its band ``[lower, upper]`` (a bootstrap band, when
    given) contains 0. It *vanishes beyond* the smallest distance past which it is zero
    everywhere (the threshold crossing interpolated linearly), and *changes sign* at the first
    crossing from positive to negative (interpolated) between two non-zero distances before it
    vanishes. NaN where there is no such crossing.

    Parameters
    ----------
    distance : array-like of shape (n,)
        Increasing distances.
    value : array-like of shape (n,)
    tolerance : float, default 0.1
    lower, upper : array-like of shape (n,), optional
        A band around ``value``.

    Returns
    -------
    dict with ``sign_change``, ``vanishes_beyond`` and ``first_zone_ends``

    Examples
    --------
    >>> import numpy as np
    >>> from forcefit.kernels import kernel_zones
    >>> d = np.linspace(0, 10, 101)
    >>> f = np.where(d < 4, 1.0, np.where(d < 7, -0.5, 0.0))
    >>> {k: round(v, 2) for k, v in kernel_zones(d, f).items()}
    {'sign_change': 3.97, 'vanishes_beyond': 6.98, 'first_zone_ends': 3.97}
    """
    d = np.asarray(distance, dtype=float)
    f = np.asarray(value, dtype=float)
    if d.shape != f.shape or d.ndim != 1 or d.size < 2:
        raise ValueError(
            f"distance and value must be 1-d of one length >= 2, got {d.shape} and {f.shape}"
        )
    non_negative_number(tolerance, "tolerance")
    peak = float(np.abs(f).max())
    if peak == 0:
        return {
            "sign_change": math.nan,
            "vanishes_beyond": float(d[0]),
            "first_zone_ends": float(d[0]),
        }
    threshold = tolerance * peak
    big = np.abs(f) > threshold
    if lower is not None and upper is not None:
        lo, hi = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
        if lo.shape != f.shape or hi.shape != f.shape:
            raise ValueError(f"lower and upper must have the shape {f.shape} of value")
        finite = np.isfinite(lo) & np.isfinite(hi)
        big &= ~(finite & (lo <= 0) & (hi >= 0))
    if not big.any():
        return {
            "sign_change": math.nan,
            "vanishes_beyond": float(d[0]),
            "first_zone_ends": float(d[0]),
        }
    last = int(np.flatnonzero(big)[-1])
    if last + 1 < d.size:
        f0, f1 = abs(f[last]), abs(f[last + 1])
        share = (f0 - threshold) / (f0 - f1) if f0 > f1 and f1 <= threshold else 0.5
        vanish = float(d[last] + (d[last + 1] - d[last]) * min(max(share, 0.0), 1.0))
    else:
        vanish = float(d[-1])
    # the first zone: from the first non-zero distance to where the kernel is zero or turns
    first = int(np.flatnonzero(big)[0])
    after = np.flatnonzero(~big[first:] | (np.sign(f[first:]) != np.sign(f[first])))
    if after.size == 0:
        first_end = float(d[-1])
    else:
        k = first + int(after[0])
        f0, f1 = abs(f[k - 1]), f[k] * np.sign(f[first])
        share = (f0 - threshold) / (f0 - f1) if f0 > f1 else 0.5
        if f1 < 0:  # a turn of sign: where it crosses zero
            share = f0 / (f0 - f1)
        first_end = float(d[k - 1] + (d[k] - d[k - 1]) * min(max(share, 0.0), 1.0))
    sign_change = math.nan
    signs = np.sign(f) * big
    idx = np.flatnonzero(big)
    for a, b in zip(idx[:-1], idx[1:], strict=True):
        if signs[a] > 0 and signs[b] < 0:
            seg = np.arange(a, b + 1)
            k = seg[np.flatnonzero((f[seg[:-1]] > 0) & (f[seg[1:]] <= 0))[-1]]
            sign_change = float(d[k] + (d[k + 1] - d[k]) * f[k] / (f[k] - f[k + 1]))
            break
    return {"sign_change": sign_change, "vanishes_beyond": vanish, "first_zone_ends": first_end}


# ---------------------------------------------------------------------------------------------
# fitting from a design: cross-validation and bootstrap


@dataclass
class KernelFit:
    """The kernels fitted by :func:`fit_kernels`.

    Attributes
    ----------
    kernels : list of Kernel
    regressor : KernelRegression
        Fitted on all rows at the chosen smoothness.
    columns : tuple of str
    cv_scores : DataFrame
        Held-out error per candidate penalty and strength (columns ``penalty``, ``smoothness``,
        ``mse`` or ``directional_error``, ``sem``); empty without a choice.
    bootstrap : dict of (kernel, bearing) -> ndarray of shape (n_bootstrap, n_basis)
    confidence : float
    """

    kernels: list[Kernel]
    regressor: KernelRegression
    columns: tuple[str, ...]
    cv_scores: pd.DataFrame
    bootstrap: dict[tuple[str, str], np.ndarray] = field(default_factory=dict)
    confidence: float = 0.9

    @property
    def smoothness(self) -> float:
        """The chosen strength of the roughness penalty."""
        return float(self.regressor.smoothness)

    @property
    def penalty(self) -> str:
        """The chosen roughness penalty (``"second_difference"`` or ``"total_variation"``)."""
        return str(self.regressor.penalty)

    @property
    def typed_coef(self) -> dict[str, float]:
        """Coefficients of the columns that belong to no kernel."""
        own = {c for k in self.kernels for c in k.columns}
        return {
            c: float(v)
            for c, v in zip(self.columns, self.regressor.coef_, strict=True)
            if c not in own
        }

    def table(self, n_points: int = 200) -> pd.DataFrame:
        """The kernels as a tidy table: kernel, bearing, distance, value, lower, upper.

        ``lower`` and ``upper`` are the bootstrap percentile band (NaN without a bootstrap).
        """
        rows = []
        alpha = (1.0 - self.confidence) / 2.0
        for kernel in self.kernels:
            d = np.linspace(kernel.knots[0], kernel.max_range, int(n_points), endpoint=False)
            B = basis_matrix(d, kernel.knots, kernel.basis)
            for bearing in kernel.bearings:
                key = (kernel.name, bearing)
                value = B @ self.regressor.kernel_coef_[key]
                samples = self.bootstrap.get(key)
                if samples is not None and len(samples):
                    curves = samples @ B.T
                    lower, upper = np.quantile(curves, [alpha, 1.0 - alpha], axis=0)
                else:
                    lower = upper = np.full(d.size, np.nan)
                rows.append(
                    pd.DataFrame(
                        {
                            "kernel": kernel.name,
                            "bearing": bearing,
                            "distance": d,
                            "value": value,
                            "lower": lower,
                            "upper": upper,
                        }
                    )
                )
        return pd.concat(rows, ignore_index=True)

    def functions(self) -> dict[str, Any]:
        """The fitted kernels as functions of distance, by kernel name (kernels without bearing)."""
        out = {}
        for kernel in self.kernels:
            if kernel.bearing:
                continue
            coef = self.regressor.kernel_coef_[(kernel.name, "all")]
            out[kernel.name] = lambda d, k=kernel, c=coef: float(k.evaluate(c, [d])[0])
        return out

    def error(self, truth: Mapping[str, Any], n_points: int = 400) -> float:
        """Root-mean-square difference between the fitted kernels and true ones, over distance.

        ``truth`` maps each kernel's name to a function of distance (every kernel and bearing
        counts, on ``n_points`` distances each from its first knot to its maximum range).
        """
        table = self.table(n_points)
        missing = sorted(set(table["kernel"]) - set(truth))
        if missing:
            raise ValueError(f"truth lacks the kernel(s) {missing}")
        true = np.array(
            [truth[k](d) for k, d in zip(table["kernel"], table["distance"], strict=True)],
            dtype=float,
        )
        return float(np.sqrt(np.mean((table["value"].to_numpy() - true) ** 2)))

    def zones(self, tolerance: float = 0.1, n_points: int = 400, band: bool = True) -> pd.DataFrame:
        """Each kernel's :func:`kernel_zones`: where it changes sign and where it vanishes.

        With ``band`` (and a bootstrap) a kernel also counts as zero where its band holds 0.
        """
        table = self.table(n_points)
        rows = []
        for (name, bearing), part in table.groupby(["kernel", "bearing"], sort=False):
            bands = (part["lower"].to_numpy(), part["upper"].to_numpy()) if band else (None, None)
            zone = kernel_zones(
                part["distance"].to_numpy(), part["value"].to_numpy(), tolerance, *bands
            )
            rows.append({"kernel": name, "bearing": bearing, **zone, "tolerance": tolerance})
        return pd.DataFrame(rows)

    def model(
        self,
        library: ForceLibrary,
        target: str = "velocity",
        reference: str = "inertia",
        **options: Any,
    ) -> Any:
        """The fitted kernels as a pooled :class:`~forcefit.model.ForceModel` on ``library``.

        ``library`` is the one the design was built from (:func:`kernel_library`); for the
        heading target the reference term's coefficient is 1. The model predicts and rolls
        forward like any other (its coefficients may be negative).
        """
        from forcefit.model import ForceModel

        values = dict(zip(self.columns, self.regressor.coef_, strict=True))
        if target == "heading":
            values[reference] = 1.0
        missing = [n for n in library.names if n not in values]
        if missing:
            raise ValueError(f"library has terms {missing} that the fit does not know")
        table = pd.DataFrame(
            {
                "instance": "*",
                "individual": "*",
                "term": list(library.names),
                "value": [float(values[n]) for n in library.names],
            }
        )
        return ForceModel.from_coefficients(
            table, library=library, target=target, reference=reference, **options
        )

    def plot(self, ax: Any = None, truth: Mapping[str, Any] | None = None) -> Any:
        """Plot every kernel (one panel each) with its band, and its truth when given.

        ``truth`` maps a kernel name to a function of distance. Returns the figure.
        """
        return plot_kernels(self.table(), truth=truth, ax=ax)


def plot_kernels(
    table: pd.DataFrame, truth: Mapping[str, Any] | None = None, ax: Any = None
) -> Any:
    """Plot a kernel table (:meth:`KernelFit.table`), one panel per kernel; returns the figure."""
    import matplotlib.pyplot as plt

    names = list(dict.fromkeys(table["kernel"]))
    if ax is None:
        fig, axes = plt.subplots(1, len(names), figsize=(4.2 * len(names), 3.2), squeeze=False)
        axes = list(axes[0])
    else:
        axes = list(np.atleast_1d(ax))
        fig = axes[0].figure
    for axis, name in zip(axes, names, strict=False):
        part = table[table["kernel"] == name]
        for bearing, curve in part.groupby("bearing", sort=False):
            label = "fitted" if bearing == "all" else f"fitted ({bearing})"
            axis.plot(curve["distance"], curve["value"], label=label)
            if curve["lower"].notna().any():
                axis.fill_between(curve["distance"], curve["lower"], curve["upper"], alpha=0.25)
        if truth is not None and name in truth:
            d = np.sort(part["distance"].unique())
            axis.plot(d, [truth[name](x) for x in d], "k--", label="truth")
        axis.axhline(0.0, color="grey", lw=0.6)
        axis.set_title(name)
        axis.set_xlabel("distance")
        axis.legend(fontsize=8)
    axes[0].set_ylabel("kernel value")
    fig.tight_layout()
    return fig


def fit_kernels(
    design: DesignMatrix,
    kernels: Sequence[Kernel],
    *,
    smoothness: float | Sequence[float] | Mapping[str, Any] = (1e-4, 1e-3, 1e-2, 1e-1, 1.0),
    penalty: str | Sequence[str] = "second_difference",
    sparsity: float = 0.0,
    signs: Mapping[str, Any] | None = None,
    monotone: Mapping[str, Any] | None = None,
    nonnegative: bool = True,
    loss: str = "squared",
    library: ForceLibrary | None = None,
    cv: Any = 5,
    groups: Any = None,
    n_bootstrap: int = 50,
    confidence: float = 0.9,
    seed: int | np.random.Generator | None = 0,
    tol: float = 1e-9,
) -> KernelFit:
    """Fit kernels to a design, choosing the penalty and its strength by grouped cross-validation.

    Parameters
    ----------
    design : DesignMatrix
        From :meth:`forcefit.library.ForceLibrary.design` on a :func:`kernel_library`.
    kernels : sequence of Kernel
    smoothness : float, sequence of float, or mapping
        One value, or the candidates (the one of least held-out error is refitted on all rows);
        a mapping ``{penalty: strengths}`` gives each penalty its own candidates (a total
        variation and a squared second difference have different scales).
    penalty : str or sequence of str, default "second_difference"
        The roughness penalty (:class:`KernelRegression`), or several: every penalty is tried
        with every ``smoothness`` and the pair of least held-out error wins. Ignored when
        ``smoothness`` is a mapping.
    sparsity, signs, monotone, nonnegative, tol
        As for :class:`KernelRegression`.
    loss : {"squared", "cosine"}, default "squared"
        ``"cosine"`` (heading designs only): the squared-loss solution refined to maximise the
        mean cosine between the observed headings and the predicted force, as
        :class:`forcefit.model.ForceModel` does for typed terms (``heading_loss="cosine"``); the
        linear heading fit is biased when headings are noisy. Held-out error is then the mean
        directional error ``1 - cos``. Takes sign constraints (on hat or step kernels) and
        smoothness only.
    library : ForceLibrary, optional
        The library of the design; needed for ``loss="cosine"`` (where its reference term is).
    cv : int or splitter, default 5
        Folds of groups (:class:`sklearn.model_selection.GroupKFold`), or any splitter with
        ``split(X, y, groups)`` (:class:`forcefit.splitters.ContiguousBlocks` on rows, say).
    groups : array-like of shape (n_rows,), optional
        The groups held out together; the design's instances by default.
    n_bootstrap : int, default 50
        Bootstrap resamples of the groups (with replacement), refitted at the chosen smoothness,
        for the bands of :meth:`KernelFit.table`; 0 for none.
    confidence : float, default 0.9
    seed : int or Generator
    """
    from sklearn.model_selection import GroupKFold

    from forcefit.validation import positive_int, probability, random_generator

    if not isinstance(design, DesignMatrix):
        raise TypeError(
            f"design must be a forcefit.library.DesignMatrix, got {type(design).__name__}"
        )
    kernels = _check_kernels(kernels)
    one_of(("squared", "cosine"))(loss, "loss")
    k_ref = -1
    if loss == "cosine":
        if design.target != "heading" or design.features is None:
            raise ValueError(
                f"loss='cosine' needs a heading design, got the {design.target!r} target"
            )
        if not isinstance(library, ForceLibrary) or design.reference not in library.names:
            raise ValueError(
                "loss='cosine' needs the design's library (library=...), with its reference term"
            )
        k_ref = library.names.index(design.reference)
    columns = tuple(design.feature_names)
    n_bootstrap = non_negative_int(n_bootstrap, "n_bootstrap")
    probability(confidence, "confidence")

    def make(candidate: tuple[str, float]) -> KernelRegression:
        return KernelRegression(
            kernels,
            columns,
            candidate[1],
            sparsity,
            signs,
            monotone,
            nonnegative,
            tol,
            penalty=candidate[0],
        )

    X, y = design.X, design.y
    candidates = _penalty_candidates(smoothness, penalty)
    make(candidates[0])._check_reach(X, columns)
    groups = design.instance if groups is None else np.asarray(groups)
    if groups.shape != (design.n_rows,):
        raise ValueError(f"groups must have shape ({design.n_rows},), got {groups.shape}")
    codes, labels = pd.factorize(groups)
    group_stats = [_Stats.of(X[codes == g], y[codes == g]) for g in range(len(labels))]
    total = group_stats[0]
    for s in group_stats[1:]:
        total = total + s

    def fitted(
        candidate: tuple[str, float], stats: _Stats, rows: Any = None, weights: Any = None
    ) -> KernelRegression:
        regressor = make(candidate)._fit_stats(stats)
        if loss == "cosine":
            chosen_rows = slice(None) if rows is None else rows
            regressor._refine_cosine(
                design.features[chosen_rows], design.headings[chosen_rows], k_ref, weights
            )
        return regressor

    def held_out_error(regressor: KernelRegression, test: np.ndarray, held: _Stats) -> float:
        if loss == "squared":
            return held.mse(regressor.coef_)
        coef = np.insert(regressor.coef_, k_ref, 1.0)
        force = np.einsum("rak,k->ra", design.features[test], coef)
        norm = np.linalg.norm(force, axis=1) + 1e-12
        return float(1.0 - np.mean(np.einsum("ra,ra->r", force, design.headings[test]) / norm))

    metric = "mse" if loss == "squared" else "directional_error"
    scores = pd.DataFrame(columns=["penalty", "smoothness", metric, "sem"])
    if len(candidates) > 1:
        if isinstance(cv, int | np.integer):
            n_folds = positive_int(cv, "cv")
            if n_folds < 2 or n_folds > len(labels):
                raise ValueError(f"cv must be between 2 and the {len(labels)} groups, got {cv}")
            splitter: Any = GroupKFold(n_splits=n_folds)
        else:
            splitter = cv
        folds = []
        for train, test in splitter.split(X, y, groups):
            held = _Stats.of(X[test], y[test])
            folds.append((train, test, total - held, held))
        errors = np.array(
            [
                [
                    held_out_error(fitted(s, stats, train), test, held)
                    for train, test, stats, held in folds
                ]
                for s in candidates
            ]
        )
        mean = errors.mean(axis=1)
        sem = (
            errors.std(axis=1, ddof=1) / np.sqrt(errors.shape[1])
            if errors.shape[1] > 1
            else np.zeros(len(candidates))
        )
        scores = pd.DataFrame(
            {
                "penalty": [c[0] for c in candidates],
                "smoothness": [c[1] for c in candidates],
                metric: mean,
                "sem": sem,
            }
        )
        chosen = candidates[int(np.argmin(mean))]
    else:
        chosen = candidates[0]
    regressor = fitted(chosen, total)
    boot: dict[tuple[str, str], list] = {key: [] for key in regressor.kernel_coef_}
    rng = random_generator(seed)
    grams = np.stack([s.gram for s in group_stats])
    crosses = np.stack([s.cross for s in group_stats])
    yys = np.array([s.yy for s in group_stats])
    sizes = np.array([s.weight for s in group_stats])
    for _ in range(n_bootstrap):
        counts = np.bincount(
            rng.integers(0, len(labels), len(labels)), minlength=len(labels)
        ).astype(float)
        stats = _Stats(
            np.tensordot(counts, grams, 1),
            counts @ crosses,
            float(counts @ yys),
            float(counts @ sizes),
        )
        row_weights = counts[codes]
        used = np.flatnonzero(row_weights > 0)
        replica = fitted(chosen, stats, used, row_weights[used])
        for key, value in replica.kernel_coef_.items():
            boot[key].append(value)
    bootstrap = {
        key: np.array(v, dtype=float).reshape(len(v), len(regressor.kernel_coef_[key]))
        for key, v in boot.items()
    }
    return KernelFit(kernels, regressor, columns, scores, bootstrap, float(confidence))


def _penalty_candidates(smoothness: Any, penalty: Any) -> list[tuple[str, float]]:
    """The (penalty, strength) pairs that the cross-validation of :func:`fit_kernels` compares."""
    if isinstance(smoothness, Mapping):
        spec = dict(smoothness)
    else:
        penalties = [penalty] if isinstance(penalty, str) else list(penalty)
        if not penalties:
            raise ValueError(
                f"penalty must be one of {PENALTIES} or a non-empty sequence, got {penalty!r}"
            )
        spec = {p: smoothness for p in penalties}
    candidates = []
    for name, values in spec.items():
        one_of(PENALTIES)(name, "penalty")
        values = [values] if np.ndim(values) == 0 else list(values)
        if not values:
            raise ValueError(
                f"smoothness must be a number or a non-empty sequence of numbers, got {values!r} "
                f"for the penalty {name!r}"
            )
        candidates += [(name, non_negative_number(v, "smoothness")) for v in values]
    if not candidates:
        raise ValueError("smoothness must name at least one penalty and strength")
    return candidates


def heldout_rmse(estimator: Any, design: DesignMatrix) -> float:
    """Root-mean-square error of a fitted estimator on a design's rows: ``y - X c``.

    ``estimator`` is a :class:`KernelRegression` or any regressor of :mod:`forcefit.regressors`
    (``predict(X)``) fitted on designs of the same library (held-out instances, say), or the
    coefficients of the design's columns.
    """
    if hasattr(estimator, "predict"):
        prediction = estimator.predict(design.X)
    else:
        coef = np.asarray(estimator, dtype=float)
        if coef.shape != (design.X.shape[1],):
            raise ValueError(
                f"estimator must be fitted or {design.X.shape[1]} coefficients, got shape {coef.shape}"
            )
        prediction = design.X @ coef
    residual = design.y - prediction
    return float(np.sqrt(np.mean(residual**2)))


__all__ = [
    "BASES",
    "KINDS",
    "PENALTIES",
    "Kernel",
    "KernelColumn",
    "KernelFit",
    "KernelRegression",
    "basis_matrix",
    "basis_size",
    "check_knots",
    "constraint_grid",
    "difference_matrix",
    "fit_kernels",
    "heldout_rmse",
    "kernel_library",
    "kernel_zones",
    "plot_kernels",
]
