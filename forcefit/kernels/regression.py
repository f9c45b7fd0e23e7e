"""The kernel regression: :class:`KernelRegression`, non-negative typed columns beside kernel
coefficients with roughness penalties and sign/monotone constraints (cvxpy/CLARABEL).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from sklearn.base import BaseEstimator, RegressorMixin
from sklearn.utils.validation import check_is_fitted

from forcefit._typing import FloatArray
from forcefit.kernels.basis import (
    _MONOTONE,
    _SIGNS,
    _TV_EPS,
    PENALTIES,
    Kernel,
    _check_kernels,
    basis_matrix,
    constraint_grid,
    difference_matrix,
)
from forcefit.validation import non_negative_number, one_of, positive_number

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
