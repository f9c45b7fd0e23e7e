"""The geometry a force term's formula reads: one interface, evaluated with numpy or casadi.

A force term (:class:`forcefit.terms.ForceTerm`) states its formula once, in
:meth:`~forcefit.terms.ForceTerm.forces`, as a function of a :class:`Geometry` ``g`` and of its
parameters ``p``. The same formula then serves three evaluations:

- **numpy** (:class:`ArrayGeometry`, built on a :class:`Scene`): the features of every agent at a
  batch of moments, for design matrices (:meth:`forcefit.library.ForceLibrary.design`), rollouts
  (:meth:`forcefit.model.ForceModel.simulate`) and the simulator (:mod:`dogsim.flock`);
- **casadi, radii free** (:mod:`forcefit.nonlinear`): the design rows as expressions of the zone
  radii, for :func:`forcefit.nonlinear.fit_radii`;
- **casadi, state free** (:mod:`forcefit.nonlinear`): one frame of N agents as expressions of
  their positions and velocities, for trajectory matching.

What a formula may read (each quantity is per focal agent unless it belongs to neighbour pairs):

===================================  ==================================================
``g.positions``                      the focal agents' positions x_i (a vector)
``g.previous_velocity``              their velocity over the step before, v_i(t - 1)
``g.herder_offset()``                x_i - H, the offset from the herder
``g.centre()``                       the followers' centre of mass (the same for every
                                     agent)
``g.local_centre(k)``                the centre of each agent's k nearest neighbours
                                     (numpy only)
``g.furthest_follower()``            ``(distance, position)`` of the follower furthest
                                     from the centre (a max over the followers)
``g.rearmost_follower(goal)``        the follower furthest back along the group's
                                     forward direction (towards ``goal``, or the group
                                     heading when ``goal`` is None)
``g.group_heading()``                the unit of the followers' mean previous velocity
                                     (the group's own direction of motion)
``g.neighbours(reach)``              the neighbour pairs (i sees j), with ``offset``
                                     (x_i - x_j), ``distance``, ``unit`` (the unit offset)
                                     and ``previous_velocity`` (v_j(t - 1));
                                     ``nb.sum(values)`` sums pair values over each agent's
                                     neighbours
``g.nearest_moving(reach)``          the distance to the nearest moving neighbour and that
                                     neighbour's previous heading (infinitely far and zero
                                     where there is none)
``g.norm(v)``, ``g.unit(v)``         length and direction (``scale=`` multiplies the
                                     direction)
``g.dot(a, b)``, ``g.vector(x, y)``  scalar product; a vector from its components
``g.gate(d, radius, width)``         the weight of being inside the zone ``d < radius``: the
                                     hard 0/1 step for ``width = 0``, a C2 smooth step of
                                     that width otherwise (:func:`zone_gate`)
``g.maximum``, ``g.minimum``,        elementwise functions of scalars
``g.sqrt``, ``g.exp``, ``g.where``
===================================  ==================================================

Vectors support ``+``, ``-``, unary ``-``, multiplication and division by scalars (arrays of the
per-agent or per-pair shape, or numbers), and adding a constant 2-vector (a tuple). Pair
quantities combine with pair quantities and per-agent quantities with per-agent ones;
``nb.sum`` turns the first into the second. The numpy neighbours are the pairs closer than
``reach``; the symbolic forms see every pair, and the gates decide who counts, so a formula must
gate its neighbours by distance (``reach`` only bounds the numpy search).

The focal agents are the followers, or the herder: a herder's scene (:class:`Scene` with
``followers=``) has the herder as its one focal agent (``g.positions``, ``g.previous_velocity``)
and the followers apart, which the centre and the follower quantities read; the herder terms of
:mod:`forcefit.herding` are formulas on such scenes. In a followers' scene the followers are the
focal agents themselves.

The symbolic evaluations need smooth gates (``width > 0``) with finite radii: a zone radius is
fitted through the gate's derivative, and a rollout is differentiated through it. A formula that
reads ``g.scene`` (numpy only) or calls numpy functions on the quantities has no symbolic form;
:mod:`forcefit.nonlinear` then holds that term's radii at their values and says so.
"""

from __future__ import annotations

import abc
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from forcefit._typing import AgentMask, AgentVectors, BatchVectors, FloatArray
from forcefit.neighbours import (
    Method,
    Pairs,
    find_pairs,
    find_pairs_between,
    nearest_neighbours,
    unit_vectors,
)


class NoSymbolicForm(TypeError):
    """Raised where a quantity or a term has no symbolic (casadi) form."""


# ---------------------------------------------------------------------------------------------
# the scene: what the numpy evaluation reads


