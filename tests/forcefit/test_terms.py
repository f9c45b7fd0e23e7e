"""Tests of forcefit.terms: the force terms of the mare model (thesis section 4.3) and the sheep.

The expected vectors are worked out by hand in the comments from the thesis's equations
(eqs. 2.1-2.3, 4.1-4.4 and the synchronisation rule) and the module's conventions: features are
unit vectors or means of unit vectors, zones are half-open [inner, outer), a zone that is empty
gives exactly zero, the herder is never a neighbour, absent agents (NaN position) are nobody's
neighbours and get NaN features, and coincident agents give zero vectors, never NaN.

The property tests compare every term with a plain-loop reference written here, and check that
relabelling, translating and rotating a scene act on the features as they must.
"""

from __future__ import annotations

import math
import pickle

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from sklearn.base import clone

from forcefit.terms import (
    BUILTIN_TERMS,
    CentreAttraction,
    DogRepulsion,
    ForceTerm,
    FunctionTerm,
    HerderRepulsion,
    Inertia,
    NeighbourAttraction,
    NeighbourRepulsion,
    Scene,
    StrombomRepulsion,
    Synchronisation,
    force_term,
    smootherstep,
    zone_gate,
)

SQ2 = math.sqrt(2.0)
SQ5 = math.sqrt(5.0)


def unit(x: float, y: float) -> list[float]:
    n = math.hypot(x, y)
    return [x / n, y / n]


def scene_of(positions, velocity=None, herder=None, moving=None, **kwargs) -> Scene:
    """A one-row scene from per-agent lists (the batch axis added here)."""
    positions = np.asarray(positions, dtype=float)[None]
    velocity = None if velocity is None else np.asarray(velocity, dtype=float)[None]
    herder = None if herder is None else np.asarray(herder, dtype=float)[None]
    moving = None if moving is None else np.asarray(moving, dtype=bool)[None]
    return Scene(positions, velocity, herder, moving, **kwargs)


# Configuration A, three mares: x0 = (0, 0), x1 = (1, 0), x2 = (0, 2).
# Distances: |x0 - x1| = 1, |x0 - x2| = 2, |x1 - x2| = sqrt(5).
A = [[0.0, 0.0], [1.0, 0.0], [0.0, 2.0]]
# Configuration B adds x3 = (5, 5): |x3 - x0| = sqrt(50), |x3 - x1| = sqrt(41), |x3 - x2| = sqrt(34).
B = [*A, [5.0, 5.0]]


# ---------------------------------------------------------------------------------------------
# Inertia


def test_inertia_is_the_heading_of_the_previous_velocity():
    scene = scene_of(A, velocity=[[3.0, 4.0], [0.0, 0.0], [0.0, -0.5]])
    feature = Inertia()(scene)
    np.testing.assert_allclose(feature[0], [[0.6, 0.8], [0.0, 0.0], [0.0, -1.0]], rtol=1e-15)
    assert feature.shape == (1, 3, 2)


# ---------------------------------------------------------------------------------------------
# HerderRepulsion (eq. 4.1) and DogRepulsion (eq. 2.3)

# Herder at the origin; agents at (3, 4) (distance 5), (9, 0) (9, exactly the default radius),
# (0, -8.9) (8.9), (0, 0) (on the herder) and (100, 0) (100).
HERD = [[3.0, 4.0], [9.0, 0.0], [0.0, -8.9], [0.0, 0.0], [100.0, 0.0]]


def test_herder_repulsion_hand_computed_and_half_open():
    scene = scene_of(HERD, herder=[0.0, 0.0])
    feature = HerderRepulsion(9.0)(scene)[0]
    # unit(x - H) inside the radius; the agent at exactly 9 is outside; the one on the herder
    # has a zero offset: zero, never NaN
    expected = [[0.6, 0.8], [0.0, 0.0], [0.0, -1.0], [0.0, 0.0], [0.0, 0.0]]
    np.testing.assert_allclose(feature, expected, rtol=1e-15, atol=0)


def test_herder_repulsion_with_infinite_radius_is_always_on():
    scene = scene_of(HERD, herder=[0.0, 0.0])
    feature = HerderRepulsion(math.inf)(scene)[0]
    expected = [[0.6, 0.8], [1.0, 0.0], [0.0, -1.0], [0.0, 0.0], [1.0, 0.0]]
    np.testing.assert_allclose(feature, expected, rtol=1e-15, atol=0)


def test_herder_repulsion_zero_beyond_the_radius():
    scene = scene_of(HERD, herder=[0.0, 0.0])
    # radius 5: the agent at exactly 5 is outside, so only the coincident one is "inside" (zero)
    np.testing.assert_array_equal(HerderRepulsion(5.0)(scene), np.zeros((1, 5, 2)))
    far = scene_of(HERD, herder=[1000.0, 1000.0])
    np.testing.assert_array_equal(HerderRepulsion(9.0)(far), np.zeros((1, 5, 2)))


def test_herder_repulsion_uses_each_rows_own_herder():
    positions = np.array([[[1.0, 0.0], [0.0, 1.0]], [[1.0, 0.0], [0.0, 1.0]]])
    herder = np.array([[0.0, 0.0], [1.0, 1.0]])
    feature = HerderRepulsion(3.0)(Scene(positions, herder=herder))
    # row 0: herder at the origin -> (1, 0) and (0, 1); row 1: herder at (1, 1) -> (0, -1), (-1, 0)
    np.testing.assert_allclose(feature, [[[1, 0], [0, 1]], [[0, -1], [-1, 0]]], rtol=1e-15)


def test_dog_repulsion_is_herder_repulsion_with_strombom_default():
    assert DogRepulsion().radius == 65.0
    assert DogRepulsion().name == "dog_repulsion"
    scene = scene_of(HERD, herder=[0.0, 0.0])
    np.testing.assert_array_equal(DogRepulsion(9.0)(scene), HerderRepulsion(9.0)(scene))


def test_an_absent_herder_gives_nan_not_no_force():
    positions = np.array([[[1.0, 0.0], [0.0, 1.0]], [[1.0, 0.0], [0.0, 1.0]]])
    herder = np.array([[0.0, 0.0], [np.nan, np.nan]])
    feature = HerderRepulsion(3.0)(Scene(positions, herder=herder))
    np.testing.assert_allclose(feature[0], [[1, 0], [0, 1]])
    assert np.isnan(feature[1]).all()


# ---------------------------------------------------------------------------------------------
# NeighbourRepulsion (eq. 4.2) and StrombomRepulsion (eq. 2.2)


def test_neighbour_repulsion_mean_of_unit_vectors_hand_computed():
    feature = NeighbourRepulsion(4.0)(scene_of(A))[0]
    # everybody within 4 of everybody.
    # x0: mean of unit(x0 - x1) = (-1, 0) and unit(x0 - x2) = (0, -1)            -> (-1/2, -1/2)
    # x1: mean of unit(x1 - x0) = (1, 0) and unit(x1 - x2) = (1, -2)/sqrt5
    # x2: mean of unit(x2 - x0) = (0, 1) and unit(x2 - x1) = (-1, 2)/sqrt5
    expected = [
        [-0.5, -0.5],
        [(1 + 1 / SQ5) / 2, (-2 / SQ5) / 2],
        [(-1 / SQ5) / 2, (1 + 2 / SQ5) / 2],
    ]
    np.testing.assert_allclose(feature, expected, rtol=1e-14, atol=1e-15)


