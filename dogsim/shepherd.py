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
from forcefit.validation import non_negative_number, number, optional, positive_number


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


def search_targets(
    dog: EpisodeVectors,
    search: EpisodeVectors,
    orbit: float,
    speed: float,
    steps: np.ndarray | None = None,
    reach: float | None = None,
) -> EpisodeVectors:
    """Where a dog that sees no sheep heads: round ``search``, on a circle that sweeps out and in.

    The dog walks anticlockwise round the circle of radius ``rho(t)`` about ``search``: its
    target is the point of that circle one step (``speed``) ahead of the dog's own angle, so a
    dog outside the circle closes in on it and one inside moves out. ``rho(t)^2`` goes from
    ``(orbit / 2)^2`` to ``reach^2`` and back, at the rate ``orbit * speed / pi`` per step: walking
    round at ``speed``, the circle widens (then narrows) by about ``orbit`` per turn, a spiral
    whose turns are one vision radius apart, starting with the search point itself in sight.

    Parameters
    ----------
    dog : ndarray of shape (n_rows, 2)
    search : ndarray of shape (n_rows, 2) or (2,)
        The point it looks round (the centre of the flock's start square, in the controllers).
    orbit : float
        The spacing of the spiral's turns (the vision radius); its smallest radius is half this.
    speed : float
        The dog's step.
    steps : ndarray of int, shape (n_rows,), optional
        The time t of each row (the episode's steps); 0 when not given.
    reach : float, optional
        The spiral's largest radius; default ``4 orbit``.

    Returns
    -------
    ndarray of shape (n_rows, 2)

    Examples
    --------
    A dog 50 m east of the search point at t = 0 with an orbit of 20 heads west, for the circle
    of radius 10:

    >>> import numpy as np
    >>> search_targets(np.array([[150.0, 100.0]]), np.array([100.0, 100.0]), 20.0, 1.5).round(2)
    array([[109.89, 101.49]])
    """
    look = np.broadcast_to(np.asarray(search, dtype=float), dog.shape)
    away = dog - look
    t = np.zeros(dog.shape[0]) if steps is None else np.asarray(steps, dtype=float)
    inner = 0.5 * orbit
    outer = max(4.0 * orbit if reach is None else float(reach), inner)
    span = outer * outer - inner * inner
    phase = np.mod(orbit * speed * t / math.pi, 2.0 * span) if span > 0 else np.zeros_like(t)
    radius = np.sqrt(inner * inner + np.where(phase < span, phase, 2.0 * span - phase))
    angle = np.arctan2(away[:, 1], away[:, 0]) + speed / radius
    return look + radius[:, None] * np.stack([np.cos(angle), np.sin(angle)], axis=1)