class Scene:
    """Followers, and optionally a herder, at a batch of moments: what every force term sees.

    The batch axis holds frames of one recording (forcefit) or episodes of a simulation
    (dogsim); the terms treat its rows as independent scenes.

    Parameters
    ----------
    positions : ndarray of shape (n_batch, n_agents, 2)
        Followers' positions. A non-finite position marks an agent as absent at that moment: it
        is nobody's neighbour, does not count in the centre of mass, and its own features are NaN.
    previous_velocity : ndarray of shape (n_batch, n_agents, 2), optional
        Each follower's velocity over the step that led to ``positions`` (``x(t) - x(t-1)``, in any
        time unit: features use only its direction). Needed by :class:`~forcefit.terms.Inertia`
        and :class:`~forcefit.terms.Synchronisation`.
    herder : ndarray of shape (n_batch, 2), optional
        The herder's position (a stallion, a dog). Needed by
        :class:`~forcefit.terms.HerderRepulsion`.
    moving : ndarray of bool, shape (n_batch, n_agents), optional
        Which followers count as moving (for :class:`~forcefit.terms.Synchronisation`). Defaults
        to a non-zero ``previous_velocity``.
    neighbour_method : {"auto", "dense", "tree"}
        Strategy of the neighbour search (:func:`forcefit.neighbours.find_pairs`).
    followers : ndarray of shape (n_batch, n_followers, 2), optional
        A herder's scene: the followers, when the focal agents (``positions``) are not the
        followers but the herder (one focal agent, ``positions`` of shape (n_batch, 1, 2)). The
        centre of mass and the follower quantities (:meth:`furthest_follower`,
        :meth:`rearmost_follower`, :meth:`group_heading`) read them; NaN marks an absent one.
        Defaults to ``positions`` (the followers are the focal agents).
    followers_previous_velocity : ndarray of shape (n_batch, n_followers, 2), optional
        The followers' velocity over the step before (for :meth:`group_heading`); defaults to
        ``previous_velocity`` when ``followers`` is not given.
    history : History, optional
        The followers' and the herder's states at other frames, for terms with a reaction
        delay (:meth:`delayed`).

    Examples
    --------
    One moment, three followers on the x axis (the third far from the others): a term maps the
    scene to one vector per follower.

    >>> import numpy as np
    >>> from forcefit.terms import CentreAttraction, NeighbourRepulsion, Scene
    >>> scene = Scene(np.array([[[0.0, 0.0], [1.0, 0.0], [10.0, 0.0]]]))
    >>> NeighbourRepulsion(radius=4.0)(scene)[0]
    array([[-1.,  0.],
           [ 1.,  0.],
           [ 0.,  0.]])
    >>> CentreAttraction()(scene)[0]
    array([[ 1.,  0.],
           [ 1.,  0.],
           [-1.,  0.]])
    """

    __slots__ = (
        "positions",
        "previous_velocity",
        "herder",
        "_moving",
        "neighbour_method",
        "_followers",
        "_followers_previous_velocity",
        "_cache",
        "_cache",
        "history",
        "_others",
        "valid",
    )

    def __init__(
        self,
        positions: AgentVectors,
        previous_velocity: AgentVectors | None = None,
        herder: BatchVectors | None = None,
        moving: AgentMask | None = None,
        *,
        neighbour_method: Method = "auto",
        followers: AgentVectors | None = None,
        followers_previous_velocity: AgentVectors | None = None,
        history: History | None = None,
    ) -> None:
        positions = np.asarray(positions, dtype=float)
        if positions.ndim != 3 or positions.shape[-1] != 2:
            raise ValueError(
                f"positions must have shape (n_batch, n_agents, 2), got {positions.shape}"
            )
        if np.isinf(positions).any():
            raise ValueError("positions must not contain inf (use NaN for a missing agent)")
        n_batch, n_agents, _ = positions.shape
        if previous_velocity is not None:
            previous_velocity = np.asarray(previous_velocity, dtype=float)
            if previous_velocity.shape != positions.shape:
                raise ValueError(
                    "previous_velocity must have the shape of positions "
                    f"{positions.shape}, got {previous_velocity.shape}"
                )
        if herder is not None:
            herder = np.asarray(herder, dtype=float)
            if herder.shape != (n_batch, 2):
                raise ValueError(f"herder must have shape ({n_batch}, 2), got {herder.shape}")
            if np.isinf(herder).any():
                raise ValueError("herder positions must not contain inf")
        if moving is not None:
            moving = np.asarray(moving, dtype=bool)
            if moving.shape != (n_batch, n_agents):
                raise ValueError(f"moving must have shape ({n_batch}, {n_agents}), got {moving.shape}")
        if followers is not None:
            followers = np.asarray(followers, dtype=float)
            if followers.ndim != 3 or followers.shape[0] != n_batch or followers.shape[-1] != 2:
                raise ValueError(
                    f"followers must have shape ({n_batch}, n_followers, 2), got {followers.shape}"
                )
            if np.isinf(followers).any():
                raise ValueError("followers must not contain inf (use NaN for a missing follower)")
        elif followers_previous_velocity is not None:
            raise ValueError("followers_previous_velocity needs followers (a herder's scene)")
        if followers_previous_velocity is not None:
            followers_previous_velocity = np.asarray(followers_previous_velocity, dtype=float)
            if followers is not None and followers_previous_velocity.shape != followers.shape:
                raise ValueError(
                    "followers_previous_velocity must have the shape of followers "
                    f"{followers.shape}, got {followers_previous_velocity.shape}"
                )
        self.positions = positions
        self.previous_velocity = previous_velocity
        self.herder = herder
        self._moving = moving
        self.neighbour_method = neighbour_method
        self._followers = followers
        self._followers_previous_velocity = followers_previous_velocity
        self._cache: dict[Any, Any] = {}
        if history is not None and not isinstance(history, History):
            raise TypeError(f"history must be a forcefit.geometry.History, got {type(history).__name__}")
        self.history = history
        #: the scene of the other agents and the herder as a delayed term sees them (None: this one)
        self._others: Scene | None = None
        #: which batch rows have the delayed state (None: every row)
        self.valid: np.ndarray | None = None

    @property
    def others(self) -> Scene:
        """The scene whose followers are the neighbours and whose herder is the herder.

        The scene itself, except for a :meth:`delayed` view, where it is the others' state some
        frames earlier (or later).
        """
        return self if self._others is None else self._others

    def delayed(self, delay: int, term: str = "term") -> Scene:
        """The scene as a term with a reaction delay sees it (cached per delay).

        The focal agents keep their own state (positions, previous velocity); the neighbours'
        positions, previous velocities and moving flags and the herder's position are read
        ``delay`` frames earlier (later for a negative delay) from :attr:`history`. Rows without
        that state (near an instance's edges) are marked in ``valid``; the term's features there
        are NaN (:meth:`forcefit.terms.ForceTerm.__call__`).

        Parameters
        ----------
        delay : int
            Frames; 0 returns the scene itself.
        term : str
            The name of the term asking (for the error when there is no history).
        """
        delay = int(delay)
        if delay == 0:
            return self
        key = ("delayed", delay)
        if key not in self._cache:
            if self.history is None:
                when = "earlier" if delay > 0 else "later"
                raise ValueError(
                    f"the term {term!r} reads the others' state {abs(delay)} frame(s) {when} "
                    "(delay), but the scene has no history of other frames (a Scene built by "
                    "ForceLibrary.design or given history=)"
                )
            source, valid = self.history.at(delay, term)
            view = Scene(
                self.positions,
                self.previous_velocity,
                herder=source.herder,
                moving=self._moving,
                neighbour_method=self.neighbour_method,
            )
            view._others = source
            view.valid = valid
            self._cache[key] = view
        return self._cache[key]

    @property
    def shape(self) -> tuple[int, int]:
        """(n_batch, n_agents)."""
        return self.positions.shape[0], self.positions.shape[1]

    @property
    def herder_scene(self) -> bool:
        """Whether the focal agent is the herder (the followers were given apart)."""
        return self._followers is not None

    @property
    def followers(self) -> AgentVectors:
        """The followers' positions (``positions`` unless the scene is a herder's)."""
        return self.positions if self._followers is None else self._followers

    @property
    def followers_previous_velocity(self) -> AgentVectors | None:
        """The followers' previous velocity (``previous_velocity`` in a followers' scene)."""
        if self._followers is None:
            return self.previous_velocity
        return self._followers_previous_velocity

    @property
    def n_followers(self) -> int:
        """Number of followers (the focal agents, or the followers of a herder's scene)."""
        return int(self.followers.shape[1])

    @property
    def moving(self) -> AgentMask | None:
        """Which followers move (given, or a non-zero previous velocity; computed when asked)."""
        if self._moving is None and self.previous_velocity is not None:
            v = self.previous_velocity
            self._moving = np.einsum("bnk,bnk->bn", v, v) > 0.0
        return self._moving

    @property
    def all_present(self) -> bool:
        """Whether every agent has a finite position at every moment."""
        if "all_present" not in self._cache:
            self._cache["all_present"] = bool(self.present.all())
        return self._cache["all_present"]

    @property
    def present(self) -> AgentMask:
        """Which agents have a finite position, shape (n_batch, n_agents)."""
        if "present" not in self._cache:
            self._cache["present"] = np.isfinite(self.positions).all(axis=-1)
        return self._cache["present"]

    def pairs(self, radius: float) -> Pairs:
        """Directed neighbour pairs closer than ``radius`` (cached; a larger search is reused).

        For a :meth:`delayed` view, the pairs from each focal agent to the other agents'
        delayed positions.
        """
        cached: Pairs | None = self._cache.get("pairs")
        if cached is not None and radius <= cached.radius:
            return cached.within(radius)
        if self._others is None:
            pairs = find_pairs(self.positions, radius, method=self.neighbour_method)
        else:
            pairs = find_pairs_between(
                self.positions, self._others.positions, radius, method=self.neighbour_method
            )
        self._cache["pairs"] = pairs
        return pairs

    def prepare_neighbours(self, radius: float) -> None:
        """Search neighbours once up to ``radius`` so that every term reuses the same search."""
        if radius > 0 and math.isfinite(radius):
            self.pairs(radius)

    def centre(self) -> BatchVectors:
        """Centre of mass of the present followers, shape (n_batch, 2); NaN where none is present."""
        if "centre" not in self._cache:
            self._cache["centre"] = centre_of_present(self.followers)
        return self._cache["centre"]

    def furthest_follower(self) -> tuple[FloatArray, BatchVectors]:
        """Distance from the centre of the follower furthest from it, and its position.

        Shapes (n_batch,) and (n_batch, 2); ties go to the lower index, absent followers never
        count, and both are NaN where no follower is present.
        """
        if "furthest" not in self._cache:
            followers = self.followers
            offset = followers - self.centre()[:, None, :]
            distance = np.sqrt(np.einsum("bnk,bnk->bn", offset, offset))
            distance = np.where(np.isfinite(distance), distance, -np.inf)
            index = np.argmax(distance, axis=1)
            b = np.arange(followers.shape[0])
            far = distance[b, index]
            far = np.where(np.isfinite(far), far, np.nan)
            self._cache["furthest"] = (far, followers[b, index])
        return self._cache["furthest"]

    def group_heading(self) -> BatchVectors:
        """Unit of the present followers' mean previous velocity, shape (n_batch, 2).

        The group's own direction of motion; zero where the group did not move.
        """
        if "group_heading" not in self._cache:
            velocity = self.followers_previous_velocity
            if velocity is None:
                raise ValueError(
                    "the group heading needs the followers' previous velocity, which was not given"
                )
            present = np.isfinite(velocity).all(axis=-1) & np.isfinite(self.followers).all(axis=-1)
            total = np.where(present[..., None], velocity, 0.0).sum(axis=1)
            self._cache["group_heading"] = unit_vectors(total)
        return self._cache["group_heading"]

    def forward(self, goal: Sequence[float] | None) -> BatchVectors:
        """The group's forward direction: towards ``goal`` from the centre, else its heading."""
        if goal is None:
            return self.group_heading()
        return unit_vectors(np.asarray(goal, dtype=float)[None, :] - self.centre())

    def rearmost_follower(self, goal: Sequence[float] | None = None) -> BatchVectors:
        """Position of the follower furthest back along :meth:`forward`, shape (n_batch, 2).

        Ties go to the lower index; NaN where no follower is present.
        """
        key = ("rearmost", None if goal is None else tuple(float(v) for v in goal))
        if key not in self._cache:
            followers = self.followers
            along = np.einsum("bnk,bk->bn", followers, self.forward(goal))
            along = np.where(np.isfinite(along), along, np.inf)
            index = np.argmin(along, axis=1)
            b = np.arange(followers.shape[0])
            rear = followers[b, index]
            rear = np.where(np.isfinite(along[b, index])[:, None], rear, np.nan)
            self._cache[key] = rear
        return self._cache[key]

    def require(self, what: str, by: str) -> np.ndarray:
        """Return the attribute ``what``, or raise naming the term ``by`` that needs it."""
        value = getattr(self, what)
        if value is None:
            raise ValueError(f"the term {by!r} needs the scene's {what}, which was not given")
        return value


