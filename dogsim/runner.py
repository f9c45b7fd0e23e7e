"""Run many herding episodes at once under a dog controller or an observation policy.

Two kinds of dog plug in:

**Controllers** see the full batched state and move the dog freely. A controller is any object
with a method ``command(state) -> DogCommand`` (:class:`dogsim.shepherd.DogCommand`), where
``state`` is a :class:`dogsim.env.HerdingState` of the running episodes (all sheep, the dog, the
goal, the configuration) and the command holds the displacements, shape (n_running, 2), and the
controller's continuous desired directions. :class:`dogsim.shepherd.HeuristicDog` is one. A
controller may also return a bare (n_running, 2) array of displacements.

**Observation policies** choose one of the eight actions from observations, like the gymnasium
env's agent: an object with ``act(observations) -> actions`` or a plain callable
``policy(observations) -> actions``, mapping an array of shape (n_running, n_features) to
integers in 0..7 (:data:`dogsim.env.ACTION_VECTORS`). By default the observations are the
thesis's ten values (:func:`dogsim.env.observe`). A policy that wants another encoding of the
state defines ``observe(state) -> ndarray of shape (n_running, n_features)``; the adapter
(:class:`PolicyController`) calls it instead. Every step makes one call for all running
episodes together.

:func:`run` steps the episodes to the end (success, failure or ``max_steps``), one controller
call per decision (every step, or every ``config.action_repeat`` steps), and optionally records the trajectories (:class:`Recording`) and, for DAgger, the states
visited labelled by another controller (``labeller=``, :class:`LabelledStates`): the learner
drives, the heuristic says what it would have done.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from dogsim._typing import (
    Actions,
    BoolArray,
    EpisodeVectors,
    FlockArray,
    IntArray,
    Observations,
)
from dogsim.env import (
    ACTION_VECTORS,
    HerdingConfig,
    HerdingSimulation,
    HerdingState,
    observe,
    snap_to_action,
)
from dogsim.fused import heuristic_applies, run_heuristic
from dogsim.shepherd import ClusterDog, CooperativeDogs, DogCommand, HeuristicDog
from forcefit.neighbours import unit_vectors
from forcefit.validation import non_negative_int, positive_int


@runtime_checkable
class Controller(Protocol):
    """A dog that sees the full batched state: ``command(state) -> DogCommand``."""

    def command(self, state: HerdingState) -> DogCommand: ...


#: an observation policy: observations (n_episodes, n_features) -> actions (n_episodes,) in 0..7
ObservationPolicy = Callable[[Observations], Actions]


class PolicyController:
    """An observation policy used as a controller: observe, act, move the dog ``dog_speed``.

    Parameters
    ----------
    policy : object
        Has ``act(observations)``, or is callable on observations; returns actions in 0..7. If
        it has ``observe(state)``, that makes its observations, else :func:`dogsim.env.observe`.
    """

    def __init__(self, policy: Any) -> None:
        if hasattr(policy, "act") and callable(policy.act):
            self._act = policy.act
        elif callable(policy):
            self._act = policy
        else:
            raise TypeError(
                f"a policy must have act(observations) or be callable, got {type(policy).__name__}"
            )
        hook = getattr(policy, "observe", None)
        self._observe: Callable[[HerdingState], Observations] = hook if callable(hook) else observe
        self.policy = policy

    def __repr__(self) -> str:
        return f"PolicyController({self.policy!r})"

    def observe(self, state: HerdingState) -> Observations:
        """The policy's observations of ``state``."""
        return np.asarray(self._observe(state), dtype=float)

    def act(self, state: HerdingState) -> Actions:
        """The policy's actions for every episode of ``state``, checked, shape (n_episodes,)."""
        actions = np.asarray(self._act(self.observe(state)))
        n = state.n_episodes
        if actions.shape != (n,):
            raise ValueError(f"the policy must return {n} actions, shape ({n},), got shape {actions.shape}")
        if not np.issubdtype(actions.dtype, np.integer):
            if np.issubdtype(actions.dtype, np.floating) and np.all(actions == np.round(actions)):
                actions = actions.astype(np.intp)
            else:
                raise ValueError(f"the policy must return integer actions in 0..7, got dtype {actions.dtype}")
        if actions.size and (actions.min() < 0 or actions.max() > 7):
            bad = actions[(actions < 0) | (actions > 7)][0]
            raise ValueError(f"the policy must return actions in 0..7, got {bad}")
        return actions.astype(np.intp, copy=False)

    def command(self, state: HerdingState) -> DogCommand:
        actions = self.act(state)
        return DogCommand(state.config.action_displacements[actions], ACTION_VECTORS[actions])


