"""Pictures of herding: a frame as an RGB array (the env's ``render``), a recorded episode as a plot
or as an animated GIF.

Drawing takes arrays (the sheep's and the dog's positions, the dog's phase) and the task's
geometry (the field and the sheep's start square of a :class:`~dogsim.flock.FlockParams`, the
goal and its radius): :func:`draw_frame` and :func:`plot_trajectories`. :func:`draw_state` and
:func:`plot_episode` (and :func:`animate_trajectories`, :func:`animate_episode`) read those from a :class:`~dogsim.env.HerdingState` and from a
:class:`~dogsim.runner.Recording` by their attributes, without importing either type. So this
module sits below the simulator: :meth:`dogsim.env.HerdingEnv.render` draws through
:func:`draw_state`, and nothing here imports the env or the runner.

Plotting needs matplotlib, imported only when a picture is drawn (:func:`pyplot`); the
animations are written by matplotlib's ``PillowWriter`` (Pillow is a dependency of matplotlib),
so no system program (ffmpeg, ImageMagick) is needed.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from dogsim._typing import BoolArray, EpisodeVectors, FlockArray
from dogsim.flock import FlockParams, centre_of_mass
from forcefit.validation import integer, positive_int, positive_number

if TYPE_CHECKING:
    from matplotlib.axes import Axes

#: colour of the dog while the flock needs collecting, and while it is driven
COLLECT_COLOUR = "#d95f02"
DRIVE_COLOUR = "#1b9e77"


def pyplot() -> Any:
    """``matplotlib.pyplot``, with an error that says what to install when it is missing."""
    try:
        import matplotlib.pyplot as plt
    except ImportError as error:  # pragma: no cover - matplotlib is a dependency
        raise ImportError("plotting needs matplotlib: pip install matplotlib") from error
    return plt


def draw_field(ax: Axes, field: FlockParams, goal: tuple[float, float], goal_radius: float) -> None:
    """Draw the field, the sheep's start square and the goal on ``ax``.

    Parameters
    ----------
    ax : matplotlib Axes
    field : FlockParams
        ``field_size``, ``start_low`` and ``start_high``.
    goal : (float, float)
    goal_radius : float
    """
    from matplotlib.patches import Circle, Rectangle

    f = field
    ax.add_patch(Rectangle((0, 0), f.field_size, f.field_size, fill=False, ec="0.3", lw=1.0, label="field"))
    side = f.start_high - f.start_low
    ax.add_patch(
        Rectangle((f.start_low, f.start_low), side, side, fill=False, ec="0.6", ls=":", lw=1.0, label="sheep start")
    )
    ax.add_patch(Circle(goal, goal_radius, color="gold", alpha=0.5, zorder=1, label="goal"))


def draw_frame(
    sheep: FlockArray,
    dog: EpisodeVectors,
    *,
    field: FlockParams,
    goal: tuple[float, float],
    goal_radius: float,
    collecting: bool = False,
    trail: np.ndarray | None = None,
    size: int = 480,
) -> np.ndarray:
    """A picture of one episode's scene as an RGB array of shape (size, size, 3), uint8.

    Parameters
    ----------
    sheep : ndarray of shape (n_sheep, 2)
    dog : ndarray of shape (2,)
    field : FlockParams
        The field and the sheep's start square.
    goal : (float, float)
    goal_radius : float
    collecting : bool, default False
        The phase, which colours the dog (collecting or driving).
    trail : ndarray of shape (n_points, 2), optional
        The dog's path so far.
    size : int, default 480
        Width and height in pixels.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    sheep = np.asarray(sheep, dtype=float)
    dog = np.asarray(dog, dtype=float)
    if sheep.ndim != 2 or sheep.shape[1] != 2:
        raise ValueError(f"sheep must have shape (n_sheep, 2), got {sheep.shape}")
    if dog.shape != (2,):
        raise ValueError(f"dog must have shape (2,), got {dog.shape}")
    figure = Figure(figsize=(size / 100, size / 100), dpi=100)
    canvas = FigureCanvasAgg(figure)
    ax = figure.add_axes((0, 0, 1, 1))
    draw_field(ax, field, goal, goal_radius)
    ax.scatter(*sheep.T, s=5, c="k")
    ax.scatter(*centre_of_mass(sheep), marker="+", s=40, c="purple")
    if trail is not None and len(trail) > 1:
        ax.plot(*np.asarray(trail).T, c="tab:red", lw=0.8)
    ax.scatter(*dog, marker="^", s=50, c=COLLECT_COLOUR if collecting else DRIVE_COLOUR)
    field_size = field.field_size
    ax.set_xlim(-0.05 * field_size, 1.05 * field_size)
    ax.set_ylim(-0.05 * field_size, 1.05 * field_size)
    ax.set_aspect("equal")
    ax.axis("off")
    canvas.draw()
    image = np.asarray(canvas.buffer_rgba())[..., :3]
    return np.array(image, dtype=np.uint8)


