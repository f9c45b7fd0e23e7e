"""The solver engine of the non-negative fits: validation, QR compression, exact and CLARABEL paths.

The estimators of :mod:`forcefit.regressors.linear` and :func:`~forcefit.regressors.solve_many`
solve, per block of rows (one block for ``fit``),

.. math:: \\min_{c \\ge 0} \\; \\|R_b c - z_b\\|^2 + m_b \\cdot c ,

after the steps below; :mod:`forcefit.regressors.time_varying` reuses the validation
(:func:`check_design`), the CLARABEL settings (:func:`clarabel_options`) and the status checks
(:func:`solve_clarabel`, :class:`SolverError`).

How a fit is computed
---------------------
1. **Compression.** Every block of rows is reduced, by one Householder QR of ``[X_b y_b]``
   (LAPACK ``dgeqrf``; centred and weighted first when asked), to its K x K triangular factor
   ``R_b``, the K-vector ``z_b = Q_b^T y_b`` and the residual that no coefficients can explain.
   ``||R_b c - z_b||^2`` differs from ``||X_b c - y_b||^2`` by that constant, so the minimiser is
   the same and the solver's work no longer depends on the number of rows. QR, not the Gram
   matrix, keeps the condition number of the design instead of squaring it.
2. **Penalties** are folded into the factor: an L2 term by a second QR of ``[R_b; sqrt(beta) I]``,
   an L1 term as a linear cost ``m_b . c``. Every estimator then solves, per block,
   ``min ||R_b c - z_b||^2 + m_b . c`` subject to ``c >= 0``.
3. **Solve.** ``method="exact"`` runs an active-set method on each factor: Lawson-Hanson NNLS
   (the compiled kernel of :func:`scipy.optimize.nnls`) without an L1 term, the same algorithm
   with the linear cost otherwise. ``method="cvxpy"`` puts all blocks into ONE cvxpy problem,
   block-diagonal, whose factors are DPP Parameters, so repeated calls with the same number of
   blocks and terms reuse the compiled problem (more than 128 blocks go through it in chunks);
   CLARABEL runs with tolerances ``tol`` (1e-12 by default: its own defaults of 1e-8 can leave
   near-collinear pairs of coefficients visibly off). ``method="auto"`` is exact without an L1
   term (NNLS, ridge, ``l1_ratio=0``) and cvxpy with one.
4. **Polish** (cvxpy path). The interior-point answer gives the active set (the coefficients
   pinned at zero); the unconstrained least-squares problem on the free set is then solved
   directly and accepted when it satisfies the KKT conditions, which makes it the exact optimum.
   Where it does not (near-collinear pairs leave the interior point undecided between the two
   columns), the active-set method continues from the interior-point answer until KKT holds.
   ``polished_`` says whether a block was certified; if not, the interior-point answer stands.

Status and failures
-------------------
A fit returns only coefficients whose status is ``"optimal"``. On the cvxpy path that means
CLARABEL reported ``"optimal"``, or, with polish on, it stopped short of its tolerances
(``"optimal_inaccurate"``: AlmostSolved or InsufficientProgress, which happen near 1e-12 on
ill-conditioned factors) and the polish certified every block by KKT; ``solver_status_`` keeps
CLARABEL's own word. Anything else (an iteration or time limit, a numerical failure, an
uncertified inaccurate answer, an inaccurate answer without polish) raises :class:`SolverError`
with the status. A design column that is identically zero (or constant, with an intercept)
raises a ``ValueError`` naming the column.

Rank deficiency
---------------
With two identical (or exactly collinear) columns, or fewer rows than terms, the problem still
has a minimum but not a unique minimiser (ridge and elastic net with ``l1_ratio < 1`` stay
unique). Both paths return finite, non-negative coefficients that attain the minimum objective
(verified by KKT), never NaN. The exact path returns a basic solution: Lawson-Hanson keeps one
column of a collinear set and leaves the others at zero (with an L1 cost it exchanges columns to
get there). The cvxpy path with polish returns the minimum-norm least-squares solution on the
interior point's free set: identical columns share their weight equally. Near-collinear columns
under an L1 penalty are the same in practice: the split between the two is decided at the level
of rounding, and the two paths may put the weight on different members of the pair with
objectives equal to 1e-10. Compare such fits by their objective or predictions, not by their
coefficients.
"""

from __future__ import annotations

import threading
import warnings
from collections import OrderedDict
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import cvxpy as cp
import numpy as np
import pandas as pd
import scipy.linalg.lapack as lapack
from scipy.linalg import solve_triangular
from scipy.optimize import nnls as _scipy_nnls
from sklearn.utils.validation import validate_data

from forcefit._typing import BoolArray, FloatArray
from forcefit.validation import positive_number

Method = Literal["auto", "exact", "cvxpy"]
ZeroColumns = Literal["raise", "drop"]

METHODS: tuple[str, ...] = ("auto", "exact", "cvxpy")

__all__ = [
    "ManyFitResult",
    "SolverError",
    "check_design",
    "clarabel_options",
    "solve_clarabel",
]


#: a centred column whose norm is below this fraction of its uncentred norm is constant
_CONSTANT_COLUMN_RTOL = 1e-12
#: KKT tolerance, relative to the size of the gradient's ingredients (a few thousand eps)
_KKT_RTOL = 1e4 * np.finfo(np.float64).eps
#: a free column whose QR diagonal is below this fraction of its norm depends on the others
_DEPENDENT_RTOL = 1e-12
#: iterations of the active-set method, per term
_ACTIVE_SET_MAX_ITER = 10
#: blocks per cvxpy problem; more are solved in chunks of this size
_MAX_BLOCKS_PER_PROBLEM = 128


