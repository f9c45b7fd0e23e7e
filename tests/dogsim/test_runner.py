"""The batched runner: reproducibility whatever the batch, frozen finished episodes, the controller
and observation-policy protocols, recording and DAgger-style labelling."""

import numpy as np
import pytest

from dogsim.env import ACTION_VECTORS, HerdingConfig, HerdingState, observe, snap_to_action
from dogsim.flock import FlockParams
from dogsim.runner import PolicyController, as_controller, run
from dogsim.shepherd import DogCommand, HeuristicDog


class ConstantPolicy:
    """An observation policy that always takes one action (picklable: defined at module level)."""

    def __init__(self, action):
        self.action = action
        self.calls = []

    def act(self, observations):
        self.calls.append(observations.shape)
        return np.full(observations.shape[0], self.action)


class RelativePolicy:
    """A policy with its own encoding: the dog relative to the centre."""

    def __init__(self):
        self.seen = []

    def observe(self, state):
        return state.dog - state.centre

    def __call__(self, encoded):
        self.seen.append(encoded.copy())
        return snap_to_action(-encoded)  # head for the centre


def test_an_episode_is_the_same_alone_or_in_any_batch():
    config = HerdingConfig(goal=(40.0, 40.0), max_steps=250)
    batch = run(HeuristicDog(), 15, n_episodes=6, seed=3, config=config, record=True)
    assert len(set(batch.steps.tolist())) > 1  # episodes end at different times
    for episodes in ([4], [5, 4, 0]):
        other = run(HeuristicDog(), 15, seed=3, episodes=episodes, config=config, record=True)
        for row, episode in enumerate(episodes):
            last = int(batch.steps[episode])
            assert other.steps[row] == last and other.success[row] == batch.success[episode]
            np.testing.assert_array_equal(
                other.recording.sheep[: last + 1, row], batch.recording.sheep[: last + 1, episode]
            )
            np.testing.assert_array_equal(other.recording.dog[: last + 1, row], batch.recording.dog[: last + 1, episode])


def test_the_same_seed_gives_identical_runs_and_another_seed_does_not():
    a = run("heuristic", 10, n_episodes=3, seed=9, max_steps=60, record=True)
    b = run("heuristic", 10, n_episodes=3, seed=9, max_steps=60, record=True)
    c = run("heuristic", 10, n_episodes=3, seed=10, max_steps=60, record=True)
    np.testing.assert_array_equal(a.recording.sheep, b.recording.sheep)
    assert not np.array_equal(a.recording.sheep[0], c.recording.sheep[0])


def test_finished_episodes_are_frozen():
    config = HerdingConfig(goal=(40.0, 40.0), max_steps=250)
    result = run(HeuristicDog(), 20, n_episodes=5, seed=1, config=config, record=True)
    rec = result.recording
    assert result.success.any() and result.steps.min() < rec.sheep.shape[0] - 1
    for e, last in enumerate(result.steps):
        np.testing.assert_array_equal(rec.sheep[last:, e], np.broadcast_to(rec.sheep[last, e], rec.sheep[last:, e].shape))
        np.testing.assert_array_equal(rec.dog[last:, e], np.broadcast_to(rec.dog[last, e], rec.dog[last:, e].shape))
    np.testing.assert_array_equal(result.final_state.steps, result.steps)


def test_observation_policies_get_one_call_per_step_for_the_running_episodes():
    policy = ConstantPolicy(action=2)  # north
    result = run(policy, 8, n_episodes=4, seed=0, max_steps=20, record=True)
    assert len(policy.calls) == 20 and policy.calls[0] == (4, 10)
    np.testing.assert_allclose(np.diff(result.recording.dog, axis=0), np.broadcast_to([0.0, 1.5], (20, 4, 2)), atol=1e-12)


def test_a_policy_may_bring_its_own_encoding():
    policy = RelativePolicy()
    result = run(policy, 8, n_episodes=3, seed=4, max_steps=5, record=True)
    rec = result.recording
    np.testing.assert_allclose(policy.seen[0], rec.dog[0] - rec.centre[0])
    assert policy.seen[0].shape == (3, 2)


def test_dagger_labels_are_the_heuristics_choice_in_the_states_the_learner_visits():
    config = HerdingConfig(max_steps=30)
    learner = ConstantPolicy(action=5)
    observers = {"observation": observe, "relative": lambda s: s.dog - s.centre}
    result = run(learner, 12, n_episodes=3, seed=2, config=config, record=True, labeller="heuristic", observers=observers)
    labelled, rec = result.labelled, result.recording
    assert len(labelled) == 3 * 30
    e, t = labelled.episode, labelled.step
    state = HerdingState.from_arrays(rec.sheep[t, e], rec.dog[t, e], config=config)
    expert = HeuristicDog().command(state)
    np.testing.assert_array_equal(labelled.direction, expert.direction)
    np.testing.assert_array_equal(labelled.label, snap_to_action(expert.direction))
    np.testing.assert_array_equal(labelled.collecting, state.collecting)
    np.testing.assert_array_equal(labelled.observations["observation"], observe(state))
    np.testing.assert_allclose(labelled.observations["relative"], rec.dog[t, e] - rec.centre[t, e])
    # the learner drove: the dog went south-west all along
    np.testing.assert_allclose(np.diff(rec.dog, axis=0), np.broadcast_to(1.5 * ACTION_VECTORS[5], (30, 3, 2)), atol=1e-12)


