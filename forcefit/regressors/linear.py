"""Non-negative linear regressors for force models (thesis eq. 4.7), in scikit-learn's scalings.

A force model is a non-negative combination of feature columns:

.. math:: \\hat c = \\operatorname{argmin}_c \\|X c - y\\|_2 \\quad \\text{s.t.} \\quad c \\ge 0 .

=================================  =========================================================
estimator                          objective (minimised over c >= 0, intercept b free)
=================================  =========================================================
:class:`NonNegativeLeastSquares`   ``||y - Xc - b||^2``
:class:`NonNegativeRidge`          ``||y - Xc - b||^2 + alpha ||c||^2``
:class:`NonNegativeLasso`          ``||y - Xc - b||^2 / (2 n) + alpha sum(c)``
:class:`NonNegativeElasticNet`     ``||y - Xc - b||^2 / (2 n) + alpha l1_ratio sum(c)
                                   + alpha (1 - l1_ratio) ||c||^2 / 2``
=================================  =========================================================

These are scikit-learn's scalings: the fits agree with ``Ridge(positive=True)``,
``Lasso(positive=True)`` and ``ElasticNet(positive=True)``. With ``sample_weight`` the squared
residuals are weighted and ``n`` is the sum of the weights, so an integer weight is the same as
repeating the row. :func:`solve_many` fits one coefficient vector per block of rows (per
individual per instance, say) in one call. How the fits are computed, what happens with
collinear columns and when a solve fails: :mod:`forcefit.regressors.engine`.

A new estimator of this kind is a :class:`NonNegativeLinearModel` that declares its objective in
:meth:`NonNegativeLinearModel._objective_terms` (a loss scaling, an L2 and an L1 weight);
fitting, validation, prediction and :func:`solve_many` come with the base class.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
from sklearn.base import BaseEstimator, RegressorMixin
from sklearn.utils.validation import check_is_fitted, validate_data

from forcefit._typing import FloatArray
from forcefit.regressors.engine import (
    METHODS,
    ManyFitResult,
    Method,
    ZeroColumns,
    _check_blocks,
    _check_solver_settings,
    _feature_names,
    _fit_data,
    _Objective,
    _solve_blocks,
)
from forcefit.validation import non_negative_number, number, one_of

__all__ = [
    "NonNegativeElasticNet",
    "NonNegativeLasso",
    "NonNegativeLeastSquares",
    "NonNegativeLinearModel",
    "NonNegativeRidge",
    "solve_many",
]


class NonNegativeLinearModel(RegressorMixin, BaseEstimator):
    """Base class: a linear model ``y ~ X c + b`` with ``c >= 0`` and a convex objective.

    Subclasses declare their objective in :meth:`_objective_terms`; fitting, validation,
    prediction and :func:`solve_many` are shared.

    Parameters
    ----------
    fit_intercept : bool, default=False
        Fit an unconstrained, unpenalised intercept (by centring the data).
    method : {"auto", "exact", "cvxpy"}, default="auto"
        ``"exact"``: Lawson-Hanson active-set method on the QR factor (scipy's compiled NNLS
        without an L1 term). ``"cvxpy"``: CLARABEL through cvxpy, then the polish. ``"auto"``:
        exact without an L1 term, cvxpy with one.
    tol : float, default=1e-12
        CLARABEL's gap and feasibility tolerances (cvxpy path only).
    polish : bool, default=True
        Refine the cvxpy solution on its active set and keep it when it satisfies KKT.
    solver_options : dict, optional
        Further CLARABEL settings (for instance ``{"max_iter": 500}``).

    Attributes
    ----------
    coef_ : ndarray of shape (n_features_in_,)
        Non-negative coefficients.
    intercept_ : float
        Intercept (0.0 unless ``fit_intercept=True``).
    n_features_in_ : int
    feature_names_in_ : ndarray of str, shape (n_features_in_,)
        Only when fitted on a DataFrame with string column names.
    status_ : str
        Status of the coefficients (``"optimal"``; anything else raises
        :class:`~forcefit.regressors.SolverError`).
    solver_status_ : str
        CLARABEL's own status: ``"optimal"``, or ``"optimal_inaccurate"`` when it stopped at its
        reduced tolerances and the polish certified the coefficients by KKT (see
        :class:`ManyFitResult`). ``"optimal"`` on the exact path.
    objective_ : float
        Objective at ``coef_`` in the estimator's scaling (see the module docstring).
    method_ : {"exact", "cvxpy"}
        The path that was used.
    polished_ : bool
        Whether the active-set polish was accepted (always True on the exact path).
    """

    def __init__(
        self,
        *,
        fit_intercept: bool = False,
        method: Method = "auto",
        tol: float = 1e-12,
        polish: bool = True,
        solver_options: dict | None = None,
    ) -> None:
        self.fit_intercept = fit_intercept
        self.method = method
        self.tol = tol
        self.polish = polish
        self.solver_options = solver_options

    # -- to be declared by subclasses -------------------------------------------------------
    def _objective_terms(self) -> _Objective:
        return _Objective()

    def _check_hyperparameters(self) -> None:
        one_of(METHODS)(self.method, "method")
        _check_solver_settings(self.tol, self.solver_options)

    def _solve(
        self,
        blocks: list[tuple[FloatArray, FloatArray, FloatArray | None]],
        names: tuple[str, ...],
        zero_columns: ZeroColumns,
        prefix: Callable[[int], str],
    ) -> ManyFitResult:
        """Every checked block fitted with this estimator's objective and settings."""
        self._check_hyperparameters()
        return _solve_blocks(
            blocks,
            self._objective_terms(),
            fit_intercept=self.fit_intercept,
            method=self.method,
            tol=self.tol,
            polish=self.polish,
            solver_options=self.solver_options,
            names=names,
            zero_columns=zero_columns,
            prefix=prefix,
        )

    # -- scikit-learn API ------------------------------------------------------------------
    def fit(self, X, y, sample_weight=None) -> NonNegativeLinearModel:
        """Fit the non-negative coefficients.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            Design matrix (a DataFrame's column names become ``feature_names_in_``).
        y : array-like of shape (n_samples,)
            Target.
        sample_weight : array-like of shape (n_samples,), optional
            Non-negative row weights; an integer weight is equivalent to repeating the row.

        Returns
        -------
        self

        Raises
        ------
        ValueError
            Bad input or hyper-parameters; a design column that is identically zero.
        SolverError
            The solver did not reach an optimal solution.
        """
        X, y, sample_weight, names = _fit_data(self, X, y, sample_weight)
        result = self._solve([(X, y, sample_weight)], names, "raise", lambda b: "")
        self.coef_ = result.coef[0]
        self.intercept_ = float(result.intercept[0])
        self.status_ = result.status[0]
        self.objective_ = float(result.objective[0])
        self.method_ = result.method
        self.solver_status_ = result.solver_status
        self.polished_ = bool(result.polished[0])
        return self

    def predict(self, X) -> FloatArray:
        """Predict ``X @ coef_ + intercept_``.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features_in_)

        Returns
        -------
        ndarray of shape (n_samples,)
        """
        check_is_fitted(self)
        X = validate_data(self, X, dtype=np.float64, reset=False)
        return X @ self.coef_ + self.intercept_