try:  # the compiled Lawson-Hanson kernel behind scipy.optimize.nnls, without its input checks
    from scipy.optimize._slsqplib import nnls as _nnls_kernel
except ImportError:  # pragma: no cover - a SciPy without it: use the public function
    _nnls_kernel = None


def _nnls(A: FloatArray, b: FloatArray, maxiter: int) -> tuple[FloatArray, int]:
    """Lawson-Hanson NNLS of a small C-contiguous float64 system; ``info == 1`` on success.

    Calls the compiled kernel of :func:`scipy.optimize.nnls` directly (its Python wrapper costs
    three times the solve of a 6 x 6 system), falling back to the public function.
    """
    if _nnls_kernel is not None:
        out = _nnls_kernel(A, b, maxiter)
        if isinstance(out, tuple) and len(out) == 3:
            return out[0], int(out[2])
    try:
        return _scipy_nnls(A, b, maxiter=maxiter)[0], 1
    except RuntimeError:
        return np.full(A.shape[1], np.nan), 3


class SolverError(RuntimeError):
    """A convex solver did not reach an optimal solution.

    The message carries the solver's status (``"solver_error"``, ``"user_limit"``,
    ``"optimal_inaccurate"``, ...). No coefficients are returned in that case.
    """


# ----------------------------------------------------------------------------------------------
# validation shared by the estimators, solve_many and the time-varying fit
# ----------------------------------------------------------------------------------------------


def _check_solver_settings(tol: Any, solver_options: Any) -> None:
    """The CLARABEL settings every estimator takes: ``tol > 0`` and a dict of options or None."""
    positive_number(tol, "tol")
    if solver_options is not None and not isinstance(solver_options, Mapping):
        raise ValueError(
            f"solver_options must be a dict of CLARABEL settings or None, got "
            f"{type(solver_options).__name__}"
        )


def _feature_names(n_terms: int, feature_names: Sequence[str] | None) -> tuple[str, ...]:
    if feature_names is None:
        return tuple(f"x{j}" for j in range(n_terms))
    names = tuple(str(name) for name in feature_names)
    if len(names) != n_terms:
        raise ValueError(
            f"feature_names must have one name per design column ({n_terms}), got {len(names)}"
        )
    return names


def _drop_hint(name: str) -> str:
    return f"drop it (library.without({name!r}))"