def test_demonstrations_of_the_heuristic_itself():
    result = run("heuristic", 10, n_episodes=2, seed=0, max_steps=40, labeller="heuristic", record=True)
    labelled = result.labelled
    assert len(labelled) == int(result.steps.sum())
    moves = np.diff(result.recording.dog, axis=0)[labelled.step, labelled.episode]
    moving = np.linalg.norm(moves, axis=1) > 0
    np.testing.assert_array_equal(snap_to_action(moves[moving]), labelled.label[moving])


def test_controllers_may_return_bare_displacements():
    class East:
        def command(self, state):
            return np.tile([1.0, 0.0], (state.n_episodes, 1))

    result = run(East(), 5, n_episodes=2, seed=0, max_steps=3, record=True)
    np.testing.assert_allclose(result.recording.dog[-1] - result.recording.dog[0], [[3.0, 0.0], [3.0, 0.0]])


def test_adapters():
    heuristic = HeuristicDog()
    assert as_controller(heuristic) is heuristic
    assert isinstance(as_controller("heuristic"), HeuristicDog)
    assert isinstance(as_controller(ConstantPolicy(1)), PolicyController)
    result = run(ConstantPolicy(6), 4, n_episodes=2, seed=0, max_steps=3, record=True)
    np.testing.assert_allclose(result.recording.dog[1] - result.recording.dog[0], [[0.0, -1.5], [0.0, -1.5]], atol=1e-12)


def test_bad_policies_and_arguments_are_refused_by_name():
    # the runner takes dogs and names, not files: a saved policy is read by dogsim.policies first
    with pytest.raises(ValueError, match=r"unknown policy 'dog.joblib': expected 'heuristic', .*dogsim.policies.load_policy"):
        run("dog.joblib", 3, n_episodes=1)
    with pytest.raises(ValueError, match=r"the policy must return actions in 0\.\.7, got 9"):
        run(ConstantPolicy(9), 3, n_episodes=2, seed=0, max_steps=2)
    with pytest.raises(ValueError, match=r"the policy must return 2 actions, shape \(2,\), got shape \(3,\)"):
        run(lambda obs: np.zeros(3, int), 3, n_episodes=2, seed=0, max_steps=2)
    with pytest.raises(ValueError, match="the policy must return integer actions in 0..7, got dtype float64"):
        run(lambda obs: np.full(obs.shape[0], 0.5), 3, n_episodes=2, seed=0, max_steps=2)
    with pytest.raises(ValueError, match=r"the controller must return displacements of shape \(2, 2\), got \(2,\)"):
        run(type("Bad", (), {"command": lambda self, s: DogCommand(np.zeros(2), np.zeros(2))})(), 3, n_episodes=2, seed=0)
    with pytest.raises(ValueError, match="n_sheep must be a positive integer, got 0"):
        run("heuristic", 0)
    with pytest.raises(ValueError, match="n_episodes must be a positive integer, got -5"):
        run("heuristic", 5, n_episodes=-5)
    with pytest.raises(ValueError, match="seed must be a non-negative integer, got -1"):
        run("heuristic", 5, seed=-1)
    with pytest.raises(TypeError, match="a policy must have act"):
        run(42, 5)


def test_local_attraction_episodes_are_the_same_alone_or_in_a_batch():
    # 45 sheep: the nearest-neighbour search goes through the tree over all episodes at once
    config = HerdingConfig(flock=FlockParams(n_neighbours=7), max_steps=40)
    batch = run("heuristic", 45, n_episodes=4, seed=8, config=config, record=True)
    alone = run("heuristic", 45, seed=8, episodes=[2], config=config, record=True)
    np.testing.assert_array_equal(alone.recording.sheep[:, 0], batch.recording.sheep[:, 2])


def test_the_block_length_of_the_random_draws_never_changes_a_trajectory(monkeypatch):
    import dogsim.env

    config = HerdingConfig(max_steps=60)
    reference = run("heuristic", 15, n_episodes=6, seed=12, config=config, record=True)
    # small blocks: 3 steps per block for the batch of 6, 20 steps for one episode alone
    monkeypatch.setattr(dogsim.env, "_BLOCK_NUMBERS", 600)
    batch = run("heuristic", 15, n_episodes=6, seed=12, config=config, record=True)
    alone = run("heuristic", 15, seed=12, episodes=[3], config=config, record=True)
    np.testing.assert_array_equal(batch.recording.sheep, reference.recording.sheep)
    np.testing.assert_array_equal(alone.recording.sheep[:, 0], reference.recording.sheep[:, 3])
