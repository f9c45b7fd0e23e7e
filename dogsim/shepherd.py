"""The heuristic shepherd dog of Strömbom et al. (2014) (thesis section 2.2), batched over episodes.

Every step, for each episode:

* if the furthest sheep is further than ``f_N = r_a N^(2/3)`` from the flock's centre of mass
  (strictly: ``|x_far - COM| > f_N``), the dog **collects**: it heads for the point r_a beyond
  the furthest sheep on the line from the centre, ``x_far + r_a unit(x_far - COM)``;
* otherwise it **drives**: it heads for the point ``r_a sqrt(N)`` behind the centre on the line
  from the goal, ``COM + r_a sqrt(N) unit(COM - goal)``;
* it stops (does not move) while any sheep is closer than ``3 r_a`` to it (Strömbom's rule);
* otherwise it moves ``min(speed, distance to the target point)`` towards the point, so it never
  overshoots.

The speed is ``delta_s = 1.5`` (the configuration's ``dog_speed``) in both phases. The thesis
(section 2.2) instead gives the dog 1.5 while collecting and 0.6 while driving; that variant is
``HeuristicDog(driving_speed=0.6)``.

The rules take arrays: :meth:`HeuristicDog.move` is the move of a batch of episodes from the
sheep's and the dog's positions, the goal, ``r_a`` and the dog's speed. As a *controller*
(:meth:`HeuristicDog.command`) the dog reads those from the batched state of the simulator (all
sheep, for the stop rule; :class:`dogsim.env.HerdingState` is one, but any object with the
attributes of :class:`HerdView` will do) and returns a :class:`DogCommand` with the
displacement it makes and its continuous desired direction (what behavioural cloning snaps to
the nearest of the eight actions, :func:`dogsim.env.snap_to_action`). This module does not know
the simulator's types: the simulator imports it, never the reverse.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from dogsim._typing import BoolArray, EpisodeVectors, FloatArray, FlockArray
from dogsim.flock import centre_of_mass
from forcefit.neighbours import unit_vectors
from forcefit.validation import non_negative_number, optional, positive_number


def collecting_threshold(n_sheep: int, r_a: float) -> float:
    """``f_N = r_a N^(2/3)``: the dog collects while the furthest sheep is further than this."""
    return float(r_a) * float(n_sheep) ** (2.0 / 3.0)


def is_collecting(furthest_distance: FloatArray, n_sheep: int, r_a: float) -> BoolArray:
    """The collect/drive switch: ``furthest_distance > f_N`` (collect), else drive."""
    return np.asarray(furthest_distance) > collecting_threshold(n_sheep, r_a)


def furthest_sheep(sheep: FlockArray, centre: EpisodeVectors) -> tuple[np.ndarray, FloatArray]:
    """Index and distance of each episode's sheep furthest from ``centre``.

    Parameters
    ----------
    sheep : ndarray of shape (n_episodes, n_sheep, 2)
    centre : ndarray of shape (n_episodes, 2)

    Returns
    -------
    index : ndarray of int, shape (n_episodes,)
        Ties go to the lower index.
    distance : ndarray of shape (n_episodes,)
    """
    offset = sheep - centre[:, None, :]
    distance = np.sqrt(np.einsum("bnk,bnk->bn", offset, offset))
    index = np.argmax(distance, axis=1)
    return index, distance[np.arange(sheep.shape[0]), index]


def nearest_sheep_distance(sheep: FlockArray, dog: EpisodeVectors) -> FloatArray:
    """Distance from the dog to its nearest sheep in every episode.

    Parameters
    ----------
    sheep : ndarray of shape (n_episodes, n_sheep, 2)
    dog : ndarray of shape (n_episodes, 2)

    Returns
    -------
    ndarray of shape (n_episodes,)
    """
    offset = sheep - dog[:, None, :]
    return np.sqrt(np.einsum("bnk,bnk->bn", offset, offset).min(axis=1))


def sight(
    sheep: FlockArray,
    dogs: FlockArray,
    dog_headings: FlockArray | None,
    radius: float | None,
    view_angle: float | None = None,
) -> BoolArray:
    """Which sheep each dog sees: closer than ``radius`` and inside its view cone.

    Parameters
    ----------
    sheep : ndarray of shape (n_episodes, n_sheep, 2)
    dogs : ndarray of shape (n_episodes, n_dogs, 2)
    dog_headings : ndarray of shape (n_episodes, n_dogs, 2) or None
        Unit vectors the cones look along (needed with a ``view_angle``).
    radius : float or None
        A sheep is seen when ``|x_i - dog| < radius``; None for no limit.
    view_angle : float or None
        Full width of the view cone in degrees; a sheep is in it when the angle between the
        heading and ``x_i - dog`` is at most half of it. None (or 360) for all around.

    Returns
    -------
    ndarray of bool, shape (n_episodes, n_dogs, n_sheep)

    Examples
    --------
    >>> import numpy as np
    >>> sheep = np.array([[[10.0, 0.0], [-10.0, 0.0], [30.0, 0.0]]])
    >>> dogs, east = np.zeros((1, 1, 2)), np.array([[[1.0, 0.0]]])
    >>> sight(sheep, dogs, east, radius=20.0)[0, 0]
    array([ True,  True, False])
    >>> sight(sheep, dogs, east, radius=20.0, view_angle=180.0)[0, 0]
    array([ True, False, False])
    """
    offset = sheep[:, None, :, :] - dogs[:, :, None, :]
    d2 = np.einsum("bdnk,bdnk->bdn", offset, offset)
    seen = np.ones(d2.shape, dtype=bool) if radius is None else d2 < float(radius) ** 2
    if view_angle is not None and view_angle < 360.0:
        if dog_headings is None:
            raise ValueError("a view cone needs the dogs' headings (dog_headings), got None")
        along = np.einsum("bdnk,bdk->bdn", offset, dog_headings)
        cos_half = math.cos(math.radians(0.5 * float(view_angle)))
        seen &= (along >= cos_half * np.sqrt(d2)) | (d2 == 0.0)
    return seen


@dataclass(frozen=True)
class Perception:
    """What each dog makes of the sheep it sees (one row per episode, or per episode and dog).

    Attributes
    ----------
    centre : ndarray of shape (n_rows, 2)
        The centre of mass of the sheep seen; the dog's own position where it sees none.
    furthest : ndarray of shape (n_rows, 2)
        The sheep seen furthest from that centre (the dog's position where it sees none).
    furthest_distance : ndarray of shape (n_rows,)
        Its distance from the centre (0 where the dog sees none).
    nearest_distance : ndarray of shape (n_rows,)
        Distance from the dog to the nearest sheep it sees (inf where none).
    count : ndarray of int, shape (n_rows,)
        How many sheep it sees.
    """

    centre: EpisodeVectors
    furthest: EpisodeVectors
    furthest_distance: FloatArray
    nearest_distance: FloatArray
    count: np.ndarray


def perceive(sheep: FlockArray, dog: EpisodeVectors, visible: BoolArray) -> Perception:
    """Centre, furthest sheep and nearest distance of the sheep each row's dog sees.

    Parameters
    ----------
    sheep : ndarray of shape (n_rows, n_sheep, 2)
    dog : ndarray of shape (n_rows, 2)
    visible : ndarray of bool, shape (n_rows, n_sheep)

    Returns
    -------
    Perception
    """
    count = visible.sum(axis=1)
    weights = visible.astype(float)
    total = np.einsum("bn,bnk->bk", weights, sheep)
    seen_any = count > 0
    centre = np.where(seen_any[:, None], total / np.maximum(count, 1)[:, None], dog)
    offset = sheep - centre[:, None, :]
    distance = np.where(visible, np.sqrt(np.einsum("bnk,bnk->bn", offset, offset)), -1.0)
    index = np.argmax(distance, axis=1)
    rows = np.arange(sheep.shape[0])
    furthest = np.where(seen_any[:, None], sheep[rows, index], dog)
    furthest_distance = np.where(seen_any, distance[rows, index], 0.0)
    to_dog = sheep - dog[:, None, :]
    near = np.where(visible, np.einsum("bnk,bnk->bn", to_dog, to_dog), np.inf)
    return Perception(centre, furthest, furthest_distance, np.sqrt(near.min(axis=1)), count)


def heuristic_targets(
    furthest: EpisodeVectors,
    furthest_distance: FloatArray,
    centre: EpisodeVectors,
    goal: EpisodeVectors,
    n_sheep: int,
    r_a: float,
) -> tuple[EpisodeVectors, BoolArray]:
    """The heuristic's target point and phase for each episode.

    Parameters
    ----------
    furthest : ndarray of shape (n_episodes, 2)
        Position of the sheep furthest from the centre.
    furthest_distance : ndarray of shape (n_episodes,)
        Its distance from the centre.
    centre : ndarray of shape (n_episodes, 2)
        The flock's centre of mass.
    goal : ndarray of shape (n_episodes, 2) or (2,)
    n_sheep : int
    r_a : float
        Sheep interaction distance (the collecting offset; the driving offset is r_a sqrt(N)).

    Returns
    -------
    target : ndarray of shape (n_episodes, 2)
        The collecting point or the driving point.
    collecting : ndarray of bool, shape (n_episodes,)
    """
    collecting = is_collecting(furthest_distance, n_sheep, r_a)
    collect_point = furthest + r_a * unit_vectors(furthest - centre)
    drive_point = centre + (r_a * math.sqrt(n_sheep)) * unit_vectors(centre - goal)
    return np.where(collecting[:, None], collect_point, drive_point), collecting


@dataclass(frozen=True)
class DogCommand:
    """What a controller does in one step, for a batch of episodes.

    Attributes
    ----------
    displacement : ndarray of shape (n_episodes, 2)
        How far the dog moves this step.
    direction : ndarray of shape (n_episodes, 2)
        The controller's desired heading, a unit vector (zero when it has none). For the
        heuristic, the direction to its target point, also while the stop rule holds it still.
    collecting : ndarray of bool, shape (n_episodes,) or None
        The heuristic's phase (True: collecting, False: driving); None for controllers that
        have no phase.
    target : ndarray of shape (n_episodes, 2) or None
        The heuristic's target point.
    searching : ndarray of bool, shape (n_episodes,) or None
        With limited vision: the dog sees no sheep and searches.

    With several dogs every array has a dog axis after the episode axis: displacements and
    directions of shape (n_episodes, n_dogs, 2), phases of shape (n_episodes, n_dogs).
    """

    displacement: EpisodeVectors
    direction: EpisodeVectors
    collecting: BoolArray | None = None
    target: EpisodeVectors | None = None
    searching: BoolArray | None = None


class HerdView(Protocol):
    """What :meth:`HeuristicDog.command` reads of a batch of episodes.

    :class:`dogsim.env.HerdingState` is one. ``config`` needs ``config.flock.r_a`` (a
    :class:`dogsim.flock.FlockParams`) and ``config.dog_speed``, as a
    :class:`dogsim.env.HerdingConfig` has them.
    """

    @property
    def sheep(self) -> FlockArray:
        """Sheep positions, shape (n_episodes, n_sheep, 2)."""

    @property
    def dog(self) -> EpisodeVectors:
        """The dog's position, shape (n_episodes, 2)."""

    @property
    def goal(self) -> EpisodeVectors:
        """The goal, shape (n_episodes, 2)."""

    @property
    def config(self) -> Any:
        """The task: ``flock.r_a`` and ``dog_speed``."""


class HeuristicDog:
    """Strömbom's collecting-and-driving dog as a batched controller.

    Parameters
    ----------
    speed : float, optional
        Step length ``delta_s`` (default: the configuration's ``dog_speed``, 1.5).
    driving_speed : float, optional
        Step length while driving; defaults to ``speed``. The thesis's variant is 0.6.
    stop_distance : float, optional
        The dog stops while a sheep is closer than this; defaults to ``3 r_a``.

    Examples
    --------
    At the start of three episodes the flocks are spread out, so the dog collects: it heads
    for the point behind the furthest sheep at its full speed.

    >>> import numpy as np
    >>> from dogsim.env import HerdingSimulation
    >>> dog = HeuristicDog()
    >>> command = dog.command(HerdingSimulation(n_sheep=25, episodes=3, seed=0).state)
    >>> command.collecting
    array([ True,  True,  True])
    >>> np.linalg.norm(command.displacement, axis=1).round(2)
    array([1.5, 1.5, 1.5])

    The same rules from arrays: a compact flock of three sheep near (100, 100) and the goal at the
    origin, so the dog drives; it heads for the point ``r_a sqrt(3)`` behind the centre.

    >>> sheep = np.array([[[100.0, 100.0], [102.0, 100.0], [100.0, 102.0]]])
    >>> command = dog.move(sheep, np.array([[150.0, 150.0]]), np.zeros(2), r_a=2.0, dog_speed=1.5)
    >>> command.collecting, command.target.round(2)
    (array([False]), array([[103.12, 103.12]]))

    Four episodes of ten sheep to the end (at most 500 steps): all reach the goal.

    >>> from dogsim.runner import run
    >>> result = run(dog, n_sheep=10, n_episodes=4, seed=0)
    >>> result.success, result.steps
    (array([ True,  True,  True,  True]), array([258, 480, 440, 386]))
    """

    def __init__(
        self,
        speed: float | None = None,
        driving_speed: float | None = None,
        stop_distance: float | None = None,
    ) -> None:
        optional(positive_number)(speed, "speed")
        optional(positive_number)(driving_speed, "driving_speed")
        optional(non_negative_number)(stop_distance, "stop_distance")
        self.speed = speed
        self.driving_speed = driving_speed
        self.stop_distance = stop_distance

    def __repr__(self) -> str:
        shown = [f"{k}={v!r}" for k, v in vars(self).items() if v is not None]
        return f"HeuristicDog({', '.join(shown)})"

    def move(
        self,
        sheep: FlockArray,
        dog: EpisodeVectors,
        goal: EpisodeVectors,
        *,
        r_a: float,
        dog_speed: float,
        visible: BoolArray | None = None,
        search: EpisodeVectors | None = None,
        orbit: float = 10.0,
    ) -> DogCommand:
        """The heuristic's move in every episode, from positions.

        Parameters
        ----------
        sheep : ndarray of shape (n_episodes, n_sheep, 2)
        dog : ndarray of shape (n_episodes, 2) or (n_episodes, n_dogs, 2)
            With several dogs, each runs the heuristic on its own (the naive strategy).
        goal : ndarray of shape (n_episodes, 2) or (2,)
        r_a : float
            The sheep's interaction distance (sets f_N, the target points and the stop distance).
        dog_speed : float
            The speed used when this dog's ``speed`` is None.
        visible : ndarray of bool, shape (n_episodes, n_sheep) or (n_episodes, n_dogs, n_sheep), optional
            The sheep each dog sees (:func:`sight`); None: all. The centre, the furthest sheep,
            N (in f_N and the driving offset) and the stop rule are then those of the sheep
            seen. A dog that sees none searches: it heads for ``search``, and within ``orbit``
            of it walks round it (anticlockwise).
        search : ndarray of shape (n_episodes, 2) or (2,), optional
            Where a dog that sees no sheep looks for them (default: where it stands).
        orbit : float, default 10.0
            Radius of the search round ``search``.

        Returns
        -------
        DogCommand
            With the phase (``collecting``) and the target point of every episode.
        """
        sheep = np.asarray(sheep, dtype=float)
        dog = np.asarray(dog, dtype=float)
        if dog.ndim == 3:
            n, k = dog.shape[:2]
            rows = lambda a: None if a is None else np.repeat(np.broadcast_to(a, (n, *np.shape(a)[-1:])), k, axis=0)
            command = self.move(
                np.repeat(sheep, k, axis=0), dog.reshape(n * k, 2), rows(np.asarray(goal, dtype=float)),
                r_a=r_a, dog_speed=dog_speed,
                visible=None if visible is None else np.asarray(visible).reshape(n * k, -1),
                search=rows(None if search is None else np.asarray(search, dtype=float)), orbit=orbit,
            )
            return DogCommand(*(None if a is None else a.reshape(n, k, *a.shape[1:]) for a in (
                command.displacement, command.direction, command.collecting, command.target, command.searching)))
        speed = float(dog_speed) if self.speed is None else float(self.speed)
        driving = speed if self.driving_speed is None else float(self.driving_speed)
        stop = 3.0 * r_a if self.stop_distance is None else float(self.stop_distance)

        if visible is None:
            centre = centre_of_mass(sheep)
            index, furthest_distance = furthest_sheep(sheep, centre)
            furthest = sheep[np.arange(sheep.shape[0]), index]
            target, collecting = heuristic_targets(furthest, furthest_distance, centre, goal, sheep.shape[1], r_a)
            nearest = nearest_sheep_distance(sheep, dog)
            searching = None
        else:
            seen = perceive(sheep, dog, np.asarray(visible, dtype=bool))
            count = seen.count.astype(float)
            collecting = (seen.furthest_distance > r_a * count ** (2.0 / 3.0)) & (seen.count > 0)
            collect_point = seen.furthest + r_a * unit_vectors(seen.furthest - seen.centre)
            drive_point = seen.centre + (r_a * np.sqrt(count))[:, None] * unit_vectors(seen.centre - goal)
            target = np.where(collecting[:, None], collect_point, drive_point)
            searching = seen.count == 0
            if searching.any():
                look = dog if search is None else np.broadcast_to(np.asarray(search, dtype=float), dog.shape)
                away = dog - look
                radius = np.sqrt(np.einsum("bk,bk->b", away, away))
                tangent = unit_vectors(np.stack([-away[:, 1], away[:, 0]], axis=1), radius)
                tangent[radius == 0.0] = (1.0, 0.0)
                round_point = dog + speed * tangent
                search_point = np.where((radius > orbit)[:, None], look, round_point)
                target = np.where(searching[:, None], search_point, target)
            nearest = seen.nearest_distance
        offset = target - dog
        distance = np.sqrt(np.einsum("bk,bk->b", offset, offset))
        direction = unit_vectors(offset, distance)
        step = np.minimum(np.where(collecting, speed, driving), distance)
        if searching is not None:
            step = np.where(searching, np.minimum(speed, distance), step)
        step = np.where(nearest < stop, 0.0, step)
        return DogCommand(direction * step[:, None], direction, collecting, target, searching)

    def command(self, state: HerdView) -> DogCommand:
        """The heuristic's move for every episode of ``state`` (a :class:`dogsim.env.HerdingState`).

        :meth:`move` on the state's sheep, dogs and goal, with its configuration's ``r_a`` and
        ``dog_speed``. With several dogs every dog runs the heuristic on its own (the naive
        strategy); with limited vision each uses the sheep it sees (``state.visible``) and
        searches round the centre of the flock's start square, within the vision radius of it.
        """
        config = state.config
        visible = getattr(state, "visible", None)
        dogs = getattr(state, "dogs", None)
        if visible is None and (dogs is None or dogs.shape[1] == 1):
            return self.move(state.sheep, state.dog, state.goal, r_a=config.flock.r_a, dog_speed=config.dog_speed)
        one = dogs.shape[1] == 1
        low, high = config.flock.start_square(state.sheep.shape[1])
        return self.move(
            state.sheep, dogs[:, 0] if one else dogs, state.goal, r_a=config.flock.r_a, dog_speed=config.dog_speed,
            visible=None if visible is None else (visible[:, 0] if one else visible),
            search=np.full(2, 0.5 * (low + high)),
            orbit=config.vision_radius if config.vision_radius is not None else 10.0,
        )

    __call__ = command


__all__ = [
    "DogCommand",
    "HerdView",
    "HeuristicDog",
    "collecting_threshold",
    "furthest_sheep",
    "heuristic_targets",
    "is_collecting",
    "nearest_sheep_distance",
    "perceive",
    "Perception",
    "sight",
]