def large_flock_rules(
    count: FloatArray, radius: FloatArray, r_a: float, r_s: float, cluster_size: int | None, standoff: float
) -> tuple[FloatArray, FloatArray]:
    """The collecting threshold and the driving distance of the dogs of large flocks.

    Strömbom's rules scale with N: the dog collects while a sheep is further than
    ``f_N = r_a N^(2/3)`` from the centre and drives from ``r_a sqrt(N)`` behind it. For
    N = 1000 that is 200 m and 63 m: a flock spread over a 158 m square is never collected, and a
    gathered one (much denser than ``r_a sqrt(N)`` assumes, its radius about 15 m) is driven
    from so far that only its rear is within the dog's reach ``r_s`` (65 m): the flock creeps.
    For flocks larger than ``cluster_size`` both are capped:

    * threshold ``r_a min(N, cluster_size)^(2/3)`` (68 m for 200): gather until the flock is
      as cohesive as one the heuristic can drive;
    * driving distance ``min(r_a sqrt(N), radius + standoff r_s)``: behind the flock's edge by
      a fixed share of ``r_s``, so that the whole flock is within the dog's reach and walks.

    Flocks up to ``cluster_size`` (or every flock, with ``cluster_size=None``) get the
    heuristic's ``f_N`` and ``r_a sqrt(N)``.

    Parameters
    ----------
    count : ndarray of shape (n_rows,)
        Number of sheep (seen) per row.
    radius : ndarray of shape (n_rows,)
        The flock's radius (the controllers use 1.5 times the sheep's mean distance from the
        centre: the radius of a uniform disc).
    r_a, r_s : float
        The sheep's interaction and flight distances.
    cluster_size : int or None
    standoff : float
        The driving distance beyond the flock's edge, as a share of ``r_s``.

    Returns
    -------
    threshold, distance : ndarray of shape (n_rows,)

    Examples
    --------
    >>> import numpy as np
    >>> threshold, distance = large_flock_rules(np.array([100.0, 1000.0]), np.array([10.0, 15.0]), 2.0, 65.0, 200, 0.5)
    >>> threshold.round(1), distance.round(1)
    (array([43.1, 68.4]), array([20. , 47.5]))
    """
    count = np.asarray(count, dtype=float)
    limit = np.inf if cluster_size is None else float(cluster_size)
    large = count > limit
    threshold = r_a * np.minimum(count, limit) ** (2.0 / 3.0)
    heuristic = r_a * np.sqrt(count)
    distance = np.where(large, np.minimum(heuristic, np.asarray(radius, dtype=float) + standoff * r_s), heuristic)
    return threshold, distance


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
        steps: np.ndarray | None = None,
        reach: float | None = None,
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
            seen. A dog that sees none searches (:func:`search_targets`): it walks round
            ``search`` on a circle that widens with time.
        search : ndarray of shape (n_episodes, 2) or (2,), optional
            Where a dog that sees no sheep looks for them (default: where it stands).
        orbit : float, default 10.0
            First radius of the search circle and the spacing of its turns.
        steps : ndarray of int, shape (n_episodes,), optional
            The episodes' time, which sets the search circle (0 when not given).
        reach : float, optional
            The search circle's largest radius (:func:`search_targets`).

        Returns
        -------
        DogCommand
            With the phase (``collecting``) and the target point of every episode.
        """
        sheep = np.asarray(sheep, dtype=float)
        dog = np.asarray(dog, dtype=float)
        if dog.ndim == 3:
            n, k = dog.shape[:2]

            def rows(a: Any) -> Any:
                return None if a is None else np.repeat(np.broadcast_to(a, (n, *np.shape(a)[-1:])), k, axis=0)

            command = self.move(
                np.repeat(sheep, k, axis=0), dog.reshape(n * k, 2), rows(np.asarray(goal, dtype=float)),
                r_a=r_a, dog_speed=dog_speed,
                visible=None if visible is None else np.asarray(visible).reshape(n * k, -1),
                search=rows(None if search is None else np.asarray(search, dtype=float)), orbit=orbit,
                steps=None if steps is None else np.repeat(np.asarray(steps), k), reach=reach,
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
                search_point = search_targets(dog, dog if search is None else search, orbit, speed, steps, reach)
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
        searches round the centre of the flock's start square on a widening circle
        (:func:`search_targets`, the vision radius as ``orbit``).
        """
        config = state.config
        visible = getattr(state, "visible", None)
        dogs = getattr(state, "dogs", None)
        if visible is None and (dogs is None or dogs.shape[1] == 1):
            return self.move(state.sheep, state.dog, state.goal, r_a=config.flock.r_a, dog_speed=config.dog_speed)
        one = dogs.shape[1] == 1
        search, orbit, reach = _search_settings(state)
        return self.move(
            state.sheep, dogs[:, 0] if one else dogs, state.goal, r_a=config.flock.r_a, dog_speed=config.dog_speed,
            visible=None if visible is None else (visible[:, 0] if one else visible),
            search=search, orbit=orbit, steps=state.steps, reach=reach,
        )

    __call__ = command


