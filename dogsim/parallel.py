"""Several dogs as a PettingZoo ``ParallelEnv``: every dog an agent, all moving at once.

:class:`HerdingParallelEnv` is one episode of a :class:`~dogsim.env.HerdingSimulation` with
``HerdingConfig(n_dogs=k)`` behind PettingZoo's parallel API: the agents ``"dog_0"`` ..
``"dog_{k-1}"`` each choose one of the eight moves of :class:`~dogsim.env.HerdingEnv` (a
``Discrete(8)`` action, ``dog_speed`` along it), observe the thesis's ten values as that dog sees
them (:func:`dogsim.env.observe` with ``dog=d``: its own position, and with limited vision the
sheep it sees), and share the reward (the decrease of the centre-to-goal distance: the dogs
cooperate). Seeding as :class:`~dogsim.env.HerdingEnv`: ``reset(seed=s)`` starts episode 0 of
seed ``s``, a later ``reset()`` the next episode. An agent whose action is missing from the
dict stands still.

PettingZoo is an optional dependency (``pip install herding[pettingzoo]``); this module imports it
when loaded, with an error that says what to install.
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np
from gymnasium import spaces

from dogsim.env import HerdingConfig, HerdingSimulation, _observation_bounds, observe
from forcefit.validation import non_negative_int, positive_int

try:
    from pettingzoo import ParallelEnv
except ImportError as error:  # pragma: no cover - pettingzoo is an optional extra
    raise ImportError(
        "dogsim.parallel needs PettingZoo: pip install pettingzoo (or herding[pettingzoo])"
    ) from error


class HerdingParallelEnv(ParallelEnv):
    """Herd a flock with several dogs, each an agent of a PettingZoo ``ParallelEnv``.

    Parameters
    ----------
    n_sheep : int, default 25
    n_dogs : int, default 2
        Sets ``config.n_dogs`` (a config given with another ``n_dogs`` is an error).
    config : HerdingConfig, optional

    Examples
    --------
    >>> env = HerdingParallelEnv(n_sheep=10, n_dogs=2)
    >>> observations, infos = env.reset(seed=0)
    >>> env.agents, observations["dog_1"].shape
    (['dog_0', 'dog_1'], (10,))
    >>> observations, rewards, terminations, truncations, infos = env.step({"dog_0": 0, "dog_1": 4})
    >>> rewards["dog_0"] == rewards["dog_1"], infos["dog_0"]["steps"]
    (True, 1)
    """

    metadata = {"render_modes": [], "name": "dogsim_herding_v0", "is_parallelizable": True}

    def __init__(self, n_sheep: int = 25, n_dogs: int = 2, config: HerdingConfig | None = None) -> None:
        self.n_sheep = positive_int(n_sheep, "n_sheep")
        n_dogs = positive_int(n_dogs, "n_dogs")
        if config is None:
            config = HerdingConfig(n_dogs=n_dogs)
        elif not isinstance(config, HerdingConfig):
            raise TypeError(f"config must be a HerdingConfig, got {type(config).__name__}")
        elif config.n_dogs != n_dogs:
            raise ValueError(f"n_dogs must equal config.n_dogs ({config.n_dogs}), got {n_dogs}")
        self.config = config
        self.possible_agents = [f"dog_{d}" for d in range(n_dogs)]
        self.agents: list[str] = []
        self.render_mode = None
        low, high = _observation_bounds(config, self.n_sheep)
        self._observation_space = spaces.Box(low=low, high=high, dtype=np.float64)
        self._action_space = spaces.Discrete(8)
        self._root_seed: int | None = None
        self._episode = -1
        self._simulation: HerdingSimulation | None = None

    @functools.cache  # noqa: B019 - one space per agent, as PettingZoo asks
    def observation_space(self, agent: str) -> spaces.Box:
        """The ten-value observation of :class:`~dogsim.env.HerdingEnv`, for every dog."""
        return self._observation_space

    @functools.cache  # noqa: B019
    def action_space(self, agent: str) -> spaces.Discrete:
        """``Discrete(8)``: the eight moves of :data:`dogsim.env.ACTION_VECTORS`."""
        return self._action_space

    def _observations(self) -> dict[str, np.ndarray]:
        every = observe(self._simulation.state, dog=None) if len(self.possible_agents) > 1 else None
        state = self._simulation.state
        if every is None:
            return {self.possible_agents[0]: observe(state)[0]}
        return {agent: every[0, d] for d, agent in enumerate(self.possible_agents)}

    def _infos(self) -> dict[str, dict[str, Any]]:
        state = self._simulation.state
        info = {"seed": self._root_seed, "episode": self._episode, "steps": int(state.steps[0]),
                "success": bool(state.success[0])}
        return {agent: dict(info) for agent in self.possible_agents}

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]]]:
        """Start an episode: episode 0 of ``seed``, or the next episode of the current seed.

        ``options`` are accepted and ignored (PettingZoo passes them through).
        """
        if seed is not None:
            self._root_seed = non_negative_int(seed, "seed")
            self._episode = -1
        elif self._root_seed is None:
            self._root_seed = int(np.random.SeedSequence().generate_state(1, np.uint64)[0] >> np.uint64(1))
        self._episode += 1
        self._simulation = HerdingSimulation(self.n_sheep, [self._episode], self._root_seed, self.config)
        self.agents = list(self.possible_agents)
        return self._observations(), self._infos()

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        """Move every dog by its action (a missing one stands still), then the sheep."""
        if self._simulation is None or not self.agents:
            raise RuntimeError("call reset() before step() (and after the episode ended)")
        k = len(self.possible_agents)
        displacement = np.zeros((1, k, 2))
        for agent, action in actions.items():
            if agent not in self.possible_agents:
                raise ValueError(f"unknown agent {agent!r}; the agents are {self.possible_agents}")
            if not self._action_space.contains(action):
                raise ValueError(f"the action of {agent} must be an integer in 0..7, got {action!r}")
            displacement[0, self.possible_agents.index(agent)] = self.config.action_displacements[int(action)]
        before = self._simulation.state
        after = before
        for _ in range(self.config.action_repeat):
            after = self._simulation.step(displacement)
            if after.done[0]:
                break
        reward = float(before.goal_distance[0] - after.goal_distance[0])
        terminated = bool(after.success[0] or (after.done[0] and after.steps[0] < self.config.max_steps))
        truncated = bool(after.done[0] and not terminated)
        observations, infos = self._observations(), self._infos()
        agents = list(self.agents)
        if terminated or truncated:
            self.agents = []
        return (
            {a: observations[a] for a in agents},
            {a: reward for a in agents},
            {a: terminated for a in agents},
            {a: truncated for a in agents},
            {a: infos[a] for a in agents},
        )

    def render(self) -> None:
        """No rendering (draw a recorded run with :mod:`dogsim.render` instead)."""
        return None

    def close(self) -> None:
        """Nothing to release."""


__all__ = ["HerdingParallelEnv"]
