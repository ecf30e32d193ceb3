"""Predator-prey (PP), Section 4.1 of AdaMa: slower learning predators chase a faster rule-based prey in a walled arena.

``from sb3_adama.envs.mpe import predator_prey_v0; env = predator_prey_v0.parallel_env()``
"""

from __future__ import annotations

import numpy as np

from sb3_adama.envs.mpe.core import BatchedWorld, StateBlock, _check_count, _check_positive
from sb3_adama.envs.mpe.parallel import scenario_faces

PREY_COLOR = np.array([46, 204, 64], dtype=np.uint8)
PREDATOR_COLOR = np.array([214, 69, 65], dtype=np.uint8)


class PredatorPreyWorld(BatchedWorld):
    """
    Predator-prey of Jiang & Lu, "Adaptive Learning Rates for Multi-Agent Reinforcement Learning"
    (AdaMa, AAMAS 2023), Section 4.1, batched: ``n_predators`` learning predators chase one faster prey.
    The team reward of a step is the number of predators touching the prey after the step
    (+1 each: centres closer than ``predator_size + prey_size``).

    The prey's rule: at every step it looks at the pre-step positions, as the predators do, and runs at
    ``prey_max_speed`` straight away from the nearest predator (the first one in agent order on a tie; it stands
    still if that predator is exactly on it). Everything lives in the walled arena
    ``[-arena_size, arena_size]^2``: a move that would cross a wall stops at it and loses the velocity component
    into the wall, so a fleeing prey slides along walls and can be cornered by predators that cooperate, but
    outruns any single predator in the open.

    Observation of predator i (``4 + 2 (n_predators - 1) + 4`` numbers, 14 by default): own velocity, own
    position, other predators' relative positions, then the prey's position relative to it (2) and the prey's
    velocity (2). The global state is the predators' and then the prey's positions, then their velocities.

    The prey's state is in the public views ``prey_pos`` and ``prey_vel`` of ``flat_state``, ``(n_envs, 2)``
    float64 (see :class:`~sb3_adama.envs.mpe.core.BatchedWorld` for setting a state by hand).

    :param n_envs: number of copies simulated together
    :param n_predators: number of learning predators (the paper: 4)
    :param predator_max_speed: predators' maximum speed, world units per second
    :param prey_max_speed: the prey's speed (the paper: faster than the predators)
    :param predator_size: predators' radius
    :param prey_size: the prey's radius
    :param horizon: episode length (Table 1: 20)
    :param arena_size: half the side of the walled square arena
    :param spawn_range: entities start uniformly in ``[-spawn_range, spawn_range]^2`` (at most ``arena_size``)
    :param render_size: side in pixels of rendered frames
    """

    n_rule_entities = 1
    extra_obs_dim = 4
    agent_prefix = "predator"

    prey_pos = StateBlock()
    prey_vel = StateBlock()

    def __init__(
        self,
        n_envs: int = 1,
        n_predators: int = 4,
        predator_max_speed: float = 1.0,
        prey_max_speed: float = 1.3,
        predator_size: float = 0.075,
        prey_size: float = 0.05,
        horizon: int = 20,
        arena_size: float = 1.0,
        spawn_range: float = 1.0,
        render_size: int = 256,
    ) -> None:
        _check_count("n_envs", n_envs, 1)
        _check_positive("prey_max_speed", prey_max_speed)
        _check_positive("prey_size", prey_size)
        self.prey_max_speed = float(prey_max_speed)
        self.prey_size = float(prey_size)
        super().__init__(
            n_envs=n_envs,
            n_agents=n_predators,
            n_landmarks=0,
            max_speed=predator_max_speed,
            agent_size=predator_size,
            landmark_size=prey_size,
            horizon=horizon,
            spawn_range=spawn_range,
            arena_size=arena_size,
            render_size=render_size,
        )
        self._catch_distance = self.agent_size + self.prey_size

    def _bind_views(self) -> None:
        super()._bind_views()
        self._prey_pos, self._prey_vel = self._mover_pos[:, self.n_agents], self._mover_vel[:, self.n_agents]

    def _extra_observation_columns(self, columns: np.ndarray, own: int) -> None:
        prey = self.n_agents
        for c in range(2):
            columns[self.pos_index(prey) + c, c] = 1.0  # prey position ...
            columns[own + c, c] = -1.0  # ... relative to the predator
            columns[self.vel_index(prey) + c, 2 + c] = 1.0  # prey velocity

    def _rule_velocities(self, out: np.ndarray) -> None:
        away = self._prey_pos[:, None, :] - self._agent_pos
        distance = np.hypot(away[..., 0], away[..., 1])
        nearest = distance.argmin(axis=1)
        away, distance = away[self._rows, nearest], distance[self._rows, nearest]
        # On the predator (distance 0) `away` is zero, and so is the velocity: the floor only avoids 0 / 0.
        speed_per_unit = self.prey_max_speed / np.maximum(distance, 1e-12)
        np.multiply(away, speed_per_unit[:, None], out=out[:, 0])

    def touching(self) -> np.ndarray:
        """:return: ``(n_envs, n_predators)`` bool, which predators touch the prey now"""
        to_prey = self._agent_pos - self._prey_pos[:, None, :]
        return np.hypot(to_prey[..., 0], to_prey[..., 1]) < self._catch_distance

    def reward(self) -> np.ndarray:
        return self.touching().sum(axis=1).astype(np.float64)

    def _render_items(self, index: int) -> list[tuple[np.ndarray, float, np.ndarray]]:
        items = [(self._prey_pos[index], self.prey_size, PREY_COLOR)]
        return items + [(xy, self.agent_size, PREDATOR_COLOR) for xy in self._agent_pos[index]]


PredatorPreyEnv, parallel_env, env = scenario_faces(PredatorPreyWorld, "predator_prey_v0", "predator-prey")