def centre_of_present(points: AgentVectors) -> BatchVectors:
    """Mean of the finite points of each batch row, shape (n_batch, 2); NaN where none is."""
    present = np.isfinite(points).all(axis=-1)
    if present.all():
        return points.mean(axis=1)
    count = present.sum(axis=1)
    total = np.where(present[..., None], points, 0.0).sum(axis=1)
    centre = np.full((points.shape[0], 2), np.nan)
    np.divide(total, count[:, None], out=centre, where=count[:, None] > 0)
    return centre
class History:
    """The followers' (and the herder's) states over time, for terms with a reaction delay.

    A :class:`Scene` holds one moment per batch row; a term with ``delay = d``
    (:class:`forcefit.terms.ForceTerm`) reads the other agents' state at ``time - d`` of each
    row's track from here (:meth:`Scene.delayed`). Design matrices
    (:meth:`forcefit.library.ForceLibrary.design`) hold one track per instance, with the
    instance's frames as times; a simulation holds one track per episode.

    Parameters
    ----------
    positions : ndarray of shape (n_tracks, n_times, n_agents, 2)
    previous_velocity : ndarray of shape (n_tracks, n_times, n_agents, 2), optional
        The step that led to each state (NaN where there is none, as at an instance's first frame).
    herder : ndarray of shape (n_tracks, n_times, 2), optional
    moving : ndarray of bool, shape (n_tracks, n_times, n_agents), optional
        Defaults to a non-zero previous velocity.
    track, time : ndarray of int, shape (n_batch,)
        The track and time of every batch row of the scene that reads the history.
    clamp : bool, default False
        False (recorded data): a row whose delayed time is outside the history has no delayed
        state (the term's feature is NaN there, and the row is not fitted). True (a simulation
        that starts from a state held still): times before ``first`` read the state at ``first``.
    first : int, default 0
        With ``clamp``: the earliest time with a whole state.
    last : int, optional
        The latest time that exists yet (a running simulation: the current one); reading later
        raises. Default: none (recorded data; times past the arrays have no state).
    """

    __slots__ = (
        "positions", "previous_velocity", "herder", "moving", "track", "time", "clamp", "last", "first"
    )

    def __init__(
        self,
        positions: np.ndarray,
        previous_velocity: np.ndarray | None = None,
        herder: np.ndarray | None = None,
        moving: np.ndarray | None = None,
        *,
        track: np.ndarray,
        time: np.ndarray,
        clamp: bool = False,
        last: int | None = None,
        first: int = 0,
    ) -> None:
        positions = np.asarray(positions, dtype=float)
        if positions.ndim != 4 or positions.shape[-1] != 2:
            raise ValueError(
                f"history positions must have shape (n_tracks, n_times, n_agents, 2), got {positions.shape}"
            )
        n_tracks, n_times, n_agents, _ = positions.shape
        if previous_velocity is not None and np.shape(previous_velocity) != positions.shape:
            raise ValueError(
                f"history previous_velocity must have shape {positions.shape}, got {np.shape(previous_velocity)}"
            )
        if herder is not None and np.shape(herder) != (n_tracks, n_times, 2):
            raise ValueError(
                f"history herder must have shape {(n_tracks, n_times, 2)}, got {np.shape(herder)}"
            )
        if moving is not None and np.shape(moving) != (n_tracks, n_times, n_agents):
            raise ValueError(
                f"history moving must have shape {(n_tracks, n_times, n_agents)}, got {np.shape(moving)}"
            )
        track = np.asarray(track, dtype=np.intp)
        time = np.asarray(time, dtype=np.intp)
        if track.ndim != 1 or track.shape != time.shape:
            raise ValueError(
                f"track and time must be 1-d of one length, got shapes {track.shape} and {time.shape}"
            )
        self.positions = positions
        self.previous_velocity = previous_velocity
        self.herder = herder
        self.moving = moving
        self.track = track
        self.time = time
        self.clamp = bool(clamp)
        self.last = None if last is None else int(last)
        self.first = int(first)

    @property
    def n_times(self) -> int:
        return int(self.positions.shape[1])

    def at(self, delay: int, term: str = "term") -> tuple[Scene, np.ndarray]:
        """The others' scene ``delay`` frames before each row's time, and which rows have it."""
        delay = int(delay)
        wanted = self.time - delay
        if self.last is not None and (wanted > self.last).any():
            raise ValueError(
                f"the term {term!r} has delay={delay}: it reads frame {int(wanted.max())}, later "
                f"than the latest frame {self.last} that exists (a simulation cannot read its "
                "future; negative delays are for recorded data)"
            )
        if self.clamp:
            wanted = np.maximum(wanted, self.first)
        valid = (wanted >= 0) & (wanted < self.n_times)
        at = np.clip(wanted, 0, self.n_times - 1)
        positions = self.positions[self.track, at]
        previous = None if self.previous_velocity is None else self.previous_velocity[self.track, at]
        herder = None if self.herder is None else self.herder[self.track, at]
        moving = None if self.moving is None else self.moving[self.track, at]
        if not valid.all():
            positions = np.where(valid[:, None, None], positions, np.nan)
            if previous is not None:
                previous = np.where(valid[:, None, None], previous, np.nan)
            if herder is not None:
                herder = np.where(valid[:, None], herder, np.nan)
            if moving is not None:
                moving = moving & valid[:, None]
        return Scene(positions, previous, herder=herder, moving=moving), valid


