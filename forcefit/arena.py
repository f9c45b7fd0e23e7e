"""Arenas and their walls: the tank estimated from the tracks, and the wall as a force term.

Animals filmed in a tank or a dish turn back at its wall. :func:`estimate_arena` finds the wall
from where the animals went (the smaller of the minimum enclosing circle and the bounding
rectangle of the positions), and :meth:`Arena.term` makes the wall's force term for a library:
:class:`CircularWall` or :class:`RectangularWall`, a push inwards, along the wall's normal, on
every animal within ``distance`` of the wall::

    from forcefit.arena import estimate_arena

    arena = estimate_arena(fish)              # Trajectories or TrajectorySet, body lengths
    library = library + arena.term(distance=0.5)

``distance`` is the term's radius parameter (a radius search may vary it). With ``approach``
(the default) the push is weighted by how directly the animal swims at the wall: fish that follow
walls are then pushed only when they head into one.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any, Literal

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from forcefit._typing import FloatArray
from forcefit.data import Trajectories, TrajectorySet
from forcefit.geometry import Geometry, Vector
from forcefit.terms import ForceTerm
from forcefit.validation import finite_number, non_negative_number, positive_number

Shape = Literal["auto", "circle", "rectangle"]

__all__ = [
    "Arena",
    "CircularObstacle",
    "CircularWall",
    "RectangularWall",
    "estimate_arena",
    "minimum_enclosing_circle",
    "plot_arena",
]


# -- the wall terms -------------------------------------------------------------------------------
def _check_wall(term: ForceTerm) -> None:
    """The parameters every wall has: distance (a radius), width and approach."""
    positive_number(term.distance, f"{type(term).__name__} distance")  # type: ignore[attr-defined]
    non_negative_number(term.width, f"{type(term).__name__} width")  # type: ignore[attr-defined]
    if not isinstance(term.approach, bool | np.bool_):  # type: ignore[attr-defined]
        raise ValueError(
            f"{type(term).__name__} approach must be True or False, got "
            f"{term.approach!r}"  # type: ignore[attr-defined]
        )


class CircularWall(ForceTerm):
    """Away from the wall of a circular arena, for an animal within ``distance`` of it.

    The wall's inward normal (the unit vector from the animal towards the centre), weighted by
    :func:`~forcefit.terms.zone_gate` of the animal's distance to the wall (1 closer than
    ``distance``, 0 beyond; a soft edge of ``width``) and, with ``approach``, by how directly
    the animal swims at the wall: ``max(0, -cos)`` of the angle between its previous heading and
    the inward normal (1 head-on, 0 along the wall or away from it). The feature has
    length at most 1, points inwards, and is 0 away from the wall; NaN for an absent animal.

    Parameters
    ----------
    centre_x, centre_y : float, default 0.0
        Centre of the arena.
    arena_radius : float, default 10.0
        Radius of the arena (positive).
    distance : float, default 1.0
        Width of the wall zone (positive): the term's radius parameter.
    width : float, default 0.0
        Soft edge of the wall zone; 0 is a hard edge.
    approach : bool, default True
        Weight the push by how directly the animal swims at the wall (needs the scene's
        ``previous_velocity``); False pushes every animal in the zone, whatever its heading.
    name : str, optional
        Default ``"wall"``.

    Examples
    --------
    Three fish in a dish of radius 10: near the wall swimming at it, in the middle, and near the
    wall swimming along it.

    >>> import numpy as np
    >>> from forcefit.arena import CircularWall
    >>> from forcefit.terms import Scene
    >>> scene = Scene(np.array([[[9.5, 0.0], [0.5, 0.0], [9.5, 0.0]]]),
    ...               np.array([[[1.0, 0.0], [1.0, 0.0], [0.0, 1.0]]]))
    >>> CircularWall(arena_radius=10.0, distance=1.0)(scene)[0].round(12) + 0.0
    array([[-1.,  0.],
           [ 0.,  0.],
           [ 0.,  0.]])
    """

    default_name = "wall"
    radius_params = ("distance",)

    def __init__(
        self,
        centre_x: float = 0.0,
        centre_y: float = 0.0,
        arena_radius: float = 10.0,
        distance: float = 1.0,
        width: float = 0.0,
        approach: bool = True,
        *,
        name: str | None = None,
    ) -> None:
        self._set_parameters(locals())

    def _validate(self) -> None:
        finite_number(self.centre_x, "CircularWall centre_x")
        finite_number(self.centre_y, "CircularWall centre_y")
        positive_number(self.arena_radius, "CircularWall arena_radius")
        _check_wall(self)

    def forces(self, g: Geometry, p: SimpleNamespace) -> Vector:
        offset = g.positions - (float(self.centre_x), float(self.centre_y))
        inward = g.unit(-offset)
        weight = g.gate(float(self.arena_radius) - g.norm(offset), p.distance, float(self.width))
        if self.approach:
            heading = g.unit(g.previous_velocity)
            weight = weight * g.maximum(0.0, -g.dot(heading, inward))
        return weight * inward


class RectangularWall(ForceTerm):
    """Away from the walls of an axis-aligned rectangular tank within ``distance`` of the animal.

    The sum of the inward normals of the four walls, each weighted as in :class:`CircularWall`
    (zone gate of the distance to that wall and, with ``approach``, ``max(0, -cos)`` of the angle
    between the previous heading and the wall's inward normal), scaled to length at most 1 (in a
    corner two walls push). 0 away from the walls; NaN for an absent animal.

    Parameters
    ----------
    x_min, x_max, y_min, y_max : float, default 0, 20, 0, 20
        The walls (``x_min < x_max``, ``y_min < y_max``).
    distance : float, default 1.0
        Width of the wall zone (positive): the term's radius parameter.
    width : float, default 0.0
        Soft edge of the wall zone; 0 is a hard edge.
    approach : bool, default True
        Weight each wall's push by how directly the animal swims at it (needs the scene's
        ``previous_velocity``).
    name : str, optional
        Default ``"wall"``.

    Examples
    --------
    A fish in the corner of a 10 x 5 tank swimming into it at 45 degrees: both walls push.

    >>> import numpy as np
    >>> from forcefit.arena import RectangularWall
    >>> from forcefit.terms import Scene
    >>> h = np.sqrt(0.5)
    >>> scene = Scene(np.array([[[9.5, 0.5]]]), np.array([[[h, -h]]]))
    >>> RectangularWall(x_max=10.0, y_max=5.0, distance=1.0)(scene)[0].round(3)
    array([[-0.707,  0.707]])
    """

    default_name = "wall"
    radius_params = ("distance",)

    def __init__(
        self,
        x_min: float = 0.0,
        x_max: float = 20.0,
        y_min: float = 0.0,
        y_max: float = 20.0,
        distance: float = 1.0,
        width: float = 0.0,
        approach: bool = True,
        *,
        name: str | None = None,
    ) -> None:
        self._set_parameters(locals())

    def _validate(self) -> None:
        for edge in ("x_min", "x_max", "y_min", "y_max"):
            finite_number(getattr(self, edge), f"RectangularWall {edge}")
        for low, high in (("x_min", "x_max"), ("y_min", "y_max")):
            if not float(getattr(self, low)) < float(getattr(self, high)):
                raise ValueError(
                    f"RectangularWall needs {low} < {high}, got {low}={getattr(self, low)!r}, "
                    f"{high}={getattr(self, high)!r}"
                )
        _check_wall(self)

    def forces(self, g: Geometry, p: SimpleNamespace) -> Vector:
        x, y = g.positions.x, g.positions.y
        width = float(self.width)
        # the four walls' zone weights; their inward normals are +x, -x, +y, -y
        left = g.gate(x - float(self.x_min), p.distance, width)
        right = g.gate(float(self.x_max) - x, p.distance, width)
        bottom = g.gate(y - float(self.y_min), p.distance, width)
        top = g.gate(float(self.y_max) - y, p.distance, width)
        if self.approach:
            heading = g.unit(g.previous_velocity)
            left = left * g.maximum(0.0, -heading.x)
            right = right * g.maximum(0.0, heading.x)
            bottom = bottom * g.maximum(0.0, -heading.y)
            top = top * g.maximum(0.0, heading.y)
        push = g.vector(left - right, bottom - top)
        return push / g.maximum(1.0, g.norm(push))


class CircularObstacle(ForceTerm):
    """Away from a round obstacle (a tree, a pond, a pen) for an animal within ``distance`` of it.

    The outward normal ``unit(x_i - centre)``, weighted by :func:`~forcefit.terms.zone_gate` of
    the distance from the obstacle's edge, ``|x_i - centre| - obstacle_radius`` (1 closer than
    ``distance``, also inside the obstacle; 0 beyond), and with ``approach`` by ``max(0, -cos)``
    of the angle between the previous heading and the outward normal, as for the walls. Length
    at most 1; 0 away from the obstacle.

    Parameters
    ----------
    centre_x, centre_y : float, default 0.0
        Centre of the obstacle.
    obstacle_radius : float, default 5.0
        Its radius (positive).
    distance : float, default 1.0
        Width of the zone around it (positive): the term's radius parameter.
    width : float, default 0.0
        Soft edge of the zone; 0 is a hard edge.
    approach : bool, default False
        Weight the push by how directly the animal heads at the obstacle.
    name : str, optional
        Default ``"obstacle"``.

    Examples
    --------
    A post of radius 2 at the origin; an animal 2.5 from its centre is pushed straight out, one
    10 away is not:

    >>> import numpy as np
    >>> from forcefit.arena import CircularObstacle
    >>> from forcefit.terms import Scene
    >>> scene = Scene(np.array([[[2.5, 0.0], [0.0, 10.0]]]))
    >>> CircularObstacle(obstacle_radius=2.0, distance=1.0)(scene)[0]
    array([[1., 0.],
           [0., 0.]])
    """

    default_name = "obstacle"
    radius_params = ("distance",)

    def __init__(
        self,
        centre_x: float = 0.0,
        centre_y: float = 0.0,
        obstacle_radius: float = 5.0,
        distance: float = 1.0,
        width: float = 0.0,
        approach: bool = False,
        *,
        name: str | None = None,
    ) -> None:
        self._set_parameters(locals())

    def _validate(self) -> None:
        finite_number(self.centre_x, "CircularObstacle centre_x")
        finite_number(self.centre_y, "CircularObstacle centre_y")
        positive_number(self.obstacle_radius, "CircularObstacle obstacle_radius")
        _check_wall(self)

    def forces(self, g: Geometry, p: SimpleNamespace) -> Vector:
        offset = g.positions - (float(self.centre_x), float(self.centre_y))
        outward = g.unit(offset)
        weight = g.gate(g.norm(offset) - float(self.obstacle_radius), p.distance, float(self.width))
        if self.approach:
            heading = g.unit(g.previous_velocity)
            weight = weight * g.maximum(0.0, -g.dot(heading, outward))
        return weight * outward


# -- the arena ------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Arena:
    """An arena's wall, as estimated from the positions by :func:`estimate_arena`.

    Attributes
    ----------
    shape : {"circle", "rectangle"}
    params : dict of str to float
        ``centre_x``, ``centre_y``, ``arena_radius`` for a circle; ``x_min``, ``x_max``,
        ``y_min``, ``y_max`` for a rectangle (the positions' units).
    areas : dict of str to float
        Area of both candidate shapes, ``{"circle": ..., "rectangle": ...}``.
    """

    shape: str
    params: dict[str, float]
    areas: dict[str, float]

    def __post_init__(self) -> None:
        if self.shape not in ("circle", "rectangle"):
            raise ValueError(f"shape must be 'circle' or 'rectangle', got {self.shape!r}")

    @property
    def area(self) -> float:
        """Area of the chosen shape."""
        return self.areas[self.shape]

    def term(
        self, distance: float, width: float = 0.0, approach: bool = True, name: str | None = None
    ) -> CircularWall | RectangularWall:
        """The wall's force term: :class:`CircularWall` or :class:`RectangularWall` of ``params``.

        Parameters
        ----------
        distance, width, approach, name
            As for the wall terms.
        """
        cls = CircularWall if self.shape == "circle" else RectangularWall
        return cls(**self.params, distance=distance, width=width, approach=approach, name=name)

    def wall_distance(self, points: FloatArray) -> FloatArray:
        """Distance of ``points`` to the nearest wall, negative outside the arena.

        Parameters
        ----------
        points : ndarray of shape (..., 2)

        Returns
        -------
        ndarray of shape (...)
        """
        points = np.asarray(points, dtype=float)
        if points.ndim < 1 or points.shape[-1] != 2:
            raise ValueError(f"points must have shape (..., 2), got {points.shape}")
        p = self.params
        if self.shape == "circle":
            offset = points - np.array([p["centre_x"], p["centre_y"]])
            return p["arena_radius"] - np.linalg.norm(offset, axis=-1)
        x, y = points[..., 0], points[..., 1]
        sides = np.stack([x - p["x_min"], p["x_max"] - x, y - p["y_min"], p["y_max"] - y])
        return sides.min(axis=0)


def _circle_through(points: FloatArray) -> tuple[FloatArray, float]:
    """The smallest circle through 1, 2 or 3 points (the circumcircle of a triangle)."""
    if len(points) == 1:
        return points[0], 0.0
    if len(points) == 2:
        centre = points.mean(axis=0)
        return centre, float(np.linalg.norm(points[0] - centre))
    a, b, c = points
    ab, ac = b - a, c - a
    det = 2.0 * (ab[0] * ac[1] - ab[1] * ac[0])
    if det == 0.0:  # collinear: the two farthest apart span it
        pairs = [(a, b), (a, c), (b, c)]
        far = max(pairs, key=lambda p: float(np.linalg.norm(p[0] - p[1])))
        return _circle_through(np.array(far))
    ux = (ac[1] * (ab @ ab) - ab[1] * (ac @ ac)) / det
    uy = (ab[0] * (ac @ ac) - ac[0] * (ab @ ab)) / det
    centre = a + np.array([ux, uy])
    return centre, float(np.hypot(ux, uy))


def minimum_enclosing_circle(points: FloatArray) -> tuple[float, float, float]:
    """Smallest circle containing every point: ``(centre_x, centre_y, radius)``.

    Welzl's algorithm in its iterative form, on the vertices of the points' convex hull taken in
    a fixed pseudo-random order (seed 0, so the answer is reproducible): expected linear time,
    exact up to rounding.

    Parameters
    ----------
    points : ndarray of shape (n_points, 2)
        At least 3 points that do not all lie on a line.

    Returns
    -------
    tuple of float
        ``(centre_x, centre_y, radius)``.

    Examples
    --------
    >>> import numpy as np
    >>> from forcefit.arena import minimum_enclosing_circle
    >>> minimum_enclosing_circle(np.array([[0.0, 0.0], [4.0, 0.0], [2.0, 0.5]]))
    (2.0, 0.0, 2.0)
    """
    points = np.asarray(points, dtype=float)
    if points.ndim != 2 or points.shape[1] != 2 or len(points) < 3:
        raise ValueError(f"points must have shape (n_points >= 3, 2), got {points.shape}")
    if not np.isfinite(points).all():
        raise ValueError("points must be finite (drop the rows of missing positions)")
    try:
        hull = points[ConvexHull(points).vertices]
    except QhullError as error:
        raise ValueError(f"the positions span no area (they lie on a line): {error}") from None
    hull = hull[np.random.default_rng(0).permutation(len(hull))]
    slack = 1e-12 * float(np.abs(hull).max())

    def outside(p: FloatArray, centre: FloatArray, radius: float) -> bool:
        return float(np.linalg.norm(p - centre)) > radius + slack

    centre, radius = _circle_through(hull[:1])
    for i in range(1, len(hull)):
        if not outside(hull[i], centre, radius):
            continue
        centre, radius = _circle_through(hull[i : i + 1])
        for j in range(i):
            if not outside(hull[j], centre, radius):
                continue
            centre, radius = _circle_through(hull[[i, j]])
            for k in range(j):
                if outside(hull[k], centre, radius):
                    centre, radius = _circle_through(hull[[i, j, k]])
    return float(centre[0]), float(centre[1]), radius


def estimate_arena(
    data: Trajectories | TrajectorySet | Sequence[TrajectorySet], shape: Shape = "auto"
) -> Arena:
    """Estimate the arena's wall from where the animals went.

    Two candidate walls, both through the outermost positions (the centroids of animals that
    touch the wall): the minimum enclosing circle (:func:`minimum_enclosing_circle`), and the
    axis-aligned bounding rectangle. ``"auto"`` takes the one of smaller area: of points that
    fill a circular dish, the rectangle has 4/pi times the circle's area; of points in a
    rectangular tank, the circle is larger.

    Parameters
    ----------
    data : Trajectories, TrajectorySet or list of TrajectorySet
        Positions (missing ones are ignored), in the units of the library's radii.
    shape : {"auto", "circle", "rectangle"}, default "auto"

    Returns
    -------
    Arena
    """
    if shape not in ("auto", "circle", "rectangle"):
        raise ValueError(f"shape must be 'auto', 'circle' or 'rectangle', got {shape!r}")
    if isinstance(data, Trajectories):
        sets: list[Any] = [[data]]
    elif isinstance(data, TrajectorySet):
        sets = [data]
    else:
        sets = list(data)
        if not all(isinstance(s, TrajectorySet) for s in sets):
            raise TypeError(
                "data must be Trajectories, a TrajectorySet or a list of TrajectorySet"
            )
    points = np.concatenate([t.positions.reshape(-1, 2) for s in sets for t in s])
    points = points[np.isfinite(points).all(axis=1)]
    cx, cy, r = minimum_enclosing_circle(points)
    low, high = points.min(axis=0), points.max(axis=0)
    areas = {"circle": math.pi * r**2, "rectangle": float(np.prod(high - low))}
    chosen = min(areas, key=areas.__getitem__) if shape == "auto" else shape
    if chosen == "circle":
        params = {"centre_x": cx, "centre_y": cy, "arena_radius": r}
    else:
        params = {
            "x_min": float(low[0]),
            "x_max": float(high[0]),
            "y_min": float(low[1]),
            "y_max": float(high[1]),
        }
    return Arena(chosen, params, areas)


def plot_arena(
    ax: Any,
    data: Trajectories | TrajectorySet | Sequence[TrajectorySet],
    arena: Arena,
    distance: float | None = None,
    label: str = "{}",
) -> Any:
    """Draw every agent's track, the arena's wall and (shaded) its wall zone on a matplotlib axes.

    Parameters
    ----------
    ax : matplotlib.axes.Axes
    data : Trajectories, TrajectorySet or list of TrajectorySet
        The tracks, one colour per agent id.
    arena : Arena
    distance : float, optional
        Shade the zone within this distance of the wall (a wall term's ``distance``).
    label : str, default "{}"
        Legend label of an agent, formatted with its id (``"fish {}"``).

    Returns
    -------
    matplotlib.axes.Axes
        ``ax``, in equal aspect.
    """
    sets: list[Any] = [[data]] if isinstance(data, Trajectories) else (
        [data] if isinstance(data, TrajectorySet) else list(data)
    )
    trajs = [t for s in sets for t in s]
    points = np.concatenate([t.positions.reshape(-1, 2) for t in trajs])
    points = points[np.isfinite(points).all(axis=1)]
    low, high = points.min(axis=0), points.max(axis=0)
    pad = 0.15 * (high - low).max()
    if arena.shape == "circle":
        p = arena.params
        centre, radius = np.array([p["centre_x"], p["centre_y"]]), p["arena_radius"]
        low, high = np.minimum(low, centre - radius), np.maximum(high, centre + radius)
    gx, gy = np.meshgrid(np.linspace(low[0] - pad, high[0] + pad, 400),
                         np.linspace(low[1] - pad, high[1] + pad, 400))
    to_wall = arena.wall_distance(np.stack([gx, gy], axis=-1))
    if distance is not None:
        ax.contourf(gx, gy, to_wall, levels=[0.0, distance], colors=["0.85"])
    ax.contour(gx, gy, to_wall, levels=[0.0], colors="k", linewidths=1.2)
    ids = list(dict.fromkeys(i for t in trajs for i in t.ids))
    labelled: set[str] = set()
    for traj in trajs:
        for k, agent in enumerate(traj.ids):
            colour = f"C{ids.index(agent) % 10}"
            ax.plot(traj.positions[:, k, 0], traj.positions[:, k, 1], lw=0.8, color=colour,
                    label=None if agent in labelled else label.format(agent))
            labelled.add(agent)
    ax.set_aspect("equal")
    return ax
