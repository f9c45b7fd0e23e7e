"""Tests of forcefit.regressors.time_varying: TimeVaryingCoefficients (time-varying non-negative
fits)."""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.base import clone
from sklearn.exceptions import NotFittedError
from sklearn.utils.estimator_checks import parametrize_with_checks

from forcefit.library import harem as harem_library
from forcefit.regressors import (
    NonNegativeLeastSquares,
    SolverError,
    TimeVaryingCoefficients,
    time_varying,
)
from forcefit.synthetic import DEFAULT_COEFFICIENTS, CoefficientChange, harem

# ---------------------------------------------------------------------------------------------
# problems with a known truth
# ---------------------------------------------------------------------------------------------


def step_problem(
    seed=0, n_frames=400, change=250, rows_per_frame=2, noise=0.1, levels=(0.5, 1.5)
):
    """Three terms; the second jumps from levels[0] to levels[1] at frame ``change``."""
    rng = np.random.default_rng(seed)
    time = np.repeat(np.arange(n_frames), rows_per_frame)
    X = rng.normal(size=(time.size, 3))
    truth = np.tile([1.0, levels[0], 0.3], (n_frames, 1))
    truth[change:, 1] = levels[1]
    y = np.einsum("rk,rk->r", X, truth[time]) + noise * rng.normal(size=time.size)
    return X, y, time, truth


def objective(X, y, time, coef, times, penalty, alpha, w=None):
    """The documented objective, from the raw rows."""
    w = np.ones(y.size) if w is None else w
    c = coef[np.searchsorted(times, time)]
    loss = 0.5 * np.sum(w * (y - np.einsum("rk,rk->r", X, c)) ** 2)
    step = np.diff(coef, axis=0)
    if penalty == "tv":
        return loss + alpha * np.abs(step).sum()
    return loss + 0.5 * alpha * np.sum(step**2 / np.diff(times)[:, None])


# ---------------------------------------------------------------------------------------------
# recovered truth
# ---------------------------------------------------------------------------------------------


def test_tv_recovers_a_step_change():
    X, y, time, truth = step_problem()
    model = TimeVaryingCoefficients("tv", alphas=6).fit(X, y, time=time)
    (found,) = model.change_points(max_points=1)
    assert abs(found - 250) <= 3
    assert model.alpha_ in model.cv_results_["alphas"]
    before = model.coef_[model.times_ < 240].mean(axis=0)
    after = model.coef_[model.times_ >= 260].mean(axis=0)
    np.testing.assert_allclose(before, truth[0], rtol=0.04, atol=0.02)
    np.testing.assert_allclose(after, truth[-1], rtol=0.04, atol=0.02)
    # piecewise constant: far from the change, the paths are flat
    assert np.ptp(model.coef_[20:230], axis=0).max() < 0.05


def test_l2_gives_a_smooth_transition():
    X, y, time, truth = step_problem()
    tv = TimeVaryingCoefficients("tv", alphas=6).fit(X, y, time=time)
    l2 = TimeVaryingCoefficients("l2", alphas=6).fit(X, y, time=time)
    jump = truth[-1, 1] - truth[0, 1]
    # the TV path takes the step in one or two frames, the l2 path spreads it out
    assert np.abs(np.diff(tv.coef_[:, 1])).max() > 0.5 * jump
    assert np.abs(np.diff(l2.coef_[:, 1])).max() < 0.2 * jump
    rise = np.flatnonzero(
        (l2.coef_[:, 1] > truth[0, 1] + 0.1 * jump) & (l2.coef_[:, 1] < truth[-1, 1] - 0.1 * jump)
    )
    assert rise.size >= 5 and 250 - 40 <= rise.min() and rise.max() <= 250 + 40
    # away from the change both levels are recovered
    np.testing.assert_allclose(l2.coef_[100, 1], truth[0, 1], atol=0.1)
    np.testing.assert_allclose(l2.coef_[350, 1], truth[-1, 1], atol=0.1)