def assign_nearest(dogs: FlockArray, targets: FlockArray) -> np.ndarray:
    """Give each dog one target, nearest pairs first: the index of each dog's target.

    Greedy matching on the distances, in every episode at once: the closest (dog, target) pair
    is matched, both leave, and so on (``n_dogs`` rounds, each vectorised over the episodes).
    Ties go to the lower dog, then the lower target.

    Parameters
    ----------
    dogs : ndarray of shape (n_episodes, n_dogs, 2)
    targets : ndarray of shape (n_episodes, n_dogs, 2)

    Returns
    -------
    ndarray of int, shape (n_episodes, n_dogs)
        A permutation of 0..n_dogs-1 in every row.

    Examples
    --------
    >>> import numpy as np
    >>> assign_nearest(np.array([[[0.0, 0.0], [10.0, 0.0]]]), np.array([[[9.0, 0.0], [1.0, 0.0]]]))
    array([[1, 0]])
    """
    n, k = dogs.shape[:2]
    offset = dogs[:, :, None, :] - targets[:, None, :, :]
    cost = np.sqrt(np.einsum("bdtk,bdtk->bdt", offset, offset)).reshape(n, k * k)
    owner = np.zeros((n, k), dtype=np.intp)
    rows = np.arange(n)
    for _ in range(k):  # k rounds of one match per episode (k is the number of dogs, a handful)
        best = np.argmin(cost, axis=1)
        dog, target = np.divmod(best, k)
        owner[rows, dog] = target
        cost = cost.reshape(n, k, k)
        cost[rows, dog, :] = np.inf
        cost[rows, :, target] = np.inf
        cost = cost.reshape(n, k * k)
    return owner


def outrun(
    dogs: FlockArray, targets: FlockArray, centre: EpisodeVectors, clearance: FloatArray, step: float = 30.0
) -> FlockArray:
    """The waypoints of dogs that go round the flock instead of through it.

    A dog whose straight segment to its target passes closer than ``clearance`` to the flock's
    centre heads instead for the point at distance ``max(clearance, its own distance)`` from the
    centre, ``step`` degrees further round it, on the side of the shorter way to the target.
    Other dogs keep their targets.

    Parameters
    ----------
    dogs, targets : ndarray of shape (n_episodes, n_dogs, 2)
    centre : ndarray of shape (n_episodes, 2)
    clearance : ndarray of shape (n_episodes,)
    step : float, default 30.0
        Degrees.

    Returns
    -------
    ndarray of shape (n_episodes, n_dogs, 2)

    Examples
    --------
    A dog east of a flock at the origin with its target due west goes round by the north or
    the south (here: the north, the shorter way for a target a little north of west):

    >>> import numpy as np
    >>> way = outrun(np.array([[[20.0, 0.0]]]), np.array([[[-20.0, 1.0]]]), np.zeros((1, 2)), np.array([10.0]))
    >>> way.round(2)
    array([[[17.32, 10.  ]]])
    """
    a = dogs - centre[:, None, :]
    b = targets - centre[:, None, :]
    ab = b - a
    length2 = np.einsum("bdk,bdk->bd", ab, ab)
    t = np.clip(-np.einsum("bdk,bdk->bd", a, ab) / np.where(length2 > 0.0, length2, 1.0), 0.0, 1.0)
    closest = a + t[..., None] * ab
    blocked = np.einsum("bdk,bdk->bd", closest, closest) < (clearance**2)[:, None]
    if not blocked.any():
        return targets
    side = np.where(a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0] >= 0.0, 1.0, -1.0)
    angle = np.arctan2(a[..., 1], a[..., 0]) + side * math.radians(step)
    radius = np.maximum(np.sqrt(np.einsum("bdk,bdk->bd", a, a)), clearance[:, None])
    way = centre[:, None, :] + radius[..., None] * np.stack([np.cos(angle), np.sin(angle)], axis=-1)
    return np.where(blocked[..., None], way, targets)