# ---------------------------------------------------------------------------------------------
# gates


def smootherstep(s: np.ndarray) -> np.ndarray:
    """``6s^5 - 15s^4 + 10s^3`` on [0, 1], clipped outside: a C2 step from 0 to 1."""
    s = np.clip(s, 0.0, 1.0)
    return s * s * s * (s * (6.0 * s - 15.0) + 10.0)


def zone_gate(distance: np.ndarray, radius: float, width: float) -> FloatArray:
    """Weight of being inside the zone ``distance < radius``: 1 inside, 0 outside.

    With ``width = 0`` the edge is hard (half-open: exactly at the radius is outside). With
    ``width > 0`` the weight falls smoothly (C2, :func:`smootherstep`) from 1 at
    ``radius - width / 2`` to 0 at ``radius + width / 2`` and is 1/2 at the radius. Animals'
    responses fade rather than switch; soft edges also keep simulated motion from chattering on a
    zone's edge at the frame rate, and make the radii differentiable for fitting
    (:mod:`forcefit.nonlinear` evaluates the same gate on casadi expressions).
    """
    distance = np.asarray(distance, dtype=float)
    radius = float(radius)
    if width == 0.0:
        with np.errstate(invalid="ignore"):
            return (distance < radius).astype(float)
    if math.isinf(radius):
        return np.ones_like(distance)
    return smootherstep((radius + 0.5 * width - distance) / width)


