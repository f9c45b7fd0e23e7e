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

**The forces as a list.** The weighted sum is a list of :class:`FlockTerm` (a forcefit term, its
weight, and whether it acts on every moving sheep or only on threatened ones), built from the
parameters by :func:`strombom_terms`: ``inertia`` (h), ``repulsion`` (rho_a), then the
threatened-only ``attraction`` (c) and ``dog_repulsion`` (rho_s). Options of
:class:`FlockParams` add built-in terms to the every-sheep group, off by default: a ``fence``
(:class:`forcefit.arena.RectangularWall` on the square [0, fence]^2, weight ``rho_w``) and
round ``obstacles`` (:class:`forcefit.arena.CircularObstacle`, weight ``rho_w``), both pushing
within ``wall_distance``. A user's own terms are appended with
``StrombomFlock(params, extra_terms=[FlockTerm(term, weight)])`` (or
``HerdingConfig(sheep_terms=...)``) without editing the step.

**Several dogs.** The dogs are an array of shape (n_episodes, n_dogs, 2). A sheep is threatened
when any dog is within r_s, and a term that needs the herder (the dog repulsion) is evaluated
once per dog and summed over the dogs: the dog repulsion is
``R_s = sum_j [|x_i - d_j| < r_s] unit(x_i - d_j)``, the sum of the unit vectors away from every
dog within r_s (Strömbom's single-dog term generalised; with one dog, eq. 2.3 exactly).

**Order of the sum** (part of the reproducibility contract; a compiled step must add in this
order to reproduce it): for every sheep,
``total = w_1 f_1 + w_2 f_2 + ...`` over the every-sheep terms in list order (``h H_prev``
first, then ``rho_a R_a``, then the fence and the obstacles in order, then the user's), then
``total += e eps``; ``threat = w f + ...`` over the threatened-only terms in list order
(``c C`` then ``rho_s R_s``), and ``total += threat`` where a dog is within r_s (``np.where``:
unthreatened sheep add exactly nothing). The dog repulsion's sum over dogs adds dog 0, dog 1, ...
in order. ``direction = unit(total)`` (:func:`forcefit.neighbours.unit_vectors`, zero for a
norm at or below 1e-12); a sheep moves ``delta * direction`` when it is threatened or its
grazing draw holds, and its norm is above 1e-12. The random draws (``eps`` and the grazing
flags) are the caller's (:func:`noise_from_uniforms`: two uniforms per sheep per step, one
draw per sheep whatever the number of dogs).

The centre of mass is the global one by default; ``FlockParams(n_neighbours=n)`` attracts each
sheep to the local centre of its n nearest neighbours instead (Strömbom's n).

A consequence of this reading worth knowing: only the sheep within r_s of the dog respond to
it, and the others stand, so a driven flock is pushed into its own undisturbed part and packs
far closer than r_a (``python -m studies.performance sim`` reports how many neighbours within
r_a a sheep has).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields

import numpy as np

from dogsim._typing import BoolArray, EpisodeVectors, FlockArray
from forcefit.arena import CircularObstacle, RectangularWall
from forcefit.neighbours import unit_vectors
from forcefit.terms import (
    CentreAttraction,
    DogRepulsion,
    ForceTerm,
    Inertia,
    Scene,
    StrombomRepulsion,
)
from forcefit.validation import (
    finite_number,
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
    start_density : float or None, default None
        None: the start square is [start_low, start_high]^2 whatever the flock size (the
        thesis). A density rho (sheep per square metre): the start square grows with the flock so
        that N sheep start at most that dense, side ``max(start_high - start_low, sqrt(N / rho))``
        about the same centre (:meth:`start_square`); it must stay in the field.
    fence : float or None, default None
        None: no fence (the thesis). A side L: the square paddock [0, L]^2 is fenced
        (``fence=field_size`` fences the field's edges); sheep within ``wall_distance`` of the
        fence (or outside it) are pushed inwards (:class:`forcefit.arena.RectangularWall`, weight
        ``rho_w``). It must hold the start square.
    obstacles : sequence of (x, y, radius), default ()
        Round obstacles; sheep within ``wall_distance`` of one are pushed away from it
        (:class:`forcefit.arena.CircularObstacle`, weight ``rho_w``).
    wall_distance : float, default 5.0
        How close to the fence or an obstacle a sheep feels it.
    rho_w : float, default 2.0
        Weight of the fence and obstacle terms in the weighted sum.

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
    start_density: float | None = None
    fence: float | None = None
    obstacles: tuple[tuple[float, float, float], ...] = ()
    wall_distance: float = 5.0
    rho_w: float = 2.0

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
        optional(positive_number)(self.start_density, "start_density")
        object.__setattr__(self, "wall_distance", positive_number(self.wall_distance, "wall_distance"))
        object.__setattr__(self, "rho_w", non_negative_number(self.rho_w, "rho_w"))
        if self.fence is not None:
            fence = positive_number(self.fence, "fence")
            object.__setattr__(self, "fence", fence)
            if fence < self.start_high:
                raise ValueError(
                    f"fence must hold the start square [{self.start_low:g}, {self.start_high:g}]^2 "
                    f"(fence >= start_high = {self.start_high:g}), got fence={fence:g}"
                )
        object.__setattr__(self, "obstacles", _obstacles(self.obstacles))

    def start_square(self, n_sheep: int) -> tuple[float, float]:
        """``(low, high)``: the sheep of a flock of ``n_sheep`` start uniformly in [low, high]^2.

        ``(start_low, start_high)`` unless ``start_density`` is set and the flock needs more room
        (see the class docstring). Raises ``ValueError`` when the grown square leaves the field
        or the fence.
        """
        n_sheep = positive_int(n_sheep, "n_sheep")
        low, high = self.start_low, self.start_high
        if self.start_density is None:
            return low, high
        side = math.sqrt(n_sheep / self.start_density)
        if side <= high - low:
            return low, high
        middle = 0.5 * (low + high)
        low, high = middle - 0.5 * side, middle + 0.5 * side
        limit = self.field_size if self.fence is None else min(self.field_size, self.fence)
        if low < 0.0 or high > limit:
            what = "field" if self.fence is None or self.fence >= self.field_size else "fence"
            raise ValueError(
                f"the start square of {n_sheep} sheep at start_density={self.start_density:g} is "
                f"[{low:g}, {high:g}]^2, which does not fit in the {what} [0, {limit:g}]^2"
            )
        return low, high

    def to_dict(self) -> dict[str, object]:
        """The parameters by name (JSON-ready).

        The options that extend the thesis's sheep (``start_density``, ``fence``,
        ``obstacles``, ``wall_distance``, ``rho_w``) are listed only when ``start_density``,
        ``fence`` or ``obstacles`` is set, so that the thesis's tasks read as before.
        """
        extended = self.start_density is not None or self.fence is not None or bool(self.obstacles)
        out: dict[str, object] = {}
        for f in fields(self):
            if f.name in _EXTENSIONS and not extended:
                continue
            value = getattr(self, f.name)
            out[f.name] = [list(o) for o in value] if f.name == "obstacles" else value
        return out

    def wall_terms(self) -> list[FlockTerm]:
        """The fence and obstacle terms these parameters switch on (none by default)."""
        terms: list[FlockTerm] = []
        if self.fence is not None:
            wall = RectangularWall(0.0, self.fence, 0.0, self.fence, distance=self.wall_distance, approach=False,
                                   name="fence")
            terms.append(FlockTerm(wall, self.rho_w))
        for k, (x, y, radius) in enumerate(self.obstacles):
            obstacle = CircularObstacle(x, y, radius, distance=self.wall_distance, name=f"obstacle_{k}")
            terms.append(FlockTerm(obstacle, self.rho_w))
        return terms


#: the FlockParams fields that extend the thesis's sheep (off by default)
_EXTENSIONS = frozenset({"start_density", "fence", "obstacles", "wall_distance", "rho_w"})


def _obstacles(value: object) -> tuple[tuple[float, float, float], ...]:
    try:
        rows = [tuple(row) for row in value]  # type: ignore[union-attr]
    except TypeError:
        rows = None
    if rows is None or any(len(r) != 3 for r in rows):
        raise ValueError(f"obstacles must be a sequence of (x, y, radius) triples, got {value!r}")
    out = []
    for k, (x, y, radius) in enumerate(rows):
        out.append((
            finite_number(x, f"obstacles[{k}] x"),
            finite_number(y, f"obstacles[{k}] y"),
            positive_number(radius, f"obstacles[{k}] radius"),
        ))
    return tuple(out)


@dataclass(frozen=True)
class FlockTerm:
    """One force of the sheep's weighted sum: a forcefit term, its weight, and when it acts.

    Parameters
    ----------
    term : forcefit.terms.ForceTerm
        Evaluated on the flock's :class:`~forcefit.terms.Scene` (episodes as the batch axis,
        the headings as ``previous_velocity``). A term that needs the herder is evaluated once
        per dog (that dog as the herder) and summed over the dogs.
    weight : float
        Its weight in the sum (non-negative).
    threatened : bool, default False
        False: part of every moving sheep's sum (grazing or threatened). True: only for sheep
        with a dog within r_s (the threat response: Strömbom's attraction and dog repulsion).

    Examples
    --------
    >>> from forcefit.arena import CircularObstacle
    >>> FlockTerm(CircularObstacle(100.0, 100.0, 10.0), weight=2.0)
    FlockTerm(term=CircularObstacle(centre_x=100.0, centre_y=100.0, obstacle_radius=10.0, distance=1.0, width=0.0, approach=False), weight=2.0, threatened=False)
    """

    term: ForceTerm
    weight: float
    threatened: bool = False

    def __post_init__(self) -> None:
        if not isinstance(self.term, ForceTerm):
            raise TypeError(f"term must be a forcefit ForceTerm, got {type(self.term).__name__}")
        object.__setattr__(self, "weight", non_negative_number(self.weight, f"weight of {self.term.name!r}"))
        if not isinstance(self.threatened, bool | np.bool_):
            raise ValueError(f"threatened must be True or False, got {self.threatened!r}")
        object.__setattr__(self, "threatened", bool(self.threatened))

    def to_dict(self) -> dict[str, object]:
        """The term's description, weight and group (JSON-ready)."""
        return {"term": self.term.describe(), "weight": self.weight, "threatened": self.threatened}


def strombom_terms(params: FlockParams) -> list[FlockTerm]:
    """Strömbom's four forces with the weights of ``params`` (eq. 2.5), in the order they are summed.

    ``inertia`` (h) and ``repulsion`` (rho_a) for every moving sheep, then ``attraction`` (c)
    and ``dog_repulsion`` (rho_s) for the threatened ones.
    """
    return [
        FlockTerm(Inertia(), params.h),
        FlockTerm(StrombomRepulsion(radius=params.r_a), params.rho_a),
        FlockTerm(CentreAttraction(n_neighbours=params.n_neighbours, name="attraction"), params.c, threatened=True),
        FlockTerm(DogRepulsion(radius=params.r_s), params.rho_s, threatened=True),
    ]


def check_flock_arrays(positions: FlockArray, headings: FlockArray, dog: EpisodeVectors) -> None:
    """Check the shapes and finiteness of a flock state; raise ``ValueError`` naming the array.

    ``dog`` is one dog per episode, shape (n_episodes, 2), or several, (n_episodes, n_dogs, 2).
    """
    if positions.ndim != 3 or positions.shape[-1] != 2:
        raise ValueError(
            f"positions must have shape (n_episodes, n_sheep, 2), got {positions.shape}"
        )
    if headings.shape != positions.shape:
        raise ValueError(
            f"headings must have the shape of positions {positions.shape}, got {headings.shape}"
        )
    n = positions.shape[0]
    if not (dog.shape == (n, 2) or (dog.ndim == 3 and dog.shape[0] == n and dog.shape[2] == 2 and dog.shape[1] >= 1)):
        raise ValueError(f"dog must have shape ({n}, 2) or ({n}, n_dogs, 2), got {dog.shape}")
    for name, array in (("positions", positions), ("headings", headings), ("dog", dog)):
        if not np.isfinite(array).all():
            bad = np.argwhere(~np.isfinite(array))[0]
            raise ValueError(
                f"{name} must be finite, got {array[tuple(bad)]} at index {tuple(int(b) for b in bad)}"
            )


class StrombomFlock:
    """The Strömbom sheep's update rule, evaluated for a batch of episodes at once.

    The forces are :mod:`forcefit.terms` features in a list of :class:`FlockTerm` (see the
    module docstring for the rule, the order of the sum, several dogs and the grazing reading);
    this class weights them and moves the sheep. It holds no state and draws no random numbers:
    the caller passes each sheep's noise direction and grazing draw, so that every episode can
    have its own random stream (:class:`dogsim.env.HerdingSimulation`).

    Parameters
    ----------
    params : FlockParams, optional
        Strömbom et al.'s defaults (:class:`FlockParams`) when not given.
    extra_terms : sequence of FlockTerm, default ()
        More forces, appended to :func:`strombom_terms` and the fence and obstacle terms of
        ``params`` (:meth:`FlockParams.wall_terms`).

    Attributes
    ----------
    terms : tuple of FlockTerm
        All the forces, in the order they are summed.

    Examples
    --------
    One episode, two sheep a metre apart heading east, the dog 10 m to their west; without
    noise both flee east by one step ``delta``:

    >>> import numpy as np
    >>> from dogsim.flock import StrombomFlock
    >>> flock = StrombomFlock()
    >>> [t.term.name for t in flock.terms]
    ['inertia', 'repulsion', 'attraction', 'dog_repulsion']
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

    Two dogs, due west and due south of a lone sheep: it flees along the sum of the two unit
    vectors away from them, north-east.

    >>> one = np.array([[[100.0, 100.0]]])
    >>> dogs = np.array([[[90.0, 100.0], [100.0, 90.0]]])
    >>> flock.forces(one, np.zeros_like(one), dogs)["dog_repulsion"][0]
    array([[1., 1.]])
    """

    def __init__(self, params: FlockParams | None = None, extra_terms: Sequence[FlockTerm] = ()) -> None:
        self.params = FlockParams() if params is None else params
        if not isinstance(self.params, FlockParams):
            raise TypeError(f"params must be a FlockParams, got {type(self.params).__name__}")
        extra = tuple(extra_terms)
        for k, t in enumerate(extra):
            if not isinstance(t, FlockTerm):
                raise TypeError(f"extra_terms[{k}] must be a FlockTerm, got {type(t).__name__}")
        self.terms: tuple[FlockTerm, ...] = (*strombom_terms(self.params), *self.params.wall_terms(), *extra)
        names = [t.term.name for t in self.terms]
        duplicates = sorted({n for n in names if names.count(n) > 1})
        if duplicates:
            raise ValueError(f"the flock's terms must have distinct names, got {duplicates} more than once")
        self._reach = max([t.term.interaction_radius for t in self.terms if not t.term.requires_herder] + [0.0])

    def scene(self, positions: FlockArray, headings: FlockArray, dog: EpisodeVectors | None = None) -> Scene:
        """The :class:`~forcefit.terms.Scene` the forces see, with the neighbours searched once.

        ``dog`` of shape (n_episodes, 2) is the scene's herder; with several dogs the herder
        terms are evaluated on :meth:`dog_scene` instead.
        """
        herder = dog if dog is not None and dog.ndim == 2 else None
        scene = Scene(positions, previous_velocity=headings, herder=herder)
        if positions.shape[1] >= 2:
            scene.prepare_neighbours(self._reach)
        return scene

    @staticmethod
    def dog_scene(positions: FlockArray, headings: FlockArray, dogs: FlockArray) -> Scene:
        """The scene of every (episode, dog) pair: batch row ``e * n_dogs + j`` is episode e
        with dog j as the herder (what a herder term is evaluated on with several dogs)."""
        k = dogs.shape[1]
        return Scene(
            np.repeat(positions, k, axis=0),
            previous_velocity=np.repeat(headings, k, axis=0),
            herder=dogs.reshape(-1, 2),
        )

    def forces(self, positions: FlockArray, headings: FlockArray, dog: EpisodeVectors) -> dict[str, FlockArray]:
        """Every term's (unweighted) force on every sheep, each of shape (n_episodes, n_sheep, 2).

        Parameters
        ----------
        positions, headings : ndarray of shape (n_episodes, n_sheep, 2)
        dog : ndarray of shape (n_episodes, 2) or (n_episodes, n_dogs, 2)

        Returns
        -------
        dict
            By term name: ``"inertia"`` (H_prev), ``"repulsion"`` (R_a), ``"attraction"`` (C),
            ``"dog_repulsion"`` (R_s, summed over the dogs), then the fence, obstacles and extra
            terms; unit vectors, zeros, or (the dog repulsion of several dogs) sums of them.
        """
        positions, headings, dog = _as_arrays(positions, headings, dog)
        check_flock_arrays(positions, headings, dog)
        return self._forces(positions, headings, dog)

    def _forces(self, positions: FlockArray, headings: FlockArray, dog: EpisodeVectors) -> dict[str, FlockArray]:
        one_dog = dog.ndim == 2 or dog.shape[1] == 1
        dog_1 = dog if dog.ndim == 2 else dog[:, 0] if one_dog else None
        scene = self.scene(positions, headings, dog_1)
        dog_scene = None
        n_episodes, n_sheep = positions.shape[:2]
        out: dict[str, FlockArray] = {}
        for t in self.terms:
            term = t.term
            if n_sheep < term.min_agents:
                out[term.name] = np.zeros_like(positions)
            elif term.requires_herder and not one_dog:
                if dog_scene is None:
                    dog_scene = self.dog_scene(positions, headings, dog)
                each = term(dog_scene).reshape(n_episodes, dog.shape[1], n_sheep, 2)
                total = each[:, 0].copy()
                for j in range(1, dog.shape[1]):  # dog 0, dog 1, ... in order (the documented sum)
                    total += each[:, j]
                out[term.name] = total
            else:
                out[term.name] = term(scene)
        return out

    def disturbed(self, positions: FlockArray, dog: EpisodeVectors) -> BoolArray:
        """Which sheep have a dog within r_s, shape (n_episodes, n_sheep).

        The same test as :class:`~forcefit.terms.DogRepulsion`: ``|x_i - dog| < r_s`` for some dog.
        """
        if dog.ndim == 3 and dog.shape[1] == 1:
            dog = dog[:, 0]
        if dog.ndim == 2:
            offset = positions - dog[:, None, :]
            distance = np.sqrt(np.einsum("bnk,bnk->bn", offset, offset))
            return distance < self.params.r_s
        offset = positions[:, None, :, :] - dog[:, :, None, :]
        distance = np.sqrt(np.einsum("bdnk,bdnk->bdn", offset, offset))
        return (distance < self.params.r_s).any(axis=1)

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
        dog : ndarray of shape (n_episodes, 2) or (n_episodes, n_dogs, 2)
            The dogs' positions that the sheep respond to.
        noise : ndarray of shape (n_episodes, n_sheep, 2)
            The noise direction eps of each sheep (uniformly random unit vectors in the
            simulator; any vectors, zero to switch noise off).
        graze : ndarray of bool, shape (n_episodes, n_sheep)
            True where an undisturbed sheep takes a grazing step this time (probability p in the
            simulator). Ignored for sheep with a dog within r_s.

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
        f = self._forces(positions, headings, dog)
        near = self.disturbed(positions, dog)
        # every moving sheep: the every-sheep terms in order, then e eps (the grazing direction);
        # the sheep with a dog within r_s add the threat response (c C + rho_s R_s + ...)
        total: FlockArray | None = None
        threat: FlockArray | None = None
        for t in self.terms:
            if t.threatened:
                continue
            if total is None:
                total = np.multiply(f[t.term.name], t.weight)
            else:
                total += np.multiply(f[t.term.name], t.weight)
        if total is None:
            total = np.zeros_like(positions)
        total += np.multiply(noise, p.e)
        for t in self.terms:
            if not t.threatened:
                continue
            if threat is None:
                threat = np.multiply(f[t.term.name], t.weight)
            else:
                threat += np.multiply(f[t.term.name], t.weight)
        if threat is not None:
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


def random_headings(rng: np.random.Generator, n_sheep: int, out: FlockArray | None = None) -> FlockArray:
    """Uniformly random unit vectors, shape (n_sheep, 2): ``(cos a, sin a)`` of the angles
    ``a = rng.uniform(0, 2 pi, n_sheep)``, written into ``out`` when given."""
    angle = rng.uniform(0.0, 2.0 * np.pi, size=n_sheep)
    headings = np.empty((n_sheep, 2)) if out is None else out
    headings[:, 0] = np.cos(angle)
    headings[:, 1] = np.sin(angle)
    return headings


def initial_flock(
    rng: np.random.Generator, n_sheep: int, params: FlockParams, out: tuple[FlockArray, FlockArray] | None = None
) -> tuple[FlockArray, FlockArray]:
    """Draw one episode's starting flock from ``rng``.

    Positions uniform in the start square (:meth:`FlockParams.start_square`, [start_low,
    start_high]^2 unless it grows with the flock), then headings as uniformly random unit
    vectors (:func:`random_headings`), in that order (the order is part of the reproducibility
    contract).

    Parameters
    ----------
    out : (positions, headings), optional
        Arrays of shape (n_sheep, 2) to draw into (e.g. one episode's rows of a batch).

    Returns
    -------
    positions, headings : ndarray of shape (n_sheep, 2)
    """
    low, high = params.start_square(n_sheep)
    positions, headings = (np.empty((n_sheep, 2)), np.empty((n_sheep, 2))) if out is None else out
    positions[...] = rng.uniform(low, high, size=(n_sheep, 2))
    random_headings(rng, n_sheep, headings)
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
    "FlockTerm",
    "StrombomFlock",
    "centre_of_mass",
    "check_flock_arrays",
    "initial_flock",
    "random_headings",
    "noise_from_uniforms",
    "strombom_terms",
]