def test_strombom_repulsion_unit_of_the_sum_hand_computed():
    feature = StrombomRepulsion(4.0)(scene_of(A))[0]
    # eq. 2.2 sums the same unit vectors; the feature is the sum scaled to length 1
    expected = [
        unit(-1.0, -1.0),
        unit(1 + 1 / SQ5, -2 / SQ5),
        unit(-1 / SQ5, 1 + 2 / SQ5),
    ]
    np.testing.assert_allclose(feature, expected, rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(
        NeighbourRepulsion(4.0, normalise="unit")(scene_of(A))[0], expected, rtol=1e-14
    )


def test_strombom_sum_and_thesis_mean_differ_in_magnitude_not_direction():
    # x0 at the origin with neighbours at (-1, 1) and (-1, -1):
    # unit(x0 - x1) = (1, -1)/sqrt2, unit(x0 - x2) = (1, 1)/sqrt2, sum = (sqrt2, 0).
    # eq. 4.2 (mean): (1/sqrt2, 0), length 1/sqrt2; eq. 2.2 scaled to a unit vector: (1, 0).
    scene = scene_of([[0.0, 0.0], [-1.0, 1.0], [-1.0, -1.0]])
    mean = NeighbourRepulsion(3.0)(scene)[0, 0]
    strombom = StrombomRepulsion(3.0)(scene)[0, 0]
    np.testing.assert_allclose(mean, [1 / SQ2, 0.0], rtol=1e-15, atol=1e-16)
    np.testing.assert_allclose(strombom, [1.0, 0.0], rtol=1e-15, atol=1e-16)
    assert abs(np.linalg.norm(mean) - 1 / SQ2) < 1e-15
    np.testing.assert_allclose(mean / np.linalg.norm(mean), strombom, atol=1e-15)


def test_neighbour_repulsion_radius_is_exclusive():
    # with radius 1, x1 is at exactly 1 from x0 and nobody else is closer: every zone is empty
    np.testing.assert_array_equal(NeighbourRepulsion(1.0)(scene_of(A)), np.zeros((1, 3, 2)))
    np.testing.assert_array_equal(StrombomRepulsion(1.0)(scene_of(A)), np.zeros((1, 3, 2)))
    # with radius 1.5: x0 and x1 repel each other; x2 (2 and sqrt5 away) has an empty zone
    feature = NeighbourRepulsion(1.5)(scene_of(A))[0]
    np.testing.assert_allclose(feature, [[-1.0, 0.0], [1.0, 0.0], [0.0, 0.0]], rtol=1e-15)
    assert np.all(feature[2] == 0.0)


def test_repulsion_from_coincident_neighbours_is_zero_and_counts_in_the_mean():
    # x0, x1, x2 on the same spot, x3 at (1, 0). For x0: unit(x0 - x1) = unit(x0 - x2) = 0
    # (coincident: zero, never NaN) and unit(x0 - x3) = (-1, 0). Following the docstring
    # literally (the mean over the n_rep neighbours in the zone), n_rep = 3: (-1/3, 0).
    # Strömbom's unit sum is unaffected: (-1, 0). x3 is repelled by three agents at (0, 0): (1, 0).
    scene = scene_of([[0.0, 0.0], [0.0, 0.0], [0.0, 0.0], [1.0, 0.0]])
    mean = NeighbourRepulsion(2.0)(scene)[0]
    np.testing.assert_allclose(mean[:3], [[-1 / 3, 0.0]] * 3, rtol=1e-15)
    np.testing.assert_allclose(mean[3], [1.0, 0.0], rtol=1e-15)
    np.testing.assert_allclose(StrombomRepulsion(2.0)(scene)[0, :3], [[-1.0, 0.0]] * 3)
    # with nobody else around, coincident agents give exactly zero
    alone = scene_of([[2.0, 3.0], [2.0, 3.0]])
    np.testing.assert_array_equal(NeighbourRepulsion(2.0)(alone), np.zeros((1, 2, 2)))
    np.testing.assert_array_equal(StrombomRepulsion(2.0)(alone), np.zeros((1, 2, 2)))


def test_strombom_repulsion_defaults():
    term = StrombomRepulsion()
    assert term.radius == 2.0
    assert term.name == "repulsion"
    assert term.normalise == "unit"
    assert NeighbourRepulsion().radius == 4.0
    assert NeighbourRepulsion().normalise == "mean"


# ---------------------------------------------------------------------------------------------
# NeighbourAttraction (eq. 4.3)


def test_neighbour_attraction_hand_computed():
    feature = NeighbourAttraction(1.5, 3.0)(scene_of(A))[0]
    # zone [1.5, 3): x0 sees x2 (2): unit(x2 - x0) = (0, 1); x1 sees x2 (sqrt5): (-1, 2)/sqrt5;
    # x2 sees x0 (2) and x1 (sqrt5): mean of (0, -1) and (1, -2)/sqrt5. x0-x1 (1) is too close.
    expected = [
        [0.0, 1.0],
        [-1 / SQ5, 2 / SQ5],
        [(1 / SQ5) / 2, (-1 - 2 / SQ5) / 2],
    ]
    np.testing.assert_allclose(feature, expected, rtol=1e-14, atol=1e-15)


def test_neighbour_attraction_zone_is_half_open():
    feature = NeighbourAttraction(1.0, 2.0)(scene_of(A))[0]
    # x0-x1 at exactly 1 = inner: inside; x0-x2 at exactly 2 = outer: outside; sqrt5 outside
    np.testing.assert_allclose(feature, [[1.0, 0.0], [-1.0, 0.0], [0.0, 0.0]], rtol=1e-15)
    # zone [0.5, 1): x0-x1 at 1 is on the outer edge: all zones empty, exactly zero
    np.testing.assert_array_equal(NeighbourAttraction(0.5, 1.0)(scene_of(A)), np.zeros((1, 3, 2)))
    # 3-4-5: a neighbour at exactly 5 is inside [5, 7) and outside [4, 5)
    diag = scene_of([[0.0, 0.0], [3.0, 4.0]])
    np.testing.assert_allclose(NeighbourAttraction(5.0, 7.0)(diag)[0], [[0.6, 0.8], [-0.6, -0.8]])
    np.testing.assert_array_equal(NeighbourAttraction(4.0, 5.0)(diag), np.zeros((1, 2, 2)))


def test_neighbour_attraction_from_zero_counts_coincident_neighbours_as_zero_vectors():
    # inner = 0: a coincident neighbour is in the zone; its unit vector is zero, not NaN
    scene = scene_of([[0.0, 0.0], [0.0, 0.0], [0.0, 2.0]])
    feature = NeighbourAttraction(0.0, 3.0)(scene)[0]
    assert np.isfinite(feature).all()
    # x0: mean of 0 (x1) and unit(x2 - x0) = (0, 1) -> (0, 1/2)
    np.testing.assert_allclose(feature[0], [0.0, 0.5], rtol=1e-15)
    # x2: mean of (0, -1) twice -> (0, -1)
    np.testing.assert_allclose(feature[2], [0.0, -1.0], rtol=1e-15)


# ---------------------------------------------------------------------------------------------
# Synchronisation


# Configuration C: x0 = (0, 0) moving along (1, 0); x1 = (1, 0) standing still; x2 = (0, 3)
# moving along (2, 2); x3 = (12, 0) moving along (-1, 0), 11 or more from everybody.
C_POS = [[0.0, 0.0], [1.0, 0.0], [0.0, 3.0], [12.0, 0.0]]
C_VEL = [[1.0, 0.0], [0.0, 0.0], [2.0, 2.0], [-1.0, 0.0]]


def test_synchronisation_takes_the_nearest_moving_neighbour():
    feature = Synchronisation(10.0)(scene_of(C_POS, C_VEL))[0]
    # x0: its nearest neighbour x1 (1) is not moving; the nearest moving one is x2 (3):
    #     unit((2, 2)) = (1, 1)/sqrt2
    # x1: nearest moving x0 (1): (1, 0)   (x1 itself standing still does not matter)
    # x2: x0 (3) moving; x1 (sqrt10) not moving: (1, 0)
    # x3: everybody is 11 or more away: zero
    expected = [[1 / SQ2, 1 / SQ2], [1.0, 0.0], [1.0, 0.0], [0.0, 0.0]]
    np.testing.assert_allclose(feature, expected, rtol=1e-15, atol=0)
    assert np.all(feature[3] == 0.0)


def test_synchronisation_radius_is_exclusive():
    feature = Synchronisation(3.0)(scene_of(C_POS, C_VEL))[0]
    # radius 3: x2 is at exactly 3 from x0, so x0 (whose only closer neighbour x1 stands still)
    # and x2 both have no moving neighbour in the zone; x1 still sees x0
    np.testing.assert_allclose(feature, [[0, 0], [1, 0], [0, 0], [0, 0]], rtol=1e-15, atol=0)


def test_synchronisation_respects_an_explicit_moving_mask():
    # x2 moved, but the caller says it does not count as moving (e.g. below a speed threshold)
    scene = scene_of(C_POS, C_VEL, moving=[True, False, False, True])
    feature = Synchronisation(10.0)(scene)[0]
    np.testing.assert_allclose(feature, [[0, 0], [1, 0], [1, 0], [0, 0]], rtol=1e-15, atol=0)


def test_synchronisation_ignores_absent_neighbours():
    # an absent agent with a velocity right next to x0 is nobody's neighbour
    positions = [*C_POS, [np.nan, np.nan]]
    velocity = [*C_VEL, [0.0, -1.0]]
    feature = Synchronisation(10.0)(scene_of(positions, velocity))[0]
    np.testing.assert_allclose(feature[:4], Synchronisation(10.0)(scene_of(C_POS, C_VEL))[0])
    assert np.isnan(feature[4]).all()


# ---------------------------------------------------------------------------------------------
# CentreAttraction (eqs. 2.1, 4.4)


def test_centre_attraction_global_hand_computed_and_herder_excluded():
    # COM of A = (1/3, 2/3): x0 -> unit(1/3, 2/3) = (1, 2)/sqrt5; x1 -> unit(-2/3, 2/3);
    # x2 -> unit(1/3, -4/3)
    expected = [unit(1, 2), unit(-1, 1), unit(1, -4)]
    np.testing.assert_allclose(CentreAttraction()(scene_of(A))[0], expected, rtol=1e-14)
    # a herder far away would drag a centre that included it; the centre excludes the herder
    with_herder = scene_of(A, herder=[30.0, -40.0])
    np.testing.assert_allclose(CentreAttraction()(with_herder)[0], expected, rtol=1e-14)


def test_centre_attraction_local_centre_hand_computed():
    scene = scene_of(B)
    # k = 1: the nearest neighbour. x0 -> x1 (1): (1, 0); x1 -> x0: (-1, 0);
    # x2 -> x0 (2 < sqrt5): (0, -1); x3 -> x2 (sqrt34): unit(-5, -3)
    np.testing.assert_allclose(
        CentreAttraction(n_neighbours=1)(scene)[0],
        [[1, 0], [-1, 0], [0, -1], unit(-5, -3)],
        rtol=1e-14,
    )
    # k = 2, the agent itself excluded. x0: x1, x2 -> centre (0.5, 1) -> unit(0.5, 1);
    # x1: x0, x2 -> (0, 1) -> unit(-1, 1); x2: x0, x1 -> (0.5, 0) -> unit(0.5, -2);
    # x3: x2, x1 -> (0.5, 1) -> unit(-4.5, -4)   (with x3 itself it would be unit(-3, -8/3))
    np.testing.assert_allclose(
        CentreAttraction(n_neighbours=2)(scene)[0],
        [unit(0.5, 1), unit(-1, 1), unit(0.5, -2), unit(-4.5, -4)],
        rtol=1e-14,
    )


@pytest.mark.parametrize("method", ["auto", "dense", "tree"])
def test_local_centre_uses_each_frames_own_neighbours(method):
    # two frames. Frame 0: x0 = (0, 5), x1 = (0, 0), x2 = (10, 0); x2's nearest is x1 (10 < sqrt125)
    # -> unit(x1 - x2) = (-1, 0); x0 -> x1: (0, -1); x1 -> x0 (5 < 10): (0, 1).
    # Frame 1: x0 = (0, 0), x1 = (5, 5), x2 = (0, 5); x0 -> x2 (5 < sqrt50): (0, 1);
    # x1 -> x2 (5 < sqrt50): (-1, 0); x2 -> tie at 5 between x0 and x1, either way a unit vector.
    positions = np.array(
        [[[0.0, 5.0], [0.0, 0.0], [10.0, 0.0]], [[0.0, 0.0], [5.0, 5.0], [0.0, 5.0]]]
    )
    feature = CentreAttraction(n_neighbours=1)(Scene(positions, neighbour_method=method))
    np.testing.assert_allclose(feature[0], [[0, -1], [0, 1], [-1, 0]], atol=1e-15)
    np.testing.assert_allclose(feature[1, :2], [[0, 1], [-1, 0]], atol=1e-15)
    assert feature[1, 2].tolist() in ([0.0, -1.0], [1.0, 0.0])


def test_centre_attraction_with_all_others_as_neighbours_points_to_the_global_centre():
    # the centre of the n - 1 others lies on the line from x_i through the global COM:
    # centre_others - x_i = n/(n - 1) (COM - x_i), so the unit vectors agree; k larger than
    # n - 1 is clipped to n - 1
    scene = scene_of(B)
    expected = CentreAttraction()(scene)
    np.testing.assert_allclose(CentreAttraction(n_neighbours=3)(scene), expected, rtol=1e-14)
    np.testing.assert_allclose(CentreAttraction(n_neighbours=10)(scene), expected, rtol=1e-14)


def test_centre_attraction_at_the_centre_is_zero():
    # x1 sits exactly on the centre of mass of a symmetric group: zero, never NaN
    scene = scene_of([[-1.0, 0.0], [0.0, 0.0], [1.0, 0.0]])
    feature = CentreAttraction()(scene)[0]
    np.testing.assert_array_equal(feature[1], [0.0, 0.0])
    np.testing.assert_allclose(feature[[0, 2]], [[1, 0], [-1, 0]])
    one = scene_of([[4.0, 4.0]])
    np.testing.assert_array_equal(CentreAttraction()(one), np.zeros((1, 1, 2)))


# ---------------------------------------------------------------------------------------------
# soft zone edges (width > 0); width = 0 is the thesis's hard edge, tested above


def S(s: float) -> float:
    """Smootherstep 6s^5 - 15s^4 + 10s^3, written out for the expected values."""
    return 6 * s**5 - 15 * s**4 + 10 * s**3


def test_smootherstep_and_zone_gate_values():
    np.testing.assert_array_equal(
        smootherstep(np.array([-1.0, 0.0, 0.5, 1.0, 2.0])), [0, 0, 0.5, 1, 1]
    )
    # hard edge: half-open, NaN distances are outside (no warning)
    np.testing.assert_array_equal(
        zone_gate(np.array([3.9, 4.0, 4.1, np.nan]), 4.0, 0.0), [1, 0, 0, 0]
    )
    # soft edge of width 2 around 4: 1 up to 3, 1/2 at 4, 0 from 5 on
    d = np.array([0.0, 3.0, 3.5, 4.0, 4.5, 5.0, 9.0])
    expected = [1.0, 1.0, S(0.75), 0.5, S(0.25), 0.0, 0.0]
    np.testing.assert_allclose(zone_gate(d, 4.0, 2.0), expected, rtol=1e-15, atol=1e-16)
    np.testing.assert_array_equal(zone_gate(np.array([1.0, 1e9]), math.inf, 2.0), [1.0, 1.0])


def test_zone_gate_is_a_monotone_c2_step():
    d = np.linspace(2.0, 6.0, 4001)
    g = zone_gate(d, 4.0, 2.0)
    assert np.all(np.diff(g) <= 0.0)
    # symmetric about the radius: g(r - t) + g(r + t) = 1
    np.testing.assert_allclose(g + g[::-1], 1.0, atol=1e-15)
    # first and second derivatives vanish at both ends of the edge (C2 joins to 0 and 1)
    h = 1e-4
    for edge in (3.0, 5.0):
        g3 = zone_gate(np.array([edge - h, edge, edge + h]), 4.0, 2.0)
        assert abs(g3[2] - g3[0]) / (2 * h) < 1e-6
        assert abs(g3[2] - 2 * g3[1] + g3[0]) / h**2 < 1e-3


def test_soft_herder_repulsion_hand_computed():
    # herder at the origin, radius 9, width 2: agents at 7.5 (weight 1), 9 (1/2), 9.5
    # (S((10 - 9.5)/2) = S(0.25)) and 10 (0)
    scene = scene_of([[7.5, 0.0], [0.0, 9.0], [-9.5, 0.0], [0.0, -10.0]], herder=[0.0, 0.0])
    feature = HerderRepulsion(9.0, width=2.0)(scene)[0]
    expected = [[1.0, 0.0], [0.0, 0.5], [-S(0.25), 0.0], [0.0, 0.0]]
    np.testing.assert_allclose(feature, expected, rtol=1e-14, atol=1e-16)


def test_soft_neighbour_repulsion_weighted_mean_hand_computed():
    # x0 at the origin; x1 at (-2, 0), deep inside radius 4 (weight 1); x2 at (0, -4), on the
    # radius (weight 1/2), width 2. Mean = (1 * (1, 0) + 1/2 * (0, 1)) / max(1, 1 + 1/2)
    scene = scene_of([[0.0, 0.0], [-2.0, 0.0], [0.0, -4.0]])
    feature = NeighbourRepulsion(4.0, width=2.0)(scene)[0, 0]
    np.testing.assert_allclose(feature, [1 / 1.5, 0.5 / 1.5], rtol=1e-14)
    # one neighbour alone on the edge: max(1, 1/2) = 1, so the feature fades to half
    alone = scene_of([[0.0, 0.0], [0.0, -4.0]])
    np.testing.assert_allclose(
        NeighbourRepulsion(4.0, width=2.0)(alone)[0, 0], [0.0, 0.5], rtol=1e-14
    )


def test_soft_neighbour_attraction_hand_computed():
    # zone [4, 7), width 2: a neighbour at 4 has weight (1 - 1/2) * 1 = 1/2, at 5.5 weight 1,
    # at 7 weight 1 * 1/2, at 2 weight 0 (well inside the inner edge)
    for d, w in ((4.0, 0.5), (5.5, 1.0), (7.0, 0.5), (2.0, 0.0), (8.0, 0.0)):
        scene = scene_of([[0.0, 0.0], [d, 0.0]])
        feature = NeighbourAttraction(4.0, 7.0, width=2.0)(scene)[0]
        np.testing.assert_allclose(feature, [[w, 0.0], [-w, 0.0]], rtol=1e-14, atol=1e-16)


def test_soft_synchronisation_hand_computed():
    # the nearest moving neighbour is weighted by its gate: radius 10, width 2; a moving
    # neighbour at 10 (weight 1/2) heading (0, 3); a standing neighbour at 1 is ignored
    scene = scene_of([[0.0, 0.0], [10.0, 0.0], [1.0, 0.0]], [[1.0, 0.0], [0.0, 3.0], [0.0, 0.0]])
    feature = Synchronisation(10.0, width=2.0)(scene)[0]
    np.testing.assert_allclose(feature[0], [0.0, 0.5], rtol=1e-14)
    far = scene_of([[0.0, 0.0], [11.0, 0.0]], [[1.0, 0.0], [0.0, 3.0]])
    np.testing.assert_array_equal(Synchronisation(10.0, width=2.0)(far), np.zeros((1, 2, 2)))


@pytest.mark.parametrize(
    "term",
    [
        HerderRepulsion(4.0, width=1.0),
        NeighbourRepulsion(4.0, width=1.0),
        NeighbourRepulsion(4.0, normalise="unit", width=1.0),
        NeighbourAttraction(2.0, 4.0, width=1.0),
        Synchronisation(4.0, width=1.0),
    ],
    ids=lambda t: repr(t),
)
def test_soft_edges_make_features_continuous_in_the_distance(term):
    # zone_gate: with width > 0 responses fade rather than switch. Move one neighbour (or the
    # herder) from 3 to 5 in steps of 0.001 across the edge at 4: the feature must not jump.
    steps = np.linspace(3.0, 5.0, 2001)
    n = steps.size
    other = np.stack([steps, np.zeros(n)], axis=1)  # the neighbour, or the herder
    if term.requires_herder:
        scene = Scene(np.zeros((n, 1, 2)), herder=other)
    else:
        positions = np.stack([np.zeros((n, 2)), other], axis=1)
        velocity = np.tile([[1.0, 0.0], [0.0, 1.0]], (n, 1, 1))
        scene = Scene(positions, velocity)
    feature = term(scene)[:, 0]
    jump = np.abs(np.diff(feature, axis=0)).max()
    assert jump < 0.01, f"largest change of the feature over a step of 0.001: {jump}"
    np.testing.assert_array_equal(feature[-1], [0.0, 0.0])  # outside the edge


def test_width_validation_and_interaction_radius():
    for cls in (HerderRepulsion, NeighbourRepulsion, Synchronisation):
        with pytest.raises(ValueError, match=f"{cls.__name__} width must be a non-negative finite number, got -1.0"):
            cls(width=-1.0)
        with pytest.raises(ValueError, match=f"{cls.__name__} width must be a non-negative finite number, got nan"):
            cls(width=math.nan)
    with pytest.raises(ValueError, match="HerderRepulsion radius must be a positive number, got 0"):
        HerderRepulsion(radius=0)
    assert HerderRepulsion(radius=math.inf).radius == math.inf
    with pytest.raises(ValueError, match="NeighbourAttraction width must be a non-negative finite number"):
        NeighbourAttraction(width=-0.5)
    assert NeighbourRepulsion(4.0, width=2.0).interaction_radius == 5.0
    assert NeighbourAttraction(4.0, 7.0, width=1.0).interaction_radius == 7.5
    assert Synchronisation(10.0, width=2.0).interaction_radius == 11.0
    term = NeighbourRepulsion(4.0, width=2.0)
    assert clone(term) == term and clone(term).width == 2.0


# ---------------------------------------------------------------------------------------------
# empty zones, coincident agents, absent agents


def all_terms() -> list[ForceTerm]:
    """One of every built-in term (two variants of some), with radii used in the tests below."""
    return [
        Inertia(),
        HerderRepulsion(9.0),
        HerderRepulsion(math.inf, name="herder_everywhere"),
        DogRepulsion(5.0),
        NeighbourRepulsion(4.0),
        NeighbourRepulsion(3.0, normalise="unit", name="repulsion_unit"),
        StrombomRepulsion(2.0, name="strombom"),
        NeighbourAttraction(4.0, 7.0),
        NeighbourAttraction(0.0, 3.0, name="attraction_from_zero"),
        Synchronisation(10.0),
        CentreAttraction(),
        CentreAttraction(n_neighbours=2, name="local_centre"),
        # soft zone edges
        HerderRepulsion(9.0, width=2.0, name="herder_repulsion_soft"),
        NeighbourRepulsion(4.0, width=1.0, name="repulsion_soft"),
        NeighbourAttraction(4.0, 7.0, width=1.5, name="attraction_soft"),
        NeighbourAttraction(0.0, 3.0, width=1.0, name="attraction_from_zero_soft"),
        Synchronisation(6.0, width=2.0, name="synchronisation_soft"),
    ]


NEIGHBOUR_TERMS = [
    NeighbourRepulsion(4.0),
    StrombomRepulsion(4.0),
    NeighbourAttraction(4.0, 7.0),
    NeighbourAttraction(0.0, 7.0),
    Synchronisation(10.0),
]


@pytest.mark.parametrize("term", NEIGHBOUR_TERMS, ids=lambda t: repr(t))
def test_neighbour_terms_are_exactly_zero_when_everybody_is_far_apart(term):
    positions = [[0.0, 0.0], [50.0, 0.0], [0.0, 50.0], [-50.0, -50.0]]
    velocity = [[1.0, 0.0]] * 4
    feature = term(scene_of(positions, velocity))
    np.testing.assert_array_equal(feature, np.zeros((1, 4, 2)))


def test_coincident_agents_and_herder_give_no_nan_or_inf():
    # three agents and the herder on one spot, a fourth 1 away, one agent without velocity
    positions = [[2.0, 2.0], [2.0, 2.0], [2.0, 2.0], [3.0, 2.0]]
    velocity = [[0.0, 0.0], [1.0, 1.0], [1.0, 1.0], [0.0, 0.0]]
    scene = scene_of(positions, velocity, herder=[2.0, 2.0])
    for term in all_terms():
        feature = term(scene)
        assert np.isfinite(feature).all(), term
        norms = np.linalg.norm(feature, axis=-1)
        assert np.all(norms <= 1.0 + 1e-12), term


def test_absent_agents_are_nobodys_neighbours_and_get_nan_features():
    # B with a fifth agent absent at the origin's doorstep (it has a velocity, but no position)
    velocity = [[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]]
    full = scene_of([*B, [np.nan, np.nan]], [*velocity, [1.0, 1.0]], herder=[1.0, 1.0])
    reduced = scene_of(B, velocity, herder=[1.0, 1.0])
    for term in all_terms():
        if term.name == "local_centre":
            continue  # tested on its own below
        got = term(full)
        assert np.isnan(got[0, 4]).all(), term
        np.testing.assert_allclose(got[0, :4], term(reduced)[0], rtol=1e-14, atol=1e-15)


def test_absent_agents_in_the_centre_of_mass_and_per_row():
    # row 0: x2 absent -> COM of x0, x1 = (0.5, 0); row 1: everybody present
    positions = np.array([A, A])
    positions[0, 2] = np.nan
    feature = CentreAttraction()(Scene(positions))
    np.testing.assert_allclose(feature[0, :2], [[1, 0], [-1, 0]], rtol=1e-15)
    assert np.isnan(feature[0, 2]).all()
    np.testing.assert_allclose(feature[1], [unit(1, 2), unit(-1, 1), unit(1, -4)], rtol=1e-14)


def test_local_centre_with_absent_agents_follows_the_scene_convention():
    # Scene: "a non-finite position marks an agent as absent: it is nobody's neighbour ... and
    # its own features are NaN". B with x1 absent, k = 1: x0 -> x2 (2): (0, 1);
    # x2 -> x0: (0, -1); x3 -> x2 (sqrt34): unit(-5, -3); x1 -> NaN
    positions = np.array(B, dtype=float)
    positions[1] = np.nan
    feature = CentreAttraction(n_neighbours=1)(scene_of(positions))[0]
    assert np.isnan(feature[1]).all()
    np.testing.assert_allclose(feature[[0, 2, 3]], [[0, 1], [0, -1], unit(-5, -3)], rtol=1e-14)


def test_absent_agents_with_missing_velocity():
    # the first frame of a recording has no previous velocity (NaN): Inertia is NaN there, and
    # an agent with NaN velocity does not count as moving for its neighbours
    velocity = [[np.nan, np.nan], [0.0, 1.0], [1.0, 0.0]]
    scene = scene_of(A, velocity)
    assert np.isnan(Inertia()(scene)[0, 0]).all()
    sync = Synchronisation(10.0)(scene)[0]
    # x1 sees x0 (1, not moving) and x2 (sqrt5, moving): (1, 0); x2 sees x0 (2, not moving), x1
    np.testing.assert_allclose(sync[1:], [[1.0, 0.0], [0.0, 1.0]], rtol=1e-15)
    assert np.isfinite(sync).all()


# ---------------------------------------------------------------------------------------------
# the neighbour search is shared: results must not depend on what was searched before


def test_terms_do_not_depend_on_an_earlier_larger_neighbour_search():
    rng = np.random.default_rng(4)
    positions = rng.uniform(0, 8, size=(6, 9, 2))
    velocity = rng.normal(size=(6, 9, 2))
    for term in NEIGHBOUR_TERMS:
        fresh = term(Scene(positions, velocity))
        shared = Scene(positions, velocity)
        shared.prepare_neighbours(12.0)
        np.testing.assert_array_equal(term(shared), fresh)


@pytest.mark.parametrize("radius", [2.5, 9.0, 10.0])
def test_terms_at_the_radius_do_not_depend_on_an_earlier_larger_search(radius):
    # pairs placed at distance `radius` by trigonometry: rounding puts some just inside and some
    # exactly on the radius. A term evaluated on a fresh scene and on a scene that had already
    # searched further (as a library does, once for all terms) must give the same feature.
    rng = np.random.default_rng(int(10 * radius))
    n = 200
    start = rng.uniform(-3, 3, size=(n, 2))
    angle = rng.uniform(0, 2 * np.pi, size=n)
    end = start + radius * np.stack([np.cos(angle), np.sin(angle)], axis=1)
    positions = np.stack([start, end], axis=1)
    velocity = np.ones_like(positions)
    for term in (
        NeighbourRepulsion(radius),
        NeighbourAttraction(1.0, radius),
        Synchronisation(radius),
    ):
        fresh = term(Scene(positions, velocity))
        shared = Scene(positions, velocity)
        shared.prepare_neighbours(radius + 1.0)
        differ = int(np.any(term(shared) != fresh, axis=(1, 2)).sum())
        assert differ == 0, f"{term!r}: {differ} of {n} scenes differ after a larger search"


# ---------------------------------------------------------------------------------------------
# plain-loop reference of every term, with a flag for floating-point-fragile configurations

SMALL = 1e-3  # offsets shorter than this (but not zero) make a unit vector fragile
TIE = 1e-6  # distances closer than this to a hard radius, or to each other, are fragile


def _unit_ref(v: np.ndarray, fragile: list[bool]) -> np.ndarray:
    n = math.hypot(v[0], v[1])
    if 1e-13 <= n <= SMALL:
        fragile.append(True)
    return v / n if n > 1e-12 else np.zeros(2)


def _gate_ref(d: float, radius: float, width: float) -> float:
    """1 inside, 0 outside; a soft edge falls as 6s^5 - 15s^4 + 10s^3, s = (r + w/2 - d) / w."""
    if width == 0.0:
        return 1.0 if d < radius else 0.0
    if math.isinf(radius):
        return 1.0
    s = min(1.0, max(0.0, (radius + width / 2 - d) / width))
    return 6 * s**5 - 15 * s**4 + 10 * s**3


def reference(term: ForceTerm, positions, velocity, herder, moving) -> tuple[np.ndarray, bool]:
    """The feature of ``term`` by loops over rows and agents, and whether it is fragile.

    Fragile: a distance within TIE of a hard radius, two candidate neighbours (of
    Synchronisation, of the local centre) at distances within TIE of each other, or a vector to
    be normalised shorter than SMALL but not zero. There, floating-point error after a rotation
    or translation may legitimately flip a decision.
    """
    n_batch, n_agents, _ = positions.shape
    out = np.full((n_batch, n_agents, 2), np.nan)
    fragile: list[bool] = []
    width = float(getattr(term, "width", 0.0))

    def near(d: float, radius: float) -> bool:
        return width == 0.0 and math.isfinite(radius) and abs(d - radius) < TIE

    for b in range(n_batch):
        present = [a for a in range(n_agents) if np.isfinite(positions[b, a]).all()]
        for i in present:
            x = positions[b, i]
            others = [j for j in present if j != i]
            dist = {j: math.hypot(*(x - positions[b, j])) for j in others}
            if any(0.0 < d < SMALL for d in dist.values()):
                fragile.append(True)
            if isinstance(term, Inertia):
                out[b, i] = _unit_ref(velocity[b, i], fragile)
            elif isinstance(term, HerderRepulsion):
                offset = x - herder[b]
                d = math.hypot(*offset)
                fragile.append(near(d, term.radius) or 0.0 < d < SMALL)
                out[b, i] = _gate_ref(d, term.radius, width) * _unit_ref(offset, fragile)
            elif isinstance(term, NeighbourRepulsion):
                # eq. 4.2: the mean of unit(x_i - x_j) over the zone (weighted by the soft gate),
                # or eq. 2.2: their sum scaled to a unit vector
                fragile.extend(near(dist[j], term.radius) for j in others)
                weight = {j: _gate_ref(dist[j], term.radius, width) for j in others}
                total = sum(
                    (weight[j] * _unit_ref(x - positions[b, j], fragile) for j in others),
                    np.zeros(2),
                )
                if term.normalise == "unit":
                    out[b, i] = _unit_ref(total, fragile)
                else:
                    out[b, i] = total / max(1.0, sum(weight.values()))
            elif isinstance(term, NeighbourAttraction):
                # eq. 4.3: the mean of unit(x_j - x_i) over inner <= d < outer
                fragile.extend(
                    near(dist[j], term.outer) or (term.inner > 0 and near(dist[j], term.inner))
                    for j in others
                )
                weight = {}
                for j in others:
                    if width == 0.0:
                        weight[j] = 1.0 if term.inner <= dist[j] < term.outer else 0.0
                    else:
                        outer_gate = _gate_ref(dist[j], term.outer, width)
                        inner_gate = (
                            _gate_ref(dist[j], term.inner, width) if term.inner > 0 else 0.0
                        )
                        weight[j] = outer_gate * (1.0 - inner_gate)
                total = sum(
                    (weight[j] * _unit_ref(positions[b, j] - x, fragile) for j in others),
                    np.zeros(2),
                )
                out[b, i] = total / max(1.0, sum(weight.values()))
            elif isinstance(term, Synchronisation):
                # the heading of the nearest moving neighbour in the zone
                reach = term.radius + width / 2
                fragile.extend(near(dist[j], term.radius) for j in others)
                candidates = sorted(
                    (dist[j], j) for j in others if moving[b, j] and dist[j] < reach
                )
                headings = [_unit_ref(velocity[b, j], fragile) for _, j in candidates]
                if len(candidates) > 1 and candidates[1][0] - candidates[0][0] < TIE:
                    # a tie for the nearest, between different headings: the index decides
                    fragile.append(not np.allclose(headings[0], headings[1], rtol=0, atol=1e-12))
                if candidates:
                    gate = _gate_ref(candidates[0][0], term.radius, width)
                    out[b, i] = gate * headings[0]
                else:
                    out[b, i] = 0.0
            elif isinstance(term, CentreAttraction):
                # eqs. 2.1, 4.4: towards the centre of the present followers, or of the k nearest
                if term.n_neighbours is None:
                    centre = positions[b, present].mean(axis=0)
                else:
                    k = min(term.n_neighbours, n_agents - 1)
                    ranked = sorted(others, key=lambda j: (dist[j], j))
                    if k < len(ranked):
                        d_in, d_out = dist[ranked[k - 1]], dist[ranked[k]]
                        same_spot = np.array_equal(
                            positions[b, ranked[k - 1]], positions[b, ranked[k]]
                        )
                        if d_out - d_in < TIE and not same_spot:
                            fragile.append(True)
                    centre = positions[b, ranked[:k]].mean(axis=0)
                out[b, i] = _unit_ref(centre - x, fragile)
            else:
                raise TypeError(term)
    return out, any(fragile)


# ---------------------------------------------------------------------------------------------
# property tests


@st.composite
def scenes(draw, *, allow_absent: bool = False):
    """Random batches: 2-12 followers in a box, some coincident, some standing still, a herder
    somewhere in the box or on top of a follower."""
    n_batch = draw(st.integers(1, 3))
    n_agents = draw(st.integers(2, 12))
    coordinate = st.floats(-8.0, 8.0, allow_nan=False, allow_subnormal=False)
    speed = st.floats(-2.0, 2.0, allow_nan=False, allow_subnormal=False)
    positions = np.empty((n_batch, n_agents, 2))
    velocity = np.empty((n_batch, n_agents, 2))
    herder = np.empty((n_batch, 2))
    for b in range(n_batch):
        for a in range(n_agents):
            if a > 0 and draw(st.integers(0, 5)) == 0:
                positions[b, a] = positions[b, draw(st.integers(0, a - 1))]
            else:
                positions[b, a] = (draw(coordinate), draw(coordinate))
            v = np.array([draw(speed), draw(speed)])
            velocity[b, a] = v if np.hypot(*v) >= 1e-3 else 0.0
        if draw(st.integers(0, 4)) == 0:
            herder[b] = positions[b, draw(st.integers(0, n_agents - 1))]
        else:
            herder[b] = (draw(coordinate), draw(coordinate))
    if allow_absent:
        absent = (
            np.array(
                draw(
                    st.lists(
                        st.integers(0, 3), min_size=n_batch * n_agents, max_size=n_batch * n_agents
                    )
                )
            ).reshape(n_batch, n_agents)
            == 0
        )
        positions[absent] = np.nan
    return positions, velocity, herder


def _moving(velocity: np.ndarray) -> np.ndarray:
    return np.einsum("bnk,bnk->bn", velocity, velocity) > 0


def _evaluate(term, positions, velocity, herder, *, searched: float | None = None) -> np.ndarray:
    """The term on a fresh scene, or on one that first searched neighbours up to ``searched``
    (as a library does, once for all its terms)."""
    scene = Scene(positions, velocity, herder)
    if searched is not None:
        scene.prepare_neighbours(searched)
    return term(scene)


# One test per term and property, so that a fault in one term does not hide the others.
TERMS = all_terms()
TERM_IDS = [t.name for t in TERMS]
PER_TERM = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@pytest.mark.parametrize("term", TERMS, ids=TERM_IDS)
@PER_TERM
@given(state=scenes())
def test_no_term_gives_nan_or_inf_for_finite_input(term, state):
    positions, velocity, herder = state
    feature = _evaluate(term, positions, velocity, herder)
    assert np.isfinite(feature).all()
    assert np.all(np.linalg.norm(feature, axis=-1) <= 1.0 + 1e-12)


@pytest.mark.parametrize("term", TERMS, ids=TERM_IDS)
@PER_TERM
@given(state=scenes(allow_absent=True))
def test_terms_match_the_plain_loop_reference(term, state):
    positions, velocity, herder = state
    if term.name == "local_centre" and not np.isfinite(positions).all():
        positions = np.where(np.isfinite(positions), positions, 0.0)  # tested on its own above
    expected, fragile = reference(term, positions, velocity, herder, _moving(velocity))
    if fragile:
        return
    for searched in (None, 12.0):
        got = _evaluate(term, positions, velocity, herder, searched=searched)
        np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-12)
        np.testing.assert_array_equal(np.isnan(got), np.isnan(expected))


