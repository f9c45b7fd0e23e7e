"""Typed force terms: each one a named, parametrised feature of the scene around every agent.

A :class:`ForceTerm` maps the scene (the followers' positions and previous velocities at a batch
of moments, and the herder's position if there is one) to one 2-vector per agent per moment, an
array of shape (n_batch, n_agents, 2). A force model is a non-negative combination of such
features (thesis eq. 4.5). All built-in features are normalised as in the thesis: unit vectors, or
means of unit vectors, and exactly zero where their zone is empty.

Each term states its formula once, in :meth:`ForceTerm.forces`, on the geometry interface of
:mod:`forcefit.geometry`. The same formula builds design matrices and rollouts with numpy and,
with casadi expressions, the radius fit and trajectory matching of :mod:`forcefit.nonlinear`.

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

Walls of an arena are terms too (:mod:`forcefit.arena`).

Reaction delays. Every built-in term that reads other agents (neighbours, the centre of mass, the
herder) takes ``delay`` (integer frames, default 0): with ``delay = d`` it reads the neighbours'
positions, previous headings and moving flags and the herder's position ``d`` frames earlier
(later for ``d < 0``: a simulator that moves the herder first makes the followers answer the
herder of the next frame), while the focal animal's own state stays at its frame. ``delay=0`` is
the undelayed feature, bit for bit. The earlier states come from the scene's
:class:`~forcefit.geometry.History` (:meth:`forcefit.library.ForceLibrary.design` gives every
instance's); rows without them, near an instance's edges, have NaN features and are not fitted.
:mod:`forcefit.delays` estimates the delays from data. A delayed term has no symbolic form (the
casadi geometries hold one moment): :mod:`forcefit.nonlinear` holds its radii.

Zones are half-open: a neighbour at distance d is in the zone [inner, outer) when
``inner <= d < outer``. The herder is never a neighbour: neighbour terms and the centre of mass
see the followers only.

A new species' term is a plain function of the geometry ``g`` and its parameters, turned into a
term class by :func:`force_term`; its radius parameters are fitted by
:func:`forcefit.nonlinear.fit_radii` like the built-ins'::

    from forcefit.terms import force_term

    @force_term(radius_params=("distance",))
    def wall(g, arena_radius=20.0, distance=3.0, width=1.0):
        '''Push towards the centre of a circular arena when closer than ``distance`` to its wall.'''
        to_wall = arena_radius - g.norm(g.positions)
        return -g.unit(g.positions, scale=g.gate(to_wall, distance, width))

    term = wall(arena_radius=25.0)        # a ForceTerm named "wall"

A subclass implements :meth:`ForceTerm.forces` the same way, or, for a feature that only numpy
can compute, :meth:`ForceTerm.compute` on the :class:`~forcefit.geometry.Scene` (such a term has
no symbolic form: the radius fit holds its radii, trajectory matching cannot roll it).
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Mapping, Sequence
from types import SimpleNamespace
from typing import Any, ClassVar

import numpy as np

from forcefit._typing import FloatArray
from forcefit.geometry import (
    ArrayGeometry,
    Geometry,
    NoSymbolicForm,
    Scene,
    Vector,
    smootherstep,
    zone_gate,
)
from forcefit.neighbours import unit_vectors
from forcefit.validation import (
    integer,
    non_negative_number,
    number,
    optional,
    positive_int,
    positive_number,
)

#: the herder's radius: inf is a zone without an edge (the herder repels at any distance)
_radius_or_inf = number(0, low_open=True, allow_inf=True)


class ForceTerm:
    """A named feature of the scene: one 2-vector per agent per moment.

    Subclasses set :attr:`default_name`, store their constructor arguments unchanged as
    attributes of the same name (the scikit-learn convention, so that a library of terms can be
    cloned and searched over), check them in :meth:`_validate` (with :mod:`forcefit.validation`:
    ``positive_number(self.radius, "radius")``), and implement :meth:`forces`
    (the formula, numeric and symbolic) or :meth:`compute` (numpy only).

    Class attributes
    ----------------
    default_name : str
        Name used when the constructor's ``name`` is not given.
    requires_herder : bool
        The term needs ``scene.herder``.
    min_agents : int
        Smallest number of followers the term makes sense for (2 for neighbour terms).
    focal : {"followers", "herder", "any"}
        Whose motion the term's feature steers: the followers' (the default), the herder's
        (the terms of :mod:`forcefit.herding`, evaluated on a herder's scene, where the herder
        is the one focal agent), or either (:class:`Inertia`, :class:`CentreAttraction`).
    radius_params : tuple of str
        Names of the parameters that are zone radii (fitted by :mod:`forcefit.nonlinear`).
    radius_names : mapping of str to str
        Short names of the radii in a fit (``{"radius": "repulsion"}``); a radius without one is
        named ``<term name>__<parameter>``, as in :meth:`forcefit.library.ForceLibrary.set_params`.
    radius_ties : mapping of str to str
        A radius parameter that is the same radius as another term's when their values are
        equal: the attraction zone's inner edge is the repulsion radius
        (``{"inner": "repulsion"}``), and one radius is fitted for both.
    radius_order : tuple of (str, str)
        Pairs of radius parameters that must stay ordered, ``inner < outer``.
    reads_others : bool
        The feature depends on other agents or the herder, so a reaction ``delay`` means
        something (False for :class:`Inertia`, which reads the focal agent alone).

    A term whose constructor takes ``delay`` (keyword, integer frames, default 0) reads the
    others' state that many frames earlier (see the module docstring); a term without it has
    delay 0.
    """

    default_name: ClassVar[str] = "term"
    requires_herder: ClassVar[bool] = False
    min_agents: ClassVar[int] = 1
    focal: ClassVar[str] = "followers"
    radius_params: ClassVar[tuple[str, ...]] = ()
    radius_names: ClassVar[Mapping[str, str]] = {}
    radius_ties: ClassVar[Mapping[str, str]] = {}
    radius_order: ClassVar[tuple[tuple[str, str], ...]] = ()
    reads_others: ClassVar[bool] = True

    name: str
    #: reaction delay in frames (an attribute of the terms whose constructor takes ``delay``)
    delay: int = 0

    # -- parameters ---------------------------------------------------------------------------
    @classmethod
    def _param_names(cls) -> list[str]:
        names = cls.__dict__.get("_param_names_cache")
        if names is None:
            signature = inspect.signature(cls.__init__)
            names = []
            for p in signature.parameters.values():
                if p.name == "self":
                    continue
                if p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD):
                    raise TypeError(f"{cls.__name__}.__init__ must list its parameters explicitly")
                names.append(p.name)
            cls._param_names_cache = tuple(names)  # a class's signature does not change
        return list(names)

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
            self._validate_delay()
        except ValueError:
            for key, value in old.items():
                setattr(self, key, value)
            raise
        return self

    @property
    def parameters(self) -> dict[str, Any]:
        """The term's own parameters (radii and options), without its name."""
        return {k: v for k, v in self.get_params().items() if k != "name"}

    def values(self, **replaced: Any) -> SimpleNamespace:
        """The parameters a formula computes with: :attr:`parameters`, some replaced.

        :mod:`forcefit.nonlinear` replaces radii by casadi symbols; the term's own attributes
        keep their numbers (a formula may read them for choices of structure).
        """
        return SimpleNamespace(**{**self.parameters, **replaced})

    @property
    def interaction_radius(self) -> float:
        """Largest neighbour distance the term looks at (0 when it needs no neighbour search)."""
        return 0.0

    def _set_parameters(self, arguments: dict[str, Any]) -> None:
        """Store a constructor's arguments as attributes of the same names (scikit-learn's
        convention), take the name, and check them: ``self._set_parameters(locals())``."""
        for key, value in arguments.items():
            if key not in ("self", "name", "__class__"):
                setattr(self, key, value)
        self._init_name(arguments.get("name"))
        self._validate()
        self._validate_delay()

    def _init_name(self, name: str | None) -> None:
        if name is not None and (not isinstance(name, str) or not name.isidentifier()):
            raise ValueError(f"name must be a Python identifier string, got {name!r}")
        self.name = name if name is not None else self.default_name

    def _validate(self) -> None:
        """Check the parameters; raise ValueError naming the one that is wrong."""

    def _validate_delay(self) -> None:
        if "delay" in self._param_names():
            integer()(self.delay, f"{type(self).__name__} delay")

    # -- evaluation ---------------------------------------------------------------------------
    def forces(self, g: Geometry, p: SimpleNamespace) -> Vector:
        """The term's formula: its feature on the geometry ``g`` with the parameter values ``p``.

        Parameters
        ----------
        g : forcefit.geometry.Geometry
            Numeric (:class:`~forcefit.geometry.ArrayGeometry`) or symbolic.
        p : SimpleNamespace
            The parameters by name (:meth:`values`): numbers, or casadi symbols for fitted radii.

        Returns
        -------
        forcefit.geometry.Vector
            One 2-vector per focal agent.
        """
        raise NoSymbolicForm(
            f"the term {self.name!r} ({type(self).__name__}) states no formula on "
            "forcefit.geometry (it implements neither forces(g, p) nor compute(scene))"
        )

    @property
    def has_formula(self) -> bool:
        """Whether the term states its formula in :meth:`forces` (else it is numpy only)."""
        return type(self).forces is not ForceTerm.forces

    def compute(self, scene: Scene) -> FloatArray:
        """The feature on ``scene``, an array of shape (n_batch, n_agents, 2).

        Evaluates :meth:`forces` with numpy; NaN for absent agents (and where a herder the term
        needs is missing).
        """
        g = ArrayGeometry(scene, self.name)
        return g.finish(self.forces(g, self.values()), requires_herder=self.requires_herder)

    def __call__(self, scene: Scene) -> FloatArray:
        """Evaluate the term on ``scene`` after checking that it has what the term needs."""
        if not isinstance(scene, Scene):
            raise TypeError(f"expected a forcefit.terms.Scene, got {type(scene).__name__}")
        if self.focal == "herder" and not scene.herder_scene:
            raise ValueError(
                f"the term {self.name!r} steers the herder: it needs a herder's scene "
                "(Scene(herder_positions, ..., followers=...)), got a followers' scene"
            )
        if self.focal == "followers" and scene.herder_scene:
            raise ValueError(
                f"the term {self.name!r} steers followers: it cannot be evaluated on a herder's scene"
            )
        delay = int(self.delay)
        if delay:
            scene = scene.delayed(delay, self.name)
        if self.requires_herder:
            scene.require("herder", self.name)
        n_agents = scene.n_followers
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
        if scene.valid is not None and not scene.valid.all():
            feature = np.where(scene.valid[:, None, None], feature, np.nan)  # no delayed state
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
        shown = [
            f"{k}={v!r}"
            for k, v in params.items()
            if not (k == "name" and v == self.default_name) and not (k == "delay" and v == 0)
        ]
        return f"{type(self).__name__}({', '.join(shown)})"

    def __eq__(self, other: object) -> bool:
        return type(self) is type(other) and self.get_params() == other.get_params()  # type: ignore[union-attr]

    def __hash__(self) -> int:
        # equal terms must hash equal: 4 == 4.0 == np.float64(4.0), so hash the names only
        return hash((type(self).__name__, tuple(sorted(self.get_params()))))


