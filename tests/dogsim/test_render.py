"""Pictures: a frame as an RGB array from arrays, a state, and a recorded episode as a plot."""

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pytest

from dogsim.env import HerdingConfig, HerdingSimulation
from dogsim.flock import FlockParams
from dogsim.render import draw_frame, draw_state, plot_episode, plot_trajectories
from dogsim.runner import Recording, run


def test_draw_frame_takes_arrays_and_the_field():
    sheep = np.array([[100.0, 100.0], [110.0, 105.0], [105.0, 120.0]])
    frame = draw_frame(sheep, np.array([200.0, 50.0]), field=FlockParams(), goal=(0.0, 0.0), goal_radius=10.0, size=200)
    assert frame.shape == (200, 200, 3) and frame.dtype == np.uint8
    assert frame.min() < 100 and frame.max() > 200
    with pytest.raises(ValueError, match=r"sheep must have shape \(n_sheep, 2\), got \(1, 3, 2\)"):
        draw_frame(sheep[None], np.zeros(2), field=FlockParams(), goal=(0.0, 0.0), goal_radius=10.0)
    with pytest.raises(ValueError, match=r"dog must have shape \(2,\), got \(1, 2\)"):
        draw_frame(sheep, np.zeros((1, 2)), field=FlockParams(), goal=(0.0, 0.0), goal_radius=10.0)


def test_draw_state_draws_the_first_episode_like_draw_frame():
    state = HerdingSimulation(n_sheep=8, episodes=2, seed=0).state
    config = state.config
    expected = draw_frame(
        state.sheep[0], state.dog[0], field=config.flock, goal=config.goal, goal_radius=config.goal_radius,
        collecting=bool(state.collecting[0]), size=120,
    )
    np.testing.assert_array_equal(draw_state(state, size=120), expected)


def test_plot_episode_draws_every_layer():
    result = run("heuristic", 10, n_episodes=2, seed=0, max_steps=40, record=True)
    ax = plot_episode(result.recording, 1, result.config, title="episode 1")
    labels = {text.get_text() for text in ax.get_legend().get_texts()}
    assert {"goal", "dog collecting", "dog driving", "sheep at end"} <= labels
    assert ax.get_title() == "episode 1"
    with pytest.raises(ValueError, match=r"episode must be an integer in \[0, 2\), got 2"):
        plot_episode(result.recording, 2)


def test_plot_episode_draws_the_task_of_the_run_by_default():
    config = HerdingConfig(goal=(250.0, 40.0))
    result = run("heuristic", 6, n_episodes=1, seed=1, config=config, max_steps=20, record=True)
    assert result.recording.config == result.config
    ax = plot_episode(result.recording)
    goal = next(p for p in ax.patches if p.get_label() == "goal")
    assert tuple(goal.center) == (250.0, 40.0)
    bare = Recording(*(getattr(result.recording, n) for n in ("sheep", "dog", "centre", "collecting", "steps")))
    with pytest.raises(ValueError, match="config is required: the recording does not say which task it ran"):
        plot_episode(bare)


def test_plot_trajectories_refuses_mismatched_arrays():
    with pytest.raises(ValueError, match=r"dog must have shape \(5, 2\), got \(4, 2\)"):
        plot_trajectories(np.zeros((5, 3, 2)), np.zeros((4, 2)), np.zeros(4, bool), field=FlockParams(), goal=(0.0, 0.0),
                          goal_radius=10.0)


def test_the_evaluation_module_still_offers_the_pictures():
    from dogsim.evaluate import draw_state as state_picture
    from dogsim.evaluate import plot_episode as episode_plot

    assert episode_plot is plot_episode and state_picture is draw_state


def test_animate_episode_writes_a_gif_that_opens(tmp_path):
    from PIL import Image

    from dogsim.render import animate_episode

    result = run("heuristic", 6, n_episodes=2, seed=0, max_steps=12, record=True)
    path = animate_episode(result.recording, tmp_path / "episode.gif", episode=1, every=5, size=120)
    with Image.open(path) as image:
        assert image.format == "GIF" and image.size == (120, 120)
        assert image.n_frames == 4  # steps 0, 5, 10 and the last, 12
    with pytest.raises(ValueError, match=r"path must end in \.gif, got '.*episode\.png'"):
        animate_episode(result.recording, tmp_path / "episode.png")


def test_animate_trajectories_draws_several_dogs_and_checks_shapes(tmp_path):
    from PIL import Image

    from dogsim.render import animate_trajectories

    sheep = 100.0 + np.cumsum(np.ones((4, 5, 2)), axis=0)
    dogs = np.stack([np.linspace([200.0, 200.0], [150.0, 150.0], 4), np.linspace([20.0, 200.0], [50.0, 150.0], 4)], 1)
    task = {"field": FlockParams(), "goal": (0.0, 0.0), "goal_radius": 10.0}
    path = animate_trajectories(sheep, dogs, tmp_path / "two.gif", every=1, size=80, **task)
    with Image.open(path) as image:
        assert image.n_frames == 4
    with pytest.raises(ValueError, match=r"dog must have shape \(4, 2\) or \(4, n_dogs, 2\), got \(3, 2\)"):
        animate_trajectories(sheep, dogs[:3, 0], tmp_path / "x.gif", **task)
    with pytest.raises(ValueError, match=r"collecting must have shape \(4,\) or \(3,\), got \(2,\)"):
        animate_trajectories(sheep, dogs, tmp_path / "x.gif", collecting=np.zeros(2, bool), **task)
