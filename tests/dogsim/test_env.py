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


# -- the chapter 3 setup (shepherd_gym's environment), point by point -----------------------

CH3 = HerdingConfig.thesis_chapter3()


def test_chapter3_field_sheep_goal_and_limits():
    assert (CH3.field_origin, CH3.flock.field_size) == (-200.0, 400.0)  # the field [-200, 200]^2
    assert CH3.flock.r_s == 70.0 and CH3.flock.p == 1.0  # r_s 70, no grazing
    f = CH3.flock
    assert (f.h, f.c, f.rho_a, f.rho_s, f.e, f.r_a, f.delta) == (0.5, 1.05, 2.0, 1.0, 0.3, 2.0, 1.0)
    assert CH3.goal_radius == 1.0 and CH3.max_steps == 1500 and CH3.action_repeat == 3
    assert CH3.decision_limit == 500  # at most 500 actions
    assert (CH3.max_goal_distance, CH3.max_spread) == (400.0, 100.0)
    assert HerdingConfig.named("chapter3") == CH3 and HerdingConfig.named("chapter2") == HerdingConfig()
    with pytest.raises(ValueError, match="setup must be one of"):
        HerdingConfig.named("chapter4")


def test_chapter3_actions_move_1_5_on_an_axis_and_1_225_per_axis_on_a_diagonal():
    moves = CH3.action_displacements
    np.testing.assert_allclose(np.abs(moves[0::2]).max(axis=1), 1.5)
    np.testing.assert_allclose(np.abs(moves[1::2]), np.sqrt(1.5))  # 1.2247 per axis
    np.testing.assert_allclose(np.sign(moves), np.sign(ACTION_VECTORS))
    # the chapter 2 task's moves are dog_speed along the unit vectors, as before
    np.testing.assert_array_equal(HerdingConfig().action_displacements, 1.5 * ACTION_VECTORS)


def test_chapter3_starts_flock_centre_uniform_sheep_within_50_dog_60_away_goal_within_10():
    from dogsim.env import episode_rng, scattered_flock

    sim = HerdingSimulation(n_sheep=25, episodes=200, seed=3, config=CH3)
    state = sim.state
    for e in (0, 7, 199):  # the stream's order: centre, sheep, headings, dog's angle, goal
        rng = episode_rng(3, e)
        sheep, _, centre = scattered_flock(rng, 25, -200.0, 200.0, 50.0)
        angle = rng.uniform(0.0, 2.0 * np.pi)
        goal = rng.uniform(-10.0, 10.0, size=2)
        np.testing.assert_array_equal(state.sheep[e], sheep)
        np.testing.assert_allclose(state.dog[e], centre + 60.0 * np.array([np.cos(angle), np.sin(angle)]))
        np.testing.assert_array_equal(state.goal[e], goal)
    spans = state.sheep.max(axis=1) - state.sheep.min(axis=1)
    assert (spans <= 100.0).all() and spans.mean() > 85.0  # uniform in a +-50 square
    middles = (state.sheep.max(axis=1) + state.sheep.min(axis=1)) / 2
    assert (np.abs(middles) <= 250.0).all() and middles.min() < -150.0 and middles.max() > 150.0
    assert (np.abs(state.goal) <= 10.0).all() and np.unique(state.goal[:, 0]).size == 200
    assert not state.done.any()


def test_chapter3_every_sheep_steps_1_every_step():
    sim = HerdingSimulation(n_sheep=10, episodes=4, seed=0, config=CH3)
    before = sim.state.sheep
    after = sim.step(np.zeros((4, 2))).sheep
    np.testing.assert_allclose(np.linalg.norm(after - before, axis=-1), 1.0)


def test_chapter3_failures_end_the_episode_without_success():
    far = HerdingSimulation(n_sheep=5, episodes=3, seed=0, config=CH3.replace(max_goal_distance=1.0))
    state = far.step(np.zeros((3, 2)))
    assert state.done.all() and not state.success.any() and (state.steps == 1).all()
    spread = HerdingSimulation(n_sheep=5, episodes=3, seed=0, config=CH3.replace(max_spread=1.0))
    state = spread.step(np.zeros((3, 2)))
    assert state.done.all() and not state.success.any()
    env = HerdingEnv(n_sheep=5, config=CH3.replace(max_spread=1.0))
    env.reset(seed=0)
    _, _, terminated, truncated, info = env.step(0)
    assert terminated and not truncated and not info["success"] and info["steps"] == 1


def test_chapter3_each_action_lasts_three_steps_in_the_env_and_the_runner():
    env = HerdingEnv(n_sheep=5, config=CH3)
    env.reset(seed=1)
    start = env.state.dog[0].copy()
    _, _, _, _, info = env.step(1)  # NE
    assert info["steps"] == 3
    np.testing.assert_allclose(env.state.dog[0] - start, 3 * np.sqrt(1.5))
    calls = []

    def still_east(observations):
        calls.append(len(observations))
        return np.zeros(len(observations), dtype=int)

    result = run(still_east, 5, 2, 0, config=CH3.replace(max_steps=30))
    assert len(calls) == 10 and (result.steps == 30).all()