# ---------------------------------------------------------------------------------------------
# vectors


class Vector(abc.ABC):
    """A 2-vector per agent (or per pair): the value of a force, an offset, a velocity.

    Supports ``+`` and ``-`` (with vectors of the same kind, or a constant 2-vector such as a
    tuple), unary ``-``, and ``*`` and ``/`` by scalars. ``x`` and ``y`` are its components.
    """

    __array_ufunc__ = None  # numpy defers to our reflected operators

    @property
    @abc.abstractmethod
    def x(self) -> Any:
        """First component."""

    @property
    @abc.abstractmethod
    def y(self) -> Any:
        """Second component."""


def _constant_pair(value: Any) -> tuple[float, float] | None:
    """A constant 2-vector (tuple, list or array of shape (2,)) as two floats, or None."""
    if isinstance(value, Vector) or isinstance(value, str | bytes):
        return None
    if isinstance(value, Sequence | np.ndarray):
        array = np.asarray(value, dtype=float)
        if array.shape == (2,):
            return float(array[0]), float(array[1])
    return None


class ArrayVector(Vector):
    """A vector quantity held as one numpy array of shape (..., 2) (the numpy evaluation)."""

    __slots__ = ("array", "norm")

    def __init__(self, array: np.ndarray, norm: np.ndarray | None = None) -> None:
        self.array = array
        #: the length, once computed (:meth:`ArrayGeometry.norm`)
        self.norm = norm

    @property
    def x(self) -> np.ndarray:
        return self.array[..., 0]

    @property
    def y(self) -> np.ndarray:
        return self.array[..., 1]

    @staticmethod
    def _scalar(value: Any) -> Any:
        if isinstance(value, Vector):
            raise TypeError("a vector can be multiplied or divided by scalars only")
        value = np.asarray(value, dtype=float)
        return value[..., None] if value.ndim else value

    def _other(self, other: Any) -> Any:
        if isinstance(other, ArrayVector):
            return other.array
        constant = _constant_pair(other)
        if constant is None:
            raise TypeError(
                f"a vector can be added to a vector or a constant 2-vector, got {type(other).__name__}"
            )
        return np.asarray(constant)

    def __add__(self, other: Any) -> ArrayVector:
        return ArrayVector(self.array + self._other(other))

    __radd__ = __add__

    def __sub__(self, other: Any) -> ArrayVector:
        return ArrayVector(self.array - self._other(other))

    def __rsub__(self, other: Any) -> ArrayVector:
        return ArrayVector(self._other(other) - self.array)

    def __neg__(self) -> ArrayVector:
        return ArrayVector(-self.array)

    def __mul__(self, other: Any) -> ArrayVector:
        if isinstance(other, float) and other == 1.0:
            return self
        return ArrayVector(self.array * self._scalar(other))

    def __rmul__(self, other: Any) -> ArrayVector:
        if isinstance(other, float) and other == 1.0:
            return self
        return ArrayVector(self._scalar(other) * self.array)

    def __truediv__(self, other: Any) -> ArrayVector:
        return ArrayVector(self.array / self._scalar(other))

    def __repr__(self) -> str:
        return f"ArrayVector(shape={self.array.shape})"


