"""Tests of forcefit.regressors (the linear estimators and the solver engine): scikit-learn
contract, exactness, solve_many, errors."""

from __future__ import annotations

import re

import cvxpy as cp
import numpy as np
import pandas as pd
import pytest
import scipy.optimize as so
from sklearn.exceptions import NotFittedError
from sklearn.linear_model import ElasticNet, Lasso, LinearRegression, Ridge
from sklearn.utils.estimator_checks import parametrize_with_checks

from forcefit.regressors import (
    ManyFitResult,
    NonNegativeElasticNet,
    NonNegativeLasso,
    NonNegativeLeastSquares,
    NonNegativeRidge,
    SolverError,
    engine,
    solve_many,
)

# ---------------------------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------------------------


def random_problem(rng, n=120, k=6, noise=0.3, shift=0.0):
    X = rng.normal(size=(n, k)) + shift
    c = rng.uniform(-0.5, 1.0, size=k)  # some negative: the constraint binds
    y = X @ c + noise * rng.normal(size=n)
    return X, y


def near_collinear(rng, eps, n=400, k=6):
    """Columns 0/1 and 2/3 differ by eps * noise: condition number ~ 2 / eps."""
    X = rng.normal(size=(n, k))
    X[:, 1] = X[:, 0] + eps * rng.normal(size=n)
    X[:, 3] = X[:, 2] + eps * rng.normal(size=n)
    y = X @ rng.uniform(0.0, 1.0, size=k) + 0.1 * rng.normal(size=n)
    return X, y


def prescribed_condition(rng, cond, n=300, k=6):
    """A design with singular values spread log-uniformly over [1/cond, 1] (times sqrt(n))."""
    U, _ = np.linalg.qr(rng.normal(size=(n, k)))
    V, _ = np.linalg.qr(rng.normal(size=(k, k)))
    X = np.sqrt(n) * (U * np.logspace(0, -np.log10(cond), k)) @ V.T
    y = X @ rng.uniform(-0.5, 1.0, size=k) + 0.05 * rng.normal(size=n)
    return X, y


def sum_squares(X, y, coef, intercept=0.0, w=None):
    r = y - X @ coef - intercept
    return float(np.sum(r**2 if w is None else w * r**2))


# ---------------------------------------------------------------------------------------------
# scikit-learn's common estimator checks
# ---------------------------------------------------------------------------------------------

#: scikit-learn-style list of common checks that are expected to fail, with the reason.
#: Every estimator here passes all of them, so the list is empty.
EXPECTED_FAILED_CHECKS: dict[str, dict[str, str]] = {}

ESTIMATORS = [
    NonNegativeLeastSquares(),
    NonNegativeLeastSquares(method="cvxpy", fit_intercept=True),
    NonNegativeRidge(alpha=0.1, fit_intercept=True),
    NonNegativeLasso(alpha=0.01),
    NonNegativeElasticNet(alpha=0.01, l1_ratio=0.5, method="exact", fit_intercept=True),
]


@parametrize_with_checks(
    ESTIMATORS,
    expected_failed_checks=lambda est: EXPECTED_FAILED_CHECKS.get(type(est).__name__, {}),
)
def test_sklearn_estimator_checks(estimator, check):
    check(estimator)


def test_init_stores_parameters_only():
    est = NonNegativeElasticNet(alpha=-3.0, l1_ratio=7.0, method="nope")  # validated in fit
    assert est.get_params() == {
        "alpha": -3.0,
        "l1_ratio": 7.0,
        "fit_intercept": False,
        "method": "nope",
        "tol": 1e-12,
        "polish": True,
        "solver_options": None,
    }


def test_fitted_attributes_and_feature_names():
    rng = np.random.default_rng(0)
    X, y = random_problem(rng)
    frame = pd.DataFrame(X, columns=[f"term{j}" for j in range(X.shape[1])])
    est = NonNegativeLeastSquares(fit_intercept=True).fit(frame, y)
    assert est.n_features_in_ == 6
    assert list(est.feature_names_in_) == list(frame.columns)
    assert est.coef_.shape == (6,) and (est.coef_ >= 0).all()
    assert isinstance(est.intercept_, float)
    assert est.status_ == "optimal" and est.method_ == "exact" and est.polished_
    assert est.objective_ == pytest.approx(sum_squares(X, y, est.coef_, est.intercept_))
    np.testing.assert_allclose(est.predict(frame), X @ est.coef_ + est.intercept_)
    assert est.score(frame, y) > 0.5