#: controllers by name: what :func:`as_controller` (and so :func:`run`) makes of a name.
#: ``"naive"`` is the heuristic run by every dog on its own (the same controller as
#: ``"heuristic"``, named for several dogs); ``"cooperative"`` is :class:`CooperativeDogs`,
#: ``"clusters"`` the single dog of large flocks, :class:`ClusterDog`.
POLICIES: dict[str, Callable[[], Any]] = {
    "heuristic": HeuristicDog,
    "naive": HeuristicDog,
    "cooperative": CooperativeDogs,
    "clusters": ClusterDog,
}


def as_controller(policy: Any) -> Controller:
    """A controller for ``policy``.

    Parameters
    ----------
    policy : controller, observation policy or str
        A controller (``command(state)``) is returned as it is; a name in :data:`POLICIES`
        (``"heuristic"``) makes that controller; an observation policy (``act(observations)``
        or a callable) is wrapped in :class:`PolicyController`. A saved policy (a ``.joblib``
        file) is read by :func:`dogsim.policies.load_policy` first, which checks what it holds.

    Returns
    -------
    Controller
    """
    if isinstance(policy, str | os.PathLike):
        text = os.fspath(policy)
        if text not in POLICIES:
            quoted = [repr(n) for n in POLICIES]
            names = quoted[0] if len(quoted) == 1 else ", ".join(quoted[:-1]) + " or " + quoted[-1]
            raise ValueError(
                f"unknown policy {text!r}: expected {names}, a controller or an observation policy "
                "(read a saved policy with dogsim.policies.load_policy)"
            )
        policy = POLICIES[text]()
    command = getattr(policy, "command", None)
    if callable(command):
        return policy
    return PolicyController(policy)


@dataclass
class Recording:
    """Trajectories of a batch of episodes, one entry per state from t = 0 to the last step.

    A finished episode's entries stay frozen after its last step (``steps[e]``).

    Attributes
    ----------
    sheep : ndarray of shape (n_steps + 1, n_episodes, n_sheep, 2)
    dog : ndarray of shape (n_steps + 1, n_episodes, 2)
        The first dog (the only one with one dog).
    centre : ndarray of shape (n_steps + 1, n_episodes, 2)
        The flock's centre of mass.
    collecting : ndarray of bool, shape (n_steps + 1, n_episodes)
        The phase of each state: True while the furthest sheep is beyond f_N (the heuristic
        collects), False when it drives.
    steps : ndarray of int, shape (n_episodes,)
        Steps each episode took.
    config : HerdingConfig or None
        The task that was run (:func:`run` sets it).
    """

    sheep: np.ndarray
    dog: np.ndarray
    centre: np.ndarray
    collecting: np.ndarray
    steps: IntArray
    config: HerdingConfig | None = None
    dogs: np.ndarray | None = None
    """Every dog, shape (n_steps + 1, n_episodes, n_dogs, 2) (:func:`run` sets it)."""


@dataclass
class LabelledStates:
    """States visited by the running episodes, with a labeller's choice at each.

    Attributes
    ----------
    episode : ndarray of int, shape (n_samples,)
        Episode index (in the seed's family, :attr:`HerdingState.episode_ids`).
    step : ndarray of int, shape (n_samples,)
        Time of the state (0 = start).
    label : ndarray of int, shape (n_samples,)
        The labeller's direction snapped to the nearest action (:func:`dogsim.env.snap_to_action`).
    direction : ndarray of shape (n_samples, 2)
        The labeller's continuous desired direction (zero when it has none).
    collecting : ndarray of bool, shape (n_samples,)
        The state's phase.
    observations : dict of str to ndarray of shape (n_samples, n_features)
        The encodings of each state, one entry per observer.
    """

    episode: IntArray
    step: IntArray
    label: Actions
    direction: EpisodeVectors
    collecting: BoolArray
    observations: dict[str, np.ndarray] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.episode.shape[0])


