import numpy as np
import pandas as pd
import pytest

from forcefit.datasets import load_harem
from forcefit.library import harem as harem_library
from forcefit.library import instance_frames
from forcefit.model import ForceModel
from forcefit.synthetic import (
    DEFAULT_COEFFICIENTS,
    DURATION_MEAN,
    DURATION_RANGE,
    SPREAD_RANGE,
    CoefficientChange,
    harem,
    mean_pairwise_distance,
    summary,
)

CLEAN = {"measurement_noise": 0.0, "smoothing_cutoff": 0, "process_noise": 0.0}


@pytest.fixture(scope="module")
def default_harem():
    return load_harem(return_truth=True)


@pytest.fixture(scope="module")
def clean_harem():
    """Noise-free, unsmoothed: the data are exactly the model's motion."""
    return harem(n_instances=3, seed=4, durations=[5.0, 6.0, 7.0], resting_probability=0.3, **CLEAN)


# -- shapes and metadata ---------------------------------------------------------------------------
def test_default_harem_shapes_ids_herder_units(default_harem):
    data, truth = default_harem
    assert len(data) == 12
    assert data.instances == tuple(str(b) for b in range(12))
    for traj in data:
        assert traj.positions.shape == (traj.n_frames, 7, 2)
        assert traj.ids == ("stallion", "mare1", "mare2", "mare3", "mare4", "mare5", "mare6")
        assert traj.herder == 0 and traj.herder_id == "stallion"
        assert traj.units == "BL" and traj.fps == 30.0
        assert np.isfinite(traj.positions).all()
    assert truth.library == harem_library(width=1.0)
    assert truth.radii == {"repulsion": 4.0, "attraction": 7.0, "herder": 9.0, "synchronisation": 10.0}
    assert set(truth.resting) == set(data.instances)
    for direction in truth.push_direction.values():
        assert np.linalg.norm(direction) == pytest.approx(1.0)


def test_truth_tables(default_harem):
    data, truth = default_harem
    names = list(truth.library.names)
    shared = truth.shared.pivot(index="individual", columns="term", values="value")
    np.testing.assert_array_equal(shared.loc[[f"mare{m}" for m in range(1, 7)], names], DEFAULT_COEFFICIENTS)
    np.testing.assert_array_equal(truth.coefficients("mare3"), DEFAULT_COEFFICIENTS[2])
    with pytest.raises(KeyError, match="unknown individual 'mare9'"):
        truth.coefficients("mare9")
    # specific rows for exactly the mares that do not rest, equal to the shared ones
    pairs = set(zip(truth.specific["instance"], truth.specific["individual"], strict=True))
    expected = {
        (t.instance, i) for t in data for i in t.follower_ids if i not in truth.resting[t.instance]
    }
    assert pairs == expected
    merged = truth.specific.merge(truth.shared, on=["individual", "term"], suffixes=("", "_shared"))
    np.testing.assert_array_equal(merged["value"], merged["value_shared"])


def test_durations_span_the_thesis_range(default_harem):
    data, _ = default_harem
    durations = np.array([t.duration for t in data])
    lo, hi = DURATION_RANGE
    # frames are whole: a duration is within one frame of its target
    assert durations.min() >= lo - 1 / 30 and durations.max() <= hi + 1 / 30
    assert durations.min() == pytest.approx(lo, abs=1 / 30)
    assert durations.max() == pytest.approx(hi, abs=1 / 30)
    assert durations.mean() == pytest.approx(DURATION_MEAN, abs=0.3)


def test_initial_spreads_span_the_thesis_range(default_harem):
    data, _ = default_harem
    table = summary(data)
    spreads = table["initial_mean_pairwise_bl"].to_numpy()
    # measured after measurement noise and smoothing, so only close to the targets
    assert spreads.min() == pytest.approx(SPREAD_RANGE[0], rel=0.05)
    assert spreads.max() == pytest.approx(SPREAD_RANGE[1], rel=0.05)
    assert list(table.columns) == ["instance", "duration_s", "initial_mean_pairwise_bl", "moving_followers"]


def test_given_durations_and_spreads_are_used_exactly():
    data, _ = harem(n_instances=2, seed=1, durations=[3.0, 4.5], spreads=[5.0, 12.0], **CLEAN)
    assert [t.n_frames for t in data] == [91, 136]
    for traj, spread in zip(data, [5.0, 12.0], strict=True):
        assert mean_pairwise_distance(traj.positions[0, 1:]) == pytest.approx(spread, rel=1e-12)


def test_mean_pairwise_distance():
    points = np.array([[0.0, 0.0], [3.0, 0.0], [0.0, 4.0]])
    assert mean_pairwise_distance(points) == pytest.approx((3 + 4 + 5) / 3)


