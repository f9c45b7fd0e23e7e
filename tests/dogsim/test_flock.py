"""The Strömbom sheep: each rule of thesis eqs. 2.1-2.6 and the grazing reading, on scenes with a
known answer, and the batched simulator's grazing statistics."""

import dataclasses

import numpy as np
import pytest

from dogsim.env import HerdingConfig, HerdingSimulation
from dogsim.flock import FlockParams, StrombomFlock, initial_flock, noise_from_uniforms
from forcefit.terms import CentreAttraction, DogRepulsion, Inertia, Scene, StrombomRepulsion


def one_batch(*arrays):
    return [np.asarray(a, dtype=float)[None] for a in arrays]


def no_noise(positions):
    return np.zeros(positions.shape), np.zeros(positions.shape[:2], dtype=bool)


def test_a_lone_sheep_with_the_dog_behind_moves_straight_away_at_speed_delta():
    flock = StrombomFlock()
    position = np.array([[[100.0, 100.0]]])
    heading = np.array([[[1.0, 0.0]]])
    for _ in range(5):
        dog = position[:, 0] - np.array([[10.0, 0.0]])  # the dog follows 10 m behind
        new_position, new_heading = flock.step(position, heading, dog, *no_noise(position))
        displacement = new_position - position
        np.testing.assert_allclose(displacement, [[[1.0, 0.0]]], atol=1e-15)  # delta = 1, away from the dog
        np.testing.assert_allclose(new_heading, [[[1.0, 0.0]]], atol=1e-15)
        position, heading = new_position, new_heading
    np.testing.assert_allclose(position, [[[105.0, 100.0]]])


def test_a_lone_sheep_moves_exactly_delta_along_the_normalised_weighted_sum():
    params = FlockParams(delta=0.7)
    flock = StrombomFlock(params)
    position, heading, dog = one_batch([[50.0, 50.0]], [[0.0, 1.0]], [40.0, 50.0])
    noise = np.array([[[np.cos(2.0), np.sin(2.0)]]])
    new_position, new_heading = flock.step(position, heading, dog, noise, np.zeros((1, 1), bool))
    # alone: no attraction (it is its own centre), no repulsion; h H + rho_s R_s + e eps
    expected = params.h * np.array([0.0, 1.0]) + params.rho_s * np.array([1.0, 0.0]) + params.e * noise[0, 0]
    expected /= np.linalg.norm(expected)
    np.testing.assert_allclose(new_position[0, 0] - position[0, 0], 0.7 * expected, atol=1e-14)
    np.testing.assert_allclose(new_heading[0, 0], expected, atol=1e-15)


def test_two_sheep_closer_than_r_a_move_apart():
    flock = StrombomFlock()
    # side by side across the dog's line, 1 m apart (< r_a = 2); the dog 40 m away pushes both
    positions, headings, dog = one_batch([[100.0, 99.5], [100.0, 100.5]], [[1.0, 0.0], [1.0, 0.0]], [60.0, 100.0])
    new, _ = flock.step(positions, headings, dog, *no_noise(positions))
    gap_before = np.linalg.norm(positions[0, 1] - positions[0, 0])
    gap_after = np.linalg.norm(new[0, 1] - new[0, 0])
    assert gap_after > gap_before + 0.5
    assert new[0, 0, 1] < 99.5 and new[0, 1, 1] > 100.5  # apart along their common line
    # the repulsion outweighs the attraction to their centre (rho_a = 2 > c = 1.05)
    forces = flock.forces(positions, headings, dog)
    np.testing.assert_allclose(forces["repulsion"][0], [[0.0, -1.0], [0.0, 1.0]])
    np.testing.assert_allclose(forces["attraction"][0], [[0.0, 1.0], [0.0, -1.0]])


