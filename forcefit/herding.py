"""Herder terms: the forces that steer a herder (a dog, a stallion), built from its followers.

The terms of :mod:`forcefit.terms` steer the followers; these steer the herder. They are
evaluated on a *herder's scene* (:class:`~forcefit.geometry.Scene` with ``followers=``), whose
one focal agent is the herder, so that the herder's rows of a long CSV are the ones fitted
(:meth:`forcefit.library.ForceLibrary.design` builds them for a library of herder terms, the
preset :func:`forcefit.library.herder`). Each term heads the herder for a point made from the
followers' positions, and a herder switches between such points: every term here is *gated* on a
measured quantity, with a threshold that is a parameter of the model
(:func:`forcefit.nonlinear.fit_herder` fits it with the offsets, through the smooth gate; the
hard gate, ``width=0``, is the one for prediction).

The points (``F`` the furthest follower from the centre of mass ``C``, ``R`` the rearmost
follower, ``H`` the herder, ``f`` the group's forward direction):

=====================  =================  ==================================================
term                   default name       heads for
=====================  =================  ==================================================
:class:`Collect`       ``collect``        ``F + offset unit(F - C)``: beyond the furthest
                                          follower (Strömbom's collecting point)
:class:`Drive`         ``drive``          ``C - offset f``: behind the group (Strömbom's
                                          driving point, with a goal)
:class:`Chase`         ``chase``          ``R - offset f``: behind the rearmost follower (the
                                          synthetic stallion's laggard)
=====================  =================  ==================================================

The forward direction ``f`` is ``unit(goal - C)`` when the term has a ``goal`` (a dog's pen),
else the group's own direction of motion, the unit of the followers' mean previous velocity
(real stallions have no goal in the data). With :class:`~forcefit.terms.Inertia` (the heading of
the herder's own previous step) and :class:`~forcefit.terms.CentreAttraction` (heading for the
centre), which read a herder's scene as well as a followers' one, these make the herder libraries.

The switch
    ``switch="spread"`` gates on the furthest follower's distance from the centre,
    ``|F - C|``; ``switch="rear_distance"`` on the herder's distance from the rearmost
    follower, ``|R - H|``. A term is on when the quantity is below its ``threshold``
    (``when="below"``) or above it (``when="above"``), with the weight of
    :func:`forcefit.geometry.zone_gate` (hard for ``width=0``, smooth over ``width`` otherwise).
    Strömbom's dog is ``Collect(when="above") + Drive(when="below")`` on the spread at
    ``threshold = r_a N^(2/3)``; the synthetic stallion of :func:`forcefit.synthetic.harem` is
    ``Drive(when="above") + Chase(when="below")`` on the rear distance at its chase distance.
    The terms of one library share one threshold (``radius_ties``): one switch.

Example: a herder at the origin, three followers; the furthest one, at (10, 0), is 6.67 from the
centre, above the threshold of 5, so the herder collects (heads for the point 2 beyond it) and
does not drive:

>>> import numpy as np
>>> from forcefit.geometry import Scene
>>> from forcefit.herding import Collect, Drive
>>> followers = np.array([[[10.0, 0.0], [-5.0, 1.0], [-5.0, -1.0]]])
>>> scene = Scene(np.zeros((1, 1, 2)), np.zeros((1, 1, 2)), herder=np.zeros((1, 2)),
...               followers=followers, followers_previous_velocity=np.zeros((1, 3, 2)))
>>> Collect(threshold=5.0, offset=2.0)(scene)[0]
array([[1., 0.]])
>>> Drive(threshold=5.0, goal=(0.0, 50.0))(scene)[0] + 0.0
array([[0., 0.]])
"""

from __future__ import annotations

import abc
from collections.abc import Sequence
from types import SimpleNamespace
from typing import Any, ClassVar

import numpy as np

from forcefit.geometry import ArrayGeometry, Geometry, Scene, Vector
from forcefit.terms import ForceTerm
from forcefit.validation import non_negative_number, one_of, positive_number

#: the measured quantities a herder's switch can gate on
SWITCHES = {
    "spread": "the furthest follower's distance from the centre of mass",
    "rear_distance": "the herder's distance from the rearmost follower",
}


def _check_goal(goal: Any) -> tuple[float, float] | None:
    if goal is None:
        return None
    array = np.asarray(goal, dtype=float) if not isinstance(goal, str) else None
    if array is None or array.shape != (2,) or not np.isfinite(array).all():
        raise ValueError(f"goal must be None or a finite pair (x, y), got {goal!r}")
    return float(array[0]), float(array[1])


