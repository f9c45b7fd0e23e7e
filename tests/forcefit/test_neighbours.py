"""Tests of forcefit.neighbours: the neighbour search that every interaction term relies on.

Every result is checked against a brute-force reference written here with plain loops over
scenes and agents, and the two search strategies ("dense" and "tree") are checked against each
other: the module promises that they give identical pairs.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from forcefit import neighbours
from forcefit.neighbours import Pairs, find_pairs, nearest_neighbours, unit_vectors

#: every search strategy the module offers here (the compiled cell list needs numba)
METHODS = ("dense", "tree", *(("cells",) if getattr(neighbours, "HAVE_NUMBA", False) else ()))
SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])


# ---------------------------------------------------------------------------------------------
# brute-force references


def _distance(a: np.ndarray, b: np.ndarray) -> float:
    """|a - b| written out, the same formula the docstrings state (sqrt of the squared offset)."""
    dx = float(a[0] - b[0])
    dy = float(a[1] - b[1])
    return math.sqrt(dx * dx + dy * dy)


def brute_pairs(positions: np.ndarray, radius: float) -> list[tuple[int, int, int]]:
    """Sorted (scene, i, j) of every directed pair of finite agents with |x_i - x_j| < radius."""
    n_batch, n_agents, _ = positions.shape
    out = []
    for b in range(n_batch):
        for i in range(n_agents):
            for j in range(n_agents):
                if i == j:
                    continue
                if not (np.isfinite(positions[b, i]).all() and np.isfinite(positions[b, j]).all()):
                    continue
                if _distance(positions[b, i], positions[b, j]) < radius:
                    out.append((b, i, j))
    return out


def as_triples(pairs: Pairs) -> list[tuple[int, int, int]]:
    return list(zip(pairs.batch.tolist(), pairs.i.tolist(), pairs.j.tolist(), strict=True))


def near_radius(positions: np.ndarray, radius: float, tol: float = 1e-9) -> bool:
    """Some pair distance lies within ``tol`` (relative) of ``radius``: a floating-point tie."""
    n_batch, n_agents, _ = positions.shape
    for b in range(n_batch):
        for i in range(n_agents):
            for j in range(i + 1, n_agents):
                if np.isfinite(positions[b, [i, j]]).all():
                    d = _distance(positions[b, i], positions[b, j])
                    if abs(d - radius) <= tol * radius:
                        return True
    return False


def brute_knn_keys(positions: np.ndarray, k: int) -> np.ndarray:
    """Each agent's k nearest others, ordered by (squared distance, index)."""
    n_batch, n_agents, _ = positions.shape
    out = np.empty((n_batch, n_agents, k), dtype=int)
    for b in range(n_batch):
        for i in range(n_agents):
            keys = []
            for j in range(n_agents):
                if j != i:
                    dx = positions[b, i, 0] - positions[b, j, 0]
                    dy = positions[b, i, 1] - positions[b, j, 1]
                    keys.append((dx * dx + dy * dy, j))
            keys.sort()
            out[b, i] = [j for _, j in keys[:k]]
    return out


# ---------------------------------------------------------------------------------------------
# strategies