def draw_state(state: Any, trail: np.ndarray | None = None, size: int = 480) -> np.ndarray:
    """A picture of the first episode of ``state`` as an RGB array of shape (size, size, 3), uint8.

    Parameters
    ----------
    state : HerdingState
        Its ``sheep``, ``dog``, ``collecting`` and ``config`` are drawn (:func:`draw_frame`).
    trail : ndarray of shape (n_points, 2), optional
        The dog's path so far.
    size : int, default 480
        Width and height in pixels.
    """
    config = state.config
    return draw_frame(
        state.sheep[0],
        state.dog[0],
        field=config.flock,
        goal=config.goal,
        goal_radius=config.goal_radius,
        collecting=bool(state.collecting[0]),
        trail=trail,
        size=size,
    )


def plot_trajectories(
    sheep: FlockArray,
    dog: EpisodeVectors,
    collecting: BoolArray,
    *,
    field: FlockParams,
    goal: tuple[float, float],
    goal_radius: float,
    ax: Axes | None = None,
    title: str | None = None,
) -> Axes:
    """Draw one episode's paths: field, goal, sheep paths, centre of mass, the dog's path by phase.

    Parameters
    ----------
    sheep : ndarray of shape (n_frames, n_sheep, 2)
    dog : ndarray of shape (n_frames, 2)
    collecting : ndarray of bool, shape (n_frames - 1,) or (n_frames,)
        The phase of every step (frame t to t + 1); it colours the dog's path.
    field : FlockParams
    goal : (float, float)
    goal_radius : float
    ax : matplotlib Axes, optional
        A new figure's when not given.
    title : str, optional

    Returns
    -------
    matplotlib Axes
    """
    from matplotlib.collections import LineCollection

    sheep = np.asarray(sheep, dtype=float)
    dog = np.asarray(dog, dtype=float)
    if sheep.ndim != 3 or sheep.shape[2] != 2:
        raise ValueError(f"sheep must have shape (n_frames, n_sheep, 2), got {sheep.shape}")
    if dog.shape != (sheep.shape[0], 2):
        raise ValueError(f"dog must have shape ({sheep.shape[0]}, 2), got {dog.shape}")
    collecting = np.asarray(collecting, dtype=bool)[: sheep.shape[0] - 1]
    if ax is None:
        _, ax = pyplot().subplots(figsize=(9, 7))
    centre = centre_of_mass(sheep)
    draw_field(ax, field, goal, goal_radius)
    paths = LineCollection(np.transpose(sheep, (1, 0, 2)), colors="0.55", linewidths=0.4, alpha=0.5, zorder=2)
    ax.add_collection(paths)
    ax.scatter(*sheep[0].T, s=6, c="0.7", zorder=3, label="sheep at start")
    ax.scatter(*sheep[-1].T, s=8, c="k", zorder=4, label="sheep at end")
    ax.plot(*centre.T, c="purple", lw=1.0, ls="--", zorder=4, label="centre of mass")
    segments = np.stack([dog[:-1], dog[1:]], axis=1)
    colours = np.where(collecting, COLLECT_COLOUR, DRIVE_COLOUR)
    ax.add_collection(LineCollection(segments, colors=colours, linewidths=1.6, zorder=5))
    ax.plot([], [], c=COLLECT_COLOUR, lw=1.6, label="dog collecting")
    ax.plot([], [], c=DRIVE_COLOUR, lw=1.6, label="dog driving")
    ax.scatter(*dog[0], marker="^", s=60, c="tab:red", zorder=6, label="dog start")
    ax.scatter(*dog[-1], marker="s", s=40, c="tab:red", zorder=6, label="dog end")
    points = np.concatenate([sheep.reshape(-1, 2), dog, [goal]])
    low = np.minimum(points.min(axis=0), 0.0) - 10.0
    high = np.maximum(points.max(axis=0), field.field_size) + 10.0
    ax.set_xlim(low[0], high[0])
    ax.set_ylim(low[1], high[1])
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    if title is not None:
        ax.set_title(title)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
    return ax