class PairVector(Vector):
    """A vector quantity held as its two components (the casadi evaluations).

    The components are casadi expressions or matrices (or the pair quantities of
    :mod:`forcefit.nonlinear`); the operators act on them componentwise, in the order written.
    ``cache`` keeps what a geometry computed of the vector (its squared length, its unit), so
    that a length and a direction of the same vector share one expression.
    """

    __slots__ = ("_x", "_y", "cache")

    def __init__(self, x: Any, y: Any, cache: dict[str, Any] | None = None) -> None:
        self._x = x
        self._y = y
        self.cache: dict[str, Any] = {} if cache is None else cache

    @property
    def x(self) -> Any:
        return self._x

    @property
    def y(self) -> Any:
        return self._y

    @staticmethod
    def _scalar(value: Any) -> Any:
        if isinstance(value, Vector):
            raise TypeError("a vector can be multiplied or divided by scalars only")
        return value

    def _other(self, other: Any) -> tuple[Any, Any]:
        if isinstance(other, PairVector):
            return other.x, other.y
        constant = _constant_pair(other)
        if constant is None:
            raise TypeError(
                f"a vector can be added to a vector or a constant 2-vector, got {type(other).__name__}"
            )
        return constant

    def __add__(self, other: Any) -> PairVector:
        ox, oy = self._other(other)
        return PairVector(self.x + ox, self.y + oy)

    def __radd__(self, other: Any) -> PairVector:
        ox, oy = self._other(other)
        return PairVector(ox + self.x, oy + self.y)

    def __sub__(self, other: Any) -> PairVector:
        ox, oy = self._other(other)
        return PairVector(self.x - ox, self.y - oy)

    def __rsub__(self, other: Any) -> PairVector:
        ox, oy = self._other(other)
        return PairVector(ox - self.x, oy - self.y)

    def __neg__(self) -> PairVector:
        return PairVector(-self.x, -self.y)

    def __mul__(self, other: Any) -> PairVector:
        s = self._scalar(other)
        return PairVector(self.x * s, self.y * s)

    def __rmul__(self, other: Any) -> PairVector:
        s = self._scalar(other)
        return PairVector(s * self.x, s * self.y)

    def __truediv__(self, other: Any) -> PairVector:
        s = self._scalar(other)
        return PairVector(self.x / s, self.y / s)

    def __repr__(self) -> str:
        return f"PairVector({type(self.x).__name__}, {type(self.y).__name__})"


# ---------------------------------------------------------------------------------------------
# the interface


class Neighbours(abc.ABC):
    """The neighbour pairs (i sees j) a formula sums over; see :meth:`Geometry.neighbours`."""

    @property
    @abc.abstractmethod
    def offset(self) -> Vector:
        """``x_i - x_j`` per pair."""

    @property
    @abc.abstractmethod
    def distance(self) -> Any:
        """``|x_i - x_j|`` per pair."""

    @property
    @abc.abstractmethod
    def unit(self) -> Vector:
        """``(x_i - x_j) / |x_i - x_j|`` per pair; zero for coincident agents."""

    @property
    @abc.abstractmethod
    def previous_velocity(self) -> Vector:
        """The neighbour's velocity over the step before, ``v_j(t - 1)``, per pair."""

    @abc.abstractmethod
    def sum(self, values: Any) -> Any:
        """Sum pair values (scalars or vectors) over each agent's neighbours."""