@pytest.mark.parametrize("method", ["clarabel", "cvxpy"])
def test_large_alpha_gives_the_stationary_nnls(method):
    X, y, time, _ = step_problem(n_frames=120, change=60)
    nnls = NonNegativeLeastSquares().fit(X, y).coef_
    tv = TimeVaryingCoefficients("tv", alpha=1e6, method=method).fit(X, y, time=time)
    np.testing.assert_allclose(tv.coef_, np.tile(nnls, (120, 1)), atol=1e-6)
    # the l2 path tends to the constant like 1 / alpha
    errors = [
        np.abs(
            TimeVaryingCoefficients("l2", alpha=alpha, method=method).fit(X, y, time=time).coef_
            - nnls
        ).max()
        for alpha in (1e7, 1e8)
    ]
    assert errors[0] < 1e-3
    assert 5 < errors[0] / errors[1] < 20


def test_alpha_max_of_the_default_grid_is_already_constant():
    X, y, time, _ = step_problem(n_frames=150, change=70)
    model = TimeVaryingCoefficients("tv", alphas=3, cv=3).fit(X, y, time=time)
    top = model.cv_results_["alphas"][-1]
    nnls = np.tile(NonNegativeLeastSquares().fit(X, y).coef_, (150, 1))
    # at alpha_max the optimum is constant but degenerate (a subgradient sits on its bound), so
    # the interior point gets it to about sqrt(tol); above it, to round-off
    at_top = TimeVaryingCoefficients("tv", alpha=top).fit(X, y, time=time)
    np.testing.assert_allclose(at_top.coef_, nnls, atol=1e-4)
    above = TimeVaryingCoefficients("tv", alpha=2 * top).fit(X, y, time=time)
    np.testing.assert_allclose(above.coef_, nnls, atol=1e-8)
    below = TimeVaryingCoefficients("tv", alpha=0.7 * top).fit(X, y, time=time)
    assert np.ptp(below.coef_, axis=0).max() > 1e-3


def test_coefficients_are_non_negative_and_zero_where_the_truth_is():
    rng = np.random.default_rng(3)
    time = np.repeat(np.arange(200), 2)
    X = rng.normal(size=(400, 3))
    truth = np.tile([1.0, 0.0, 0.5], (200, 1))
    truth[100:, 2] = 0.0
    # a negative pull on term 1: unconstrained, its coefficient would be about -0.3
    y = np.einsum("rk,rk->r", X, truth[time]) - 0.3 * X[:, 1] + 0.05 * rng.normal(size=400)
    for penalty in ("tv", "l2"):
        model = TimeVaryingCoefficients(penalty, alpha=5.0).fit(X, y, time=time)
        assert (model.coef_ >= 0).all()
        assert np.mean(model.coef_[:, 1] < 1e-6) > 0.95  # held at the bound
    tv = TimeVaryingCoefficients("tv", alpha=5.0).fit(X, y, time=time)
    assert np.abs(tv.coef_[120:, 2]).max() < 0.05


@pytest.mark.parametrize("penalty", ["tv", "l2"])
def test_clarabel_and_cvxpy_paths_agree(penalty):
    # 8 rows per frame and 3 terms: every frame's loss is strictly convex, the optimum unique
    X, y, time, _ = step_problem(seed=5, n_frames=60, change=25, rows_per_frame=8, noise=0.3)
    alpha = 3.0 if penalty == "tv" else 30.0
    fast = TimeVaryingCoefficients(penalty, alpha=alpha).fit(X, y, time=time)
    ref = TimeVaryingCoefficients(penalty, alpha=alpha, method="cvxpy").fit(X, y, time=time)
    np.testing.assert_allclose(fast.coef_, ref.coef_, atol=1e-6)
    np.testing.assert_allclose(fast.objective_, ref.objective_, rtol=1e-9)
    assert fast.solver_status_ == "Solved" and ref.solver_status_ == "optimal"
    assert fast.status_ == ref.status_ == "optimal"
    # the objective is the documented one, computed from the raw (uncompressed) rows
    np.testing.assert_allclose(
        fast.objective_, objective(X, y, time, fast.coef_, fast.times_, penalty, alpha), rtol=1e-10
    )