def test_two_grazing_sheep_closer_than_r_a_step_apart_without_any_dog():
    flock = StrombomFlock()
    positions, headings, dog = one_batch([[10.0, 10.0], [11.5, 10.0]], [[0.0, 1.0], [0.0, 1.0]], [290.0, 290.0])
    graze = np.ones((1, 2), dtype=bool)
    new, heads = flock.step(positions, headings, dog, np.zeros(positions.shape), graze)
    # grazing: unit(h H + rho_a R_a): (-2, 0.5) and (2, 0.5), normalised
    for k, sign in ((0, -1.0), (1, 1.0)):
        expected = np.array([sign * 2.0, 0.5]) / np.hypot(2.0, 0.5)
        np.testing.assert_allclose(new[0, k] - positions[0, k], expected, atol=1e-15)
        np.testing.assert_allclose(heads[0, k], expected, atol=1e-15)


def test_sheep_out_of_the_dogs_range_move_only_by_grazing():
    flock = StrombomFlock()
    rng = np.random.default_rng(1)
    positions = rng.uniform(0, 30, (3, 40, 2))
    headings = rng.normal(size=(3, 40, 2))
    headings /= np.linalg.norm(headings, axis=-1, keepdims=True)
    dog = np.full((3, 2), 200.0)  # more than r_s = 65 from every sheep
    noise = rng.normal(size=(3, 40, 2))
    graze = rng.random((3, 40)) < 0.3
    new, heads = flock.step(positions, headings, dog, noise, graze)
    moved = np.linalg.norm(new - positions, axis=-1)
    np.testing.assert_array_equal(moved[~graze], 0.0)  # undisturbed: stands still
    np.testing.assert_array_equal(heads[~graze], headings[~graze])  # and keeps its heading
    np.testing.assert_allclose(moved[graze], 1.0)  # a grazing step is delta long
    # a grazing step ignores the centre: it is unit(h H + rho_a R_a + e eps), with R_a from the term
    scene = Scene(positions, previous_velocity=headings, herder=dog)
    repulsion = StrombomRepulsion(2.0)(scene)
    expected = 0.5 * headings + 2.0 * repulsion + 0.3 * noise
    expected /= np.linalg.norm(expected, axis=-1, keepdims=True)
    np.testing.assert_allclose((new - positions)[graze], expected[graze], atol=1e-12)


def test_a_grazing_sheep_is_not_drawn_to_the_centre_but_a_threatened_one_is():
    params = FlockParams(h=0.0, e=0.0, rho_s=0.0)  # isolate the attraction
    flock = StrombomFlock(params)
    positions = np.array([[[0.0, 0.0], [100.0, 0.0], [100.0, 10.0]]])
    headings = np.tile([0.0, 1.0], (1, 3, 1))
    far_dog = np.array([[0.0, -200.0]])
    new, _ = flock.step(positions, headings, far_dog, np.zeros((1, 3, 2)), np.array([[True, False, False]]))
    # the grazing sheep has no force left (no neighbour within r_a, no inertia or noise): it stands
    np.testing.assert_array_equal(new, positions)
    near_dog = np.array([[0.0, -30.0]])  # within r_s of sheep 0 only
    new, _ = flock.step(positions, headings, near_dog, np.zeros((1, 3, 2)), np.zeros((1, 3), bool))
    centre = positions[0].mean(axis=0)
    expected = (centre - positions[0, 0]) / np.linalg.norm(centre - positions[0, 0])
    np.testing.assert_allclose(new[0, 0] - positions[0, 0], expected, atol=1e-15)
    np.testing.assert_array_equal(new[0, 1:], positions[0, 1:])  # the others do not see the dog


def test_local_centre_of_the_n_nearest_neighbours_instead_of_the_global_one():
    positions = np.array([[[0.0, 0.0], [10.0, 0.0], [10.0, 1.0], [-100.0, 0.0], [-101.0, 0.0], [-100.0, 1.0]]])
    headings = np.tile([0.0, 1.0], (1, 6, 1))
    dog = np.array([[0.0, -30.0]])
    noise, graze = np.zeros((1, 6, 2)), np.zeros((1, 6), bool)
    isolate = dict(h=0.0, e=0.0, rho_s=0.0)
    global_step, _ = StrombomFlock(FlockParams(**isolate)).step(positions, headings, dog, noise, graze)
    local_step, _ = StrombomFlock(FlockParams(n_neighbours=2, **isolate)).step(positions, headings, dog, noise, graze)
    assert global_step[0, 0, 0] < 0  # towards the global centre, at x ~ -48
    target = positions[0, 1:3].mean(axis=0)  # the two nearest neighbours
    np.testing.assert_allclose(local_step[0, 0], target / np.linalg.norm(target), atol=1e-15)