def forward(g: Geometry, goal: Sequence[float] | None) -> Vector:
    """The group's forward direction: towards ``goal`` from the centre, else its own heading."""
    if goal is None:
        return g.group_heading()
    return g.unit((float(goal[0]), float(goal[1])) - g.centre())


def switch_quantity(g: Geometry, switch: str, goal: Sequence[float] | None = None) -> Any:
    """The measured quantity a switch gates on (see :data:`SWITCHES`), per focal herder."""
    if switch == "spread":
        return g.furthest_follower()[0]
    if switch == "rear_distance":
        return g.norm(g.rearmost_follower(goal) - g.positions)
    raise ValueError(f"switch must be one of {sorted(SWITCHES)}, got {switch!r}")


class HerderTerm(ForceTerm, abc.ABC):
    """A herder heading for a point made from its followers, while its switch is on.

    ``gate(q) unit(point - H)``, with ``q`` the switch quantity and ``gate`` its on-weight (see
    the module docstring). Subclasses define :meth:`point`; their constructors take these
    parameters, which the instances hold as attributes.

    Attributes
    ----------
    threshold : float
        The switch's threshold, in the units of the positions.
    offset : float
        How far beyond or behind its reference the point lies.
    switch : {"spread", "rear_distance"}
        The measured quantity the switch reads.
    when : {"above", "below"}
        The term is on while the quantity is above (below) the threshold.
    width : float, default 1.0
        Width of the smooth gate (the fit needs > 0); 0 is the hard gate, for prediction.
    goal : pair of float or None
        Where the herder brings the group, if known: "behind" is then relative to it, else
        relative to the group's own direction of motion.
    arrive : float, default 0.0
        The arrival distance ``a``: the herder slows down as it reaches its point, the force
        being ``gate(q) (P - H) / sqrt(|P - H|^2 + a^2)`` (the unit vector far from the point,
        ``(P - H) / a`` close to it), a smooth form of Strömbom's ``min(speed, distance to the
        point)``. 0 (default) is the unit vector; a positive value is fitted (the library's one
        ``arrive``, shared by its terms).
    """

    focal: ClassVar[str] = "herder"
    requires_herder: ClassVar[bool] = True
    min_agents: ClassVar[int] = 1
    radius_params: ClassVar[tuple[str, ...]] = ("threshold", "offset", "arrive")
    #: which followers the point needs at least (checked against the data)
    default_switch: ClassVar[str] = "spread"

    def _validate(self) -> None:
        cls = type(self).__name__
        positive_number(self.threshold, f"{cls} threshold")
        positive_number(self.offset, f"{cls} offset")
        one_of(tuple(SWITCHES))(self.switch, f"{cls} switch")
        one_of(("above", "below"))(self.when, f"{cls} when")
        non_negative_number(self.width, f"{cls} width")
        non_negative_number(self.arrive, f"{cls} arrive")
        self.goal = _check_goal(self.goal)

    @abc.abstractmethod
    def point(self, g: Geometry, p: SimpleNamespace) -> Vector:
        """The point the herder heads for (each herder term defines its own)."""

    def on(self, g: Geometry, p: SimpleNamespace) -> Any:
        """The switch's on-weight: 1 on, 0 off (smooth in between for ``width > 0``)."""
        inside = g.gate(switch_quantity(g, self.switch, self.goal), p.threshold, float(self.width))
        return inside if self.when == "below" else 1.0 - inside

    def forces(self, g: Geometry, p: SimpleNamespace) -> Vector:
        offset = self.point(g, p) - g.positions
        if float(self.arrive) == 0.0:
            return g.unit(offset, scale=self.on(g, p))
        distance = g.norm(offset)
        return g.unit(offset, scale=self.on(g, p) * distance / g.sqrt(distance * distance + p.arrive * p.arrive))

    def phase(self, scene: Scene) -> np.ndarray:
        """Whether the term is on (its hard gate) in each moment of a herder's scene, (n_batch,)."""
        g = ArrayGeometry(scene, self.name)
        quantity = np.asarray(switch_quantity(g, self.switch, self.goal), dtype=float).reshape(-1)
        below = quantity < float(self.threshold)
        return below if self.when == "below" else ~below