def test_unfitted_predict_raises():
    with pytest.raises(NotFittedError):
        NonNegativeLasso().predict(np.ones((3, 2)))


# ---------------------------------------------------------------------------------------------
# exactness: agreement with scipy.optimize.nnls
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("method", ["exact", "cvxpy"])
@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("shape", [(120, 6), (40, 10), (4, 6)])
def test_nnls_agrees_with_scipy_on_random_problems(method, seed, shape):
    rng = np.random.default_rng(seed)
    X, y = random_problem(rng, *shape)
    ref, rnorm = so.nnls(X, y)
    est = NonNegativeLeastSquares(method=method).fit(X, y)
    assert est.objective_ == pytest.approx(rnorm**2, rel=1e-9, abs=1e-12)
    if shape[0] >= shape[1]:  # unique minimiser
        assert np.abs(est.coef_ - ref).max() <= 1e-6


@pytest.mark.parametrize("method", ["exact", "cvxpy"])
@pytest.mark.parametrize("eps", [1e-4, 1e-6, 2e-8])
@pytest.mark.parametrize("seed", range(3))
def test_nnls_agrees_with_scipy_on_near_collinear_columns(method, eps, seed):
    X, y = near_collinear(np.random.default_rng(seed), eps)
    assert np.linalg.cond(X) < 2e8
    ref = so.nnls(X, y)[0]
    est = NonNegativeLeastSquares(method=method).fit(X, y)
    assert np.abs(est.coef_ - ref).max() <= 1e-6
    assert est.polished_


@pytest.mark.parametrize("method", ["exact", "cvxpy"])
@pytest.mark.parametrize("cond", [1e4, 1e6, 1e8])
def test_nnls_agrees_with_scipy_at_prescribed_condition_numbers(method, cond):
    X, y = prescribed_condition(np.random.default_rng(int(np.log10(cond))), cond)
    assert np.linalg.cond(X) == pytest.approx(cond, rel=1e-3)
    ref = so.nnls(X, y)[0]
    est = NonNegativeLeastSquares(method=method).fit(X, y)
    assert np.abs(est.coef_ - ref).max() <= 1e-6


def test_polish_is_what_makes_near_collinear_fits_exact():
    """At CLARABEL's default tolerances (1e-8) the near-collinear pairs are visibly off (the
    objective is flat along them); the active-set polish recovers the exact optimum."""
    errors = {True: [], False: []}
    for seed in range(4):
        X, y = near_collinear(np.random.default_rng(seed), 1e-8)
        ref = so.nnls(X, y)[0]
        for polish in (True, False):
            est = NonNegativeLeastSquares(method="cvxpy", tol=1e-8, polish=polish).fit(X, y)
            errors[polish].append(np.abs(est.coef_ - ref).max())
            assert est.polished_ == polish
            # without polish the objective is nearly optimal all the same
            assert est.objective_ == pytest.approx(sum_squares(X, y, ref), rel=1e-6)
    assert max(errors[True]) <= 1e-9
    assert max(errors[False]) > 1e-3


def test_exact_and_cvxpy_paths_agree_for_every_estimator():
    rng = np.random.default_rng(3)
    X, y = random_problem(rng, n=200, shift=0.3)
    w = rng.uniform(0.2, 2.0, size=200)
    for est in [
        NonNegativeLeastSquares(fit_intercept=True),
        NonNegativeRidge(alpha=5.0, fit_intercept=True),
        NonNegativeLasso(alpha=0.05, fit_intercept=True),
        NonNegativeElasticNet(alpha=0.05, l1_ratio=0.3),
    ]:
        exact = est.set_params(method="exact").fit(X, y, sample_weight=w)
        coef, intercept, objective = exact.coef_, exact.intercept_, exact.objective_
        cvx = est.set_params(method="cvxpy").fit(X, y, sample_weight=w)
        assert cvx.method_ == "cvxpy" and cvx.polished_
        np.testing.assert_allclose(cvx.coef_, coef, atol=1e-9)
        assert cvx.intercept_ == pytest.approx(intercept, abs=1e-9)
        assert cvx.objective_ == pytest.approx(objective, rel=1e-10)