def test_the_forces_are_the_forcefit_terms():
    rng = np.random.default_rng(4)
    positions = rng.uniform(0, 12, (4, 30, 2))
    headings = rng.normal(size=(4, 30, 2))
    dog = rng.uniform(-20, 40, (4, 2))
    forces = StrombomFlock().forces(positions, headings, dog)
    scene = Scene(positions, previous_velocity=headings, herder=dog)
    np.testing.assert_array_equal(forces["inertia"], Inertia()(scene))
    np.testing.assert_array_equal(forces["attraction"], CentreAttraction()(scene))
    np.testing.assert_array_equal(forces["repulsion"], StrombomRepulsion(2.0)(scene))
    np.testing.assert_array_equal(forces["dog_repulsion"], DogRepulsion(65.0)(scene))


def test_episodes_are_stepped_independently():
    rng = np.random.default_rng(7)
    positions = rng.uniform(0, 10, (5, 20, 2))
    headings = rng.normal(size=(5, 20, 2))
    dog = rng.uniform(-10, 20, (5, 2))
    noise, graze = rng.normal(size=(5, 20, 2)), rng.random((5, 20)) < 0.5
    flock = StrombomFlock()
    together = flock.step(positions, headings, dog, noise, graze)
    for e in range(5):
        alone = flock.step(positions[e : e + 1], headings[e : e + 1], dog[e : e + 1], noise[e : e + 1], graze[e : e + 1])
        np.testing.assert_array_equal(alone[0][0], together[0][e])
        np.testing.assert_array_equal(alone[1][0], together[1][e])


def test_grazing_happens_with_probability_p_in_the_simulator():
    # a dog that no sheep can notice: every move is a grazing step
    config = HerdingConfig(flock=FlockParams(r_s=1e-6))
    simulation = HerdingSimulation(200, episodes=5, seed=3, config=config)
    moves = 0
    for _ in range(20):
        before = simulation.state.sheep
        after = simulation.step(np.zeros((5, 2))).sheep
        step = np.linalg.norm(after - before, axis=-1)
        assert np.all((step == 0.0) | np.isclose(step, 1.0))
        moves += int((step > 0).sum())
    trials = 200 * 5 * 20
    sd = np.sqrt(trials * 0.05 * 0.95)
    assert abs(moves - 0.05 * trials) < 5 * sd


def test_initial_flock_is_uniform_in_the_start_square_with_unit_headings():
    params = FlockParams()
    positions, headings = initial_flock(np.random.default_rng(0), 5000, params)
    assert positions.min() >= 75.0 and positions.max() <= 150.0
    np.testing.assert_allclose(positions.mean(axis=0), [112.5, 112.5], atol=1.5)
    np.testing.assert_allclose(np.linalg.norm(headings, axis=1), 1.0)
    noise, graze = noise_from_uniforms(np.random.default_rng(1).random((3, 7, 2)), 0.05)
    np.testing.assert_allclose(np.linalg.norm(noise, axis=-1), 1.0)
    assert graze.shape == (3, 7) and graze.dtype == bool


