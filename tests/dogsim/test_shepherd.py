"""The heuristic dog: the collect/drive switch at f_N, its target points, its speed and the stop
rule, checked on hand-made scenes and along simulated episodes."""

import math

import numpy as np
import pytest

from dogsim.env import HerdingConfig, HerdingState
from dogsim.runner import run
from dogsim.shepherd import HeuristicDog, collecting_threshold, heuristic_targets


def symmetric_flock(n_sheep, spread, centre=(150.0, 150.0)):
    """n_sheep - 2 sheep at the centre and two at +-spread along x: the centre stays put and the
    furthest sheep is exactly ``spread`` from it."""
    sheep = np.tile(np.asarray(centre, dtype=float), (n_sheep, 1))
    sheep[0, 0] += spread
    sheep[1, 0] -= spread
    return sheep


def state_of(sheep, dog, config=None):
    return HerdingState.from_arrays(np.asarray(sheep)[None], np.asarray(dog, dtype=float)[None], config=config)


@pytest.mark.parametrize("n_sheep", [4, 25, 100])
def test_collecting_and_driving_switch_exactly_at_f_n(n_sheep):
    f_n = collecting_threshold(n_sheep, 2.0)
    assert f_n == 2.0 * n_sheep ** (2 / 3)
    dog = HeuristicDog()
    phases = {}
    for label, spread in (("below", np.nextafter(f_n, 0)), ("at", f_n), ("above", np.nextafter(f_n, np.inf))):
        state = state_of(symmetric_flock(n_sheep, spread, centre=(0.0, 0.0)), [250.0, 250.0])
        assert state.furthest_distance[0] == spread
        command = dog.command(state)
        phases[label] = bool(command.collecting[0])
        assert phases[label] == bool(state.collecting[0])
    # "further than f_N": strictly beyond it collects, at or within it drives
    assert phases == {"below": False, "at": False, "above": True}


def test_the_collecting_point_is_r_a_beyond_the_furthest_sheep():
    sheep = symmetric_flock(25, 30.0)  # 30 > f_25 = 17.1: collect
    state = state_of(sheep, [200.0, 280.0])
    command = HeuristicDog(speed=1e6).command(state)  # fast enough to land on the target point
    assert command.collecting[0]
    furthest = sheep[state.furthest_index[0]]
    centre = sheep.mean(axis=0)
    expected = furthest + 2.0 * (furthest - centre) / np.linalg.norm(furthest - centre)
    np.testing.assert_allclose(command.target[0], expected)
    np.testing.assert_allclose(state.dog[0] + command.displacement[0], expected, atol=1e-9)


def test_the_driving_point_is_r_a_sqrt_n_behind_the_centre_from_the_goal():
    sheep = symmetric_flock(25, 3.0, centre=(120.0, 90.0))  # compact: drive
    config = HerdingConfig(goal=(0.0, 0.0))
    state = state_of(sheep, [250.0, 250.0], config)
    command = HeuristicDog().command(state)
    assert not command.collecting[0]
    centre = np.array([120.0, 90.0])
    expected = centre + 2.0 * math.sqrt(25) * centre / np.linalg.norm(centre)
    np.testing.assert_allclose(command.target[0], expected)
    # it heads there at its speed 1.5
    direction = (expected - state.dog[0]) / np.linalg.norm(expected - state.dog[0])
    np.testing.assert_allclose(command.displacement[0], 1.5 * direction)
    np.testing.assert_allclose(command.direction[0], direction)


def test_heuristic_targets_batched_over_episodes():
    furthest = np.array([[10.0, 0.0], [0.0, 3.0]])
    centre = np.array([[0.0, 0.0], [0.0, 0.0]])
    goal = np.array([0.0, -10.0])
    target, collecting = heuristic_targets(furthest, np.array([10.0, 3.0]), centre, goal, 8, 2.0)
    # f_8 = 8: the first episode collects, the second drives
    np.testing.assert_array_equal(collecting, [True, False])
    np.testing.assert_allclose(target, [[12.0, 0.0], [0.0, 2.0 * math.sqrt(8)]])


def test_the_dog_never_overshoots_its_target_point():
    sheep = symmetric_flock(100, 1.0, centre=(100.0, 100.0))  # driving point 20 m behind
    config = HerdingConfig()
    probe = HeuristicDog().command(state_of(sheep, [250.0, 250.0], config))
    near_target = probe.target[0] + np.array([0.3, -0.4])  # 0.5 away, 1.5 would overshoot
    command = HeuristicDog().command(state_of(sheep, near_target, config))
    np.testing.assert_allclose(near_target + command.displacement[0], probe.target[0], atol=1e-12)
    assert np.linalg.norm(command.displacement[0]) == pytest.approx(0.5)


