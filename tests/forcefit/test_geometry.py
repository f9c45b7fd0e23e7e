"""Tests of forcefit.geometry and its symbolic forms: one interface, numpy and casadi alike."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from forcefit.geometry import ArrayGeometry, ArrayVector, NoSymbolicForm, PairVector, Scene
from forcefit.nonlinear.symbolic import SmoothGateError, StateGeometry


@pytest.fixture()
def scene():
    rng = np.random.default_rng(0)
    return Scene(rng.uniform(0.0, 5.0, (4, 6, 2)), rng.normal(size=(4, 6, 2)), herder=np.zeros((4, 2)))


def state(n: int = 4):
    return StateGeometry(
        ca.SX.sym("x", n, 2), ca.SX.sym("v", n, 2), ca.SX.sym("h", 1, 2), ca.SX.sym("s", n, n), "test"
    )


def numbers(expression, geometry, positions, velocity):
    """Evaluate an SX expression of a StateGeometry at numeric positions and velocities."""
    f = ca.Function("f", [geometry.X, geometry.Vp], [expression])
    return np.asarray(f(positions, velocity))


def test_array_vectors_combine_with_scalars_and_constant_vectors(scene):
    g = ArrayGeometry(scene)
    v = g.positions - (1.0, 2.0)
    np.testing.assert_array_equal(v.array, scene.positions - [1.0, 2.0])
    w = np.arange(24.0).reshape(4, 6)
    np.testing.assert_array_equal((w * v).array, w[..., None] * v.array)
    np.testing.assert_array_equal((v / 2.0).array, v.array / 2.0)
    assert (1.0 * v) is v  # a weight of exactly one is no work
    np.testing.assert_array_equal(g.dot(v, v), np.einsum("...k,...k->...", v.array, v.array))
    np.testing.assert_array_equal(g.vector(w, -w).array, np.stack([w, -w], axis=-1))
    with pytest.raises(TypeError, match="multiplied or divided by scalars only"):
        v * v  # noqa: B018
    with pytest.raises(TypeError, match="added to a vector or a constant 2-vector"):
        v + 1.0  # noqa: B018


def test_a_hard_zone_holding_the_whole_search_is_the_plain_sum(scene):
    g = ArrayGeometry(scene)
    nb = g.neighbours(2.0)
    assert g.gate(nb.distance, 2.0, 0.0) == 1.0
    np.testing.assert_array_equal(nb.sum(1.0), nb.pairs.count_per_agent())
    inner = g.gate(nb.distance, 1.5, 0.0)  # a smaller zone is gated pair by pair
    np.testing.assert_array_equal(inner, (nb.distance < 1.5).astype(float))


def test_pair_sums_of_the_symbolic_state_equal_the_numpy_ones(scene):
    g = state(6)
    nb = g.neighbours(10.0)
    weight = g.gate(nb.distance, 2.0, 1.0)
    total = nb.sum(weight * nb.unit)
    count = nb.sum(weight)
    aligned = nb.sum(g.gate(nb.distance, 2.0, 1.0) * nb.previous_velocity)  # no parity: dense
    positions, velocity = scene.positions[0], scene.previous_velocity[0]
    a = ArrayGeometry(Scene(positions[None], velocity[None]))
    nb_a = a.neighbours(10.0)
    w_a = a.gate(nb_a.distance, 2.0, 1.0)
    expected = {
        "x": nb_a.sum(w_a * nb_a.unit).array[0, :, 0],
        "count": nb_a.sum(w_a)[0],
        "aligned": nb_a.sum(w_a * nb_a.previous_velocity).array[0, :, 1],
    }
    np.testing.assert_allclose(numbers(total.x, g, positions, velocity).ravel(), expected["x"], atol=1e-12)
    np.testing.assert_allclose(numbers(count, g, positions, velocity).ravel(), expected["count"], atol=1e-12)
    np.testing.assert_allclose(
        numbers(aligned.y, g, positions, velocity).ravel(), expected["aligned"], atol=1e-12
    )


def test_symbolic_forms_refuse_what_they_cannot_differentiate():
    g = state()
    g.term = "wall"
    nb = g.neighbours(1.0)
    with pytest.raises(SmoothGateError, match="test needs smooth zone edges, but the term 'wall' has width=0.0"):
        g.gate(nb.distance, 2.0, 0.0)
    with pytest.raises(SmoothGateError, match="needs finite zone radii, the term 'wall'"):
        g.gate(nb.distance, np.inf, 1.0)
    with pytest.raises(TypeError, match="a pair quantity combines with pair quantities and numbers only"):
        nb.unit * g.norm(g.positions)  # noqa: B018
    with pytest.raises(NoSymbolicForm, match="reads the numpy scene"):
        g.scene  # noqa: B018
    with pytest.raises(NoSymbolicForm, match="local centre of mass"):
        g.local_centre(3)
    assert isinstance(g.unit(g.herder_offset(), scale=2.0), PairVector)
    assert not isinstance(g.positions, ArrayVector)
