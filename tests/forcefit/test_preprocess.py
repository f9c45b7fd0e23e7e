"""Tests of forcefit.preprocess: filtering, gap filling, drift correction, units, moving mask."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.signal import butter, filtfilt

from forcefit.data import Trajectories, TrajectorySet
from forcefit.preprocess import (
    DEFAULT_CUTOFF_HZ,
    MovingMask,
    complete_pieces,
    correct_drift,
    fill_gaps,
    lowpass,
    moving_mask,
    residual_cutoff,
    to_body_lengths,
)

FPS = 30.0


def _sines(freqs, n_frames=900, n_agents=2):
    """Every agent and axis a sum of unit sines at ``freqs`` (Hz), with its own phase."""
    t = np.arange(n_frames) / FPS
    phase = np.arange(n_agents * 2).reshape(n_agents, 2) * 0.7
    positions = sum(np.sin(2 * np.pi * f * t[:, None, None] + phase) for f in freqs)
    return positions, t, phase


def _amplitude(signal, t, freq):
    """Amplitude of the component at ``freq`` by projection on sine and cosine."""
    c = 2 * np.mean(signal * np.cos(2 * np.pi * freq * t))
    s = 2 * np.mean(signal * np.sin(2 * np.pi * freq * t))
    return np.hypot(c, s)


# ------------------------------------------------------------------------------ lowpass


def test_lowpass_keeps_a_slow_sine_and_removes_a_fast_one():
    positions, t, _ = _sines([0.5, 8.0])
    out = lowpass(Trajectories(positions, fps=FPS), cutoff=DEFAULT_CUTOFF_HZ).positions
    middle = slice(150, 750)  # whole periods of both sines, away from the ends
    for agent in range(2):
        for axis in range(2):
            signal = out[middle, agent, axis]
            assert _amplitude(signal, t[middle], 0.5) == pytest.approx(1.0, abs=0.02)
            assert _amplitude(signal, t[middle], 8.0) < 0.01
    slow, _, _ = _sines([0.5])
    np.testing.assert_allclose(out[middle], slow[middle], atol=0.02)


def test_lowpass_matches_filtfilt_and_leaves_the_input_alone():
    positions, _, _ = _sines([0.3, 5.0], n_frames=200, n_agents=3)
    traj = Trajectories(positions, fps=FPS)
    out = lowpass(traj, cutoff=3.0, order=2)
    b, a = butter(2, 3.0 / (FPS / 2))
    np.testing.assert_allclose(out.positions, filtfilt(b, a, positions, axis=0), atol=1e-12)
    np.testing.assert_array_equal(traj.positions, positions)


def test_lowpass_filters_each_finite_run_and_never_spreads_nan():
    positions, _, _ = _sines([0.5, 8.0], n_frames=300)
    positions[100:110, 0] = np.nan  # a gap in agent 0
    positions[200:206, 1, 0] = np.nan  # x of agent 1 only, twice, which leaves a run
    positions[211:, 1, 0] = np.nan  # of 5 frames (206-210), too short for filtfilt
    out = lowpass(Trajectories(positions, fps=FPS), cutoff=2.0).positions
    np.testing.assert_array_equal(np.isnan(out), np.isnan(positions))
    b, a = butter(2, 2.0 / (FPS / 2))
    np.testing.assert_allclose(out[:100, 0], filtfilt(b, a, positions[:100, 0], axis=0), atol=1e-12)
    np.testing.assert_allclose(out[110:, 0], filtfilt(b, a, positions[110:, 0], axis=0), atol=1e-12)
    np.testing.assert_allclose(out[:200, 1, 0], filtfilt(b, a, positions[:200, 1, 0]), atol=1e-12)
    np.testing.assert_array_equal(out[206:211, 1, 0], positions[206:211, 1, 0])  # left as it is
    np.testing.assert_allclose(out[:, 1, 1], filtfilt(b, a, positions[:, 1, 1]), atol=1e-12)


def test_lowpass_validation_and_sets():
    traj = Trajectories(np.zeros((50, 1, 2)), fps=FPS, instance="h1")
    with pytest.raises(
        ValueError,
        match=r"Nyquist frequency of instance 'h1' at 30 fps is 15 Hz, "
        r"got cutoff=20 Hz",
    ):
        lowpass(traj, cutoff=20.0)
    with pytest.raises(ValueError, match="cutoff must be in"):
        lowpass(traj, cutoff=0.0)
    with pytest.raises(ValueError, match="order must be a positive integer"):
        lowpass(traj, order=0)
    with pytest.raises(TypeError, match="traj must be Trajectories or a TrajectorySet"):
        lowpass(np.zeros((50, 1, 2)))
    ts = TrajectorySet([traj, traj.replace(instance="h2")])
    assert lowpass(ts).instances == ("h1", "h2")


# ------------------------------------------------------------------------------ fill_gaps


def _gappy():
    """Agent 'a' with a 2-frame gap (frames 2-3) and a 4-frame gap (frames 6-9); 'b' enters late."""
    positions = np.zeros((12, 2, 2))
    positions[:, 0, 0] = np.arange(12.0)
    positions[:, 0, 1] = 2.0 * np.arange(12.0)
    positions[:, 1] = 5.0
    positions[2:4, 0] = np.nan
    positions[6:10, 0] = np.nan
    positions[:3, 1] = np.nan  # leading: never filled
    positions[11, 1] = np.nan  # trailing: never filled
    return Trajectories(positions, fps=10, ids=["a", "b"], instance="h1")


def test_fill_gaps_interpolates_short_gaps_linearly():
    filled = fill_gaps(_gappy(), max_gap=4).positions
    np.testing.assert_allclose(filled[:, 0, 0], np.arange(12.0))
    np.testing.assert_allclose(filled[:, 0, 1], 2.0 * np.arange(12.0))
    assert np.isnan(filled[:3, 1]).all() and np.isnan(filled[11, 1]).all()
    np.testing.assert_array_equal(filled[3:11, 1], 5.0)


def test_fill_gaps_interpolates_between_the_two_observations():
    positions = np.array([[[0.0, 0.0]], [[np.nan, np.nan]], [[np.nan, np.nan]], [[3.0, -6.0]]])
    filled = fill_gaps(Trajectories(positions, fps=1), max_gap=2).positions
    np.testing.assert_allclose(filled[:, 0], [[0, 0], [1, -2], [2, -4], [3, -6]])


def test_fill_gaps_raises_on_a_long_gap_naming_instance_agent_frame_and_length():
    with pytest.raises(
        ValueError,
        match=r"instance 'h1': agent 'a' is missing for 4 frames from "
        r"frame 6, longer than max_gap=3",
    ):
        fill_gaps(_gappy(), max_gap=3)


def test_fill_gaps_keep_leaves_long_gaps_nan():
    filled = fill_gaps(_gappy(), max_gap=3, on_long_gap="keep").positions
    np.testing.assert_allclose(filled[2:4, 0, 0], [2.0, 3.0])
    assert np.isnan(filled[6:10, 0]).all()


def test_fill_gaps_split_cuts_out_long_gaps():
    pieces = fill_gaps(_gappy(), max_gap=3, on_long_gap="split")
    assert isinstance(pieces, TrajectorySet)
    assert pieces.instances == ("h1/0", "h1/1")
    first, second = pieces
    assert first.n_frames == 6 and second.n_frames == 2
    np.testing.assert_allclose(first.positions[:, 0, 0], np.arange(6.0))  # short gap filled
    np.testing.assert_allclose(second.positions[:, 0, 0], [10.0, 11.0])
    assert first.fps == 10 and first.ids == ("a", "b")
    one = fill_gaps(_gappy(), max_gap=3, on_long_gap="split", min_frames=3)
    assert one.instances == ("h1/0",)
    whole = fill_gaps(_gappy(), max_gap=4, on_long_gap="split")
    assert whole.instances == ("h1",) and whole[0].n_frames == 12


def test_fill_gaps_on_a_set_and_validation():
    ts = TrajectorySet([_gappy(), _gappy().replace(instance="h2")])
    assert fill_gaps(ts, 3, "split").instances == ("h1/0", "h1/1", "h2/0", "h2/1")
    assert fill_gaps(ts, 4).instances == ("h1", "h2")
    with pytest.raises(ValueError, match=r"on_long_gap must be one of \['raise', 'split', 'keep'\]"):
        fill_gaps(_gappy(), 3, "bridge")
    with pytest.raises(ValueError, match="max_gap must be a non-negative integer"):
        fill_gaps(_gappy(), -1)
    with pytest.raises(ValueError, match="max_gap must be a non-negative integer"):
        fill_gaps(_gappy(), 2.5)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10_000), st.integers(0, 6))
def test_fill_gaps_property_observations_untouched_and_fills_on_segments(seed, max_gap):
    rng = np.random.default_rng(seed)
    positions = rng.normal(size=(30, 3, 2))
    positions[rng.random((30, 3)) < 0.3] = np.nan
    traj = Trajectories(positions, fps=10)
    filled = fill_gaps(traj, max_gap, on_long_gap="keep").positions
    observed = np.isfinite(positions)
    np.testing.assert_array_equal(filled[observed], positions[observed])
    # every filled value lies between the two observations around it, coordinate-wise
    new = np.isfinite(filled) & ~observed
    for frame, agent, axis in np.argwhere(new):
        column = positions[:, agent, axis]
        before = column[:frame][np.isfinite(column[:frame])][-1]
        after = column[frame + 1 :][np.isfinite(column[frame + 1 :])][0]
        low, high = min(before, after), max(before, after)
        assert low - 1e-12 <= filled[frame, agent, axis] <= high + 1e-12


# ------------------------------------------------------------------------------ correct_drift


def _rotate(points, angle):
    c, s = np.cos(angle)[:, None], np.sin(angle)[:, None]
    out = np.empty_like(points)
    out[..., 0] = c * points[..., 0] - s * points[..., 1]
    out[..., 1] = s * points[..., 0] + c * points[..., 1]
    return out


def _drifting(seed=3, n_frames=50):
    """World positions of a herder, two followers and three rocks, seen by a drifting camera."""
    rng = np.random.default_rng(seed)
    world = np.cumsum(rng.normal(scale=0.1, size=(n_frames, 6, 2)), axis=0)
    world[:, 3:] = np.array([[10.0, -4.0], [-7.0, 3.0], [2.0, 9.0]])  # rocks stand still
    angle = np.concatenate([[0.0], np.cumsum(rng.normal(scale=0.05, size=n_frames - 1))])
    shift = np.concatenate([[[0.0, 0.0]], np.cumsum(rng.normal(size=(n_frames - 1, 2)), axis=0)])
    seen = _rotate(world, angle) + shift[:, None]
    ids = ["S", "m1", "m2", "rock1", "rock2", "rock3"]
    return world, Trajectories(seen, fps=FPS, ids=ids, herder="S", instance="d1")


def test_correct_drift_undoes_a_known_rotation_and_translation():
    world, traj = _drifting()
    corrected = correct_drift(traj, ["rock1", "rock2", "rock3"])
    assert corrected.ids == ("S", "m1", "m2") and corrected.herder_id == "S"
    np.testing.assert_allclose(corrected.positions, world[:, :3], atol=1e-9)
    two = correct_drift(traj, ["rock1", "rock3"])  # two points are enough
    assert two.ids == ("S", "m1", "m2", "rock2")
    np.testing.assert_allclose(two.positions, world[:, [0, 1, 2, 4]], atol=1e-9)  # rock2 stays


@settings(max_examples=30, deadline=None)
@given(st.floats(-np.pi, np.pi), st.floats(-100, 100), st.floats(-100, 100))
def test_correct_drift_is_invariant_to_a_rigid_motion_of_the_whole_video(angle, dx, dy):
    _, traj = _drifting(n_frames=5)
    moved = _rotate(traj.positions, np.full(5, angle)) + np.array([dx, dy])
    a = correct_drift(traj, ["rock1", "rock2"]).positions
    b = correct_drift(traj.replace(positions=moved), ["rock1", "rock2"]).positions
    # both are in the frame of their own first frame, which differ by the same rigid motion
    np.testing.assert_allclose(b, _rotate(a, np.full(5, angle)) + np.array([dx, dy]), atol=1e-8)


def _signed_area(p):
    (ax, ay), (bx, by), (cx, cy) = p
    return (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)


def test_correct_drift_never_reflects():
    # At frame 1 the references are the mirror image of frame 0, which a reflection would map
    # exactly. The fit must stay a rotation: agents that copy the references keep the signed area
    # (orientation) and the side lengths of their triangle as seen at frame 1.
    refs = np.array([[1.0, 0.5], [-1.0, 0.0], [0.5, -2.0]])
    positions = np.zeros((2, 6, 2))
    positions[0, :3] = refs
    positions[0, 3:] = refs
    positions[1] = positions[0] * [1.0, -1.0]
    traj = Trajectories(positions, fps=1, ids=["c1", "c2", "c3", "r1", "r2", "r3"])
    out = correct_drift(traj, ["r1", "r2", "r3"])
    assert out.ids == ("c1", "c2", "c3")
    seen, corrected = positions[1, :3], out.positions[1]
    assert _signed_area(corrected) == pytest.approx(_signed_area(seen))
    assert np.sign(_signed_area(corrected)) == -np.sign(_signed_area(refs))
    sides = lambda p: np.linalg.norm(p - np.roll(p, 1, axis=0), axis=1)  # noqa: E731
    np.testing.assert_allclose(sides(corrected), sides(seen))
    np.testing.assert_allclose(corrected.mean(axis=0), refs.mean(axis=0), atol=1e-12)


def test_correct_drift_validation():
    _, traj = _drifting(n_frames=5)
    with pytest.raises(ValueError, match=r"reference_ids \['rock9'\] are not among the ids"):
        correct_drift(traj, ["rock1", "rock9"])
    with pytest.raises(ValueError, match="needs at least 2 reference points"):
        correct_drift(traj, ["rock1"])
    with pytest.raises(ValueError, match="the herder 'S' cannot be a stationary reference"):
        correct_drift(traj, ["rock1", "S"])
    positions = np.array(traj.positions)
    positions[3, 4] = np.nan
    with pytest.raises(
        ValueError, match="reference point 'rock2' of instance 'd1' is not finite at frame 3"
    ):
        correct_drift(traj.replace(positions=positions), ["rock1", "rock2"])
    positions = np.array(traj.positions)
    positions[:, 4] = positions[:, 3]
    with pytest.raises(ValueError, match="coincide at frame 0"):
        correct_drift(traj.replace(positions=positions), ["rock1", "rock2"])


# ------------------------------------------------------------------------------ to_body_lengths


def test_to_body_lengths():
    traj = Trajectories(np.full((3, 2, 2), 84.0), fps=FPS, units="px", body_length=42.0)
    bl = to_body_lengths(traj)
    assert bl.units == "BL" and bl.body_length is None
    np.testing.assert_array_equal(bl.positions, 2.0)
    np.testing.assert_array_equal(to_body_lengths(traj, 21.0).positions, 4.0)
    with pytest.raises(ValueError, match="already in body lengths"):
        to_body_lengths(bl)
    with pytest.raises(ValueError, match="has no body_length; pass body_length=... in px"):
        to_body_lengths(traj.replace(body_length=None))
    with pytest.raises(ValueError, match="body_length must be a positive finite number"):
        to_body_lengths(traj, -3.0)
    ts = TrajectorySet([traj.replace(instance="a"), traj.replace(instance="b")])
    out = to_body_lengths(ts, {"b": 84.0})
    np.testing.assert_array_equal(out["a"].positions, 2.0)
    np.testing.assert_array_equal(out["b"].positions, 1.0)


# ------------------------------------------------------------------------------ moving_mask


def _field():
    """3 s at 10 fps: herder S walks, 'stand' jitters in place, 'walk' walks at 1 BL/s, 'stop'
    walks 2.5 BL in 1 s and then stands."""
    n = 31
    t = np.arange(n) / 10.0
    positions = np.zeros((n, 4, 2))
    positions[:, 0, 0] = t
    positions[:, 1, 0] = 0.003 * (-1.0) ** np.arange(n)  # 0.06 BL/s of jitter
    positions[:, 2, 0] = t
    positions[:, 3, 0] = np.minimum(t, 1.0) * 2.5
    return Trajectories(positions, fps=10, ids=["S", "stand", "walk", "stop"], herder="S")


def test_moving_mask_on_a_hand_example():
    mask = moving_mask(_field())
    assert isinstance(mask, MovingMask) and mask.ids == ("S", "stand", "walk", "stop")
    assert mask.min_displacement == 2.0 and mask.min_speed == 0.2 and mask.instance == "0"
    np.testing.assert_array_equal(mask.individuals, [False, False, True, True])
    assert mask.frames.shape == (31, 4)
    assert not mask.frames[:, :2].any()  # herder never, standing individual never
    np.testing.assert_array_equal(mask.frames[:, 2], np.arange(31) < 30)  # last frame: no velocity
    np.testing.assert_array_equal(mask.frames[:, 3], np.arange(31) < 10)  # moving only for 1 s
    with pytest.raises(ValueError, match="read-only"):
        mask.frames[0, 0] = True


def test_moving_mask_thresholds_units_and_sets():
    traj = _field()
    assert moving_mask(traj, min_displacement=3.5).individuals.tolist() == [False] * 4
    assert moving_mask(traj, min_displacement=0.0, min_speed=0.0).individuals.tolist() == [
        False,
        True,
        True,
        True,
    ]
    px = traj.replace(positions=traj.positions * 40, units="px", body_length=40.0)
    with pytest.raises(
        ValueError, match="default thresholds are in body lengths, but instance '0' is in 'px'"
    ):
        moving_mask(px)
    np.testing.assert_array_equal(
        moving_mask(px, min_displacement=80.0, min_speed=8.0).frames, moving_mask(traj).frames
    )
    masks = moving_mask(TrajectorySet([traj, traj.replace(instance="1")]))
    assert [m.instance for m in masks] == ["0", "1"]


def test_moving_mask_missing_frames_are_false():
    traj = _field()
    positions = np.array(traj.positions)
    positions[5, 2] = np.nan
    mask = moving_mask(traj.replace(positions=positions))
    assert not mask.frames[4:6, 2].any() and mask.frames[6, 2]


# -- the residual analysis of the cut-off -----------------------------------------------------
def test_residual_cutoff_recovers_the_noise_level():
    rng = np.random.default_rng(0)
    t = np.arange(600) / 30.0
    signal = np.stack([5 * np.sin(np.pi * t), 3 * np.cos(0.6 * np.pi * t)], axis=-1)
    for sigma in (0.02, 0.05):
        positions = signal[:, None, :] + sigma * rng.normal(size=(600, 1, 2))
        choice = residual_cutoff(Trajectories(positions, 30.0))
        assert 0.8 * sigma < choice.noise_rms < 1.3 * sigma
        assert 0.5 < choice.cutoff < 5.0  # above the 0.5 Hz signal, far below Nyquist
        assert choice.cutoffs.shape == choice.residuals.shape == (45,)
        assert np.all(np.diff(choice.residuals) < 0)  # filtering less leaves less residual


def test_residual_cutoff_refuses_mixed_frame_rates_and_noiseless_data():
    t = np.arange(300) / 30.0
    smooth = np.stack([np.sin(t), np.cos(t)], axis=-1)[:, None, :]
    mixed = TrajectorySet([Trajectories(smooth, 30.0, instance="a"),
                           Trajectories(smooth, 25.0, instance="b")])
    with pytest.raises(ValueError, match=r"needs one frame rate, got \[25.0, 30.0\]"):
        residual_cutoff(mixed)
    with pytest.raises(ValueError, match="found no tracking-noise level"):
        residual_cutoff(Trajectories(smooth, 30.0))
    with pytest.raises(ValueError, match="n_cutoffs must be an integer >= 4"):
        residual_cutoff(Trajectories(smooth, 30.0), n_cutoffs=2)


def test_complete_pieces_fill_split_and_trim():
    positions = np.cumsum(np.ones((60, 2, 2)), axis=0)
    positions[:3, 1] = np.nan  # the second animal found late: trimmed
    positions[20:22, 0] = np.nan  # a short gap: filled
    positions[40:46, 0] = np.nan  # a long gap: split there
    pieces = complete_pieces(Trajectories(positions, 30.0), max_gap=3, min_frames=5)
    assert [p.n_frames for p in pieces] == [37, 14]
    assert all(np.isfinite(p.positions).all() for p in pieces)
    np.testing.assert_array_equal(pieces[1].positions, positions[46:])
    kept = complete_pieces(Trajectories(positions, 30.0), 3, on_long_gap="keep", min_frames=5)
    assert [p.n_frames for p in kept] == [57]
    assert len(complete_pieces(Trajectories(positions, 30.0), 3, min_frames=40)) == 0
    with pytest.raises(ValueError, match=r"on_long_gap must be one of \['split', 'keep'\]"):
        complete_pieces(Trajectories(positions, 30.0), 3, on_long_gap="raise")