class Geometry(abc.ABC):
    """What a term's formula reads, numeric or symbolic (see the module docstring)."""

    #: whether the quantities are casadi expressions
    symbolic: bool = False

    def __init__(self, term: str = "term") -> None:
        #: the name of the term being evaluated (for error messages)
        self.term = term

    @property
    @abc.abstractmethod
    def positions(self) -> Vector:
        """The focal agents' positions."""

    @property
    @abc.abstractmethod
    def previous_velocity(self) -> Vector:
        """The focal agents' velocity over the step before."""

    @abc.abstractmethod
    def herder_offset(self) -> Vector:
        """``x_i - H``: each focal agent's offset from the herder."""

    @abc.abstractmethod
    def centre(self) -> Vector:
        """The followers' centre of mass, per focal agent."""

    def local_centre(self, k: int) -> Vector:
        """The centre of mass of each agent's ``k`` nearest neighbours."""
        raise NoSymbolicForm(
            f"the term {self.term!r} uses the local centre of mass of the k nearest neighbours, "
            "which has no symbolic form (the nearest neighbours are a discrete choice)"
        )

    def furthest_follower(self) -> tuple[Any, Vector]:
        """``(distance, position)`` of the follower furthest from the centre of mass."""
        raise NoSymbolicForm(
            f"the term {self.term!r} uses the furthest follower, which this geometry lacks"
        )

    def rearmost_follower(self, goal: Sequence[float] | None = None) -> Vector:
        """The follower furthest back along the forward direction (towards ``goal``, or the
        group heading when ``goal`` is None)."""
        raise NoSymbolicForm(
            f"the term {self.term!r} uses the rearmost follower, which this geometry lacks"
        )

    def group_heading(self) -> Vector:
        """The unit of the followers' mean previous velocity (zero where they did not move)."""
        raise NoSymbolicForm(
            f"the term {self.term!r} uses the group heading, which this geometry lacks"
        )

    @abc.abstractmethod
    def neighbours(self, reach: float) -> Neighbours:
        """The neighbour pairs; the numpy evaluation searches those closer than ``reach``."""

    @abc.abstractmethod
    def nearest_moving(self, reach: float) -> tuple[Any, Vector]:
        """``(distance, heading)`` of each agent's nearest moving neighbour.

        The heading is the unit of the neighbour's previous velocity. Where no moving neighbour
        is closer than ``reach`` (numpy) or none is selected (symbolic), the distance is
        infinite (or very large) and the heading zero.
        """

    @abc.abstractmethod
    def norm(self, v: Vector) -> Any:
        """The length of ``v``."""

    @abc.abstractmethod
    def unit(self, v: Vector, scale: Any = None) -> Vector:
        """The direction of ``v`` (zero for a zero vector), times ``scale`` when given."""

    def dot(self, a: Vector, b: Vector) -> Any:
        """The scalar product of two vectors."""
        return a.x * b.x + a.y * b.y

    @abc.abstractmethod
    def vector(self, x: Any, y: Any) -> Vector:
        """The vector with components ``x`` and ``y`` (scalars of one shape)."""

    @abc.abstractmethod
    def gate(self, distance: Any, radius: Any, width: float) -> Any:
        """The weight of being inside the zone ``distance < radius`` (see :func:`zone_gate`)."""

    @abc.abstractmethod
    def maximum(self, a: Any, b: Any) -> Any:
        """Elementwise maximum."""

    @abc.abstractmethod
    def minimum(self, a: Any, b: Any) -> Any:
        """Elementwise minimum."""

    @abc.abstractmethod
    def sqrt(self, a: Any) -> Any:
        """Elementwise square root."""

    @abc.abstractmethod
    def exp(self, a: Any) -> Any:
        """Elementwise exponential."""

    @abc.abstractmethod
    def where(self, condition: Any, a: Any, b: Any) -> Any:
        """``a`` where ``condition`` holds, else ``b`` (elementwise)."""

    @property
    def scene(self) -> Scene:
        """The numpy :class:`Scene` (numpy evaluation only: a formula that reads it has no
        symbolic form)."""
        raise NoSymbolicForm(
            f"the term {self.term!r} reads the numpy scene, which has no symbolic form"
        )


class ArrayNeighbours(Neighbours):
    """The numpy neighbour pairs of a scene (closer than the search reach)."""

    def __init__(self, pairs: Pairs, scene: Scene, term: str) -> None:
        self.pairs = pairs
        self._scene = scene
        self._term = term

    @property
    def offset(self) -> ArrayVector:
        return ArrayVector(self.pairs.offset, self.pairs.distance)

    @property
    def distance(self) -> np.ndarray:
        return self.pairs.distance

    @property
    def unit(self) -> ArrayVector:
        return ArrayVector(self.pairs.unit_offsets())

    @property
    def previous_velocity(self) -> ArrayVector:
        velocity = self._scene.others.require("previous_velocity", self._term)
        return ArrayVector(velocity[self.pairs.batch, self.pairs.j])

    def sum(self, values: Any) -> Any:
        if isinstance(values, ArrayVector):
            return ArrayVector(self.pairs.sum_per_agent(values.array))
        if isinstance(values, float) and values == 1.0:
            return self.pairs.count_per_agent().astype(float)
        return self.pairs.sum_per_agent(np.broadcast_to(np.asarray(values, dtype=float), (len(self.pairs),)))


