"""Expert demonstrations: shapes, determinism, labels (the snapped heuristic direction), the stop
rule's states, DAgger labelling, and the encodings."""

import numpy as np
import pytest

from dogsim.demos import Demonstrations, SnappedExpert, collect_demonstrations, label_states
from dogsim.encodings import ENCODINGS, get_encoding, relative_encoding
from dogsim.env import ACTION_VECTORS, HerdingConfig, HerdingState, observe, snap_to_action
from dogsim.runner import run
from dogsim.shepherd import HeuristicDog

CONFIG = HerdingConfig(max_steps=40)


@pytest.fixture(scope="module")
def demos():
    return collect_demonstrations(n_sheep=8, n_episodes=3, seed=5, config=CONFIG, max_steps=40)


def test_shapes_and_episode_ids(demos):
    expert = run(SnappedExpert(), 8, n_episodes=3, seed=5, max_steps=40)
    n = int(expert.steps.sum())
    assert len(demos) == n
    assert demos.observations.shape == (n, 10) and demos.actions.shape == (n,)
    assert demos.actions.dtype.kind == "i" and set(np.unique(demos.actions)) <= set(range(8))
    assert demos.n_episodes == 3
    for e in range(3):
        rows = demos.episode == e
        np.testing.assert_array_equal(demos.step[rows], np.arange(expert.steps[e]))
    assert (demos.seed == 5).all() and (demos.n_sheep == 8).all() and (demos.round == 0).all()


def test_demonstrations_are_deterministic_under_a_seed(demos):
    again = collect_demonstrations(n_sheep=8, n_episodes=3, seed=5, config=CONFIG, max_steps=40)
    other = collect_demonstrations(n_sheep=8, n_episodes=3, seed=6, config=CONFIG, max_steps=40)
    np.testing.assert_array_equal(again.observations, demos.observations)
    np.testing.assert_array_equal(again.actions, demos.actions)
    assert not np.array_equal(other.observations[:5], demos.observations[:5])


@pytest.mark.parametrize("discrete", [True, False])
def test_labels_are_the_heuristic_direction_snapped_and_observations_the_thesis_values(discrete):
    driver = SnappedExpert() if discrete else HeuristicDog()
    result = run(driver, 8, n_episodes=2, seed=1, max_steps=30, record=True)
    demos = collect_demonstrations(n_sheep=8, n_episodes=2, seed=1, max_steps=30, discrete=discrete)
    rec = result.recording
    state = HerdingState.from_arrays(rec.sheep[demos.step, demos.episode], rec.dog[demos.step, demos.episode])
    command = HeuristicDog().command(state)
    np.testing.assert_array_equal(demos.actions, snap_to_action(command.direction))
    np.testing.assert_array_equal(demos.observations, observe(state))
    np.testing.assert_array_equal(demos.stopped, state.nearest_sheep_distance < 3 * state.config.flock.r_a)
    np.testing.assert_array_equal(demos.collecting, state.collecting)


def test_snapping_goes_to_the_nearest_of_the_eight_directions_and_ties_to_the_lower_index():
    angles = np.deg2rad(np.array([0.0, 22.0, 23.0, 90.0, 179.0, 181.0, 337.0, 338.0]))
    directions = np.stack([np.cos(angles), np.sin(angles)], axis=1) * 3.0
    np.testing.assert_array_equal(snap_to_action(directions), [0, 0, 1, 2, 4, 4, 7, 0])
    # exactly between E and NE, and between S and SE: the lower index
    ties = ACTION_VECTORS[[0, 6]] + ACTION_VECTORS[[1, 7]]
    np.testing.assert_array_equal(snap_to_action(ties), [0, 6])


def test_skipping_the_stopped_states_leaves_out_exactly_those():
    demos = collect_demonstrations(n_sheep=8, n_episodes=2, seed=5, max_steps=150)
    skipped = collect_demonstrations(n_sheep=8, n_episodes=2, seed=5, max_steps=150, stopped="skip")
    assert demos.stopped.any()
    assert len(skipped) == int((~demos.stopped).sum()) and not skipped.stopped.any()
    np.testing.assert_array_equal(skipped.observations, demos.observations[~demos.stopped])


def test_select_concatenate_and_first_episodes(demos):
    both = demos + demos.select(demos.episode == 1)
    assert len(both) == len(demos) + int((demos.episode == 1).sum())
    assert both.n_episodes == 3  # the same episode twice is one episode
    first = demos.first_episodes(2)
    assert first.n_episodes == 2 and set(first.episode.tolist()) == {0, 1}
    assert demos.summary()["n_samples"] == len(demos)
    assert sum(demos.summary()["action_counts"]) == len(demos)


def test_label_states_labels_what_the_learner_visits():
    class West:
        def act(self, observations):
            return np.full(observations.shape[0], 4)

    visited, result = label_states(West(), 8, n_episodes=2, seed=3, max_steps=20, round=2)
    assert len(visited) == 40 and (visited.round == 2).all()
    # the dog went west all the time, and the labels are the heuristic's choices there
    dog_x = visited.observations[:, 6]
    np.testing.assert_allclose(np.diff(dog_x[visited.episode == 0]), -1.5)
    assert len(set(visited.actions.tolist())) > 1
    assert result.success.shape == (2,)