@pytest.mark.parametrize("term", TERMS, ids=TERM_IDS)
@PER_TERM
@given(state=scenes(), data=st.data())
def test_relabelling_agents_permutes_the_features(term, state, data):
    positions, velocity, herder = state
    n_agents = positions.shape[1]
    perm = np.array(data.draw(st.permutations(range(n_agents)), label="perm"))
    # ties between neighbours are broken by index, which a relabelling changes
    if reference(term, positions, velocity, herder, _moving(velocity))[1]:
        return
    before = _evaluate(term, positions, velocity, herder)
    after = _evaluate(term, positions[:, perm], velocity[:, perm], herder)
    np.testing.assert_allclose(after, before[:, perm], rtol=0, atol=1e-12)


@pytest.mark.parametrize("term", TERMS, ids=TERM_IDS)
@PER_TERM
@given(state=scenes(), tx=st.floats(-50, 50), ty=st.floats(-50, 50))
def test_translating_the_scene_changes_nothing(term, state, tx, ty):
    positions, velocity, herder = state
    if reference(term, positions, velocity, herder, _moving(velocity))[1]:
        return
    shift = np.array([tx, ty])
    before = _evaluate(term, positions, velocity, herder)
    after = _evaluate(term, positions + shift, velocity, herder + shift)
    np.testing.assert_allclose(after, before, rtol=0, atol=1e-9)


