"""Time-varying non-negative coefficients: ``c_t >= 0`` with a total-variation or smoothness penalty.

:class:`TimeVaryingCoefficients` fits one coefficient vector per time step (frame) of a design,
coupled by a penalty on the steps between them, so that a change in behaviour during an
instance shows as a jump (total variation) or a slope (squared differences). The problem is
compressed per time step and handed to CLARABEL as a sparse conic program
(``method="clarabel"``) or written in cvxpy (``method="cvxpy"``); the penalty weight is chosen
by cross-validation over contiguous blocks of time unless it is given. Validation, CLARABEL's
settings and :class:`~forcefit.regressors.engine.SolverError` come from
:mod:`forcefit.regressors.engine`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import clarabel
import cvxpy as cp
import numpy as np
import scipy.sparse as sparse
from joblib import Parallel, delayed
from sklearn.base import BaseEstimator, RegressorMixin
from sklearn.utils.validation import check_is_fitted, validate_data

from forcefit._typing import FloatArray, IntArray
from forcefit.regressors.engine import (
    _ACTIVE_SET_MAX_ITER,
    SolverError,
    _check_solver_settings,
    _fit_data,
    _nnls,
    _solution,
    _zero_column_error,
    clarabel_options,
    solve_clarabel,
)
from forcefit.validation import (
    integer,
    is_integer,
    non_negative_number,
    nonzero_int,
    one_of,
    optional,
    positive_int,
)

__all__ = ["TimeVaryingCoefficients"]

Penalty = Literal["tv", "l2"]
TimeMethod = Literal["clarabel", "cvxpy"]
Selection = Literal["1se", "min"]

PENALTIES: tuple[str, ...] = ("tv", "l2")
TIME_METHODS: tuple[str, ...] = ("clarabel", "cvxpy")
SELECTIONS: tuple[str, ...] = ("1se", "min")

#: points of the default cross-validation grid of penalty weights
_N_ALPHAS = 8
#: the default total-variation grid spans this many decades below alpha_max
_TV_DECADES = 3.0
#: longest default cross-validation block (time steps)
_CV_MAX_BLOCK = 30
#: CLARABEL settings of the first, fast attempt of each form (see _ClarabelTimeProblem)
_FAST_SETTINGS = {
    "tv-dual": {"iterative_refinement_enable": False, "equilibrate_enable": False},
    "banded": {"iterative_refinement_enable": False},
    "split": {"iterative_refinement_enable": False},
}


def _check_time(time: Any, n_rows: int, what: str = "time") -> IntArray:
    """The integer time index of every row, ``arange(n_rows)`` when not given."""
    if time is None:
        return np.arange(n_rows, dtype=np.int64)
    values = np.asarray(time)
    if values.shape != (n_rows,):
        raise ValueError(f"{what} must have shape ({n_rows},) to match X, got {values.shape}")
    if values.dtype.kind in "iu":
        return values.astype(np.int64, copy=False)
    if values.dtype.kind != "f":
        raise ValueError(
            f"{what} must hold integer frame indices, got an array of dtype {values.dtype}"
        )
    if not np.isfinite(values).all():
        count = int((~np.isfinite(values)).sum())
        raise ValueError(f"{what} contains NaN or infinity ({count} of {n_rows} rows)")
    whole = np.round(values)
    if not np.array_equal(whole, values):
        first = float(values[np.flatnonzero(whole != values)[0]])
        raise ValueError(f"{what} must hold integer frame indices, got {first!r}")
    return whole.astype(np.int64)


@dataclass(frozen=True)
class _TimeData:
    """A time-varying least-squares problem compressed per time step.

    ``sum_r w_r (y_r - X_r c_{t(r)})^2 = ||rows_i . c_{time_i} - target_i||^2 + rss0``, with at
    most ``n_terms`` compressed rows per time step.
    """

    rows: FloatArray  # (n_compressed, K)
    target: FloatArray  # (n_compressed,)
    row_time: IntArray  # (n_compressed,): index into the time grid
    grid: IntArray  # (n_times,): the sorted time steps that are variables
    rss0: float  # residual that no coefficients can explain

    @property
    def n_times(self) -> int:
        return int(self.grid.shape[0])

    @property
    def n_terms(self) -> int:
        return int(self.rows.shape[1])

    @property
    def gaps(self) -> FloatArray:
        return np.diff(self.grid).astype(np.float64)


def _compress_in_time(
    X: FloatArray, y: FloatArray, w: FloatArray | None, time: IntArray
) -> _TimeData:
    """Weight the rows and QR-compress every time step that has more rows than terms.

    Time steps with at most K rows keep their (weighted) rows; the others are reduced to the
    K x K triangular factor of ``[X_t y_t]`` (one batched Householder QR per distinct row count)
    and the remainder that enters ``rss0``. Every time of ``time`` is a time step of the grid,
    also when its rows have zero weight (its coefficients are then the penalty's interpolation).
    """
    K = X.shape[1]
    grid, index = np.unique(time, return_inverse=True)
    if w is not None:
        keep = w > 0
        root = np.sqrt(w[keep])
        X, y, index = X[keep] * root[:, None], y[keep] * root, index[keep]
    counts = np.bincount(index, minlength=grid.shape[0])
    big = counts > K
    if not big.any():
        order = np.argsort(index, kind="stable")
        return _TimeData(
            np.ascontiguousarray(X[order]), y[order], index[order].astype(np.intp), grid, 0.0
        )
    small_rows = ~big[index]
    parts_rows = [X[small_rows]]
    parts_target = [y[small_rows]]
    parts_time = [index[small_rows]]
    rss0 = 0.0
    order = np.argsort(index, kind="stable")
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    augmented = np.concatenate([X, y[:, None]], axis=1)
    for n in np.unique(counts[big]):
        frames = np.flatnonzero(counts == n)
        gather = order[starts[frames][:, None] + np.arange(n)]  # (F, n)
        upper = np.linalg.qr(augmented[gather], mode="r")  # (F, K + 1, K + 1)
        parts_rows.append(upper[:, :K, :K].reshape(-1, K))
        parts_target.append(upper[:, :K, K].reshape(-1))
        parts_time.append(np.repeat(frames, K))
        rss0 += float(np.sum(upper[:, K, K] ** 2))
    rows = np.concatenate(parts_rows)
    target = np.concatenate(parts_target)
    row_time = np.concatenate(parts_time)
    order = np.argsort(row_time, kind="stable")
    return _TimeData(
        np.ascontiguousarray(rows[order]),
        target[order],
        row_time[order].astype(np.intp),
        grid,
        rss0,
    )


def _block_rows(data: _TimeData) -> sparse.csr_matrix:
    """The compressed rows as one sparse block-diagonal matrix of shape (n_compressed, T K)."""
    n, K = data.rows.shape
    indices = (data.row_time[:, None] * K + np.arange(K)).ravel()
    indptr = np.arange(0, n * K + 1, K)
    return sparse.csr_matrix((data.rows.ravel(), indices, indptr), shape=(n, data.n_times * K))


def _gram(data: _TimeData) -> tuple[FloatArray, FloatArray]:
    """Per time step ``G_t = X_t^T X_t`` of shape (T, K, K) and ``b_t = X_t^T y_t`` (T, K)."""
    n, K = data.rows.shape
    T = data.n_times
    member = sparse.csr_matrix((np.ones(n), (data.row_time, np.arange(n))), shape=(T, n))
    outer = (data.rows[:, :, None] * data.rows[:, None, :]).reshape(n, K * K)
    gram = np.asarray(member @ outer).reshape(T, K, K)
    linear = np.asarray(member @ (data.rows * data.target[:, None]))
    return gram, linear


def _difference(n_times: int, n_terms: int, weights: FloatArray | None = None) -> sparse.csr_matrix:
    """``(D c)_{t k} = weights_t (c_{t+1, k} - c_{t, k})`` of shape ((T - 1) K, T K), c row-major."""
    m = (n_times - 1) * n_terms
    i = np.arange(m)
    w = np.ones(m) if weights is None else np.repeat(weights, n_terms)
    rows = np.concatenate([i, i])
    cols = np.concatenate([i + n_terms, i])
    values = np.concatenate([w, -w])
    return sparse.csr_matrix((values, (rows, cols)), shape=(m, n_times * n_terms))


def _penalty_value(coef: FloatArray, penalty: str, alpha: float, gaps: FloatArray) -> float:
    step = np.diff(coef, axis=0)
    if penalty == "tv":
        return float(alpha * np.abs(step).sum())
    return float(0.5 * alpha * np.sum(step**2 / gaps[:, None]))


def _time_objective(data: _TimeData, coef: FloatArray, penalty: str, alpha: float) -> float:
    """``(1/2) sum_r w_r r_r^2`` plus the penalty, at ``coef`` of shape (T, K)."""
    fitted = np.einsum("ik,ik->i", data.rows, coef[data.row_time])
    loss = 0.5 * (float(np.sum((data.target - fitted) ** 2)) + data.rss0)
    return loss + _penalty_value(coef, penalty, alpha, data.gaps)


def _interpolate(grid: IntArray, coef: FloatArray, at: Any) -> FloatArray:
    """Coefficients at times ``at`` (n,): linear between time steps, constant beyond the ends."""
    at = np.asarray(at, dtype=np.float64)
    if grid.shape[0] == 1:
        return np.repeat(coef, at.shape[0], axis=0)
    i = np.clip(np.searchsorted(grid, at, side="right") - 1, 0, grid.shape[0] - 2)
    left = grid[i].astype(np.float64)
    frac = np.clip((at - left) / (grid[i + 1] - left), 0.0, 1.0)[:, None]
    return (1.0 - frac) * coef[i] + frac * coef[i + 1]


def _clarabel_settings(tol: float, options: Mapping[str, Any]) -> Any:
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    for key, value in clarabel_options(tol, options).items():
        if not hasattr(settings, key):
            raise ValueError(f"solver_options: {key!r} is not a CLARABEL setting")
        try:
            setattr(settings, key, value)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"solver_options[{key!r}] = {value!r} is invalid: {exc}") from exc
    return settings


class _ClarabelTimeProblem:
    """The time-varying fit as a sparse conic program handed to CLARABEL directly.

    Scaling
        The problem is solved in units where every design column and the target have unit
        root-mean-square per time step (``c' = c s / s_y``, the per-term penalty weights
        rescaled to match): an exact change of variables that keeps CLARABEL's tolerances
        meaningful whatever the units of the terms (without it a target in other units left
        the TV dual at ``AlmostSolved`` after 50 iterations in a test).
    ``"tv"``: the dual (fast)
        ``min (1/2) ||lambda||^2 + lambda . z`` over ``lambda`` (one per compressed row) and
        ``mu`` ((T - 1) K), subject to ``R^T lambda - D^T mu >= 0`` and ``|mu| <= alpha w``;
        the coefficients are the multipliers of the first constraint (CLARABEL's ``z``). It is
        the Lagrange dual of the primal below, smaller (no dense K x K block per time step) and
        about 20 % faster here. A penalty weight changes only ``b``, so within the
        cross-validation grid of one fold the first solver is reused by a data update, which
        keeps its symbolic factorisation. CLARABEL has no warm start: every solve runs from
        its default initial point.
    ``"tv"``: the primal (fallback)
        Variables ``c`` (T K, time-major) and ``u`` ((T - 1) K): ``(1/2) c^T G c - b^T c +
        alpha w . u`` with ``G`` block-diagonal (one K x K block per time step) subject to
        ``-u <= D c <= u`` and ``c >= 0``.
    ``"l2"``: banded (fast), then split
        ``P = G + alpha D^T W D`` (W: one over the gaps), a banded QP; its condition number grows
        with alpha and past about ``alpha / kappa = 1e6`` (kappa: the loss's curvature per
        coefficient and frame) CLARABEL ends it in ``AlmostSolved`` or ``InsufficientProgress``.
        The split form, ``v = W^(1/2) D c`` as equality constraints and ``P = diag(G, alpha
        w)``, is larger (about 1.5 times the time) and solves at any alpha.

    The fast forms run without CLARABEL's iterative refinement (a third faster here), the TV
    dual also without its equilibration (the problem is already scaled; the l2 forms take
    fewer iterations with it). CLARABEL
    judges ``Solved`` on the residuals of the returned iterate, so a ``Solved`` is as accurate
    either way. Any other status moves on to the next attempt, with CLARABEL's default
    settings; the status of the last one is reported.
    """

    def __init__(self, data: _TimeData, penalty: str) -> None:
        self.data = data
        self.penalty = penalty
        T, K = data.n_times, data.n_terms
        rows = data.rows
        norm = np.sqrt(np.einsum("ik,ik->k", rows, rows) / T)
        self._scale = np.where(norm > 0, norm, 1.0)
        energy = float(data.target @ data.target + data.rss0) / T
        self._target_scale = np.sqrt(energy) if energy > 0 else 1.0
        self._rows = rows / self._scale
        self._target = data.target / self._target_scale
        # per-term penalty weight in the scaled units, per difference row (t, k)
        if penalty == "tv":
            unit = 1.0 / (self._scale * self._target_scale)
            self._weight = np.tile(unit, T - 1)
        else:
            unit = 1.0 / self._scale**2
            self._weight = np.tile(unit, T - 1) * np.repeat(1.0 / data.gaps, K)
        self.n, self.m = T * K, (T - 1) * K
        self._gram: tuple[IntArray, IntArray, FloatArray, FloatArray] | None = None
        self._forms: dict[str, tuple[sparse.csc_matrix, list]] = {}
        self._reused: tuple[str, Any] | None = None  # (settings key, solver) of the TV dual

    def _gram_entries(self) -> tuple[IntArray, IntArray, FloatArray, FloatArray]:
        """Upper-triangle indices and values of the block-diagonal Gram matrix, and X^T y."""
        if self._gram is None:
            T, K = self.data.n_times, self.data.n_terms
            scaled = _TimeData(self._rows, self._target, self.data.row_time, self.data.grid, 0.0)
            gram, linear = _gram(scaled)
            iu, ju = np.triu_indices(K)
            base = (np.arange(T) * K)[:, None]
            self._gram = (
                (base + iu).ravel(),
                (base + ju).ravel(),
                gram[:, iu, ju].ravel(),
                linear.ravel(),
            )
        return self._gram

    def _constraints(self, form: str) -> tuple[sparse.csc_matrix, list]:
        """``A`` and the cones of a form (they do not depend on alpha)."""
        if form in self._forms:
            return self._forms[form]
        n, m, K = self.n, self.m, self.data.n_terms
        i = np.arange(m)
        ones = np.ones(m)
        if form == "tv-dual":
            # variables [lambda (M), mu (m)]; rows [0, n): -(R^T lambda - D^T mu) <= 0,
            # [n, n + m): mu <= alpha w, [n + m, n + 2m): -mu <= alpha w
            M = self._rows.shape[0]
            block = _block_rows(
                _TimeData(self._rows, self._target, self.data.row_time, self.data.grid, 0.0)
            )
            negative = -block.T.tocoo()
            dt = _difference(self.data.n_times, K).T.tocoo()
            rows = np.concatenate([negative.row, dt.row, n + i, n + m + i])
            cols = np.concatenate([negative.col, M + dt.col, M + i, M + i])
            values = np.concatenate([negative.data, dt.data, ones, -ones])
            A = sparse.csc_matrix((values, (rows, cols)), shape=(n + 2 * m, M + m))
            cones = [clarabel.NonnegativeConeT(n + 2 * m)]
        elif form == "tv":
            # variables [c (n), u (m)]; rows [0, m): D c - u <= 0; [m, 2m): -D c - u <= 0;
            # [2m, 2m + n): -c <= 0
            rows = np.concatenate([i, i, i, m + i, m + i, m + i, 2 * m + np.arange(n)])
            cols = np.concatenate([i + K, i, n + i, i + K, i, n + i, np.arange(n)])
            values = np.concatenate([ones, -ones, -ones, -ones, ones, -ones, -np.ones(n)])
            A = sparse.csc_matrix((values, (rows, cols)), shape=(2 * m + n, n + m))
            cones = [clarabel.NonnegativeConeT(2 * m + n)]
        elif form == "split":
            # variables [c (n), v (m)]; rows [0, m): v - D c = 0; [m, m + n): -c <= 0
            rows = np.concatenate([i, i, i, m + np.arange(n)])
            cols = np.concatenate([n + i, i + K, i, np.arange(n)])
            values = np.concatenate([ones, -ones, ones, -np.ones(n)])
            A = sparse.csc_matrix((values, (rows, cols)), shape=(m + n, n + m))
            cones = ([clarabel.ZeroConeT(m)] if m else []) + [clarabel.NonnegativeConeT(n)]
        else:  # banded: variables c; rows -c <= 0
            A = sparse.csc_matrix((-np.ones(n), (np.arange(n), np.arange(n))), shape=(n, n))
            cones = [clarabel.NonnegativeConeT(n)]
        self._forms[form] = (A, cones)
        return self._forms[form]

    def _objective(
        self, form: str, alpha: float
    ) -> tuple[sparse.csc_matrix, FloatArray, FloatArray]:
        """Upper triangle of ``P``, ``q`` and ``b`` of a form at ``alpha``."""
        n, m, K = self.n, self.m, self.data.n_terms
        weight = alpha * self._weight
        if form == "tv-dual":
            M = self._rows.shape[0]
            P = sparse.csc_matrix((np.ones(M), (np.arange(M), np.arange(M))), shape=(M + m, M + m))
            q = np.concatenate([self._target, np.zeros(m)])
            return P, q, np.concatenate([np.zeros(n), weight, weight])
        rows, cols, values, linear = self._gram_entries()
        q = -linear
        size = n
        b = np.zeros(n)
        if form == "tv":
            size = n + m
            q = np.concatenate([q, weight])
            b = np.zeros(2 * m + n)
        elif form == "split":
            size = n + m
            rows = np.concatenate([rows, n + np.arange(m)])
            cols = np.concatenate([cols, n + np.arange(m)])
            values = np.concatenate([values, weight])
            q = np.concatenate([q, np.zeros(m)])
            b = np.zeros(m + n)
        else:  # banded: alpha D^T W D, the diagonal and first super-diagonal of every term
            diag = np.zeros(n)
            diag[: n - K] += weight
            diag[K:] += weight
            rows = np.concatenate([rows, np.arange(n), np.arange(m)])
            cols = np.concatenate([cols, np.arange(n), np.arange(m) + K])
            values = np.concatenate([values, diag, -weight])
        return sparse.csc_matrix((values, (rows, cols)), shape=(size, size)), q, b

    def _coefficients(self, form: str, solution: Any) -> FloatArray:
        raw = solution.z if form == "tv-dual" else solution.x
        x = np.asarray(raw[: self.n], dtype=np.float64).reshape(self.data.n_times, -1)
        return x * (self._target_scale / self._scale)

    def solve(
        self, alpha: float, tol: float, solver_options: Mapping[str, Any] | None
    ) -> tuple[FloatArray, str, int]:
        user = dict(solver_options or {})

        def fast(form: str) -> dict:
            return {**_FAST_SETTINGS[form], **user}

        if self.penalty == "tv":
            attempts = [("tv-dual", fast("tv-dual")), ("tv", user)]
        else:
            attempts = [("banded", fast("banded")), ("split", fast("split")), ("split", user)]
        status, solution, form = "", None, ""
        for form, options in attempts:
            P, q, b = self._objective(form, alpha)
            A, cones = self._constraints(form)
            key = repr((float(tol), sorted(options.items())))
            if form == "tv-dual" and self._reused is not None and self._reused[0] == key:
                self._reused[1].update(b=b)
                solution = self._reused[1].solve()
                status = str(solution.status)
                if status == "Solved":
                    break
            solver = clarabel.DefaultSolver(P, q, A, b, cones, _clarabel_settings(tol, options))
            solution = solver.solve()
            status = str(solution.status)
            if form == "tv-dual":
                self._reused = (key, solver)
            if status == "Solved":
                break
        T, K = self.data.n_times, self.data.n_terms
        if status != "Solved" or solution is None:
            raise SolverError(
                f"CLARABEL ended with status {status!r} on the time-varying fit ({T} time steps "
                f"x {K} terms, penalty {self.penalty!r}, alpha={alpha:g}; expected 'Solved'); no "
                f"coefficients are returned (tol={tol:g}, solver options {user})"
            )
        coef = _solution(self._coefficients(form, solution), status)
        return np.maximum(coef, 0.0), status, int(solution.iterations)


class _CvxpyTimeProblem:
    """The same fit as one vectorised cvxpy problem (for cross-checking the hand-built one).

    ``(1/2) ||R vec(c) - z||^2`` with the compressed rows as one sparse block-diagonal constant,
    the sparse difference operator applied to ``vec(c)`` without a Python loop over time, and
    the penalty weight a Parameter, so the cross-validation grid reuses one compiled problem.
    """

    def __init__(self, data: _TimeData, penalty: str) -> None:
        self.data = data
        self.penalty = penalty
        T, K = data.n_times, data.n_terms
        self.coef = cp.Variable(T * K, name="coef")
        self.alpha = cp.Parameter(nonneg=True, name="alpha")
        loss = 0.5 * cp.sum_squares(_block_rows(data) @ self.coef - data.target)
        if T < 2:
            objective = loss
        elif penalty == "tv":
            objective = loss + self.alpha * cp.norm1(_difference(T, K) @ self.coef)
        else:
            weights = 1.0 / np.sqrt(data.gaps)
            objective = loss + 0.5 * self.alpha * cp.sum_squares(
                _difference(T, K, weights) @ self.coef
            )
        self.problem = cp.Problem(cp.Minimize(objective), [self.coef >= 0])

    def solve(
        self, alpha: float, tol: float, solver_options: Mapping[str, Any] | None
    ) -> tuple[FloatArray, str, int]:
        self.alpha.value = alpha
        T, K = self.data.n_times, self.data.n_terms
        status = solve_clarabel(
            self.problem,
            tol=tol,
            solver_options=solver_options,
            what=f"the time-varying fit ({T} time steps x {K} terms, penalty {self.penalty!r}, "
            f"alpha={alpha:g})",
        )
        coef = _solution(self.coef.value, status)
        iterations = self.problem.solver_stats.num_iters
        return np.maximum(coef.reshape(T, K), 0.0), status, int(iterations or 0)


def _time_problem(data: _TimeData, penalty: str, method: str):
    if method == "cvxpy":
        return _CvxpyTimeProblem(data, penalty)
    return _ClarabelTimeProblem(data, penalty)


def _tv_alpha_max(data: _TimeData) -> float:
    """A total-variation weight at and above which the fit is constant in time (and NNLS).

    With ``c_bar`` the time-stationary NNLS solution and ``g_t = G_t c_bar - b_t`` its loss
    gradient at time step t, the constant path is optimal when every partial sum
    ``|sum_{s <= t} g_{s k}|`` (t < T - 1) is at most alpha (the subgradient conditions of the
    differences; for a term at zero the multiplier of ``c >= 0`` absorbs the total at the last
    step). This is that largest partial sum.
    """
    if data.n_times < 2:
        return 1.0
    gram, linear = _gram(data)
    c_bar = _stationary_nnls(data)
    gradient = np.einsum("tij,j->ti", gram, c_bar) - linear
    partial = np.cumsum(gradient, axis=0)[:-1]
    value = float(np.abs(partial).max())
    return value if value > 0 else 1.0


def _stationary_nnls(data: _TimeData) -> FloatArray:
    """The time-stationary non-negative least-squares solution of the compressed rows."""
    K = data.n_terms
    augmented = np.zeros((max(data.rows.shape[0], K + 1), K + 1))  # zero rows: same factor
    augmented[: data.rows.shape[0], :K] = data.rows
    augmented[: data.rows.shape[0], K] = data.target
    upper = np.linalg.qr(augmented, mode="r")
    factor = np.ascontiguousarray(np.triu(upper[:K, :K]))
    target = np.ascontiguousarray(upper[:K, K])
    coef, info = _nnls(factor, target, _ACTIVE_SET_MAX_ITER * K + 50)
    if info != 1 or not np.isfinite(coef).all():
        raise SolverError(f"the stationary NNLS did not converge (info={info})")
    return coef


def _l2_alpha_scale(data: _TimeData) -> float:
    """Mean curvature of the loss per coefficient and time step: ``trace(G) / (T K)``."""
    value = float(np.sum(data.rows**2)) / (data.n_times * data.n_terms)
    return value if value > 0 else 1.0


def _default_alphas(data: _TimeData, penalty: str, n_alphas: int) -> FloatArray:
    """The default grid of penalty weights (see :class:`TimeVaryingCoefficients`)."""
    if penalty == "tv":
        return _tv_alpha_max(data) * np.logspace(-_TV_DECADES, 0.0, n_alphas)
    span = max(float(data.grid[-1] - data.grid[0]), 1.0)
    widest = max(span / 4.0, 2.0)  # smoothing over about a quarter of the series
    return _l2_alpha_scale(data) * np.logspace(0.0, 2.0 * np.log10(widest), n_alphas)


def _time_folds(n_times: int, cv: int, block_length: int) -> IntArray:
    """Fold of every time step: blocks of ``block_length`` steps, dealt to the folds in turn."""
    return (np.arange(n_times) // block_length) % cv


def _cv_fold(
    X: FloatArray,
    y: FloatArray,
    w: FloatArray | None,
    time: IntArray,
    held_out: np.ndarray,
    alphas: FloatArray,
    penalty: str,
    method: str,
    tol: float,
    solver_options: Mapping[str, Any] | None,
) -> tuple[FloatArray, float]:
    """Fit on the rows outside ``held_out`` for every alpha; weighted SSE on the held-out rows."""
    train = ~held_out
    wt = None if w is None else w[train]
    data = _compress_in_time(X[train], y[train], wt, time[train])
    problem = _time_problem(data, penalty, method)
    Xh, yh, th = X[held_out], y[held_out], time[held_out]
    wh = np.ones(yh.shape[0]) if w is None else w[held_out]
    sse = np.empty(alphas.shape[0])
    for a, alpha in enumerate(alphas):
        coef, _, _ = problem.solve(float(alpha), tol, solver_options)
        residual = yh - np.einsum("rk,rk->r", Xh, _interpolate(data.grid, coef, th))
        sse[a] = float(np.sum(wh * residual**2))
    return sse, float(wh.sum())


class TimeVaryingCoefficients(RegressorMixin, BaseEstimator):
    """Non-negative coefficients that vary in time, with a smoothness or total-variation penalty.

    For rows r at integer times ``t(r)`` (frames), the coefficients ``c_t >= 0`` of every time
    step minimise

    .. math:: \\frac12 \\sum_r w_r \\big(y_r - X_r c_{t(r)}\\big)^2
              + \\alpha \\sum_t \\mathrm{pen}(c_{t+1} - c_t),

    with ``pen`` the total variation ``sum_k |c_{t+1,k} - c_{t,k}|`` (``penalty="tv"``: a
    fused lasso whose solutions are piecewise constant, so change points show) or half the
    squared differences over the gap, ``sum_k (c_{t+1,k} - c_{t,k})^2 / (2 (t_{next} - t))``
    (``penalty="l2"``: a smooth path). The variables are the time steps that have rows; a frame
    between them has no data, and eliminating it from the full frame-by-frame problem gives
    exactly these penalties (squared differences add like springs in series, absolute ones along
    any monotone path), so :meth:`predict` interpolates linearly between time steps, which is
    the minimiser of the ``"l2"`` problem on every frame and one of the minimisers of the
    ``"tv"`` problem; before the first and after the last time step the coefficients are
    constant. The penalty is in coefficient units: scale design columns comparably when terms
    are to be penalised alike.

    Parameters
    ----------
    penalty : {"tv", "l2"}, default="tv"
    alpha : float, optional
        Penalty weight (>= 0). When None it is chosen by cross-validation over time blocks.
    alphas : int or array-like of float, optional
        The cross-validation grid, or its number of points (8 by default). The default grid is
        log-spaced: for ``"tv"`` over three decades up to ``alpha_max``, the weight from which
        on the fit is the constant, time-stationary NNLS solution; for ``"l2"`` from the mean
        curvature of the loss per coefficient and frame ``kappa = trace(X^T W X) / (T K)``
        (smoothing over about one frame) to ``kappa (span / 4)^2`` (over a quarter of the series).
    cv : int, default=5
        Number of folds (>= 2). The sorted time steps are cut into contiguous blocks of
        ``cv_block_length`` steps and the blocks are dealt to the folds in turn (block b goes
        to fold ``b % cv``); each fold fits the rows of the other folds (the penalty bridges the
        held-out blocks) and scores the weighted mean squared error of its held-out rows.
    selection : {"1se", "min"}, default="1se"
        Which alpha of the grid is chosen: ``"min"``, the lowest mean held-out error over the
        folds (as :class:`sklearn.linear_model.LassoCV`); ``"1se"``, the largest alpha whose
        mean error is within one standard error (standard deviation over the folds over
        sqrt(cv)) of that minimum, the simplest path the data cannot tell apart from the best.
    cv_block_length : int, optional
        Time steps per block; by default ``n_times // (4 cv)`` (four blocks per fold), at least
        1 and at most 30 (1 s at 30 fps). Blocks should be longer than the correlation time of
        the noise: tracking noise smoothed by a low-pass filter is correlated over several
        frames, and blocks much shorter than that let the cross-validation prefer too small a
        weight. Much longer blocks only ask the fit to bridge gaps longer than the changes one
        wants to see.
    method : {"clarabel", "cvxpy"}, default="clarabel"
        ``"clarabel"``: the problem built as sparse matrices with scipy and handed to CLARABEL
        directly, the fast path: for ``"tv"`` its Lagrange dual (a QP with one variable per
        compressed row and per coefficient difference, the coefficients being its
        multipliers), for ``"l2"`` the banded QP in the coefficients (see
        ``_ClarabelTimeProblem`` for the forms and the fallbacks). ``"cvxpy"``: the primal
        problem written in cvxpy (vectorised, sparse, no loop over time), for cross-checking.
        Both solve to ``tol``; where the optimum is unique they agree to about ``sqrt(tol)``
        in the coefficients and ``tol`` in the objective.
    tol : float, default=1e-9
        CLARABEL's gap and feasibility tolerances.
    solver_options : dict, optional
        Further CLARABEL settings (``max_iter``, ``time_limit``, ...).
    n_jobs : int, optional
        Folds of the cross-validation in parallel (joblib processes); None is 1.

    Attributes
    ----------
    coef_ : ndarray of shape (n_times, n_features_in_)
        Non-negative coefficients of every time step in ``times_``.
    times_ : ndarray of int, shape (n_times,)
        The sorted distinct times of the rows.
    alpha_ : float
        The penalty weight used (chosen or given).
    alphas_ : ndarray of shape (n_alphas,) or None
        The cross-validation grid (None when ``alpha`` was given).
    cv_results_ : dict or None
        ``"alphas"`` (n_alphas,), ``"test_mse"`` (n_alphas, cv) held-out weighted mean squared
        error per fold, ``"mean_test_mse"``, ``"std_test_mse"``, ``"stderr_test_mse"``
        (n_alphas,), ``"best_index"`` the chosen grid point, ``"fold"`` (n_times,) the fold of
        every time step; None when ``alpha`` was given.
    objective_ : float
        The objective above at ``coef_``.
    status_ : str
        ``"optimal"`` (anything else raises :class:`SolverError`).
    solver_status_ : str
        CLARABEL's status (``"Solved"``) on the clarabel path, cvxpy's on the cvxpy path.
    n_iter_ : int
        Interior-point iterations of the final fit.
    n_features_in_ : int
    feature_names_in_ : ndarray of str
        Only when fitted on a DataFrame with string column names.

    Notes
    -----
    Cross-validation costs one fit per fold and alpha (5 x 8 by default); within a fold the TV
    solves reuse one CLARABEL solver. ``python -m studies.time_varying --benchmark`` times one
    fit of either path.

    Uniqueness: with ``alpha = 0``, or rows that do not determine the coefficients even with
    the penalty's coupling (fewer rows than terms in total, collinear columns), the minimiser
    is not unique and CLARABEL returns a point inside the optimal set, not the minimum-norm
    one; compare such fits by their objective or predictions.

    Accuracy: the total-variation optimum is degenerate where a jump is about to appear or
    vanish (a subgradient on its bound, as at ``alpha_max``); there the interior point places
    the coefficients to about ``sqrt(tol)`` (1e-5 at the default) while the objective is
    within ``tol``. Pass a smaller ``tol`` (1e-11 gives about 1e-8) when the coefficients
    themselves must agree that closely.

    The estimator follows scikit-learn's conventions; ``time`` is an extra argument of
    ``fit``, ``predict`` and ``score``. Without it every row is its own time step (row i at time
    i), so repeating a row is not the same as doubling its weight (the copy becomes a new time
    step) and reordering or subsetting the rows moves them in time; scikit-learn's checks of
    sample-weight equivalence and of sample order and subset invariance fail for that reason.

    Examples
    --------
    >>> import numpy as np
    >>> from forcefit.regressors import TimeVaryingCoefficients
    >>> rng = np.random.default_rng(0)
    >>> time = np.repeat(np.arange(200), 2)
    >>> X = rng.normal(size=(400, 2))
    >>> truth = np.where(time[:, None] < 120, [1.0, 0.5], [1.0, 1.5])
    >>> y = np.sum(X * truth, axis=1) + 0.1 * rng.normal(size=400)
    >>> model = TimeVaryingCoefficients(alpha=2.0).fit(X, y, time=time)
    >>> model.change_points(max_points=1)
    array([120])
    """

    def __init__(
        self,
        penalty: Penalty = "tv",
        alpha: float | None = None,
        *,
        alphas: int | Sequence[float] | None = None,
        cv: int = 5,
        cv_block_length: int | None = None,
        selection: Selection = "1se",
        method: TimeMethod = "clarabel",
        tol: float = 1e-9,
        solver_options: dict | None = None,
        n_jobs: int | None = None,
    ) -> None:
        self.penalty = penalty
        self.alpha = alpha
        self.alphas = alphas
        self.cv = cv
        self.cv_block_length = cv_block_length
        self.selection = selection
        self.method = method
        self.tol = tol
        self.solver_options = solver_options
        self.n_jobs = n_jobs

    def _check_hyperparameters(self) -> None:
        one_of(PENALTIES)(self.penalty, "penalty")
        one_of(TIME_METHODS)(self.method, "method")
        optional(non_negative_number)(self.alpha, "alpha")
        _check_solver_settings(self.tol, self.solver_options)
        one_of(SELECTIONS)(self.selection, "selection")
        integer(2)(self.cv, "cv")
        optional(positive_int)(self.cv_block_length, "cv_block_length")
        optional(nonzero_int)(self.n_jobs, "n_jobs")

    def _grid(self, data: _TimeData) -> FloatArray:
        alphas = self.alphas
        if alphas is None or is_integer(alphas):
            n_alphas = _N_ALPHAS if alphas is None else int(alphas)
            if n_alphas < 1:
                raise ValueError(f"alphas must be a positive integer or a grid, got {alphas!r}")
            return _default_alphas(data, self.penalty, n_alphas)
        grid = np.asarray(alphas, dtype=np.float64)
        if grid.ndim != 1 or grid.shape[0] == 0:
            raise ValueError(
                f"alphas must be a positive integer or a 1-d grid of weights, got shape "
                f"{grid.shape}"
            )
        if not np.isfinite(grid).all() or (grid < 0).any():
            raise ValueError("alphas must be finite and non-negative")
        return grid

    def fit(self, X, y, time=None, sample_weight=None) -> TimeVaryingCoefficients:
        """Fit the coefficient path (choosing alpha by cross-validation when it is None).

        Parameters
        ----------
        X : array-like of shape (n_rows, n_features)
            Design matrix (a DataFrame's column names become ``feature_names_in_``).
        y : array-like of shape (n_rows,)
        time : array-like of int, shape (n_rows,), optional
            Time step (frame) of every row; rows of the same time share its coefficients
            (``DesignMatrix.frame`` for one individual in one instance). By default row i is
            time step i.
        sample_weight : array-like of shape (n_rows,), optional
            Non-negative row weights (an integer weight is the same as repeating the row at its
            time).

        Returns
        -------
        self

        Raises
        ------
        ValueError
            Bad input, times or hyper-parameters; a design column that is identically zero;
            fewer time steps than the cross-validation needs.
        SolverError
            CLARABEL did not solve a fit (the message has its status).
        """
        X, y, w, names = _fit_data(self, X, y, sample_weight)
        time = _check_time(time, X.shape[0])
        positive = slice(None) if w is None else w > 0
        zero = ~(X[positive] != 0).any(axis=0)
        if zero.any():
            raise _zero_column_error(names, int(np.flatnonzero(zero)[0]), "")
        data = _compress_in_time(X, y, w, time)
        if self.alpha is None:
            alpha, self.alphas_, self.cv_results_ = self._cross_validate(X, y, w, time, data)
        else:
            alpha, self.alphas_, self.cv_results_ = float(self.alpha), None, None
        coef, status, iterations = _time_problem(data, self.penalty, self.method).solve(
            alpha, float(self.tol), self.solver_options
        )
        self.coef_ = coef
        self.times_ = data.grid
        self.alpha_ = alpha
        self.objective_ = _time_objective(data, coef, self.penalty, alpha)
        self.status_ = "optimal"
        self.solver_status_ = status
        self.n_iter_ = iterations
        return self

    def _cross_validate(
        self, X: FloatArray, y: FloatArray, w: FloatArray | None, time: IntArray, data: _TimeData
    ) -> tuple[float, FloatArray, dict[str, Any]]:
        cv = int(self.cv)
        T = data.n_times
        if T < cv:
            raise ValueError(
                f"cross-validation over cv={cv} time blocks needs at least {cv} time steps, got "
                f"{T} (pass alpha to fit without cross-validation)"
            )
        if self.cv_block_length is None:
            block = min(max(1, T // (4 * cv)), _CV_MAX_BLOCK)
        else:
            block = int(self.cv_block_length)
        if -(-T // block) < cv:
            raise ValueError(
                f"cv_block_length={block} cuts {T} time steps into {-(-T // block)} blocks, "
                f"fewer than cv={cv}"
            )
        grid = self._grid(data)
        fold = _time_folds(T, cv, block)
        row_fold = fold[np.searchsorted(data.grid, time)]
        tasks = [
            delayed(_cv_fold)(
                X,
                y,
                w,
                time,
                row_fold == f,
                grid,
                self.penalty,
                self.method,
                float(self.tol),
                self.solver_options,
            )
            for f in range(cv)
        ]
        n_jobs = 1 if self.n_jobs is None else int(self.n_jobs)
        if n_jobs == 1:
            results = [task[0](*task[1], **task[2]) for task in tasks]
        else:
            results = Parallel(n_jobs=n_jobs)(tasks)
        sse = np.stack([r[0] for r in results], axis=1)  # (n_alphas, cv)
        weight = np.array([r[1] for r in results])
        scored = weight > 0
        mse = np.full_like(sse, np.nan)
        mse[:, scored] = sse[:, scored] / weight[scored]
        mean = mse[:, scored].mean(axis=1)
        std = mse[:, scored].std(axis=1)
        best = int(np.argmin(mean))
        stderr = std / np.sqrt(int(scored.sum()))
        if self.selection == "1se":
            within = np.flatnonzero(mean <= mean[best] + stderr[best])
            best = int(within[np.argmax(grid[within])])
        results_dict = {
            "alphas": grid.copy(),
            "test_mse": mse,
            "mean_test_mse": mean,
            "std_test_mse": std,
            "stderr_test_mse": stderr,
            "best_index": best,
            "fold": fold,
        }
        return float(grid[best]), grid, results_dict

    def coef_at(self, time) -> FloatArray:
        """Coefficients at any times: linear between fitted time steps, constant beyond them.

        Parameters
        ----------
        time : array-like of int, shape (n,)

        Returns
        -------
        ndarray of shape (n, n_features_in_)
        """
        check_is_fitted(self, ("coef_", "times_"))
        time = np.asarray(time)
        if time.ndim != 1:
            raise ValueError(f"time must have shape (n,), got {time.shape}")
        return _interpolate(self.times_, self.coef_, _check_time(time, time.shape[0]))

    def predict(self, X, time=None) -> FloatArray:
        """Predict ``X_r . c_{t(r)}`` with the coefficients at every row's time.

        Parameters
        ----------
        X : array-like of shape (n_rows, n_features_in_)
        time : array-like of int, shape (n_rows,), optional
            Times of the rows (row i at time i by default, as in :meth:`fit`); times between
            or beyond the fitted ones use the interpolated coefficients (:meth:`coef_at`).

        Returns
        -------
        ndarray of shape (n_rows,)
        """
        check_is_fitted(self, ("coef_", "times_"))
        X = validate_data(self, X, dtype=np.float64, reset=False)
        time = _check_time(time, X.shape[0])
        return np.einsum("rk,rk->r", X, _interpolate(self.times_, self.coef_, time))

    def score(self, X, y, time=None, sample_weight=None) -> float:
        """R^2 of :meth:`predict` with the rows' times.

        Parameters
        ----------
        X : array-like of shape (n_rows, n_features_in_)
        y : array-like of shape (n_rows,)
        time : array-like of int, shape (n_rows,), optional
        sample_weight : array-like of shape (n_rows,), optional

        Returns
        -------
        float
        """
        from sklearn.metrics import r2_score

        return float(r2_score(y, self.predict(X, time), sample_weight=sample_weight))

    def change_points(
        self, threshold: float | None = None, max_points: int | None = None
    ) -> IntArray:
        """Times at which the coefficients jump (the first time step of the new level).

        Consecutive time steps that all change are one change (a jump the solver split over
        neighbouring steps); its size is the largest net change of a term across them, and its
        time is that of its largest single step. Meant for ``penalty="tv"``, whose solution is
        piecewise constant; on an ``"l2"`` path every step changes a little.

        Parameters
        ----------
        threshold : float, optional
            Smallest size (coefficient units) of a change to report; by default
            ``1e-3 * max(coef_)``, above the solver's round-off.
        max_points : int, optional
            Report at most this many, the largest.

        Returns
        -------
        ndarray of int, shape (n_changes,)
            In increasing order.
        """
        check_is_fitted(self, ("coef_", "times_"))
        optional(positive_int)(max_points, "max_points")
        scale = float(np.max(self.coef_)) if self.coef_.size else 0.0
        if threshold is None:
            threshold = 1e-3 * scale
        else:
            non_negative_number(threshold, "threshold")
        if self.coef_.shape[0] < 2:
            return np.zeros(0, dtype=self.times_.dtype)
        step = np.diff(self.coef_, axis=0)  # (T - 1, K)
        noise = 1e-6 * max(scale, np.finfo(np.float64).tiny)
        moving = np.abs(step).max(axis=1) > noise
        edges = np.diff(np.concatenate([[0], moving.astype(np.int8), [0]]))
        starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
        if starts.size == 0:
            return np.zeros(0, dtype=self.times_.dtype)
        total = np.concatenate([np.zeros((1, step.shape[1])), np.cumsum(step, axis=0)])
        size = np.abs(total[stops] - total[starts]).max(axis=1)  # net change over each run
        largest = np.abs(step).max(axis=1)
        inside = np.flatnonzero(moving)
        run = np.searchsorted(starts, inside, side="right") - 1
        order = np.lexsort((-largest[inside], run))  # by run, the largest step first
        first = np.concatenate([[True], run[order][1:] != run[order][:-1]])
        where = inside[order][first]
        keep = size > threshold
        where, size = where[keep], size[keep]
        if max_points is not None and where.size > max_points:
            top = np.argsort(-size, kind="stable")[:max_points]
            where = np.sort(where[top])
        return self.times_[where + 1]