def test_chapter3_expert_is_the_snapped_heuristic_at_1_5_without_stop_rule():
    from dogsim.demos import SnappedExpert

    # a sheep 1 m from the dog: the heuristic's stop rule holds, the snapped expert still moves
    sheep = np.array([[[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]])
    state = HerdingState.from_arrays(sheep, np.array([[0.0, -1.0]]), config=CH3)
    command = SnappedExpert().command(state)
    assert np.linalg.norm(command.displacement) > 1.4
    assert any(np.allclose(command.displacement[0], m) for m in CH3.action_displacements)


def test_chapter3_env_passes_check_env_and_stays_within_bounds():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(HerdingEnv(n_sheep=3, config=CH3.replace(max_steps=60)))
    env = HerdingEnv(n_sheep=5, config=CH3.replace(max_steps=90))
    observation, _ = env.reset(seed=2)
    done = False
    while not done:
        assert env.observation_space.contains(observation)
        observation, _, terminated, truncated, _ = env.step(2)
        done = terminated or truncated


def test_chapter3_bad_input_names_the_value():
    with pytest.raises(ValueError, match=r"start_spread must be at most half the field.s side \(200\) .*, got 250"):
        HerdingConfig.thesis_chapter3(start_spread=250.0)
    with pytest.raises(ValueError, match=r"goal must lie in the field \[-200, 200.0\]\^2, got \(195, 0\) \+- 10"):
        HerdingConfig.thesis_chapter3(goal=(195.0, 0.0))
    with pytest.raises(ValueError, match="action_repeat must be a positive integer, got 0"):
        HerdingConfig(action_repeat=0)
    assert set(HerdingConfig().to_dict()) == {"flock", "goal", "goal_radius", "max_steps", "dog_speed"}


def test_several_dogs_start_apart_and_move_by_their_own_displacements():
    config = HerdingConfig(n_dogs=3)
    sim = HerdingSimulation(20, episodes=4, seed=1, config=config)
    dogs = sim.state.dogs
    assert dogs.shape == (4, 3, 2) and sim.state.dog.shape == (4, 2)
    gaps = np.linalg.norm(dogs[:, :, None] - dogs[:, None, :], axis=-1)[:, [0, 0, 1], [1, 2, 2]]
    assert (gaps >= config.dog_separation).all()
    # the first dog's start is the single-dog start (the same draws), and so is the flock
    alone = HerdingSimulation(20, episodes=4, seed=1)
    np.testing.assert_array_equal(alone.state.dog, dogs[:, 0])
    np.testing.assert_array_equal(alone.state.sheep, sim.state.sheep)
    move = np.zeros((4, 3, 2))
    move[:, 1] = [0.0, 1.5]
    state = sim.step(move)
    np.testing.assert_allclose(state.dogs - dogs, move)
    np.testing.assert_allclose(state.dog_headings[:, 1], [[0.0, 1.0]] * 4)
    with pytest.raises(ValueError, match=r"displacement must have shape \(4, 3, 2\), got \(4, 2\)"):
        sim.step(np.zeros((4, 2)))


def test_bad_dogs_and_vision_are_refused_by_name():
    with pytest.raises(ValueError, match="n_dogs must be a positive integer, got 0"):
        HerdingConfig(n_dogs=0)
    with pytest.raises(ValueError, match="n_dogs must be a positive integer, got -2"):
        HerdingConfig(n_dogs=-2)
    with pytest.raises(ValueError, match=r"n_dogs must be at most 397 \(the dogs start at least 3 r_a = 6 apart in the field \[0, 300\]\^2\), got 1000"):
        HerdingConfig(n_dogs=1000)
    with pytest.raises(ValueError, match="vision_radius must be None or a positive finite number, got 0"):
        HerdingConfig(vision_radius=0.0)
    with pytest.raises(ValueError, match=r"view_angle must be None or a number in \(0, 360\], got 400"):
        HerdingConfig(view_angle=400.0)
    with pytest.raises(ValueError, match="HerdingEnv moves one dog: config.n_dogs must be 1, got 2"):
        HerdingEnv(config=HerdingConfig(n_dogs=2))
    assert "n_dogs" not in HerdingConfig().to_dict() and HerdingConfig(n_dogs=2).to_dict()["n_dogs"] == 2


def test_observations_with_limited_vision_are_of_the_sheep_the_dog_sees():
    from dogsim.env import observe

    sheep = np.array([[[100.0, 100.0], [104.0, 100.0], [180.0, 100.0]]])
    config = HerdingConfig(vision_radius=20.0)
    state = HerdingState.from_arrays(sheep, np.array([[90.0, 100.0]]), config=config)
    obs = observe(state)
    np.testing.assert_allclose(obs[0, :4], [102.0, 100.0, 100.0, 100.0])  # centre of the two seen
    assert obs[0, 8] == pytest.approx(2.0)
    blind = HerdingState.from_arrays(sheep, np.array([[10.0, 10.0]]), config=config)
    np.testing.assert_allclose(observe(blind)[0, [0, 1, 2, 3, 8]], [10.0, 10.0, 10.0, 10.0, 0.0])
    full = HerdingState.from_arrays(sheep, np.array([[[90.0, 100.0], [10.0, 10.0]]]))
    assert observe(full).shape == (1, 2, 10) and observe(full, dog=1).shape == (1, 10)
    np.testing.assert_allclose(observe(full, dog=1)[0, 6:8], [10.0, 10.0])