@pytest.mark.parametrize(("penalty", "form"), [("tv", "tv-dual"), ("l2", "banded")])
def test_the_fallback_forms_give_the_same_fit(monkeypatch, penalty, form):
    """When the fast form fails (here: one iteration allowed), the next form solves it."""
    X, y, time, _ = step_problem(seed=5, n_frames=60, change=25, rows_per_frame=8, noise=0.3)
    alpha = 3.0 if penalty == "tv" else 30.0
    fast = TimeVaryingCoefficients(penalty, alpha=alpha).fit(X, y, time=time)
    monkeypatch.setitem(time_varying._FAST_SETTINGS, form, {"max_iter": 1})
    used = []
    original = time_varying._ClarabelTimeProblem._coefficients

    def spy(self, form, solution):
        used.append(form)
        return original(self, form, solution)

    monkeypatch.setattr(time_varying._ClarabelTimeProblem, "_coefficients", spy)
    fallback = TimeVaryingCoefficients(penalty, alpha=alpha).fit(X, y, time=time)
    assert used == (["tv"] if penalty == "tv" else ["split"])
    assert fast.solver_status_ == fallback.solver_status_ == "Solved"
    np.testing.assert_allclose(fallback.coef_, fast.coef_, atol=1e-6)
    np.testing.assert_allclose(fallback.objective_, fast.objective_, rtol=1e-9)


def test_cross_validation_is_deterministic_and_picks_from_the_grid():
    X, y, time, _ = step_problem(n_frames=200, change=120)
    grid = [0.01, 0.1, 1.0, 10.0, 100.0]
    a = TimeVaryingCoefficients("tv", alphas=grid, cv=4, selection="min").fit(X, y, time=time)
    b = TimeVaryingCoefficients("tv", alphas=grid, cv=4, selection="min").fit(X, y, time=time)
    results = a.cv_results_
    assert a.alpha_ == grid[int(np.argmin(results["mean_test_mse"]))]
    assert results["test_mse"].shape == (5, 4)
    np.testing.assert_array_equal(results["test_mse"], b.cv_results_["test_mse"])
    np.testing.assert_array_equal(a.coef_, b.coef_)
    np.testing.assert_allclose(
        results["stderr_test_mse"], results["test_mse"].std(axis=1) / 2.0, rtol=1e-12
    )
    # blocks of n_times // (4 cv) = 12 steps dealt to the folds in turn
    np.testing.assert_array_equal(results["fold"][:30], np.repeat([0, 1, 2], [12, 12, 6]))
    # a tiny weight overfits the noise, a huge one misses the step: both score worse
    assert results["mean_test_mse"][0] > results["mean_test_mse"].min()
    assert results["mean_test_mse"][-1] > results["mean_test_mse"].min()
    # the one-standard-error rule: the largest weight within one standard error of the best
    one_se = TimeVaryingCoefficients("tv", alphas=grid, cv=4).fit(X, y, time=time)
    np.testing.assert_array_equal(one_se.cv_results_["test_mse"], results["test_mse"])
    best = int(np.argmin(results["mean_test_mse"]))
    bound = results["mean_test_mse"][best] + results["stderr_test_mse"][best]
    means = results["mean_test_mse"]
    assert one_se.alpha_ == max(g for g, m in zip(grid, means, strict=True) if m <= bound)
    assert one_se.alpha_ >= a.alpha_
    assert one_se.cv_results_["best_index"] == grid.index(one_se.alpha_)


def test_cross_validation_in_parallel_matches_serial():
    X, y, time, _ = step_problem(n_frames=100, change=60)
    serial = TimeVaryingCoefficients("l2", alphas=3, cv=2).fit(X, y, time=time)
    parallel = TimeVaryingCoefficients("l2", alphas=3, cv=2, n_jobs=2).fit(X, y, time=time)
    np.testing.assert_array_equal(serial.cv_results_["test_mse"], parallel.cv_results_["test_mse"])
    np.testing.assert_array_equal(serial.coef_, parallel.coef_)