@pytest.mark.parametrize("term", TERMS, ids=TERM_IDS)
@PER_TERM
@given(state=scenes(), angle=st.floats(0.0, 2 * math.pi))
def test_rotating_the_scene_rotates_every_feature(term, state, angle):
    positions, velocity, herder = state
    if reference(term, positions, velocity, herder, _moving(velocity))[1]:
        return
    c, s = math.cos(angle), math.sin(angle)
    rotation = np.array([[c, -s], [s, c]])
    before = _evaluate(term, positions, velocity, herder)
    after = _evaluate(term, positions @ rotation.T, velocity @ rotation.T, herder @ rotation.T)
    np.testing.assert_allclose(after, before @ rotation.T, rtol=0, atol=1e-9)


# ---------------------------------------------------------------------------------------------
# the term API


def test_default_names_and_the_builtin_registry():
    names = {
        Inertia: "inertia",
        HerderRepulsion: "herder_repulsion",
        NeighbourRepulsion: "repulsion",
        NeighbourAttraction: "attraction",
        Synchronisation: "synchronisation",
        CentreAttraction: "centre_attraction",
        StrombomRepulsion: "repulsion",
        DogRepulsion: "dog_repulsion",
    }
    for cls, name in names.items():
        assert cls().name == name
        assert BUILTIN_TERMS[cls.__name__] is cls
    assert set(BUILTIN_TERMS) == {cls.__name__ for cls in names}
    assert NeighbourRepulsion(name="rep_short").name == "rep_short"