class NonNegativeLeastSquares(NonNegativeLinearModel):
    """Non-negative least squares: ``min ||y - Xc - b||^2`` s.t. ``c >= 0`` (thesis eq. 4.7).

    Agrees with :func:`scipy.optimize.nnls`. ``objective_`` is the (weighted) residual sum of
    squares. With exactly collinear columns the minimiser is not unique; see the module
    docstring for which one each path returns.

    Parameters
    ----------
    fit_intercept : bool, default=False
    method : {"auto", "exact", "cvxpy"}, default="auto"
    tol : float, default=1e-12
    polish : bool, default=True
    solver_options : dict, optional
        See :class:`NonNegativeLinearModel`.

    Examples
    --------
    >>> import numpy as np
    >>> from forcefit.regressors import NonNegativeLeastSquares
    >>> X = np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]])
    >>> NonNegativeLeastSquares().fit(X, np.array([2.0, -1.0, 1.0])).coef_.round(6)
    array([1.5, 0. ])
    """


class _AlphaModel(NonNegativeLinearModel):
    """A non-negative model with one penalty strength ``alpha`` (ridge, lasso)."""

    def __init__(
        self,
        alpha: float = 1.0,
        *,
        fit_intercept: bool = False,
        method: Method = "auto",
        tol: float = 1e-12,
        polish: bool = True,
        solver_options: dict | None = None,
    ) -> None:
        super().__init__(
            fit_intercept=fit_intercept,
            method=method,
            tol=tol,
            polish=polish,
            solver_options=solver_options,
        )
        self.alpha = alpha

    def _check_hyperparameters(self) -> None:
        super()._check_hyperparameters()
        non_negative_number(self.alpha, "alpha")


class NonNegativeRidge(_AlphaModel):
    """Non-negative ridge: ``min ||y - Xc - b||^2 + alpha ||c||^2`` s.t. ``c >= 0``.

    scikit-learn's scaling: agrees with ``sklearn.linear_model.Ridge(alpha, positive=True)``.
    The intercept is not penalised.

    Parameters
    ----------
    alpha : float, default=1.0
        Strength of the L2 penalty, >= 0.
    fit_intercept, method, tol, polish, solver_options
        See :class:`NonNegativeLinearModel`.
    """

    def _objective_terms(self) -> _Objective:
        return _Objective(loss="sum", l2=float(self.alpha))


class NonNegativeLasso(_AlphaModel):
    """Non-negative lasso: ``min ||y - Xc - b||^2 / (2 n) + alpha sum(c)`` s.t. ``c >= 0``.

    scikit-learn's scaling: agrees with ``sklearn.linear_model.Lasso(alpha, positive=True)``;
    ``n`` is the number of rows (the sum of the weights when weighted).

    Parameters
    ----------
    alpha : float, default=1.0
        Strength of the L1 penalty, >= 0.
    fit_intercept, method, tol, polish, solver_options
        See :class:`NonNegativeLinearModel`; ``method="auto"`` uses cvxpy when ``alpha > 0``.
    """

    def _objective_terms(self) -> _Objective:
        return _Objective(loss="mean", l1=float(self.alpha))


