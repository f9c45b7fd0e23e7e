"""Evaluation: the Wilson interval and the summary of a batch of episodes."""

import json
import math

import numpy as np
import pytest

from dogsim.env import HerdingConfig
from dogsim.evaluate import EvaluationResult, evaluate, wilson_interval
from dogsim.runner import run


@pytest.mark.parametrize(
    ("k", "n", "expected"),
    [
        # Wilson score intervals, z = 1.96 (e.g. Brown, Cai and DasGupta 2001, or statsmodels'
        # proportion_confint(method="wilson"))
        (0, 10, (0.0, 0.27753)),
        (10, 10, (0.72247, 1.0)),
        (5, 10, (0.23659, 0.76341)),
        (1, 1, (0.20654, 1.0)),
    ],
)
def test_wilson_interval_known_values(k, n, expected):
    np.testing.assert_allclose(wilson_interval(k, n), expected, atol=5e-5)


@pytest.mark.parametrize(("k", "n"), [(106, 125), (0, 125), (125, 125), (3, 7), (61, 200)])
def test_wilson_interval_matches_scipy(k, n):
    from scipy.stats import binomtest

    reference = binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
    np.testing.assert_allclose(wilson_interval(k, n), (reference.low, reference.high), rtol=1e-12, atol=1e-15)


def test_wilson_interval_is_the_score_interval():
    # its ends are the proportions p whose score test |k - n p| / sqrt(n p (1 - p)) = 1.96
    k, n, z = 37, 80, 1.959963984540054
    for p in wilson_interval(k, n):
        assert abs(k - n * p) / math.sqrt(n * p * (1 - p)) == pytest.approx(z, rel=1e-9)


def test_wilson_interval_contains_the_rate_exactly_at_the_ends():
    for n in (1, 7, 25, 125, 1000):
        assert wilson_interval(n, n)[1] == 1.0 and wilson_interval(0, n)[0] == 0.0
        for k in range(0, n + 1, max(1, n // 10)):
            low, high = wilson_interval(k, n)
            assert low <= k / n <= high


def test_wilson_interval_refuses_bad_counts():
    with pytest.raises(ValueError, match="trials must be a positive integer, got 0"):
        wilson_interval(0, 0)
    with pytest.raises(ValueError, match=r"successes must be an integer in \[0, trials=5\], got 6"):
        wilson_interval(6, 5)


def test_evaluate_summarises_the_runners_episodes():
    config = HerdingConfig(goal=(40.0, 40.0))
    result = evaluate("heuristic", 12, n_episodes=10, seed=2, max_steps=250, config=config)
    same = run("heuristic", 12, n_episodes=10, seed=2, config=config.replace(max_steps=250))
    np.testing.assert_array_equal(result.success, same.success)
    np.testing.assert_array_equal(result.steps, same.steps)
    assert 0 < result.n_success < 10
    assert result.success_rate == result.success.mean()
    low, high = result.ci95
    assert low < result.success_rate < high
    assert result.median_steps == np.median(result.steps[result.success])
    record = json.loads(json.dumps(result.to_dict()))
    assert record["success_rate"] == result.success_rate and record["ci_method"] == "wilson"
    assert record["steps"] == result.steps.tolist() and record["max_steps"] == 250
    assert "success rate" in result.summary()
    np.testing.assert_array_equal(result.success_within(200), result.success & (result.steps <= 200))


def test_median_steps_is_nan_without_success_and_null_in_json():
    result = EvaluationResult(np.zeros(4, bool), np.full(4, 500), 5, 0, 500, "x", 0.1)
    assert math.isnan(result.median_steps)
    assert result.to_dict()["median_steps"] is None
    assert result.ci95[0] == 0.0


def test_the_paired_difference_compares_two_dogs_on_the_same_episodes():
    from dogsim.evaluate import paired_difference

    difference, low, high = paired_difference([True, True, False, True], [True, False, False, True])
    assert difference == 0.25
    # the differences (0, 1, 0, 0) have sd 0.5: half-width z * 0.5 / sqrt(4)
    assert high - difference == pytest.approx(1.959963984540054 * 0.5 / 2) == difference - low
    assert math.isnan(paired_difference([True], [False])[1])
    with pytest.raises(ValueError, match=r"reference must have the shape of success \(2,\), got \(3,\)"):
        paired_difference([True, False], [True, False, True])