def plot_episode(
    recording: Any,
    episode: int = 0,
    config: Any = None,
    ax: Axes | None = None,
    title: str | None = None,
) -> Axes:
    """Draw one recorded episode: field, goal, sheep paths, and the dog's path by phase.

    Parameters
    ----------
    recording : Recording
        From ``run(..., record=True)``; the episode is drawn up to its last step.
    episode : int
        Row of the episode in the recording.
    config : HerdingConfig, optional
        The configuration of the run (for the field and the goal); default the recording's own
        (:attr:`dogsim.runner.Recording.config`).
    ax : matplotlib Axes, optional
    title : str, optional

    Returns
    -------
    matplotlib Axes
    """
    n_episodes = recording.dog.shape[1]
    integer(0, n_episodes - 1, kind=f"an integer in [0, {n_episodes})")(episode, "episode")
    config = getattr(recording, "config", None) if config is None else config
    if config is None:
        raise ValueError("config is required: the recording does not say which task it ran (pass config=)")
    last = int(recording.steps[episode])
    return plot_trajectories(
        recording.sheep[: last + 1, episode],
        recording.dog[: last + 1, episode],
        recording.collecting[:last, episode],
        field=config.flock,
        goal=config.goal,
        goal_radius=config.goal_radius,
        ax=ax,
        title=title,
    )


def _dog_frames(dog: np.ndarray, n_frames: int) -> np.ndarray:
    """The dogs' positions as (n_frames, n_dogs, 2): one dog (n_frames, 2) or several."""
    dog = np.asarray(dog, dtype=float)
    if dog.shape == (n_frames, 2):
        return dog[:, None, :]
    if dog.ndim == 3 and dog.shape[0] == n_frames and dog.shape[2] == 2:
        return dog
    raise ValueError(f"dog must have shape ({n_frames}, 2) or ({n_frames}, n_dogs, 2), got {dog.shape}")


