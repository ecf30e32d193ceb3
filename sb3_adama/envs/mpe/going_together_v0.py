"""Going together (GT), Section 4.1 of AdaMa: two agents must reach one landmark without drifting apart.

``from sb3_adama.envs.mpe import going_together_v0; env = going_together_v0.parallel_env()``
"""

from __future__ import annotations

import numpy as np

from sb3_adama.envs.mpe.core import BatchedWorld, _check_count
from sb3_adama.envs.mpe.parallel import scenario_faces


class GoingTogetherWorld(BatchedWorld):
    """
    Going together of Jiang & Lu, "Adaptive Learning Rates for Multi-Agent Reinforcement Learning"
    (AdaMa, AAMAS 2023), Section 4.1, batched: ``n_agents`` agents and one landmark. The team reward is
    ``-0.5 (d_1 + d_2) - d_12`` with ``d_i`` the distance from agent i to the landmark and ``d_12`` the
    distance between the agents; for more than two agents it generalises to
    ``-mean_i d_i - mean_{i<j} d_ij``, which is the paper's formula at two.

    Observation of agent i (``4 + 2 + 2 (n_agents - 1)`` numbers, 8 by default): own velocity, own position,
    landmark relative position, other agents' relative positions.

    :param n_envs: number of copies simulated together
    :param n_agents: number of agents (the paper: 2)
    :param max_speed: agents' maximum speed, world units per second
    :param agent_size: agents' radius (drawing only)
    :param landmark_size: the landmark's radius (drawing only)
    :param horizon: episode length (Table 1: 10)
    :param spawn_range: entities start uniformly in ``[-spawn_range, spawn_range]^2``
    :param render_size: side in pixels of rendered frames
    """

    def __init__(
        self,
        n_envs: int = 1,
        n_agents: int = 2,
        max_speed: float = 1.0,
        agent_size: float = 0.05,
        landmark_size: float = 0.05,
        horizon: int = 10,
        spawn_range: float = 1.0,
        render_size: int = 256,
    ) -> None:
        _check_count("n_agents", n_agents, 2)
        super().__init__(
            n_envs=n_envs,
            n_agents=n_agents,
            n_landmarks=1,
            max_speed=max_speed,
            agent_size=agent_size,
            landmark_size=landmark_size,
            horizon=horizon,
            spawn_range=spawn_range,
            render_size=render_size,
        )
        # Columns hold agent_i - landmark (i < n_agents), then agent_i - agent_j (i < j), x and y interleaved: each
        # is a difference of two state entries, so one product with this 0/+-1 matrix gives them all exactly.
        pairs = [(self.pos_index(i), self._landmark_offset) for i in range(self.n_agents)]
        pairs += [
            (self.pos_index(i), self.pos_index(j))
            for i in range(self.n_agents)
            for j in range(i + 1, self.n_agents)
        ]
        self._difference_matrix = np.zeros((self.state_dim, 2 * len(pairs)))
        for k, (a, b) in enumerate(pairs):
            for c in range(2):
                self._difference_matrix[a + c, 2 * k + c] = 1.0
                self._difference_matrix[b + c, 2 * k + c] = -1.0
        self._n_pairs = len(pairs) - self.n_agents

    def reward(self) -> np.ndarray:
        difference = self.flat_state @ self._difference_matrix
        distance = np.hypot(difference[:, 0::2], difference[:, 1::2])
        n = self.n_agents
        return distance[:, :n].sum(axis=1) * (-1.0 / n) - distance[:, n:].sum(axis=1) * (1.0 / self._n_pairs)


GoingTogetherEnv, parallel_env, env = scenario_faces(GoingTogetherWorld, "going_together_v0", "going together")