def _search_settings(state: HerdView) -> tuple[EpisodeVectors, float, float]:
    """The search of the controllers: round the centre of the flock's start square, turns one
    vision radius apart (10 without one), out to the start square's half diagonal plus r_s
    (how far a flock disturbed by a dog it cannot see may have gone)."""
    config = state.config
    low, high = config.flock.start_square(state.sheep.shape[1])
    orbit = config.vision_radius if getattr(config, "vision_radius", None) is not None else 10.0
    reach = (high - low) / math.sqrt(2.0) + config.flock.r_s
    return np.full(2, 0.5 * (low + high)), float(orbit), float(reach)


def _stepped(dog, target, speed, stop, nearest, collecting, driving, searching=None) -> DogCommand:
    """The move towards ``target`` with the heuristic's speed and stop rules (rows of any shape)."""
    offset = target - dog
    distance = np.sqrt(np.einsum("...k,...k->...", offset, offset))
    direction = unit_vectors(offset, distance)
    step = np.minimum(np.where(collecting, speed, driving), distance)
    step = np.where(nearest < stop, 0.0, step)
    return DogCommand(direction * step[..., None], direction, collecting, target, searching)


class CooperativeDogs:
    """Several dogs that share the flock: each collects its own part, then they drive on an arc.

    Every step, for each episode (all dogs see the same flock: the sheep any of them sees):

    * **parts**: the sheep seen are split by their angle about the flock's centre of mass
      (measured from the direction away from the goal, ``unit(COM - goal)``, in (-pi, pi]) into
      ``n_dogs`` parts of equal size: the first ``N / n_dogs`` by angle, the next, ...;
    * **targets**: every part with a sheep further than ``f_N = r_a N^(2/3)`` from the centre
      (N the sheep seen) needs collecting: its target is the point r_a beyond the part's
      furthest sheep, as for the single dog. The m other dogs drive: their targets are m slots
      on an arc of radius ``r_a sqrt(N)`` behind the centre, slot i at angle
      ``(i / (m - 1) - 1/2) * arc`` from the direction away from the goal (one driver: straight
      behind, the heuristic's driving point);
    * **who takes which target**: nearest free pairs first (:func:`assign_nearest`), so no two
      dogs chase the same sheep or stand on the same slot: the slots are
      ``r_a sqrt(N) * arc / (m - 1)`` apart along the arc, and the dogs drive side by side
      instead of crowding one point;
    * **outrun**: a dog whose straight way to its target passes closer to the centre than
      ``1.5 * (mean distance of the sheep from the centre) + 2 r_a`` (about the flock's radius
      plus a margin) goes round the flock instead (:func:`outrun`), as a sheepdog does, rather
      than through it;
    * the speed and the stop rule are the heuristic's; with limited vision, dogs that see no
      sheep (none of them does) search as :class:`HeuristicDog` does;
    * **large flocks** (more than ``cluster_size`` sheep seen): the threshold and the arc's
      radius of :func:`large_flock_rules`, as for :class:`ClusterDog`: the parts are collected
      while a sheep is further than ``r_a cluster_size^(2/3)`` (68 m) from the centre, so a
      spread flock of 2000 is gathered by every dog at once (``f_N`` would be 317 m: never),
      and the drivers stand ``R + standoff r_s`` behind the centre (``R`` the flock's radius)
      instead of ``r_a sqrt(N)``, close enough for the whole flock to be within their reach.

    Parameters
    ----------
    arc : float, default 90.0
        Width of the driving arc in degrees.
    outrun_step : float, default 30.0
        How far round the flock (degrees) the outrun's waypoint lies ahead of the dog.
    speed, driving_speed, stop_distance : float, optional
        As for :class:`HeuristicDog`.
    cluster_size : int or None, default 200
        Flocks up to this size get the heuristic's ``f_N`` and ``r_a sqrt(N)``; None: every flock.
    standoff : float, default 0.5
        The drivers' distance beyond the edge of a large flock, as a share of ``r_s``.

    Examples
    --------
    >>> from dogsim.env import HerdingConfig, HerdingSimulation
    >>> state = HerdingSimulation(n_sheep=50, episodes=2, seed=0, config=HerdingConfig(n_dogs=3)).state
    >>> CooperativeDogs().command(state).displacement.shape
    (2, 3, 2)
    """

    def __init__(
        self,
        arc: float = 90.0,
        speed: float | None = None,
        driving_speed: float | None = None,
        stop_distance: float | None = None,
        outrun_step: float = 30.0,
        cluster_size: int | None = 200,
        standoff: float = 0.5,
    ) -> None:
        from forcefit.validation import positive_int

        number(0, 360)(arc, "arc")
        optional(positive_int)(cluster_size, "cluster_size")
        number(0, 1)(standoff, "standoff")
        self.cluster_size = cluster_size
        self.standoff = standoff
        number(0, 180, low_open=True)(outrun_step, "outrun_step")
        self.outrun_step = outrun_step
        optional(positive_number)(speed, "speed")
        optional(positive_number)(driving_speed, "driving_speed")
        optional(non_negative_number)(stop_distance, "stop_distance")
        self.arc = arc
        self.speed = speed
        self.driving_speed = driving_speed
        self.stop_distance = stop_distance

    def __repr__(self) -> str:
        defaults = {"arc": 90.0, "outrun_step": 30.0, "cluster_size": 200}
        shown = [f"{k}={v!r}" for k, v in vars(self).items() if v is not None and defaults.get(k) != v]
        return f"CooperativeDogs({', '.join(shown)})"

    def command(self, state: HerdView) -> DogCommand:
        """The dogs' moves in every episode of ``state``, displacements of shape (n_episodes, n_dogs, 2)."""
        config = state.config
        r_a = float(config.flock.r_a)
        speed = float(config.dog_speed) if self.speed is None else float(self.speed)
        driving = speed if self.driving_speed is None else float(self.driving_speed)
        stop = 3.0 * r_a if self.stop_distance is None else float(self.stop_distance)
        sheep = state.sheep
        dogs = getattr(state, "dogs", None)
        dogs = state.dog[:, None, :] if dogs is None else dogs
        n, k = dogs.shape[:2]
        n_sheep = sheep.shape[1]
        visible = getattr(state, "visible", None)
        goal = np.broadcast_to(np.asarray(state.goal, dtype=float), (n, 2))
        seen = np.ones((n, n_sheep), dtype=bool) if visible is None else visible.any(axis=1)
        if visible is None:
            centre = centre_of_mass(sheep)
            count = np.full(n, float(n_sheep))
        else:
            shared = perceive(sheep, dogs[:, 0], seen)
            centre, count = shared.centre, shared.count.astype(float)
        behind = unit_vectors(centre - goal)
        bx, by = behind[:, 0:1], behind[:, 1:2]

        def angle(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            off = points - centre[:, None, :]
            along = off[..., 0] * bx + off[..., 1] * by
            across = bx * off[..., 1] - by * off[..., 0]
            return np.arctan2(across, along), np.sqrt(along * along + across * across)

        theta, distance = angle(sheep)
        # the seen sheep in order of angle, split into k parts of equal size
        order_key = np.where(seen, theta, np.inf)
        order = np.argsort(order_key, axis=1, kind="stable")
        position = np.empty_like(order)
        np.put_along_axis(position, order, np.broadcast_to(np.arange(n_sheep), order.shape), axis=1)
        part = np.minimum(position * k // np.maximum(count, 1.0)[:, None].astype(np.intp), k - 1)
        mine = (part[:, None, :] == np.arange(k)[None, :, None]) & seen[:, None, :]  # (n, part, sheep)
        masked = np.where(mine, distance[:, None, :], -1.0)
        index = np.argmax(masked, axis=2)
        furthest_distance = np.take_along_axis(masked, index[..., None], axis=2)[..., 0]
        furthest = sheep[np.arange(n)[:, None], index]
        mean_distance = np.where(seen, distance, 0.0).sum(axis=1) / np.maximum(count, 1.0)
        threshold, reach = large_flock_rules(count, 1.5 * mean_distance, r_a, float(config.flock.r_s),
                                             self.cluster_size, self.standoff)
        collecting = furthest_distance > threshold[:, None]
        collect_point = furthest + r_a * unit_vectors(furthest - centre[:, None, :])
        # the targets: the collecting parts' points first, then the arc slots of the other dogs
        first = np.argsort(~collecting, axis=1, kind="stable")
        n_collect = collecting.sum(axis=1, keepdims=True)
        drivers = k - n_collect
        place = np.arange(k)[None, :]
        slot_index = place - n_collect
        alpha = np.where(drivers > 1, slot_index / np.maximum(drivers - 1, 1) - 0.5, 0.0) * math.radians(self.arc)
        cos, sin = np.cos(alpha), np.sin(alpha)
        slot = np.stack([cos * bx - sin * by, sin * bx + cos * by], axis=-1)
        drive_point = centre[:, None, :] + reach[:, None, None] * slot
        ordered_collect = np.take_along_axis(collect_point, first[..., None], axis=1)
        is_collect = place < n_collect
        part_target = np.where(is_collect[..., None], ordered_collect, drive_point)  # (n, target, 2)
        owner = assign_nearest(dogs, part_target)  # (n, dog): the target each dog takes
        target = np.take_along_axis(part_target, owner[..., None], axis=1)
        collecting = np.take_along_axis(is_collect, owner, axis=1)
        # the outrun: a dog whose straight way to its target crosses the flock goes round it
        clearance = 1.5 * mean_distance + 2.0 * r_a
        target = outrun(dogs, target, centre, clearance, self.outrun_step)
        searching = np.broadcast_to((count == 0)[:, None], (n, k))
        if searching.any():
            search, orbit, reach = _search_settings(state)
            look = search_targets(dogs.reshape(-1, 2), search, orbit, speed, np.repeat(state.steps, k), reach)
            target = np.where(searching[..., None], look.reshape(n, k, 2), target)
        to_dog = sheep[:, None, :, :] - dogs[:, :, None, :]
        d2 = np.einsum("bdnk,bdnk->bdn", to_dog, to_dog)
        if visible is not None:
            d2 = np.where(visible, d2, np.inf)
        nearest = np.sqrt(d2.min(axis=2))
        command = _stepped(dogs, target, speed, stop, nearest, collecting, driving, searching)
        if getattr(state, "dogs", None) is None or k == 1:
            return DogCommand(*(None if a is None else a[:, 0] for a in (
                command.displacement, command.direction, command.collecting, command.target, command.searching)))
        return command

    __call__ = command


def cluster_labels(sheep: FlockArray, link: float) -> tuple[np.ndarray, np.ndarray, FlockArray]:
    """Split every episode's flock into clusters: sheep in touching cells of a grid of side ``link``.

    The sheep are binned into square cells of side ``link``; cells that touch (8-connected) form
    one cluster (``scipy.ndimage.label`` on all episodes at once, never across episodes).

    Parameters
    ----------
    sheep : ndarray of shape (n_episodes, n_sheep, 2)
    link : float
        Cell side: sheep closer than ``link`` along both axes are always in one cluster, sheep
        further apart than ``2 sqrt(2) link`` are joined only through others.

    Returns
    -------
    labels : ndarray of int, shape (n_episodes, n_sheep)
        Each sheep's cluster, numbered across the batch (0, 1, ...).
    sizes : ndarray of int, shape (n_clusters,)
    centres : ndarray of shape (n_clusters, 2)
        Each cluster's centre of mass.

    Examples
    --------
    >>> import numpy as np
    >>> sheep = np.array([[[0.0, 0.0], [1.0, 1.0], [50.0, 50.0]], [[0.0, 0.0], [3.0, 0.0], [6.0, 0.0]]])
    >>> labels, sizes, centres = cluster_labels(sheep, link=4.0)
    >>> labels
    array([[0, 0, 1],
           [2, 2, 2]])
    >>> sizes
    array([2, 1, 3])
    """
    from scipy import ndimage

    n, n_sheep = sheep.shape[:2]
    low = sheep.min(axis=1, keepdims=True)
    cells = np.floor((sheep - low) / float(link)).astype(np.intp)
    shape = cells.reshape(-1, 2).max(axis=0) + 1
    grid = np.zeros((n, int(shape[0]), int(shape[1])), dtype=bool)
    batch = np.repeat(np.arange(n), n_sheep)
    grid[batch, cells[..., 0].ravel(), cells[..., 1].ravel()] = True
    structure = np.zeros((3, 3, 3), dtype=bool)
    structure[1] = True
    grid_labels, count = ndimage.label(grid, structure=structure)
    labels = grid_labels[batch, cells[..., 0].ravel(), cells[..., 1].ravel()].reshape(n, n_sheep) - 1
    # renumber in order of first appearance (episode by episode), so the numbers are stable
    _, first, inverse = np.unique(labels.ravel(), return_index=True, return_inverse=True)
    rank = np.argsort(np.argsort(first, kind="stable"), kind="stable")
    labels = rank[inverse].reshape(n, n_sheep)
    sizes = np.bincount(labels.ravel())
    centres = np.stack(
        [np.bincount(labels.ravel(), weights=sheep[..., a].ravel()) for a in (0, 1)], axis=1
    ) / sizes[:, None]
    return labels, sizes, centres


class ClusterDog:
    """One dog for large flocks: it gathers the flock cluster by cluster, then drives it.

    The idea is the thesis's reference [19] for N > 200: pick a cluster, bring it into the main
    group, repeat, and drive only once the flock is cohesive. Why the plain heuristic fails
    there: it collects only while a sheep is further than ``f_N = r_a N^(2/3)`` from the centre
    of mass (200 m for N = 1000, more than a 158 m start square's half diagonal), so a large
    flock is driven while spread out, and the sheep beyond the dog's reach (r_s) stand where
    they are. This dog (for flocks larger than ``cluster_size``; smaller flocks get the
    heuristic's rules exactly) instead

    * **gathers** while any sheep is further than ``r_a min(N, cluster_size)^(2/3)`` from the
      centre of mass (68 m for the default 200, :func:`large_flock_rules`): it splits the flock
      into clusters (:func:`cluster_labels`, cells of side ``link``), takes the cluster of the
      sheep furthest from the centre (the one furthest from the main group) and heads for the
      point ``r_a max(1, sqrt(n_c))`` behind that cluster's centre on the line from the flock's
      centre, pushing the whole cluster (n_c sheep) towards the flock, one cluster after
      another (a lone sheep: r_a beyond it, the heuristic's collecting point);
    * **drives** otherwise, from ``COM + d unit(COM - goal)`` with ``d = min(r_a sqrt(N),
      R + standoff r_s)``, ``R`` the gathered flock's radius (1.5 times the sheep's mean
      distance from the centre). The heuristic's ``r_a sqrt(N)`` (63 m for N = 1000) assumes a
      flock as wide as that; a gathered flock of 1000 is about 15 m wide, so from 63 m the dog
      reaches only its rear within r_s = 65 m and the flock creeps (about 0.1 m a step, where a
      sheep walks 1). From ``R + r_s / 2`` the whole flock is within reach and walks.

    The speed and the stop rule are the heuristic's (:class:`HeuristicDog`); it sees every
    sheep and herds one dog (the first). The clusters are found for all episodes at once
    (one ``scipy.ndimage.label`` over the stacked grids), no loop over sheep or episodes.

    Parameters
    ----------
    cluster_size : int, default 200
        Flocks up to this size are herded by the heuristic's rules; it also caps N in the
        gathering threshold.
    link : float, optional
        Cell side of the clusters; default ``2 r_a``.
    speed, driving_speed, stop_distance : float, optional
        As for :class:`HeuristicDog`.
    standoff : float, default 0.5
        The driving distance beyond the gathered flock's edge, as a share of ``r_s``.

    Examples
    --------
    300 sheep spread over a 173 m square: the furthest is beyond 68 m, so the dog gathers.

    >>> from dogsim.env import HerdingConfig, HerdingSimulation
    >>> from dogsim.flock import FlockParams
    >>> config = HerdingConfig(flock=FlockParams(start_density=0.01))
    >>> state = HerdingSimulation(n_sheep=300, episodes=2, seed=0, config=config).state
    >>> ClusterDog().command(state).collecting
    array([ True,  True])
    """

    def __init__(
        self,
        cluster_size: int = 200,
        link: float | None = None,
        speed: float | None = None,
        driving_speed: float | None = None,
        stop_distance: float | None = None,
        standoff: float = 0.5,
    ) -> None:
        from forcefit.validation import positive_int

        positive_int(cluster_size, "cluster_size")
        number(0, 1)(standoff, "standoff")
        self.standoff = standoff
        optional(positive_number)(link, "link")
        self.cluster_size = cluster_size
        self.link = link
        self._dog = HeuristicDog(speed, driving_speed, stop_distance)

    def __repr__(self) -> str:
        shown = [f"{k}={v!r}" for k, v in self.get_params().items() if v is not None and not (k == "cluster_size" and v == 200)]
        return f"ClusterDog({', '.join(shown)})"

    def get_params(self) -> dict[str, Any]:
        return {"cluster_size": self.cluster_size, "link": self.link, "standoff": self.standoff, **vars(self._dog)}

    def command(self, state: HerdView) -> DogCommand:
        """The dog's move for every episode of ``state``."""
        config = state.config
        sheep = state.sheep
        n_sheep = sheep.shape[1]
        if n_sheep <= self.cluster_size:
            return self._dog.command(state)
        r_a = float(config.flock.r_a)
        dog = state.dog
        n = sheep.shape[0]
        centre = centre_of_mass(sheep)
        index, furthest_distance = furthest_sheep(sheep, centre)
        gathering = furthest_distance > collecting_threshold(self.cluster_size, r_a)
        labels, sizes, centres = cluster_labels(sheep, 2.0 * r_a if self.link is None else float(self.link))
        cluster = labels[np.arange(n), index]
        size = sizes[cluster].astype(float)
        where = centres[cluster]
        # a lone sheep is collected as the heuristic does: r_a beyond it
        where = np.where((size == 1)[:, None], sheep[np.arange(n), index], where)
        behind = where + (r_a * np.sqrt(size))[:, None] * unit_vectors(where - centre)
        offset = sheep - centre[:, None, :]
        radius = 1.5 * np.sqrt(np.einsum("bnk,bnk->bn", offset, offset)).mean(axis=1)
        _, reach = large_flock_rules(np.full(n, float(n_sheep)), radius, r_a, float(config.flock.r_s),
                                     self.cluster_size, self.standoff)
        drive = centre + reach[:, None] * unit_vectors(centre - np.asarray(state.goal, dtype=float))
        target = np.where(gathering[:, None], behind, drive)
        d = self._dog
        speed = float(config.dog_speed) if d.speed is None else float(d.speed)
        driving = speed if d.driving_speed is None else float(d.driving_speed)
        stop = 3.0 * r_a if d.stop_distance is None else float(d.stop_distance)
        command = _stepped(dog, target, speed, stop, nearest_sheep_distance(sheep, dog), gathering, driving)
        dogs = getattr(state, "dogs", None)
        if dogs is not None and dogs.shape[1] > 1:
            raise ValueError(f"ClusterDog herds with one dog, the state has {dogs.shape[1]}")
        return command

    __call__ = command


__all__ = [
    "ClusterDog",
    "CooperativeDogs",
    "DogCommand",
    "assign_nearest",
    "outrun",
    "HerdView",
    "HeuristicDog",
    "cluster_labels",
    "collecting_threshold",
    "furthest_sheep",
    "heuristic_targets",
    "is_collecting",
    "large_flock_rules",
    "nearest_sheep_distance",
    "perceive",
    "Perception",
    "search_targets",
    "sight",
]