def test_defaults_are_the_thesis_parameters():
    p = FlockParams()
    assert (p.field_size, p.start_low, p.start_high) == (300.0, 75.0, 150.0)
    assert (p.r_a, p.r_s, p.h, p.c, p.rho_a, p.rho_s, p.e, p.delta, p.p) == (2, 65, 0.5, 1.05, 2, 1, 0.3, 1, 0.05)
    assert p.n_neighbours is None
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.r_a = 3.0  # type: ignore[misc]


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"r_a": -1.0}, r"r_a must be a positive finite number, got -1\.0"),
        ({"r_s": 0}, r"r_s must be a positive finite number, got 0"),
        ({"delta": float("nan")}, r"delta must be a positive finite number, got nan"),
        ({"c": -0.5}, r"c must be a non-negative finite number, got -0\.5"),
        ({"p": 1.5}, r"p must be a probability in \[0, 1\], got 1\.5"),
        ({"h": "big"}, r"h must be a non-negative finite number, got 'big'"),
        ({"rho_s": True}, r"rho_s must be a non-negative finite number, got True"),
        ({"n_neighbours": 0}, r"n_neighbours must be None or a positive integer, got 0"),
        ({"start_low": 200.0}, r"start_low must be below start_high"),
        ({"start_high": 400.0}, r"must lie in the field"),
    ],
)
def test_bad_parameters_are_refused_by_name(changes, message):
    with pytest.raises(ValueError, match=message):
        FlockParams(**changes)


def test_bad_arrays_are_refused_by_name():
    flock = StrombomFlock()
    positions = np.zeros((2, 3, 2))
    headings = np.zeros((2, 3, 2))
    dog = np.zeros((2, 2))
    noise, graze = np.zeros((2, 3, 2)), np.zeros((2, 3), bool)
    bad = positions.copy()
    bad[1, 2, 0] = np.nan
    with pytest.raises(ValueError, match=r"positions must be finite, got nan at index \(1, 2, 0\)"):
        flock.step(bad, headings, dog, noise, graze)
    with pytest.raises(ValueError, match=r"positions must have shape \(n_episodes, n_sheep, 2\), got \(3, 2\)"):
        flock.step(positions[0], headings, dog, noise, graze)
    with pytest.raises(ValueError, match=r"dog must have shape \(2, 2\) or \(2, n_dogs, 2\), got \(2,\)"):
        flock.step(positions, headings, dog[0], noise, graze)
    with pytest.raises(ValueError, match=r"graze must be a boolean array of shape \(2, 3\)"):
        flock.step(positions, headings, dog, noise, np.zeros((2, 3)))


# -- the forces as a list, several dogs, fences and obstacles ------------------------------------


def test_the_forces_are_a_list_of_weighted_terms_in_summing_order():
    from dogsim.flock import FlockTerm, strombom_terms

    params = FlockParams()
    terms = strombom_terms(params)
    assert [(t.term.name, t.weight, t.threatened) for t in terms] == [
        ("inertia", 0.5, False), ("repulsion", 2.0, False), ("attraction", 1.05, True), ("dog_repulsion", 1.0, True),
    ]
    assert [t.term.name for t in StrombomFlock(params).terms] == [t.term.name for t in terms]
    fenced = StrombomFlock(FlockParams(fence=300.0, obstacles=[(50.0, 50.0, 5.0)]))
    assert [t.term.name for t in fenced.terms][4:] == ["fence", "obstacle_0"]
    with pytest.raises(TypeError, match=r"extra_terms\[0\] must be a FlockTerm, got Inertia"):
        StrombomFlock(extra_terms=[Inertia()])
    with pytest.raises(ValueError, match=r"distinct names, got \['inertia'\]"):
        StrombomFlock(extra_terms=[FlockTerm(Inertia(), 1.0)])


def test_a_user_term_is_added_to_the_sum_without_editing_the_step():
    from dogsim.flock import FlockTerm
    from forcefit.terms import force_term

    @force_term
    def eastward(g):
        return g.vector(np.ones_like(g.positions.x), np.zeros_like(g.positions.x))

    positions, headings, dog = one_batch([[100.0, 100.0]], [[0.0, 1.0]], [0.0, 0.0])  # dog far away
    graze = np.ones((1, 1), bool)
    plain = StrombomFlock().step(positions, headings, dog, np.zeros_like(positions), graze)[0]
    pushed = StrombomFlock(extra_terms=[FlockTerm(eastward(), 10.0)]).step(
        positions, headings, dog, np.zeros_like(positions), graze
    )[0]
    np.testing.assert_allclose(plain[0, 0], [100.0, 101.0])  # grazes along its heading
    expected = np.array([10.0, 0.5]) / np.hypot(10.0, 0.5)
    np.testing.assert_allclose(pushed[0, 0] - positions[0, 0], expected)