# -- determinism ---------------------------------------------------------------------------------
def test_same_seed_same_data_different_seed_different_data():
    kwargs = {"n_instances": 2, "durations": [3.0, 4.0]}
    a, truth_a = harem(seed=7, **kwargs)
    b, truth_b = harem(seed=7, **kwargs)
    c, _ = harem(seed=np.random.default_rng(7), **kwargs)
    d, truth_d = harem(seed=8, **kwargs)
    assert a.equals(b) and a.equals(c)
    pd.testing.assert_frame_equal(truth_a.specific, truth_b.specific)
    assert truth_a.resting == truth_b.resting
    assert not a.equals(d)
    assert not np.allclose(a[0].positions, d[0].positions)
    assert any(
        not np.array_equal(truth_a.push_direction[k], truth_d.push_direction[k])
        for k in truth_a.push_direction
    )


# -- the truth reproduces the data ----------------------------------------------------------------
def test_rolling_the_true_coefficients_reproduces_clean_data(clean_harem):
    data, truth = clean_harem
    model = ForceModel.from_coefficients(truth.specific, library=truth.library)
    rollouts = model.simulate(data)
    for rollout in rollouts:
        resting = truth.resting[rollout.instance]
        assert [i for i, r in zip(rollout.ids, rollout.rolled, strict=True) if not r] == list(resting)
        np.testing.assert_allclose(rollout.simulated, rollout.observed, rtol=0, atol=1e-9)


def test_true_velocities_are_the_model_frame_by_frame(clean_harem):
    data, truth = clean_harem
    library = truth.library
    for traj in data:
        frames = instance_frames(traj)
        features = library.compute(library.scene(frames))  # (n, N, 2, K)
        rows = truth.specific[truth.specific["instance"] == traj.instance]
        for n, ident in enumerate(frames.ids):
            if ident in truth.resting[traj.instance]:
                continue
            coef = rows[rows["individual"] == ident].set_index("term").loc[list(library.names), "value"]
            predicted = features[:, n] @ coef.to_numpy()
            np.testing.assert_allclose(predicted, frames.velocity[:, n], rtol=0, atol=1e-9)


def test_resting_mares_stand_still_and_moving_mares_move(clean_harem, default_harem):
    data, truth = clean_harem
    assert sum(len(r) for r in truth.resting.values()) > 0
    for traj in data:
        for k, ident in zip(traj.followers, traj.follower_ids, strict=True):
            track = traj.positions[:, k]
            if ident in truth.resting[traj.instance]:
                assert np.ptp(track, axis=0).max() == 0.0
            else:
                assert np.linalg.norm(track - track[0], axis=1).max() >= 2.0
        assert len(traj.follower_ids) - len(truth.resting[traj.instance]) >= 2
    # with noise and smoothing: every non-resting mare of the default harem moves at least 2 BL
    data, truth = default_harem
    table = summary(data).set_index("instance")
    for label, resting in truth.resting.items():
        assert table.loc[label, "moving_followers"] == 6 - len(resting)


def test_the_stallion_drives_the_harem_along_the_push_direction(default_harem):
    data, truth = default_harem
    along = []
    for traj in data:
        centre = traj.positions[:, traj.followers].mean(axis=1)
        along.append((centre[-1] - centre[0]) @ truth.push_direction[traj.instance])
    assert np.mean(np.array(along) > 0) >= 0.75
    assert np.median(along) > 5.0


def test_measurement_noise_and_smoothing():
    kwargs = {"n_instances": 1, "durations": [4.0], "seed": 2, "process_noise": 0.0}
    clean, _ = harem(measurement_noise=0.0, smoothing_cutoff=0, **kwargs)
    noisy, _ = harem(measurement_noise=0.05, smoothing_cutoff=0, **kwargs)
    smooth, _ = harem(measurement_noise=0.05, **kwargs)
    raw_error = noisy[0].positions - clean[0].positions
    assert raw_error.std() == pytest.approx(0.05, rel=0.1)
    smooth_error = smooth[0].positions - clean[0].positions
    assert smooth_error.std() < 0.5 * raw_error.std()


def test_instance_variation_changes_coefficients_between_instances():
    _, truth = harem(n_instances=3, seed=0, durations=[3.0, 3.0, 3.0], instance_variation=0.3)
    table = truth.specific.pivot_table(index=["individual", "term"], columns="instance", values="value")
    nonzero = table[(table > 0).all(axis=1)]
    assert (nonzero.std(axis=1) > 0).all()
    # zeros stay zero
    shared = truth.shared.set_index(["individual", "term"])["value"]
    zero = shared[shared == 0].index
    assert (truth.specific.set_index(["individual", "term"]).loc[zero, "value"] == 0).all()


