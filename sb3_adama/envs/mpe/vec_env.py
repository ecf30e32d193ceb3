"""The Stable-Baselines3 face of the MPE scenarios: one batched world stepping ``n_envs`` copies per array operation."""

from __future__ import annotations

import time
import warnings
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvObs, VecEnvStepReturn

from sb3_adama.envs.layout import make_agent_layout
from sb3_adama.envs.mpe.core import BatchedWorld
from sb3_adama.envs.mpe.registration import SCENARIOS, scenario_name


class MPEVecEnv(VecEnv):
    """
    An SB3 ``VecEnv`` over a batched MPE world of AdaMa (Jiang & Lu, AAMAS 2023), laid out as
    ``JointActionWrapper`` lays out one copy, so that MADDPG trains on it directly:

    - observation: the agents' observations concatenated in agent order, float32 (then the global state if
      ``append_state``); action: the agents' ``Box(-1, 1, (2,))`` actions concatenated in agent order
    - reward: the team reward, float32, one per copy
    - ``agent_layout`` (also through ``get_attr("agent_layout")``): built by ``make_agent_layout``

    Episodes end only by truncation at the horizon. Copies that end are reset at once (SB3 auto-reset); their info
    holds ``terminal_observation``, ``TimeLimit.truncated=True`` and, like SB3's ``Monitor``,
    ``episode = {"r": return, "l": length, "t": seconds since creation}``, so ``rollout/ep_rew_mean`` is logged
    without a monitor wrapper. Accordingly ``env_is_wrapped(Monitor)`` is true (``evaluate_policy`` then reads
    those returns); a ``VecMonitor`` on top still works, warns that it overwrites ``episode`` and does so.

    The copies share one world object: ``get_attr`` returns the shared value once per copy, ``set_attr`` sets it for
    all copies, and ``env_method`` supports the per-copy methods ``"render"`` and ``"state"``.

    :param world: the scenario's simulator, built with ``n_envs`` copies
    :param render_mode: ``"rgb_array"`` to get frames from ``render()`` / ``get_images()``, or ``None``
    :param append_state: append the global state to every joint observation (``JointActionWrapper(append_state=True)``)
    """

    def __init__(self, world: BatchedWorld, render_mode: str | None = None, append_state: bool = False) -> None:
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be 'rgb_array' or None, got {render_mode!r}.")
        self.world = world
        self.render_mode = render_mode
        self.append_state = bool(append_state)
        self.possible_agents = list(world.agents)
        n_agents, obs_dim = world.n_agents, world.obs_dim
        state_dim = world.state_dim if self.append_state else None
        self.agent_layout = make_agent_layout(
            world.agents, [obs_dim] * n_agents, [world.action_dim] * n_agents, state_dim
        )
        joint_obs_dim = n_agents * obs_dim + (state_dim or 0)
        super().__init__(
            world.n_envs,
            spaces.Box(-np.inf, np.inf, (joint_obs_dim,), np.float32),
            spaces.Box(-1.0, 1.0, (n_agents * world.action_dim,), np.float32),
        )
        self._action_shape = (world.n_envs, n_agents, world.action_dim)
        self._action_size = world.n_envs * n_agents * world.action_dim
        self._episode_returns = np.zeros(world.n_envs)
        self._episode_lengths = np.zeros(world.n_envs, dtype=np.int64)
        self._t_start = time.time()
        self._actions: np.ndarray | None = None

    def _joint_obs(self, indices: np.ndarray | None = None) -> np.ndarray:
        return self.world.joint_observations(indices, self.append_state)

    def reset(self) -> VecEnvObs:
        self.world.reset(None, self._seeds)
        # Seeds and options are used once, as in DummyVecEnv.
        self._reset_seeds()
        self._reset_options()
        self.reset_infos = [{} for _ in range(self.num_envs)]
        self._episode_returns[:] = 0.0
        self._episode_lengths[:] = 0
        return self._joint_obs()

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        actions = np.asarray(self._actions)
        if actions.size != self._action_size:
            raise ValueError(
                f"Expected actions of shape {(self.num_envs, self.action_space.shape[0])} (copies, joint action), "
                f"got {actions.shape}."
            )
        reward, done = self.world.step(actions.reshape(self._action_shape))
        obs = self._joint_obs()
        self._episode_returns += reward
        self._episode_lengths += 1
        if not done.any():
            return obs, reward.astype(np.float32), done, [{} for _ in range(self.num_envs)]
        ended = np.flatnonzero(done)
        # Copies share the horizon, so they usually end together: then no per-copy indexing is needed.
        every = len(ended) == self.num_envs
        # Both are arrays that nothing writes to afterwards (a fresh obs is built for the reset copies).
        terminal = obs if every else obs[ended]
        elapsed = round(time.time() - self._t_start, 6)
        returns = self._episode_returns[ended].round(6).tolist()
        lengths = self._episode_lengths[ended].tolist()
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        for k, i in enumerate(ended.tolist()):
            infos[i] = {
                "terminal_observation": terminal[k],
                "TimeLimit.truncated": True,
                "episode": {"r": returns[k], "l": lengths[k], "t": elapsed},
            }
            self.reset_infos[i] = {}
        if every:
            self.world.reset()
            obs = self._joint_obs()
        else:
            self.world.reset(ended)
            obs = obs.copy()
            obs[ended] = self._joint_obs(ended)
        self._episode_returns[ended] = 0.0
        self._episode_lengths[ended] = 0
        return obs, reward.astype(np.float32), done, infos

    def close(self) -> None:
        pass

    def get_images(self) -> Sequence[np.ndarray | None]:
        if self.render_mode != "rgb_array":
            warnings.warn(
                f"The render mode is {self.render_mode}, but get_images() needs render_mode='rgb_array'.", stacklevel=2
            )
            return [None for _ in range(self.num_envs)]
        return [self.world.render(i) for i in range(self.num_envs)]

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        if attr_name in self.__dict__ or hasattr(type(self), attr_name):
            value = getattr(self, attr_name)
        elif hasattr(self.world, attr_name):
            value = getattr(self.world, attr_name)
        else:
            raise AttributeError(
                f"Neither MPEVecEnv nor its {type(self.world).__name__} has an attribute {attr_name!r}."
            )
        return [value for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        if len(list(self._get_indices(indices))) != self.num_envs:
            raise ValueError(
                "The copies of an MPEVecEnv share their attributes; set them for all copies (indices=None)."
            )
        setattr(self.world if hasattr(self.world, attr_name) else self, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs) -> list[Any]:
        if method_name == "render":
            return [self.world.render(i) for i in self._get_indices(indices)]
        if method_name == "state":
            return [self.world.state(np.array([i]))[0] for i in self._get_indices(indices)]
        raise AttributeError(
            f"MPEVecEnv has no per-copy method {method_name!r}; the supported ones are 'render' and 'state'."
        )

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        # The copies are rows of one array, not Gymnasium envs; but their infos carry Monitor's "episode" entry,
        # and answering so for Monitor lets SB3's evaluate_policy use those returns instead of warning.
        from stable_baselines3.common.monitor import Monitor

        return [wrapper_class is Monitor for _ in self._get_indices(indices)]


def make_vec_env(
    name: str,
    n_envs: int = 1,
    seed: int | None = None,
    render_mode: str | None = None,
    append_state: bool = False,
    **kwargs: Any,
) -> MPEVecEnv:
    """
    ``n_envs`` copies of an MPE scenario as one SB3 ``VecEnv``, for example
    ``MADDPG("MlpPolicy", make_vec_env("going_together", 16))``.

    :param name: the scenario: ``"going_together"``, ``"cooperative_navigation"``, ``"predator_prey"`` or
        ``"clustering"`` (also accepted: the module names with ``_v0``, the Gymnasium ids, ``"gt"``, ``"cn"``, ...)
    :param n_envs: number of copies stepped together
    :param seed: if given, copy ``i`` is seeded with ``seed + i`` at the first reset (``VecEnv.seed``), so it replays
        ``<scenario>.parallel_env().reset(seed=seed + i)`` given the same actions
    :param render_mode: ``"rgb_array"`` or ``None``
    :param append_state: append the global state to the joint observation, as ``JointActionWrapper(append_state=True)``
    :param kwargs: the scenario's arguments (see its ``...World`` class), e.g. ``horizon=20``
    :return: the vector env
    """
    world_class = SCENARIOS[scenario_name(name)].world
    vec_env = MPEVecEnv(world_class(n_envs=n_envs, **kwargs), render_mode=render_mode, append_state=append_state)
    if seed is not None:
        vec_env.seed(seed)
    return vec_env