def test_thesis_defaults_and_interaction_radii():
    # the mares: repulsion 4 BL, attraction 7 BL, herder detection 9 BL, synchronisation 10 BL
    assert HerderRepulsion().radius == 9.0
    assert NeighbourRepulsion().radius == 4.0
    assert (NeighbourAttraction().inner, NeighbourAttraction().outer) == (4.0, 7.0)
    assert Synchronisation().radius == 10.0
    assert CentreAttraction().n_neighbours is None
    assert NeighbourRepulsion(3.0).interaction_radius == 3.0
    assert NeighbourAttraction(2.0, 6.0).interaction_radius == 6.0
    assert Synchronisation(8.0).interaction_radius == 8.0
    assert Inertia().interaction_radius == 0.0
    assert NeighbourAttraction.radius_params == ("inner", "outer")
    assert HerderRepulsion.requires_herder and not NeighbourRepulsion.requires_herder


def test_get_params_and_parameters():
    term = NeighbourAttraction(3.0, 6.0, name="att")
    assert term.get_params() == {"inner": 3.0, "outer": 6.0, "width": 0.0, "delay": 0, "name": "att"}
    assert term.parameters == {"inner": 3.0, "outer": 6.0, "width": 0.0, "delay": 0}
    assert Inertia().get_params() == {"name": "inertia"}  # it reads no other agent: no delay
    assert StrombomRepulsion().get_params() == {"radius": 2.0, "delay": 0, "name": "repulsion"}
    assert CentreAttraction(2).get_params(deep=False) == {
        "n_neighbours": 2,
        "delay": 0,
        "name": "centre_attraction",
    }


