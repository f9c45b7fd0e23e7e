"""A native batched gymnasium ``VectorEnv`` of the herding task: many :class:`~dogsim.env.HerdingEnv` in one simulation.

``gymnasium.make_vec("dogsim/Herding-v0", num_envs=8, vectorization_mode="vector_entry_point")``
makes a :class:`HerdingVectorEnv`: its ``num_envs`` episodes are rows of one
:class:`~dogsim.env.HerdingSimulation`, stepped together (with the fused step where it applies,
:mod:`dogsim.fused`), instead of ``num_envs`` simulations of one episode each. Sub-env ``i`` is
the same env as the ``i``-th :class:`~dogsim.env.HerdingEnv` of a
``gymnasium.vector.SyncVectorEnv``: ``reset(seed=s)`` starts episode 0 of seed ``s + i`` in it
(``seed`` may also be a list, one root seed per sub-env), and a finished sub-env restarts on the
next step (gymnasium's ``NEXT_STEP`` autoreset) with the next episode of its seed. Observations,
rewards, terminations and truncations are therefore those of the ``SyncVectorEnv`` under the same
seeds and actions.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from dogsim.env import ENV_ID, HerdingConfig, HerdingSimulation, _observation_bounds, observe
from forcefit.validation import non_negative_int, positive_int


class HerdingVectorEnv(VectorEnv):
    """``num_envs`` herding episodes as one batched gymnasium vector env.

    Parameters
    ----------
    num_envs : int, default 1
    n_sheep : int, default 25
    config : HerdingConfig, optional
    engine : {"auto", "fused", "reference"}, default "auto"
        The simulation's sheep step (:class:`dogsim.env.HerdingSimulation`).

    Attributes
    ----------
    single_action_space : Discrete(8)
    single_observation_space : Box of shape (10,)
        Those of :class:`~dogsim.env.HerdingEnv`.
    action_space : MultiDiscrete of shape (num_envs,)
    observation_space : Box of shape (num_envs, 10)

    Examples
    --------
    >>> import gymnasium, numpy as np
    >>> import dogsim
    >>> envs = gymnasium.make_vec(dogsim.ENV_ID, num_envs=3, vectorization_mode="vector_entry_point", n_sheep=10)
    >>> observations, infos = envs.reset(seed=0)
    >>> observations.shape
    (3, 10)
    >>> observations, rewards, terminations, truncations, infos = envs.step(np.array([0, 4, 2]))
    >>> rewards.shape, terminations.dtype, infos["steps"]
    ((3,), dtype('bool'), array([1, 1, 1]))
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(
        self, num_envs: int = 1, n_sheep: int = 25, config: HerdingConfig | None = None, engine: str = "auto"
    ) -> None:
        self.num_envs = positive_int(num_envs, "num_envs")
        self.n_sheep = positive_int(n_sheep, "n_sheep")
        self.config = HerdingConfig() if config is None else config
        if not isinstance(self.config, HerdingConfig):
            raise TypeError(f"config must be a HerdingConfig, got {type(self.config).__name__}")
        if self.config.n_dogs != 1:
            raise ValueError(f"HerdingVectorEnv has one dog per env, got n_dogs={self.config.n_dogs}")
        self.engine = engine
        self.single_action_space = spaces.Discrete(8)
        low, high = _observation_bounds(self.config, self.n_sheep)
        self.single_observation_space = spaces.Box(low=low, high=high, dtype=np.float64)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self._seeds = np.zeros(self.num_envs, dtype=np.int64)
        self._episodes = np.zeros(self.num_envs, dtype=np.int64)
        self._simulation: HerdingSimulation | None = None
        self._restart = np.zeros(self.num_envs, dtype=bool)

    def _episode(self, row: int) -> HerdingSimulation:
        return HerdingSimulation(
            self.n_sheep, [int(self._episodes[row])], int(self._seeds[row]), self.config, engine=self.engine
        )

    def _infos(self) -> dict[str, Any]:
        state = self._simulation.state
        return {
            "seed": self._seeds.copy(),
            "episode": self._episodes.copy(),
            "steps": state.steps.copy(),
            "success": state.success.copy(),
            "collecting": state.collecting.copy(),
        }

    def reset(
        self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start episode 0 of every sub-env's seed (``seed + i``, or ``seed[i]`` for a list)."""
        if options:
            raise ValueError(f"HerdingVectorEnv.reset takes no options, got {sorted(options)}")
        if seed is None:
            generator, _ = seeding.np_random(None)
            roots = [int(generator.integers(2**63 - 1)) for _ in range(self.num_envs)]
        elif isinstance(seed, int | np.integer):
            roots = [non_negative_int(seed, "seed") + i for i in range(self.num_envs)]
        else:
            roots = [non_negative_int(s, "seed") for s in seed]
            if len(roots) != self.num_envs:
                raise ValueError(f"seed must be an int or {self.num_envs} ints, got {len(roots)}")
        self._seeds[:] = roots
        self._episodes[:] = 0
        simulation = HerdingSimulation(self.n_sheep, self.num_envs, 0, self.config, engine=self.engine)
        self._simulation = simulation
        for row in range(self.num_envs):
            simulation.replace_episode(row, self._episode(row))
        self._restart[:] = False
        return observe(simulation.state), self._infos()

    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Step every running sub-env by its action; restart those that ended on the step before."""
        if self._simulation is None:
            raise RuntimeError("call reset() before step()")
        actions = np.asarray(actions)
        if actions.shape != (self.num_envs,) or not np.issubdtype(actions.dtype, np.integer):
            raise ValueError(f"actions must be {self.num_envs} integers in 0..7, got {actions!r}")
        if actions.size and (actions.min() < 0 or actions.max() > 7):
            raise ValueError(f"actions must be integers in 0..7, got {actions!r}")
        simulation = self._simulation
        config = self.config
        before = simulation.state
        displacement = config.action_displacements[actions]
        after = before
        for _ in range(config.action_repeat):  # the finished rows (and those to restart) stand still
            after = simulation.step(displacement)
        rewards = np.where(self._restart, 0.0, before.goal_distance - after.goal_distance)
        ended = after.done & ~self._restart
        terminated = ended & (after.success | (after.steps < config.max_steps))
        truncated = ended & ~terminated
        for row in np.flatnonzero(self._restart):
            self._episodes[row] += 1
            simulation.replace_episode(int(row), self._episode(int(row)))
        self._restart = ended.copy()
        return observe(simulation.state), rewards, terminated, truncated, self._infos()


__all__ = ["ENV_ID", "HerdingVectorEnv"]
