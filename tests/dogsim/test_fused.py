"""The fused step (dogsim.fused) against the reference step (forcefit terms), on the same draws."""

import numpy as np
import pytest

from dogsim import fused
from dogsim.env import HerdingConfig, HerdingSimulation
from dogsim.flock import FlockParams, StrombomFlock, noise_from_uniforms
from dogsim.runner import run
from dogsim.shepherd import HeuristicDog

pytestmark = pytest.mark.skipif(not fused.HAVE_NUMBA, reason="the fused step needs numba")


def _reference_step(positions, headings, dog, uniforms, params):
    noise, graze = noise_from_uniforms(uniforms, params.p)
    return StrombomFlock(params).step(positions, headings, dog, noise, graze)


#: a fence round [0, 160]^2 with a wide zone and two obstacles, so that many sheep feel them
_WALLS = {"fence": 160.0, "obstacles": ((100.0, 100.0, 8.0), (140.0, 90.0, 5.0)), "wall_distance": 12.0,
          "rho_w": 1.5}


@pytest.mark.parametrize("walls", [False, True])
@pytest.mark.parametrize(("n_sheep", "n_dogs"), [(1, 1), (2, 1), (30, 1), (30, 3)])
def test_sheep_step_equals_the_reference_on_the_same_draws(n_sheep, n_dogs, walls):
    rng = np.random.default_rng(n_sheep)
    # a spread flock, a packed flock (many pairs within r_a) and far stragglers
    positions = rng.uniform(75.0, 150.0, (5, n_sheep, 2))
    positions[1] = 100.0 + rng.uniform(0.0, 3.0, (n_sheep, 2))
    positions[2, 0] = (5000.0, -3000.0)  # the cells radix-sorted
    positions[4, 0] = (3.0e6, 0.0)  # more cells than the grid takes: every pair tested
    angle = rng.uniform(0.0, 2.0 * np.pi, (5, n_sheep))
    headings = np.stack([np.cos(angle), np.sin(angle)], axis=-1)
    dog = np.array([[90.0, 90.0], [101.0, 101.0], [300.0, 300.0], [120.0, 80.0], [0.0, 0.0]])
    if n_dogs > 1:  # the first dog as above, the others around the flock
        dog = np.concatenate([dog[:, None], rng.uniform(60.0, 170.0, (5, n_dogs - 1, 2))], axis=1)
    params = FlockParams(p=0.3, **(_WALLS if walls else {}))
    if walls:  # sheep on the fence's edges, in its corners and outside it
        positions[3, : min(n_sheep, 6)] = np.array([[1.0, 80.0], [159.0, 2.0], [-3.0, 170.0], [80.0, 155.0],
                                                    [150.0, 150.0], [104.0, 100.0]])[: min(n_sheep, 6)]
    for _ in range(3):
        uniforms = rng.random(positions.shape)
        expected = _reference_step(positions, headings, dog, uniforms, params)
        got = fused.sheep_step(positions, headings, dog, uniforms, params)
        np.testing.assert_allclose(got[0], expected[0], rtol=0, atol=1e-12)
        np.testing.assert_allclose(got[1], expected[1], rtol=0, atol=1e-12)
        positions, headings = expected


@pytest.mark.parametrize("walls", [False, True])
@pytest.mark.parametrize("n_dogs", [1, 2])
def test_a_run_under_the_heuristic_equals_the_reference(n_dogs, walls):
    flock = FlockParams(fence=160.0, obstacles=((100.0, 100.0, 8.0),), wall_distance=12.0) if walls else FlockParams()
    config = HerdingConfig(max_steps=150, n_dogs=n_dogs, flock=flock)
    assert fused.heuristic_applies(config) is None
    a = run(HeuristicDog(), 12, 6, seed=3, config=config, engine="reference")
    b = run(HeuristicDog(), 12, 6, seed=3, config=config, engine="fused")
    np.testing.assert_array_equal(a.steps, b.steps)
    np.testing.assert_array_equal(a.success, b.success)
    for name in ("sheep", "headings", "dogs", "dog_headings"):
        np.testing.assert_allclose(getattr(b.final_state, name), getattr(a.final_state, name), rtol=0, atol=1e-12)