def test_auto_method_picks_the_exact_path_without_an_l1_term():
    X, y = random_problem(np.random.default_rng(1))
    assert NonNegativeLeastSquares().fit(X, y).method_ == "exact"
    assert NonNegativeRidge().fit(X, y).method_ == "exact"
    assert NonNegativeElasticNet(l1_ratio=0.0).fit(X, y).method_ == "exact"
    assert NonNegativeLasso(alpha=0.1).fit(X, y).method_ == "cvxpy"


# ---------------------------------------------------------------------------------------------
# scikit-learn's positive Ridge / Lasso / ElasticNet
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("method", ["exact", "cvxpy"])
@pytest.mark.parametrize("fit_intercept", [False, True])
@pytest.mark.parametrize("weighted", [False, True])
def test_agrees_with_sklearn_positive_models(method, fit_intercept, weighted):
    rng = np.random.default_rng(7)
    X = rng.normal(size=(150, 6)) + 0.5
    y = X @ np.array([1.0, 0.0, 2.0, 0.0, 0.5, 0.1]) + 1.0 + 0.3 * rng.normal(size=150)
    w = rng.integers(1, 4, size=150).astype(float) if weighted else None
    cd = {"tol": 1e-14, "max_iter": 100_000}
    pairs = [
        (
            NonNegativeRidge(alpha=3.0, fit_intercept=fit_intercept),
            Ridge(alpha=3.0, positive=True, fit_intercept=fit_intercept, tol=1e-12),
            1e-6,  # scikit-learn solves positive ridge with L-BFGS-B
        ),
        (
            NonNegativeLasso(alpha=0.05, fit_intercept=fit_intercept),
            Lasso(alpha=0.05, positive=True, fit_intercept=fit_intercept, **cd),
            1e-8,
        ),
        (
            NonNegativeElasticNet(alpha=0.05, l1_ratio=0.3, fit_intercept=fit_intercept),
            ElasticNet(alpha=0.05, l1_ratio=0.3, positive=True, fit_intercept=fit_intercept, **cd),
            1e-8,
        ),
    ]
    for ours, theirs, atol in pairs:
        ours.set_params(method=method).fit(X, y, sample_weight=w)
        assert ours.method_ == method
        theirs.fit(X, y, sample_weight=w)
        np.testing.assert_allclose(ours.coef_, theirs.coef_, atol=atol)
        assert ours.intercept_ == pytest.approx(theirs.intercept_, abs=10 * atol)


def test_objective_is_reported_in_sklearn_scaling():
    rng = np.random.default_rng(11)
    X, y = random_problem(rng, n=90)
    w = rng.uniform(0.5, 1.5, size=90)
    n = w.sum()
    est = NonNegativeElasticNet(alpha=0.2, l1_ratio=0.4).fit(X, y, sample_weight=w)
    c = est.coef_
    expected = sum_squares(X, y, c, w=w) / (2 * n) + 0.2 * 0.4 * c.sum() + 0.5 * 0.2 * 0.6 * c @ c
    assert est.objective_ == pytest.approx(expected, rel=1e-12)
    ridge = NonNegativeRidge(alpha=2.0).fit(X, y, sample_weight=w)
    assert ridge.objective_ == pytest.approx(
        sum_squares(X, y, ridge.coef_, w=w) + 2.0 * ridge.coef_ @ ridge.coef_, rel=1e-12
    )


# ---------------------------------------------------------------------------------------------
# sample weights, recovery, rank deficiency
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "est",
    [
        NonNegativeLeastSquares(fit_intercept=True),
        NonNegativeLeastSquares(method="cvxpy"),
        NonNegativeRidge(alpha=2.0, fit_intercept=True),
        NonNegativeLasso(alpha=0.05, fit_intercept=True),
        NonNegativeElasticNet(alpha=0.05, l1_ratio=0.7, method="exact"),
    ],
    ids=repr,
)
def test_integer_sample_weight_equals_row_duplication(est):
    rng = np.random.default_rng(5)
    X, y = random_problem(rng, n=60, shift=0.2)
    w = rng.integers(0, 4, size=60)
    weighted = est.fit(X, y, sample_weight=w.astype(float))
    coef, intercept, objective = weighted.coef_, weighted.intercept_, weighted.objective_
    repeated = est.fit(np.repeat(X, w, axis=0), np.repeat(y, w))
    np.testing.assert_allclose(repeated.coef_, coef, atol=1e-9)
    assert repeated.intercept_ == pytest.approx(intercept, abs=1e-9)
    assert repeated.objective_ == pytest.approx(objective, rel=1e-9)


