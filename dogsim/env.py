"""The herding task: configuration, batched state and simulator, observations, and the gymnasium env.

One simulator steps everything. :class:`HerdingSimulation` holds a batch of episodes (each with
its own random stream) and advances them together; :class:`HerdingEnv` is that simulator with a
single episode behind the gymnasium API, and :func:`dogsim.runner.run` drives many episodes at
once under a controller. The same (seed, episode index) therefore gives the same trajectory
alone, inside any batch, and in the env.

A step, for every episode that is still running:

1. the dog moves by the controller's displacement (in the env: ``dog_speed`` along the action's
   direction), from the state at time t;
2. the sheep respond to the dog's new position (:class:`dogsim.flock.StrombomFlock`);
3. the step counter advances; the episode **succeeds** when the flock's centre of mass is
   closer than ``goal_radius`` to the goal (checked after every step), and is **done** when it
   succeeded or has taken ``max_steps`` steps.

Finished episodes are frozen: nothing of theirs moves or draws random numbers any more.

Random streams. Episode ``i`` of seed ``s`` draws from
``Generator(PCG64(SeedSequence(s, spawn_key=(i,))))`` (the ``i``-th child of
``SeedSequence(s).spawn``): first its starting flock (positions, then headings, see
:func:`dogsim.flock.initial_flock`), then the dog's start, uniform in the field, then, for every
step, ``random((n_sheep, 2))``: column 0 is the angle of each sheep's noise direction (times
2 pi), column 1 its grazing draw (a grazing step when below p). Draws are made in blocks of many
steps; a block is the same numbers as the steps drawn one at a time, so the block length never
changes a trajectory.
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
    StrombomFlock,
    centre_of_mass,
    check_flock_arrays,
    initial_flock,
    noise_from_uniforms,
)
from dogsim.render import draw_state
from dogsim.shepherd import (
    collecting_threshold,
    furthest_sheep,
    is_collecting,
    nearest_sheep_distance,
)
from forcefit.validation import (
    is_integer,
    non_negative_int,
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
    """

    flock: FlockParams = field(default_factory=FlockParams)
    goal: tuple[float, float] = (0.0, 0.0)
    goal_radius: float = 10.0
    max_steps: int = 500
    dog_speed: float = 1.5

    def __post_init__(self) -> None:
        if not isinstance(self.flock, FlockParams):
            raise TypeError(f"flock must be a FlockParams, got {type(self.flock).__name__}")
        goal = np.asarray(self.goal, dtype=float) if _is_pair(self.goal) else None
        if goal is None:
            raise ValueError(f"goal must be a pair of numbers (x, y), got {self.goal!r}")
        if not np.isfinite(goal).all():
            raise ValueError(f"goal must be finite, got {self.goal!r}")
        size = self.flock.field_size
        if not ((goal >= 0.0) & (goal <= size)).all():
            raise ValueError(
                f"goal must lie in the field [0, {size}]^2, got ({goal[0]:g}, {goal[1]:g})"
            )
        object.__setattr__(self, "goal", (float(goal[0]), float(goal[1])))
        object.__setattr__(self, "goal_radius", positive_number(self.goal_radius, "goal_radius"))
        object.__setattr__(self, "max_steps", positive_int(self.max_steps, "max_steps"))
        object.__setattr__(self, "dog_speed", positive_number(self.dog_speed, "dog_speed"))

    def replace(self, **changes: Any) -> HerdingConfig:
        """A copy with some fields changed (``flock=`` may also be a dict of FlockParams fields)."""
        flock = changes.get("flock")
        if isinstance(flock, dict):
            changes["flock"] = dataclasses.replace(self.flock, **flock)
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """All parameters, JSON-ready."""
        return {
            "flock": self.flock.to_dict(),
            "goal": list(self.goal),
            "goal_radius": self.goal_radius,
            "max_steps": self.max_steps,
            "dog_speed": self.dog_speed,
        }


def _is_pair(value: object) -> bool:
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        return False
    return array.shape == (2,)