class ArrayGeometry(Geometry):
    """The numpy evaluation of a formula on a :class:`Scene`: arrays of shape (n_batch, n_agents).

    Parameters
    ----------
    scene : Scene
    term : str
        The name of the term being evaluated (named in errors about missing scene data).
    """

    symbolic = False

    def __init__(self, scene: Scene, term: str = "term") -> None:
        super().__init__(term)
        self._scene = scene
        # id of a neighbour search's distance array -> (its reach, the array)
        self._searched: dict[int, tuple[float, np.ndarray]] = {}

    @property
    def scene(self) -> Scene:
        return self._scene

    @property
    def positions(self) -> ArrayVector:
        return ArrayVector(self._scene.positions)

    @property
    def previous_velocity(self) -> ArrayVector:
        return ArrayVector(self._scene.require("previous_velocity", self.term))

    def herder_offset(self) -> ArrayVector:
        herder = self._scene.require("herder", self.term)
        return ArrayVector(self._scene.positions - herder[:, None, :])

    def centre(self) -> ArrayVector:
        return ArrayVector(self._scene.others.centre()[:, None, :])

    def local_centre(self, k: int) -> ArrayVector:
        scene = self._scene
        positions = scene.positions
        k = min(int(k), positions.shape[1] - 1)
        if k < 1:
            return ArrayVector(positions)  # no neighbour: the agent is its own centre, no pull
        others = scene.others
        if others is not scene:  # a delayed view: the others' earlier positions, dense
            return ArrayVector(_local_centre_with_gaps(positions, others.present, k, others.positions))
        if scene.all_present:
            idx = nearest_neighbours(positions, k, method=scene.neighbour_method)
            b = np.arange(positions.shape[0])[:, None, None]
            return ArrayVector(positions[b, idx].mean(axis=2))
        return ArrayVector(_local_centre_with_gaps(positions, scene.present, k))

    def furthest_follower(self) -> tuple[np.ndarray, ArrayVector]:
        distance, position = self._scene.others.furthest_follower()
        return distance[:, None], ArrayVector(position[:, None, :])

    def rearmost_follower(self, goal: Sequence[float] | None = None) -> ArrayVector:
        return ArrayVector(self._scene.others.rearmost_follower(goal)[:, None, :])

    def group_heading(self) -> ArrayVector:
        return ArrayVector(self._scene.others.group_heading()[:, None, :])

    def neighbours(self, reach: float) -> ArrayNeighbours:
        pairs = self._scene.pairs(float(reach))
        self._searched[id(pairs.distance)] = (pairs.radius, pairs.distance)
        return ArrayNeighbours(pairs, self._scene, self.term)

    def nearest_moving(self, reach: float) -> tuple[np.ndarray, ArrayVector]:
        scene = self._scene
        others = scene.others
        velocity = others.require("previous_velocity", self.term)
        moving = others.moving
        pairs = scene.pairs(float(reach))
        eligible = moving[pairs.batch, pairs.j] if moving is not None else None
        nearest = pairs.nearest(eligible)
        b, i = np.nonzero(nearest >= 0)
        j = nearest[b, i]
        positions = scene.positions
        heading = np.zeros(positions.shape)
        heading[b, i] = unit_vectors(velocity[b, j])
        distance = np.full(positions.shape[:2], np.inf)
        distance[b, i] = np.linalg.norm(positions[b, i] - others.positions[b, j], axis=-1)
        return distance, ArrayVector(heading)

    def norm(self, v: Vector) -> np.ndarray:
        v = _as_array_vector(v)
        if v.norm is None:
            v.norm = np.sqrt(np.einsum("...k,...k->...", v.array, v.array))
        return v.norm

    def unit(self, v: Vector, scale: Any = None) -> ArrayVector:
        v = _as_array_vector(v)
        direction = unit_vectors(v.array, v.norm)
        if scale is None:
            return ArrayVector(direction)
        return ArrayVector(ArrayVector._scalar(scale) * direction)

    def gate(self, distance: Any, radius: Any, width: float) -> Any:
        radius, width = float(radius), float(width)
        if width == 0.0:
            searched = self._searched.get(id(distance))
            if searched is not None and searched[1] is distance and radius >= searched[0]:
                return 1.0  # a hard zone that holds every pair of the search: no weights needed
        return zone_gate(distance, radius, width)

    def vector(self, x: Any, y: Any) -> ArrayVector:
        x, y = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
        return ArrayVector(np.stack([x, y], axis=-1))

    def maximum(self, a: Any, b: Any) -> Any:
        return np.maximum(a, b)

    def minimum(self, a: Any, b: Any) -> Any:
        return np.minimum(a, b)

    def sqrt(self, a: Any) -> Any:
        return np.sqrt(a)

    def exp(self, a: Any) -> Any:
        return np.exp(a)

    def where(self, condition: Any, a: Any, b: Any) -> Any:
        return np.where(condition, a, b)

    def finish(self, feature: Any, requires_herder: bool = False) -> FloatArray:
        """A formula's value as the term's feature array (n_batch, n_agents, 2).

        NaN for absent focal agents (and, for a term that needs the herder, where the herder is
        missing), so that missing data is never read as "no force".
        """
        scene = self._scene
        array = feature.array if isinstance(feature, ArrayVector) else np.asarray(feature, dtype=float)
        if array.shape != scene.positions.shape:
            return array  # ForceTerm.__call__ names the term and the shapes
        if not scene.all_present:
            array = np.where(scene.present[..., None], array, np.nan)
        if requires_herder and scene.herder is not None:
            missing = ~np.isfinite(scene.herder).all(axis=1)
            if missing.any():
                array = np.array(array, dtype=float)
                array[missing] = np.nan
        return array


def _as_array_vector(v: Any) -> ArrayVector:
    if isinstance(v, ArrayVector):
        return v
    raise TypeError(f"expected a vector of this geometry, got {type(v).__name__}")


def _local_centre_with_gaps(
    positions: FloatArray, present: np.ndarray, k: int, others: FloatArray | None = None
) -> FloatArray:
    """Mean position of each agent's k nearest present neighbours (fewer if fewer are present).

    Dense search; used when some agents are absent (tracking gaps), so groups are small, and for
    delayed terms (``others``: the neighbours' positions at another frame, ``present`` theirs).
    An agent with no present neighbour is its own centre (no pull).
    """
    n_agents = positions.shape[1]
    filled = np.where(present[..., None], positions if others is None else others, 0.0)
    focal = filled if others is None else positions
    diff = focal[:, :, None, :] - filled[:, None, :, :]
    d2 = np.einsum("bijk,bijk->bij", diff, diff)
    usable = present[:, None, :] & ~np.eye(n_agents, dtype=bool)[None]
    d2 = np.where(usable, d2, np.inf)
    order = np.argsort(d2, axis=2, kind="stable")[:, :, :k]
    chosen = np.take_along_axis(usable, order, axis=2)  # (B, N, k): a real neighbour?
    b = np.arange(positions.shape[0])[:, None, None]
    picked = np.where(chosen[..., None], filled[b, order], 0.0)
    count = chosen.sum(axis=2)
    centre = np.full(positions.shape, np.nan)
    np.divide(picked.sum(axis=2), count[..., None], out=centre, where=count[..., None] > 0)
    return np.where(count[..., None] > 0, centre, positions)


__all__ = [
    "ArrayGeometry",
    "ArrayNeighbours",
    "ArrayVector",
    "Geometry",
    "History",
    "Neighbours",
    "NoSymbolicForm",
    "PairVector",
    "Scene",
    "Vector",
    "centre_of_present",
    "smootherstep",
    "zone_gate",
]