def test_label_states_mixes_the_expert_in_with_probability_beta():
    class North:
        def act(self, observations):
            return np.full(observations.shape[0], 2)

    pure, _ = label_states(North(), 8, n_episodes=2, seed=3, max_steps=20, beta=0.0)
    mixed, _ = label_states(North(), 8, n_episodes=2, seed=3, max_steps=20, beta=1.0)
    expert = collect_demonstrations(8, 2, 3, max_steps=20)
    np.testing.assert_allclose(np.diff(pure.observations[pure.episode == 0, 7]), 1.5)
    np.testing.assert_array_equal(mixed.observations, expert.observations)


def test_the_relative_encoding_is_invariant_to_translation_and_scaled_by_f_n():
    rng = np.random.default_rng(0)
    sheep = rng.uniform(80, 140, size=(3, 12, 2))
    dog = rng.uniform(0, 300, size=(3, 2))
    config = HerdingConfig(goal=(20.0, 30.0))
    shift = np.array([55.0, 70.0])
    a = relative_encoding(HerdingState.from_arrays(sheep, dog, config=config))
    b = relative_encoding(
        HerdingState.from_arrays(sheep + shift, dog + shift, config=HerdingConfig(goal=(75.0, 100.0)))
    )
    np.testing.assert_allclose(a, b, atol=1e-12)
    state = HerdingState.from_arrays(sheep, dog, config=config)
    f_n = 2.0 * 12 ** (2 / 3)
    offset = state.centre - dog
    r = np.linalg.norm(offset, axis=1) / f_n
    np.testing.assert_allclose(a[:, :2], offset / np.linalg.norm(offset, axis=1)[:, None] * (r / (1 + r))[:, None])
    np.testing.assert_allclose(a[:, 2], r / (1 + r))
    assert (a[:, [2, 5, 8]] < 1).all()  # proximities saturate below 1
    np.testing.assert_allclose(a[:, 13], state.furthest_distance / f_n)
    np.testing.assert_array_equal(a[:, 13] > 1, state.collecting)
    np.testing.assert_allclose(a[:, 9:11], (state.centre - state.goal) / state.goal_distance[:, None])
    np.testing.assert_allclose(np.linalg.norm(a[:, 11:13], axis=1), 1.0)
    assert a.shape == (3, ENCODINGS["relative"].n_features)


def test_the_relative_encoding_with_limited_vision_is_of_the_sheep_the_dog_sees():
    sheep = np.array([[[100.0, 100.0], [104.0, 100.0], [180.0, 100.0]]])
    dog = np.array([[90.0, 100.0]])
    limited = relative_encoding(HerdingState.from_arrays(sheep, dog, config=HerdingConfig(vision_radius=20.0)))
    # the same as full vision of the two sheep it sees (N = 2 in f_N)
    np.testing.assert_allclose(limited, relative_encoding(HerdingState.from_arrays(sheep[:, :2], dog)))
    blind = relative_encoding(HerdingState.from_arrays(sheep, np.array([[10.0, 10.0]]),
                                                       config=HerdingConfig(vision_radius=20.0)))
    np.testing.assert_allclose(blind[0, [0, 1, 2, 3, 4, 5, 11, 12, 13]], 0.0)  # sees none: centre = dog
    assert np.isfinite(blind).all()


def test_demonstrations_in_the_relative_encoding():
    demos = collect_demonstrations(8, 2, 1, encoding="relative", max_steps=20)
    assert demos.observations.shape == (40, 14) and demos.encoding == "relative"


def test_bad_arguments_are_refused_by_name(demos):
    with pytest.raises(ValueError, match=r"encoding must be one of \['thesis', 'relative'\], got 'polar'"):
        collect_demonstrations(8, 2, encoding="polar")
    with pytest.raises(ValueError, match="n_episodes must be a positive integer, got 0"):
        collect_demonstrations(8, 0)
    with pytest.raises(ValueError, match="n_sheep must be a positive integer, got 0"):
        collect_demonstrations(0, 2)
    with pytest.raises(ValueError, match="stopped must be one of"):
        collect_demonstrations(8, 2, stopped="drop")
    with pytest.raises(ValueError, match=r"beta must be a probability in \[0, 1\], got 1.5"):
        label_states("heuristic", 8, 2, beta=1.5)
    with pytest.raises(ValueError, match=r"actions must have shape \(3,\) like the observations, got \(2,\)"):
        Demonstrations(np.zeros((3, 10)), np.zeros(2, int), *(np.zeros(3, int),) * 7, encoding="thesis")
    with pytest.raises(ValueError, match="parts must share one encoding"):
        Demonstrations.concatenate([demos, collect_demonstrations(8, 1, encoding="relative", max_steps=5)])
    with pytest.raises(ValueError, match="n_episodes must be at most 3, got 4"):
        demos.first_episodes(4)
    with pytest.raises(ValueError, match="encoding must be one of"):
        get_encoding(3)


def test_the_snapped_expert_does_what_it_is_recorded_doing():
    """Default demonstrations: the dog moves dog_speed along the recorded action, every step."""
    result = run(SnappedExpert(), 8, n_episodes=2, seed=2, max_steps=30, record=True)
    demos = collect_demonstrations(n_sheep=8, n_episodes=2, seed=2, max_steps=30)
    rec = result.recording
    moves = rec.dog[demos.step + 1, demos.episode] - rec.dog[demos.step, demos.episode]
    np.testing.assert_allclose(moves, HerdingConfig().dog_speed * ACTION_VECTORS[demos.actions], atol=1e-12)
    with pytest.raises(ValueError, match="discrete must be True or False, got 'yes'"):
        collect_demonstrations(n_sheep=8, n_episodes=1, max_steps=5, discrete="yes")