def test_several_dogs_repel_with_the_sum_of_unit_vectors_away_from_each_dog_within_r_s():
    flock = StrombomFlock()
    sheep = np.array([[[100.0, 100.0], [200.0, 200.0]]])
    heads = np.zeros_like(sheep)
    dogs = np.array([[[90.0, 100.0], [100.0, 130.0], [100.0, 250.0]]])  # W (10), N (30), far (150)
    force = flock.forces(sheep, heads, dogs)["dog_repulsion"][0]
    np.testing.assert_allclose(force[0], [1.0, -1.0])  # east from the first, south from the second
    # the second sheep: only the third dog is within r_s = 65 (distance 111.8 > 65? no: 100.1)
    np.testing.assert_allclose(force[1], [0.0, 0.0])
    assert flock.disturbed(sheep, dogs).tolist() == [[True, False]]
    # one dog as (n, 1, 2) is exactly the single-dog step
    rng = np.random.default_rng(0)
    positions = rng.uniform(80, 120, (3, 20, 2))
    headings = np.repeat([[[1.0, 0.0]]], 20, axis=1).repeat(3, axis=0)
    dog = rng.uniform(60, 140, (3, 2))
    noise, graze = noise_from_uniforms(rng.random((3, 20, 2)), 0.05)
    a = flock.step(positions, headings, dog, noise, graze)
    b = flock.step(positions, headings, dog[:, None, :], noise, graze)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    # two dogs at the same place repel twice as much as one (a sum, not a mean)
    twice = flock.forces(positions, headings, np.repeat(dog[:, None, :], 2, axis=1))["dog_repulsion"]
    np.testing.assert_allclose(twice, 2.0 * flock.forces(positions, headings, dog)["dog_repulsion"])


def test_the_fence_and_obstacles_push_sheep_inwards_and_away():
    params = FlockParams(fence=200.0, obstacles=[(100.0, 100.0, 10.0)], wall_distance=5.0)
    flock = StrombomFlock(params)
    sheep = np.array([[[198.0, 50.0], [50.0, -3.0], [112.0, 100.0], [60.0, 60.0]]])
    f = flock.forces(sheep, np.zeros_like(sheep), np.array([[0.0, 300.0]]))
    np.testing.assert_allclose(f["fence"][0], [[-1.0, 0.0], [0.0, 1.0], [0.0, 0.0], [0.0, 0.0]])
    np.testing.assert_allclose(f["obstacle_0"][0], [[0.0, 0.0], [0.0, 0.0], [1.0, 0.0], [0.0, 0.0]])
    assert FlockParams().wall_terms() == []
    assert "fence" not in FlockParams().to_dict()
    assert params.to_dict()["obstacles"] == [[100.0, 100.0, 10.0]]


def test_fence_obstacle_and_start_growth_errors_name_the_value():
    with pytest.raises(ValueError, match=r"fence must hold the start square \[75, 150\]\^2 .* got fence=100"):
        FlockParams(fence=100.0)
    with pytest.raises(ValueError, match=r"obstacles\[0\] radius must be a positive finite number, got 0"):
        FlockParams(obstacles=[(1.0, 2.0, 0.0)])
    with pytest.raises(ValueError, match=r"obstacles must be a sequence of \(x, y, radius\) triples"):
        FlockParams(obstacles=[(1.0, 2.0)])
    params = FlockParams(start_density=0.04)
    assert params.start_square(200) == (75.0, 150.0)  # 75 m holds 225 sheep at 0.04 per m^2
    low, high = params.start_square(2000)
    assert high - low == pytest.approx(np.sqrt(2000 / 0.04)) and (low + high) / 2 == 112.5
    with pytest.raises(ValueError, match=r"start square of 5000 sheep at start_density=0.04 .* does not fit in the field"):
        params.start_square(5000)
    with pytest.raises(ValueError, match=r"does not fit in the fence \[0, 160\]\^2"):
        FlockParams(start_density=0.04, fence=160.0).start_square(1000)
