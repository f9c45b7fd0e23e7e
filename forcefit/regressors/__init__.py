"""Non-negative regressors for force models, solved exactly or with cvxpy and CLARABEL.

A force model is a non-negative combination of feature columns (thesis eq. 4.7). This package
holds the scikit-learn regressors that fit such coefficients, :func:`solve_many`, which fits one
coefficient vector per block of rows (per individual per instance, say) in one call, and
coefficients that vary in time. Import everything from here (``from forcefit.regressors import
NonNegativeRidge``); the modules split the work by concern:

=============================================  ==============================================
module                                         holds
=============================================  ==============================================
:mod:`forcefit.regressors.linear`              :class:`NonNegativeLeastSquares`,
                                               :class:`NonNegativeRidge`,
                                               :class:`NonNegativeLasso`,
                                               :class:`NonNegativeElasticNet`, their base
                                               :class:`NonNegativeLinearModel`, and
                                               :func:`solve_many`
:mod:`forcefit.regressors.time_varying`        :class:`TimeVaryingCoefficients` (``c_t >= 0``
                                               with a total-variation or smoothness penalty)
:mod:`forcefit.regressors.engine`              the solver engine: validation
                                               (:func:`check_design`), QR compression, the
                                               exact active-set path, the block-diagonal
                                               cvxpy problem and its polish, CLARABEL's
                                               settings and status checks
                                               (:func:`clarabel_options`,
                                               :func:`solve_clarabel`, :class:`SolverError`),
                                               :class:`ManyFitResult`
=============================================  ==============================================

A new estimator with one coefficient vector per block is a :class:`NonNegativeLinearModel`
that declares its objective (:mod:`forcefit.regressors.linear`). Models whose coefficients are
not one vector per block build their own problem, as :class:`TimeVaryingCoefficients` does, and
reuse :func:`check_design` (validation and error messages), :func:`clarabel_options` and
:func:`solve_clarabel` (status checks and :class:`SolverError`).
"""

from forcefit.regressors.engine import METHODS as METHODS
from forcefit.regressors.engine import (
    ManyFitResult,
    SolverError,
    check_design,
    clarabel_options,
    solve_clarabel,
)
from forcefit.regressors.engine import Method as Method
from forcefit.regressors.engine import ZeroColumns as ZeroColumns
from forcefit.regressors.linear import (
    NonNegativeElasticNet,
    NonNegativeLasso,
    NonNegativeLeastSquares,
    NonNegativeLinearModel,
    NonNegativeRidge,
    solve_many,
)
from forcefit.regressors.time_varying import PENALTIES as PENALTIES
from forcefit.regressors.time_varying import SELECTIONS as SELECTIONS
from forcefit.regressors.time_varying import TIME_METHODS as TIME_METHODS
from forcefit.regressors.time_varying import Penalty as Penalty
from forcefit.regressors.time_varying import Selection as Selection
from forcefit.regressors.time_varying import TimeMethod as TimeMethod
from forcefit.regressors.time_varying import TimeVaryingCoefficients

__all__ = [
    "ManyFitResult",
    "NonNegativeElasticNet",
    "NonNegativeLasso",
    "NonNegativeLeastSquares",
    "NonNegativeLinearModel",
    "NonNegativeRidge",
    "SolverError",
    "TimeVaryingCoefficients",
    "check_design",
    "clarabel_options",
    "solve_clarabel",
    "solve_many",
]
