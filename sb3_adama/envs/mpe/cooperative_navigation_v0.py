"""Cooperative navigation (CN), Section 4.1 of AdaMa: each agent must reach its landmark; the farthest sets the reward.

``from sb3_adama.envs.mpe import cooperative_navigation_v0; env = cooperative_navigation_v0.parallel_env()``
"""

from __future__ import annotations

import numpy as np

from sb3_adama.envs.mpe.core import PALETTE, BatchedWorld
from sb3_adama.envs.mpe.parallel import scenario_faces


class CooperativeNavigationWorld(BatchedWorld):
    """
    Cooperative navigation of Jiang & Lu, "Adaptive Learning Rates for Multi-Agent Reinforcement Learning"
    (AdaMa, AAMAS 2023), Section 4.1, batched: ``n_agents`` agents and as many landmarks, agent i belonging to
    landmark i. The team reward is ``-max_i d_i`` with ``d_i`` the distance from agent i to landmark i, so the
    agent farthest from its landmark alone sets it.

    Observation of agent i (``4 + 2 n_agents + 2 (n_agents - 1)`` numbers, 18 by default): own velocity, own
    position, every landmark's relative position (landmark order), other agents' relative positions.

    :param n_envs: number of copies simulated together
    :param n_agents: number of agents, and of landmarks (the paper: 4)
    :param max_speed: agents' maximum speed, world units per second
    :param agent_size: agents' radius (drawing only)
    :param landmark_size: landmarks' radius (drawing only)
    :param horizon: episode length (Table 1: 6)
    :param spawn_range: entities start uniformly in ``[-spawn_range, spawn_range]^2``
    :param render_size: side in pixels of rendered frames
    """

    def __init__(
        self,
        n_envs: int = 1,
        n_agents: int = 4,
        max_speed: float = 1.0,
        agent_size: float = 0.05,
        landmark_size: float = 0.05,
        horizon: int = 6,
        spawn_range: float = 1.0,
        render_size: int = 256,
    ) -> None:
        super().__init__(
            n_envs=n_envs,
            n_agents=n_agents,
            n_landmarks=n_agents,
            max_speed=max_speed,
            agent_size=agent_size,
            landmark_size=landmark_size,
            horizon=horizon,
            spawn_range=spawn_range,
            render_size=render_size,
        )

    def reward(self) -> np.ndarray:
        to_own = self._agent_pos - self._landmark_pos
        return -np.hypot(to_own[..., 0], to_own[..., 1]).max(axis=1)

    def _render_items(self, index: int) -> list[tuple[np.ndarray, float, np.ndarray]]:
        # A landmark takes a pale version of its agent's colour, so that the pairing is visible.
        pale = (PALETTE.astype(np.int64) + 2 * 255) // 3
        items = [
            (xy, self.landmark_size * 1.5, pale[i % len(pale)].astype(np.uint8))
            for i, xy in enumerate(self._landmark_pos[index])
        ]
        return items + super()._render_items(index)[self.n_landmarks :]


CooperativeNavigationEnv, parallel_env, env = scenario_faces(
    CooperativeNavigationWorld, "cooperative_navigation_v0", "cooperative navigation"
)