@dataclass
class RunResult:
    """Outcome of :func:`run`.

    Attributes
    ----------
    success : ndarray of bool, shape (n_episodes,)
    steps : ndarray of int, shape (n_episodes,)
        Steps to success, or ``max_steps`` for a failed episode.
    episode_ids : ndarray of int, shape (n_episodes,)
    final_state : HerdingState
    n_sheep, seed : int
    config : HerdingConfig
    seconds : float
        Wall-clock time of the run.
    recording : Recording or None
    labelled : LabelledStates or None
    """

    success: BoolArray
    steps: IntArray
    episode_ids: IntArray
    final_state: HerdingState
    n_sheep: int
    seed: int
    config: HerdingConfig
    seconds: float
    recording: Recording | None = None
    labelled: LabelledStates | None = None


def _as_command(output: Any, n: int, n_dogs: int = 1) -> DogCommand:
    if not isinstance(output, DogCommand):
        displacement = np.asarray(output, dtype=float)
        output = DogCommand(displacement, unit_vectors(displacement))
    shape = np.shape(output.displacement)
    if not (shape == (n, n_dogs, 2) or (n_dogs == 1 and shape == (n, 2))):
        expected = f"({n}, 2)" if n_dogs == 1 else f"({n}, {n_dogs}, 2)"
        raise ValueError(f"the controller must return displacements of shape {expected}, got {shape}")
    return output


def run(
    policy: Any,
    n_sheep: int,
    n_episodes: int = 125,
    seed: int = 0,
    *,
    episodes: Sequence[int] | None = None,
    config: HerdingConfig | None = None,
    max_steps: int | None = None,
    record: bool = False,
    labeller: Any = None,
    observers: Mapping[str, Callable[[HerdingState], np.ndarray]] | None = None,
    progress: Callable[[int, int], None] | None = None,
    engine: str = "auto",
) -> RunResult:
    """Run a batch of episodes to the end under one dog.

    Parameters
    ----------
    policy : controller, observation policy, or str
        See the module docstring; a name (``"heuristic"``) is made by :func:`as_controller`.
    n_sheep : int
    n_episodes : int, default 125
        Episodes 0..n_episodes-1 of ``seed`` (ignored when ``episodes`` is given).
    seed : int, default 0
        Root seed; episode i's stream depends only on (seed, i).
    episodes : sequence of int, optional
        Run these episode indices instead (e.g. one episode of a larger batch, alone).
    config : HerdingConfig, optional
    max_steps : int, optional
        Overrides ``config.max_steps``.
    record : bool, default False
        Keep the trajectories (:attr:`RunResult.recording`).
    labeller : controller or str, optional
        At every step, also ask this controller what it would do in the states visited, and
        keep the (state encodings, label) pairs (:attr:`RunResult.labelled`). Pass the
        controller itself to record demonstrations of the dog that drives.
    observers : mapping of str to callable, optional
        Encodings of the labelled states, ``name -> f(state) -> (n_running, n_features)``;
        default ``{"observation": dogsim.env.observe}``.
    progress : callable, optional
        Called after every step as ``progress(steps_done, n_running)``.
    engine : {"auto", "fused", "reference"}, default "auto"
        The sheep's step (:class:`dogsim.env.HerdingSimulation`): the compiled kernel of
        :mod:`dogsim.fused` or the forcefit terms, the same numbers. With the fused engine a
        :class:`~dogsim.shepherd.HeuristicDog` whose run is not recorded or labelled runs
        inside the kernel too, whole blocks of steps at a time (:func:`dogsim.fused.run_heuristic`).

    Returns
    -------
    RunResult
    """
    started = time.perf_counter()
    controller = as_controller(policy)
    config = HerdingConfig() if config is None else config
    if max_steps is not None:
        config = config.replace(max_steps=max_steps)
    n_sheep = positive_int(n_sheep, "n_sheep")
    seed = non_negative_int(seed, "seed")
    ids: int | Sequence[int] = positive_int(n_episodes, "n_episodes") if episodes is None else episodes
    simulation = HerdingSimulation(n_sheep, ids, seed, config, engine=engine)
    label_with = None if labeller is None else as_controller(labeller)
    encoders = dict(observers) if observers is not None else {"observation": observe}
    if (
        simulation.engine == "fused" and type(controller) is HeuristicDog and not record and label_with is None
        and heuristic_applies(config) is None
    ):  # the whole run compiled (dogsim.fused), the same trajectories
        state, recording, labelled = run_heuristic(simulation, controller, progress), None, None
    else:
        state, recording, labelled = _step_through(
            simulation, controller, config, record, label_with, encoders, progress
        )
    return RunResult(
        success=state.success.copy(),
        steps=state.steps.copy(),
        episode_ids=state.episode_ids.copy(),
        final_state=state,
        n_sheep=n_sheep,
        seed=seed,
        config=config,
        seconds=time.perf_counter() - started,
        recording=recording,
        labelled=labelled,
    )