def test_recovers_a_known_nonnegative_coefficient_vector():
    rng = np.random.default_rng(2024)
    truth = np.array([0.8, 0.0, 1.5, 0.3, 0.0, 2.0])
    X = rng.normal(size=(2000, 6))
    y = X @ truth + 0.2 * rng.normal(size=2000)
    for method in ("exact", "cvxpy"):
        coef = NonNegativeLeastSquares(method=method).fit(X, y).coef_
        on = truth > 0
        assert np.all(np.abs(coef[on] - truth[on]) <= 0.03 * truth[on])
        assert np.all(coef[~on] <= 0.02)


@pytest.mark.parametrize("method", ["exact", "cvxpy"])
def test_identical_columns_give_a_finite_minimiser(method):
    rng = np.random.default_rng(9)
    base = rng.normal(size=(100, 4))
    X = np.column_stack([base, base[:, 1]])  # column 4 duplicates column 1
    y = X @ np.array([1.0, 1.0, 0.5, 0.2, 1.0]) + 0.1 * rng.normal(size=100)
    est = NonNegativeLeastSquares(method=method).fit(X, y)
    assert np.isfinite(est.coef_).all() and (est.coef_ >= 0).all()
    reduced, rnorm = so.nnls(base, y)
    assert est.objective_ == pytest.approx(rnorm**2, rel=1e-10)
    # the duplicated pair carries the reduced problem's weight between them
    assert est.coef_[1] + est.coef_[4] == pytest.approx(reduced[1], rel=1e-8)
    np.testing.assert_allclose(est.coef_[[0, 2, 3]], reduced[[0, 2, 3]], atol=1e-8)
    if method == "exact":  # a basic solution: one of the pair is zero
        assert min(est.coef_[1], est.coef_[4]) == 0.0
    else:  # minimum norm on the free set: an even split
        assert est.coef_[1] == pytest.approx(est.coef_[4], rel=1e-6)


@pytest.mark.parametrize("method", ["exact", "cvxpy"])
@pytest.mark.parametrize("seed", range(8))
def test_lasso_with_fewer_rows_than_terms(method, seed):
    """Rank-deficient factor with an L1 cost: the active set needs exchange steps."""
    rng = np.random.default_rng(seed)
    X, y = rng.normal(size=(3, 6)), 2.0 * rng.normal(size=3)
    est = NonNegativeLasso(alpha=0.01, method=method).fit(X, y)
    assert np.isfinite(est.coef_).all() and (est.coef_ >= 0).all() and est.polished_
    # compare with the optimum over all supports of at most 3 terms (a basic solution exists)
    n, best = len(y), np.inf
    for mask in range(2**6):
        free = np.array([(mask >> j) & 1 for j in range(6)], dtype=bool)
        if free.sum() > 3:
            continue
        c = np.zeros(6)
        if free.any():
            A = X[:, free]
            c[free] = np.linalg.lstsq(A.T @ A, A.T @ y - n * 0.01, rcond=None)[0]
        if (c >= 0).all():
            best = min(best, np.sum((y - X @ c) ** 2) / (2 * n) + 0.01 * c.sum())
    assert est.objective_ <= best * (1 + 1e-9) + 1e-12


# ---------------------------------------------------------------------------------------------
# solve_many
# ---------------------------------------------------------------------------------------------


def make_blocks(rng, sizes, k=5, weighted=False):
    blocks = []
    for n in sizes:
        X, y = random_problem(rng, n=n, k=k, shift=0.3)
        w = rng.uniform(0.1, 2.0, size=n) if weighted else None
        blocks.append((X, y, w))
    return blocks


@pytest.mark.parametrize(
    "est",
    [
        NonNegativeLeastSquares(),
        NonNegativeLeastSquares(method="cvxpy", fit_intercept=True),
        NonNegativeRidge(alpha=4.0, fit_intercept=True),
        NonNegativeLasso(alpha=0.05),
        NonNegativeLasso(alpha=0.05, method="exact", fit_intercept=True),
        NonNegativeElasticNet(alpha=0.05, l1_ratio=0.5),
    ],
    ids=repr,
)
@pytest.mark.parametrize("weighted", [False, True])
def test_solve_many_equals_fitting_each_block(est, weighted):
    rng = np.random.default_rng(21)
    blocks = make_blocks(rng, [30, 57, 200, 12, 90], weighted=weighted)
    result = solve_many(est, blocks)
    assert isinstance(result, ManyFitResult)
    assert result.coef.shape == (5, 5) and result.intercept.shape == (5,)
    assert result.status == ("optimal",) * 5
    for b, (X, y, w) in enumerate(blocks):
        one = est.fit(X, y, sample_weight=w)
        np.testing.assert_allclose(result.coef[b], one.coef_, atol=1e-9)
        assert result.intercept[b] == pytest.approx(one.intercept_, abs=1e-9)
        assert result.objective[b] == pytest.approx(one.objective_, rel=1e-9)
        assert result.n_samples[b] == pytest.approx(len(y) if w is None else w.sum())


