"""Strömbom sheep, batched over episodes (thesis section 2.1, eqs. 2.1-2.6; Strömbom et al. 2014).

The flock of every episode is advanced by one call: positions and headings are arrays of shape
(n_episodes, n_sheep, 2). The forces are not defined here: they are the typed features of
:mod:`forcefit.terms`, evaluated on one :class:`forcefit.terms.Scene` per step (episodes are the
scene's batch axis), so that the simulator and the force fits share a single definition of each
force and a single neighbour search (:mod:`forcefit.neighbours`).

* ``H_prev``, inertia: the heading of the sheep's last step (:class:`~forcefit.terms.Inertia`);
* ``C``, attraction: ``unit(COM - x_i)``, eq. 2.1 (:class:`~forcefit.terms.CentreAttraction`);
* ``R_a``, repulsion: the unit of the sum of ``unit(x_i - x_j)`` over the sheep j with
  ``|x_i - x_j| < r_a``, eq. 2.2 (:class:`~forcefit.terms.StrombomRepulsion`);
* ``R_s``, the dog: ``unit(x_i - dog)`` while ``|x_i - dog| < r_s``, else 0, eq. 2.3
  (:class:`~forcefit.terms.DogRepulsion`);
* ``eps``, noise: a uniformly random unit vector (drawn by the caller).

The step (eqs. 2.4-2.6, with the grazing rule of Strömbom et al. read as follows):

* a sheep with the dog within r_s (``|x_i - dog| < r_s``) moves ``delta`` along
  ``unit(h H_prev + c C + rho_a R_a + rho_s R_s + e eps)``;
* a sheep with the dog at r_s or beyond is undisturbed: it stands still, except that with
  probability ``p`` it takes a grazing step of ``delta`` along ``unit(h H_prev + rho_a R_a + e eps)``.
  A grazing sheep is not attracted to the centre (that attraction is the selfish-herd response to
  a threat) and feels no dog;
* the stored heading ``H_prev`` is the direction of the sheep's last step; it is unchanged while
  the sheep stands (and in the measure-zero case of a zero weighted sum, the sheep stands).

The centre of mass is the global one by default; ``FlockParams(n_neighbours=n)`` attracts each
sheep to the local centre of its n nearest neighbours instead (Strömbom's n).

A consequence of this reading worth knowing: only the sheep within r_s of the dog respond to
it, and the others stand, so a driven flock is pushed into its own undisturbed part and packs
far closer than r_a (``python -m studies.performance sim`` reports how many neighbours within
r_a a sheep has).
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from dogsim._typing import BoolArray, EpisodeVectors, FlockArray
from forcefit.neighbours import unit_vectors
from forcefit.terms import CentreAttraction, DogRepulsion, Inertia, Scene, StrombomRepulsion
from forcefit.validation import (
    non_negative_number,
    optional,
    positive_int,
    positive_number,
    probability,
)

#: a weighted sum no longer than this has no direction (the threshold of ``unit_vectors``)
_ZERO = 1e-12


@dataclass(frozen=True)
class FlockParams:
    """Parameters of the Strömbom sheep (thesis section 2.1, eqs. 2.1-2.6).

    The thesis states no values for the weights, the radii or the step ("heuristically chosen");
    the defaults are those of Strömbom et al. (2014), the model the thesis builds on.

    Lengths are in metres (the sheep's step ``delta`` is 1), times in steps.

    Parameters
    ----------
    field_size : float, default 300.0
        The field is the square [0, field_size]^2 (the dog starts uniformly in it; the sheep are
        free to leave it).
    start_low, start_high : float, default 75.0, 150.0
        The sheep start uniformly in the square [start_low, start_high]^2.
    r_a : float, default 2.0
        Interaction distance between sheep (repulsion zone of eq. 2.2).
    r_s : float, default 65.0
        Distance at which a sheep notices the dog.
    h, c, rho_a, rho_s, e : float, default 0.5, 1.05, 2.0, 1.0, 0.3
        Weights of inertia, attraction to the centre, repulsion from sheep, repulsion from the
        dog and noise (eq. 2.5).
    delta : float, default 1.0
        Length of a sheep's step.
    p : float, default 0.05
        Probability per step that an undisturbed sheep takes a grazing step.
    n_neighbours : int or None, default None
        None: attraction to the global centre of mass (the thesis). An integer n: attraction to
        the local centre of mass of the n nearest neighbours (Strömbom et al. 2014's option).

    Examples
    --------
    >>> from dogsim.flock import FlockParams
    >>> params = FlockParams(r_s=50.0, n_neighbours=10)
    >>> params.r_a, params.r_s, params.n_neighbours
    (2.0, 50.0, 10)
    >>> FlockParams(p=1.5)
    Traceback (most recent call last):
        ...
    ValueError: p must be a probability in [0, 1], got 1.5
    """

    field_size: float = 300.0
    start_low: float = 75.0
    start_high: float = 150.0
    r_a: float = 2.0
    r_s: float = 65.0
    h: float = 0.5
    c: float = 1.05
    rho_a: float = 2.0
    rho_s: float = 1.0
    e: float = 0.3
    delta: float = 1.0
    p: float = 0.05
    n_neighbours: int | None = None

    def __post_init__(self) -> None:
        for name in ("field_size", "r_a", "r_s", "delta"):
            object.__setattr__(self, name, positive_number(getattr(self, name), name))
        for name in ("start_low", "start_high", "h", "c", "rho_a", "rho_s", "e"):
            object.__setattr__(self, name, non_negative_number(getattr(self, name), name))
        object.__setattr__(self, "p", probability(self.p, "p"))
        if not self.start_low < self.start_high:
            raise ValueError(
                f"start_low must be below start_high, got start_low={self.start_low}, "
                f"start_high={self.start_high}"
            )
        if self.start_high > self.field_size:
            raise ValueError(
                f"the start square [start_low, start_high]^2 must lie in the field [0, "
                f"{self.field_size}]^2, got start_high={self.start_high}"
            )
        optional(positive_int)(self.n_neighbours, "n_neighbours")

    def to_dict(self) -> dict[str, float | int | None]:
        """The parameters by name (JSON-ready)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}


def check_flock_arrays(positions: FlockArray, headings: FlockArray, dog: EpisodeVectors) -> None:
    """Check the shapes and finiteness of a flock state; raise ``ValueError`` naming the array."""
    if positions.ndim != 3 or positions.shape[-1] != 2:
        raise ValueError(
            f"positions must have shape (n_episodes, n_sheep, 2), got {positions.shape}"
        )
    if headings.shape != positions.shape:
        raise ValueError(
            f"headings must have the shape of positions {positions.shape}, got {headings.shape}"
        )
    if dog.shape != (positions.shape[0], 2):
        raise ValueError(f"dog must have shape ({positions.shape[0]}, 2), got {dog.shape}")
    for name, array in (("positions", positions), ("headings", headings), ("dog", dog)):
        if not np.isfinite(array).all():
            bad = np.argwhere(~np.isfinite(array))[0]
            raise ValueError(
                f"{name} must be finite, got {array[tuple(bad)]} at index {tuple(int(b) for b in bad)}"
            )


class StrombomFlock:
    """The Strömbom sheep's update rule, evaluated for a batch of episodes at once.

    The forces are :mod:`forcefit.terms` features (see the module docstring for the rule and
    the grazing reading); this class weights them and moves the sheep. It holds no state and
    draws no random numbers: the caller passes each sheep's noise direction and grazing draw, so
    that every episode can have its own random stream (:class:`dogsim.env.HerdingSimulation`).

    Parameters
    ----------
    params : FlockParams, optional
        Strömbom et al.'s defaults (:class:`FlockParams`) when not given.

    Examples
    --------
    One episode, two sheep a metre apart heading east, the dog 10 m to their west; without
    noise both flee east by one step ``delta``:

    >>> import numpy as np
    >>> from dogsim.flock import StrombomFlock
    >>> flock = StrombomFlock()
    >>> positions = np.array([[[100.0, 100.0], [101.0, 100.0]]])
    >>> headings = np.array([[[1.0, 0.0], [1.0, 0.0]]])
    >>> dog = np.array([[90.0, 100.0]])
    >>> flock.disturbed(positions, dog)
    array([[ True,  True]])
    >>> new_positions, new_headings = flock.step(
    ...     positions, headings, dog, noise=np.zeros_like(positions), graze=np.zeros((1, 2), bool)
    ... )
    >>> new_positions[0]
    array([[101., 100.],
           [102., 100.]])

    With the dog out of sight (beyond ``r_s``) and no grazing draw the sheep stand:

    >>> far_dog = np.array([[0.0, 0.0]])
    >>> flock.step(positions, headings, far_dog, np.zeros_like(positions), np.zeros((1, 2), bool))[0][0]
    array([[100., 100.],
           [101., 100.]])
    """

    def __init__(self, params: FlockParams | None = None) -> None:
        self.params = FlockParams() if params is None else params
        if not isinstance(self.params, FlockParams):
            raise TypeError(f"params must be a FlockParams, got {type(self.params).__name__}")
        p = self.params
        self.inertia = Inertia()
        self.attraction = CentreAttraction(n_neighbours=p.n_neighbours)
        self.repulsion = StrombomRepulsion(radius=p.r_a)
        self.dog_repulsion = DogRepulsion(radius=p.r_s)

    def scene(self, positions: FlockArray, headings: FlockArray, dog: EpisodeVectors) -> Scene:
        """The :class:`~forcefit.terms.Scene` the forces see, with the r_a neighbours searched once."""
        scene = Scene(positions, previous_velocity=headings, herder=dog)
        if positions.shape[1] >= 2:
            scene.prepare_neighbours(self.params.r_a)
        return scene

    def forces(self, positions: FlockArray, headings: FlockArray, dog: EpisodeVectors) -> dict[str, FlockArray]:
        """The four deterministic forces on every sheep, each of shape (n_episodes, n_sheep, 2).

        Returns
        -------
        dict
            ``"inertia"`` (H_prev), ``"attraction"`` (C), ``"repulsion"`` (R_a) and
            ``"dog_repulsion"`` (R_s), as unit vectors or zeros.
        """
        positions, headings, dog = _as_arrays(positions, headings, dog)
        check_flock_arrays(positions, headings, dog)
        return self._forces(self.scene(positions, headings, dog))

    def _forces(self, scene: Scene) -> dict[str, FlockArray]:
        n_sheep = scene.shape[1]
        inertia = self.inertia(scene)
        attraction = self.attraction(scene)
        repulsion = self.repulsion(scene) if n_sheep >= 2 else np.zeros_like(inertia)
        dog_repulsion = self.dog_repulsion(scene)
        return {
            "inertia": inertia,
            "attraction": attraction,
            "repulsion": repulsion,
            "dog_repulsion": dog_repulsion,
        }

    def disturbed(self, positions: FlockArray, dog: EpisodeVectors) -> BoolArray:
        """Which sheep have the dog within r_s, shape (n_episodes, n_sheep).

        The same test as :class:`~forcefit.terms.DogRepulsion`: ``|x_i - dog| < r_s``.
        """
        offset = positions - dog[:, None, :]
        distance = np.sqrt(np.einsum("bnk,bnk->bn", offset, offset))
        return distance < self.params.r_s

    def step(
        self,
        positions: FlockArray,
        headings: FlockArray,
        dog: EpisodeVectors,
        noise: FlockArray,
        graze: BoolArray,
    ) -> tuple[FlockArray, FlockArray]:
        """Advance every sheep of every episode by one step.

        Parameters
        ----------
        positions : ndarray of shape (n_episodes, n_sheep, 2)
            Sheep positions.
        headings : ndarray of shape (n_episodes, n_sheep, 2)
            Heading of each sheep's last step (unit vectors).
        dog : ndarray of shape (n_episodes, 2)
            The dog's position that the sheep respond to.
        noise : ndarray of shape (n_episodes, n_sheep, 2)
            The noise direction eps of each sheep (uniformly random unit vectors in the
            simulator; any vectors, zero to switch noise off).
        graze : ndarray of bool, shape (n_episodes, n_sheep)
            True where an undisturbed sheep takes a grazing step this time (probability p in the
            simulator). Ignored for sheep with the dog within r_s.

        Returns
        -------
        positions, headings : ndarray of shape (n_episodes, n_sheep, 2)
            New arrays (the inputs are not modified).
        """
        positions, headings, dog = _as_arrays(positions, headings, dog)
        check_flock_arrays(positions, headings, dog)
        noise = np.asarray(noise, dtype=float)
        graze = np.asarray(graze)
        if noise.shape != positions.shape:
            raise ValueError(f"noise must have the shape of positions {positions.shape}, got {noise.shape}")
        if graze.shape != positions.shape[:2] or graze.dtype != bool:
            raise ValueError(
                f"graze must be a boolean array of shape {positions.shape[:2]}, "
                f"got {graze.dtype} array of shape {graze.shape}"
            )
        return self._step(positions, headings, dog, noise, graze)

    def _step(
        self,
        positions: FlockArray,
        headings: FlockArray,
        dog: EpisodeVectors,
        noise: FlockArray,
        graze: BoolArray,
    ) -> tuple[FlockArray, FlockArray]:
        p = self.params
        scene = self.scene(positions, headings, dog)
        f = self._forces(scene)
        near = self.disturbed(positions, dog)
        # every sheep: h H_prev + rho_a R_a + e eps (the grazing direction); the sheep with the
        # dog within r_s add the threat response c C + rho_s R_s
        total = np.multiply(f["inertia"], p.h)
        total += np.multiply(f["repulsion"], p.rho_a)
        total += np.multiply(noise, p.e)
        threat = np.multiply(f["attraction"], p.c)
        threat += np.multiply(f["dog_repulsion"], p.rho_s)
        total += np.where(near[..., None], threat, 0.0)
        norm = np.sqrt(np.einsum("bnk,bnk->bn", total, total))
        direction = unit_vectors(total, norm)
        # a sheep moves when threatened or grazing, unless its weighted sum vanished
        moves = (near | graze) & (norm > _ZERO)
        new_positions = positions + direction * (p.delta * moves)[..., None]
        new_headings = np.where(moves[..., None], direction, headings)
        return new_positions, new_headings


def _as_arrays(positions: object, headings: object, dog: object) -> tuple[FlockArray, FlockArray, EpisodeVectors]:
    return (
        np.asarray(positions, dtype=float),
        np.asarray(headings, dtype=float),
        np.asarray(dog, dtype=float),
    )


def centre_of_mass(positions: FlockArray) -> EpisodeVectors:
    """The flock's centre of mass in every episode.

    Parameters
    ----------
    positions : ndarray of shape (..., n_sheep, 2)
        E.g. (n_episodes, n_sheep, 2).

    Returns
    -------
    ndarray of shape (..., 2)
    """
    return positions.sum(axis=-2) / positions.shape[-2]


def initial_flock(rng: np.random.Generator, n_sheep: int, params: FlockParams) -> tuple[FlockArray, FlockArray]:
    """Draw one episode's starting flock from ``rng``.

    Positions uniform in [start_low, start_high]^2, then headings as uniformly random unit
    vectors, in that order (the order is part of the reproducibility contract).

    Returns
    -------
    positions, headings : ndarray of shape (n_sheep, 2)
    """
    positions = rng.uniform(params.start_low, params.start_high, size=(n_sheep, 2))
    angle = rng.uniform(0.0, 2.0 * np.pi, size=n_sheep)
    headings = np.stack([np.cos(angle), np.sin(angle)], axis=-1)
    return positions, headings


def noise_from_uniforms(uniforms: np.ndarray, p: float) -> tuple[FlockArray, BoolArray]:
    """Turn a step's uniform draws, shape (..., n_sheep, 2), into noise directions and grazing flags.

    ``uniforms[..., 0]`` gives the angle of eps (times 2 pi), ``uniforms[..., 1] < p`` the
    grazing draw.
    """
    angle = (2.0 * np.pi) * uniforms[..., 0]
    noise = np.empty(uniforms.shape)
    np.cos(angle, out=noise[..., 0])
    np.sin(angle, out=noise[..., 1])
    return noise, uniforms[..., 1] < p


__all__ = [
    "FlockParams",
    "StrombomFlock",
    "centre_of_mass",
    "check_flock_arrays",
    "initial_flock",
    "noise_from_uniforms",
]
