"""Clustering (CL), Section 4.1 of AdaMa: agents must gather around their own, moving, centre.

``from sb3_adama.envs.mpe import clustering_v0; env = clustering_v0.parallel_env()``
"""

from __future__ import annotations

import numpy as np

from sb3_adama.envs.mpe.core import LANDMARK_COLOR, BatchedWorld, _check_count
from sb3_adama.envs.mpe.parallel import scenario_faces


class ClusteringWorld(BatchedWorld):
    """
    Clustering of Jiang & Lu, "Adaptive Learning Rates for Multi-Agent Reinforcement Learning"
    (AdaMa, AAMAS 2023), Section 4.1, batched: ``n_agents`` agents and no landmark. The team reward is
    ``-sum_i ||p_i - p_bar||`` with ``p_bar`` the mean of the agents' positions, which moves with every agent.

    Observation of agent i (``4 + 2 (n_agents - 1)`` numbers, 18 by default): own velocity, own position,
    other agents' relative positions.

    :param n_envs: number of copies simulated together
    :param n_agents: number of agents (the paper: 8)
    :param max_speed: agents' maximum speed, world units per second
    :param agent_size: agents' radius (drawing only)
    :param horizon: episode length (Table 1: 10)
    :param spawn_range: agents start uniformly in ``[-spawn_range, spawn_range]^2``
    :param render_size: side in pixels of rendered frames
    """

    def __init__(
        self,
        n_envs: int = 1,
        n_agents: int = 8,
        max_speed: float = 1.0,
        agent_size: float = 0.05,
        horizon: int = 10,
        spawn_range: float = 1.0,
        render_size: int = 256,
    ) -> None:
        _check_count("n_agents", n_agents, 2)
        super().__init__(
            n_envs=n_envs,
            n_agents=n_agents,
            n_landmarks=0,
            max_speed=max_speed,
            agent_size=agent_size,
            landmark_size=agent_size,
            horizon=horizon,
            spawn_range=spawn_range,
            render_size=render_size,
        )

    def _bind_views(self) -> None:
        super()._bind_views()
        start, stop = self.pos_index(0), self.pos_index(self.n_agents)
        self._x = self.flat_state[:, start:stop:2]
        self._y = self.flat_state[:, start + 1 : stop : 2]

    def reward(self) -> np.ndarray:
        # On the x and y columns apart: reductions over a trailing axis of size 2 cost twice as much at large batches.
        x, y = self._x, self._y
        centre_x = x.sum(axis=1, keepdims=True) * (1.0 / self.n_agents)
        centre_y = y.sum(axis=1, keepdims=True) * (1.0 / self.n_agents)
        return -np.hypot(x - centre_x, y - centre_y).sum(axis=1)

    def _render_items(self, index: int) -> list[tuple[np.ndarray, float, np.ndarray]]:
        # The centre the agents are rewarded for gathering around, drawn under them as a small grey disc.
        centre = self._agent_pos[index].mean(axis=0)
        return [(centre, 0.5 * self.agent_size, LANDMARK_COLOR)] + super()._render_items(index)


ClusteringEnv, parallel_env, env = scenario_faces(ClusteringWorld, "clustering_v0", "clustering")
