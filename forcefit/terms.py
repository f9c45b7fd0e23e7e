"""Typed force terms: each one a named, parametrised feature of the scene around every agent.

A :class:`ForceTerm` maps a :class:`Scene` (the followers' positions and previous velocities at a
batch of moments, and the herder's position if there is one) to one 2-vector per agent per moment,
an array of shape (n_batch, n_agents, 2). A force model is a non-negative combination of such
features (thesis eq. 4.5). All built-in features are normalised as in the thesis: unit vectors, or
means of unit vectors, and exactly zero where their zone is empty.

The built-ins and their defaults, in body lengths (thesis section 4.3, and Strömbom et al. 2014
for the sheep):

============================  ======================  ==========================================
term                          default name            feature
============================  ======================  ==========================================
:class:`Inertia`              ``inertia``             heading of the previous velocity
:class:`HerderRepulsion`      ``herder_repulsion``    unit(x_i - H) within ``radius`` (eq. 4.1)
:class:`NeighbourRepulsion`   ``repulsion``           mean unit vector away from neighbours
                                                      within ``radius`` (eq. 4.2)
:class:`NeighbourAttraction`  ``attraction``          mean unit vector towards neighbours in
                                                      [inner, outer) (eq. 4.3)
:class:`Synchronisation`      ``synchronisation``     previous heading of the nearest moving
                                                      neighbour within ``radius``
:class:`CentreAttraction`     ``centre_attraction``   unit(COM - x_i), COM of the followers
                                                      (eqs. 4.4, 2.1)
:class:`StrombomRepulsion`    ``repulsion``           unit of the summed unit vectors away from
                                                      sheep within r_a (eq. 2.2)
:class:`DogRepulsion`         ``dog_repulsion``       unit(x_i - S) within r_s (eq. 2.3)
============================  ======================  ==========================================

Zones are half-open: a neighbour at distance d is in the zone [inner, outer) when
``inner <= d < outer``. The herder is never a neighbour: neighbour terms and the centre of mass
see the followers only.

A new species' term is a subclass that implements :meth:`ForceTerm.compute`, or a plain function
of the scene turned into a term class by :func:`force_term`::

    import numpy as np
    from forcefit.terms import force_term, unit_vectors

    @force_term(radius_params=("distance",))
    def wall(scene, centre=(0.0, 0.0), arena_radius=20.0, distance=3.0):
        '''Push away from the wall of a circular arena when closer than ``distance`` to it.'''
        offset = scene.positions - np.asarray(centre)
        r = np.linalg.norm(offset, axis=-1, keepdims=True)
        near = (arena_radius - r) < distance
        return np.where(near, -unit_vectors(offset), 0.0)

    term = wall(arena_radius=25.0)        # a ForceTerm named "wall"
"""

from __future__ import annotations

import abc
import inspect
import math
from collections.abc import Callable, Sequence
from typing import Any, ClassVar

import numpy as np