@st.composite
def batches(draw, *, allow_nan: bool = True, min_agents: int = 2, max_agents: int = 12):
    """A small batch of scenes: positions in a box, some agents coincident, some absent (NaN)."""
    n_batch = draw(st.integers(1, 4))
    n_agents = draw(st.integers(min_agents, max_agents))
    coordinate = st.floats(-5.0, 5.0, allow_nan=False, allow_subnormal=False)
    positions = np.empty((n_batch, n_agents, 2))
    for b in range(n_batch):
        for a in range(n_agents):
            if a > 0 and draw(st.integers(0, 4)) == 0:
                # a copy of an earlier agent of the same scene: coincident agents
                positions[b, a] = positions[b, draw(st.integers(0, a - 1))]
            else:
                positions[b, a] = (draw(coordinate), draw(coordinate))
    if allow_nan:
        absent = np.array(
            draw(st.lists(st.booleans(), min_size=n_batch * n_agents, max_size=n_batch * n_agents))
        ).reshape(n_batch, n_agents)
        absent &= (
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
    return positions


radii = st.floats(0.1, 6.0, allow_nan=False)


# ---------------------------------------------------------------------------------------------
# find_pairs


@SETTINGS
@given(positions=batches(), radius=radii)
def test_find_pairs_every_method_matches_brute_force(positions, radius):
    assume(not near_radius(positions, radius))
    expected = brute_pairs(positions, radius)
    for method in METHODS:
        pairs = find_pairs(positions, radius, method=method)
        assert as_triples(pairs) == expected, method
        assert pairs.shape == positions.shape[:2]
        assert pairs.radius == radius


@SETTINGS
@given(positions=batches(), radius=radii)
def test_pairs_are_symmetric_and_carry_their_offsets(positions, radius):
    for method in METHODS:
        pairs = find_pairs(positions, radius, method=method)
        triples = as_triples(pairs)
        assert set(triples) == {(b, j, i) for b, i, j in triples}
        assert len(set(triples)) == len(triples)  # no duplicates
        assert np.all(pairs.i != pairs.j)
        np.testing.assert_array_equal(
            pairs.offset, positions[pairs.batch, pairs.i] - positions[pairs.batch, pairs.j]
        )
        np.testing.assert_allclose(
            pairs.distance, np.hypot(*pairs.offset.T), rtol=1e-15, atol=1e-12
        )
        assert np.all(pairs.distance < radius)
        assert np.isfinite(pairs.offset).all()


@pytest.mark.parametrize("method", METHODS)
def test_find_pairs_sorted_by_scene_then_i_then_j(method):
    rng = np.random.default_rng(3)
    positions = rng.uniform(0, 4, size=(5, 9, 2))
    pairs = find_pairs(positions, 2.0, method=method)
    keys = np.stack([pairs.batch, pairs.i, pairs.j], axis=1)
    order = np.lexsort((pairs.j, pairs.i, pairs.batch))
    np.testing.assert_array_equal(keys, keys[order])
    assert len(pairs) > 0


@pytest.mark.parametrize(
    ("n_batch", "n_agents", "box", "radius"),
    [
        (1, 2, 1.0, 1.5),
        (7, 5, 3.0, 1.5),
        (3, 40, 6.0, 1.5),
        (2, 41, 6.0, 1.5),
        (4, 150, 10.0, 1.5),
        (1, 600, 20.0, 1.5),
        # a scene spread over far more cells of the radius than a cell grid can hold
        (2, 50, 1e4, 1e-3),
    ],
)
def test_all_methods_identical_on_random_batches_of_several_sizes(n_batch, n_agents, box, radius):
    rng = np.random.default_rng(n_batch * 1000 + n_agents)
    positions = rng.uniform(-box, box, size=(n_batch, n_agents, 2))
    # coincident agents and absent agents in every scene
    positions[:, 1] = positions[:, 0]
    if n_agents > 3:
        positions[:, 3] = np.nan
    dense = find_pairs(positions, radius, method="dense")
    for method in (*METHODS, "auto"):
        pairs = find_pairs(positions, radius, method=method)
        np.testing.assert_array_equal(pairs.batch, dense.batch, err_msg=method)
        np.testing.assert_array_equal(pairs.i, dense.i, err_msg=method)
        np.testing.assert_array_equal(pairs.j, dense.j, err_msg=method)
        np.testing.assert_array_equal(pairs.offset, dense.offset, err_msg=method)
        np.testing.assert_array_equal(pairs.distance, dense.distance, err_msg=method)
        np.testing.assert_array_equal(pairs.unit_offsets(), dense.unit_offsets(), err_msg=method)
    if n_agents * n_batch <= 200:
        assert as_triples(dense) == brute_pairs(positions, radius)
    # the coincident pair (0, 1) is found, with a zero offset, in every scene
    for b in range(n_batch):
        hit = (dense.batch == b) & (dense.i == 0) & (dense.j == 1)
        assert hit.sum() == 1
        assert np.all(dense.offset[hit] == 0.0)
    if n_agents > 3:
        assert not np.any(dense.i == 3) and not np.any(dense.j == 3)


def test_all_methods_identical_on_a_large_batch_of_small_scenes():
    # enough scenes that the dense search works through the batch in several chunks
    rng = np.random.default_rng(11)
    positions = rng.uniform(0, 8, size=(3000, 40, 2))
    dense = as_triples(find_pairs(positions, 1.0, method="dense"))
    assert len(dense) > 0
    for method in METHODS[1:]:
        assert as_triples(find_pairs(positions, 1.0, method=method)) == dense, method


@pytest.mark.parametrize("method", METHODS)
def test_neighbour_exactly_at_the_radius_is_not_a_pair(method):
    # integer coordinates: the distances 2 (axis), 5 (a 3-4-5 triangle) are exact in floating point
    positions = np.array([[[0.0, 0.0], [2.0, 0.0], [3.0, 4.0], [0.0, 1.0]]])
    pairs_2 = find_pairs(positions, 2.0, method=method)
    # (0, 1) is at exactly 2: outside; (0, 3) at 1 inside; (1, 3) at sqrt(5) outside
    assert as_triples(pairs_2) == [(0, 0, 3), (0, 3, 0)]
    pairs_5 = find_pairs(positions, 5.0, method=method)
    # (0, 2) is at exactly 5: outside; (3, 2) at sqrt(18) < 5 and (1, 2) at sqrt(17) inside
    assert (0, 0, 2) not in as_triples(pairs_5) and (0, 2, 0) not in as_triples(pairs_5)
    assert (0, 1, 2) in as_triples(pairs_5) and (0, 3, 2) in as_triples(pairs_5)
    assert (0, 0, 1) in as_triples(pairs_5)  # distance 2 < 5


@pytest.mark.parametrize("radius", [0.1, 2.5, 4.0, 9.0, 10.0])
def test_all_methods_agree_for_pairs_at_the_radius_up_to_rounding(radius):
    # Pairs placed at distance `radius` by trigonometry: after rounding, their computed distance
    # falls just below, at, or just above the radius. Whatever the rounding, all strategies must
    # return the same pairs, and every returned pair must satisfy the documented distance < radius.
    rng = np.random.default_rng(int(radius * 10))
    n_batch = 200
    start = rng.uniform(-3, 3, size=(n_batch, 2))
    angle = rng.uniform(0, 2 * np.pi, size=n_batch)
    end = start + radius * np.stack([np.cos(angle), np.sin(angle)], axis=1)
    positions = np.stack([start, end], axis=1)
    dense = find_pairs(positions, radius, method="dense")
    for method in METHODS[1:]:
        other = find_pairs(positions, radius, method=method)
        assert as_triples(other) == as_triples(dense), (
            f"{method}: {len(other) // 2} pairs, dense: {len(dense) // 2} pairs"
        )
    for method in METHODS:
        pairs = find_pairs(positions, radius, method=method)
        outside = int(np.sum(pairs.distance >= radius)) // 2
        assert outside == 0, (
            f"{method}: {outside} of {len(pairs) // 2} pairs have distance >= radius {radius}"
        )


@pytest.mark.parametrize("method", METHODS)
def test_absent_agents_are_in_no_pair(method):
    positions = np.array([[[0.0, 0.0], [np.nan, np.nan], [0.5, 0.0], [0.0, np.nan]]])
    pairs = find_pairs(positions, 10.0, method=method)
    assert as_triples(pairs) == [(0, 0, 2), (0, 2, 0)]


@pytest.mark.parametrize("method", METHODS)
def test_degenerate_batches_give_empty_pairs(method):
    for positions in (np.zeros((0, 4, 2)), np.zeros((3, 1, 2)), np.full((2, 5, 2), np.nan)):
        pairs = find_pairs(positions, 1.0, method=method)
        assert len(pairs) == 0
        assert pairs.shape == positions.shape[:2]
        assert pairs.count_per_agent().shape == positions.shape[:2]
        assert pairs.sum_per_agent(np.zeros((0, 2))).shape == (*positions.shape[:2], 2)
        assert np.all(pairs.nearest() == -1)


@pytest.mark.parametrize("method", METHODS)
def test_all_agents_coincident(method):
    positions = np.zeros((2, 4, 2))
    pairs = find_pairs(positions, 0.5, method=method)
    assert len(pairs) == 2 * 4 * 3
    assert np.all(pairs.distance == 0.0)
    np.testing.assert_array_equal(pairs.unit_offsets(), np.zeros((24, 2)))


# ---------------------------------------------------------------------------------------------
# Pairs: within, reductions, nearest


@SETTINGS
@given(positions=batches(), data=st.data())
def test_within_matches_brute_force(positions, data):
    outer = data.draw(st.floats(0.2, 6.0), label="outer")
    inner = data.draw(st.floats(0.0, outer), label="inner")
    search = data.draw(st.floats(outer, 8.0), label="search")
    assume(not any(near_radius(positions, r) for r in (outer, inner, search) if r > 0))
    pairs = find_pairs(positions, search).within(outer, inner)
    n_batch, n_agents, _ = positions.shape
    expected = [
        (b, i, j)
        for b, i, j in brute_pairs(positions, search)
        if inner <= _distance(positions[b, i], positions[b, j]) < outer
    ]
    assert as_triples(pairs) == expected
    assert pairs.radius == search  # within() keeps the search radius


def test_within_is_half_open_at_both_edges():
    # agent 0 at the origin; the others at exact distances 1, 2, 3, 4
    positions = np.array([[[0.0, 0.0], [1.0, 0.0], [0.0, 2.0], [-3.0, 0.0], [0.0, -4.0]]])
    pairs = find_pairs(positions, 10.0)
    zone = pairs.within(3.0, 2.0)
    seen_by_0 = zone.j[(zone.i == 0)].tolist()
    assert seen_by_0 == [2]  # 2 <= d < 3: the agent at 2 is in, the agent at 3 is out
    assert pairs.within(10.0) is pairs
    assert as_triples(pairs.within(10.0, 0.0)) == as_triples(pairs)


def test_within_beyond_the_search_radius_raises():
    pairs = find_pairs(np.zeros((1, 3, 2)), 2.0)
    with pytest.raises(ValueError, match=r"outer=3\.0 exceeds the search radius 2\.0"):
        pairs.within(3.0)


@SETTINGS
@given(positions=batches(), radius=radii, data=st.data())
def test_sum_and_count_per_agent_match_brute_force(positions, radius, data):
    pairs = find_pairs(positions, radius)
    n_batch, n_agents, _ = positions.shape
    weights = np.array(
        data.draw(st.lists(st.floats(-3, 3), min_size=len(pairs), max_size=len(pairs)))
    )
    vectors = np.stack([weights, 2.0 * weights + 1.0], axis=1)
    count = np.zeros((n_batch, n_agents), dtype=int)
    total_1d = np.zeros((n_batch, n_agents))
    total_2d = np.zeros((n_batch, n_agents, 2))
    for p, (b, i, _) in enumerate(as_triples(pairs)):
        count[b, i] += 1
        total_1d[b, i] += weights[p]
        total_2d[b, i] += vectors[p]
    np.testing.assert_array_equal(pairs.count_per_agent(), count)
    np.testing.assert_allclose(pairs.sum_per_agent(weights), total_1d, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(pairs.sum_per_agent(vectors), total_2d, rtol=1e-12, atol=1e-12)
    assert pairs.sum_per_agent(weights).shape == (n_batch, n_agents)
    assert pairs.sum_per_agent(vectors).shape == (n_batch, n_agents, 2)


@SETTINGS
@given(positions=batches(), radius=radii, data=st.data())
def test_nearest_with_eligibility_matches_brute_force(positions, radius, data):
    pairs = find_pairs(positions, radius)
    n_batch, n_agents, _ = positions.shape
    eligible = np.array(
        data.draw(st.lists(st.booleans(), min_size=len(pairs), max_size=len(pairs))), dtype=bool
    )
    for mask in (None, eligible):
        expected = np.full((n_batch, n_agents), -1)
        best = {}
        for p, (b, i, j) in enumerate(as_triples(pairs)):
            if mask is not None and not mask[p]:
                continue
            key = (pairs.distance[p], j)  # ties in distance go to the lower neighbour index
            if (b, i) not in best or key < best[(b, i)]:
                best[(b, i)] = key
        for (b, i), (_, j) in best.items():
            expected[b, i] = j
        np.testing.assert_array_equal(pairs.nearest(mask), expected)


def test_nearest_ties_go_to_the_lower_index_and_eligibility_is_respected():
    # agent 0 at the origin; agents 1 and 2 both at distance 1 (a tie); agent 3 at distance 2
    positions = np.array([[[0.0, 0.0], [0.0, 1.0], [1.0, 0.0], [2.0, 0.0]]])
    swapped = positions[:, [0, 2, 1, 3]]  # the tie the other way round in space
    for scene in (positions, swapped):
        pairs = find_pairs(scene, 5.0)
        assert pairs.nearest()[0, 0] == 1
        eligible = pairs.j != 1
        assert pairs.nearest(eligible)[0, 0] == 2
        only_far = pairs.j == 3
        assert pairs.nearest(only_far)[0, 0] == 3
        assert pairs.nearest(only_far)[0, 3] == -1  # agent 3 cannot see itself
        assert pairs.nearest(np.zeros(len(pairs), dtype=bool)).tolist() == [[-1, -1, -1, -1]]


def test_unit_offsets_are_unit_or_zero():
    positions = np.array([[[0.0, 0.0], [3.0, 4.0], [0.0, 0.0]]])
    pairs = find_pairs(positions, 6.0)
    units = dict(zip(as_triples(pairs), pairs.unit_offsets().tolist(), strict=True))
    assert units[(0, 0, 1)] == pytest.approx([-0.6, -0.8])
    assert units[(0, 1, 0)] == pytest.approx([0.6, 0.8])
    assert units[(0, 0, 2)] == [0.0, 0.0]  # coincident: zero, never NaN


# ---------------------------------------------------------------------------------------------
# nearest_neighbours


@SETTINGS
@given(positions=batches(allow_nan=False), data=st.data())
def test_nearest_neighbours_dense_matches_brute_force(positions, data):
    n_agents = positions.shape[1]
    k = data.draw(st.integers(1, n_agents - 1), label="k")
    np.testing.assert_array_equal(
        nearest_neighbours(positions, k, method="dense"), brute_knn_keys(positions, k)
    )


@SETTINGS
@given(positions=batches(allow_nan=False), data=st.data())
def test_nearest_neighbours_every_method_matches_brute_force(positions, data):
    # Methods other than dense may order ties differently; the distances of the k neighbours,
    # nearest first, must be the brute-force ones, and each agent's neighbours are k distinct
    # others of its own scene.
    n_batch, n_agents, _ = positions.shape
    k = data.draw(st.integers(1, n_agents - 1), label="k")
    expected = brute_knn_keys(positions, k)
    for method in (*METHODS, "auto"):
        found = nearest_neighbours(positions, k, method=method)
        assert found.shape == (n_batch, n_agents, k)
        for b in range(n_batch):
            for i in range(n_agents):
                row = found[b, i].tolist()
                assert i not in row and len(set(row)) == k, (method, b, i, row)
                got = [_distance(positions[b, i], positions[b, j]) for j in row]
                want = [_distance(positions[b, i], positions[b, j]) for j in expected[b, i]]
                np.testing.assert_allclose(got, want, rtol=0, atol=1e-12, err_msg=method)


@pytest.mark.parametrize("method", (*METHODS, "auto"))
def test_nearest_neighbours_stays_inside_each_scene(method):
    # Scene 0: agent 2 at (10, 0) has its nearest neighbour, agent 1, 10 away. Scene 1 holds a
    # point at (0, 0): once the tree lays scenes side by side it must not be seen from scene 0.
    positions = np.array(
        [
            [[0.0, 5.0], [0.0, 0.0], [10.0, 0.0]],
            [[0.0, 0.0], [5.0, 5.0], [0.0, 5.0]],
        ]
    )
    # by hand: scene 0 -> [1, 0, 1]; scene 1 -> agent 0 sees agent 2 (5 < sqrt 50), agent 1 sees
    # agent 2 (5 < sqrt 50), agent 2 has a tie at 5 between agents 0 and 1 (the dense search
    # promises the lower index; other methods may take either)
    found = nearest_neighbours(positions, 1, method=method)
    np.testing.assert_array_equal(found[0, :, 0], [1, 0, 1])
    np.testing.assert_array_equal(found[1, :2, 0], [2, 2])
    assert found[1, 2, 0] in ((0,) if method == "dense" else (0, 1))


@pytest.mark.parametrize("method", (*METHODS, "auto"))
def test_nearest_neighbours_hand_computed(method):
    positions = np.array([[[0.0, 0.0], [1.0, 0.0], [0.0, 2.0], [5.0, 5.0]]])
    idx = nearest_neighbours(positions, 2, method=method)
    # agent 0: 1 (d=1), 2 (d=2); agent 1: 0 (1), 2 (sqrt 5); agent 2: 0 (2), 1 (sqrt 5);
    # agent 3: 2 (sqrt 34), 1 (sqrt 41)
    np.testing.assert_array_equal(idx[0], [[1, 2], [0, 2], [0, 1], [2, 1]])
    assert idx.dtype == np.intp


@pytest.mark.parametrize("method", (*METHODS, "auto"))
def test_nearest_neighbours_with_coincident_agents(method):
    # three coincident agents and one apart: each of the three sees the other two first
    positions = np.array([[[1.0, 1.0], [1.0, 1.0], [1.0, 1.0], [4.0, 1.0]]])
    idx = nearest_neighbours(positions, 2, method=method)
    for i in range(3):
        assert sorted(idx[0, i].tolist()) == sorted({0, 1, 2} - {i})
    assert sorted(idx[0, 3].tolist()) in ([0, 1], [0, 2], [1, 2])


@pytest.mark.parametrize(("n_batch", "n_agents"), [(1, 60), (3, 45), (6, 8)])
def test_nearest_neighbours_all_methods_agree_without_ties(n_batch, n_agents):
    rng = np.random.default_rng(n_agents)
    positions = rng.uniform(0, 30, size=(n_batch, n_agents, 2))
    for k in (1, 3, n_agents - 1):
        dense = nearest_neighbours(positions, k, method="dense")
        np.testing.assert_array_equal(dense, brute_knn_keys(positions, k))
        for method in (*METHODS[1:], "auto"):
            found = nearest_neighbours(positions, k, method=method)
            np.testing.assert_array_equal(found, dense, err_msg=f"{method}, k={k}")


# ---------------------------------------------------------------------------------------------
# unit_vectors


def test_unit_vectors_known_values_zero_and_nan():
    vectors = np.array([[3.0, 4.0], [0.0, 0.0], [1e-13, 0.0], [np.nan, 1.0], [-2.0, 0.0]])
    out = unit_vectors(vectors)
    np.testing.assert_allclose(out[0], [0.6, 0.8], rtol=1e-15)
    np.testing.assert_array_equal(out[1], [0.0, 0.0])  # zero vector: zero, never NaN
    np.testing.assert_array_equal(out[2], [0.0, 0.0])  # shorter than eps: zero
    assert np.isnan(out[3]).all()  # NaN in, NaN out
    np.testing.assert_array_equal(out[4], [-1.0, 0.0])


def test_unit_vectors_of_infinite_vectors_stay_non_finite_without_warnings():
    # "Non-finite vectors stay non-finite"; pyproject turns RuntimeWarning into an error, so an
    # inf / inf division inside unit_vectors would surface here as a failure.
    out = unit_vectors(np.array([[np.inf, 0.0], [1.0, -np.inf], [2.0, 0.0]]))
    assert not np.isfinite(out[:2]).any()
    np.testing.assert_array_equal(out[2], [1.0, 0.0])


def test_unit_vectors_with_given_norms_and_any_leading_shape():
    rng = np.random.default_rng(0)
    vectors = rng.normal(size=(3, 5, 2))
    out = unit_vectors(vectors)
    assert out.shape == vectors.shape
    np.testing.assert_allclose(np.linalg.norm(out, axis=-1), 1.0, rtol=1e-14)
    np.testing.assert_allclose(
        out * np.linalg.norm(vectors, axis=-1, keepdims=True), vectors, rtol=1e-14
    )
    np.testing.assert_allclose(
        unit_vectors(vectors, np.linalg.norm(vectors, axis=-1)), out, rtol=1e-15
    )
    np.testing.assert_array_equal(unit_vectors(np.array([2.0, 0.0])), [1.0, 0.0])


# ---------------------------------------------------------------------------------------------
# validation


@pytest.mark.parametrize("shape", [(5, 2), (1, 3, 3), (2, 3, 2, 1), (6,)])
def test_find_pairs_rejects_bad_shapes(shape):
    with pytest.raises(
        ValueError, match=r"positions must have shape \(n_batch, n_agents, 2\), got"
    ):
        find_pairs(np.zeros(shape), 1.0)
    with pytest.raises(
        ValueError, match=r"positions must have shape \(n_batch, n_agents, 2\), got"
    ):
        nearest_neighbours(np.zeros(shape), 1)


@pytest.mark.parametrize("radius", [0.0, -1.0, np.nan, np.inf])
def test_find_pairs_rejects_bad_radius(radius):
    with pytest.raises(ValueError, match="radius must be a positive finite number, got"):
        find_pairs(np.zeros((1, 3, 2)), radius)


# the message names the argument, lists the choices (which may grow) and shows what came
BAD_METHOD = r"method must be one of \['auto', 'dense'.*\], got 'kdtree'"


def test_find_pairs_rejects_bad_method():
    with pytest.raises(ValueError, match=BAD_METHOD):
        find_pairs(np.zeros((1, 3, 2)), 1.0, method="kdtree")
    with pytest.raises(ValueError, match=BAD_METHOD):
        nearest_neighbours(np.zeros((1, 3, 2)), 1, method="kdtree")


def test_find_pairs_rejects_bad_method_whatever_the_data():
    # a bad argument is a bad argument even when there is nothing to search
    with pytest.raises(ValueError, match=BAD_METHOD):
        find_pairs(np.zeros((1, 1, 2)), 1.0, method="kdtree")


@pytest.mark.parametrize("k", [0, -1, 4, 1.5, "2", True])
def test_nearest_neighbours_rejects_bad_k(k):
    with pytest.raises(ValueError, match=r"k must be an integer in \[1, n_agents - 1 = 3\], got"):
        nearest_neighbours(np.zeros((2, 4, 2)), k)


def test_nearest_neighbours_rejects_missing_positions():
    positions = np.zeros((1, 3, 2))
    positions[0, 1] = np.nan
    with pytest.raises(ValueError, match="positions must be finite for a nearest-neighbour search"):
        nearest_neighbours(positions, 1)
