"""Several dogs as a PettingZoo ParallelEnv."""

import numpy as np
import pytest

pytest.importorskip("pettingzoo")

from pettingzoo.test import parallel_api_test  # noqa: E402

from dogsim.env import HerdingConfig  # noqa: E402
from dogsim.parallel import HerdingParallelEnv  # noqa: E402


def test_the_parallel_env_passes_the_pettingzoo_api_test():
    parallel_api_test(HerdingParallelEnv(n_sheep=6, n_dogs=3, config=HerdingConfig(n_dogs=3, max_steps=40)),
                      num_cycles=60)


def test_the_dogs_share_the_reward_and_the_episode_ends_for_all():
    env = HerdingParallelEnv(n_sheep=5, n_dogs=2, config=HerdingConfig(n_dogs=2, max_steps=3))
    observations, _ = env.reset(seed=1)
    assert not np.array_equal(observations["dog_0"][6:8], observations["dog_1"][6:8])  # each sees itself
    for _ in range(3):
        _, rewards, terminations, truncations, _ = env.step({"dog_0": 1, "dog_1": 5})
        assert rewards["dog_0"] == rewards["dog_1"]
    assert truncations == {"dog_0": True, "dog_1": True} and env.agents == []
    with pytest.raises(RuntimeError, match="call reset"):
        env.step({"dog_0": 0})
    env.reset()
    with pytest.raises(ValueError, match="unknown agent 'cat'"):
        env.step({"cat": 0})
    with pytest.raises(ValueError, match=r"n_dogs must equal config.n_dogs \(1\), got 2"):
        HerdingParallelEnv(n_dogs=2, config=HerdingConfig())