from forcefit._typing import AgentMask, AgentVectors, BatchVectors, FloatArray
from forcefit.neighbours import Method, Pairs, find_pairs, nearest_neighbours, unit_vectors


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
        time unit: features use only its direction). Needed by :class:`Inertia` and
        :class:`Synchronisation`.
    herder : ndarray of shape (n_batch, 2), optional
        The herder's position (a stallion, a dog). Needed by :class:`HerderRepulsion`.
    moving : ndarray of bool, shape (n_batch, n_agents), optional
        Which followers count as moving (for :class:`Synchronisation`). Defaults to a non-zero
        ``previous_velocity``.
    neighbour_method : {"auto", "dense", "tree"}
        Strategy of the neighbour search (:func:`forcefit.neighbours.find_pairs`).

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

    __slots__ = ("positions", "previous_velocity", "herder", "_moving", "neighbour_method", "_cache")

    def __init__(
        self,
        positions: AgentVectors,
        previous_velocity: AgentVectors | None = None,
        herder: BatchVectors | None = None,
        moving: AgentMask | None = None,
        *,
        neighbour_method: Method = "auto",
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
        self.positions = positions
        self.previous_velocity = previous_velocity
        self.herder = herder
        self._moving = moving
        self.neighbour_method = neighbour_method
        self._cache: dict[str, Any] = {}

    @property
    def shape(self) -> tuple[int, int]:
        """(n_batch, n_agents)."""
        return self.positions.shape[0], self.positions.shape[1]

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
        """Directed neighbour pairs closer than ``radius`` (cached; a larger search is reused)."""
        cached: Pairs | None = self._cache.get("pairs")
        if cached is not None and radius <= cached.radius:
            return cached.within(radius)
        pairs = find_pairs(self.positions, radius, method=self.neighbour_method)
        self._cache["pairs"] = pairs
        return pairs

    def prepare_neighbours(self, radius: float) -> None:
        """Search neighbours once up to ``radius`` so that every term reuses the same search."""
        if radius > 0 and math.isfinite(radius):
            self.pairs(radius)

    def centre(self) -> BatchVectors:
        """Centre of mass of the present followers, shape (n_batch, 2); NaN where none is present."""
        if "centre" not in self._cache and self.all_present:
            self._cache["centre"] = self.positions.mean(axis=1)
        if "centre" not in self._cache:
            present = self.present
            count = present.sum(axis=1)
            total = np.where(present[..., None], self.positions, 0.0).sum(axis=1)
            centre = np.full((self.positions.shape[0], 2), np.nan)
            np.divide(total, count[:, None], out=centre, where=count[:, None] > 0)
            self._cache["centre"] = centre
        return self._cache["centre"]

    def require(self, what: str, by: str) -> np.ndarray:
        """Return the attribute ``what``, or raise naming the term ``by`` that needs it."""
        value = getattr(self, what)
        if value is None:
            raise ValueError(f"the term {by!r} needs the scene's {what}, which was not given")
        return value


def _positive(value: Any, what: str, *, allow_inf: bool = False, allow_zero: bool = False) -> None:
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be a number, got {value!r}") from None
    if math.isnan(number) or (math.isinf(number) and not allow_inf):
        raise ValueError(f"{what} must be a finite number, got {value!r}")
    if number < 0 or (number == 0 and not allow_zero):
        bound = "non-negative" if allow_zero else "positive"
        raise ValueError(f"{what} must be {bound}, got {value!r}")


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
    (:mod:`forcefit.nonlinear` uses the same formula).
    """
    distance = np.asarray(distance, dtype=float)
    radius = float(radius)
    if width == 0.0:
        with np.errstate(invalid="ignore"):
            return (distance < radius).astype(float)
    if math.isinf(radius):
        return np.ones_like(distance)
    return smootherstep((radius + 0.5 * width - distance) / width)


def _gated_mean(total: np.ndarray, weight_sum: np.ndarray) -> np.ndarray:
    """``total / max(1, sum of weights)``: the plain mean for hard zones, continuous for soft."""
    return total / np.maximum(weight_sum, 1.0)[..., None]


class ForceTerm(abc.ABC):
    """A named feature of the scene: one 2-vector per agent per moment.

    Subclasses set :attr:`default_name`, store their constructor arguments unchanged as
    attributes of the same name (the scikit-learn convention, so that a library of terms can be
    cloned and searched over), check them in :meth:`_validate`, and implement :meth:`compute`.

    Class attributes
    ----------------
    default_name : str
        Name used when the constructor's ``name`` is not given.
    requires_herder : bool
        The term needs ``scene.herder``.
    min_agents : int
        Smallest number of followers the term makes sense for (2 for neighbour terms).
    radius_params : tuple of str
        Names of the parameters that are zone radii (fitted by :mod:`forcefit.nonlinear`).
    """

    default_name: ClassVar[str] = "term"
    requires_herder: ClassVar[bool] = False
    min_agents: ClassVar[int] = 1
    radius_params: ClassVar[tuple[str, ...]] = ()

    name: str

    # -- parameters ---------------------------------------------------------------------------
    @classmethod
    def _param_names(cls) -> list[str]:
        signature = inspect.signature(cls.__init__)
        names = []
        for p in signature.parameters.values():
            if p.name == "self":
                continue
            if p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD):
                raise TypeError(f"{cls.__name__}.__init__ must list its parameters explicitly")
            names.append(p.name)
        return names

    def get_params(self, deep: bool = True) -> dict[str, Any]:
        """The constructor arguments, by name (scikit-learn's convention)."""
        return {name: getattr(self, name) for name in self._param_names()}

    def set_params(self, **params: Any) -> ForceTerm:
        """Set constructor arguments by name and check them again; returns ``self``."""
        valid = self._param_names()
        old = self.get_params()
        for key, value in params.items():
            if key not in valid:
                raise ValueError(
                    f"invalid parameter {key!r} for term {self.name!r} "
                    f"({type(self).__name__}); valid parameters: {sorted(valid)}"
                )
            setattr(self, key, value)
        try:
            if "name" in params:
                self._init_name(params["name"])
            self._validate()
        except ValueError:
            for key, value in old.items():
                setattr(self, key, value)
            raise
        return self

    @property
    def parameters(self) -> dict[str, Any]:
        """The term's own parameters (radii and options), without its name."""
        return {k: v for k, v in self.get_params().items() if k != "name"}

    @property
    def interaction_radius(self) -> float:
        """Largest neighbour distance the term looks at (0 when it needs no neighbour search)."""
        return 0.0

    def _init_name(self, name: str | None) -> None:
        if name is not None and (not isinstance(name, str) or not name.isidentifier()):
            raise ValueError(f"name must be a Python identifier string, got {name!r}")
        self.name = name if name is not None else self.default_name

    def _validate(self) -> None:  # noqa: B027 - optional hook, not abstract
        """Check the parameters; raise ValueError naming the one that is wrong."""

    # -- evaluation ---------------------------------------------------------------------------
    @abc.abstractmethod
    def compute(self, scene: Scene) -> FloatArray:
        """Return the feature, an array of shape (n_batch, n_agents, 2)."""

    def __call__(self, scene: Scene) -> FloatArray:
        """Evaluate the term on ``scene`` after checking that it has what the term needs."""
        if not isinstance(scene, Scene):
            raise TypeError(f"expected a forcefit.terms.Scene, got {type(scene).__name__}")
        if self.requires_herder:
            scene.require("herder", self.name)
        n_agents = scene.shape[1]
        if n_agents < self.min_agents:
            raise ValueError(
                f"the term {self.name!r} needs at least {self.min_agents} followers, "
                f"the scene has {n_agents}"
            )
        feature = np.asarray(self.compute(scene), dtype=float)
        expected = scene.positions.shape
        if feature.shape != expected:
            raise ValueError(
                f"the term {self.name!r} returned shape {feature.shape}, expected {expected}"
            )
        return feature

    def describe(self) -> dict[str, Any]:
        """Name, class, parameters and one-line summary, for listings."""
        doc = inspect.getdoc(self) or ""
        return {
            "name": self.name,
            "class": type(self).__name__,
            "parameters": self.parameters,
            "requires_herder": self.requires_herder,
            "summary": doc.splitlines()[0] if doc else "",
        }

    # -- dunder ---------------------------------------------------------------------------------
    def __repr__(self) -> str:
        params = self.get_params()
        shown = [f"{k}={v!r}" for k, v in params.items() if not (k == "name" and v == self.default_name)]
        return f"{type(self).__name__}({', '.join(shown)})"

    def __eq__(self, other: object) -> bool:
        return type(self) is type(other) and self.get_params() == other.get_params()  # type: ignore[union-attr]

    def __hash__(self) -> int:
        # equal terms must hash equal: 4 == 4.0 == np.float64(4.0), so hash the names only
        return hash((type(self).__name__, tuple(sorted(self.get_params()))))


def _finite_or_nan(feature: FloatArray, scene: Scene) -> FloatArray:
    """NaN for absent focal agents, so missing data is never read as "no force"."""
    if scene.all_present:
        return feature
    return np.where(scene.present[..., None], feature, np.nan)


class Inertia(ForceTerm):
    """Heading of the agent's previous velocity: the pull to keep going the way it went.

    ``unit(v(t-1))``; zero for an agent that did not move.
    """

    default_name = "inertia"

    def __init__(self, *, name: str | None = None) -> None:
        self._init_name(name)

    def compute(self, scene: Scene) -> FloatArray:
        velocity = scene.require("previous_velocity", self.name)
        return _finite_or_nan(unit_vectors(velocity), scene)


class HerderRepulsion(ForceTerm):
    """Away from the herder while it is closer than ``radius`` (thesis eq. 4.1, normalised).

    ``unit(x_i - H)`` when ``|x_i - H| < radius``, else zero. ``radius=inf`` makes the herder
    felt everywhere.

    Parameters
    ----------
    radius : float, default 9.0
        Herder detection distance (9 BL for the Garrano mares).
    width : float, default 0.0
        Width of a smooth zone edge (:func:`zone_gate`); 0 is the thesis's hard edge.
    """

    default_name = "herder_repulsion"
    requires_herder = True
    radius_params = ("radius",)

    def __init__(self, radius: float = 9.0, width: float = 0.0, *, name: str | None = None) -> None:
        self.radius = radius
        self.width = width
        self._init_name(name)
        self._validate()

    def _validate(self) -> None:
        _positive(self.radius, f"{type(self).__name__} radius", allow_inf=True)
        _positive(self.width, f"{type(self).__name__} width", allow_zero=True)

    def compute(self, scene: Scene) -> FloatArray:
        herder = scene.require("herder", self.name)
        offset = scene.positions - herder[:, None, :]
        distance = np.sqrt(np.einsum("bnk,bnk->bn", offset, offset))
        weight = zone_gate(distance, float(self.radius), float(self.width))
        feature = weight[..., None] * unit_vectors(offset, distance)
        missing = ~np.isfinite(distance)
        if missing.any():
            feature[missing] = np.nan
        return feature


class DogRepulsion(HerderRepulsion):
    """Strömbom's repulsion from the dog within r_s (thesis eq. 2.3, normalised: R̂^S).

    Parameters
    ----------
    radius : float, default 65.0
        r_s, the distance at which a sheep notices the dog.
    """

    default_name = "dog_repulsion"

    def __init__(self, radius: float = 65.0, *, name: str | None = None) -> None:
        super().__init__(radius, name=name)


class NeighbourRepulsion(ForceTerm):
    """Away from the neighbours closer than ``radius`` (thesis eq. 4.2).

    The mean over the n_rep neighbours in the zone of ``unit(x_i - x_j)``; zero when the zone is
    empty. With ``normalise="unit"`` the sum is scaled to a unit vector instead (Strömbom's
    R̂^A, eq. 2.2); both point the same way. With a soft edge (``width > 0``) each neighbour
    counts with its :func:`zone_gate` weight g_j and the mean is ``sum g_j u_j / max(1, sum g_j)``,
    which equals the plain mean for hard edges and is continuous as neighbours enter the zone.

    Parameters
    ----------
    radius : float, default 4.0
        Radius of the repulsion zone (4 BL for the mares).
    normalise : {"mean", "unit"}, default "mean"
    width : float, default 0.0
        Width of a smooth zone edge; 0 is the thesis's hard edge.
    """

    default_name = "repulsion"
    min_agents = 2
    radius_params = ("radius",)

    def __init__(
        self, radius: float = 4.0, normalise: str = "mean", width: float = 0.0, *, name: str | None = None
    ) -> None:
        self.radius = radius
        self.normalise = normalise
        self.width = width
        self._init_name(name)
        self._validate()

    def _validate(self) -> None:
        _positive(self.radius, f"{type(self).__name__} radius")
        _positive(self.width, f"{type(self).__name__} width", allow_zero=True)
        if self.normalise not in ("mean", "unit"):
            raise ValueError(f"normalise must be 'mean' or 'unit', got {self.normalise!r}")

    @property
    def interaction_radius(self) -> float:
        return float(self.radius) + 0.5 * float(self.width)

    def compute(self, scene: Scene) -> FloatArray:
        pairs = scene.pairs(self.interaction_radius)
        units = pairs.unit_offsets()
        if float(self.width) > 0:
            weight = zone_gate(pairs.distance, float(self.radius), float(self.width))
            total = pairs.sum_per_agent(units * weight[:, None])
            count = pairs.sum_per_agent(weight)
        else:
            total = pairs.sum_per_agent(units)
            count = pairs.count_per_agent().astype(float)
        if self.normalise == "unit":
            # a soft edge fades the unit vector in: min(1, sum of weights)
            feature = unit_vectors(total) * np.minimum(count, 1.0)[..., None]
        else:
            feature = _gated_mean(total, count)
        return _finite_or_nan(feature, scene)


class StrombomRepulsion(NeighbourRepulsion):
    """Strömbom's short-range repulsion between sheep (thesis eq. 2.2, as R̂^A in eq. 2.5).

    The sum of ``unit(x_i - x_j)`` over the sheep closer than r_a, scaled to a unit vector.

    Parameters
    ----------
    radius : float, default 2.0
        r_a, the interaction distance between sheep.
    """

    def __init__(self, radius: float = 2.0, *, name: str | None = None) -> None:
        super().__init__(radius, "unit", name=name)


class NeighbourAttraction(ForceTerm):
    """Towards the neighbours at distance in [inner, outer) (thesis eq. 4.3).

    The mean over the n_att neighbours in the zone of ``unit(x_j - x_i)``; zero when it is empty.
    With soft edges a neighbour's weight is ``(1 - g(d; inner)) g(d; outer)`` (:func:`zone_gate`)
    and the mean is taken as for :class:`NeighbourRepulsion`.

    Parameters
    ----------
    inner : float, default 4.0
        Inner edge of the attraction zone (the repulsion radius, 4 BL for the mares).
    outer : float, default 7.0
        Outer edge (7 BL for the mares).
    width : float, default 0.0
        Width of smooth zone edges; 0 is the thesis's hard edges.
    """

    default_name = "attraction"
    min_agents = 2
    radius_params = ("inner", "outer")

    def __init__(
        self, inner: float = 4.0, outer: float = 7.0, width: float = 0.0, *, name: str | None = None
    ) -> None:
        self.inner = inner
        self.outer = outer
        self.width = width
        self._init_name(name)
        self._validate()

    def _validate(self) -> None:
        _positive(self.inner, "NeighbourAttraction inner", allow_zero=True)
        _positive(self.outer, "NeighbourAttraction outer")
        _positive(self.width, "NeighbourAttraction width", allow_zero=True)
        if not float(self.inner) < float(self.outer):
            raise ValueError(
                f"NeighbourAttraction needs inner < outer, got inner={self.inner}, outer={self.outer}"
            )

    @property
    def interaction_radius(self) -> float:
        return float(self.outer) + 0.5 * float(self.width)

    def compute(self, scene: Scene) -> FloatArray:
        inner, outer, width = float(self.inner), float(self.outer), float(self.width)
        if width > 0:
            pairs = scene.pairs(self.interaction_radius)
            weight = zone_gate(pairs.distance, outer, width)
            if inner > 0:
                weight = weight * (1.0 - zone_gate(pairs.distance, inner, width))
            total = -pairs.sum_per_agent(pairs.unit_offsets() * weight[:, None])
            count = pairs.sum_per_agent(weight)
        else:
            pairs = scene.pairs(outer).within(outer, inner)
            total = -pairs.sum_per_agent(pairs.unit_offsets())
            count = pairs.count_per_agent().astype(float)
        return _finite_or_nan(_gated_mean(total, count), scene)


class Synchronisation(ForceTerm):
    """The previous heading of the nearest moving neighbour closer than ``radius``.

    The thesis's synchronisation: each mare matches the direction of its nearest moving
    conspecific within the region of synchronisation. The neighbour's heading is taken over the
    previous step (like :class:`Inertia`), so the model stays causal and can be rolled forward.
    Zero when no moving neighbour is in the zone; with a soft edge the heading is weighted by the
    neighbour's :func:`zone_gate` weight.

    Parameters
    ----------
    radius : float, default 10.0
        Radius of the region of synchronisation (10 BL for the mares).
    width : float, default 0.0
        Width of a smooth zone edge; 0 is the thesis's hard edge.
    """

    default_name = "synchronisation"
    min_agents = 2
    radius_params = ("radius",)

    def __init__(self, radius: float = 10.0, width: float = 0.0, *, name: str | None = None) -> None:
        self.radius = radius
        self.width = width
        self._init_name(name)
        self._validate()

    def _validate(self) -> None:
        _positive(self.radius, "Synchronisation radius")
        _positive(self.width, "Synchronisation width", allow_zero=True)

    @property
    def interaction_radius(self) -> float:
        return float(self.radius) + 0.5 * float(self.width)

    def compute(self, scene: Scene) -> FloatArray:
        velocity = scene.require("previous_velocity", self.name)
        moving = scene.moving
        pairs = scene.pairs(self.interaction_radius)
        eligible = moving[pairs.batch, pairs.j] if moving is not None else None
        nearest = pairs.nearest(eligible)
        b, i = np.nonzero(nearest >= 0)
        j = nearest[b, i]
        feature = np.zeros(scene.positions.shape)
        heading = unit_vectors(velocity[b, j])
        if float(self.width) > 0:
            d = np.linalg.norm(scene.positions[b, i] - scene.positions[b, j], axis=-1)
            heading = heading * zone_gate(d, float(self.radius), float(self.width))[:, None]
        feature[b, i] = heading
        return _finite_or_nan(feature, scene)


class CentreAttraction(ForceTerm):
    """Towards the centre of mass of the followers (thesis eqs. 2.1 and 4.4, normalised).

    ``unit(COM - x_i)``, the herder excluded from the centre. With ``n_neighbours=k`` the centre
    is the local centre of mass of the agent's k nearest neighbours (Strömbom's n), itself
    excluded.

    Parameters
    ----------
    n_neighbours : int or None, default None
        None for the global centre of mass.
    """

    default_name = "centre_attraction"

    def __init__(self, n_neighbours: int | None = None, *, name: str | None = None) -> None:
        self.n_neighbours = n_neighbours
        self._init_name(name)
        self._validate()

    def _validate(self) -> None:
        k = self.n_neighbours
        if k is not None and not (isinstance(k, int | np.integer) and not isinstance(k, bool) and k >= 1):
            raise ValueError(f"n_neighbours must be None or a positive integer, got {k!r}")

    def compute(self, scene: Scene) -> FloatArray:
        positions = scene.positions
        if self.n_neighbours is None:
            centre = scene.centre()[:, None, :]
        else:
            n_agents = positions.shape[1]
            k = min(int(self.n_neighbours), n_agents - 1)
            if k < 1:
                return _finite_or_nan(np.zeros(positions.shape), scene)
            if scene.all_present:
                idx = nearest_neighbours(positions, k, method=scene.neighbour_method)
                b = np.arange(positions.shape[0])[:, None, None]
                centre = positions[b, idx].mean(axis=2)
            else:
                centre = _local_centre_with_gaps(positions, scene.present, k)
        return _finite_or_nan(unit_vectors(centre - positions), scene)


def _local_centre_with_gaps(positions: FloatArray, present: np.ndarray, k: int) -> FloatArray:
    """Mean position of each agent's k nearest present neighbours (fewer if fewer are present).

    Dense search; used when some agents are absent (tracking gaps), so groups are small.
    """
    n_agents = positions.shape[1]
    filled = np.where(present[..., None], positions, 0.0)
    diff = filled[:, :, None, :] - filled[:, None, :, :]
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
    # an agent with no present neighbour has no local centre: no pull
    return np.where(count[..., None] > 0, centre, positions)


# ---------------------------------------------------------------------------------------------
# terms from functions


class FunctionTerm(ForceTerm):
    """Base of the term classes made by :func:`force_term` from a function of the scene."""

    _function: ClassVar[Callable[..., np.ndarray]]

    def compute(self, scene: Scene) -> FloatArray:
        feature = type(self)._function(scene, **self.parameters)
        return np.asarray(feature, dtype=float)


def force_term(
    function: Callable[..., np.ndarray] | None = None,
    *,
    name: str | None = None,
    requires_herder: bool = False,
    min_agents: int = 1,
    radius_params: Sequence[str] = (),
    interaction_radius: str | None = None,
) -> Any:
    """Make a :class:`ForceTerm` class from a function ``f(scene, **params) -> (n_batch, n_agents, 2)``.

    The function's keyword parameters (after ``scene``) become the term's parameters, with their
    defaults. Use it bare (``@force_term``) or with options (``@force_term(name="wall")``). The
    decorated name is the class: call it to make a term, ``wall(arena_radius=25.0)``.

    Parameters
    ----------
    name : str, optional
        Default term name; the function's name when not given.
    requires_herder : bool
        The function reads ``scene.herder``.
    min_agents : int
        Smallest number of followers the term needs.
    radius_params : sequence of str
        Parameters that are radii: they must be positive, and :mod:`forcefit.nonlinear` may fit them.
    interaction_radius : str, optional
        Name of the parameter that bounds the neighbour search (if the function uses
        ``scene.pairs``), so the library can search once for all terms.
    """

    def build(func: Callable[..., np.ndarray]) -> type[FunctionTerm]:
        signature = inspect.signature(func)
        params = list(signature.parameters.values())
        if not params:
            raise TypeError(f"{func.__name__} must take the scene as its first argument")
        own = params[1:]
        for p in own:
            if p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD):
                raise TypeError(f"{func.__name__}: *args and **kwargs cannot be term parameters")
            if p.default is inspect.Parameter.empty:
                raise TypeError(f"{func.__name__}: parameter {p.name!r} needs a default value")
            if p.name == "name":
                raise TypeError(f"{func.__name__}: 'name' is reserved for the term's name")
        for r in radius_params:
            if r not in {p.name for p in own}:
                raise TypeError(f"{func.__name__}: radius parameter {r!r} is not a parameter")
        defaults = {p.name: p.default for p in own}
        default_name = name or func.__name__

        def __init__(self: FunctionTerm, **kwargs: Any) -> None:
            term_name = kwargs.pop("name", None)
            unknown = set(kwargs) - set(defaults)
            if unknown:
                raise TypeError(
                    f"{default_name}() got unexpected parameters {sorted(unknown)}; "
                    f"its parameters are {sorted(defaults)}"
                )
            for key, default in defaults.items():
                setattr(self, key, kwargs.get(key, default))
            self._init_name(term_name)
            self._validate()

        def _validate(self: FunctionTerm) -> None:
            for r in radius_params:
                _positive(getattr(self, r), f"{default_name} {r}")

        def _interaction_radius(self: FunctionTerm) -> float:
            return float(getattr(self, interaction_radius)) if interaction_radius else 0.0

        self_param = inspect.Parameter("self", inspect.Parameter.POSITIONAL_OR_KEYWORD)
        kw = [p.replace(kind=inspect.Parameter.KEYWORD_ONLY) for p in own]
        name_param = inspect.Parameter("name", inspect.Parameter.KEYWORD_ONLY, default=None)
        __init__.__signature__ = inspect.Signature([self_param, *kw, name_param])  # type: ignore[attr-defined]
        namespace = {
            "__init__": __init__,
            "_validate": _validate,
            "interaction_radius": property(_interaction_radius),
            "_function": staticmethod(func),
            "default_name": default_name,
            "requires_herder": requires_herder,
            "min_agents": min_agents,
            "radius_params": tuple(radius_params),
            "__doc__": func.__doc__,
            "__module__": func.__module__,
            "__qualname__": func.__qualname__,
        }
        return type(func.__name__, (FunctionTerm,), namespace)

    if function is not None:
        return build(function)
    return build


#: the built-in term classes, by class name (for the CLI and for parsing)
BUILTIN_TERMS: dict[str, type[ForceTerm]] = {
    cls.__name__: cls
    for cls in (
        Inertia,
        HerderRepulsion,
        NeighbourRepulsion,
        NeighbourAttraction,
        Synchronisation,
        CentreAttraction,
        StrombomRepulsion,
        DogRepulsion,
    )
}

__all__ = [
    "BUILTIN_TERMS",
    "CentreAttraction",
    "DogRepulsion",
    "ForceTerm",
    "FunctionTerm",
    "HerderRepulsion",
    "Inertia",
    "NeighbourAttraction",
    "NeighbourRepulsion",
    "Scene",
    "StrombomRepulsion",
    "Synchronisation",
    "force_term",
    "smootherstep",
    "unit_vectors",
    "zone_gate",
]