def test_set_params_sets_checks_and_returns_self():
    term = NeighbourAttraction()
    assert term.set_params(inner=5.0, outer=8.0) is term
    assert (term.inner, term.outer) == (5.0, 8.0)
    # both edges moved at once past the old outer edge: checked together, not one by one
    term.set_params(inner=9.0, outer=12.0)
    assert (term.inner, term.outer) == (9.0, 12.0)
    feature = term(scene_of([[0.0, 0.0], [10.0, 0.0]]))
    np.testing.assert_allclose(feature[0], [[1, 0], [-1, 0]])


def test_set_params_rejects_an_unknown_name():
    term = NeighbourRepulsion()
    with pytest.raises(
        ValueError, match=r"invalid parameter 'radiu' for term 'repulsion' \(NeighbourRepulsion\)"
    ):
        term.set_params(radiu=3.0)
    assert term.radius == 4.0


@pytest.mark.parametrize(
    ("term", "params", "match"),
    [
        (NeighbourRepulsion(), {"radius": -1.0}, "NeighbourRepulsion radius must be a positive finite number"),
        (
            NeighbourRepulsion(),
            {"radius": 2.0, "normalise": "sum"},
            "normalise must be 'mean' or 'unit'",
        ),
        (NeighbourAttraction(), {"inner": 8.0}, "NeighbourAttraction needs inner < outer"),
        (Synchronisation(), {"radius": math.nan}, "Synchronisation radius must be a positive finite number"),
        (
            CentreAttraction(),
            {"n_neighbours": 0},
            "n_neighbours must be None or a positive integer",
        ),
        (HerderRepulsion(), {"radius": 0.0}, "HerderRepulsion radius must be a positive number"),
    ],
)
def test_set_params_with_an_invalid_value_rolls_back(term, params, match):
    before = term.get_params()
    with pytest.raises(ValueError, match=match):
        term.set_params(**params)
    assert term.get_params() == before