class Inertia(ForceTerm):
    """Heading of the agent's previous velocity: the pull to keep going the way it went.

    ``unit(v(t-1))``; zero for an agent that did not move.
    """

    default_name = "inertia"
    focal = "any"
    reads_others = False

    def __init__(self, *, name: str | None = None) -> None:
        self._init_name(name)

    def forces(self, g: Geometry, p: SimpleNamespace) -> Vector:
        return g.unit(g.previous_velocity)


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
    delay : int, default 0
        Reaction delay in frames: the herder's position is read that many frames earlier
        (later when negative); see the module docstring.
    """

    default_name = "herder_repulsion"
    requires_herder = True
    radius_params = ("radius",)
    radius_names = {"radius": "herder"}

    def __init__(
        self, radius: float = 9.0, width: float = 0.0, *, delay: int = 0, name: str | None = None
    ) -> None:
        self._set_parameters(locals())

    def _validate(self) -> None:
        _radius_or_inf(self.radius, f"{type(self).__name__} radius")
        non_negative_number(self.width, f"{type(self).__name__} width")

    def forces(self, g: Geometry, p: SimpleNamespace) -> Vector:
        offset = g.herder_offset()
        return g.unit(offset, scale=g.gate(g.norm(offset), p.radius, float(self.width)))


class DogRepulsion(HerderRepulsion):
    """Strömbom's repulsion from the dog within r_s (thesis eq. 2.3, normalised: R̂^S).

    Parameters
    ----------
    radius : float, default 65.0
        r_s, the distance at which a sheep notices the dog.
    delay : int, default 0
        Reaction delay in frames (-1 for :mod:`dogsim`'s recordings paired as recorded: the dog
        moves first, so a sheep's step from frame t answers the dog of frame t + 1).
    """

    default_name = "dog_repulsion"

    def __init__(self, radius: float = 65.0, *, delay: int = 0, name: str | None = None) -> None:
        super().__init__(radius, delay=delay, name=name)


class NeighbourRepulsion(ForceTerm):
    """Away from the neighbours closer than ``radius`` (thesis eq. 4.2).

    The mean over the n_rep neighbours in the zone of ``unit(x_i - x_j)``; zero when the zone is
    empty. With ``normalise="unit"`` the sum is scaled to a unit vector instead (Strömbom's
    R̂^A, eq. 2.2); both point the same way. With a soft edge (``width > 0``) each neighbour
    counts with its :func:`zone_gate` weight g_j and the mean is ``sum g_j u_j / max(1, sum g_j)``,
    which equals the plain mean for hard edges and is continuous as neighbours enter the zone
    (the unit form fades in as ``min(1, sum g_j)``).

    Parameters
    ----------
    radius : float, default 4.0
        Radius of the repulsion zone (4 BL for the mares).
    normalise : {"mean", "unit"}, default "mean"
    width : float, default 0.0
        Width of a smooth zone edge; 0 is the thesis's hard edge.
    delay : int, default 0
        Reaction delay in frames (the neighbours' positions that many frames earlier).
    """

    default_name = "repulsion"
    min_agents = 2
    radius_params = ("radius",)
    radius_names = {"radius": "repulsion"}

    def __init__(
        self,
        radius: float = 4.0,
        normalise: str = "mean",
        width: float = 0.0,
        *,
        delay: int = 0,
        name: str | None = None,
    ) -> None:
        self._set_parameters(locals())

    def _validate(self) -> None:
        positive_number(self.radius, f"{type(self).__name__} radius")
        non_negative_number(self.width, f"{type(self).__name__} width")
        if self.normalise not in ("mean", "unit"):
            raise ValueError(f"normalise must be 'mean' or 'unit', got {self.normalise!r}")

    @property
    def interaction_radius(self) -> float:
        return float(self.radius) + 0.5 * float(self.width)

    def forces(self, g: Geometry, p: SimpleNamespace) -> Vector:
        nb = g.neighbours(self.interaction_radius)
        weight = g.gate(nb.distance, p.radius, float(self.width))
        total = nb.sum(weight * nb.unit)
        count = nb.sum(weight)
        if self.normalise == "unit":
            return g.unit(total) * g.minimum(count, 1.0)
        return total / g.maximum(count, 1.0)


class StrombomRepulsion(NeighbourRepulsion):
    """Strömbom's short-range repulsion between sheep (thesis eq. 2.2, as R̂^A in eq. 2.5).

    The sum of ``unit(x_i - x_j)`` over the sheep closer than r_a, scaled to a unit vector.

    Parameters
    ----------
    radius : float, default 2.0
        r_a, the interaction distance between sheep.
    delay : int, default 0
        Reaction delay in frames.
    """

    def __init__(self, radius: float = 2.0, *, delay: int = 0, name: str | None = None) -> None:
        super().__init__(radius, "unit", delay=delay, name=name)


class NeighbourAttraction(ForceTerm):
    """Towards the neighbours at distance in [inner, outer) (thesis eq. 4.3).

    The mean over the n_att neighbours in the zone of ``unit(x_j - x_i)``; zero when it is empty.
    With soft edges a neighbour's weight is ``g(d; outer) (1 - g(d; inner))`` (:func:`zone_gate`)
    and the mean is taken as for :class:`NeighbourRepulsion`.

    Parameters
    ----------
    inner : float, default 4.0
        Inner edge of the attraction zone (the repulsion radius, 4 BL for the mares); 0 for a
        zone that starts at the agent.
    outer : float, default 7.0
        Outer edge (7 BL for the mares).
    width : float, default 0.0
        Width of smooth zone edges; 0 is the thesis's hard edges.
    delay : int, default 0
        Reaction delay in frames.
    """

    default_name = "attraction"
    min_agents = 2
    radius_params = ("inner", "outer")
    radius_names = {"inner": "attraction_inner", "outer": "attraction"}
    radius_ties = {"inner": "repulsion"}
    radius_order = (("inner", "outer"),)

    def __init__(
        self,
        inner: float = 4.0,
        outer: float = 7.0,
        width: float = 0.0,
        *,
        delay: int = 0,
        name: str | None = None,
    ) -> None:
        self._set_parameters(locals())

    def _validate(self) -> None:
        non_negative_number(self.inner, "NeighbourAttraction inner")
        positive_number(self.outer, "NeighbourAttraction outer")
        non_negative_number(self.width, "NeighbourAttraction width")
        if not float(self.inner) < float(self.outer):
            raise ValueError(
                f"NeighbourAttraction needs inner < outer, got inner={self.inner}, outer={self.outer}"
            )

    @property
    def interaction_radius(self) -> float:
        return float(self.outer) + 0.5 * float(self.width)

    def forces(self, g: Geometry, p: SimpleNamespace) -> Vector:
        width = float(self.width)
        nb = g.neighbours(self.interaction_radius)
        weight = g.gate(nb.distance, p.outer, width)
        if float(self.inner) > 0:
            weight = weight * (1.0 - g.gate(nb.distance, p.inner, width))
        total = nb.sum(weight * nb.unit)
        count = nb.sum(weight)
        return -total / g.maximum(count, 1.0)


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
    delay : int, default 0
        Reaction delay in frames (the neighbours' positions and headings that many frames
        earlier).
    """

    default_name = "synchronisation"
    min_agents = 2
    radius_params = ("radius",)
    radius_names = {"radius": "synchronisation"}

    def __init__(
        self, radius: float = 10.0, width: float = 0.0, *, delay: int = 0, name: str | None = None
    ) -> None:
        self._set_parameters(locals())

    def _validate(self) -> None:
        positive_number(self.radius, "Synchronisation radius")
        non_negative_number(self.width, "Synchronisation width")

    @property
    def interaction_radius(self) -> float:
        return float(self.radius) + 0.5 * float(self.width)

    def forces(self, g: Geometry, p: SimpleNamespace) -> Vector:
        distance, heading = g.nearest_moving(self.interaction_radius)
        return g.gate(distance, p.radius, float(self.width)) * heading


class CentreAttraction(ForceTerm):
    """Towards the centre of mass of the followers (thesis eqs. 2.1 and 4.4, normalised).

    ``unit(COM - x_i)``, the herder excluded from the centre. With ``n_neighbours=k`` the centre
    is the local centre of mass of the agent's k nearest neighbours (Strömbom's n), itself
    excluded; that choice of neighbours has no symbolic form (trajectory matching cannot roll it).

    Parameters
    ----------
    n_neighbours : int or None, default None
        None for the global centre of mass.
    delay : int, default 0
        Reaction delay in frames (the centre of the followers that many frames earlier).
    """

    default_name = "centre_attraction"
    focal = "any"

    def __init__(
        self, n_neighbours: int | None = None, *, delay: int = 0, name: str | None = None
    ) -> None:
        self._set_parameters(locals())

    def _validate(self) -> None:
        optional(positive_int)(self.n_neighbours, "n_neighbours")

    def forces(self, g: Geometry, p: SimpleNamespace) -> Vector:
        centre = g.centre() if self.n_neighbours is None else g.local_centre(int(self.n_neighbours))
        return g.unit(centre - g.positions)


# ---------------------------------------------------------------------------------------------
# terms from functions


class FunctionTerm(ForceTerm):
    """Base of the term classes made by :func:`force_term` from a function of the geometry."""

    _function: ClassVar[Callable[..., Any]]

    def forces(self, g: Geometry, p: SimpleNamespace) -> Vector:
        return type(self)._function(g, **{k: v for k, v in vars(p).items() if k != "delay"})


def force_term(
    function: Callable[..., Any] | None = None,
    *,
    name: str | None = None,
    requires_herder: bool = False,
    min_agents: int = 1,
    radius_params: Sequence[str] = (),
    interaction_radius: str | None = None,
) -> Any:
    """Make a :class:`ForceTerm` class from a formula ``f(g, **params) -> vector``.

    ``g`` is the geometry of :mod:`forcefit.geometry` (numeric or symbolic); the function's
    keyword parameters (after ``g``) become the term's parameters, with their defaults, and every
    such term takes a reaction ``delay`` (integer frames, default 0; see the module docstring). Use it
    bare (``@force_term``) or with options (``@force_term(name="wall")``). The decorated name is
    the class: call it to make a term, ``wall(arena_radius=25.0)``.

    Parameters
    ----------
    name : str, optional
        Default term name; the function's name when not given.
    requires_herder : bool
        The function reads ``g.herder_offset()``.
    min_agents : int
        Smallest number of followers the term needs.
    radius_params : sequence of str
        Parameters that are radii: they must be positive, and
        :func:`forcefit.nonlinear.fit_radii` fits them (named ``<term>__<param>`` there).
    interaction_radius : str, optional
        Name of the parameter that bounds the neighbour search (if the function uses
        ``g.neighbours``), so the library can search once for all terms.
    """

    def build(func: Callable[..., Any]) -> type[FunctionTerm]:
        signature = inspect.signature(func)
        params = list(signature.parameters.values())
        if not params:
            raise TypeError(f"{func.__name__} must take the geometry as its first argument")
        own = params[1:]
        for p in own:
            if p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD):
                raise TypeError(f"{func.__name__}: *args and **kwargs cannot be term parameters")
            if p.default is inspect.Parameter.empty:
                raise TypeError(f"{func.__name__}: parameter {p.name!r} needs a default value")
            if p.name in ("name", "delay"):
                raise TypeError(
                    f"{func.__name__}: {p.name!r} is reserved (the term's name, its reaction delay)"
                )
        for r in radius_params:
            if r not in {p.name for p in own}:
                raise TypeError(f"{func.__name__}: radius parameter {r!r} is not a parameter")
        defaults = {p.name: p.default for p in own}
        default_name = name or func.__name__

        def __init__(self: FunctionTerm, **kwargs: Any) -> None:
            term_name = kwargs.pop("name", None)
            self.delay = kwargs.pop("delay", 0)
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
            self._validate_delay()

        def _validate(self: FunctionTerm) -> None:
            for r in radius_params:
                positive_number(getattr(self, r), f"{default_name} {r}")

        def _interaction_radius(self: FunctionTerm) -> float:
            return float(getattr(self, interaction_radius)) if interaction_radius else 0.0

        self_param = inspect.Parameter("self", inspect.Parameter.POSITIONAL_OR_KEYWORD)
        kw = [p.replace(kind=inspect.Parameter.KEYWORD_ONLY) for p in own]
        delay_param = inspect.Parameter("delay", inspect.Parameter.KEYWORD_ONLY, default=0)
        name_param = inspect.Parameter("name", inspect.Parameter.KEYWORD_ONLY, default=None)
        __init__.__signature__ = inspect.Signature([self_param, *kw, delay_param, name_param])  # type: ignore[attr-defined]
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