def test_solve_many_lasso_scales_by_each_blocks_own_n_samples():
    rng = np.random.default_rng(8)
    blocks = make_blocks(rng, [20, 400])
    est = NonNegativeLasso(alpha=0.1)
    result = solve_many(est, [b[:2] for b in blocks])
    for b, (X, y, _) in enumerate(blocks):
        theirs = Lasso(alpha=0.1, positive=True, fit_intercept=False, tol=1e-14, max_iter=100_000)
        np.testing.assert_allclose(result.coef[b], theirs.fit(X, y).coef_, atol=1e-8)


def test_solve_many_thesis_shaped_exact_and_cvxpy_agree():
    rng = np.random.default_rng(0)
    sizes = rng.integers(780, 940, size=24)
    blocks = [random_problem(rng, n=int(n), k=6) for n in sizes]
    exact = solve_many(NonNegativeLeastSquares(), blocks)
    cvx = solve_many(NonNegativeLeastSquares(method="cvxpy"), blocks)
    reference = np.array([so.nnls(X, y)[0] for X, y in blocks])
    assert exact.method == "exact" and cvx.method == "cvxpy" and cvx.polished.all()
    assert np.abs(exact.coef - reference).max() <= 1e-6
    assert np.abs(cvx.coef - reference).max() <= 1e-6


def test_solve_many_reuses_the_compiled_dpp_problem():
    rng = np.random.default_rng(1)
    est = NonNegativeLeastSquares(method="cvxpy")
    first = solve_many(est, make_blocks(rng, [40, 50, 60]))
    cached = engine._block_problem(3, 5)
    assert cached.problem.is_dpp()
    second = solve_many(est, make_blocks(rng, [70, 20, 33]))
    assert engine._block_problem(3, 5) is cached
    assert not np.allclose(first.coef, second.coef)


def test_solve_many_beyond_one_problem_goes_in_chunks():
    rng = np.random.default_rng(12)
    n_blocks = engine._MAX_BLOCKS_PER_PROBLEM + 3
    blocks = [random_problem(rng, n=12, k=3) for _ in range(n_blocks)]
    cvx = solve_many(NonNegativeLeastSquares(method="cvxpy"), blocks)
    exact = solve_many(NonNegativeLeastSquares(), blocks)
    assert cvx.coef.shape == (n_blocks, 3) and cvx.polished.all()
    np.testing.assert_allclose(cvx.coef, exact.coef, atol=1e-9)


@pytest.mark.parametrize(
    "est", [NonNegativeLeastSquares(method="cvxpy"), NonNegativeLasso()], ids=repr
)
def test_zero_target_gives_zero_coefficients(est):
    """A degenerate optimum (c = 0 with a zero gradient) that interior points find hard."""
    rng = np.random.default_rng(13)
    X = rng.normal(size=(50, 4))
    result = solve_many(est, [(X, np.zeros(50)), (X, X @ np.ones(4))])
    assert result.status == ("optimal", "optimal")
    assert (result.coef[0] == 0).all()


def test_solve_many_feature_names_and_frame():
    rng = np.random.default_rng(2)
    names = ["inertia", "herder_repulsion", "repulsion", "attraction", "synchronisation"]
    blocks = [(pd.DataFrame(X, columns=names), y) for X, y, _ in make_blocks(rng, [30, 40])]
    result = solve_many(NonNegativeLeastSquares(), blocks)
    assert result.feature_names == tuple(names)
    frame = result.to_frame()
    assert list(frame.columns) == [*names, "intercept", "objective", "n_samples", "status"]
    assert frame.shape == (2, 9) and frame.index.name == "block"
    np.testing.assert_allclose(frame[names].to_numpy(), result.coef)
    assert (result.n_blocks, result.n_terms) == (2, 5)


