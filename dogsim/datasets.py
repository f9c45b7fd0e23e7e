"""Shepherding trajectories as forcefit data: sheep herded by the heuristic dog, known truth.

The simulator's sheep move by Strömbom's rules (:mod:`dogsim.flock`) with known weights
h : c : rho_a : rho_s, so its trajectories are test data for forcefit's sheep library
(:func:`forcefit.library.sheep`), fitted with the ``"heading"`` target: sheep move at a constant
step, only their direction carries information.

Which dog a sheep's step answers. The simulator's update order (:mod:`dogsim.env`): from the
state at time t,

1. the dog moves, from ``dog(t)`` to ``dog(t + 1)``;
2. the sheep respond to the dog's **new** position: ``sheep(t) -> sheep(t + 1)`` is the flock
   rule applied with ``dog(t + 1)``.

A recording holds the states, frame t = ``(dog(t), sheep(t))``, and forcefit fits a sheep's
step t -> t + 1 to the forces of frame t, the herder's position of frame t among them. So the
``pairing`` of :func:`recording_to_trajectories` and :func:`herding_trajectories`:

``"state"`` (default)
    Frame t is the state at time t, as recorded: the dog of frame t is one step behind the dog
    that the sheep's step from frame t responded to.
``"response"``
    The trajectories paired as the sheep responded to them: frame t holds the sheep of time t and
    the dog of time t + 1, so every sheep's step t -> t + 1 is the flock rule's answer to the dog
    of its own frame. The last frame keeps its own dog (it has no step to fit).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from dogsim.env import HerdingConfig
from dogsim.runner import Recording, run
from forcefit.data import Trajectories, TrajectorySet
from forcefit.validation import one_of

#: how the frames pair the sheep with the dog (see the module docstring)
PAIRINGS = ("state", "response")


def recording_to_trajectories(
    recording: Recording,
    episode_ids: np.ndarray | None = None,
    *,
    fps: float = 1.0,
    pairing: str = "state",
) -> TrajectorySet:
    """One forcefit instance per episode: the sheep as followers, the dog as herder ``"dog"``.

    Parameters
    ----------
    recording : Recording
        From :func:`dogsim.runner.run` with ``record=True``.
    episode_ids : ndarray of int, optional
        Labels of the episodes (default 0, 1, ...); instance labels are ``"episode<id>"``.
    fps : float, default 1.0
        One simulation step per frame; positions are in the simulator's length unit (``"m"``).
    pairing : {"state", "response"}, default "state"
        ``"state"``: frame t holds the dog and the sheep of time t, as recorded. ``"response"``:
        frame t holds the dog of time t + 1, the position the sheep's step t -> t + 1 responded
        to (the dog moves first; see the module docstring).

    Returns
    -------
    TrajectorySet
        Each instance ends at its episode's last step (success or time limit).

    Examples
    --------
    >>> from dogsim.runner import run
    >>> recording = run("heuristic", n_sheep=5, n_episodes=1, seed=0, max_steps=3, record=True).recording
    >>> state = recording_to_trajectories(recording)[0]
    >>> response = recording_to_trajectories(recording, pairing="response")[0]
    >>> bool((response.positions[:-1, 0] == state.positions[1:, 0]).all())  # the dog one frame on
    True
    """
    one_of(PAIRINGS)(pairing, "pairing")
    n_steps, n_episodes, n_sheep, _ = recording.sheep.shape
    ids = ("dog", *(f"sheep{k}" for k in range(n_sheep)))
    labels = np.arange(n_episodes) if episode_ids is None else np.asarray(episode_ids)
    instances = []
    for e in range(n_episodes):
        last = int(recording.steps[e]) + 1
        dog = recording.dog[:last, e]
        if pairing == "response":
            dog = np.concatenate([dog[1:], dog[-1:]])
        positions = np.concatenate([dog[:, None, :], recording.sheep[:last, e]], axis=1)
        instances.append(
            Trajectories(
                positions, fps=fps, ids=ids, herder="dog", instance=f"episode{int(labels[e])}", units="m"
            )
        )
    return TrajectorySet(instances)


def herding_trajectories(
    n_sheep: int = 25,
    n_episodes: int = 12,
    max_steps: int = 300,
    seed: int = 0,
    *,
    config: HerdingConfig | None = None,
    policy: Any = "heuristic",
    pairing: str = "state",
) -> TrajectorySet:
    """Run the heuristic dog (or ``policy``) and return the episodes as a TrajectorySet.

    Parameters
    ----------
    n_sheep, n_episodes, max_steps, seed : int
        As for :func:`dogsim.runner.run`; the time limit keeps instances short.
    config : HerdingConfig, optional
        The task (flock parameters, goal); the thesis's defaults when not given.
    policy : controller, policy or str
        The dog; the heuristic by default.
    pairing : {"state", "response"}, default "state"
        As for :func:`recording_to_trajectories`. The simulator moves the dog first, so a sheep's
        step from frame t answers the dog of frame t + 1: with ``"state"`` (frame t holds the dog
        and the sheep of time t, as recorded) the sheep answer the herder one frame *later*
        than their own frame, a reaction delay of -1 frame for the dog's terms
        (``DogRepulsion(delay=-1)``, :mod:`forcefit.terms`), and 0 for the sheep's terms among
        themselves; with ``"response"`` the dog of frame t is the dog of time t + 1 and every
        delay is 0. :func:`forcefit.delays.estimate_delays` finds that one-frame shift from the
        trajectories alone (``python -m studies.herder``, section "Reaction delays").
    """
    one_of(PAIRINGS)(pairing, "pairing")
    result = run(
        policy, n_sheep, n_episodes, seed, config=config, max_steps=max_steps, record=True
    )
    assert result.recording is not None
    return recording_to_trajectories(result.recording, result.episode_ids, pairing=pairing)


__all__ = ["PAIRINGS", "herding_trajectories", "recording_to_trajectories"]