class NonNegativeElasticNet(_AlphaModel):
    """Non-negative elastic net, in scikit-learn's scaling.

    ``min ||y - Xc - b||^2 / (2 n) + alpha l1_ratio sum(c) + alpha (1 - l1_ratio) ||c||^2 / 2``
    s.t. ``c >= 0``; agrees with ``sklearn.linear_model.ElasticNet(alpha, l1_ratio,
    positive=True)``.

    Parameters
    ----------
    alpha : float, default=1.0
        Overall penalty strength, >= 0.
    l1_ratio : float, default=0.5
        Share of the L1 penalty, in [0, 1].
    fit_intercept, method, tol, polish, solver_options
        See :class:`NonNegativeLinearModel`; ``method="auto"`` uses cvxpy unless
        ``alpha * l1_ratio == 0``.
    """

    def __init__(
        self,
        alpha: float = 1.0,
        l1_ratio: float = 0.5,
        *,
        fit_intercept: bool = False,
        method: Method = "auto",
        tol: float = 1e-12,
        polish: bool = True,
        solver_options: dict | None = None,
    ) -> None:
        super().__init__(
            alpha,
            fit_intercept=fit_intercept,
            method=method,
            tol=tol,
            polish=polish,
            solver_options=solver_options,
        )
        self.l1_ratio = l1_ratio

    def _check_hyperparameters(self) -> None:
        super()._check_hyperparameters()
        number(0, 1)(self.l1_ratio, "l1_ratio")

    def _objective_terms(self) -> _Objective:
        alpha, ratio = float(self.alpha), float(self.l1_ratio)
        return _Objective(loss="mean", l2=0.5 * alpha * (1.0 - ratio), l1=alpha * ratio)


# ----------------------------------------------------------------------------------------------
# time-varying coefficients


def solve_many(
    regressor: NonNegativeLinearModel,
    blocks: Sequence[tuple],
    feature_names: Sequence[str] | None = None,
    *,
    zero_columns: ZeroColumns = "raise",
    check_input: bool = True,
) -> ManyFitResult:
    """Fit one non-negative coefficient vector per block of rows, all in one solve.

    Each block is compressed to its K x K QR factor; the blocks are then solved by the exact
    active-set path or together in one block-diagonal cvxpy problem (see :mod:`forcefit.regressors.engine`).
    Every block's result equals ``regressor.fit(X_b, y_b, sample_weight_b)``.

    Parameters
    ----------
    regressor : NonNegativeLinearModel
        Supplies the objective and hyper-parameters (type, ``alpha``, ``l1_ratio``,
        ``fit_intercept``, ``method``, ``tol``, ``polish``, ``solver_options``). It is not fitted
        or modified.
    blocks : sequence of (X_b, y_b) or (X_b, y_b, sample_weight_b)
        ``X_b`` of shape (n_rows_b, n_terms), ``y_b`` of shape (n_rows_b,), ``sample_weight_b``
        of shape (n_rows_b,) or None. Row counts may differ; ``n_terms`` may not. Lasso and
        elastic-net penalties scale with each block's own n_samples (sum of weights).
    feature_names : sequence of str of length n_terms, optional
        Names of the terms, for messages and the result; the columns of the first block when it
        is a DataFrame, else ``x0, x1, ...``.
    zero_columns : {"raise", "drop"}, default="raise"
        What to do with a column that is identically zero (or constant, with an intercept) in a
        block: raise a ``ValueError`` naming block and column, or leave the term out of that
        block (coefficient 0, flagged in ``ManyFitResult.dropped``).
    check_input : bool, default=True
        Check every block (shapes, finite values; :func:`check_design`). ``False`` is for a
        caller that built the blocks itself from checked data, as 2-d float arrays ``(X_b,
        y_b)`` of finite values (scikit-learn's ``check_input=False``): a malformed block is
        then not reported by name.

    Returns
    -------
    ManyFitResult
        ``coef`` of shape (n_blocks, n_terms), intercepts, per-block status and objective.

    Raises
    ------
    ValueError
        On malformed blocks (the message names the block), NaN or infinity, a zero column.
    SolverError
        When the solver does not reach an optimal solution.
    """
    if not isinstance(regressor, NonNegativeLinearModel):
        raise TypeError(
            "regressor must be a forcefit non-negative regressor (NonNegativeLeastSquares, "
            f"NonNegativeRidge, NonNegativeLasso, NonNegativeElasticNet), got "
            f"{type(regressor).__name__}"
        )
    if zero_columns not in ("raise", "drop"):
        raise ValueError(f"zero_columns must be 'raise' or 'drop', got {zero_columns!r}")
    if check_input:
        checked, names = _check_blocks(blocks, feature_names)
    else:
        checked = [(X, y, None) for X, y in blocks]
        names = _feature_names(checked[0][0].shape[1], feature_names)
    return regressor._solve(checked, names, zero_columns, lambda b: f"blocks[{b}]: ")