def test_the_dog_stops_within_3_r_a_of_a_sheep_but_keeps_its_direction():
    sheep = symmetric_flock(25, 30.0)
    for distance, stops in ((5.9, True), (6.0, False), (6.1, False)):
        dog = sheep[0] + np.array([0.0, distance])  # 3 r_a = 6 from the nearest sheep
        command = HeuristicDog().command(state_of(sheep, dog))
        assert np.all(command.displacement == 0.0) == stops
        np.testing.assert_allclose(np.linalg.norm(command.direction[0]), 1.0)


def test_along_episodes_the_dog_never_exceeds_its_speed_and_stops_near_sheep():
    config = HerdingConfig(max_steps=300)
    result = run(HeuristicDog(), 20, n_episodes=6, seed=2, config=config, record=True)
    rec = result.recording
    steps = np.linalg.norm(np.diff(rec.dog, axis=0), axis=-1)  # (T, E)
    assert steps.max() <= 1.5 + 1e-12
    nearest = np.linalg.norm(rec.sheep[:-1] - rec.dog[:-1, :, None, :], axis=-1).min(axis=-1)
    alive = np.arange(steps.shape[0])[:, None] < rec.steps[None, :]
    stopped = alive & (nearest < 6.0)
    assert stopped.any() and (alive & ~stopped).any()
    np.testing.assert_array_equal(steps[stopped], 0.0)
    # every move is min(1.5, distance to the target point) towards it
    t, e = np.nonzero(alive & ~stopped)
    state = HerdingState.from_arrays(rec.sheep[t, e], rec.dog[t, e], config=config)
    command = HeuristicDog().command(state)
    np.testing.assert_allclose(rec.dog[t + 1, e] - rec.dog[t, e], command.displacement, atol=1e-12)
    to_target = np.linalg.norm(command.target - state.dog, axis=1)
    np.testing.assert_allclose(steps[t, e], np.minimum(1.5, to_target), atol=1e-12)
    assert (to_target > 1.5).any() and (to_target < 1.5).any()


def test_the_thesis_variant_drives_at_0_6():
    sheep = symmetric_flock(25, 3.0, centre=(120.0, 90.0))
    state = state_of(sheep, [250.0, 250.0])
    command = HeuristicDog(driving_speed=0.6).command(state)
    assert not command.collecting[0]
    assert np.linalg.norm(command.displacement[0]) == pytest.approx(0.6)
    collecting = state_of(symmetric_flock(25, 30.0), [250.0, 250.0])
    assert np.linalg.norm(HeuristicDog(driving_speed=0.6).command(collecting).displacement[0]) == pytest.approx(1.5)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"speed": -1.0}, r"speed must be None or a positive finite number, got -1\.0"),
        ({"driving_speed": 0}, r"driving_speed must be None or a positive finite number, got 0"),
        ({"stop_distance": float("nan")}, r"stop_distance must be None or a non-negative finite number"),
    ],
)
def test_bad_dog_parameters_are_refused(kwargs, message):
    with pytest.raises(ValueError, match=message):
        HeuristicDog(**kwargs)


# -- several dogs, limited vision, the cooperative dogs -------------------------------------------


def test_the_naive_dogs_each_run_the_heuristic_on_their_own():
    from dogsim.env import HerdingSimulation

    state = HerdingSimulation(30, episodes=3, seed=2, config=HerdingConfig(n_dogs=2)).state
    both = HeuristicDog().command(state)
    assert both.displacement.shape == (3, 2, 2)
    for j in range(2):
        alone = HeuristicDog().move(state.sheep, state.dogs[:, j], state.goal, r_a=2.0, dog_speed=1.5)
        np.testing.assert_array_equal(both.displacement[:, j], alone.displacement)


def test_a_dog_with_limited_vision_herds_what_it_sees_and_searches_when_it_sees_nothing():
    from dogsim.shepherd import sight

    sheep = np.array([[[100.0, 100.0], [104.0, 100.0], [250.0, 250.0]]])
    config = HerdingConfig(vision_radius=20.0)
    state = state_of(sheep[0], [90.0, 100.0], config)
    assert state.visible[0, 0].tolist() == [True, True, False]
    command = HeuristicDog().command(state)
    assert not command.searching[0] and not command.collecting[0]  # 2 sheep 4 m apart: drive them
    np.testing.assert_allclose(command.target[0], [102.0, 100.0] + 2.0 * np.sqrt(2) * np.array([102.0, 100.0]) / np.hypot(102.0, 100.0))
    blind = state_of(sheep[0], [10.0, 290.0], config)
    command = HeuristicDog().command(blind)
    assert command.searching[0]
    # at t = 0 it heads for the circle of radius vision / 2 round the start square's centre
    assert np.linalg.norm(command.target[0] - [112.5, 112.5]) == pytest.approx(10.0)
    near = state_of(sheep[0], [112.5, 122.5], config)  # on that circle: walk round it
    step = HeuristicDog().command(near).displacement[0]
    assert np.linalg.norm(step) == pytest.approx(1.5, abs=0.01) and step[0] < -1.4
    later = HeuristicDog().command(
        HerdingState.from_arrays(sheep, np.array([[10.0, 290.0]]), config=config, steps=np.array([200]))
    )
    assert np.linalg.norm(later.target[0] - [112.5, 112.5]) > 30.0  # the circle has widened
    cone = sight(sheep, np.array([[[90.0, 100.0]]]), np.array([[[-1.0, 0.0]]]), 20.0, view_angle=90.0)
    assert not cone.any()  # looking away, the dog sees nothing