@pytest.mark.parametrize("walls", [False, True])
@pytest.mark.parametrize("n_dogs", [1, 3])
def test_the_simulation_steps_equal_the_reference_under_any_displacements(n_dogs, walls):
    rng = np.random.default_rng(0)
    flock = FlockParams(**_WALLS) if walls else FlockParams()
    config = HerdingConfig(max_steps=40, n_dogs=n_dogs, flock=flock)
    sims = {e: HerdingSimulation(9, 4, seed=1, config=config, engine=e) for e in ("reference", "fused")}
    assert {e: s.engine for e, s in sims.items()} == {"reference": "reference", "fused": "fused"}
    for _ in range(40):
        move = rng.normal(size=(4, n_dogs, 2))
        states = {e: s.step(move) for e, s in sims.items()}
        np.testing.assert_allclose(states["fused"].sheep, states["reference"].sheep, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(states["fused"].done, states["reference"].done)


def test_the_threads_do_not_change_the_numbers():
    # enough work per block that the steps and the random draws are dealt out to the threads
    assert 16 * 64 * 30 >= fused._MIN_THREADED_WORK
    before = fused.get_threads()
    try:
        fused.set_threads(1)
        one = run(HeuristicDog(), 30, 16, seed=5, max_steps=80, engine="fused")
        fused.set_threads(2)
        two = run(HeuristicDog(), 30, 16, seed=5, max_steps=80, engine="fused")
    finally:
        fused.set_threads(before)
    np.testing.assert_array_equal(one.final_state.sheep, two.final_state.sheep)
    with pytest.raises(ValueError, match="n must be a positive integer, got 0"):
        fused.set_threads(0)


@pytest.mark.parametrize("n_rows, threads", [(1, 2), (7, 2), (125, 2), (125, 3), (1000, 8)])
def test_the_threads_take_shrinking_parts_that_cover_every_row_once(n_rows, threads):
    chunks = fused._guided_chunks(n_rows, threads)
    covered = np.concatenate([np.arange(a, b) for a, b in chunks])
    np.testing.assert_array_equal(covered, np.arange(n_rows))
    sizes = [b - a for a, b in chunks]
    assert sizes == sorted(sizes, reverse=True) and min(sizes) >= 1
    assert sizes[0] == -(-n_rows // (2 * threads))


def test_for_parts_calls_the_function_on_every_row_once_on_several_threads():
    before = fused.get_threads()
    seen = []
    try:
        fused.set_threads(3)
        fused.for_parts(lambda part: seen.extend(part.tolist()), np.arange(10, 60), work=10**9)
    finally:
        fused.set_threads(before)
    assert sorted(seen) == list(range(10, 60))


def test_auto_falls_back_to_the_reference_where_the_kernel_does_not_apply():
    assert HerdingSimulation(5, 1, engine="auto").engine == "fused"
    assert HerdingSimulation(5, 1, config=HerdingConfig(n_dogs=2)).engine == "fused"
    fenced = HerdingConfig(flock=FlockParams(fence=300.0, obstacles=((50.0, 50.0, 5.0),)))
    assert HerdingSimulation(5, 1, config=fenced).engine == "fused"
    local = HerdingConfig(flock=FlockParams(n_neighbours=3))
    assert HerdingSimulation(5, 1, config=local).engine == "reference"
    with pytest.raises(ValueError, match="engine='fused' cannot run this task: the fused step has no local centre"):
        HerdingSimulation(5, 1, config=local, engine="fused")
    with pytest.raises(ValueError, match="engine must be one of"):
        HerdingSimulation(5, 1, engine="fast")
    assert fused.heuristic_applies(HerdingConfig(vision_radius=20.0)) == "the fused heuristic dog sees every sheep"
    assert fused.heuristic_applies(HerdingConfig()) is None