class Collect(HerderTerm):
    """Head for the point ``offset`` beyond the follower furthest from the centre.

    ``x_F + offset unit(x_F - C)``: Strömbom's collecting point (``offset = r_a``). On while the
    spread is above the threshold by default.
    """

    default_name = "collect"
    min_agents = 2
    radius_names = {"threshold": "threshold", "offset": "collect_offset", "arrive": "arrive"}

    def __init__(
        self,
        threshold: float = 10.0,
        offset: float = 2.0,
        switch: str = "spread",
        when: str = "above",
        width: float = 1.0,
        goal: Sequence[float] | None = None,
        arrive: float = 0.0,
        *,
        name: str | None = None,
    ) -> None:
        self._set_parameters(locals())

    def point(self, g: Geometry, p: SimpleNamespace) -> Vector:
        _, far = g.furthest_follower()
        return far + g.unit(far - g.centre(), scale=p.offset)


class Drive(HerderTerm):
    """Head for the point ``offset`` behind the group's centre: ``C - offset f``.

    Strömbom's driving point with the goal known (``offset = r_a sqrt(N)``); behind the group's
    direction of motion without one. On while the switch quantity is below the threshold by
    default. Its threshold is the library's one switch (tied to the other terms').
    """

    default_name = "drive"
    radius_names = {"offset": "drive_offset"}
    radius_ties = {"threshold": "threshold", "arrive": "arrive"}

    def __init__(
        self,
        threshold: float = 10.0,
        offset: float = 6.0,
        switch: str = "spread",
        when: str = "below",
        width: float = 1.0,
        goal: Sequence[float] | None = None,
        arrive: float = 0.0,
        *,
        name: str | None = None,
    ) -> None:
        self._set_parameters(locals())

    def point(self, g: Geometry, p: SimpleNamespace) -> Vector:
        return g.centre() - forward(g, self.goal) * p.offset


class Chase(HerderTerm):
    """Head for the point ``offset`` behind the rearmost follower: ``R - offset f``.

    The synthetic stallion's laggard chase. On while the herder is closer than the threshold to
    the rearmost follower by default. Its offset is tied to :class:`Drive`'s when they are equal.
    """

    default_name = "chase"
    min_agents = 2
    radius_names = {"threshold": "threshold", "offset": "chase_offset", "arrive": "arrive"}
    radius_ties = {"offset": "drive_offset"}

    def __init__(
        self,
        threshold: float = 12.0,
        offset: float = 2.0,
        switch: str = "rear_distance",
        when: str = "below",
        width: float = 1.0,
        goal: Sequence[float] | None = None,
        arrive: float = 0.0,
        *,
        name: str | None = None,
    ) -> None:
        self._set_parameters(locals())

    def point(self, g: Geometry, p: SimpleNamespace) -> Vector:
        return g.rearmost_follower(self.goal) - forward(g, self.goal) * p.offset


def herder_scene(
    herder: np.ndarray,
    followers: np.ndarray,
    *,
    previous_velocity: np.ndarray | None = None,
    followers_previous_velocity: np.ndarray | None = None,
) -> Scene:
    """A herder's scene from arrays: the herder as the one focal agent, the followers apart.

    Parameters
    ----------
    herder : ndarray of shape (n_batch, 2)
    followers : ndarray of shape (n_batch, n_followers, 2)
    previous_velocity : ndarray of shape (n_batch, 2), optional
        The herder's own previous step (for :class:`~forcefit.terms.Inertia`); zero if not given.
    followers_previous_velocity : ndarray of shape (n_batch, n_followers, 2), optional
        For the group heading (terms without a goal); zero if not given.
    """
    herder = np.asarray(herder, dtype=float)
    if herder.ndim != 2 or herder.shape[1] != 2:
        raise ValueError(f"herder must have shape (n_batch, 2), got {herder.shape}")
    followers = np.asarray(followers, dtype=float)
    own = np.zeros_like(herder) if previous_velocity is None else np.asarray(previous_velocity, float)
    if own.shape != herder.shape:
        raise ValueError(f"previous_velocity must have shape {herder.shape}, got {own.shape}")
    group = np.zeros_like(followers) if followers_previous_velocity is None else followers_previous_velocity
    return Scene(
        herder[:, None, :],
        own[:, None, :],
        herder=herder,
        followers=followers,
        followers_previous_velocity=group,
    )


__all__ = [
    "SWITCHES",
    "Chase",
    "Collect",
    "Drive",
    "HerderTerm",
    "forward",
    "herder_scene",
    "switch_quantity",
]
