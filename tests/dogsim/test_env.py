"""The gymnasium env: API conformance, the thesis's observation and actions, seeding, and that it
is the batched simulator with one episode."""

import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from dogsim.env import (
    ACTION_NAMES,
    ACTION_VECTORS,
    ENV_ID,
    OBSERVATION_NAMES,
    HerdingConfig,
    HerdingEnv,
    HerdingSimulation,
    HerdingState,
    observe,
    snap_to_action,
)
from dogsim.flock import FlockParams
from dogsim.runner import run


def towards_driving_side(observations):
    """A deterministic observation policy: head for a point 10 m behind the centre."""
    centre, goal, dog = observations[:, 0:2], observations[:, 4:6], observations[:, 6:8]
    away = centre - goal
    target = centre + 10.0 * away / np.linalg.norm(away, axis=1, keepdims=True)
    return snap_to_action(target - dog)


def test_check_env_passes_with_warnings_as_errors():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(gymnasium.make(ENV_ID, n_sheep=10).unwrapped)
        check_env(HerdingEnv(n_sheep=3, config=HerdingConfig(max_steps=50)))


def test_spaces():
    env = HerdingEnv(n_sheep=25)
    assert env.action_space == gymnasium.spaces.Discrete(8)
    assert env.observation_space.shape == (10,)
    assert np.all(np.isfinite(env.observation_space.low)) and np.all(np.isfinite(env.observation_space.high))
    assert len(OBSERVATION_NAMES) == 10 and ACTION_NAMES[:3] == ("E", "NE", "N")


def test_the_actions_are_the_eight_compass_directions_in_order():
    np.testing.assert_allclose(np.linalg.norm(ACTION_VECTORS, axis=1), 1.0)
    angles = np.degrees(np.arctan2(ACTION_VECTORS[:, 1], ACTION_VECTORS[:, 0])) % 360
    np.testing.assert_allclose(angles, np.arange(8) * 45.0, atol=1e-12)
    env = HerdingEnv(n_sheep=5)
    env.reset(seed=0)
    for action in range(8):
        before = env.state.dog[0].copy()
        env.step(action)
        np.testing.assert_allclose(env.state.dog[0] - before, 1.5 * ACTION_VECTORS[action], atol=1e-12)


def test_snap_to_action_picks_the_nearest_direction():
    directions = np.array([[1.0, 0.1], [0.2, 5.0], [-3.0, -2.9], [0.0, -1.0], [1.0, -1.2]])
    np.testing.assert_array_equal(snap_to_action(directions), [0, 2, 5, 6, 7])
    rng = np.random.default_rng(0)
    random = rng.normal(size=(500, 2))
    snapped = snap_to_action(random)
    cosine = (random @ ACTION_VECTORS.T) / np.linalg.norm(random, axis=1, keepdims=True)
    np.testing.assert_allclose(cosine[np.arange(500), snapped], cosine.max(axis=1))
    assert np.all(cosine[np.arange(500), snapped] >= np.cos(np.pi / 8) - 1e-12)
    # ties go to the lower index; no direction snaps to action 0
    np.testing.assert_array_equal(snap_to_action(np.array([[1.0, np.tan(np.pi / 8) * 1.0], [0.0, 0.0]])), [0, 0])
    with pytest.raises(ValueError, match=r"directions must have shape \(n_episodes, 2\), got \(2,\)"):
        snap_to_action(np.array([1.0, 0.0]))
    with pytest.raises(ValueError, match="directions must be finite"):
        snap_to_action(np.array([[np.nan, 0.0]]))


def test_the_observation_is_the_thesis_ten_values():
    sheep = np.array([[[10.0, 10.0], [12.0, 10.0], [11.0, 16.0]]])
    state = HerdingState.from_arrays(sheep, np.array([[40.0, 5.0]]), config=HerdingConfig(goal=(3.0, 4.0)))
    obs = observe(state)[0]
    centre = np.array([11.0, 12.0])
    np.testing.assert_allclose(obs[0:2], centre)
    np.testing.assert_allclose(obs[2:4], [11.0, 16.0])  # furthest from the centre
    np.testing.assert_allclose(obs[4:6], [3.0, 4.0])
    np.testing.assert_allclose(obs[6:8], [40.0, 5.0])
    np.testing.assert_allclose(obs[8], 4.0)
    np.testing.assert_allclose(obs[9], np.hypot(8.0, 8.0))


def test_env_reproduces_the_batched_runner_for_the_same_episode_seed():
    config = HerdingConfig(max_steps=80)
    result = run(towards_driving_side, 12, n_episodes=4, seed=5, config=config, record=True)
    rec = result.recording
    env = HerdingEnv(n_sheep=12, config=config)
    for episode in (0, 2):
        obs, info = env.reset(seed=5, options={"episode": episode})
        assert info["episode"] == episode and info["seed"] == 5
        t = 0
        np.testing.assert_array_equal(env.state.sheep[0], rec.sheep[0, episode])
        done = False
        while not done:
            obs, reward, terminated, truncated, info = env.step(int(towards_driving_side(obs[None])[0]))
            t += 1
            done = terminated or truncated
            np.testing.assert_array_equal(env.state.sheep[0], rec.sheep[t, episode])
            np.testing.assert_array_equal(env.state.dog[0], rec.dog[t, episode])
        assert t == result.steps[episode]
        assert terminated == bool(result.success[episode])


