"""Expert demonstrations: (observation, action) pairs of the heuristic dog, with episode ids.

:func:`collect_demonstrations` runs the heuristic dog (:class:`dogsim.shepherd.HeuristicDog`)
for a number of seeded episodes (thesis section 3.3: N = 25 sheep, 125 runs, the sheep uniform
in their start square and the dog uniform in the field; :class:`dogsim.env.HerdingSimulation`)
and records, at every state it acts in, the state's encoding and the action: the heuristic's
continuous desired direction snapped to the nearest of the eight directions
(:func:`dogsim.env.snap_to_action`, ties to the lower index, E, NE, N, NW, W, SW, S, SE).

The expert demonstrates in the learner's action space. By default it moves as the action it is
recorded with (:class:`SnappedExpert`: that direction, at the dog's speed, every step), as the
thesis's expert did in its gym environment of eight actions: a (state, action) pair is then a
state and what was done in it, and the demonstrated states are those a dog with the eight
actions reaches. ``discrete=False`` lets the heuristic move its own way instead (any direction,
shorter last steps, standing still under its stop rule) and snaps only the labels. A clone of
that continuous expert always moves and soon stands where the expert never stood (it walks into
the flock where the expert would have waited), and the absolute encoding gives it nothing to
recover with; as the demonstrator, the snapped heuristic herds as well as the continuous one
(the measurements are in ``docs/studies/bc_learning_curve.md``).

Steps where the expert would stand still. Strömbom's dog stops while a sheep is closer than
``3 r_a`` to it; its desired direction still exists, and the snapped expert moves along it,
which brings it close to the flock more often. Every sample carries the flag ``stopped``
(the stop rule holds there), and ``stopped="skip"`` leaves those states out
(``python -m studies.bc_learning_curve`` compares the two; :meth:`Demonstrations.select` makes
either choice afterwards).

:func:`label_states` is the other half of DAgger (:func:`dogsim.bc.dagger`): a learner drives
the dog (possibly mixed with the expert, with probability ``beta`` per episode and step), and
the expert labels the states the learner visits.

Episodes are identified by (seed, episode index, flock size): episode i of seed s is the same
initial scene and random stream for every dog (:func:`dogsim.env.episode_rng`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from dogsim._typing import Actions, BoolArray, IntArray, Observations
from dogsim.encodings import Encoding, get_encoding
from dogsim.env import (
    ACTION_VECTORS,
    HerdingConfig,
    HerdingState,
    snap_to_action,
)
from dogsim.runner import RunResult, as_controller, run
from dogsim.shepherd import DogCommand, HeuristicDog
from forcefit.validation import non_negative_int, one_of, positive_int, probability

#: what to do with the states where the expert stands still (see the module docstring)
STOPPED_CHOICES = ("keep", "skip")


@dataclass(frozen=True, eq=False)
class Demonstrations:
    """Labelled states: what a dog saw and what the expert did (or would have done).

    Attributes
    ----------
    observations : ndarray of shape (n_samples, n_features)
        The encoded states (:attr:`encoding`).
    actions : ndarray of int, shape (n_samples,)
        The expert's action in 0..7 (:data:`dogsim.env.ACTION_VECTORS`).
    episode : ndarray of int, shape (n_samples,)
        Episode index within its seed's family.
    step : ndarray of int, shape (n_samples,)
        Time of the state in its episode (0 = start).
    seed : ndarray of int, shape (n_samples,)
        Root seed of the episode.
    n_sheep : ndarray of int, shape (n_samples,)
        Flock size of the episode.
    collecting : ndarray of bool, shape (n_samples,)
        The state's phase (the furthest sheep is beyond f_N).
    stopped : ndarray of bool, shape (n_samples,)
        The expert would stand still here (its stop rule), though its direction is recorded.
    round : ndarray of int, shape (n_samples,)
        0 for states the expert visited itself, r for states of DAgger round r.
    encoding : str
        Name of the encoding of :attr:`observations` (:data:`dogsim.encodings.ENCODINGS`).
    """

    observations: Observations
    actions: Actions
    episode: IntArray
    step: IntArray
    seed: IntArray
    n_sheep: IntArray
    collecting: BoolArray
    stopped: BoolArray
    round: IntArray
    encoding: str

    def __post_init__(self) -> None:
        observations = np.asarray(self.observations, dtype=float)
        if observations.ndim != 2:
            raise ValueError(
                f"observations must have shape (n_samples, n_features), got {observations.shape}"
            )
        n = observations.shape[0]
        object.__setattr__(self, "observations", observations)
        for name, dtype in (
            ("actions", np.intp),
            ("episode", np.intp),
            ("step", np.intp),
            ("seed", np.int64),
            ("n_sheep", np.intp),
            ("collecting", bool),
            ("stopped", bool),
            ("round", np.intp),
        ):
            value = np.asarray(getattr(self, name))
            if value.shape != (n,):
                raise ValueError(f"{name} must have shape ({n},) like the observations, got {value.shape}")
            object.__setattr__(self, name, value.astype(dtype, copy=False))
        if n and (self.actions.min() < 0 or self.actions.max() > 7):
            raise ValueError("actions must be integers in 0..7")
        get_encoding(self.encoding)

    def __len__(self) -> int:
        return int(self.actions.shape[0])

    def __repr__(self) -> str:
        return (
            f"Demonstrations({len(self)} samples, {self.n_episodes} episodes, "
            f"encoding={self.encoding!r}, n_sheep={sorted(set(self.n_sheep.tolist()))})"
        )

    @property
    def n_features(self) -> int:
        return int(self.observations.shape[1])

    @property
    def groups(self) -> IntArray:
        """One integer per distinct (seed, n_sheep, episode), shape (n_samples,) (for group splits)."""
        keys = np.stack([self.seed, self.n_sheep.astype(np.int64), self.episode.astype(np.int64)], axis=1)
        return np.unique(keys, axis=0, return_inverse=True)[1].reshape(-1).astype(np.intp)

    @property
    def n_episodes(self) -> int:
        """Number of distinct episodes."""
        return int(self.groups.max()) + 1 if len(self) else 0

    def select(self, rows: IntArray | BoolArray) -> Demonstrations:
        """The samples at ``rows`` (an index array or a boolean mask of length n_samples)."""
        rows = np.asarray(rows)
        if rows.dtype == bool and rows.shape != (len(self),):
            raise ValueError(f"a boolean mask must have shape ({len(self)},), got {rows.shape}")
        return Demonstrations(
            self.observations[rows],
            self.actions[rows],
            self.episode[rows],
            self.step[rows],
            self.seed[rows],
            self.n_sheep[rows],
            self.collecting[rows],
            self.stopped[rows],
            self.round[rows],
            self.encoding,
        )

    def first_episodes(self, n_episodes: int) -> Demonstrations:
        """The samples of the first ``n_episodes`` distinct episodes (in the order of :attr:`groups`)."""
        n_episodes = positive_int(n_episodes, "n_episodes")
        if n_episodes > self.n_episodes:
            raise ValueError(f"n_episodes must be at most {self.n_episodes}, got {n_episodes}")
        return self.select(self.groups < n_episodes)

    @classmethod
    def concatenate(cls, parts: Sequence[Demonstrations]) -> Demonstrations:
        """All samples of ``parts`` (one encoding), in order."""
        parts = list(parts)
        if not parts:
            raise ValueError("parts must hold at least one Demonstrations")
        encodings = {p.encoding for p in parts}
        if len(encodings) != 1:
            raise ValueError(f"parts must share one encoding, got {sorted(encodings)}")
        widths = {p.n_features for p in parts}
        if len(widths) != 1:
            raise ValueError(f"parts must have the same number of features, got {sorted(widths)}")
        return cls(
            *(
                np.concatenate([getattr(p, name) for p in parts])
                for name in (
                    "observations", "actions", "episode", "step", "seed", "n_sheep", "collecting",
                    "stopped", "round",
                )
            ),
            encoding=parts[0].encoding,
        )

    def __add__(self, other: Demonstrations) -> Demonstrations:
        if not isinstance(other, Demonstrations):
            return NotImplemented
        return Demonstrations.concatenate([self, other])

    def summary(self) -> dict[str, Any]:
        """Counts, JSON-ready: samples, episodes, action frequencies, phase and stop fractions."""
        n = len(self)
        return {
            "n_samples": n,
            "n_episodes": self.n_episodes,
            "encoding": self.encoding,
            "n_sheep": sorted(set(self.n_sheep.tolist())),
            "action_counts": np.bincount(self.actions, minlength=8).tolist(),
            "collecting_fraction": float(self.collecting.mean()) if n else math.nan,
            "stopped_fraction": float(self.stopped.mean()) if n else math.nan,
        }


class SnappedExpert:
    """An expert that moves as the learner can: its direction snapped to one of the eight actions.

    Every step the dog moves ``dog_speed`` along :data:`dogsim.env.ACTION_VECTORS` ``[a]`` with
    ``a = snap_to_action(expert.command(state).direction)``, exactly as a
    :class:`~dogsim.env.HerdingEnv` action moves it: never standing still, never a shorter or an
    in-between step. So the demonstrated (state, action) pairs are pairs of what was done, and the
    states are the ones a dog restricted to the environment's actions reaches.

    Parameters
    ----------
    expert : controller, optional
        Default :class:`~dogsim.shepherd.HeuristicDog`.
    """

    def __init__(self, expert: Any = None) -> None:
        self.expert = HeuristicDog() if expert is None else as_controller(expert)

    def __repr__(self) -> str:
        return f"SnappedExpert({self.expert!r})"

    def command(self, state: HerdingState) -> DogCommand:
        """The expert's direction snapped, at the dog's speed, for every episode of ``state``."""
        own = self.expert.command(state)
        actions = snap_to_action(own.direction)
        return DogCommand(state.config.action_displacements[actions], ACTION_VECTORS[actions], own.collecting, own.target)


class _Remembered:
    """A controller that computes its command once per state object.

    Within one step of :func:`dogsim.runner.run` the expert is asked three times about the same
    state (to drive, to label, and whether its stop rule holds); the runner makes a new state
    object every step, and this one is held, so its identity cannot be reused while remembered.
    """

    def __init__(self, controller: Any) -> None:
        self.controller = controller
        self._state: HerdingState | None = None
        self._command: DogCommand | None = None

    def __repr__(self) -> str:
        return repr(self.controller)

    def command(self, state: HerdingState) -> DogCommand:
        if state is not self._state or self._command is None:
            self._command = self.controller.command(state)
            self._state = state
        return self._command


class _Mixture:
    """Per episode and step, the expert's move with probability ``beta``, else the learner's."""

    def __init__(self, learner: Any, expert: Any, beta: float, rng: np.random.Generator) -> None:
        self.learner, self.expert, self.beta, self.rng = learner, expert, beta, rng

    def command(self, state: HerdingState) -> DogCommand:
        mine = self.learner.command(state)
        theirs = self.expert.command(state)
        use = self.rng.random(state.n_episodes) < self.beta
        return DogCommand(
            np.where(use[:, None], theirs.displacement, mine.displacement),
            np.where(use[:, None], theirs.direction, mine.direction),
        )


def label_states(
    driver: Any,
    n_sheep: int,
    n_episodes: int = 125,
    seed: int = 0,
    *,
    encoding: str | Encoding = "thesis",
    episodes: Sequence[int] | None = None,
    expert: Any = None,
    beta: float = 0.0,
    stopped: str = "keep",
    config: HerdingConfig | None = None,
    max_steps: int | None = None,
    round: int = 0,
) -> tuple[Demonstrations, RunResult]:
    """Run episodes under ``driver`` and label every state it visits with the expert's action.

    Parameters
    ----------
    driver : controller or observation policy
        The dog that moves (see :mod:`dogsim.runner`); the expert itself for demonstrations.
    n_sheep : int
    n_episodes : int, default 125
        Episodes 0..n_episodes-1 of ``seed`` (ignored when ``episodes`` is given).
    seed : int, default 0
    encoding : str or Encoding, default "thesis"
        How each state is recorded (:data:`dogsim.encodings.ENCODINGS`).
    episodes : sequence of int, optional
        These episode indices instead.
    expert : controller, optional
        The labeller; default :class:`~dogsim.shepherd.HeuristicDog`.
    beta : float in [0, 1], default 0
        Probability, per episode and step, that the expert moves the dog instead of ``driver``
        (DAgger's mixing; the random choices come from a generator seeded by (seed, round)). It
        moves as :class:`SnappedExpert`, in the learner's action space.
    stopped : {"keep", "skip"}, default "keep"
        Keep or leave out the states in which the expert stands still.
    config : HerdingConfig, optional
    max_steps : int, optional
        Replaces ``config.max_steps`` (default the configuration's).
    round : int, default 0
        Stored in :attr:`Demonstrations.round`.

    Returns
    -------
    demonstrations : Demonstrations
    result : RunResult
        The run itself (success and steps of the driver's episodes).
    """
    encoder = get_encoding(encoding)
    stopped = one_of(STOPPED_CHOICES)(stopped, "stopped")
    n_sheep = positive_int(n_sheep, "n_sheep")
    seed = non_negative_int(seed, "seed")
    round = non_negative_int(round, "round")
    probability(beta, "beta")
    expert = HeuristicDog() if expert is None else as_controller(expert)
    if not isinstance(expert, _Remembered):
        expert = _Remembered(expert)
    driver = as_controller(driver)
    if float(beta) > 0.0 and driver is not expert:
        rng = np.random.default_rng(np.random.SeedSequence([seed, round, 0x6D6978]))
        driver = _Mixture(driver, SnappedExpert(expert), float(beta), rng)
    labeller = expert

    def stands_still(state: HerdingState) -> BoolArray:
        command = expert.command(state)
        moving = np.einsum("bk,bk->b", command.displacement, command.displacement) > 0.0
        has_direction = np.einsum("bk,bk->b", command.direction, command.direction) > 0.0
        return has_direction & ~moving

    config = HerdingConfig() if config is None else config
    if max_steps is not None:
        config = config.replace(max_steps=positive_int(max_steps, "max_steps"))
    result = run(
        driver,
        n_sheep,
        n_episodes,
        seed,
        episodes=episodes,
        config=config,
        labeller=labeller,
        observers={"observations": encoder.function, "stopped": stands_still},
    )
    labelled = result.labelled
    assert labelled is not None
    n = len(labelled)
    demonstrations = Demonstrations(
        observations=labelled.observations["observations"].reshape(n, -1),
        actions=labelled.label,
        episode=labelled.episode,
        step=labelled.step,
        seed=np.full(n, seed),
        n_sheep=np.full(n, n_sheep),
        collecting=labelled.collecting,
        stopped=labelled.observations["stopped"].reshape(n).astype(bool),
        round=np.full(n, round),
        encoding=encoder.name,
    )
    if stopped == "skip":
        demonstrations = demonstrations.select(~demonstrations.stopped)
    return demonstrations, result


def collect_demonstrations(
    n_sheep: int = 25,
    n_episodes: int = 125,
    seed: int = 0,
    *,
    encoding: str | Encoding = "thesis",
    episodes: Sequence[int] | None = None,
    stopped: str = "keep",
    expert: Any = None,
    discrete: bool = True,
    config: HerdingConfig | None = None,
    max_steps: int | None = None,
) -> Demonstrations:
    """Demonstrations of the expert: it drives, and every state it acts in is a sample.

    Parameters
    ----------
    n_sheep : int, default 25
    n_episodes : int, default 125
        Episodes 0..n_episodes-1 of ``seed`` (ignored when ``episodes`` is given).
    seed : int, default 0
        Root seed (use another one for evaluation: the episodes of a seed are the same for every
        dog).
    encoding : {"thesis", "relative"} or Encoding, default "thesis"
    episodes : sequence of int, optional
    stopped : {"keep", "skip"}, default "keep"
        Keep (labelled with the expert's desired direction) or leave out the states where the
        expert stands still (see the module docstring).
    expert : controller, optional
        Default :class:`~dogsim.shepherd.HeuristicDog`.
    discrete : bool, default True
        The expert demonstrates in the learner's action space (:class:`SnappedExpert`: its
        direction snapped to the eight actions, at the dog's speed, never standing still), as a
        dog in :class:`~dogsim.env.HerdingEnv` would. False: it moves its own continuous way
        (stop rule and all) and only the labels are snapped (see the module docstring for why
        that trains a far worse clone).
    config : HerdingConfig, optional
    max_steps : int, optional
        Each demonstration runs until the flock reaches the goal or this many steps (default
        the configuration's ``max_steps``, 500 for the chapter 2 task).

    Returns
    -------
    Demonstrations
        One sample per state the expert acted in (``sum(steps)`` samples with ``"keep"``).

    Examples
    --------
    >>> demos = collect_demonstrations(n_sheep=10, n_episodes=2, seed=0, max_steps=50)
    >>> demos.observations.shape, demos.actions.shape
    ((100, 10), (100,))
    """
    if not isinstance(discrete, bool | np.bool_):
        raise ValueError(f"discrete must be True or False, got {discrete!r}")
    expert = _Remembered(HeuristicDog() if expert is None else as_controller(expert))
    demonstrations, _ = label_states(
        SnappedExpert(expert) if discrete else expert,
        n_sheep,
        n_episodes,
        seed,
        encoding=encoding,
        episodes=episodes,
        expert=expert,
        stopped=stopped,
        config=config,
        max_steps=max_steps,
    )
    return demonstrations


__all__ = ["STOPPED_CHOICES", "Demonstrations", "SnappedExpert", "collect_demonstrations", "label_states"]