@pytest.mark.parametrize("method", ["exact", "cvxpy"])
def test_solve_many_drops_zero_columns_when_asked(method):
    rng = np.random.default_rng(6)
    blocks = make_blocks(rng, [50, 60, 70])
    X1 = blocks[1][0].copy()
    X1[:, 3] = 0.0
    blocks[1] = (X1, blocks[1][1], None)
    est = NonNegativeLeastSquares(method=method)
    with pytest.raises(ValueError, match=r"blocks\[1\]: design column 'x3' is identically zero"):
        solve_many(est, blocks)
    result = solve_many(est, blocks, zero_columns="drop")
    assert result.dropped.sum() == 1 and result.dropped[1, 3]
    assert result.coef[1, 3] == 0.0
    keep = [0, 1, 2, 4]
    reduced = NonNegativeLeastSquares().fit(X1[:, keep], blocks[1][1])
    np.testing.assert_allclose(result.coef[1, keep], reduced.coef_, atol=1e-9)


def test_solve_many_input_errors():
    rng = np.random.default_rng(3)
    est = NonNegativeLeastSquares()
    (X, y, _), (X2, y2, _) = make_blocks(rng, [20, 25])
    with pytest.raises(TypeError, match="regressor must be a forcefit non-negative regressor"):
        solve_many(LinearRegression(), [(X, y)])
    with pytest.raises(ValueError, match=r"blocks must hold at least one"):
        solve_many(est, [])
    with pytest.raises(ValueError, match=r"blocks\[1\] must be a tuple \(X, y\)"):
        solve_many(est, [(X, y), (X2,)])
    with pytest.raises(ValueError, match=r"blocks\[1\]: X must have 5 columns like blocks\[0\], "):
        solve_many(est, [(X, y), (X2[:, :3], y2)])
    with pytest.raises(ValueError, match=r"blocks\[0\]: y must have shape \(20,\) to match X"):
        solve_many(est, [(X, y[:-1])])
    with pytest.raises(ValueError, match=r"blocks\[1\]: sample_weight must be non-negative"):
        solve_many(est, [(X, y), (X2, y2, -np.ones(25))])
    with pytest.raises(ValueError, match="zero_columns must be 'raise' or 'drop'"):
        solve_many(est, [(X, y)], zero_columns="ignore")
    with pytest.raises(ValueError, match=r"feature_names must have one name per design column"):
        solve_many(est, [(X, y)], feature_names=["a", "b"])


# ---------------------------------------------------------------------------------------------
# errors
# ---------------------------------------------------------------------------------------------


def test_zero_column_is_named():
    rng = np.random.default_rng(0)
    X, y = random_problem(rng, n=50)
    X[:, 3] = 0.0
    with pytest.raises(
        ValueError,
        match=re.escape(
            "design column 'x3' is identically zero: the term never acts in these data; "
            "drop it (library.without('x3'))"
        ),
    ):
        NonNegativeLeastSquares().fit(X, y)
    names = ["inertia", "herder", "repulsion", "attraction", "sync", "centre"]
    with pytest.raises(ValueError, match=r"design column 'attraction' is identically zero"):
        NonNegativeLasso(alpha=0.1).fit(pd.DataFrame(X, columns=names), y)


def test_column_that_acts_only_on_zero_weight_rows_is_zero():
    rng = np.random.default_rng(0)
    X, y = random_problem(rng, n=50)
    X[:, 2] = 0.0
    X[0, 2] = 1.0
    w = np.ones(50)
    w[0] = 0.0
    with pytest.raises(ValueError, match=r"design column 'x2' is identically zero"):
        NonNegativeLeastSquares().fit(X, y, sample_weight=w)


def test_constant_column_with_intercept_is_named():
    rng = np.random.default_rng(0)
    X, y = random_problem(rng, n=50)
    X[:, 1] = 1.5
    with pytest.raises(ValueError, match=r"design column 'x1' is constant: with fit_intercept"):
        NonNegativeRidge(fit_intercept=True).fit(X, y)
    assert NonNegativeRidge(fit_intercept=False).fit(X, y).coef_.shape == (6,)


