"""The native batched VectorEnv against a SyncVectorEnv of HerdingEnv under the same seeds."""

import gymnasium
import numpy as np
import pytest
from gymnasium.vector import SyncVectorEnv

from dogsim.env import ENV_ID, HerdingConfig, HerdingEnv
from dogsim.vector import HerdingVectorEnv


def test_the_vector_env_equals_a_sync_vector_env_of_herding_envs():
    config = HerdingConfig(max_steps=25, goal_radius=40.0)
    native = gymnasium.make_vec(ENV_ID, num_envs=3, vectorization_mode="vector_entry_point", n_sheep=8, config=config)
    assert isinstance(native.unwrapped, HerdingVectorEnv)
    sync = SyncVectorEnv([lambda: HerdingEnv(n_sheep=8, config=config) for _ in range(3)])
    assert native.single_observation_space == sync.single_observation_space
    assert native.action_space == sync.action_space
    a, _ = native.reset(seed=7)
    b, _ = sync.reset(seed=7)
    np.testing.assert_array_equal(a, b)
    rng = np.random.default_rng(0)
    ended = 0
    for _ in range(70):  # several episodes per sub-env: the autoresets line up
        actions = rng.integers(0, 8, size=3)
        out_native = native.step(actions)
        out_sync = sync.step(actions)
        for x, y in zip(out_native[:4], out_sync[:4], strict=True):
            np.testing.assert_allclose(x, y, rtol=0, atol=1e-12)
        ended += int(out_native[2].sum() + out_native[3].sum())
    assert ended >= 6


def test_the_vector_env_checks_its_input():
    env = HerdingVectorEnv(num_envs=2, n_sheep=4)
    with pytest.raises(RuntimeError, match="call reset"):
        env.step(np.zeros(2, int))
    env.reset(seed=[3, 5])
    with pytest.raises(ValueError, match="actions must be 2 integers in 0..7"):
        env.step(np.zeros(3, int))
    with pytest.raises(ValueError, match="seed must be an int or 2 ints, got 3"):
        env.reset(seed=[1, 2, 3])
    with pytest.raises(ValueError, match="num_envs must be a positive integer, got 0"):
        HerdingVectorEnv(num_envs=0)
