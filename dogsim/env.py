"""The herding task: configuration, batched state and simulator, observations, and the gymnasium env.

One simulator steps everything. :class:`HerdingSimulation` holds a batch of episodes (each with
its own random stream) and advances them together; :class:`HerdingEnv` is that simulator with a
single episode behind the gymnasium API, and :func:`dogsim.runner.run` drives many episodes at
once under a controller. The same (seed, episode index) therefore gives the same trajectory
alone, inside any batch, and in the env.

A step, for every episode that is still running:

1. the dogs move by the controller's displacements (in the env: ``dog_speed`` along the action's
   direction), from the state at time t; a dog that moved takes the direction of its move as its
   heading (what its view cone looks along);
2. the sheep respond to the dogs' new positions (:class:`dogsim.flock.StrombomFlock`; with
   several dogs, each sheep is repelled by every dog within r_s, see :mod:`dogsim.flock`);
3. the step counter advances; the episode **succeeds** when the flock's centre of mass is
   closer than ``goal_radius`` to the goal (checked after every step), and is **done** when it
   succeeded or has taken ``max_steps`` steps.

Finished episodes are frozen: nothing of theirs moves or draws random numbers any more.

Random streams. Episode ``i`` of seed ``s`` draws from
``Generator(PCG64(SeedSequence(s, spawn_key=(i,))))`` (the ``i``-th child of
``SeedSequence(s).spawn``): first its starting flock (positions, then headings, see
:func:`dogsim.flock.initial_flock`), then the dogs' starts, ``uniform(0, field_size, (n_dogs, 2))``
(one dog: ``uniform(0, field_size, 2)``, the same numbers), then, for dogs 1, 2, ... in order,
redraws ``uniform(0, field_size, 2)`` of a dog while it is closer than ``3 r_a`` to an earlier one,
then, for every step, ``random((n_sheep, 2))``: column 0 is the angle of each sheep's noise
direction (times 2 pi), column 1 its grazing draw (a grazing step when below p); one draw per
sheep per step whatever the number of dogs. The dogs' first headings point at the centre of the
start square (no draw). Draws are made in blocks of many
steps; a block is the same numbers as the steps drawn one at a time, so the block length never
changes a trajectory. Under a configuration with ``start_spread`` the flock is drawn by
:func:`scattered_flock` (its centre, the sheep, the headings); with ``dog_start_distance`` each
dog's start is one angle, ``uniform(0, 2 pi, n_dogs)``; with ``goal_spread`` the episode's goal,
``uniform(-goal_spread, goal_spread, 2)`` about ``goal``, follows the dogs' starts.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from dogsim._typing import (
    Actions,
    BoolArray,
    EpisodeVectors,
    FloatArray,
    FlockArray,
    IntArray,
    Observations,
)
from dogsim.flock import (
    FlockParams,
    FlockTerm,
    StrombomFlock,
    centre_of_mass,
    check_flock_arrays,
    initial_flock,
    noise_from_uniforms,
    random_headings,
)
from dogsim.fused import for_parts, resolve_engine
from dogsim.fused import sheep_step as fused_sheep_step
from dogsim.render import draw_state
from dogsim.shepherd import (
    collecting_threshold,
    furthest_sheep,
    is_collecting,
    nearest_sheep_distance,
    perceive,
    sight,
)
from forcefit.neighbours import unit_vectors
from forcefit.validation import (
    finite_number,
    is_integer,
    non_negative_int,
    non_negative_number,
    number,
    one_of,
    optional,
    positive_int,
    positive_number,
)

#: the eight actions' unit vectors, shape (8, 2): action k points at angle k * 45 degrees
#: counter-clockwise from +x, i.e. E, NE, N, NW, W, SW, S, SE
ACTION_VECTORS: FloatArray = np.array(
    [[math.cos(k * math.pi / 4), math.sin(k * math.pi / 4)] for k in range(8)]
)
ACTION_VECTORS[np.abs(ACTION_VECTORS) < 1e-15] = 0.0
ACTION_VECTORS.setflags(write=False)
#: compass names of the actions, in the order of :data:`ACTION_VECTORS`
ACTION_NAMES: tuple[str, ...] = ("E", "NE", "N", "NW", "W", "SW", "S", "SE")
#: names of the ten observation values (thesis section 3.2.1), in order
OBSERVATION_NAMES: tuple[str, ...] = (
    "centre_x",
    "centre_y",
    "furthest_x",
    "furthest_y",
    "goal_x",
    "goal_y",
    "dog_x",
    "dog_y",
    "furthest_distance",
    "goal_distance",
)
#: the registered id of :class:`HerdingEnv` (``gymnasium.make(ENV_ID, n_sheep=25)``)
ENV_ID = "dogsim/Herding-v0"

#: random numbers held per block (all episodes together), which sets the block length
_BLOCK_NUMBERS = 1 << 21
_MAX_BLOCK_STEPS = 64


def snap_to_action(directions: EpisodeVectors) -> Actions:
    """The action nearest in angle to each direction.

    Parameters
    ----------
    directions : ndarray of shape (n_episodes, 2)
        Desired headings (any length). A zero direction snaps to action 0; an exact tie between
        two actions goes to the lower index.

    Returns
    -------
    ndarray of int, shape (n_episodes,)
        Indices into :data:`ACTION_VECTORS`.
    """
    directions = np.asarray(directions, dtype=float)
    if directions.ndim != 2 or directions.shape[1] != 2:
        raise ValueError(f"directions must have shape (n_episodes, 2), got {directions.shape}")
    if not np.isfinite(directions).all():
        raise ValueError("directions must be finite")
    return np.argmax(directions @ ACTION_VECTORS.T, axis=1).astype(np.intp)


@dataclass(frozen=True)
class HerdingConfig:
    """The herding task: the sheep, the goal, the time limit and the dog's step.

    Parameters
    ----------
    flock : FlockParams, optional
        The sheep and the field (Strömbom et al.'s defaults; the thesis's field and start square).
    goal : tuple of float, default (0.0, 0.0)
        Where the flock must be brought; must lie in the field [0, field_size]^2.
    goal_radius : float, default 10.0
        Success when the flock's centre of mass is closer than this to the goal.
    max_steps : int, default 500
        An episode that has not succeeded after this many steps fails (the thesis's 500).
    dog_speed : float, default 1.5
        Length of the dog's step: every env action moves the dog this far, and it is the
        heuristic dog's default speed (delta_s).
    n_dogs : int, default 1
        Dogs per episode. They start uniformly in the field at least ``3 r_a`` apart, so the
        field places at most ``floor(field_size^2 / (2 pi (3 r_a)^2))`` of them
        (:meth:`max_dogs`).
    vision_radius : float or None, default None
        None: every dog sees every sheep (the thesis). A radius: a dog sees the sheep closer
        than this (:func:`dogsim.shepherd.sight`); controllers and observations use only those.
    view_angle : float or None, default None
        None: a dog sees all around. An angle in degrees, in (0, 360]: the full width of the
        view cone about the dog's heading.
    sheep_terms : sequence of dogsim.flock.FlockTerm, default ()
        More forces on the sheep, appended to Strömbom's (``StrombomFlock(extra_terms=...)``).
    field_origin : float, default 0.0
        The field is the square [field_origin, field_origin + flock.field_size]^2.
    start_spread : float or None, default None
        None: the sheep start uniformly in the flock's start square
        (:meth:`dogsim.flock.FlockParams.start_square`). A number s: the flock's centre is drawn
        uniformly in the field and every sheep uniformly in the square of half-width s around it.
    goal_spread : float, default 0.0
        Each episode's goal is drawn uniformly in the square of half-width ``goal_spread``
        around ``goal`` (0: every episode's goal is ``goal``).
    dog_start_distance : float or None, default None
        None: the dogs start uniformly in the field. A number d: each dog starts d from the
        flock's centre at a uniformly random angle (from the drawn centre of the start square
        with ``start_spread``, else from the sheep's centre of mass).
    action_repeat : int, default 1
        Simulator steps per decision: a controller or policy is asked every ``action_repeat``
        steps and its move is repeated until the next decision (``max_steps`` counts simulator
        steps; :attr:`decision_limit` the decisions).
    diagonal_step : float or None, default None
        Length along each axis of a diagonal action's move; None: ``dog_speed / sqrt(2)``
        (every action moves ``dog_speed``).
    max_goal_distance : float or None, default None
        An episode fails as soon as the flock's centre is this far or further from the goal.
    max_spread : float or None, default None
        An episode fails as soon as the sheep's mean distance from their centre reaches this.

    Notes
    -----
    :meth:`thesis_chapter3` is the setup of the thesis's chapter 3 experiments (the
    shepherd_gym environment); the defaults are chapter 2's task, as the rest of the toolkit
    has it.

    Examples
    --------
    >>> HerdingConfig(n_dogs=0)
    Traceback (most recent call last):
        ...
    ValueError: n_dogs must be a positive integer, got 0
    >>> HerdingConfig(vision_radius=0)
    Traceback (most recent call last):
        ...
    ValueError: vision_radius must be None or a positive finite number, got 0
    """

    flock: FlockParams = field(default_factory=FlockParams)
    goal: tuple[float, float] = (0.0, 0.0)
    goal_radius: float = 10.0
    max_steps: int = 500
    dog_speed: float = 1.5
    n_dogs: int = 1
    vision_radius: float | None = None
    view_angle: float | None = None
    sheep_terms: tuple[FlockTerm, ...] = ()
    field_origin: float = 0.0
    start_spread: float | None = None
    goal_spread: float = 0.0
    dog_start_distance: float | None = None
    action_repeat: int = 1
    diagonal_step: float | None = None
    max_goal_distance: float | None = None
    max_spread: float | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.flock, FlockParams):
            raise TypeError(f"flock must be a FlockParams, got {type(self.flock).__name__}")
        goal = np.asarray(self.goal, dtype=float) if _is_pair(self.goal) else None
        if goal is None:
            raise ValueError(f"goal must be a pair of numbers (x, y), got {self.goal!r}")
        if not np.isfinite(goal).all():
            raise ValueError(f"goal must be finite, got {self.goal!r}")
        object.__setattr__(self, "field_origin", finite_number(self.field_origin, "field_origin"))
        object.__setattr__(self, "goal_spread", non_negative_number(self.goal_spread, "goal_spread"))
        size = self.flock.field_size
        low, high = self.field_origin, self.field_origin + size
        if not ((goal - self.goal_spread >= low) & (goal + self.goal_spread <= high)).all():
            where = f"({goal[0]:g}, {goal[1]:g})" + (f" +- {self.goal_spread:g}" if self.goal_spread else "")
            raise ValueError(f"goal must lie in the field [{low:g}, {high}]^2, got {where}")
        object.__setattr__(self, "action_repeat", positive_int(self.action_repeat, "action_repeat"))
        for name in ("start_spread", "dog_start_distance", "diagonal_step", "max_goal_distance", "max_spread"):
            object.__setattr__(self, name, optional(positive_number)(getattr(self, name), name))
        if self.start_spread is not None and 2.0 * self.start_spread > size:
            raise ValueError(
                f"start_spread must be at most half the field's side ({size / 2:g}) so that the start "
                f"area fits in the field, got {self.start_spread:g}"
            )
        object.__setattr__(self, "goal", (float(goal[0]), float(goal[1])))
        object.__setattr__(self, "goal_radius", positive_number(self.goal_radius, "goal_radius"))
        object.__setattr__(self, "max_steps", positive_int(self.max_steps, "max_steps"))
        object.__setattr__(self, "dog_speed", positive_number(self.dog_speed, "dog_speed"))
        object.__setattr__(self, "n_dogs", positive_int(self.n_dogs, "n_dogs"))
        if self.n_dogs > self.max_dogs():
            raise ValueError(
                f"n_dogs must be at most {self.max_dogs()} (the dogs start at least 3 r_a = "
                f"{self.dog_separation:g} apart in the field [0, {size:g}]^2), got {self.n_dogs}"
            )
        object.__setattr__(self, "vision_radius", optional(positive_number)(self.vision_radius, "vision_radius"))
        angle = optional(number(0, 360, low_open=True))(self.view_angle, "view_angle")
        object.__setattr__(self, "view_angle", angle)
        terms = tuple(self.sheep_terms)
        for k, t in enumerate(terms):
            if not isinstance(t, FlockTerm):
                raise TypeError(f"sheep_terms[{k}] must be a dogsim.flock.FlockTerm, got {type(t).__name__}")
        object.__setattr__(self, "sheep_terms", terms)

    @classmethod
    def thesis_chapter3(cls, **changes: Any) -> HerdingConfig:
        """The setup of the thesis's chapter 3 experiments: the shepherd_gym environment.

        Section 3.3 says the sheep and the dog start "uniformly in the field"; the thesis's
        public environment (shepherd_gym, N. Koganti 2019), which matches chapter 3 point for
        point, starts them as follows, and this preset reproduces it:

        * the field is [-200, 200]^2; the flock's centre is uniform in it and every sheep uniform
          in the square of +-50 around that centre;
        * the goal is uniform in [-10, 10]^2; success when the flock's centre is within 1.0 of it;
        * the dog starts 60 from the flock's centre at a uniformly random angle;
        * every action lasts 3 simulator steps; the dog moves 1.5 per step along an axis and
          1.225 (sqrt(1.5)) along each axis on a diagonal; at most 500 actions (1,500 steps);
        * failure as soon as the centre is 400 from the goal or the sheep's mean distance from
          their centre reaches 100;
        * the sheep's weights are Strömbom's (h 0.5, c 1.05, rho_a 2, rho_s 1, e 0.3, r_a 2) with
          r_s = 70 and no grazing: every sheep steps 1 every step (``p = 1``), attraction to the
          centre and repulsion from the dog only within r_s.

        Its expert is the heuristic snapped to the eight actions at 1.5 in both phases, with no
        stop rule (:class:`dogsim.demos.SnappedExpert`, the demonstrations' default).

        Parameters
        ----------
        **changes
            Fields to change (as :meth:`replace`).

        Examples
        --------
        >>> config = HerdingConfig.thesis_chapter3()
        >>> config.field_origin, config.flock.field_size, config.action_repeat, config.max_steps
        (-200.0, 400.0, 3, 1500)
        """
        base = cls(
            flock=FlockParams(field_size=400.0, r_s=70.0, p=1.0),
            goal=(0.0, 0.0),
            goal_radius=1.0,
            max_steps=1500,
            dog_speed=1.5,
            field_origin=-200.0,
            start_spread=50.0,
            goal_spread=10.0,
            dog_start_distance=60.0,
            action_repeat=3,
            diagonal_step=math.sqrt(1.5),
            max_goal_distance=400.0,
            max_spread=100.0,
        )
        return base.replace(**changes) if changes else base

    @classmethod
    def named(cls, setup: str) -> HerdingConfig:
        """The configuration of a named setup (:data:`SETUPS`): ``"chapter2"`` (the defaults) or ``"chapter3"``."""
        one_of(SETUPS)(setup, "setup")
        return cls() if setup == "chapter2" else cls.thesis_chapter3()

    @property
    def action_displacements(self) -> FloatArray:
        """The dog's move under each of the eight actions, shape (8, 2)."""
        moves = self.dog_speed * np.asarray(ACTION_VECTORS)
        if self.diagonal_step is not None:
            moves[1::2] = self.diagonal_step * np.sign(ACTION_VECTORS[1::2])
        return moves

    @property
    def decision_limit(self) -> int:
        """Decisions (env actions) an episode may take: ``ceil(max_steps / action_repeat)``."""
        return -(-self.max_steps // self.action_repeat)

    @property
    def dog_separation(self) -> float:
        """How far apart the dogs start at least: ``3 r_a`` (the heuristic's stop distance)."""
        return 3.0 * self.flock.r_a

    def max_dogs(self) -> int:
        """The most dogs the field places: ``floor(field_size^2 / (2 pi dog_separation^2))``.

        Each dog's exclusion disc then covers at most half the field, so that the uniform
        redraws of :class:`HerdingSimulation` end quickly.
        """
        return max(1, int(self.flock.field_size**2 / (2.0 * math.pi * self.dog_separation**2)))

    @property
    def full_vision(self) -> bool:
        """Whether every dog sees every sheep (no vision radius, no view cone)."""
        return self.vision_radius is None and self.view_angle is None

    def replace(self, **changes: Any) -> HerdingConfig:
        """A copy with some fields changed (``flock=`` may also be a dict of FlockParams fields)."""
        flock = changes.get("flock")
        if isinstance(flock, dict):
            changes["flock"] = dataclasses.replace(self.flock, **flock)
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """All parameters, JSON-ready.

        ``n_dogs``, ``vision_radius``, ``view_angle``, ``sheep_terms`` and the fields of the
        chapter 3 setup are listed when they differ from their defaults (one dog, full vision, no
        extra terms, chapter 2's task), so that the thesis's tasks read as before.
        """
        out: dict[str, Any] = {
            "flock": self.flock.to_dict(),
            "goal": list(self.goal),
            "goal_radius": self.goal_radius,
            "max_steps": self.max_steps,
            "dog_speed": self.dog_speed,
        }
        if self.n_dogs != 1:
            out["n_dogs"] = self.n_dogs
        if self.vision_radius is not None:
            out["vision_radius"] = self.vision_radius
        if self.view_angle is not None:
            out["view_angle"] = self.view_angle
        if self.sheep_terms:
            out["sheep_terms"] = [t.to_dict() for t in self.sheep_terms]
        for name in _SETUP_FIELDS:
            if getattr(self, name) != _SETUP_DEFAULTS[name]:
                out[name] = getattr(self, name)
        return out


#: the named setups of :meth:`HerdingConfig.named` (``--setup`` on the command lines)
SETUPS = ("chapter2", "chapter3")
#: the fields of the chapter 3 setup; :meth:`HerdingConfig.to_dict` lists them only when they
#: differ from their defaults, so that the chapter 2 task reads as before
_SETUP_FIELDS = (
    "field_origin", "start_spread", "goal_spread", "dog_start_distance", "action_repeat",
    "diagonal_step", "max_goal_distance", "max_spread",
)
_SETUP_DEFAULTS = {f.name: f.default for f in dataclasses.fields(HerdingConfig) if f.name in _SETUP_FIELDS}


def _is_pair(value: object) -> bool:
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        return False
    return array.shape == (2,)


def episode_rng(seed: int, episode: int) -> np.random.Generator:
    """The random stream of episode ``episode`` of seed ``seed`` (see the module docstring)."""
    return _stream(non_negative_int(seed, "seed"), non_negative_int(episode, "episode"))


def _stream(seed: int, episode: int) -> np.random.Generator:  # episode_rng of checked integers
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed, spawn_key=(episode,))))


