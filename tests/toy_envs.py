"""Small PettingZoo parallel envs for the tests: cheap, seeded, with configurable per-agent sizes."""

import importlib
import importlib.util
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv


class ToyTeamEnv(ParallelEnv):
    """
    Agents each hold a point; the team is rewarded for bringing every point to a shared target.

    Agent i observes its point and the target (plus zero padding up to ``obs_sizes[i]``); its action moves its
    point (only the first 2 action entries matter). Reward: minus the mean distance to the target, for all.
    """

    metadata = {"name": "toy_team_v0", "render_modes": ["rgb_array"]}

    def __init__(
        self,
        n_agents: int = 2,
        obs_sizes: list[int] | None = None,
        action_sizes: list[int] | None = None,
        action_low: float = -1.0,
        action_high: float = 1.0,
        horizon: int = 10,
        drop_agent_at: int | None = None,
        action_space_kind: str = "box",
        obs_space_kind: str = "box",
        render_mode: str | None = None,
    ) -> None:
        self.possible_agents = [f"agent_{i}" for i in range(n_agents)]
        self.obs_sizes = obs_sizes or [4] * n_agents
        self.action_sizes = action_sizes or [2] * n_agents
        self.low, self.high = action_low, action_high
        self.horizon = horizon
        self.drop_agent_at = drop_agent_at
        self.action_space_kind = action_space_kind
        self.obs_space_kind = obs_space_kind
        self.render_mode = render_mode
        self.state_space = spaces.Box(-np.inf, np.inf, (2 * n_agents + 2,), np.float32)
        self._rng = np.random.default_rng()
        self.agents: list[str] = []

    def observation_space(self, agent: str) -> spaces.Space:
        size = self.obs_sizes[self.possible_agents.index(agent)]
        if self.obs_space_kind == "dict":
            return spaces.Dict({"x": spaces.Box(-np.inf, np.inf, (size,), np.float32)})
        return spaces.Box(-np.inf, np.inf, (size,), np.float32)

    def action_space(self, agent: str) -> spaces.Space:
        size = self.action_sizes[self.possible_agents.index(agent)]
        if self.action_space_kind == "discrete":
            return spaces.Discrete(5)
        if self.action_space_kind == "multidiscrete":
            return spaces.MultiDiscrete([3, 3])
        return spaces.Box(self.low, self.high, (size,), np.float32)

    def _obs(self) -> dict[str, np.ndarray]:
        out = {}
        for i, agent in enumerate(self.agents):
            obs = np.zeros(self.obs_sizes[i], dtype=np.float32)
            values = np.concatenate([self.pos[i], self.target])[: self.obs_sizes[i]]
            obs[: len(values)] = values
            out[agent] = {"x": obs} if self.obs_space_kind == "dict" else obs
        return out

    def state(self) -> np.ndarray:
        return np.concatenate([self.pos.reshape(-1), self.target]).astype(np.float32)

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None):
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        self.agents = list(self.possible_agents)
        self.t = 0
        self.pos = self._rng.uniform(-1, 1, size=(len(self.agents), 2))
        self.target = self._rng.uniform(-1, 1, size=2)
        return self._obs(), {agent: {} for agent in self.agents}

    def step(self, actions: dict[str, np.ndarray]):
        for i, agent in enumerate(self.possible_agents):
            a = np.asarray(actions[agent], dtype=np.float64).reshape(-1)
            # map [low, high] to [-1, 1]
            a = 2.0 * (a - self.low) / (self.high - self.low) - 1.0
            move = np.zeros(2)
            move[: min(2, a.size)] = a[:2]
            self.pos[i] = np.clip(self.pos[i] + 0.2 * move, -2, 2)
        self.t += 1
        distance = np.linalg.norm(self.pos - self.target, axis=1).mean()
        reward = -float(distance)
        done = self.t >= self.horizon
        obs = self._obs()
        if self.drop_agent_at is not None and self.t >= self.drop_agent_at:
            self.agents = self.agents[:-1]
            obs = {agent: obs[agent] for agent in self.agents}
        rewards = {agent: reward for agent in self.agents}
        terminations = {agent: False for agent in self.agents}
        truncations = {agent: done for agent in self.agents}
        infos = {agent: {} for agent in self.agents}
        if done:
            self.agents = []
        return obs, rewards, terminations, truncations, infos

    def render(self) -> np.ndarray:
        return np.zeros((8, 8, 3), dtype=np.uint8)


def make_toy_env(**kwargs: Any):
    from sb3_adama import JointActionWrapper

    append_state = kwargs.pop("append_state", False)
    return JointActionWrapper(ToyTeamEnv(**kwargs), append_state=append_state)


def installed_simple_spread() -> str:
    """mpe2's simple spread module, whichever version is installed: simple_spread_v4 (mpe2 1.2) or _v3 (mpe2 1.1)."""
    for path in ("mpe2.simple_spread_v4", "mpe2.simple_spread_v3"):
        if importlib.util.find_spec(path) is not None:
            return path
    raise ImportError("mpe2 has neither simple_spread_v4 nor simple_spread_v3: install the tests extra.")


class InfoReusingEnv(ToyTeamEnv):
    """ToyTeamEnv that hands out the same info dicts (and the same array inside them) at every call."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self._shared = {"counter": np.zeros(1)}
        self._infos = {agent: {"shared": self._shared} for agent in self.possible_agents}

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None):
        obs, _ = super().reset(seed=seed, options=options)
        self._shared["counter"][:] = 0  # in place: the same array as before
        return obs, self._infos

    def step(self, actions):
        obs, rewards, terminations, truncations, _ = super().step(actions)
        self._shared["counter"] += 1
        return obs, rewards, terminations, truncations, self._infos


def without_actor_floor(settings: dict) -> dict:
    """A run's settings as recorded before AdaMa's default became the floor: actor_floor left out (it was 0)."""
    kwargs = dict(settings["model_kwargs"]["lr_controller_kwargs"])
    del kwargs["actor_floor"]
    return {**settings, "model_kwargs": {**settings["model_kwargs"], "lr_controller_kwargs": kwargs}}