def test_harem_change_point_recovered_within_half_a_second():
    base = DEFAULT_COEFFICIENTS[1]  # mare2
    after = base * np.array([0.5, 1.0, 1.0, 1.0, 1.0, 1.0])  # her inertia halves at 10 s
    data, truth = harem(
        n_instances=1,
        durations=[20.0],
        seed=0,
        change=CoefficientChange(0, "mare2", at=10.0, coefficients=list(after)),
    )
    design = harem_library(width=1.0).design(data)
    rows = design.agent == "mare2"
    X, y, frame = design.X[rows], design.y[rows], design.frame[rows]
    model = TimeVaryingCoefficients("tv").fit(X, y, time=frame)
    (found,) = model.change_points(max_points=1)
    assert truth.change_frame == 300
    assert abs(found - truth.change_frame) <= 15  # 0.5 s at 30 fps
    # the levels match the oracle: NNLS told where the change is (inertia split at the true
    # change frame, the other terms shared); it carries the design's own bias, which the
    # truth does not (inertia reads 0.46 after the change, not 0.40)
    late = frame >= truth.change_frame
    oracle = NonNegativeLeastSquares().fit(
        np.column_stack([X[:, 0] * ~late, X[:, 0] * late, X[:, 1:]]), y
    ).coef_
    before = model.coef_[model.times_ < 270].mean(axis=0)
    later = model.coef_[model.times_ >= 330].mean(axis=0)
    np.testing.assert_allclose(
        [before[0], later[0], before[1], before[4]], oracle[[0, 1, 2, 5]], rtol=0.05
    )
    inertia = [model.coef_[model.times_ < 270, 0].mean(), model.coef_[model.times_ >= 330, 0].mean()]
    assert inertia[1] / inertia[0] == pytest.approx(after[0] / base[0], abs=0.1)


# ---------------------------------------------------------------------------------------------
# time handling, weights, prediction
# ---------------------------------------------------------------------------------------------


def test_rows_in_any_order_give_the_same_fit():
    X, y, time, _ = step_problem(n_frames=80, change=40)
    order = np.random.default_rng(1).permutation(y.size)
    a = TimeVaryingCoefficients("tv", alpha=2.0).fit(X, y, time=time)
    b = TimeVaryingCoefficients("tv", alpha=2.0).fit(X[order], y[order], time=time[order])
    np.testing.assert_array_equal(a.times_, b.times_)
    np.testing.assert_allclose(a.coef_, b.coef_, atol=1e-7)


def test_frames_without_rows_are_bridged_by_the_penalty():
    """Leaving frames out equals keeping them with zero weight (the gap-weighted penalty)."""
    X, y, time, _ = step_problem(n_frames=100, change=50, rows_per_frame=4, noise=0.3)
    gap = (time >= 30) & (time < 45)
    w = np.where(gap, 0.0, 1.0)
    for penalty, alpha in (("l2", 20.0), ("tv", 2.0)):
        # tight tol: TV optima with near-zero jumps are degenerate (see test_alpha_max_...)
        model = TimeVaryingCoefficients(penalty, alpha=alpha, tol=1e-11)
        full = clone(model).fit(X, y, time=time, sample_weight=w)
        cut = clone(model).fit(X[~gap], y[~gap], time=time[~gap])
        assert full.times_.size == 100 and cut.times_.size == 85
        kept = np.isin(full.times_, cut.times_)
        np.testing.assert_allclose(full.coef_[kept], cut.coef_, atol=1e-6)
        np.testing.assert_allclose(full.objective_, cut.objective_, rtol=1e-8)
        if penalty == "l2":  # the minimiser in the gap is the linear interpolation
            np.testing.assert_allclose(full.coef_[~kept], cut.coef_at(np.arange(30, 45)), atol=1e-6)


def test_integer_weights_repeat_rows_at_their_time():
    X, y, time, _ = step_problem(n_frames=50, change=20, rows_per_frame=3)
    w = np.random.default_rng(2).integers(1, 4, size=y.size)
    repeat = np.repeat(np.arange(y.size), w)
    a = TimeVaryingCoefficients("l2", alpha=5.0).fit(X, y, time=time, sample_weight=w)
    b = TimeVaryingCoefficients("l2", alpha=5.0).fit(X[repeat], y[repeat], time=time[repeat])
    np.testing.assert_allclose(a.coef_, b.coef_, atol=1e-7)


def test_default_time_is_one_step_per_row():
    X, y, _, _ = step_problem(n_frames=60, change=30, rows_per_frame=1)
    a = TimeVaryingCoefficients("l2", alpha=2.0).fit(X, y)
    b = TimeVaryingCoefficients("l2", alpha=2.0).fit(X, y, time=np.arange(y.size))
    np.testing.assert_array_equal(a.times_, np.arange(60))
    np.testing.assert_allclose(a.coef_, b.coef_)
    np.testing.assert_allclose(a.predict(X), b.predict(X, np.arange(60)))