def test_nan_and_inf_errors():
    rng = np.random.default_rng(0)
    X, y = random_problem(rng, n=50)
    est = NonNegativeLeastSquares()
    bad = X.copy()
    bad[:, 2] = np.nan
    with pytest.raises(ValueError, match=r"design column 'x2' is all NaN"):
        est.fit(bad, y)
    bad = X.copy()
    bad[7, 4] = np.inf
    with pytest.raises(
        ValueError, match=r"X contains NaN or infinity in column 'x4' \(1 of 50 rows\)"
    ):
        est.fit(bad, y)
    bad_y = y.copy()
    bad_y[[1, 2]] = np.nan
    with pytest.raises(ValueError, match=r"Input y contains NaN"):  # scikit-learn's check
        est.fit(X, bad_y)
    with pytest.raises(ValueError, match=r"blocks\[0\]: y contains NaN or infinity \(2 of 50"):
        solve_many(est, [(X, bad_y)])
    with pytest.raises(ValueError, match=r"sample_weight contains NaN or infinity"):
        est.fit(X, y, sample_weight=np.full(50, np.nan))


def test_shape_and_weight_errors():
    rng = np.random.default_rng(0)
    X, y = random_problem(rng, n=50)
    est = NonNegativeLeastSquares()
    with pytest.raises(ValueError, match=r"inconsistent numbers of samples: \[50, 49\]"):
        est.fit(X, y[:-1])
    with pytest.raises(ValueError, match=r"sample_weight must have shape \(50,\) to match X"):
        est.fit(X, y, sample_weight=np.ones(49))
    with pytest.raises(ValueError, match=r"sample_weight must be non-negative"):
        est.fit(X, y, sample_weight=-np.ones(50))
    with pytest.raises(ValueError, match=r"sample_weight must not be all zero"):
        est.fit(X, y, sample_weight=np.zeros(50))
    with pytest.raises(ValueError, match=r"fit_intercept=True needs at least 2 rows"):
        NonNegativeLeastSquares(fit_intercept=True).fit(X[:1], y[:1])


@pytest.mark.parametrize(
    ("est", "message"),
    [
        (
            NonNegativeLeastSquares(method="fast"),
            r"method must be one of \['auto', 'exact', 'cvxpy'\], got 'fast'",
        ),
        (NonNegativeRidge(alpha=-1.0), r"alpha must be a non-negative finite number, got -1.0"),
        (NonNegativeLasso(alpha=np.inf), r"alpha must be a non-negative finite number, got inf"),
        (NonNegativeElasticNet(alpha=-0.5), r"alpha must be a non-negative finite number"),
        (NonNegativeElasticNet(l1_ratio=1.5), r"l1_ratio must be a number in \[0, 1\], got 1.5"),
        (NonNegativeElasticNet(l1_ratio=-0.1), r"l1_ratio must be a number in \[0, 1\], got -0.1"),
        (NonNegativeLeastSquares(tol=0.0), r"tol must be a positive finite number, got 0.0"),
        (NonNegativeLeastSquares(solver_options=3), r"solver_options must be a dict"),
    ],
    ids=repr,
)
def test_hyperparameter_errors(est, message):
    X, y = random_problem(np.random.default_rng(0), n=20)
    with pytest.raises(ValueError, match=message):
        est.fit(X, y)
    with pytest.raises(ValueError, match=message):
        solve_many(est, [(X, y)])


# ---------------------------------------------------------------------------------------------
# solver failures
# ---------------------------------------------------------------------------------------------


def test_solver_error_on_iteration_limit():
    X, y = random_problem(np.random.default_rng(0), n=40)
    est = NonNegativeLeastSquares(method="cvxpy", solver_options={"max_iter": 1})
    with pytest.raises(SolverError, match=r"CLARABEL ended with status 'user_limit'"):
        est.fit(X, y)
    assert not hasattr(est, "coef_")
    with pytest.raises(SolverError, match=r"status 'user_limit'"):
        solve_many(est, [(X, y), (X, y)])
    assert issubclass(SolverError, RuntimeError)


def test_solver_options_do_not_leak_into_later_solves():
    X, y = random_problem(np.random.default_rng(0), n=40)
    with pytest.raises(SolverError):
        NonNegativeLeastSquares(method="cvxpy", solver_options={"max_iter": 1}).fit(X, y)
    est = NonNegativeLeastSquares(method="cvxpy").fit(X, y)  # the same cached problem
    np.testing.assert_allclose(est.coef_, so.nnls(X, y)[0], atol=1e-9)


def fake_status(monkeypatch, status):
    """Make every CLARABEL solve report ``status`` (after really solving)."""
    real = engine.solve_clarabel

    def solve(problem, *, accept=("optimal",), **kwargs):
        real(problem, accept=accept, **kwargs)
        if status not in accept:
            raise SolverError(f"CLARABEL ended with status {status!r}")
        return status

    monkeypatch.setattr(engine, "solve_clarabel", solve)