def animate_trajectories(
    sheep: FlockArray,
    dog: np.ndarray,
    path: str | os.PathLike[str],
    *,
    field: FlockParams,
    goal: tuple[float, float],
    goal_radius: float,
    collecting: BoolArray | None = None,
    every: int = 2,
    fps: int = 20,
    size: int = 400,
    title: str | None = None,
) -> Path:
    """Write one episode as an animated GIF: the field, the goal, the sheep, the dogs and their paths.

    Parameters
    ----------
    sheep : ndarray of shape (n_frames, n_sheep, 2)
    dog : ndarray of shape (n_frames, 2) or (n_frames, n_dogs, 2)
        One dog or several.
    path : str or path-like
        Where to write the animation; must end in ``.gif``.
    field : FlockParams
        The field and the sheep's start square.
    goal : (float, float)
    goal_radius : float
    collecting : ndarray of bool, shape (n_frames,) or (n_frames - 1,), optional
        The phase of every frame, which colours the dogs (collecting or driving); the driving
        colour throughout when not given.
    every : int, default 2
        Draw every ``every``-th frame (the last frame is always drawn).
    fps : int, default 20
        Frames per second of the animation.
    size : int, default 400
        Width and height in pixels.
    title : str, optional
        Shown above the field, followed by the step of each frame.

    Returns
    -------
    pathlib.Path
        ``path``.

    Examples
    --------
    >>> import numpy as np, tempfile, pathlib
    >>> from PIL import Image
    >>> from dogsim.flock import FlockParams
    >>> sheep = 100.0 + np.cumsum(np.ones((5, 3, 2)), axis=0)
    >>> dog = np.linspace([200.0, 200.0], [150.0, 150.0], 5)
    >>> gif = pathlib.Path(tempfile.mkdtemp()) / "episode.gif"
    >>> path = animate_trajectories(sheep, dog, gif, field=FlockParams(), goal=(0.0, 0.0),
    ...                             goal_radius=10.0, every=1, size=100)
    >>> Image.open(path).n_frames
    5
    """
    from matplotlib.animation import PillowWriter
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    sheep = np.asarray(sheep, dtype=float)
    if sheep.ndim != 3 or sheep.shape[2] != 2 or sheep.shape[0] < 1:
        raise ValueError(f"sheep must have shape (n_frames, n_sheep, 2), got {sheep.shape}")
    n_frames = sheep.shape[0]
    dogs = _dog_frames(dog, n_frames)
    phase = np.zeros(n_frames, dtype=bool)
    if collecting is not None:
        given = np.asarray(collecting, dtype=bool)
        if given.shape not in ((n_frames,), (n_frames - 1,)):
            raise ValueError(
                f"collecting must have shape ({n_frames},) or ({n_frames - 1},), got {given.shape}"
            )
        phase[: given.shape[0]] = given
        if given.shape[0] < n_frames and n_frames > 1:
            phase[-1] = given[-1]
    path = Path(os.fspath(path))
    if path.suffix.lower() != ".gif":
        raise ValueError(f"path must end in .gif, got {str(path)!r}")
    every = positive_int(every, "every")
    fps = positive_int(fps, "fps")
    size = positive_int(size, "size")
    goal_radius = positive_number(goal_radius, "goal_radius")

    figure = Figure(figsize=(size / 100, size / 100), dpi=100)
    FigureCanvasAgg(figure)
    ax = figure.add_axes((0, 0, 1, 1))
    draw_field(ax, field, goal, goal_radius)
    points = np.concatenate([sheep.reshape(-1, 2), dogs.reshape(-1, 2), [goal]])
    low = np.minimum(points.min(axis=0), 0.0) - 10.0
    high = np.maximum(points.max(axis=0), field.field_size) + 10.0
    ax.set_xlim(low[0], high[0])
    ax.set_ylim(low[1], high[1])
    ax.set_aspect("equal")
    ax.axis("off")
    flock = ax.scatter(*sheep[0].T, s=5, c="k", zorder=3)
    centre = ax.scatter(*centre_of_mass(sheep[0]), marker="+", s=40, c="purple", zorder=4)
    trails = [ax.plot([], [], c="tab:red", lw=0.8, zorder=2)[0] for _ in range(dogs.shape[1])]
    marker = ax.scatter(*dogs[0].T, marker="^", s=50, c=DRIVE_COLOUR, zorder=5)
    label = ax.text(0.02, 0.98, "", transform=ax.transAxes, va="top", fontsize=8)
    shown = list(range(0, n_frames, every))
    if shown[-1] != n_frames - 1:
        shown.append(n_frames - 1)
    writer = PillowWriter(fps=fps)
    with writer.saving(figure, str(path), dpi=100):
        for t in shown:
            flock.set_offsets(sheep[t])
            centre.set_offsets(centre_of_mass(sheep[t])[None])
            marker.set_offsets(dogs[t])
            marker.set_color(COLLECT_COLOUR if phase[t] else DRIVE_COLOUR)
            for d, line in enumerate(trails):
                line.set_data(dogs[: t + 1, d, 0], dogs[: t + 1, d, 1])
            label.set_text(f"{title}, step {t}" if title else f"step {t}")
            writer.grab_frame()
    return path


def animate_episode(
    recording: Any,
    path: str | os.PathLike[str],
    episode: int = 0,
    config: Any = None,
    **options: Any,
) -> Path:
    """Write one recorded episode as an animated GIF (:func:`animate_trajectories`).

    Parameters
    ----------
    recording : Recording
        From ``run(..., record=True)``; the episode is drawn up to its last step.
    path : str or path-like
        Where to write the animation (``.gif``).
    episode : int
        Row of the episode in the recording.
    config : HerdingConfig, optional
        The task (field and goal); default the recording's own.
    **options
        ``every``, ``fps``, ``size``, ``title`` of :func:`animate_trajectories`.

    Returns
    -------
    pathlib.Path
    """
    n_episodes = recording.dog.shape[1]
    integer(0, n_episodes - 1, kind=f"an integer in [0, {n_episodes})")(episode, "episode")
    config = getattr(recording, "config", None) if config is None else config
    if config is None:
        raise ValueError("config is required: the recording does not say which task it ran (pass config=)")
    last = int(recording.steps[episode])
    return animate_trajectories(
        recording.sheep[: last + 1, episode],
        recording.dog[: last + 1, episode],
        path,
        field=config.flock,
        goal=config.goal,
        goal_radius=config.goal_radius,
        collecting=recording.collecting[: last + 1, episode],
        **options,
    )


__all__ = [
    "COLLECT_COLOUR",
    "DRIVE_COLOUR",
    "animate_episode",
    "animate_trajectories",
    "draw_field",
    "draw_frame",
    "draw_state",
    "plot_episode",
    "plot_trajectories",
    "pyplot",
]