def test_set_params_checks_the_name_like_the_constructor():
    with pytest.raises(ValueError, match="name must be a Python identifier string"):
        NeighbourRepulsion(name="not a name")
    term = NeighbourRepulsion()
    with pytest.raises(ValueError, match="name must be a Python identifier string"):
        term.set_params(name="not a name")
    assert term.name == "repulsion"


@pytest.mark.parametrize("term", all_terms(), ids=lambda t: t.name)
def test_sklearn_clone_gives_an_equal_but_separate_term(term):
    copy = clone(term)
    assert copy == term
    assert copy is not term
    assert type(copy) is type(term)
    assert copy.get_params() == term.get_params()
    copy.set_params(name="changed")
    assert term.name != "changed"


@pytest.mark.parametrize("term", all_terms(), ids=lambda t: t.name)
def test_repr_round_trips(term):
    namespace = {cls.__name__: cls for cls in BUILTIN_TERMS.values()} | {"inf": math.inf}
    assert eval(repr(term), namespace) == term  # noqa: S307 - our own repr
    assert pickle.loads(pickle.dumps(term)) == term


def test_repr_shows_parameters_and_a_non_default_name():
    assert repr(Inertia()) == "Inertia()"
    assert (
        repr(NeighbourRepulsion()) == "NeighbourRepulsion(radius=4.0, normalise='mean', width=0.0)"
    )
    assert repr(NeighbourAttraction(3.0, 6.0, name="att")) == (
        "NeighbourAttraction(inner=3.0, outer=6.0, width=0.0, name='att')"
    )
    assert repr(StrombomRepulsion()) == "StrombomRepulsion(radius=2.0)"
    assert repr(CentreAttraction(n_neighbours=3)) == "CentreAttraction(n_neighbours=3)"


def test_equality_and_hash():
    assert NeighbourRepulsion(4.0) == NeighbourRepulsion(4.0)
    assert hash(NeighbourRepulsion(4.0)) == hash(NeighbourRepulsion(4.0))
    assert NeighbourRepulsion(4.0) != NeighbourRepulsion(5.0)
    assert NeighbourRepulsion(4.0) != NeighbourRepulsion(4.0, name="other")
    # same parameters, different class: not equal
    assert StrombomRepulsion(2.0) != NeighbourRepulsion(2.0, normalise="unit")
    assert HerderRepulsion(65.0, name="dog_repulsion") != DogRepulsion()
    assert NeighbourRepulsion() != "repulsion"
    assert len({NeighbourRepulsion(), NeighbourRepulsion(), Inertia()}) == 2


@pytest.mark.parametrize(
    "radius", [4, np.float64(4.0), np.int64(4)], ids=["int", "float64", "int64"]
)
def test_equal_terms_have_equal_hashes(radius):
    # the data model requires a == b => hash(a) == hash(b); a radius given as 4, np.float64(4.0)
    # or 4.0 makes equal terms
    a, b = NeighbourRepulsion(radius), NeighbourRepulsion(4.0)
    assert a == b
    assert hash(a) == hash(b)


def test_describe():
    info = NeighbourAttraction(3.0, 6.0, name="att").describe()
    assert info == {
        "name": "att",
        "class": "NeighbourAttraction",
        "parameters": {"inner": 3.0, "outer": 6.0, "width": 0.0, "delay": 0},
        "requires_herder": False,
        "summary": "Towards the neighbours at distance in [inner, outer) (thesis eq. 4.3).",
    }
    assert HerderRepulsion().describe()["requires_herder"] is True
    for term in all_terms():
        summary = term.describe()["summary"]
        assert summary and "\n" not in summary


# ---------------------------------------------------------------------------------------------
# validation


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda: NeighbourRepulsion(0.0), "NeighbourRepulsion radius must be a positive finite number, got 0.0"),
        (lambda: NeighbourRepulsion(-2.0), "NeighbourRepulsion radius must be a positive finite number, got -2.0"),
        (lambda: NeighbourRepulsion(math.nan), "NeighbourRepulsion radius must be a positive finite number, got nan"),
        (lambda: NeighbourRepulsion(math.inf), "NeighbourRepulsion radius must be a positive finite number, got inf"),
        (
            lambda: NeighbourRepulsion("four"),
            "NeighbourRepulsion radius must be a positive finite number, got 'four'",
        ),
        (lambda: NeighbourRepulsion(None), "NeighbourRepulsion radius must be a positive finite number, got None"),
        (lambda: StrombomRepulsion(0.0), "StrombomRepulsion radius must be a positive finite number"),
        (lambda: HerderRepulsion(0.0), "HerderRepulsion radius must be a positive number, got 0.0"),
        (lambda: HerderRepulsion(-1.0), "HerderRepulsion radius must be a positive number"),
        (lambda: HerderRepulsion(math.nan), "HerderRepulsion radius must be a positive number, got nan"),
        (lambda: DogRepulsion(0.0), "DogRepulsion radius must be a positive number"),
        (lambda: Synchronisation(0.0), "Synchronisation radius must be a positive finite number"),
        (lambda: Synchronisation(math.nan), "Synchronisation radius must be a positive finite number"),
        (lambda: NeighbourAttraction(-1.0, 7.0), "NeighbourAttraction inner must be a non-negative finite number"),
        (lambda: NeighbourAttraction(math.nan, 7.0), "NeighbourAttraction inner must be a non-negative finite number"),
        (lambda: NeighbourAttraction(4.0, 0.0), "NeighbourAttraction outer must be a positive finite number"),
        (lambda: NeighbourAttraction(4.0, math.inf), "NeighbourAttraction outer must be a positive finite number"),
        (lambda: NeighbourAttraction(7.0, 4.0), r"needs inner < outer, got inner=7.0, outer=4.0"),
        (lambda: NeighbourAttraction(4.0, 4.0), r"needs inner < outer, got inner=4.0, outer=4.0"),
        (
            lambda: NeighbourRepulsion(normalise="sum"),
            "normalise must be 'mean' or 'unit', got 'sum'",
        ),
        (lambda: CentreAttraction(0), "n_neighbours must be None or a positive integer, got 0"),
        (lambda: CentreAttraction(-3), "n_neighbours must be None or a positive integer, got -3"),
        (lambda: CentreAttraction(2.5), "n_neighbours must be None or a positive integer, got 2.5"),
        (
            lambda: CentreAttraction(True),
            "n_neighbours must be None or a positive integer, got True",
        ),
        (lambda: CentreAttraction("3"), "n_neighbours must be None or a positive integer, got '3'"),
        (
            lambda: Inertia(name="two words"),
            "name must be a Python identifier string, got 'two words'",
        ),
        (lambda: Inertia(name=3), "name must be a Python identifier string, got 3"),
    ],
)
def test_constructors_reject_bad_parameters(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_centre_attraction_accepts_numpy_integers():
    assert CentreAttraction(np.int64(2)).n_neighbours == 2


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (
            {"positions": np.zeros((5, 3))},
            r"positions must have shape \(n_batch, n_agents, 2\), got \(5, 3\)",
        ),
        (
            {"positions": np.zeros((2, 3, 3))},
            r"positions must have shape \(n_batch, n_agents, 2\), got \(2, 3, 3\)",
        ),
        ({"positions": np.full((1, 2, 2), np.inf)}, "positions must not contain inf"),
        (
            {"positions": np.zeros((2, 3, 2)), "previous_velocity": np.zeros((2, 2, 2))},
            r"previous_velocity must have the shape of positions \(2, 3, 2\), got \(2, 2, 2\)",
        ),
        (
            {"positions": np.zeros((2, 3, 2)), "herder": np.zeros(2)},
            r"herder must have shape \(2, 2\), got \(2,\)",
        ),
        (
            {"positions": np.zeros((2, 3, 2)), "herder": np.zeros((3, 2))},
            r"herder must have shape \(2, 2\), got \(3, 2\)",
        ),
        (
            {"positions": np.zeros((1, 3, 2)), "herder": np.array([[np.inf, 0.0]])},
            "herder positions must not contain inf",
        ),
        (
            {"positions": np.zeros((2, 3, 2)), "moving": np.ones((2, 2), bool)},
            r"moving must have shape \(2, 3\), got \(2, 2\)",
        ),
    ],
)
def test_scene_rejects_bad_shapes(kwargs, match):
    with pytest.raises(ValueError, match=match):
        Scene(**kwargs)