@dataclass(frozen=True, eq=False)
class HerdingState:
    """The full state of a batch of episodes at one moment (what a controller sees).

    The arrays are never modified in place by the simulator (each step makes new ones), so a
    state can be kept, e.g. in a recording. Derived quantities are computed on first use.

    Attributes
    ----------
    sheep : ndarray of shape (n_episodes, n_sheep, 2)
    headings : ndarray of shape (n_episodes, n_sheep, 2)
        Heading of each sheep's last step.
    dogs : ndarray of shape (n_episodes, n_dogs, 2)
        The dogs' positions (:attr:`dog` is the first dog's, shape (n_episodes, 2)).
    steps : ndarray of int, shape (n_episodes,)
        Steps taken so far.
    success : ndarray of bool, shape (n_episodes,)
        The flock's centre reached the goal.
    done : ndarray of bool, shape (n_episodes,)
        Succeeded or out of time; a done episode no longer moves.
    episode_ids : ndarray of int, shape (n_episodes,)
        Index of each episode in its seed's family of streams.
    config : HerdingConfig
    dog_headings : ndarray of shape (n_episodes, n_dogs, 2), optional
        The direction of each dog's last move (what its view cone looks along); when not given,
        towards the centre of the flock's start square.
    goals : ndarray of shape (n_episodes, 2), optional
        Each episode's goal when the configuration draws one per episode (``goal_spread``);
        None: ``config.goal`` for every episode (read :attr:`goal` either way).
    """

    sheep: FlockArray
    headings: FlockArray
    dogs: FlockArray
    steps: IntArray
    success: BoolArray
    done: BoolArray
    episode_ids: IntArray
    config: HerdingConfig
    dog_headings: FlockArray | None = None
    goals: EpisodeVectors | None = None

    def __post_init__(self) -> None:
        dogs = np.asarray(self.dogs, dtype=float)
        if dogs.ndim == 2:
            dogs = dogs[:, None, :]
        object.__setattr__(self, "dogs", dogs)
        if self.dog_headings is None:
            object.__setattr__(self, "dog_headings", initial_dog_headings(dogs, self.config, self.sheep.shape[1]))

    @classmethod
    def from_arrays(
        cls,
        sheep: FlockArray,
        dog: EpisodeVectors,
        *,
        headings: FlockArray | None = None,
        config: HerdingConfig | None = None,
        steps: IntArray | None = None,
        dog_headings: FlockArray | None = None,
    ) -> HerdingState:
        """A validated state made from arrays (for controllers, tests and hand-made scenes).

        Parameters
        ----------
        sheep : ndarray of shape (n_episodes, n_sheep, 2)
        dog : ndarray of shape (n_episodes, 2) or (n_episodes, n_dogs, 2)
        headings : ndarray of shape (n_episodes, n_sheep, 2), optional
            Defaults to +x for every sheep.
        config : HerdingConfig, optional
            Defaults to the thesis's task with as many dogs as ``dog`` holds.
        steps : ndarray of int, shape (n_episodes,), optional
            Defaults to zeros.
        dog_headings : ndarray of shape (n_episodes, n_dogs, 2), optional
            Defaults to towards the centre of the start square.
        """
        sheep = np.asarray(sheep, dtype=float)
        dog = np.asarray(dog, dtype=float)
        n_dogs = dog.shape[1] if dog.ndim == 3 else 1
        config = HerdingConfig(n_dogs=n_dogs) if config is None else config
        if headings is None:
            headings = np.zeros_like(sheep)
            if headings.ndim == 3 and headings.shape[-1] == 2:
                headings[..., 0] = 1.0
        headings = np.asarray(headings, dtype=float)
        check_flock_arrays(sheep, headings, dog)
        if sheep.shape[1] < 1:
            raise ValueError(f"the flock needs at least one sheep, got shape {sheep.shape}")
        if n_dogs != config.n_dogs:
            raise ValueError(f"dog holds {n_dogs} dogs per episode, but config.n_dogs is {config.n_dogs}")
        n = sheep.shape[0]
        steps = np.zeros(n, dtype=np.intp) if steps is None else np.asarray(steps, dtype=np.intp)
        if steps.shape != (n,):
            raise ValueError(f"steps must have shape ({n},), got {steps.shape}")
        if dog_headings is not None:
            dog_headings = np.asarray(dog_headings, dtype=float)
            if dog_headings.shape != (n, n_dogs, 2):
                raise ValueError(f"dog_headings must have shape ({n}, {n_dogs}, 2), got {dog_headings.shape}")
        state = cls(sheep, headings, dog, steps, np.zeros(n, bool), np.zeros(n, bool), np.arange(n), config,
                    dog_headings)
        success = state.goal_distance < config.goal_radius
        success &= steps > 0
        done = success | (steps >= config.max_steps)
        return dataclasses.replace(state, success=success, done=done)

    @property
    def dog(self) -> EpisodeVectors:
        """The first dog's position (the only one's with one dog), shape (n_episodes, 2)."""
        return self.dogs[:, 0]

    @property
    def n_dogs(self) -> int:
        return int(self.dogs.shape[1])

    @cached_property
    def visible(self) -> BoolArray | None:
        """Which sheep each dog sees, shape (n_episodes, n_dogs, n_sheep); None with full vision.

        :func:`dogsim.shepherd.sight` with the configuration's vision radius and view angle.
        """
        config = self.config
        if config.full_vision:
            return None
        return sight(self.sheep, self.dogs, self.dog_headings, config.vision_radius, config.view_angle)

    # -- sizes ----------------------------------------------------------------------------------
    @property
    def n_episodes(self) -> int:
        return int(self.sheep.shape[0])

    @property
    def n_sheep(self) -> int:
        return int(self.sheep.shape[1])

    # -- derived quantities ---------------------------------------------------------------------
    @cached_property
    def centre(self) -> EpisodeVectors:
        """The flock's centre of mass, shape (n_episodes, 2)."""
        return centre_of_mass(self.sheep)

    @cached_property
    def _furthest(self) -> tuple[IntArray, FloatArray]:
        return furthest_sheep(self.sheep, self.centre)

    @property
    def furthest_index(self) -> IntArray:
        """Index of the sheep furthest from the centre, shape (n_episodes,)."""
        return self._furthest[0]

    @cached_property
    def furthest(self) -> EpisodeVectors:
        """Position of the sheep furthest from the centre, shape (n_episodes, 2)."""
        return self.sheep[np.arange(self.n_episodes), self.furthest_index]

    @property
    def furthest_distance(self) -> FloatArray:
        """Distance from the centre to the furthest sheep, shape (n_episodes,)."""
        return self._furthest[1]

    @cached_property
    def goal(self) -> EpisodeVectors:
        """Each episode's goal, shape (n_episodes, 2)."""
        if self.goals is not None:
            return self.goals
        return np.broadcast_to(np.asarray(self.config.goal), (self.n_episodes, 2))

    @cached_property
    def goal_distance(self) -> FloatArray:
        """Distance from the centre to the goal, shape (n_episodes,)."""
        offset = self.centre - self.goal
        return np.sqrt(np.einsum("bk,bk->b", offset, offset))

    @cached_property
    def collecting(self) -> BoolArray:
        """Whether the flock needs collecting (furthest sheep beyond f_N), shape (n_episodes,).

        The heuristic dog's phase, and a property of the state whatever controls the dog.
        """
        return is_collecting(self.furthest_distance, self.n_sheep, self.config.flock.r_a)

    @property
    def collecting_threshold(self) -> float:
        """f_N = r_a N^(2/3)."""
        return collecting_threshold(self.n_sheep, self.config.flock.r_a)

    @cached_property
    def nearest_sheep_distance(self) -> FloatArray:
        """Distance from the dog to its nearest sheep, shape (n_episodes,)."""
        return nearest_sheep_distance(self.sheep, self.dog)

    # -- batches --------------------------------------------------------------------------------
    def select(self, rows: IntArray | BoolArray) -> HerdingState:
        """The state of a subset of the episodes (an index array or a boolean mask)."""
        rows = np.asarray(rows)
        if rows.dtype == bool:
            rows = np.flatnonzero(rows)
        return HerdingState(
            self.sheep[rows],
            self.headings[rows],
            self.dogs[rows],
            self.steps[rows],
            self.success[rows],
            self.done[rows],
            self.episode_ids[rows],
            self.config,
            self.dog_headings[rows],
            None if self.goals is None else self.goals[rows],
        )


