"""Simulated shepherding as forcefit data: the frames paired as the sheep responded to the dog, and
the sheep library fitted to them recovers Strömbom's weights."""

import numpy as np
import pytest

from dogsim.datasets import herding_trajectories, recording_to_trajectories
from dogsim.env import HerdingConfig, episode_rng
from dogsim.flock import FlockParams, StrombomFlock, initial_flock, noise_from_uniforms
from dogsim.runner import run
from forcefit.library import sheep
from forcefit.model import ForceModel


@pytest.fixture(scope="module")
def episodes():
    return herding_trajectories(n_sheep=25, n_episodes=12, max_steps=300, seed=0)


def test_recording_becomes_a_trajectory_set():
    result = run("heuristic", 5, n_episodes=3, seed=1, max_steps=40, record=True)
    data = recording_to_trajectories(result.recording, result.episode_ids)
    assert len(data) == 3
    for e, traj in enumerate(data):
        assert traj.herder_id == "dog" and traj.units == "m" and traj.fps == 1.0
        assert traj.n_frames == result.steps[e] + 1
        np.testing.assert_array_equal(traj.positions[:, 1:], result.recording.sheep[: traj.n_frames, e])


def replay(traj, seed, episode, config):
    """Each sheep step t -> t + 1 of ``traj`` under the flock rule, with the episode's own noise.

    Returns, per step, the sheep's next positions computed with the dog of frame t and with the
    dog of frame t + 1 of ``traj``, shape (n_steps, n_sheep, 2) each. The headings follow the
    true trajectory (the dog of time t + 1, which the simulator used).
    """
    params = config.flock
    flock = StrombomFlock(params)
    sheep, dog = traj.positions[:, 1:], traj.positions[:, 0]
    rng = episode_rng(seed, episode)  # the simulator's draws, in its order (dogsim.env)
    start, headings = initial_flock(rng, sheep.shape[1], params)
    rng.uniform(0.0, params.field_size, size=2)  # the dog's start
    np.testing.assert_array_equal(start, sheep[0])
    with_frame, with_next = [], []
    for t in range(traj.n_frames - 1):
        noise, graze = noise_from_uniforms(rng.random((1, sheep.shape[1], 2)), params.p)
        moved, _ = flock.step(sheep[t][None], headings[None], dog[t][None], noise, graze)
        with_frame.append(moved[0])
        moved, turned = flock.step(sheep[t][None], headings[None], dog[t + 1][None], noise, graze)
        with_next.append(moved[0])
        headings = turned[0]
    return np.stack(with_frame), np.stack(with_next)


@pytest.fixture(scope="module")
def recorded():
    return run("heuristic", 12, n_episodes=3, seed=4, config=HerdingConfig(), max_steps=150, record=True)


def test_response_pairing_gives_each_sheep_step_the_dog_it_answered(recorded):
    """The dog moves first: the sheep's step from frame t is the flock rule's answer to the dog of
    frame t + 1, and ``pairing="response"`` puts that dog into frame t."""
    state = recording_to_trajectories(recorded.recording, recorded.episode_ids)
    response = recording_to_trajectories(recorded.recording, recorded.episode_ids, pairing="response")
    for e, (as_recorded, paired) in enumerate(zip(state, response, strict=True)):
        np.testing.assert_array_equal(paired.positions[:, 1:], as_recorded.positions[:, 1:])  # the same sheep
        np.testing.assert_array_equal(paired.positions[:-1, 0], as_recorded.positions[1:, 0])  # the next dog
        np.testing.assert_array_equal(paired.positions[-1, 0], as_recorded.positions[-1, 0])
        # replayed with the episode's noise, the flock rule with the dog of the paired frame gives
        # every sheep's next position exactly; with the dog of the recorded frame it does not
        steps = as_recorded.positions[1:, 1:]
        with_recorded_dog, with_paired_dog = replay(as_recorded, recorded.seed, int(recorded.episode_ids[e]), recorded.config)
        np.testing.assert_array_equal(with_paired_dog, steps)
        assert not np.allclose(with_recorded_dog, steps)  # the dog is near the flock in every episode


def test_herding_trajectories_takes_the_pairing_and_refuses_others():
    state = herding_trajectories(n_sheep=5, n_episodes=2, max_steps=20, seed=1)
    response = herding_trajectories(n_sheep=5, n_episodes=2, max_steps=20, seed=1, pairing="response")
    for a, b in zip(state, response, strict=True):
        np.testing.assert_array_equal(b.positions[:-1, 0], a.positions[1:, 0])
    with pytest.raises(ValueError, match=r"pairing must be one of \['state', 'response'\], got 'next'"):
        herding_trajectories(n_sheep=5, n_episodes=1, max_steps=5, pairing="next")
    with pytest.raises(ValueError, match=r"pairing must be one of \['state', 'response'\], got 'next'"):
        recording_to_trajectories(run("heuristic", 3, n_episodes=1, max_steps=2, record=True).recording, pairing="next")


def test_sheep_library_recovers_strombom_ratios(episodes):
    """h : c : rho_a : rho_s = 0.5 : 1.05 : 2 : 1, relative to inertia 1 : 2.1 : 4 : 2."""
    params = FlockParams()
    truth = {
        "inertia": 1.0,
        "centre_attraction": params.c / params.h,
        "repulsion": params.rho_a / params.h,
        "dog_repulsion": params.rho_s / params.h,
    }
    model = ForceModel(
        library=sheep(r_a=params.r_a, r_s=params.r_s),
        target="heading",
        grouping="pooled",
        min_speed=0.5,
        min_displacement=0.0,
    ).fit(episodes)
    got = model.coefficients_.set_index("term")["value"]
    active = model.activity_.set_index("term")["active_fraction"]
    for term, value in truth.items():
        if term == "inertia" or active[term] >= 0.10:
            assert got[term] == pytest.approx(value, rel=0.05), (term, got[term], value)


def test_perpendicular_least_squares_alone_is_biased_by_heading_noise(episodes):
    """Why the cosine refinement exists: the linear fit is far off under Strömbom's noise."""
    model = ForceModel(
        library=sheep(), target="heading", grouping="pooled", min_speed=0.5,
        min_displacement=0.0, heading_loss="perpendicular",
    ).fit(episodes)
    got = model.coefficients_.set_index("term")["value"]
    assert got["centre_attraction"] < 0.8 * 2.1


def test_bootstrap_intervals_of_the_heading_fit_surround_the_estimate(episodes):
    from forcefit.selection import bootstrap_coefficients

    model = ForceModel(
        library=sheep(), target="heading", grouping="pooled", min_speed=0.5, min_displacement=0.0
    )
    table = bootstrap_coefficients(model, episodes[:6], n_boot=8, seed=0).set_index("term")
    for term in ("centre_attraction", "repulsion", "dog_repulsion"):
        row = table.loc[term]
        assert row["low"] <= row["estimate"] <= row["high"], (term, row.to_dict())