def test_scene_defaults_moving_from_the_previous_velocity():
    scene = scene_of(A, velocity=[[0.0, 0.0], [0.1, 0.0], [np.nan, np.nan]])
    np.testing.assert_array_equal(scene.moving, [[False, True, False]])
    assert scene.shape == (1, 3)
    assert Scene(np.zeros((1, 3, 2))).moving is None


@pytest.mark.parametrize(
    ("term", "missing"),
    [
        (HerderRepulsion(), "herder"),
        (HerderRepulsion(name="stallion"), "herder"),
        (DogRepulsion(), "herder"),
        (Inertia(), "previous_velocity"),
        (Synchronisation(name="sync"), "previous_velocity"),
    ],
)
def test_terms_name_themselves_when_the_scene_lacks_what_they_need(term, missing):
    with pytest.raises(ValueError, match=f"the term '{term.name}' needs the scene's {missing}"):
        term(scene_of(A))


@pytest.mark.parametrize("term", NEIGHBOUR_TERMS, ids=lambda t: repr(t))
def test_neighbour_terms_need_two_followers(term):
    with pytest.raises(
        ValueError, match=f"the term '{term.name}' needs at least 2 followers, the scene has 1"
    ):
        term(scene_of([[0.0, 0.0]], velocity=[[1.0, 0.0]]))


def test_terms_need_a_scene():
    with pytest.raises(TypeError, match="expected a forcefit.terms.Scene, got ndarray"):
        Inertia()(np.zeros((1, 3, 2)))


# ---------------------------------------------------------------------------------------------
# custom terms from functions


@force_term(radius_params=("distance",))
def wall(g, centre=(0.0, 0.0), arena_radius=20.0, distance=3.0):
    """Push away from the wall of a circular arena when closer than ``distance`` to it."""
    offset = g.positions - centre
    near = g.gate(arena_radius - g.norm(offset), distance, 0.0)
    return -g.unit(offset, scale=near)


@force_term(name="herder_pull", requires_herder=True)
def towards_herder(g, gain=1.0):
    """Towards the herder."""
    return g.unit(g.herder_offset(), scale=-gain)


@force_term(min_agents=2, radius_params=("radius",), interaction_radius="radius")
def crowding(g, radius=2.0):
    """Number of neighbours closer than ``radius``, along x."""
    nb = g.neighbours(radius)
    count = nb.sum(g.gate(nb.distance, radius, 0.0))
    return g.vector(count, 0.0 * count)


def test_force_term_makes_a_term_class_with_defaults():
    term = wall(arena_radius=25.0)
    assert isinstance(term, FunctionTerm) and isinstance(term, ForceTerm)
    assert term.name == "wall"
    assert term.get_params() == {
        "centre": (0.0, 0.0),
        "arena_radius": 25.0,
        "distance": 3.0,
        "delay": 0,
        "name": "wall",
    }
    assert wall.radius_params == ("distance",)
    assert term.describe()["summary"].startswith("Push away from the wall")
    # arena radius 25, distance 3: (23, 0) is 2 from the wall -> pushed inwards (-1, 0);
    # (0, -24) is 1 from it -> (0, 1); (10, 0) is 15 from it -> zero
    feature = term(scene_of([[23.0, 0.0], [0.0, -24.0], [10.0, 0.0]]))
    np.testing.assert_allclose(feature[0], [[-1, 0], [0, 1], [0, 0]], rtol=1e-15)


def test_force_term_name_override_requirements_and_interaction_radius():
    term = towards_herder(gain=2.0)
    assert term.name == "herder_pull"
    assert type(term).__name__ == "towards_herder"
    assert towards_herder(name="pull").name == "pull"
    with pytest.raises(ValueError, match="the term 'herder_pull' needs the scene's herder"):
        term(scene_of(A))
    feature = term(scene_of([[3.0, 4.0]], herder=[0.0, 0.0]))
    np.testing.assert_allclose(feature[0], [[-1.2, -1.6]], rtol=1e-15)
    assert crowding(radius=1.5).interaction_radius == 1.5
    assert wall().interaction_radius == 0.0
    # x0 sees x1 (1 < 1.5); x2 is 2 and sqrt5 away
    np.testing.assert_array_equal(crowding(radius=1.5)(scene_of(A))[0, :, 0], [1, 1, 0])
    with pytest.raises(ValueError, match="the term 'crowding' needs at least 2 followers"):
        crowding()(scene_of([[0.0, 0.0]]))


def test_force_term_validates_radius_parameters():
    for bad in (0.0, -1.0, math.nan, True):
        with pytest.raises(ValueError, match=f"wall distance must be a positive finite number, got {bad!r}"):
            wall(distance=bad)
    term = wall()
    with pytest.raises(ValueError, match="wall distance must be a positive finite number"):
        term.set_params(distance=-2.0)
    assert term.distance == 3.0


def test_force_term_clone_repr_pickle_and_set_params():
    term = wall(arena_radius=25.0, name="arena")
    copy = clone(term)
    assert copy == term and copy is not term
    assert repr(term) == "wall(centre=(0.0, 0.0), arena_radius=25.0, distance=3.0, name='arena')"
    assert pickle.loads(pickle.dumps(term)) == term
    term.set_params(arena_radius=30.0)
    assert term.arena_radius == 30.0 and copy.arena_radius == 25.0
    with pytest.raises(ValueError, match="invalid parameter 'radius' for term 'arena'"):
        term.set_params(radius=1.0)


def test_force_term_used_bare():
    @force_term
    def drift(g, direction=(1.0, 0.0)):
        return 0.0 * g.positions + direction

    term = drift()
    assert term.name == "drift"
    np.testing.assert_array_equal(term(scene_of(A))[0], [[1.0, 0.0]] * 3)
    assert clone(term) == term


def test_force_term_may_compute_with_numpy_on_the_scene():
    @force_term
    def spread(g, gain=1.0):
        """numpy only: the offset from the median position, through the numpy scene."""
        positions = g.scene.positions
        return gain * (positions - np.median(positions, axis=1, keepdims=True))

    feature = spread(gain=2.0)(scene_of(A))
    np.testing.assert_allclose(feature[0], 2.0 * (np.asarray(A) - np.median(A, axis=0)), rtol=1e-15)


def test_force_term_features_are_nan_for_absent_agents():
    feature = wall()(scene_of([[23.0, 0.0], [np.nan, np.nan], [10.0, 0.0]]))
    assert np.isnan(feature[0, 1]).all() and np.isfinite(feature[0, [0, 2]]).all()


def test_force_term_rejects_unknown_constructor_arguments():
    with pytest.raises(TypeError, match=r"wall\(\) got unexpected parameters \['radius'\]"):
        wall(radius=3.0)


def test_force_term_checks_the_shape_it_returns():
    @force_term
    def flat(g, scale=1.0):
        return 0.0 * g.norm(g.positions)

    with pytest.raises(
        ValueError, match=r"the term 'flat' returned shape \(1, 3\), expected \(1, 3, 2\)"
    ):
        flat()(scene_of(A))


def test_force_term_rejects_functions_it_cannot_turn_into_terms():
    with pytest.raises(TypeError, match=r"\*args and \*\*kwargs cannot be term parameters"):

        @force_term
        def star(scene, *args):
            return scene.positions

    with pytest.raises(TypeError, match=r"\*args and \*\*kwargs cannot be term parameters"):

        @force_term
        def double_star(scene, **kwargs):
            return scene.positions

    with pytest.raises(TypeError, match="parameter 'radius' needs a default value"):

        @force_term
        def no_default(scene, radius):
            return scene.positions

    with pytest.raises(TypeError, match="'name' is reserved"):

        @force_term
        def named(scene, name="x"):
            return scene.positions

    with pytest.raises(TypeError, match="radius parameter 'size' is not a parameter"):

        @force_term(radius_params=("size",))
        def sized(scene, radius=1.0):
            return scene.positions

    with pytest.raises(TypeError, match="must take the geometry as its first argument"):

        @force_term
        def nothing():
            return None
