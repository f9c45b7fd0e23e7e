import numpy as np
import pytest

from forcefit.metrics import (
    directional_error,
    information_criteria,
    mean_directional_error,
    rollout_rmse,
    velocity_r2,
)


def test_rollout_rmse_is_the_root_of_the_mean_over_time():
    observed = np.zeros((4, 2, 2))
    predicted = observed.copy()
    predicted[:, 0, 0] = [0.0, 1.0, 2.0, 3.0]  # squared errors 0, 1, 4, 9 -> mean 3.5
    predicted[:, 1, 1] = 2.0  # constant offset 2 -> RMSE 2
    rmse = rollout_rmse(predicted, observed)
    np.testing.assert_allclose(rmse, [np.sqrt(3.5), 2.0])


def test_rollout_rmse_skips_missing_frames_and_reports_nan_for_empty_agents():
    observed = np.zeros((3, 2, 2))
    predicted = np.ones((3, 2, 2))
    observed[0, 0] = np.nan
    observed[:, 1] = np.nan
    rmse = rollout_rmse(predicted, observed)
    assert rmse[0] == pytest.approx(np.sqrt(2.0))
    assert np.isnan(rmse[1])


def test_directional_error_known_angles_and_mask():
    data = np.array([[1.0, 0.0], [1.0, 0.0], [1.0, 0.0], [0.0, 0.0]])
    model = np.array([[2.0, 0.0], [0.0, 3.0], [-1.0, 0.0], [1.0, 0.0]])
    err = directional_error(model, data)
    np.testing.assert_allclose(err[:3], [0.0, 1.0, 2.0])
    assert np.isnan(err[3])  # zero data velocity: undefined, not counted
    masked = directional_error(model, data, mask=np.array([True, False, True, True]))
    assert np.isnan(masked[1])
    assert mean_directional_error(
        model, data, mask=np.array([True, False, True, True])
    ) == pytest.approx(1.0)


def test_velocity_r2_perfect_and_mean_predictor():
    rng = np.random.default_rng(0)
    v = rng.normal(size=(50, 3, 2))
    assert velocity_r2(v, v) == pytest.approx(1.0)
    mean = np.broadcast_to(v.reshape(-1, 2).mean(axis=0), v.shape)
    assert velocity_r2(mean, v) == pytest.approx(0.0, abs=1e-12)


def test_information_criteria_penalise_parameters():
    a = information_criteria(10.0, 100, 2)
    b = information_criteria(10.0, 100, 3)
    assert b["aic"] - a["aic"] == pytest.approx(2.0)
    assert b["bic"] - a["bic"] == pytest.approx(np.log(100))


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda: rollout_rmse(np.zeros((3, 2, 2)), np.zeros((3, 3, 2))), "same shape"),
        (
            lambda: rollout_rmse(np.zeros((3, 2)), np.zeros((3, 2))),
            r"shape \(n_frames, n_agents, 2\)",
        ),
        (lambda: directional_error(np.zeros((3, 3)), np.zeros((3, 3))), "axis of length 2"),
        (lambda: mean_directional_error(np.zeros((3, 2)), np.zeros((3, 2))), "no frame"),
        (lambda: information_criteria(-1.0, 10, 2), "rss must be a non-negative finite number, got -1.0"),
        (lambda: information_criteria(1.0, 0, 2), "n_obs must be a positive integer, got 0"),
        (lambda: information_criteria(1.0, 10, -1), "n_params must be a non-negative integer, got -1"),
    ],
)
def test_bad_input(call, match):
    with pytest.raises(ValueError, match=match):
        call()
