"""A dog driven by a fitted herder model: a force model of the herder's rows as a controller.

:func:`forcefit.nonlinear.fit_herder` fits a herder's rules (:mod:`forcefit.herding`: collect,
drive, chase, inertia, the centre, and the switch between them) to tracks. :class:`FittedDog`
puts such a model back into the simulator as the dog: at every step it builds the herder's
scene of every running episode (the dog the focal agent, the sheep its followers, the dog's own
previous step for inertia, the sheep's headings for the group's direction) and moves the dog by
the model's velocity, ``sum_k c_k F_k`` (one step per frame, as :mod:`dogsim.datasets` records
them). Its gates are the library's: give it hard ones (``width=0``) to predict, as
:attr:`forcefit.nonlinear.HerderFit.predictive_library` has them.

It is a controller like :class:`dogsim.shepherd.HeuristicDog` (``command(state) ->
DogCommand``), so :func:`dogsim.runner.run` and :func:`dogsim.evaluate.evaluate` take it. It
has no rule the model does not state: no stop near the sheep unless a term says so.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from dogsim.shepherd import DogCommand, HerdView
from forcefit.herding import herder_scene
from forcefit.library import ForceLibrary
from forcefit.neighbours import unit_vectors


class FittedDog:
    """A dog moved by a fitted herder model.

    Parameters
    ----------
    library : ForceLibrary
        Herder terms (``library.focal == "herder"``), at their fitted parameters.
    coefficients : mapping of str to float
        One coefficient per term of ``library`` (by name), in length per step.
    max_speed : float, optional
        Cap on the step length (none by default: the model's own speed).

    Examples
    --------
    A hand-made model: collect beyond the furthest sheep when the flock is spread, drive from
    behind towards the goal when it is not, 1.5 m per step.

    >>> from forcefit.library import herder
    >>> from dogsim.runner import run
    >>> library = herder(threshold=2 * 10 ** (2 / 3), collect_offset=2.0,
    ...                  drive_offset=2 * 10 ** 0.5, goal=(0.0, 0.0), width=0.0)
    >>> dog = FittedDog(library, {"inertia": 0.0, "collect": 1.5, "drive": 1.5,
    ...                           "centre_attraction": 0.0})
    >>> result = run(dog, n_sheep=10, n_episodes=2, seed=0, max_steps=50)
    >>> result.steps
    array([50, 50])
    """

    def __init__(
        self, library: ForceLibrary, coefficients: Mapping[str, float], max_speed: float | None = None
    ) -> None:
        if not isinstance(library, ForceLibrary):
            raise TypeError(f"library must be a forcefit ForceLibrary, got {type(library).__name__}")
        if library.focal != "herder":
            raise ValueError(
                f"library must steer the herder (forcefit.herding terms), got {list(library.names)}"
            )
        if not isinstance(coefficients, Mapping):
            raise TypeError(f"coefficients must be a mapping of term name to value, got {type(coefficients).__name__}")
        missing = [n for n in library.names if n not in coefficients]
        unknown = [n for n in coefficients if n not in library.names]
        if missing or unknown:
            raise ValueError(
                f"coefficients must give one value per term of the library {list(library.names)}; "
                f"missing {missing}, unknown {unknown}"
            )
        values = np.array([float(coefficients[n]) for n in library.names])
        if not np.isfinite(values).all():
            raise ValueError(f"coefficients must be finite, got {dict(coefficients)}")
        if max_speed is not None and not (float(max_speed) > 0):
            raise ValueError(f"max_speed must be a positive number or None, got {max_speed!r}")
        self.library = library
        self.coefficients = dict(coefficients)
        self.max_speed = max_speed
        self._values = values
        # the dog's last step in each episode (row = episode id), for the inertia term
        self._previous = np.zeros((0, 2))

    def __repr__(self) -> str:
        return f"FittedDog({self.library!r}, {self.coefficients!r})"

    def _episode_rows(self, state: HerdView, n: int) -> tuple[np.ndarray, np.ndarray]:
        ids = np.asarray(getattr(state, "episode_ids", np.arange(n)), dtype=np.intp)
        steps = np.asarray(getattr(state, "steps", np.zeros(n, dtype=int)))
        if ids.size and ids.max() >= self._previous.shape[0]:
            grown = np.zeros((int(ids.max()) + 1, 2))
            grown[: self._previous.shape[0]] = self._previous
            self._previous = grown
        return ids, steps

    def command(self, state: HerdView) -> DogCommand:
        """The model's step for every episode of ``state`` (a :class:`dogsim.env.HerdingState`)."""
        ids, steps = self._episode_rows(state, state.dog.shape[0])
        previous = np.where((steps > 0)[:, None], self._previous[ids], 0.0)
        headings = getattr(state, "headings", None)
        scene = herder_scene(
            state.dog, state.sheep, previous_velocity=previous, followers_previous_velocity=headings
        )
        features = self.library.compute(scene)[:, 0]  # (n_episodes, 2, n_terms)
        step = np.einsum("bak,k->ba", features, self._values)
        step = np.where(np.isfinite(step), step, 0.0)
        if self.max_speed is not None:
            length = np.linalg.norm(step, axis=1, keepdims=True)
            step = step * np.minimum(1.0, float(self.max_speed) / np.maximum(length, 1e-12))
        self._previous[ids] = step
        return DogCommand(step, unit_vectors(step))

    __call__ = command

    @classmethod
    def from_table(cls, library: ForceLibrary, table: Any, individual: str | None = None) -> FittedDog:
        """From a tidy coefficient table (columns term, value; one individual, or name it)."""
        rows = table[table["term"].isin(library.names)]
        if individual is not None:
            rows = rows[rows["individual"] == individual]
        if rows["term"].duplicated().any():
            raise ValueError(
                f"the table has several coefficients per term; name the individual (one of "
                f"{sorted(set(rows['individual']))})"
            )
        return cls(library, dict(zip(rows["term"], rows["value"].astype(float), strict=True)))


__all__ = ["FittedDog"]