def episode_rng(seed: int, episode: int) -> np.random.Generator:
    """The random stream of episode ``episode`` of seed ``seed`` (see the module docstring)."""
    return np.random.Generator(
        np.random.PCG64(
            np.random.SeedSequence(non_negative_int(seed, "seed"), spawn_key=(non_negative_int(episode, "episode"),))
        )
    )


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
    dog : ndarray of shape (n_episodes, 2)
    steps : ndarray of int, shape (n_episodes,)
        Steps taken so far.
    success : ndarray of bool, shape (n_episodes,)
        The flock's centre reached the goal.
    done : ndarray of bool, shape (n_episodes,)
        Succeeded or out of time; a done episode no longer moves.
    episode_ids : ndarray of int, shape (n_episodes,)
        Index of each episode in its seed's family of streams.
    config : HerdingConfig
    """

    sheep: FlockArray
    headings: FlockArray
    dog: EpisodeVectors
    steps: IntArray
    success: BoolArray
    done: BoolArray
    episode_ids: IntArray
    config: HerdingConfig

    @classmethod
    def from_arrays(
        cls,
        sheep: FlockArray,
        dog: EpisodeVectors,
        *,
        headings: FlockArray | None = None,
        config: HerdingConfig | None = None,
        steps: IntArray | None = None,
    ) -> HerdingState:
        """A validated state made from arrays (for controllers, tests and hand-made scenes).

        Parameters
        ----------
        sheep : ndarray of shape (n_episodes, n_sheep, 2)
        dog : ndarray of shape (n_episodes, 2)
        headings : ndarray of shape (n_episodes, n_sheep, 2), optional
            Defaults to +x for every sheep.
        config : HerdingConfig, optional
        steps : ndarray of int, shape (n_episodes,), optional
            Defaults to zeros.
        """
        config = HerdingConfig() if config is None else config
        sheep = np.asarray(sheep, dtype=float)
        dog = np.asarray(dog, dtype=float)
        if headings is None:
            headings = np.zeros_like(sheep)
            if headings.ndim == 3 and headings.shape[-1] == 2:
                headings[..., 0] = 1.0
        headings = np.asarray(headings, dtype=float)
        check_flock_arrays(sheep, headings, dog)
        if sheep.shape[1] < 1:
            raise ValueError(f"the flock needs at least one sheep, got shape {sheep.shape}")
        n = sheep.shape[0]
        steps = np.zeros(n, dtype=np.intp) if steps is None else np.asarray(steps, dtype=np.intp)
        if steps.shape != (n,):
            raise ValueError(f"steps must have shape ({n},), got {steps.shape}")
        state = cls(sheep, headings, dog, steps, np.zeros(n, bool), np.zeros(n, bool), np.arange(n), config)
        success = state.goal_distance < config.goal_radius
        success &= steps > 0
        done = success | (steps >= config.max_steps)
        return dataclasses.replace(state, success=success, done=done)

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
        """The goal, repeated per episode, shape (n_episodes, 2)."""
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
            self.dog[rows],
            self.steps[rows],
            self.success[rows],
            self.done[rows],
            self.episode_ids[rows],
            self.config,
        )


def observe(state: HerdingState) -> Observations:
    """The thesis's ten-value observation of every episode (section 3.2.1).

    Returns
    -------
    ndarray of shape (n_episodes, 10)
        Centre of mass (x, y), furthest sheep from it (x, y), goal (x, y), dog (x, y), distance
        centre-to-furthest, distance centre-to-goal (:data:`OBSERVATION_NAMES`).
    """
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

    Attributes
    ----------
    state : HerdingState
        The current state (replaced, not modified, by :meth:`step`).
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
    ) -> None:
        self.config = HerdingConfig() if config is None else config
        if not isinstance(self.config, HerdingConfig):
            raise TypeError(f"config must be a HerdingConfig, got {type(self.config).__name__}")
        self.n_sheep = positive_int(n_sheep, "n_sheep")
        self.seed = non_negative_int(seed, "seed")
        if is_integer(episodes):
            ids = np.arange(positive_int(episodes, "n_episodes"))
        else:
            ids = np.asarray([non_negative_int(e, "episode index") for e in episodes], dtype=np.intp)
            if ids.size == 0:
                raise ValueError("episodes must not be empty")
        self.flock = StrombomFlock(self.config.flock)
        self.rngs = [episode_rng(self.seed, int(i)) for i in ids]
        n = ids.size
        sheep = np.empty((n, self.n_sheep, 2))
        headings = np.empty((n, self.n_sheep, 2))
        dog = np.empty((n, 2))
        size = self.config.flock.field_size
        for e, rng in enumerate(self.rngs):
            sheep[e], headings[e] = initial_flock(rng, self.n_sheep, self.config.flock)
            dog[e] = rng.uniform(0.0, size, size=2)
        zeros = np.zeros(n, dtype=bool)
        self.state = HerdingState(sheep, headings, dog, np.zeros(n, np.intp), zeros, zeros.copy(), ids, self.config)
        self._block_steps = int(
            max(1, min(_MAX_BLOCK_STEPS, _BLOCK_NUMBERS // max(1, n * self.n_sheep * 2)))
        )
        self._block = np.empty((n, self._block_steps, self.n_sheep, 2))
        self._clock = 0  # steps taken by the running episodes (they all started together)

    @property
    def n_episodes(self) -> int:
        return self.state.n_episodes

    def _draws(self, rows: IntArray) -> np.ndarray:
        """This step's uniform draws of the episodes ``rows``, shape (len(rows), n_sheep, 2)."""
        k = self._clock % self._block_steps
        if k == 0:
            for e in rows:
                self._block[e] = self.rngs[e].random((self._block_steps, self.n_sheep, 2))
        return self._block[rows, k]

    def step(self, displacement: EpisodeVectors) -> HerdingState:
        """Move each running episode's dog by ``displacement``, then its sheep; returns the new state.

        Parameters
        ----------
        displacement : ndarray of shape (n_episodes, 2)
            The dog's move in every episode (rows of finished episodes are ignored).
        """
        state = self.state
        displacement = np.asarray(displacement, dtype=float)
        if displacement.shape != (state.n_episodes, 2):
            raise ValueError(
                f"displacement must have shape ({state.n_episodes}, 2), got {displacement.shape}"
            )
        running = ~state.done
        if not running.any():
            return state
        everyone = bool(running.all())
        rows = np.arange(state.n_episodes) if everyone else np.flatnonzero(running)
        move = displacement if everyone else displacement[rows]
        if not np.isfinite(move).all():
            bad = rows[~np.isfinite(move).all(axis=1)][0]
            raise ValueError(f"displacement must be finite, got {displacement[bad]} for episode row {bad}")

        noise, graze = noise_from_uniforms(self._draws(rows), self.config.flock.p)
        if everyone:
            dog = state.dog + move
            sheep, headings = self.flock._step(state.sheep, state.headings, dog, noise, graze)
        else:
            dog = state.dog.copy()
            dog[rows] += move
            sheep, headings = state.sheep.copy(), state.headings.copy()
            sheep[rows], headings[rows] = self.flock._step(
                state.sheep[rows], state.headings[rows], dog[rows], noise, graze
            )
        self._clock += 1
        steps = state.steps + running
        centre = centre_of_mass(sheep)
        offset = centre - np.asarray(self.config.goal)
        goal_distance = np.sqrt(np.einsum("bk,bk->b", offset, offset))
        success = state.success | (running & (goal_distance < self.config.goal_radius))
        done = success | (steps >= self.config.max_steps)
        new = HerdingState(sheep, headings, dog, steps, success, done, state.episode_ids, self.config)
        new.__dict__["centre"] = centre  # the cached properties, already computed
        new.__dict__["goal_distance"] = goal_distance
        self.state = new
        return new