def test_the_cooperative_dogs_split_the_flock_and_drive_side_by_side():
    from dogsim.shepherd import CooperativeDogs

    rng = np.random.default_rng(0)
    sheep = rng.normal(150.0, 3.0, (1, 100, 2))  # compact: drive
    dogs = np.array([[[200.0, 160.0], [160.0, 200.0], [190.0, 190.0], [210.0, 150.0]]])
    state = HerdingState.from_arrays(sheep, dogs)
    command = CooperativeDogs().command(state)
    assert not command.collecting.any()
    targets = command.target[0]
    centre = sheep[0].mean(axis=0)
    np.testing.assert_allclose(np.linalg.norm(targets - centre, axis=1), 2.0 * np.sqrt(100))
    gaps = np.linalg.norm(targets[:, None] - targets[None], axis=-1)[np.triu_indices(4, 1)]
    assert gaps.min() > 5.0  # 20 m arc slots, 30 degrees apart: about 10 m
    behind = centre / np.linalg.norm(centre)
    cos = (targets - centre) @ behind / np.linalg.norm(targets - centre, axis=1)
    np.testing.assert_allclose(np.sort(np.degrees(np.arccos(np.clip(cos, -1, 1)))), [15, 15, 45, 45], atol=1e-6)
    # two dogs, spread flock: each collects a different sheep, in its own half
    spread = np.concatenate([sheep[0], [[150.0, 260.0], [260.0, 150.0]]])[None]
    state = HerdingState.from_arrays(spread, dogs[:, :2])
    command = CooperativeDogs().command(state)
    assert command.collecting.all()
    assert np.linalg.norm(command.target[0, 0] - command.target[0, 1]) > 50.0


def test_cooperative_dogs_herd_a_flock_home():
    from dogsim.shepherd import CooperativeDogs

    result = run(CooperativeDogs(), n_sheep=30, n_episodes=4, seed=0, config=HerdingConfig(n_dogs=2))
    assert result.success.mean() >= 0.75


def test_large_flocks_are_gathered_below_68_m_and_driven_from_the_flocks_edge():
    from dogsim.shepherd import ClusterDog, CooperativeDogs, large_flock_rules

    rng = np.random.default_rng(0)
    sheep = rng.uniform(140.0, 160.0, (1, 1000, 2))  # a gathered flock of 1000, radius about 10 m
    centre = sheep[0].mean(axis=0)
    radius = 1.5 * np.linalg.norm(sheep[0] - centre, axis=1).mean()
    dog = np.array([[230.0, 230.0]])
    behind = centre / np.linalg.norm(centre)
    for controller, dogs in ((ClusterDog(), dog), (CooperativeDogs(), np.stack([dog, dog + 10.0], axis=1))):
        command = controller.command(HerdingState.from_arrays(sheep, dogs))
        assert not np.asarray(command.collecting).any()
        targets = np.asarray(command.target).reshape(-1, 2)
        # r_s / 2 = 32.5 m beyond the edge, not r_a sqrt(1000) = 63 m behind the centre
        np.testing.assert_allclose(np.linalg.norm(targets - centre, axis=1), radius + 32.5)
        assert (((targets - centre) @ behind) / (radius + 32.5) > 0.7).all()  # behind, within the 90 degree arc
    # 200 sheep or fewer: the heuristic's f_N and r_a sqrt(N); more: the threshold capped at 200
    threshold, distance = large_flock_rules(np.array([200.0, 2000.0]), np.array([50.0, 60.0]), 2.0, 65.0, 200, 0.5)
    np.testing.assert_allclose(threshold, [collecting_threshold(200, 2.0)] * 2)
    np.testing.assert_allclose(distance, [2.0 * math.sqrt(200), 2.0 * math.sqrt(2000)])  # edge + 32.5 is further
    spread = np.concatenate([sheep[0, :-1], [[150.0, 230.0]]])[None]  # one sheep 80 m out: gather
    assert ClusterDog().command(HerdingState.from_arrays(spread, dog)).collecting.all()
