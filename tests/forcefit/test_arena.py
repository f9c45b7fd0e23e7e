"""Tests of forcefit.arena: the minimum enclosing circle, arena estimation, and the wall terms'
features on hand-computed configurations."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.figure import Figure

from forcefit.arena import (
    Arena,
    CircularWall,
    RectangularWall,
    estimate_arena,
    minimum_enclosing_circle,
    plot_arena,
)
from forcefit.data import TrajectorySet, from_arrays
from forcefit.library import ForceLibrary
from forcefit.nonlinear import library_radii, radii_design, rollout_features, with_radii
from forcefit.terms import ForceTerm, Inertia, Scene

SQRT_HALF = np.sqrt(0.5)


def _scene(positions, headings):
    """One moment, one row per fish: positions and previous velocities of shape (1, n, 2)."""
    return Scene(np.asarray([positions], float), np.asarray([headings], float))


# -- the minimum enclosing circle ---------------------------------------------------------------
def test_minimum_enclosing_circle_of_known_shapes():
    square = np.array([[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0], [0.2, 0.3]])
    np.testing.assert_allclose(minimum_enclosing_circle(square), [0, 0, np.sqrt(2)], atol=1e-12)
    obtuse = np.array([[0.0, 0.0], [4.0, 0.0], [2.0, 0.5]])  # the longest side is a diameter
    np.testing.assert_allclose(minimum_enclosing_circle(obtuse), [2.0, 0.0, 2.0], atol=1e-12)
    acute = np.array([[0.0, 0.0], [2.0, 0.0], [1.0, 1.5]])  # the circumcircle
    np.testing.assert_allclose(minimum_enclosing_circle(acute), [1, 5 / 12, 13 / 12], atol=1e-12)
    rng = np.random.default_rng(2)
    cloud = rng.normal(size=(500, 2))
    cx, cy, r = minimum_enclosing_circle(cloud)
    distance = np.hypot(cloud[:, 0] - cx, cloud[:, 1] - cy)
    assert distance.max() <= r * (1 + 1e-12) and np.sum(distance > r * (1 - 1e-9)) >= 2
    assert minimum_enclosing_circle(cloud) == (cx, cy, r)  # reproducible


def test_minimum_enclosing_circle_refuses_degenerate_points():
    with pytest.raises(ValueError, match="lie on a line"):
        minimum_enclosing_circle(np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]]))
    with pytest.raises(ValueError, match=r"points must have shape \(n_points >= 3, 2\)"):
        minimum_enclosing_circle(np.zeros((2, 2)))
    with pytest.raises(ValueError, match="points must be finite"):
        minimum_enclosing_circle(np.array([[0.0, 0.0], [1.0, 0.0], [np.nan, 1.0]]))


# -- arena estimation ---------------------------------------------------------------------------
def test_estimate_arena_tells_a_dish_from_a_tank():
    rng = np.random.default_rng(1)
    angle, radius = rng.uniform(0, 2 * np.pi, 4000), 6.0 * np.sqrt(rng.uniform(size=4000))
    dish = np.stack([3 + radius * np.cos(angle), -2 + radius * np.sin(angle)], axis=-1)
    arena = estimate_arena(from_arrays(dish[:, None, :], 10.0))
    assert arena.shape == "circle"
    np.testing.assert_allclose(
        [arena.params[k] for k in ("centre_x", "centre_y", "arena_radius")], [3, -2, 6], atol=0.05
    )
    assert isinstance(arena.term(1.0), CircularWall)
    tank = rng.uniform([0.0, 0.0], [12.0, 4.0], size=(4000, 2))
    tank[5] = np.nan  # a missing position is ignored
    arena = estimate_arena(from_arrays(tank[:, None, :], 10.0))
    assert arena.shape == "rectangle" and isinstance(arena.term(1.0), RectangularWall)
    np.testing.assert_allclose(
        [arena.params[k] for k in ("x_min", "x_max", "y_min", "y_max")], [0, 12, 0, 4], atol=0.02
    )
    forced = estimate_arena(from_arrays(tank[:, None, :], 10.0), "circle")
    assert forced.shape == "circle" and forced.area > arena.area
    p = arena.params
    inside, beyond = [6.0, p["y_min"] + 1.0], [p["x_max"] + 1.0, 2.0]
    np.testing.assert_allclose(arena.wall_distance(np.array([inside, beyond])), [1.0, -1.0])
    with pytest.raises(ValueError, match="shape must be 'auto', 'circle' or 'rectangle'"):
        estimate_arena(from_arrays(tank[:, None, :], 10.0), "square")
    with pytest.raises(ValueError, match="shape must be 'circle' or 'rectangle'"):
        Arena("square", {}, {})


def test_plot_arena_draws_every_track_and_the_wall():
    arena = Arena("circle", {"centre_x": 0.0, "centre_y": 0.0, "arena_radius": 5.0}, {})
    t = np.linspace(0, 6, 50)
    circles = np.stack([np.cos(t), np.sin(t)], -1)[:, None, :] * np.array([[4.0], [2.0]])
    tracks = from_arrays(circles, 10.0)  # two fish, ids "0" and "1"
    blocks = [TrajectorySet([tracks]), TrajectorySet([tracks.replace(instance="later")])]
    ax = plot_arena(Figure().subplots(), blocks, arena, 1.0, label="fish {}")
    labels = [line.get_label() for line in ax.get_lines()]
    assert len(labels) == 4 and labels[:2] == ["fish 0", "fish 1"]  # each fish labelled once
    assert not any(label.startswith("fish") for label in labels[2:])
    assert ax.collections  # the wall and its zone


# -- the wall terms -----------------------------------------------------------------------------
def test_circular_wall_is_zero_away_from_the_wall_and_points_inwards_near_it():
    term = CircularWall(centre_x=0.0, centre_y=0.0, arena_radius=10.0, distance=1.0)
    feature = term(
        _scene(
            [[9.5, 0.0], [0.5, 0.0], [9.5, 0.0], [0.0, -9.6], [9.5, 0.0]],
            [[1.0, 0.0], [1.0, 0.0], [0.0, 1.0], [0.6, -0.8], [-1.0, 0.0]],
        )
    )[0]
    np.testing.assert_allclose(feature[0], [-1.0, 0.0])  # near the wall, swimming at it: unit
    np.testing.assert_allclose(feature[1], [0.0, 0.0])  # in the middle
    np.testing.assert_allclose(feature[2], [0.0, 0.0], atol=1e-15)  # along the wall
    np.testing.assert_allclose(feature[3], [0.0, 0.8])  # at the wall, 37 degrees off head-on
    np.testing.assert_allclose(feature[4], [0.0, 0.0])  # leaving the wall


def test_circular_wall_without_approach_is_the_inward_unit_vector_near_the_wall():
    term = CircularWall(arena_radius=10.0, distance=1.0, approach=False)
    feature = term(_scene([[9.5, 0.0], [0.0, -9.2], [3.0, 4.0]], [[0.0, 1.0]] * 3))[0]
    np.testing.assert_allclose(feature, [[-1.0, 0.0], [0.0, 1.0], [0.0, 0.0]])
    np.testing.assert_allclose(np.linalg.norm(feature[:2], axis=1), 1.0)


def test_soft_wall_edge_is_one_half_at_the_distance():
    term = CircularWall(arena_radius=10.0, distance=1.0, width=0.5, approach=False)
    feature = term(_scene([[9.0, 0.0], [8.7, 0.0], [9.3, 0.0]], [[1.0, 0.0]] * 3))[0]
    np.testing.assert_allclose(feature[:, 0], [-0.5, 0.0, -1.0], atol=1e-12)


def test_rectangular_wall_pushes_off_the_near_walls_and_is_unit_in_a_corner():
    term = RectangularWall(x_min=0.0, x_max=10.0, y_min=0.0, y_max=5.0, distance=1.0)
    feature = term(
        _scene(
            [[9.5, 2.5], [5.0, 2.5], [9.5, 0.5], [0.5, 2.5]],
            [[1.0, 0.0], [1.0, 0.0], [SQRT_HALF, -SQRT_HALF], [0.0, 1.0]],
        )
    )[0]
    np.testing.assert_allclose(feature[0], [-1.0, 0.0])
    np.testing.assert_allclose(feature[1], [0.0, 0.0])
    # in the corner, swimming into it at 45 degrees to both walls: each pushes with 1/sqrt(2)
    np.testing.assert_allclose(feature[2], [-SQRT_HALF, SQRT_HALF])
    np.testing.assert_allclose(feature[3], [0.0, 0.0])  # along the left wall
    inward = RectangularWall(x_max=10.0, y_max=5.0, distance=1.0, approach=False)
    corner = inward(_scene([[9.5, 0.5]], [[1.0, 0.0]]))[0, 0]
    np.testing.assert_allclose(corner, [-SQRT_HALF, SQRT_HALF])  # two walls, scaled to length 1


@pytest.mark.parametrize("term", [CircularWall(arena_radius=10.0), RectangularWall()])
def test_wall_terms_are_nan_for_an_absent_fish(term):
    feature = term(_scene([[np.nan, np.nan], [9.5, 0.5]], [[1.0, 0.0], [1.0, 0.0]]))[0]
    assert np.isnan(feature[0]).all() and np.isfinite(feature[1]).all()


def test_wall_terms_are_force_terms_with_a_radius_and_checked_parameters():
    term = RectangularWall(x_max=12.0, distance=0.5)
    assert isinstance(term, ForceTerm) and term.name == "wall"
    assert RectangularWall.radius_params == CircularWall.radius_params == ("distance",)
    assert term.get_params()["x_max"] == 12.0
    library = ForceLibrary([Inertia(), term]).set_params(wall__distance=2.0)
    assert library["wall"].distance == 2.0
    with pytest.raises(ValueError, match="CircularWall distance must be a positive finite number, got 0.0"):
        CircularWall(distance=0.0)
    with pytest.raises(ValueError, match="CircularWall arena_radius must be a positive finite number"):
        CircularWall(arena_radius=-1.0)
    with pytest.raises(ValueError, match="RectangularWall needs x_min < x_max, got x_min=5.0"):
        RectangularWall(x_min=5.0, x_max=1.0)
    with pytest.raises(ValueError, match="RectangularWall width must be a non-negative finite number"):
        RectangularWall(width=-0.1)
    with pytest.raises(ValueError, match="RectangularWall approach must be True or False"):
        RectangularWall(approach="yes")
    with pytest.raises(ValueError, match="CircularWall centre_x must be a finite number"):
        CircularWall(centre_x=np.inf)
    with pytest.raises(ValueError, match="the term 'wall' needs the scene's previous_velocity"):
        CircularWall()(Scene(np.zeros((1, 1, 2))))


# -- one formula: the walls in the radius fit and in the rollouts of trajectory matching ---------


@pytest.mark.parametrize(
    "wall",
    [
        CircularWall(centre_x=0.5, centre_y=-0.5, arena_radius=9.0, distance=2.0, width=1.0),
        RectangularWall(x_min=-9.0, x_max=8.0, y_min=-8.0, y_max=9.0, distance=2.0, width=1.0),
        CircularWall(arena_radius=9.0, distance=2.0, width=1.0, approach=False),
    ],
)
def test_the_walls_formula_is_the_same_in_numpy_and_casadi(wall):
    rng = np.random.default_rng(3)
    positions = np.cumsum(rng.normal(0.0, 0.3, (80, 5, 2)), axis=0)
    positions = 8.0 * np.tanh(positions / 8.0)  # inside the tank, often near its walls
    library = ForceLibrary([Inertia(), wall])
    assert library_radii(library) == {"wall__distance": 2.0}
    data = from_arrays(positions, fps=10.0)
    moved = {"wall__distance": 2.7}
    np.testing.assert_allclose(
        radii_design(data, library, moved).X, with_radii(library, moved).design(data).X, rtol=0, atol=1e-12
    )
    scene = Scene(positions[1:], np.diff(positions, axis=0))
    np.testing.assert_allclose(rollout_features(scene, library), library.compute(scene), rtol=0, atol=1e-12)