def _step_through(
    simulation: HerdingSimulation,
    controller: Any,
    config: HerdingConfig,
    record: bool,
    label_with: Any,
    encoders: Mapping[str, Callable[[HerdingState], np.ndarray]],
    progress: Callable[[int, int], None] | None,
) -> tuple[HerdingState, Recording | None, LabelledStates | None]:
    """Step ``simulation`` to the end under ``controller`` from Python: the final state, the
    recording (when ``record``) and the labelled samples (when ``label_with``), as :func:`run`."""
    frames: list[tuple[FlockArray, EpisodeVectors, EpisodeVectors, BoolArray]] = []
    samples: list[tuple[IntArray, IntArray, EpisodeVectors, BoolArray, dict[str, np.ndarray]]] = []

    def keep(state: HerdingState) -> None:
        frames.append((state.sheep, state.dogs, state.centre, state.collecting))

    state = simulation.state
    n = state.n_episodes
    n_dogs = state.n_dogs
    if record:
        keep(state)
    t = 0
    repeat = config.action_repeat
    displacement = None
    while not state.done.all():
        if repeat > 1 and t % repeat:
            # between decisions (config.action_repeat): the last decision's move again
            state = simulation.step(displacement)
            t += 1
            if record:
                keep(state)
            if progress is not None:
                progress(t, int((~state.done).sum()))
            continue
        running = ~state.done
        everyone = bool(running.all())
        rows = np.arange(n) if everyone else np.flatnonzero(running)
        view = state if everyone else state.select(rows)
        command = _as_command(controller.command(view), rows.size, n_dogs)
        if label_with is not None:
            label = command if label_with is controller else _as_command(label_with.command(view), rows.size, n_dogs)
            samples.append(
                (
                    view.episode_ids,
                    view.steps.copy(),
                    np.asarray(label.direction, dtype=float),
                    view.collecting,
                    {name: np.asarray(f(view)) for name, f in encoders.items()},
                )
            )
        if everyone:
            displacement = np.asarray(command.displacement, dtype=float)
        else:
            moves = np.asarray(command.displacement, dtype=float)
            displacement = np.zeros((n, *moves.shape[1:]))
            displacement[rows] = moves
        state = simulation.step(displacement)
        t += 1
        if record:
            keep(state)
        if progress is not None:
            progress(t, int((~state.done).sum()))

    recording = None
    if record:
        dogs = np.stack([f[1] for f in frames])
        recording = Recording(
            sheep=np.stack([f[0] for f in frames]),
            dog=dogs[:, :, 0],
            centre=np.stack([f[2] for f in frames]),
            collecting=np.stack([f[3] for f in frames]),
            steps=state.steps.copy(),
            config=config,
            dogs=dogs,
        )
    labelled = None if label_with is None else _collect_samples(samples, encoders)
    return state, recording, labelled


def _collect_samples(
    samples: list[tuple[IntArray, IntArray, EpisodeVectors, BoolArray, dict[str, np.ndarray]]],
    encoders: Mapping[str, Any],
) -> LabelledStates:
    if not samples:
        return LabelledStates(
            np.zeros(0, np.intp), np.zeros(0, np.intp), np.zeros(0, np.intp), np.zeros((0, 2)), np.zeros(0, bool),
            {name: np.zeros((0, 0)) for name in encoders},
        )
    direction = np.concatenate([s[2] for s in samples])
    return LabelledStates(
        episode=np.concatenate([s[0] for s in samples]),
        step=np.concatenate([s[1] for s in samples]),
        label=snap_to_action(direction),
        direction=direction,
        collecting=np.concatenate([s[3] for s in samples]),
        observations={name: np.concatenate([s[4][name] for s in samples]) for name in encoders},
    )


__all__ = [
    "POLICIES",
    "Controller",
    "LabelledStates",
    "ObservationPolicy",
    "PolicyController",
    "Recording",
    "RunResult",
    "as_controller",
    "run",
]