def _observation_bounds(config: HerdingConfig) -> tuple[FloatArray, FloatArray]:
    """Finite bounds that every observation of an episode of ``config`` lies within."""
    f = config.flock
    reach_sheep = f.delta * config.max_steps
    reach_dog = config.dog_speed * config.max_steps
    low = min(f.start_low - reach_sheep, -reach_dog, 0.0)
    high = max(f.start_high + reach_sheep, f.field_size + reach_dog)
    spread = math.sqrt(2.0) * (f.start_high - f.start_low + 2.0 * reach_sheep)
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
    ``goal_radius`` to the goal (``info["success"]``), and is truncated after ``max_steps``
    steps. ``info`` also holds ``steps``, ``collecting`` (the state's phase), ``seed`` and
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
        optional(one_of(self.metadata["render_modes"]))(render_mode, "render_mode")
        self.render_mode = render_mode
        self.action_space = spaces.Discrete(8)
        low, high = _observation_bounds(self.config)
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
        """Move the dog one step in direction ``action`` (0..7), then the sheep.

        Returns the observation, the reward (the decrease of the centre-to-goal distance),
        ``terminated`` (the flock's centre reached the goal), ``truncated`` (``max_steps``
        reached) and the info dict.
        """
        if self._simulation is None:
            raise RuntimeError("call reset() before step()")
        if not self.action_space.contains(action):
            raise ValueError(f"action must be an integer in 0..7, got {action!r}")
        before = self.state
        if before.done[0]:
            raise RuntimeError("the episode has ended (terminated or truncated); call reset()")
        displacement = self.config.dog_speed * ACTION_VECTORS[int(action)][None, :]
        after = self._simulation.step(displacement)
        self._trail.append(after.dog[0].copy())
        reward = float(before.goal_distance[0] - after.goal_distance[0])
        terminated = bool(after.success[0])
        truncated = bool(after.done[0] and not terminated)
        return observe(after)[0], reward, terminated, truncated, self._info()

    def render(self) -> np.ndarray | None:
        """The field, flock, dog (with its path so far) and goal as an RGB array (``rgb_array`` mode)."""
        if self.render_mode is None:
            return None
        return draw_state(self.state, trail=np.array(self._trail))


def _register() -> None:
    if ENV_ID not in gymnasium.registry:
        gymnasium.register(id=ENV_ID, entry_point="dogsim.env:HerdingEnv")


_register()

__all__ = [
    "ACTION_NAMES",
    "ACTION_VECTORS",
    "ENV_ID",
    "OBSERVATION_NAMES",
    "HerdingConfig",
    "HerdingEnv",
    "HerdingSimulation",
    "HerdingState",
    "episode_rng",
    "observe",
    "snap_to_action",
]
