"""Tests of forcefit.forecast: rollouts from every start frame, heading errors, turn accuracy."""

from __future__ import annotations

import numpy as np
import pytest

from forcefit.data import Trajectories
from forcefit.forecast import (
    Forecast,
    forecast_headings,
    heading_errors,
    horizon_frames,
    turn_accuracy,
    turn_labels,
    wrap_angle,
)
from forcefit.library import ForceLibrary
from forcefit.model import ForceModel
from forcefit.terms import Inertia, NeighbourAttraction

FPS = 10.0


def straight(n_frames: int = 60) -> Trajectories:
    """Two fish swimming straight at 1 BL/s, side by side."""
    t = np.arange(n_frames)[:, None] / FPS
    a = np.hstack([t, 0.0 * t])
    b = np.hstack([t, 0.0 * t + 3.0])
    return Trajectories(np.stack([a, b], axis=1), FPS, ids=["a", "b"], instance="line")


def circles(n_frames: int = 80) -> Trajectories:
    """Fish "l" swims counter-clockwise (left) on a circle, "r" clockwise (right)."""
    phi = 0.5 * np.arange(n_frames) / FPS  # 0.5 rad/s
    left = np.stack([4.0 * np.cos(phi), 4.0 * np.sin(phi)], axis=1)
    right = np.stack([4.0 * np.cos(-phi), 4.0 * np.sin(-phi) + 20.0], axis=1)
    return Trajectories(np.stack([left, right], axis=1), FPS, ids=["l", "r"], instance="circles")


def inertia_model(data: Trajectories) -> ForceModel:
    return ForceModel(ForceLibrary([Inertia()]), grouping="pooled").fit(data)


def test_inertia_predicts_a_straight_swimmer_exactly():
    data = straight()
    model = inertia_model(data)
    fc = forecast_headings(model, data, horizons=(0.1, 0.5, 1.0))
    table = fc.table
    assert set(table["horizon"]) == {0.1, 0.5, 1.0}
    assert set(table["frames"]) == {1, 5, 10}
    # every start from which 1 s fits (frames 1 ... 60 - 10 - 1) for both fish, every horizon
    assert len(table) == 3 * 2 * len(range(1, 60 - 10))
    np.testing.assert_allclose(table["observed"], 0.0, atol=1e-12)
    np.testing.assert_allclose(table["predicted"], 0.0, atol=1e-12)
    errors = heading_errors({"inertia": fc}, n_boot=50)
    np.testing.assert_allclose(errors["error"], 0.0, atol=1e-12)


def test_turn_labels_on_hand_made_tracks():
    data = circles()
    fc = forecast_headings(inertia_model(data), data, horizons=(1.0,))
    by_fish = fc.table.groupby("agent")["observed"]
    # 0.5 rad/s for 1 s: the heading turns by 0.5 rad, left for "l", right for "r"
    np.testing.assert_allclose(by_fish.get_group("l"), 0.5, atol=1e-9)
    np.testing.assert_allclose(by_fish.get_group("r"), -0.5, atol=1e-9)
    assert list(turn_labels(np.array([0.3, -0.2, 0.0, 1e-12]))) == [1, -1, 0, 0]
    # inertia keeps its heading: no turn predicted, half a point per row
    acc = turn_accuracy({"inertia": fc}, 1.0, n_boot=50)
    assert acc.loc[0, "accuracy"] == 0.5 and acc.loc[0, "no_turn"] == 1.0
    assert acc.loc[0, "left"] == pytest.approx(0.5)
    # a model that knows the turns scores 1, one that turns the wrong way 0
    table = fc.table
    right = Forecast(table.assign(predicted=table["observed"]), fc.horizons)
    wrong = Forecast(table.assign(predicted=-table["observed"]), fc.horizons)
    acc = turn_accuracy({"inertia": fc, "right": right, "wrong": wrong}, 1.0, n_boot=50).set_index("model")
    assert acc.loc["right", "accuracy"] == 1.0 and acc.loc["right", "low"] == 1.0
    assert acc.loc["wrong", "accuracy"] == 0.0
    errors = heading_errors({"inertia": fc, "right": right}, reference="inertia", n_boot=50).set_index("model")
    assert errors.loc["right", "error"] == 0.0
    assert errors.loc["inertia", "error"] == pytest.approx(0.5, abs=1e-9)
    assert errors.loc["right", "improvement"] == pytest.approx(0.5, abs=1e-9)


def test_a_neighbour_model_rolls_the_focal_fish_alone():
    """Only the focal fish moves by the model; its neighbour replays the data."""
    data = straight()
    library = ForceLibrary([Inertia(), NeighbourAttraction(0.0, 10.0)])
    model = ForceModel.from_coefficients(
        _coefficients(library, [1.0, 0.5]), library=library
    )
    fc = forecast_headings(model, data, horizons=(0.1, 1.0))
    wide = fc.table.pivot_table(index=["agent", "start"], columns="horizon", values="predicted")
    # attracted towards the other fish: "a" (below) turns left, "b" right, more over 1 s
    a, b = wide.loc["a"], wide.loc["b"]
    assert (a[1.0] > a[0.1]).all() and (a[0.1] > 0).all()
    assert (b[1.0] < b[0.1]).all() and (b[0.1] < 0).all()
    # the neighbour was not moved: what is observed is the data's straight line
    np.testing.assert_allclose(fc.table["observed"], 0.0, atol=1e-12)


def _coefficients(library: ForceLibrary, values: list[float]):
    import pandas as pd

    return pd.DataFrame(
        {"instance": "*", "individual": "*", "term": list(library.names), "value": values}
    )


def test_bad_input():
    data = straight(20)
    model = inertia_model(straight())
    with pytest.raises(ValueError, match=r"horizons must fit in an instance: the longest horizon, 5 s, needs 52 frames .* 'line', has 20"):
        forecast_headings(model, data, horizons=(0.1, 5.0))
    with pytest.raises(ValueError, match="horizons must be a non-empty sequence"):
        forecast_headings(model, data, horizons=(0.0,))
    with pytest.raises(ValueError, match="stride must be a positive integer"):
        forecast_headings(model, data, stride=0)
    with pytest.raises(TypeError, match="model must be a fitted ForceModel"):
        forecast_headings("inertia", data)
    with pytest.raises(ValueError, match=r"forecasts\['m'\] has no scored rows"):
        heading_errors({"m": forecast_headings(model, data, horizons=(0.5,))})  # nobody moves 2 BL
    fc = forecast_headings(model, straight(), horizons=(0.5,))
    with pytest.raises(ValueError, match=r"horizon must be one of the forecasts' horizons \[0.5\], got 1"):
        turn_accuracy({"m": fc}, 1.0)
    with pytest.raises(ValueError, match="reference must be one of the forecasts"):
        heading_errors({"m": fc}, reference="inertia")
    with pytest.raises(ValueError, match="forecasts must be a non-empty mapping"):
        heading_errors({})


def test_helpers():
    np.testing.assert_allclose(wrap_angle(np.array([np.pi + 0.1, -np.pi - 0.1, 0.2])), [-np.pi + 0.1, np.pi - 0.1, 0.2])
    assert horizon_frames(0.1, 28.0) == 3 and horizon_frames(0.01, 28.0) == 1 and horizon_frames(1.0, 32.0) == 32