def initial_dog_headings(dogs: FlockArray, config: HerdingConfig, n_sheep: int) -> FlockArray:
    """The dogs' first headings: towards the centre of the flock's start square (+x at it).

    Parameters
    ----------
    dogs : ndarray of shape (n_episodes, n_dogs, 2)
    config : HerdingConfig
    n_sheep : int
        Sets the start square (:meth:`dogsim.flock.FlockParams.start_square`).
    """
    low, high = config.flock.start_square(max(1, n_sheep))
    heading = unit_vectors(0.5 * (low + high) - dogs)
    heading[np.einsum("bdk,bdk->bd", heading, heading) == 0.0] = (1.0, 0.0)
    return heading


def observe(state: HerdingState, dog: int | None = None) -> Observations:
    """The thesis's ten-value observation of every episode (section 3.2.1), as a dog sees it.

    With full vision every dog sees the same centre of mass and furthest sheep; with a vision
    radius or a view cone (:attr:`HerdingConfig.vision_radius`) they are those of the sheep the
    dog sees (:func:`dogsim.shepherd.perceive`, the heuristic's own perception), and where it
    sees none, the dog's own position (distance 0).

    Parameters
    ----------
    state : HerdingState
    dog : int, optional
        Which dog observes. By default the only dog (shape (n_episodes, 10)) or, with several,
        every dog (shape (n_episodes, n_dogs, 10)).

    Returns
    -------
    ndarray of shape (n_episodes, 10) or (n_episodes, n_dogs, 10)
        Centre of mass (x, y), furthest sheep from it (x, y), goal (x, y), dog (x, y), distance
        centre-to-furthest, distance centre-to-goal (:data:`OBSERVATION_NAMES`).
    """
    if dog is not None:
        dog = int(dog)
        if not 0 <= dog < state.n_dogs:
            raise ValueError(f"dog must be an index in 0..{state.n_dogs - 1}, got {dog}")
    if state.visible is None and (dog == 0 or (dog is None and state.n_dogs == 1)):
        return np.concatenate(
            [
                state.centre,
                state.furthest,
                state.goal,
                state.dog,
                state.furthest_distance[:, None],
                state.goal_distance[:, None],
            ],
            axis=1,
        )
    n, k = state.n_episodes, state.n_dogs
    dogs = state.dogs if dog is None else state.dogs[:, dog : dog + 1]
    m = dogs.shape[1]
    if state.visible is None:
        centre = np.repeat(state.centre[:, None], m, axis=1)
        furthest = np.repeat(state.furthest[:, None], m, axis=1)
        far = np.repeat(state.furthest_distance[:, None], m, axis=1)
    else:
        visible = state.visible if dog is None else state.visible[:, dog : dog + 1]
        seen = perceive(np.repeat(state.sheep, m, axis=0), dogs.reshape(-1, 2), visible.reshape(n * m, -1))
        centre = seen.centre.reshape(n, m, 2)
        furthest = seen.furthest.reshape(n, m, 2)
        far = seen.furthest_distance.reshape(n, m)
    goal = np.broadcast_to(np.asarray(state.config.goal) if state.goals is None else state.goals[:, None], (n, m, 2))
    offset = centre - goal
    goal_distance = np.sqrt(np.einsum("bdk,bdk->bd", offset, offset))
    out = np.concatenate([centre, furthest, goal, dogs, far[..., None], goal_distance[..., None]], axis=2)
    return out[:, 0] if (dog is not None or k == 1) else out