def test_predict_uses_the_coefficients_of_each_rows_time():
    X, y, time, _ = step_problem(n_frames=40, change=20)
    model = TimeVaryingCoefficients("tv", alpha=1.0).fit(X, y, time=time)
    expected = np.einsum("rk,rk->r", X, model.coef_[time])
    np.testing.assert_allclose(model.predict(X, time), expected)
    # between and beyond the fitted times: linear interpolation, constant extrapolation
    at = np.array([-5, 0, 10, 39, 100])
    c = model.coef_at(at)
    np.testing.assert_array_equal(c[0], model.coef_[0])
    np.testing.assert_array_equal(c[2], model.coef_[10])
    np.testing.assert_array_equal(c[4], model.coef_[-1])
    sparse_model = TimeVaryingCoefficients("l2", alpha=1.0).fit(X[::4], y[::4], time=time[::4] * 2)
    half = sparse_model.coef_at([sparse_model.times_[3] + 2])
    np.testing.assert_allclose(half[0], 0.5 * (sparse_model.coef_[3] + sparse_model.coef_[4]))
    assert model.score(X, y, time) > 0.9


def test_frames_with_more_rows_than_terms_are_compressed_exactly():
    X, y, time, _ = step_problem(n_frames=30, change=15, rows_per_frame=11, noise=0.5)
    w = np.random.default_rng(4).uniform(0.5, 2.0, size=y.size)
    model = TimeVaryingCoefficients("tv", alpha=2.0, tol=1e-11).fit(X, y, time=time, sample_weight=w)
    ref = TimeVaryingCoefficients("tv", alpha=2.0, tol=1e-11, method="cvxpy").fit(
        X, y, time=time, sample_weight=w
    )
    np.testing.assert_allclose(
        model.objective_,
        objective(X, y, time, model.coef_, model.times_, "tv", 2.0, w),
        rtol=1e-10,
    )
    np.testing.assert_allclose(model.coef_, ref.coef_, atol=1e-6)


def test_change_points_merges_a_split_jump_and_thresholds():
    model = TimeVaryingCoefficients("tv", alpha=1.0)
    model.times_ = np.arange(10) * 3
    coef = np.ones((10, 2))
    coef[4:, 0] = 1.4  # a jump split over two steps: 1.0 -> 1.4 -> 2.0
    coef[5:, 0] = 2.0
    coef[8:, 1] = 1.05  # a small one
    model.coef_ = coef
    np.testing.assert_array_equal(model.change_points(), [15, 24])
    np.testing.assert_array_equal(model.change_points(threshold=0.1), [15])
    np.testing.assert_array_equal(model.change_points(max_points=1), [15])
    model.coef_ = np.ones((10, 2))
    assert model.change_points().size == 0


# ---------------------------------------------------------------------------------------------
# errors
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("params", "message"),
    [
        ({"penalty": "l1"}, r"penalty must be one of \['tv', 'l2'\], got 'l1'"),
        ({"alpha": -1.0}, r"alpha must be None or a non-negative finite number, got -1.0"),
        ({"alpha": np.nan}, r"alpha must be None or a non-negative finite number, got nan"),
        ({"method": "exact"}, r"method must be one of \['clarabel', 'cvxpy'\], got 'exact'"),
        ({"cv": 1}, r"cv must be an integer >= 2, got 1"),
        ({"selection": "best"}, r"selection must be one of \['1se', 'min'\], got 'best'"),
        ({"cv_block_length": 0}, r"cv_block_length must be None or a positive integer, got 0"),
        ({"alphas": [1.0, -2.0]}, r"alphas must be finite and non-negative"),
        ({"alphas": 0}, r"alphas must be a positive integer or a grid, got 0"),
        ({"tol": 0.0}, r"tol must be a positive finite number, got 0.0"),
        ({"solver_options": {"bogus": 1}, "alpha": 1.0}, r"'bogus' is not a CLARABEL setting"),
    ],
)
def test_bad_hyperparameters(params, message):
    X, y, time, _ = step_problem(n_frames=40, change=20)
    with pytest.raises(ValueError, match=message):
        TimeVaryingCoefficients(**params).fit(X, y, time=time)