# -- a mid-instance change ---------------------------------------------------------------------------
def test_coefficient_change_applies_from_the_stated_frame():
    after = [0.5, 1.5, 0.2, 0.0, 0.1, 0.4]
    change = CoefficientChange(instance=1, individual="mare2", at=3.0, coefficients=after)
    data, truth = harem(n_instances=2, seed=5, durations=[5.0, 6.0], change=change, **CLEAN)
    assert truth.change == change and truth.change_frame == 90
    assert "mare2" not in truth.resting["1"]
    before = truth.coefficients("mare2")
    specific = truth.specific.set_index(["instance", "individual", "term"])["value"]
    np.testing.assert_array_equal(
        specific.loc[("1", "mare2")].loc[list(truth.library.names)], before
    )
    traj = data["1"]
    frames = instance_frames(traj)
    n = frames.ids.index("mare2")
    features = truth.library.compute(truth.library.scene(frames))[:, n]  # (n_frames, 2, K)
    velocity = frames.velocity[:, n]
    early = frames.frames < truth.change_frame
    np.testing.assert_allclose(features[early] @ before, velocity[early], atol=1e-9)
    np.testing.assert_allclose(features[~early] @ np.array(after), velocity[~early], atol=1e-9)
    assert not np.allclose(features[~early] @ before, velocity[~early], atol=1e-3)
    # the other instance is untouched by the change
    other = instance_frames(data["0"])
    m = other.ids.index("mare2")
    if "mare2" not in truth.resting["0"]:
        f0 = truth.library.compute(truth.library.scene(other))[:, m]
        np.testing.assert_allclose(f0 @ before, other.velocity[:, m], atol=1e-9)


# -- bad arguments ---------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"n_instances": 0}, "n_instances must be a positive integer, got 0"),
        ({"n_instances": 2.5}, "n_instances must be a positive integer"),
        ({"n_mares": 1}, r"n_mares must be an integer >= 2, got 1"),
        ({"fps": 0}, "fps must be a positive finite number, got 0"),
        ({"n_mares": True}, "n_mares must be an integer >= 2, got True"),
        ({"seed": -1}, "seed must be a non-negative integer, a numpy Generator or None, got -1"),
        ({"process_noise": -0.1}, "process_noise must be a non-negative finite number"),
        ({"measurement_noise": np.inf}, "measurement_noise must be a non-negative finite number"),
        ({"resting_probability": 1.0}, r"resting_probability must be a number in \[0, 1\), got 1.0"),
        ({"instance_variation": -1}, "instance_variation must be a non-negative"),
        ({"stallion_speed": 0}, "stallion_speed must be a positive finite number"),
        ({"chase_distance": -3}, "chase_distance must be a positive finite number"),
        ({"coefficients": np.ones((6, 5))}, r"coefficients must have shape \(n_mares, 6\) = \(6, 6\), got \(6, 5\)"),
        ({"coefficients": -np.ones((6, 6))}, "coefficients must be finite and non-negative"),
        ({"radii": {"herd": 9.0}}, r"unknown radii \['herd'\]; expected keys"),
        ({"durations": [3.0]}, "durations must be 2 positive numbers"),
        ({"durations": [3.0, -1.0]}, "durations must be 2 positive numbers"),
        ({"spreads": [3.0, 0.0]}, "spreads must be 2 positive numbers"),
    ],
)
def test_bad_arguments(kwargs, message):
    args = {"n_instances": 2, "durations": [2.0, 2.0], "seed": 0}
    args.update(kwargs)
    with pytest.raises(ValueError, match=message):
        harem(**args)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (CoefficientChange(2, "mare1", 1.0, [1.0] * 6), r"change.instance must be in \[0, 2\), got 2"),
        (CoefficientChange(0, "mare9", 1.0, [1.0] * 6), r"change.individual 'mare9' is not among \['mare1'"),
        (CoefficientChange(0, "mare1", 1.0, [1.0] * 5), "change.coefficients must be 6 non-negative numbers"),
        (CoefficientChange(0, "mare1", 1.0, [-1.0] * 6), "change.coefficients must be 6 non-negative numbers"),
        (CoefficientChange(0, "mare1", 9.0, [1.0] * 6), r"change.at=9.0 s is outside instance 0 \(duration 2.00 s\)"),
    ],
)
def test_bad_change(change, message):
    with pytest.raises(ValueError, match=message):
        harem(n_instances=2, durations=[2.0, 2.0], seed=0, change=change)