def test_reset_seeds_the_episode_family():
    env = HerdingEnv(n_sheep=8)
    first, info0 = env.reset(seed=11)
    second, info1 = env.reset()
    assert (info0["episode"], info1["episode"]) == (0, 1)
    np.testing.assert_array_equal(env.reset(seed=11)[0], first)
    np.testing.assert_array_equal(env.reset(seed=11, options={"episode": 1})[0], second)
    simulation = HerdingSimulation(8, episodes=2, seed=11)
    np.testing.assert_array_equal(observe(simulation.state), np.stack([first, second]))
    assert not np.array_equal(env.reset(seed=12)[0], first)
    unseeded = HerdingEnv(n_sheep=8)
    _, info = unseeded.reset()
    replay = HerdingEnv(n_sheep=8)
    np.testing.assert_array_equal(
        replay.reset(seed=info["seed"])[0], observe(unseeded.state)[0]
    )


def test_reward_termination_and_truncation():
    # the goal right on the start square: the flock's centre is close to it from the start
    config = HerdingConfig(goal=(112.5, 112.5), goal_radius=25.0, max_steps=40)
    env = HerdingEnv(n_sheep=30, config=config)
    obs, _ = env.reset(seed=0)
    distance = obs[9]
    _, reward, terminated, truncated, info = env.step(0)
    assert reward == pytest.approx(distance - env.state.goal_distance[0])
    assert terminated and not truncated and info["success"] and info["steps"] == 1
    with pytest.raises(RuntimeError, match="the episode has ended"):
        env.step(0)
    far = HerdingEnv(n_sheep=5, config=HerdingConfig(max_steps=3))
    far.reset(seed=0)
    outcomes = [far.step(4)[2:4] for _ in range(3)]
    assert outcomes == [(False, False), (False, False), (False, True)]


def test_observations_stay_within_the_declared_bounds():
    config = HerdingConfig(max_steps=150)
    env = HerdingEnv(n_sheep=6, config=config)
    rng = np.random.default_rng(3)
    obs, _ = env.reset(seed=1)
    done = False
    while not done:
        assert env.observation_space.contains(obs)
        obs, _, terminated, truncated, _ = env.step(int(rng.integers(8)))
        done = terminated or truncated
    assert env.observation_space.contains(obs)


def test_render_returns_an_rgb_picture():
    env = HerdingEnv(n_sheep=10, render_mode="rgb_array")
    env.reset(seed=0)
    env.step(3)
    frame = env.render()
    assert frame.shape == (480, 480, 3) and frame.dtype == np.uint8
    assert frame.min() < 100 and frame.max() > 200
    assert HerdingEnv(n_sheep=2).render() is None


def test_bad_input_is_refused_by_name():
    with pytest.raises(ValueError, match="n_sheep must be a positive integer, got -4"):
        HerdingEnv(n_sheep=-4)
    with pytest.raises(ValueError, match=r"goal must lie in the field \[0, 300\.0\]\^2, got \(400, 0\)"):
        HerdingConfig(goal=(400.0, 0.0))
    with pytest.raises(ValueError, match=r"goal must be finite, got \(nan, 0\.0\)"):
        HerdingConfig(goal=(np.nan, 0.0))
    with pytest.raises(ValueError, match="goal must be a pair of numbers"):
        HerdingConfig(goal=(1.0, 2.0, 3.0))
    with pytest.raises(ValueError, match="goal_radius must be a positive finite number, got -1"):
        HerdingConfig(goal_radius=-1)
    with pytest.raises(ValueError, match="max_steps must be a positive integer, got 0"):
        HerdingConfig(max_steps=0)
    with pytest.raises(ValueError, match="render_mode must be None or one of"):
        HerdingEnv(render_mode="human")
    env = HerdingEnv(n_sheep=3)
    with pytest.raises(RuntimeError, match="call reset"):
        env.step(0)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action must be an integer in 0\.\.7, got 8"):
        env.step(8)
    with pytest.raises(ValueError, match="seed must be a non-negative integer, got -1"):
        env.reset(seed=-1)
    with pytest.raises(ValueError, match="unknown reset options"):
        env.reset(options={"sheep": 3})
    sheep = np.zeros((1, 3, 2))
    sheep[0, 1, 1] = np.nan
    with pytest.raises(ValueError, match=r"positions must be finite, got nan at index \(0, 1, 1\)"):
        HerdingState.from_arrays(sheep, np.zeros((1, 2)))
    with pytest.raises(ValueError, match="episodes must not be empty"):
        HerdingSimulation(3, episodes=[])
    with pytest.raises(ValueError, match=r"displacement must have shape \(2, 2\), got \(2,\)"):
        HerdingSimulation(3, episodes=2).step(np.zeros(2))
    with pytest.raises(ValueError, match="displacement must be finite"):
        HerdingSimulation(3, episodes=2).step(np.array([[0.0, 0.0], [np.inf, 0.0]]))


def test_local_attraction_option_reaches_the_flock():
    config = HerdingConfig(flock=FlockParams(n_neighbours=5), max_steps=5)
    result = run("heuristic", 12, n_episodes=2, seed=0, config=config)
    assert result.steps.tolist() == [5, 5]