class HerdingSimulation:
    """A batch of herding episodes advanced together, each with its own random stream.

    Parameters
    ----------
    n_sheep : int
        Sheep per episode.
    episodes : int or sequence of int
        The number of episodes (indices 0..n-1) or the episode indices themselves; episode i
        of ``seed`` is the same wherever it runs.
    seed : int
        Root seed of the episodes' streams.
    config : HerdingConfig, optional
    engine : {"auto", "fused", "reference"}, default "auto"
        How the sheep are stepped: ``"reference"`` evaluates their forces as forcefit terms
        (:class:`dogsim.flock.StrombomFlock`), ``"fused"`` runs the compiled kernel of
        :mod:`dogsim.fused` (the same numbers), ``"auto"`` the fused one where it applies
        (:func:`dogsim.fused.fused_applies`).

    Attributes
    ----------
    state : HerdingState
        The current state (replaced, not modified, by :meth:`step`).
    engine : str
        ``"fused"`` or ``"reference"``, the engine in use.
    rngs : list of numpy.random.Generator
        Each episode's stream.

    Examples
    --------
    Three episodes of 25 sheep, one step with the dogs standing still:

    >>> import numpy as np
    >>> from dogsim.env import HerdingSimulation
    >>> sim = HerdingSimulation(n_sheep=25, episodes=3, seed=0)
    >>> sim.state.sheep.shape, sim.state.dog.shape
    ((3, 25, 2), (3, 2))
    >>> state = sim.step(np.zeros((3, 2)))
    >>> state.steps, state.done
    (array([1, 1, 1]), array([False, False, False]))

    Episode 1 of the batch, run on its own, is the same episode:

    >>> alone = HerdingSimulation(n_sheep=25, episodes=[1], seed=0)
    >>> bool(np.array_equal(alone.step(np.zeros((1, 2))).sheep[0], state.sheep[1]))
    True
    """

    def __init__(
        self,
        n_sheep: int,
        episodes: int | Sequence[int] = 1,
        seed: int = 0,
        config: HerdingConfig | None = None,
        engine: str = "auto",
    ) -> None:
        self.config = HerdingConfig() if config is None else config
        if not isinstance(self.config, HerdingConfig):
            raise TypeError(f"config must be a HerdingConfig, got {type(self.config).__name__}")
        self.engine = resolve_engine(engine, self.config)
        self.n_sheep = positive_int(n_sheep, "n_sheep")
        self.seed = non_negative_int(seed, "seed")
        if is_integer(episodes):
            ids = np.arange(positive_int(episodes, "n_episodes"))
        else:
            ids = np.asarray([non_negative_int(e, "episode index") for e in episodes], dtype=np.intp)
            if ids.size == 0:
                raise ValueError("episodes must not be empty")
        self.flock = StrombomFlock(self.config.flock, self.config.sheep_terms)
        self.config.flock.start_square(self.n_sheep)  # the start square fits the field and fence
        self.rngs = [_stream(self.seed, int(i)) for i in ids]
        n = ids.size
        k = self.config.n_dogs
        sheep = np.empty((n, self.n_sheep, 2))
        headings = np.empty((n, self.n_sheep, 2))
        dogs = np.empty((n, k, 2))
        config = self.config
        goals = np.empty((n, 2)) if config.goal_spread else None
        for e, rng in enumerate(self.rngs):
            if config.start_spread is None:
                initial_flock(rng, self.n_sheep, config.flock, out=(sheep[e], headings[e]))
                middle = None
            else:
                low, high = config.field_origin, config.field_origin + config.flock.field_size
                sheep[e], headings[e], middle = scattered_flock(rng, self.n_sheep, low, high, config.start_spread)
            if config.dog_start_distance is None:
                dogs[e] = _place_dogs(rng, config)
            else:  # around the drawn centre of the start square, as shepherd_gym places its dog
                angle = rng.uniform(0.0, 2.0 * math.pi, size=k)
                around = sheep[e].mean(axis=0) if middle is None else middle
                dogs[e] = around + config.dog_start_distance * np.stack([np.cos(angle), np.sin(angle)], axis=1)
            if goals is not None:
                goals[e] = np.asarray(config.goal) + rng.uniform(-config.goal_spread, config.goal_spread, size=2)
        zeros = np.zeros(n, dtype=bool)
        self.state = HerdingState(sheep, headings, dogs, np.zeros(n, np.intp), zeros, zeros.copy(), ids, self.config,
                                  goals=goals)
        self._block_steps = int(
            max(1, min(_MAX_BLOCK_STEPS, _BLOCK_NUMBERS // max(1, n * self.n_sheep * 2)))
        )
        self._block = np.empty((n, self._block_steps, self.n_sheep, 2))
        self._clock = 0  # steps taken by the running episodes (they all started together)

    @property
    def n_episodes(self) -> int:
        return self.state.n_episodes

    @property
    def clock(self) -> int:
        """Steps taken so far by the episodes still running (they all started together)."""
        return self._clock

    def block_draws(self, rows: IntArray, fill: bool = True) -> tuple[np.ndarray, int]:
        """The random blocks, shape (n_episodes, block_steps, n_sheep, 2), and this step's place k.

        This step's draws are ``blocks[e, k]``. When k is 0 the next blocks of ``rows`` (the
        running episodes) are drawn, unless ``fill`` is False (the caller then calls
        :meth:`fill_block` itself, as :func:`dogsim.fused.run_heuristic` does on each thread, and
        :meth:`advance_clock` with the steps it took).
        """
        k = self._clock % self._block_steps
        if k == 0 and fill:
            rows = np.asarray(rows, dtype=np.intp)
            for_parts(self.fill_block, rows, rows.size * self._block_steps * self.n_sheep)
        return self._block, k

    def fill_block(self, rows: IntArray) -> None:
        """Draw the next block of the episodes ``rows`` in place, each from its own generator
        (its numbers do not depend on the rows drawn with it, nor on the thread)."""
        for e in rows:
            self.rngs[e].random(out=self._block[e])

    def advance_clock(self, steps: int) -> None:
        """Count ``steps`` steps taken outside :meth:`step` (after :meth:`block_draws`)."""
        self._clock += int(steps)

    def replace_episode(self, row: int, other: HerdingSimulation) -> None:
        """Put the one episode of ``other`` (its state and its random stream) at row ``row``.

        For batches whose episodes start at their own times (:class:`dogsim.vector.HerdingVectorEnv`
        restarts each finished episode on its own): from then on the batch draws its random
        numbers step by step, which gives every episode the numbers it draws alone.
        """
        if other.n_episodes != 1 or other.n_sheep != self.n_sheep or other.config != self.config:
            raise ValueError("replace_episode needs a one-episode simulation of the same task")
        if self._block_steps != 1:
            self._block_steps = 1
            self._block = np.empty((self.n_episodes, 1, self.n_sheep, 2))
        self.rngs[row] = other.rngs[0]
        state, new = self.state, other.state
        changed = {}
        for f in dataclasses.fields(state):
            value = getattr(state, f.name)
            if isinstance(value, np.ndarray):
                value = value.copy()
                value[row] = getattr(new, f.name)[0]
                changed[f.name] = value
        self.state = dataclasses.replace(state, **changed)

    def _draws(self, rows: IntArray) -> np.ndarray:
        """This step's uniform draws of the episodes ``rows``, shape (len(rows), n_sheep, 2)."""
        block, k = self.block_draws(rows)
        return block[rows, k]

    def _sheep_step(
        self, sheep: FlockArray, headings: FlockArray, dog: EpisodeVectors, uniforms: np.ndarray
    ) -> tuple[FlockArray, FlockArray]:
        if self.engine == "fused":
            return fused_sheep_step(sheep, headings, dog, uniforms, self.config.flock)
        noise, graze = noise_from_uniforms(uniforms, self.config.flock.p)
        return self.flock._step(sheep, headings, dog, noise, graze)

    def step(self, displacement: EpisodeVectors) -> HerdingState:
        """Move each running episode's dogs by ``displacement``, then its sheep; returns the new state.

        Parameters
        ----------
        displacement : ndarray of shape (n_episodes, 2) or (n_episodes, n_dogs, 2)
            The dogs' moves in every episode (rows of finished episodes are ignored); the first
            shape for one dog.
        """
        state = self.state
        displacement = np.asarray(displacement, dtype=float)
        k = state.n_dogs
        if displacement.shape == (state.n_episodes, 2) and k == 1:
            displacement = displacement[:, None, :]
        if displacement.shape != (state.n_episodes, k, 2):
            expected = f"({state.n_episodes}, 2)" if k == 1 else f"({state.n_episodes}, {k}, 2)"
            raise ValueError(f"displacement must have shape {expected}, got {displacement.shape}")
        running = ~state.done
        if not running.any():
            return state
        everyone = bool(running.all())
        rows = np.arange(state.n_episodes) if everyone else np.flatnonzero(running)
        move = displacement if everyone else displacement[rows]
        if not np.isfinite(move).all():
            bad = rows[~np.isfinite(move).all(axis=(1, 2))][0]
            shown = displacement[bad, 0] if k == 1 else displacement[bad]
            raise ValueError(f"displacement must be finite, got {shown} for episode row {bad}")

        uniforms = self._draws(rows)
        # the sheep see one dog as an (n, 2) array: the same arithmetic as the single-dog step
        sheep_see = (lambda d: d[:, 0]) if k == 1 else (lambda d: d)
        length = np.einsum("bdk,bdk->bd", move, move)
        turned = np.where((length > 0.0)[..., None], unit_vectors(move, np.sqrt(length)), state.dog_headings[rows])
        if everyone:
            dogs = state.dogs + move
            dog_headings = turned
            sheep, headings = self._sheep_step(state.sheep, state.headings, sheep_see(dogs), uniforms)
        else:
            dogs = state.dogs.copy()
            dogs[rows] += move
            dog_headings = state.dog_headings.copy()
            dog_headings[rows] = turned
            sheep, headings = state.sheep.copy(), state.headings.copy()
            sheep[rows], headings[rows] = self._sheep_step(
                state.sheep[rows], state.headings[rows], sheep_see(dogs[rows]), uniforms
            )
        self._clock += 1
        steps = state.steps + running
        config = self.config
        centre = centre_of_mass(sheep)
        offset = centre - (np.asarray(config.goal) if state.goals is None else state.goals)
        goal_distance = np.sqrt(np.einsum("bk,bk->b", offset, offset))
        success = state.success | (running & (goal_distance < config.goal_radius))
        done = success | (steps >= config.max_steps)
        if config.max_goal_distance is not None:  # the chapter 3 setup's failures
            done |= running & (goal_distance >= config.max_goal_distance)
        if config.max_spread is not None:
            spread = np.sqrt(((sheep - centre[:, None, :]) ** 2).sum(axis=-1)).mean(axis=-1)
            done |= running & (spread >= config.max_spread)
        new = HerdingState(sheep, headings, dogs, steps, success, done, state.episode_ids, config, dog_headings,
                           state.goals)
        new.__dict__["centre"] = centre  # the cached properties, already computed
        new.__dict__["goal_distance"] = goal_distance
        self.state = new
        return new


def _place_dogs(rng: np.random.Generator, config: HerdingConfig) -> FlockArray:
    """One episode's dogs' starts, shape (n_dogs, 2) (the draws of the module docstring)."""
    low, high = config.field_origin, config.field_origin + config.flock.field_size
    if config.n_dogs == 1:
        return rng.uniform(low, high, size=2)[None, :]
    dogs = rng.uniform(low, high, size=(config.n_dogs, 2))
    gap2 = config.dog_separation**2
    for j in range(1, config.n_dogs):  # at most a few hundred dogs, once per episode
        while (((dogs[:j] - dogs[j]) ** 2).sum(axis=1) < gap2).any():
            dogs[j] = rng.uniform(low, high, size=2)
    return dogs


def scattered_flock(
    rng: np.random.Generator, n_sheep: int, low: float, high: float, spread: float
) -> tuple[FlockArray, FlockArray, np.ndarray]:
    """One episode's starting flock under :attr:`HerdingConfig.start_spread`.

    The centre uniform in [low, high]^2, each sheep uniform in the square of half-width
    ``spread`` around it, then the headings as uniformly random unit vectors, in that order.

    Returns
    -------
    positions, headings : ndarray of shape (n_sheep, 2)
    centre : ndarray of shape (2,)
        The drawn centre of the start square.
    """
    centre = rng.uniform(low, high, size=2)
    positions = centre + rng.uniform(-spread, spread, size=(n_sheep, 2))
    return positions, random_headings(rng, n_sheep), centre


def _observation_bounds(config: HerdingConfig, n_sheep: int) -> tuple[FloatArray, FloatArray]:
    """Finite bounds that every observation of an episode of ``config`` lies within."""
    f = config.flock
    origin, size = config.field_origin, f.field_size
    if config.start_spread is None:
        start_low, start_high = f.start_square(n_sheep)
        side = start_high - start_low
    else:
        start_low, start_high = origin - config.start_spread, origin + size + config.start_spread
        side = 2.0 * config.start_spread
    reach_sheep = f.delta * config.max_steps
    reach_dog = max(config.dog_speed, math.sqrt(2.0) * (config.diagonal_step or 0.0)) * config.max_steps
    dog_low, dog_high = origin, origin + size
    if config.dog_start_distance is not None:
        dog_low = min(dog_low, start_low - config.dog_start_distance)
        dog_high = max(dog_high, start_high + config.dog_start_distance)
    low = min(start_low - reach_sheep, dog_low - reach_dog, origin)
    high = max(start_high + reach_sheep, dog_high + reach_dog, origin + size)
    spread = math.sqrt(2.0) * (side + 2.0 * reach_sheep)
    span = math.sqrt(2.0) * (high - low)
    lows = np.array([low] * 8 + [0.0, 0.0])
    highs = np.array([high] * 8 + [spread, span])
    return lows, highs


class HerdingEnv(gymnasium.Env):
    """Herd a Strömbom flock to the goal with eight discrete moves (thesis chapter 3).

    Parameters
    ----------
    n_sheep : int, default 25
    config : HerdingConfig, optional
        Field, sheep, goal, time limit and the dog's step (the thesis's defaults).
    render_mode : {None, "rgb_array"}
        ``"rgb_array"``: :meth:`render` returns a picture of the field as an (H, W, 3) uint8 array.

    Attributes
    ----------
    action_space : Discrete(8)
        Action k moves the dog ``dog_speed`` (1.5) along ``ACTION_VECTORS[k]``: E, NE, N, NW, W,
        SW, S, SE.
    observation_space : Box of shape (10,), float64
        :func:`observe`: centre of mass (x, y), furthest sheep (x, y), goal (x, y), dog (x, y),
        centre-to-furthest distance, centre-to-goal distance. The bounds are finite and
        rigorous: no sheep or dog gets further than ``max_steps`` steps from where it may start.

    Notes
    -----
    **Reward.** The decrease of the centre-to-goal distance over the step (positive while the
    flock approaches the goal; an episode's return is the distance gained).

    **Termination.** The episode terminates when the centre of mass comes closer than
    ``goal_radius`` to the goal (``info["success"]``) or fails (the configuration's
    ``max_goal_distance`` or ``max_spread``), and is truncated after ``max_steps`` simulator
    steps (an action lasts ``action_repeat`` of them). ``info`` also holds ``steps``, ``collecting`` (the state's phase), ``seed`` and
    ``episode``.

    **Seeding**, only through ``reset(seed=...)``: ``reset(seed=s)`` starts episode 0 of seed
    ``s``; each further ``reset()`` starts the next episode of the same seed (1, 2, ...), and
    ``reset(seed=s, options={"episode": i})`` starts episode ``i``. Episode i of seed s is the
    same trajectory as episode i of :func:`dogsim.runner.run` (and of
    :class:`HerdingSimulation`) with seed s, under the same actions. Without any seed, the root
    seed is drawn from ``np_random`` (gymnasium's entropy-seeded generator), and ``info`` reports
    it so that any episode can be replayed.

    The env is registered as :data:`ENV_ID`: ``gymnasium.make("dogsim/Herding-v0", n_sheep=25)``.

    Examples
    --------
    >>> import gymnasium
    >>> import dogsim
    >>> env = gymnasium.make(dogsim.ENV_ID, n_sheep=25)
    >>> env.action_space, env.observation_space.shape
    (Discrete(8), (10,))
    >>> observation, info = env.reset(seed=0)
    >>> info
    {'seed': 0, 'episode': 0, 'steps': 0, 'success': False, 'collecting': True}
    >>> observation, reward, terminated, truncated, info = env.step(4)  # the dog steps west
    >>> info["steps"], terminated, truncated
    (1, False, False)
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(
        self,
        n_sheep: int = 25,
        config: HerdingConfig | None = None,
        render_mode: str | None = None,
    ) -> None:
        self.n_sheep = positive_int(n_sheep, "n_sheep")
        self.config = HerdingConfig() if config is None else config
        if not isinstance(self.config, HerdingConfig):
            raise TypeError(f"config must be a HerdingConfig, got {type(self.config).__name__}")
        if self.config.n_dogs != 1:
            raise ValueError(
                f"HerdingEnv moves one dog: config.n_dogs must be 1, got {self.config.n_dogs} "
                "(run several dogs with dogsim.runner.run and a controller)"
            )
        optional(one_of(self.metadata["render_modes"]))(render_mode, "render_mode")
        self.render_mode = render_mode
        self.action_space = spaces.Discrete(8)
        low, high = _observation_bounds(self.config, self.n_sheep)
        self.observation_space = spaces.Box(low=low, high=high, dtype=np.float64)
        # how to make this env again (gymnasium.make sets it too; check_env uses it)
        self.spec = dataclasses.replace(
            gymnasium.spec(ENV_ID), kwargs={"n_sheep": self.n_sheep, "config": self.config}
        )
        self._root_seed: int | None = None
        self._episode = -1
        self._simulation: HerdingSimulation | None = None
        self._trail: list[np.ndarray] = []

    @property
    def state(self) -> HerdingState:
        """The current :class:`HerdingState` (one episode)."""
        if self._simulation is None:
            raise RuntimeError("call reset() before reading the state")
        return self._simulation.state

    def _info(self) -> dict[str, Any]:
        state = self.state
        return {
            "seed": self._root_seed,
            "episode": self._episode,
            "steps": int(state.steps[0]),
            "success": bool(state.success[0]),
            "collecting": bool(state.collecting[0]),
        }

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode; returns the first observation and the info dict.

        ``seed`` starts episode 0 of that seed's family (the same episode as
        :func:`dogsim.runner.run` with that seed); a later ``reset()`` without a seed starts the
        next episode of the family; ``options={"episode": i}`` picks episode ``i``.
        """
        if seed is not None:
            seed = non_negative_int(seed, "seed")
        super().reset(seed=seed)
        options = {} if options is None else dict(options)
        unknown = set(options) - {"episode"}
        if unknown:
            raise ValueError(f"unknown reset options {sorted(unknown)}; the only option is 'episode'")
        if seed is not None:
            self._root_seed = seed
            self._episode = -1
        elif self._root_seed is None:
            self._root_seed = int(self.np_random.integers(2**63 - 1))
        if "episode" in options:
            self._episode = non_negative_int(options["episode"], "options['episode']")
        else:
            self._episode += 1
        self._simulation = HerdingSimulation(self.n_sheep, [self._episode], self._root_seed, self.config)
        self._trail = [self.state.dog[0].copy()]
        return observe(self.state)[0], self._info()

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Move the dog in direction ``action`` (0..7), then the sheep, ``config.action_repeat`` times.

        Returns the observation, the reward (the decrease of the centre-to-goal distance),
        ``terminated`` (the flock's centre reached the goal, or the episode failed under the
        configuration's ``max_goal_distance`` or ``max_spread``), ``truncated`` (``max_steps``
        simulator steps reached) and the info dict.
        """
        if self._simulation is None:
            raise RuntimeError("call reset() before step()")
        if not self.action_space.contains(action):
            raise ValueError(f"action must be an integer in 0..7, got {action!r}")
        before = self.state
        if before.done[0]:
            raise RuntimeError("the episode has ended (terminated or truncated); call reset()")
        displacement = self.config.action_displacements[int(action)][None, :]
        for _ in range(self.config.action_repeat):
            after = self._simulation.step(displacement)
            self._trail.append(after.dog[0].copy())
            if after.done[0]:
                break
        reward = float(before.goal_distance[0] - after.goal_distance[0])
        # a failure (the configuration's max_goal_distance or max_spread) ends the episode too
        terminated = bool(after.success[0] or (after.done[0] and after.steps[0] < self.config.max_steps))
        truncated = bool(after.done[0] and not terminated)
        return observe(after)[0], reward, terminated, truncated, self._info()

    def render(self) -> np.ndarray | None:
        """The field, flock, dog (with its path so far) and goal as an RGB array (``rgb_array`` mode)."""
        if self.render_mode is None:
            return None
        return draw_state(self.state, trail=np.array(self._trail))


def _register() -> None:
    if ENV_ID not in gymnasium.registry:
        gymnasium.register(id=ENV_ID, entry_point="dogsim.env:HerdingEnv", vector_entry_point="dogsim.vector:HerdingVectorEnv")


_register()

__all__ = [
    "ACTION_NAMES",
    "ACTION_VECTORS",
    "ENV_ID",
    "OBSERVATION_NAMES",
    "SETUPS",
    "HerdingConfig",
    "HerdingEnv",
    "HerdingSimulation",
    "HerdingState",
    "episode_rng",
    "initial_dog_headings",
    "observe",
    "scattered_flock",
    "snap_to_action",
]