def test_bad_inputs():
    X, y, time, _ = step_problem(n_frames=40, change=20)
    model = TimeVaryingCoefficients(alpha=1.0)
    with pytest.raises(ValueError, match=r"time must have shape \(80,\) to match X, got \(79,\)"):
        model.fit(X, y, time=time[:-1])
    with pytest.raises(ValueError, match=r"time must hold integer frame indices, got 2.5"):
        model.fit(X, y, time=np.where(time == 2, 2.5, time).astype(float))
    with pytest.raises(ValueError, match=r"time contains NaN or infinity \(2 of 80 rows\)"):
        model.fit(X, y, time=np.where(time == 3, np.nan, time))
    with pytest.raises(ValueError, match=r"time must hold integer frame indices, got an array"):
        model.fit(X, y, time=time.astype(str))
    bad = X.copy()
    bad[5, 1] = np.nan
    with pytest.raises(ValueError, match=r"X contains NaN or infinity in column 'x1' \(1 of 80"):
        model.fit(bad, y, time=time)
    with pytest.raises(ValueError, match=r"y contains .*infinity"):
        model.fit(X, np.where(time == 0, np.inf, y), time=time)
    zero = X.copy()
    zero[:, 2] = 0.0
    with pytest.raises(ValueError, match=r"design column 'x2' is identically zero"):
        model.fit(zero, y, time=time)
    with pytest.raises(ValueError, match=r"sample_weight must be non-negative"):
        model.fit(X, y, time=time, sample_weight=-np.ones(80))
    with pytest.raises(ValueError, match=r"needs at least 5 time steps, got 3"):
        TimeVaryingCoefficients().fit(X[:6], y[:6], time=time[:6])
    with pytest.raises(ValueError, match=r"cv_block_length=30 cuts 40 time steps into 2 blocks"):
        TimeVaryingCoefficients(cv_block_length=30).fit(X, y, time=time)
    with pytest.raises(NotFittedError):
        model.predict(X, time)
    fitted = model.fit(X, y, time=time)
    with pytest.raises(ValueError, match=r"time must have shape \(80,\) to match X, got \(3,\)"):
        fitted.predict(X, time[:3])
    with pytest.raises(ValueError, match=r"max_points must be None or a positive integer, got 0"):
        fitted.change_points(max_points=0)
    with pytest.raises(ValueError, match=r"threshold must be a non-negative finite number"):
        fitted.change_points(threshold=-1.0)


@pytest.mark.parametrize("method", ["clarabel", "cvxpy"])
def test_a_solver_failure_raises_with_its_status(method):
    X, y, time, _ = step_problem(n_frames=40, change=20)
    model = TimeVaryingCoefficients(alpha=1.0, method=method, solver_options={"max_iter": 2})
    status = "MaxIterations" if method == "clarabel" else "user_limit"
    with pytest.raises(SolverError, match=f"status '{status}'"):
        model.fit(X, y, time=time)
    assert not hasattr(model, "coef_")


def test_init_stores_parameters_only():
    model = TimeVaryingCoefficients("nope", alpha=-3.0, cv=0, method="x")  # validated in fit
    assert model.get_params() == {
        "penalty": "nope",
        "alpha": -3.0,
        "alphas": None,
        "cv": 0,
        "cv_block_length": None,
        "selection": "1se",
        "method": "x",
        "tol": 1e-9,
        "solver_options": None,
        "n_jobs": None,
    }
    assert clone(model).get_params() == model.get_params()


# ---------------------------------------------------------------------------------------------
# scikit-learn's common estimator checks
# ---------------------------------------------------------------------------------------------

#: scikit-learn-style list of the common checks that are expected to fail, with the reason.
#: Without ``time`` every row is its own time step (row i at time i, in fit and in predict), so
#: the rows' order and number carry meaning that these checks assume they do not.
EXPECTED_FAILED_CHECKS = {
    "check_sample_weight_equivalence_on_dense_data": (
        "without time every row is its own time step: a repeated row is a new time step, not a "
        "doubled weight"
    ),
    "check_methods_sample_order_invariance": (
        "without time, predict puts row i at time i: reordering the rows moves them in time"
    ),
    "check_methods_subset_invariance": (
        "without time, predict puts row i at time i: a subset of the rows lands at other times"
    ),
}

ESTIMATORS = [
    TimeVaryingCoefficients("tv", alpha=1.0),
    TimeVaryingCoefficients("l2", alpha=1.0, method="cvxpy"),
]


@parametrize_with_checks(ESTIMATORS, expected_failed_checks=lambda est: EXPECTED_FAILED_CHECKS)
def test_sklearn_estimator_checks(estimator, check):
    check(estimator)
