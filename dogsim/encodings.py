"""Observation encodings for learned dogs: what a policy sees of a :class:`~dogsim.env.HerdingState`.

An encoding maps the batched state to an array of shape (n_episodes, n_features), one row per
episode. Two are registered in :data:`ENCODINGS`:

``"thesis"``
    The thesis's ten values (section 3.2.1, :func:`dogsim.env.observe`): the centre of mass, the
    furthest sheep, the goal and the dog as absolute field coordinates, and the centre-to-furthest
    and centre-to-goal distances.

``"relative"`` (beyond the thesis)
    The scene seen from the dog, in a form that does not depend on where in the field the flock,
    the dog and the goal are, and, to first order, not on the flock size either. Lengths are in
    units of ``L = f_N = r_a N^(2/3)`` (the heuristic's collecting threshold); a vector ``v`` from
    the dog is given as ``v / (L + |v|)``, i.e. its direction ``u(v)`` times its *proximity*
    ``q = r / (1 + r)`` with ``r = |v| / L``, and ``q`` itself:

    ==============================================  ============================================
    ``centre_x, centre_y, centre_q``                the flock's centre, from the dog
    ``furthest_x, furthest_y, furthest_q``          the furthest sheep, from the dog
    ``goal_x, goal_y, goal_q``                      the goal, from the dog
    ``drive_ux, drive_uy``                          u(centre - goal): where the flock must go
    ``spread_ux, spread_uy``                        u(furthest - centre): where the straggler is
    ``spread``                                      |furthest - centre| / L (collect when > 1)
    ==============================================  ============================================

    Every feature is a function of the thesis's ten values and N (no other sheep, no
    velocities); translating the whole scene leaves them unchanged. Under limited vision
    (:attr:`dogsim.env.HerdingConfig.vision_radius`) both encodings are computed from what the
    dog sees, as the heuristic perceives it (:func:`dogsim.shepherd.perceive`): the centre and
    furthest sheep of the sheep in sight, N their count (the dog's own position where it sees
    none). Why this form:

    * dividing by ``f_N`` makes the collect/drive switch one threshold (``spread > 1``) for
      every flock size, and the heuristic's target points, ``N^(-2/3)`` beyond the straggler and
      ``N^(-1/6)`` behind the centre in these units, change little with N; with the unit
      vectors a network can form the offsets to them linearly;
    * the proximity is linear near the dog (``q ~ r``) and saturates far away (``q -> 1``): what
      matters at a distance is the direction, and a far goal or a far flock looks the same for
      every N and every place. Scaled but unsaturated lengths go out of the training range at
      other flock sizes (the goal is ~3 times further in units of ``f_N`` with 5 sheep than with
      25), and with the goal fixed, an unsaturated ``goal - dog`` is the dog's absolute position
      in disguise, which lets the network memorise places.

    The alternatives tried while designing it, and how each herded, are in
    ``docs/studies/bc_generalisation.md``.

Any other encoding is a callable ``f(state) -> ndarray of shape (n_episodes, n_features)``; a
policy that defines ``observe(state)`` gets its own encoding from :func:`dogsim.runner.run`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from dogsim._typing import Observations
from dogsim.env import OBSERVATION_NAMES, HerdingState, observe
from dogsim.shepherd import collecting_threshold, perceive
from forcefit.neighbours import unit_vectors
from forcefit.validation import one_of


@dataclass(frozen=True)
class Encoding:
    """A named observation encoding.

    Attributes
    ----------
    name : str
    feature_names : tuple of str
        One name per column.
    function : callable
        ``function(state) -> ndarray of shape (n_episodes, n_features)``.
    description : str
    """

    name: str
    feature_names: tuple[str, ...]
    function: Callable[[HerdingState], Observations]
    description: str

    @property
    def n_features(self) -> int:
        return len(self.feature_names)

    def __call__(self, state: HerdingState) -> Observations:
        """The encoding of every episode of ``state``, shape (n_episodes, n_features)."""
        return self.function(state)


def thesis_encoding(state: HerdingState) -> Observations:
    """The thesis's ten values (:func:`dogsim.env.observe`), shape (n_episodes, 10)."""
    return observe(state)


RELATIVE_NAMES: tuple[str, ...] = (
    "centre_x",
    "centre_y",
    "centre_q",
    "furthest_x",
    "furthest_y",
    "furthest_q",
    "goal_x",
    "goal_y",
    "goal_q",
    "drive_ux",
    "drive_uy",
    "spread_ux",
    "spread_uy",
    "spread",
)


def _proximity(vectors: np.ndarray, scale: float | np.ndarray) -> np.ndarray:
    """``v / (L + |v|)`` and ``|v| / (L + |v|)`` side by side, shape (n_episodes, 3)."""
    length = np.sqrt(np.einsum("bk,bk->b", vectors, vectors))[:, None]
    return np.concatenate([vectors, length], axis=1) / (scale + length)


def relative_encoding(state: HerdingState) -> Observations:
    """The scene relative to the dog, lengths in units of ``f_N = r_a N^(2/3)``, far ones saturated.

    With limited vision, the first dog's view: the centre, furthest sheep and N of the sheep it
    sees (:func:`dogsim.shepherd.perceive`).

    Parameters
    ----------
    state : HerdingState

    Returns
    -------
    ndarray of shape (n_episodes, 14)
        The columns of :data:`RELATIVE_NAMES` (see the module docstring).
    """
    r_a = state.config.flock.r_a
    dog, goal = state.dog, state.goal
    if state.visible is None:
        scale: float | np.ndarray = collecting_threshold(state.n_sheep, r_a)
        centre, furthest, spread = state.centre, state.furthest, state.furthest_distance
    else:  # what the (first) dog sees, as the heuristic perceives it: N is the count it sees
        seen = perceive(state.sheep, dog, state.visible[:, 0])
        scale = (r_a * np.maximum(seen.count, 1) ** (2.0 / 3.0))[:, None]
        centre, furthest, spread = seen.centre, seen.furthest, seen.furthest_distance
    return np.concatenate(
        [
            _proximity(centre - dog, scale),
            _proximity(furthest - dog, scale),
            _proximity(goal - dog, scale),
            unit_vectors(centre - goal),
            unit_vectors(furthest - centre),
            spread[:, None] / scale,
        ],
        axis=1,
    )


#: the registered encodings by name
ENCODINGS: dict[str, Encoding] = {
    "thesis": Encoding(
        "thesis", OBSERVATION_NAMES, thesis_encoding, "the thesis's ten absolute values (section 3.2.1)"
    ),
    "relative": Encoding(
        "relative",
        RELATIVE_NAMES,
        relative_encoding,
        "from the dog, lengths in units of r_a N^(2/3), far ones saturated; drive and spread directions",
    ),
}


def get_encoding(encoding: str | Encoding) -> Encoding:
    """The :class:`Encoding` named ``encoding`` (an :class:`Encoding` is returned as it is)."""
    if isinstance(encoding, Encoding):
        return encoding
    return ENCODINGS[one_of(tuple(ENCODINGS))(encoding, "encoding")]


__all__ = [
    "ENCODINGS",
    "RELATIVE_NAMES",
    "Encoding",
    "get_encoding",
    "relative_encoding",
    "thesis_encoding",
]