def test_inaccurate_solve_is_kept_only_when_the_polish_certifies_it(monkeypatch):
    X, y = near_collinear(np.random.default_rng(1), 1e-6)
    exact = NonNegativeLasso(alpha=0.01, method="exact").fit(X, y)
    fake_status(monkeypatch, "optimal_inaccurate")
    est = NonNegativeLasso(alpha=0.01).fit(X, y)
    assert (est.status_, est.solver_status_, est.polished_) == (
        "optimal",
        "optimal_inaccurate",
        True,
    )
    np.testing.assert_allclose(est.coef_, exact.coef_, atol=1e-10)
    with pytest.raises(SolverError, match="status 'optimal_inaccurate'"):
        NonNegativeLasso(alpha=0.01, polish=False).fit(X, y)
    monkeypatch.setattr(engine, "_polish", lambda f, t, m, c: (c, np.zeros(len(c), bool)))
    with pytest.raises(SolverError, match=r"could not certify block\(s\) \[0\]"):
        NonNegativeLasso(alpha=0.01).fit(X, y)


def test_lasso_on_an_offset_design_matches_the_exact_path():
    """Columns around 100 (nearly collinear with each other): CLARABEL may stop at its reduced
    tolerances here; the certified polish makes the answer exact either way."""
    rng = np.random.RandomState(42)
    X = rng.normal(loc=100, size=(100, 2))
    y = rng.normal(size=100)
    exact = NonNegativeLasso(alpha=0.01, method="exact").fit(X, y)
    est = NonNegativeLasso(alpha=0.01, method="cvxpy").fit(X, y)
    assert est.status_ == "optimal" and est.polished_
    np.testing.assert_allclose(est.coef_, exact.coef_, atol=1e-12)
    assert est.objective_ == pytest.approx(exact.objective_, rel=1e-12)


@pytest.mark.parametrize("seed", range(20))
def test_active_set_with_linear_cost_matches_support_enumeration(seed):
    """The exact solver behind method='exact' for L1 terms, against brute force over supports."""
    rng = np.random.default_rng(seed)
    k = 5
    R = np.triu(rng.normal(size=(k, k))) + 0.1 * np.eye(k)
    z = rng.normal(size=k)
    m = rng.uniform(0, 1.0, size=k) * (seed % 2)
    coef, converged = engine._active_set(R, z, m)
    assert converged
    best = np.inf
    for mask in range(2**k):
        free = np.array([(mask >> j) & 1 for j in range(k)], dtype=bool)
        s = np.zeros(k)
        if free.any():
            A = R[:, free]
            s[free] = np.linalg.solve(A.T @ A, A.T @ z - m[free] / 2)
        if (s >= 0).all():
            best = min(best, np.sum((R @ s - z) ** 2) + m @ s)
    assert np.sum((R @ coef - z) ** 2) + m @ coef == pytest.approx(best, rel=1e-10, abs=1e-12)


def test_solver_error_when_clarabel_fails(monkeypatch):
    X, y = random_problem(np.random.default_rng(0), n=40)

    def failing_solve(self, *args, **kwargs):
        raise cp.error.SolverError("Solver 'CLARABEL' failed.")

    monkeypatch.setattr(cp.Problem, "solve", failing_solve)
    with pytest.raises(SolverError, match=r"status 'solver_error'"):
        NonNegativeLasso(alpha=0.1).fit(X, y)


def test_solver_error_when_the_exact_path_fails(monkeypatch):
    X, y = random_problem(np.random.default_rng(0), n=40)

    def stuck(A, b, maxiter):
        return np.zeros(A.shape[1]), 0.0, 3

    monkeypatch.setattr(engine, "_nnls_kernel", stuck)
    with pytest.raises(SolverError, match=r"block 0: status 'max_iter'"):
        NonNegativeLeastSquares().fit(X, y)


def test_solve_many_without_checking_its_input_gives_the_same_fit():
    rng = np.random.default_rng(7)
    blocks = [(rng.normal(size=(40, 3)), rng.normal(size=40)) for _ in range(4)]
    checked = solve_many(NonNegativeLeastSquares(), blocks)
    trusted = solve_many(NonNegativeLeastSquares(), blocks, check_input=False)
    np.testing.assert_array_equal(trusted.coef, checked.coef)
    assert trusted.feature_names == checked.feature_names