def check_design(
    X: FloatArray,
    y: FloatArray,
    sample_weight: FloatArray | None = None,
    *,
    feature_names: Sequence[str] | None = None,
    where: str = "",
) -> tuple[FloatArray, FloatArray, FloatArray | None]:
    """Check one design matrix, target and weights, with errors that name what is wrong.

    Parameters
    ----------
    X : array-like of shape (n_rows, n_terms)
        Design matrix (one column per force term).
    y : array-like of shape (n_rows,)
        Target.
    sample_weight : array-like of shape (n_rows,), optional
        Non-negative weights of the rows, not all zero.
    feature_names : sequence of str, optional
        Names of the columns for the messages; ``x0, x1, ...`` by default.
    where : str, optional
        Prefix for the messages (``"blocks[3]: "``).

    Returns
    -------
    X : ndarray of shape (n_rows, n_terms)
    y : ndarray of shape (n_rows,)
    sample_weight : ndarray of shape (n_rows,) or None

    Raises
    ------
    ValueError
        On a wrong shape, NaN or infinity in ``X``, ``y`` or ``sample_weight``, negative weights,
        and a column that is identically zero on the rows of positive weight.
    """
    X = np.asarray(X, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    if X.ndim != 2:
        raise ValueError(f"{where}X must have shape (n_rows, n_terms), got {X.shape}")
    n_rows, n_terms = X.shape
    if n_rows == 0 or n_terms == 0:
        raise ValueError(f"{where}X must have at least one row and one column, got shape {X.shape}")
    if y.ndim == 2 and y.shape[1] == 1:
        y = y[:, 0]
    if y.shape != (n_rows,):
        raise ValueError(f"{where}y must have shape ({n_rows},) to match X, got {y.shape}")
    # a sum is finite when every entry is (the exact check runs only when it is not)
    if not np.isfinite(X.sum()) and not np.isfinite(X).all():
        names = _feature_names(n_terms, feature_names)
        bad = ~np.isfinite(X)
        counts = bad.sum(axis=0)
        j = int(np.flatnonzero(counts)[0])
        if counts[j] == n_rows and np.isnan(X[:, j]).all():
            raise ValueError(
                f"{where}design column {names[j]!r} is all NaN: the term is never defined in "
                f"these data; {_drop_hint(names[j])}"
            )
        listed = ", ".join(
            f"{names[k]!r} ({counts[k]} of {n_rows} rows)" for k in np.flatnonzero(counts)
        )
        raise ValueError(
            f"{where}X contains NaN or infinity in column {listed}; drop or fill those rows "
            "before fitting"
        )
    if not np.isfinite(y.sum()) and not np.isfinite(y).all():
        count = int((~np.isfinite(y)).sum())
        raise ValueError(
            f"{where}y contains NaN or infinity ({count} of {n_rows} rows); drop or fill those "
            "rows before fitting"
        )
    if sample_weight is not None:
        sample_weight = np.asarray(sample_weight, dtype=np.float64)
        if sample_weight.shape != (n_rows,):
            raise ValueError(
                f"{where}sample_weight must have shape ({n_rows},) to match X, got "
                f"{sample_weight.shape}"
            )
        if not np.isfinite(sample_weight).all():
            raise ValueError(f"{where}sample_weight contains NaN or infinity")
        if (sample_weight < 0).any():
            raise ValueError(
                f"{where}sample_weight must be non-negative, got a minimum of {sample_weight.min()}"
            )
        if not (sample_weight > 0).any():
            raise ValueError(f"{where}sample_weight must not be all zero")
    return X, y, sample_weight


def _fit_data(
    estimator: Any, X: Any, y: Any, sample_weight: Any
) -> tuple[FloatArray, FloatArray, FloatArray | None, tuple[str, ...]]:
    """What an estimator's ``fit`` starts with: its hyper-parameters, then its input, checked.

    Calls ``estimator._check_hyperparameters()``, scikit-learn's ``validate_data`` (which sets
    ``n_features_in_``, and ``feature_names_in_`` for a DataFrame) and :func:`check_design`;
    returns ``X``, ``y``, ``sample_weight`` and the column names for the messages.
    """
    estimator._check_hyperparameters()
    X, y = validate_data(estimator, X, y, dtype=np.float64, ensure_all_finite=False, y_numeric=True)
    names = _feature_names(X.shape[1], getattr(estimator, "feature_names_in_", None))
    X, y, sample_weight = check_design(X, y, sample_weight, feature_names=names)
    return X, y, sample_weight, names


def _zero_column_error(names: tuple[str, ...], j: int, where: str) -> ValueError:
    return ValueError(
        f"{where}design column {names[j]!r} is identically zero: the term never acts in these "
        f"data; {_drop_hint(names[j])}"
    )


def _constant_column_error(names: tuple[str, ...], j: int, where: str) -> ValueError:
    return ValueError(
        f"{where}design column {names[j]!r} is constant: with fit_intercept=True it cannot be "
        f"told apart from the intercept; {_drop_hint(names[j])} or fit with fit_intercept=False"
    )


# ----------------------------------------------------------------------------------------------
# CLARABEL through cvxpy
# ----------------------------------------------------------------------------------------------


def clarabel_options(tol: float, solver_options: Mapping[str, Any] | None = None) -> dict:
    """CLARABEL settings for an accurate solve: gap and feasibility tolerances set to ``tol``.

    Parameters
    ----------
    tol : float
        ``tol_gap_abs``, ``tol_gap_rel`` and ``tol_feas``. 1e-12 is accurate and robust on these
        problems; 1e-13 can end in ``InsufficientProgress``.
    solver_options : mapping, optional
        Further CLARABEL settings (``max_iter``, ``time_limit``, ...); they override the above.

    Returns
    -------
    dict
        Keyword arguments for ``cvxpy.Problem.solve``.
    """
    options = {"tol_gap_abs": tol, "tol_gap_rel": tol, "tol_feas": tol}
    if solver_options:
        options.update(solver_options)
    return options


def solve_clarabel(
    problem: cp.Problem,
    *,
    tol: float,
    solver_options: Mapping[str, Any] | None = None,
    what: str = "the problem",
    accept: tuple[str, ...] = ("optimal",),
) -> str:
    """Solve a cvxpy problem with CLARABEL and raise unless its status is accepted.

    Every solve starts cold (``warm_start=False``): cvxpy would otherwise reuse the CLARABEL
    object of the previous solve of the same problem, whose settings (a ``max_iter`` passed
    once, say) carry over, and the answers would depend on what was solved before.

    Parameters
    ----------
    problem : cvxpy.Problem
    tol : float
        Solver tolerance, see :func:`clarabel_options`.
    solver_options : mapping, optional
        Further CLARABEL settings.
    what : str, optional
        Description of the problem for the error message.
    accept : tuple of str, default=("optimal",)
        Statuses that return normally. Add ``"optimal_inaccurate"`` only when the caller
        certifies the solution itself (as the polish of the non-negative fits does).

    Returns
    -------
    str
        The status, one of ``accept``.

    Raises
    ------
    SolverError
        With the solver's status, when it is not accepted.
    """
    options = clarabel_options(tol, solver_options)
    try:
        with warnings.catch_warnings():
            # the status is checked below; cvxpy's warning about it would only repeat it
            warnings.filterwarnings("ignore", message="Solution may be inaccurate")
            problem.solve(solver=cp.CLARABEL, warm_start=False, **options)
    except cp.error.SolverError as exc:
        raise SolverError(
            f"CLARABEL failed on {what}: status 'solver_error' (CLARABEL's InsufficientProgress, "
            f"NumericalError or Unsolved; {exc}); try a looser tol than {tol:g}"
        ) from exc
    status = str(problem.status)
    if status not in accept:
        raise SolverError(
            f"CLARABEL ended with status {status!r} on {what} (expected 'optimal'); no "
            f"coefficients are returned (tol={tol:g}, solver options {dict(options)})"
        )
    return status


def _solution(value: Any, status: str) -> FloatArray:
    """A copy of the solver's solution as float64; :class:`SolverError` if it is missing or not finite."""
    if value is None or not np.isfinite(value).all():
        raise SolverError(
            f"CLARABEL reported status {status!r} but returned no finite coefficients"
        )
    return np.array(value, dtype=np.float64)


class _BlockProblem:
    """``min sum_b ||R_b c_b - z_b||^2 + m_b . c_b`` s.t. ``c_b >= 0``, all blocks at once.

    The block-diagonal factor is held as K Parameters of shape (n_blocks, K), the j-th holding
    column j of every block's factor, so the problem is DPP and compiles once per shape.
    """

    def __init__(self, n_blocks: int, n_terms: int) -> None:
        self.coef = cp.Variable((n_blocks, n_terms), name="coef")
        self.columns = [
            cp.Parameter((n_blocks, n_terms), name=f"factor_column_{j}") for j in range(n_terms)
        ]
        self.target = cp.Parameter((n_blocks, n_terms), name="target")
        self.linear = cp.Parameter((n_blocks, n_terms), nonneg=True, name="linear_cost")
        ones = np.ones((1, n_terms))
        fitted = sum(
            cp.multiply(self.columns[j], self.coef[:, j : j + 1] @ ones) for j in range(n_terms)
        )
        objective = cp.sum_squares(fitted - self.target) + cp.sum(
            cp.multiply(self.linear, self.coef)
        )
        self.problem = cp.Problem(cp.Minimize(objective), [self.coef >= 0])

    def solve(
        self,
        factor: FloatArray,
        target: FloatArray,
        linear: FloatArray,
        tol: float,
        solver_options: Mapping[str, Any] | None,
        accept: tuple[str, ...],
    ) -> tuple[FloatArray, str]:
        for j, column in enumerate(self.columns):
            column.value = factor[:, :, j]
        self.target.value = target
        self.linear.value = linear
        n_blocks, n_terms = target.shape
        status = solve_clarabel(
            self.problem,
            tol=tol,
            solver_options=solver_options,
            what=f"the non-negative fit of {n_blocks} block(s) x {n_terms} terms",
            accept=accept,
        )
        return _solution(self.coef.value, status), status


class _ProblemCache(threading.local):
    def __init__(self) -> None:
        self.problems: OrderedDict[tuple[int, int], _BlockProblem] = OrderedDict()


_CACHE = _ProblemCache()
_CACHE_SIZE = 16


def _block_problem(n_blocks: int, n_terms: int) -> _BlockProblem:
    """The compiled problem for this shape, from a small per-thread LRU cache."""
    key = (n_blocks, n_terms)
    problems = _CACHE.problems
    if key in problems:
        problems.move_to_end(key)
        return problems[key]
    problem = _BlockProblem(n_blocks, n_terms)
    problems[key] = problem
    if len(problems) > _CACHE_SIZE:
        problems.popitem(last=False)
    return problem


# ----------------------------------------------------------------------------------------------
# the compressed problem
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Objective:
    """An estimator's objective in scikit-learn's scaling.

    ``loss_factor * sum_i w_i r_i^2 + l2 * ||c||^2 + l1 * sum(c)``, where ``loss_factor`` is 1
    (``loss="sum"``) or ``1 / (2 sum_i w_i)`` (``loss="mean"``).
    """

    loss: Literal["sum", "mean"] = "sum"
    l2: float = 0.0
    l1: float = 0.0


@dataclass
class _Compressed:
    factor: FloatArray  # (n_blocks, K, K) upper triangular
    target: FloatArray  # (n_blocks, K)
    rss0: FloatArray  # (n_blocks,) residual no coefficients can explain
    n_samples: FloatArray  # (n_blocks,) sum of weights
    x_mean: FloatArray | None  # (n_blocks, K)
    y_mean: FloatArray | None  # (n_blocks,)
    dropped: BoolArray  # (n_blocks, K)


def _compress(
    blocks: list[tuple[FloatArray, FloatArray, FloatArray | None]],
    n_terms: int,
    fit_intercept: bool,
    names: tuple[str, ...],
    zero_columns: ZeroColumns,
    prefix: Any,
) -> _Compressed:
    """QR-compress every block to its K x K factor (one LAPACK call per block)."""
    n_blocks = len(blocks)
    K = n_terms
    n_samples = np.empty(n_blocks)
    x_mean = np.zeros((n_blocks, K)) if fit_intercept else None
    y_mean = np.zeros(n_blocks) if fit_intercept else None
    upper = np.zeros((n_blocks, K + 1, K + 1))  # R of [X y] for every block
    for b, (X, y, w) in enumerate(blocks):
        n = X.shape[0]
        work = np.empty((n, K + 1), order="F")
        if w is None:
            n_samples[b] = n
            if fit_intercept:
                xm = X.mean(axis=0)
                ym = y.mean()
                np.subtract(X, xm, out=work[:, :K])
                np.subtract(y, ym, out=work[:, K])
            else:
                work[:, :K] = X
                work[:, K] = y
        else:
            sw = w.sum()
            n_samples[b] = sw
            root = np.sqrt(w)
            if fit_intercept:
                xm = (w @ X) / sw
                ym = (w @ y) / sw
                np.subtract(X, xm, out=work[:, :K])
                np.subtract(y, ym, out=work[:, K])
                work *= root[:, None]
            else:
                np.multiply(X, root[:, None], out=work[:, :K])
                np.multiply(y, root, out=work[:, K])
        if fit_intercept:
            n_positive = n if w is None else int(np.count_nonzero(w))
            if n_positive < 2:
                raise ValueError(
                    f"{prefix(b)}fit_intercept=True needs at least 2 rows of positive weight, "
                    f"got n_samples={n_positive}"
                )
            x_mean[b] = xm
            y_mean[b] = ym
        qr, _, _, info = lapack.dgeqrf(work, overwrite_a=1)
        if info != 0:
            raise SolverError(f"{prefix(b)}LAPACK dgeqrf failed with info={info}")
        m = min(n, K + 1)
        upper[b, :m] = qr[:m]
    upper = np.triu(upper)
    factor = np.ascontiguousarray(upper[:, :K, :K])
    target = np.ascontiguousarray(upper[:, :K, K])
    rss0 = upper[:, K, K] ** 2
    col_norm2 = np.einsum("bij,bij->bj", factor, factor)
    raw_norm2 = col_norm2.copy()  # squared uncentred weighted column norms
    if fit_intercept:
        raw_norm2 += n_samples[:, None] * x_mean**2
    zero = raw_norm2 == 0.0
    constant = np.zeros_like(zero)
    if fit_intercept:
        constant = ~zero & (col_norm2 <= (_CONSTANT_COLUMN_RTOL**2) * raw_norm2)
    dropped = zero | constant
    if dropped.any():
        if zero_columns == "raise":
            b, j = (int(i) for i in np.argwhere(dropped)[0])
            if zero[b, j]:
                raise _zero_column_error(names, j, prefix(b))
            raise _constant_column_error(names, j, prefix(b))
        factor[:, :, :] = np.where(dropped[:, None, :], 0.0, factor)
    return _Compressed(factor, target, rss0, n_samples, x_mean, y_mean, dropped)


def _canonical(
    comp: _Compressed, objective: _Objective
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Fold the penalties into ``min ||A c - d||^2 + m . c`` per block (A upper triangular)."""
    n_blocks, K, _ = comp.factor.shape
    scale = np.ones(n_blocks) if objective.loss == "sum" else 2.0 * comp.n_samples
    factor, target = comp.factor, comp.target
    if objective.l2 > 0:
        beta = objective.l2 * scale
        stacked = np.zeros((n_blocks, 2 * K, K + 1))
        stacked[:, :K, :K] = factor
        stacked[:, :K, K] = target
        stacked[:, K:, :K] = np.sqrt(beta)[:, None, None] * np.eye(K)
        folded = np.linalg.qr(stacked, mode="r")
        factor = np.triu(folded[:, :K, :K])
        target = folded[:, :K, K]
    linear = np.broadcast_to((objective.l1 * scale)[:, None], (n_blocks, K)).copy()
    return factor, target, linear


def _exact(factor: FloatArray, target: FloatArray, linear: FloatArray) -> FloatArray:
    """Exact active-set solution of every block.

    Without a linear cost this is Lawson-Hanson NNLS (:func:`scipy.optimize.nnls`) on the
    K x K factor; with one, :func:`_active_set`, the same algorithm with the linear term (and
    exchange steps for a rank-deficient factor).
    """
    n_blocks, _, K = factor.shape
    coef = np.empty((n_blocks, K))
    for b in range(n_blocks):
        if linear[b].any():
            coef[b], converged = _active_set(factor[b], target[b], linear[b])
            if not converged:
                raise SolverError(
                    f"the exact active-set solver did not converge on block {b}: status "
                    "'max_iter'; use method='cvxpy'"
                )
            continue
        coef[b], info = _nnls(factor[b], target[b], 50 * K)
        if info != 1:
            raise SolverError(
                f"the exact active-set NNLS failed on block {b}: status 'max_iter' (info={info}); "
                "use method='cvxpy'"
            )
    return coef


def _dual(factor: FloatArray, target: FloatArray, linear: FloatArray, coef: FloatArray):
    """``w = R^T (z - R c) - m / 2``, minus half the gradient, shape (n_blocks, K)."""
    residual = target - np.einsum("bij,bj->bi", factor, coef)
    return np.einsum("bij,bi->bj", factor, residual) - 0.5 * linear


def _kkt_tolerance(factor, target, linear, coef) -> FloatArray:
    """Rounding level of ``w`` per block and term, shape (n_blocks, K).

    ``w_j = R_j^T (z - R c) - m_j / 2`` is computed from terms as large as
    ``|R_j| (|z| + sum_k |c_k| |R_k|) + m_j / 2``; its rounding error is a few eps times that.
    """
    col = np.sqrt(np.einsum("bij,bij->bj", factor, factor))
    size = np.linalg.norm(target, axis=1) + np.einsum("bj,bj->b", np.abs(coef), col)
    return _KKT_RTOL * (col * size[:, None] + 0.5 * np.abs(linear))


def _satisfies_kkt(factor, target, linear, coef) -> BoolArray:
    """Whether ``coef >= 0`` is optimal: ``w_j = 0`` where ``c_j > 0``, ``w_j <= 0`` elsewhere."""
    w = _dual(factor, target, linear, coef)
    tol = _kkt_tolerance(factor, target, linear, coef)
    ok = np.where(coef > 0, np.abs(w) <= tol, w <= tol)
    return (coef >= 0).all(axis=1) & ok.all(axis=1)


def _value(factor, target, linear, coef) -> FloatArray:
    residual = np.einsum("bij,bj->bi", factor, coef) - target
    return np.einsum("bi,bi->b", residual, residual) + np.einsum("bj,bj->b", linear, coef)


def _free_set_solution(R: FloatArray, z: FloatArray, m: FloatArray, free: BoolArray):
    """Minimiser of ``||R_F s - z||^2 + m_F . s`` over the free columns F, or None if dependent."""
    s = np.zeros(R.shape[1])
    if not free.any():
        return s
    A = R[:, free]
    Q, T = np.linalg.qr(A)
    diag = np.abs(np.diag(T))
    if (diag <= _DEPENDENT_RTOL * np.linalg.norm(A, axis=0)).any():
        return None
    rhs = Q.T @ z
    if m[free].any():
        rhs = rhs - 0.5 * solve_triangular(T, m[free], trans="T")
    s[free] = solve_triangular(T, rhs)
    return s


def _exchange(R: FloatArray, x: FloatArray, free: BoolArray, j: int):
    """Bring column ``j``, which depends on the free columns, in by exchange.

    With ``R_j = R_F a`` the direction ``e_j - a`` leaves ``R c`` unchanged and changes the
    linear cost by ``m_j - m_F . a``, which is negative when ``w_j > 0`` (the reason ``j`` was
    picked). Step along it until the first free coefficient with ``a_k > 0`` reaches zero; that
    column leaves, ``j`` enters, and the free set stays independent. Without such a ``k`` (only
    possible through rounding, the linear cost being non-negative) nothing changes.
    """
    a = np.zeros_like(x)
    a[free] = np.linalg.lstsq(R[:, free], R[:, j], rcond=None)[0]
    shrinking = free & (a > 0)
    if not shrinking.any():
        return x, free, False
    ratio = x[shrinking] / a[shrinking]
    step = float(ratio.min())
    hit = np.flatnonzero(shrinking)[np.argmin(ratio)]
    x = np.maximum(x - step * a, 0.0)
    x[j] = step
    x[hit] = 0.0
    free = free.copy()
    free[hit] = False
    free[j] = True
    return x, free, True


def _active_set(
    R: FloatArray, z: FloatArray, m: FloatArray, start: FloatArray | None = None
) -> tuple[FloatArray, bool]:
    """Lawson-Hanson active-set method for ``min ||R c - z||^2 + m . c`` s.t. ``c >= 0``.

    Parameters
    ----------
    R : ndarray of shape (K, K)
    z : ndarray of shape (K,)
    m : ndarray of shape (K,)
        Non-negative linear cost.
    start : ndarray of shape (K,), optional
        A feasible starting point (``>= 0``), such as an interior-point solution; its positive
        entries are the first free set.

    Returns
    -------
    coef : ndarray of shape (K,)
    converged : bool
        Whether the KKT conditions hold at ``coef`` (it is then the exact optimum).
    """
    K = R.shape[1]
    col = np.linalg.norm(R, axis=0)
    x = np.zeros(K) if start is None else np.maximum(start, 0.0)
    free = x > 0
    if _free_set_solution(R, z, m, free) is None:
        x, free = np.zeros(K), np.zeros(K, dtype=bool)
    excluded = np.zeros(K, dtype=bool)  # columns that depend on the free ones
    last = 0  # the column freed last; the start's free set is independent
    for _ in range(_ACTIVE_SET_MAX_ITER * K):
        s = _free_set_solution(R, z, m, free)
        if s is None:  # the column just freed depends on the others
            free[last] = False
            x, free, swapped = _exchange(R, x, free, last)
            excluded[last] = not swapped
            if swapped:
                excluded[:] = False
            continue
        if (s[free] > 0).all():
            x = s
            w = _dual(R[None], z[None], m[None], x[None])[0]
            tol = _kkt_tolerance(R[None], z[None], m[None], x[None])[0]
            candidates = ~free & ~excluded & (w > tol)
            if not candidates.any():
                return x, bool(_satisfies_kkt(R[None], z[None], m[None], x[None])[0])
            last = int(np.argmax(np.where(candidates, w / np.where(col > 0, col, 1.0), -np.inf)))
            free[last] = True
            continue
        # step from x towards s until the first free coefficient reaches zero
        neg = free & (s <= 0)
        ratio = x[neg] / (x[neg] - s[neg])
        step = float(ratio.min())
        x = x + step * (s - x)
        hit = np.flatnonzero(neg)[np.argmin(ratio)]
        x[hit] = 0.0
        free &= x > 0
        x[~free] = 0.0
        excluded[:] = False
    return x, False


def _polish(
    factor: FloatArray, target: FloatArray, linear: FloatArray, coef: FloatArray
) -> tuple[FloatArray, BoolArray]:
    """Make an interior-point solution exact: solve on its free set, certify by KKT.

    The free set is read off the complementary pairs (``c_j`` and ``-w_j``, in commensurable
    units); the least-squares problem on it is solved for all blocks at once. Where that point
    fails the KKT test, the active-set method continues from the interior-point solution.
    Blocks that are still not certified keep the interior-point solution (``accepted`` False).
    """
    start = np.maximum(coef, 0.0)
    col2 = np.einsum("bij,bij->bj", factor, factor)
    w = _dual(factor, target, linear, start)
    free = start * col2 > -w
    masked = factor * free[:, None, :]
    pinv = np.linalg.pinv(masked)  # (n_blocks, K, K); rows of pinned terms are zero
    candidate = np.einsum("bji,bi->bj", pinv, target) - np.einsum(
        "bji,bki,bk->bj", pinv, pinv, 0.5 * linear * free
    )
    candidate = np.where(free, candidate, 0.0)
    tiny = _KKT_RTOL * np.abs(candidate).max(axis=1, keepdims=True)
    nonneg = (candidate >= -tiny).all(axis=1)
    candidate = np.maximum(candidate, 0.0)
    accepted = nonneg & _satisfies_kkt(factor, target, linear, candidate)
    warm = np.where(free, start, 0.0)
    for b in np.flatnonzero(~accepted):
        refined, converged = _active_set(factor[b], target[b], linear[b], warm[b])
        if converged:
            candidate[b], accepted[b] = refined, True
    # KKT makes the candidate optimal; never trade it for a worse objective all the same
    before = _value(factor, target, linear, start)
    after = _value(factor, target, linear, candidate)
    rounding = _KKT_RTOL * np.einsum("bi,bi->b", target, target)
    accepted &= after <= before + 1e-9 * np.abs(before) + rounding
    return np.where(accepted[:, None], candidate, start), accepted


def _solve_in_chunks(factor, target, cost, tol, solver_options, accept):
    """Solve the blocks in problems of at most ``_MAX_BLOCKS_PER_PROBLEM`` blocks.

    cvxpy's compile time grows faster than linearly with the number of blocks (about 0.1 s for
    72, 3.7 s for 1,000), the solve linearly; the blocks are independent, so beyond the limit
    they go through one cached problem in chunks, the last one padded with trivial blocks
    (``R = I``, ``z = -1``: optimum 0, strictly complementary).
    """
    n_blocks, K, _ = factor.shape
    size = _MAX_BLOCKS_PER_PROBLEM
    if n_blocks <= size:
        return _block_problem(n_blocks, K).solve(factor, target, cost, tol, solver_options, accept)
    n_chunks = -(-n_blocks // size)
    pad = n_chunks * size - n_blocks
    factor = np.concatenate([factor, np.broadcast_to(np.eye(K), (pad, K, K))])
    target = np.concatenate([target, -np.ones((pad, K))])
    cost = np.concatenate([cost, np.zeros((pad, K))])
    problem = _block_problem(size, K)
    coef, statuses = [], []
    for i in range(n_chunks):
        part = slice(i * size, (i + 1) * size)
        c, st = problem.solve(factor[part], target[part], cost[part], tol, solver_options, accept)
        coef.append(c)
        statuses.append(st)
    status = cp.OPTIMAL if all(st == cp.OPTIMAL for st in statuses) else cp.OPTIMAL_INACCURATE
    return np.concatenate(coef)[:n_blocks], status


def _cvxpy_path(
    factor: FloatArray,
    target: FloatArray,
    linear: FloatArray,
    tol: float,
    polish: bool,
    solver_options: Mapping[str, Any] | None,
) -> tuple[FloatArray, BoolArray, str]:
    """One CLARABEL problem for all blocks, then the polish.

    An ``optimal_inaccurate`` answer (CLARABEL's AlmostSolved: near 1e-12 it can run out of
    floating-point precision on ill-conditioned factors) is kept only when the polish certifies
    every block by KKT; otherwise, and without polish, it raises :class:`SolverError`.
    """
    n_blocks, K, _ = factor.shape
    # a zero column (a dropped term) gets a unit cost, which pins its coefficient at 0
    cost = np.where(np.einsum("bij,bij->bj", factor, factor) == 0, 1.0, linear)
    if polish:
        # keep CLARABEL's last iterate when it stops short (AlmostSolved, InsufficientProgress;
        # cvxpy reports both as optimal_inaccurate): the polish then has to certify every block
        accept = (cp.OPTIMAL, cp.OPTIMAL_INACCURATE)
        solver_options = {"accept_unknown": True, **(solver_options or {})}
    else:
        accept = (cp.OPTIMAL,)
    coef, status = _solve_in_chunks(factor, target, cost, tol, solver_options, accept)
    if not polish:
        return np.maximum(coef, 0.0), np.zeros(n_blocks, dtype=bool), status
    coef, polished = _polish(factor, target, cost, coef)
    if status != cp.OPTIMAL and not polished.all():
        raise SolverError(
            f"CLARABEL ended with status {status!r} on the non-negative fit of {n_blocks} "
            f"block(s) x {K} terms, and the polish could not certify block(s) "
            f"{np.flatnonzero(~polished).tolist()} as optimal; no coefficients are returned "
            f"(tol={tol:g})"
        )
    return coef, polished, status


@dataclass(frozen=True, eq=False)
class ManyFitResult:
    """Coefficients of many independent non-negative fits (one per block of rows).

    Attributes
    ----------
    coef : ndarray of shape (n_blocks, n_terms)
        Non-negative coefficients, one row per block.
    intercept : ndarray of shape (n_blocks,)
        Intercepts (zeros unless ``fit_intercept=True``).
    status : tuple of str, length n_blocks
        Status of every block's coefficients: always ``"optimal"`` (anything else raises).
    objective : ndarray of shape (n_blocks,)
        Each block's objective at its coefficients, in the estimator's own scaling (for
        NNLS, the weighted residual sum of squares).
    n_samples : ndarray of shape (n_blocks,)
        Rows of every block (sum of its weights when weighted).
    method : {"exact", "cvxpy"}
        The path that computed the coefficients.
    solver_status : str
        What the solver itself reported: ``"optimal"``, or on the cvxpy path
        ``"optimal_inaccurate"`` when CLARABEL stopped at its reduced tolerances and the polish
        then certified every block's coefficients as the exact optimum (by KKT).
    polished : ndarray of bool, shape (n_blocks,)
        cvxpy path: whether the active-set polish was accepted (the coefficients are then the
        exact optimum). Exact path: all True.
    dropped : ndarray of bool, shape (n_blocks, n_terms)
        Terms left out of a block because their column was identically zero (or constant with
        an intercept) in that block (only with ``zero_columns="drop"``); their coefficient is 0.
    feature_names : tuple of str, length n_terms
        Names of the terms.
    """

    coef: FloatArray
    intercept: FloatArray
    status: tuple[str, ...]
    objective: FloatArray
    n_samples: FloatArray
    method: str
    solver_status: str
    polished: BoolArray
    dropped: BoolArray
    feature_names: tuple[str, ...] = field(default=())

    @property
    def n_blocks(self) -> int:
        """Number of blocks."""
        return int(self.coef.shape[0])

    @property
    def n_terms(self) -> int:
        """Number of terms (design columns)."""
        return int(self.coef.shape[1])

    def to_frame(self) -> pd.DataFrame:
        """One row per block: a column per term, then intercept, objective, n_samples, status.

        Returns
        -------
        pandas.DataFrame of shape (n_blocks, n_terms + 4)
        """
        frame = pd.DataFrame(self.coef, columns=list(self.feature_names))
        frame["intercept"] = self.intercept
        frame["objective"] = self.objective
        frame["n_samples"] = self.n_samples
        frame["status"] = list(self.status)
        frame.index.name = "block"
        return frame


def _solve_blocks(
    blocks: list[tuple[FloatArray, FloatArray, FloatArray | None]],
    objective: _Objective,
    *,
    fit_intercept: bool,
    method: str,
    tol: float,
    polish: bool,
    solver_options: Mapping[str, Any] | None,
    names: tuple[str, ...],
    zero_columns: ZeroColumns = "raise",
    prefix: Callable[[int], str] = lambda b: "",
) -> ManyFitResult:
    """Fit one coefficient vector per checked block: compress, fold the penalties, solve.

    ``blocks`` come from :func:`check_design` (or :func:`_check_blocks`); the settings are an
    estimator's (validated by it). ``prefix(b)`` starts the messages about block ``b``.
    """
    n_terms = blocks[0][0].shape[1]
    comp = _compress(blocks, n_terms, fit_intercept, names, zero_columns, prefix)
    factor, target, linear = _canonical(comp, objective)
    has_l1 = bool((linear > 0).any())
    if method == "cvxpy" or (method == "auto" and has_l1):
        coef, polished, solver_status = _cvxpy_path(
            factor, target, linear, tol, polish, solver_options
        )
        used = "cvxpy"
    else:
        coef = _exact(factor, target, linear)
        polished = np.ones(len(blocks), dtype=bool)
        used = "exact"
        solver_status = "optimal"
    coef[comp.dropped] = 0.0
    # objective in the estimator's own scaling, from the unpenalised factor
    residual = np.einsum("bij,bj->bi", comp.factor, coef) - comp.target
    rss = np.einsum("bi,bi->b", residual, residual) + comp.rss0
    loss = rss if objective.loss == "sum" else rss / (2.0 * comp.n_samples)
    value = loss + objective.l2 * np.einsum("bj,bj->b", coef, coef) + objective.l1 * coef.sum(1)
    if fit_intercept:
        intercept = comp.y_mean - np.einsum("bj,bj->b", comp.x_mean, coef)
    else:
        intercept = np.zeros(len(blocks))
    if not (np.isfinite(coef).all() and np.isfinite(intercept).all()):
        raise SolverError(f"the {used} path returned non-finite coefficients")
    return ManyFitResult(
        coef=coef,
        intercept=intercept,
        status=("optimal",) * len(blocks),
        objective=value,
        n_samples=comp.n_samples,
        method=used,
        solver_status=solver_status,
        polished=polished,
        dropped=comp.dropped,
        feature_names=names,
    )


def _check_blocks(
    blocks: Any, feature_names: Sequence[str] | None
) -> tuple[list[tuple[FloatArray, FloatArray, FloatArray | None]], tuple[str, ...]]:
    """The blocks of :func:`~forcefit.regressors.solve_many`, each checked by :func:`check_design`.

    Returns the checked ``(X_b, y_b, sample_weight_b)`` blocks and the names of the terms (from
    ``feature_names``, the columns of a first block that is a DataFrame, or ``x0, x1, ...``).
    """
    if isinstance(blocks, np.ndarray) or not isinstance(blocks, Sequence):
        raise TypeError(
            "blocks must be a sequence of (X, y) or (X, y, sample_weight) tuples, got "
            f"{type(blocks).__name__}"
        )
    if len(blocks) == 0:
        raise ValueError("blocks must hold at least one (X, y[, sample_weight]) block, got 0")
    first = blocks[0][0] if isinstance(blocks[0], tuple | list) and blocks[0] else None
    if feature_names is None and isinstance(first, pd.DataFrame):
        feature_names = [str(c) for c in first.columns]
    checked = []
    n_terms = None
    names: tuple[str, ...] = ()
    for b, block in enumerate(blocks):
        if not isinstance(block, tuple | list) or len(block) not in (2, 3):
            raise ValueError(
                f"blocks[{b}] must be a tuple (X, y) or (X, y, sample_weight), got "
                f"{type(block).__name__}"
                + (f" of length {len(block)}" if isinstance(block, tuple | list) else "")
            )
        X = np.asarray(block[0], dtype=np.float64)
        if X.ndim != 2:
            raise ValueError(f"blocks[{b}]: X must have shape (n_rows, n_terms), got {X.shape}")
        if n_terms is None:
            n_terms = X.shape[1]
            names = _feature_names(n_terms, feature_names)
        elif X.shape[1] != n_terms:
            raise ValueError(
                f"blocks[{b}]: X must have {n_terms} columns like blocks[0], got {X.shape[1]}"
            )
        w = block[2] if len(block) == 3 else None
        checked.append(check_design(X, block[1], w, feature_names=names, where=f"blocks[{b}]: "))
    return checked, names
