"""The PettingZoo face of the MPE scenarios: a :class:`~sb3_adama.envs.mpe.core.BatchedWorld` at batch 1."""

from __future__ import annotations

import copy
from collections.abc import Callable
from typing import Any

import numpy as np
from gymnasium import logger, spaces
from pettingzoo import AECEnv, ParallelEnv
from pettingzoo.utils.conversions import parallel_to_aec

from sb3_adama.envs.mpe.core import BatchedWorld


class MPEParallelEnv(ParallelEnv):
    """
    A PettingZoo ``ParallelEnv`` over one copy of a batched MPE world of AdaMa (Jiang & Lu, AAMAS 2023).

    Every agent acts at every step and receives the same team reward; all agents are truncated together at the
    world's horizon (never terminated), after which ``agents`` is empty until :meth:`reset`.

    :param world: the scenario's simulator, built with ``n_envs=1``
    :param render_mode: ``"rgb_array"`` to draw frames with :meth:`render`, or ``None``
    """

    metadata: dict[str, Any] = {
        "name": "mpe_v0",
        "render_modes": ["rgb_array"],
        "is_parallelizable": True,
        "render_fps": 10,
    }

    def __init__(self, world: BatchedWorld, render_mode: str | None = None) -> None:
        if world.n_envs != 1:
            raise ValueError(
                f"The PettingZoo face simulates one copy; build the world with n_envs=1, not {world.n_envs}."
            )
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}."
            )
        self.world = world
        self.render_mode = render_mode
        self.possible_agents = list(world.agents)
        self.agents: list[str] = []
        # One space object per agent, so that seeding one agent's space does not re-seed the others'.
        self.observation_spaces = {agent: copy.deepcopy(world.observation_space) for agent in self.possible_agents}
        self.action_spaces = {agent: copy.deepcopy(world.action_space) for agent in self.possible_agents}
        self.state_space: spaces.Box = world.state_space
        self._n_agents = world.n_agents

    def observation_space(self, agent: str) -> spaces.Box:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Box:
        return self.action_spaces[agent]

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]]]:
        """
        :param seed: re-seeds the episode generator; ``None`` continues its stream
        :param options: unused, accepted for API compatibility
        :return: observations and (empty) infos, keyed by agent
        """
        self.world.reset(None, [seed])
        self.agents = self.possible_agents[:]
        return self._observation_dict(), {agent: {} for agent in self.agents}

    def step(
        self, actions: dict[str, np.ndarray]
    ) -> tuple[
        dict[str, np.ndarray], dict[str, float], dict[str, bool], dict[str, bool], dict[str, dict[str, Any]]
    ]:
        """
        :param actions: one ``Box(-1, 1, (2,))`` action per agent (clipped if outside)
        :return: observations, rewards, terminations, truncations and infos, keyed by agent
        """
        if not self.agents:
            raise RuntimeError("The episode is over (every agent was truncated): call reset() before step().")
        try:
            joint = np.array([actions[agent] for agent in self.possible_agents], dtype=np.float64)
        except KeyError as missing:
            raise ValueError(f"Every agent acts at every step; no action was given for {missing}.") from None
        if joint.shape != (self._n_agents, 2):
            raise ValueError(f"Each agent's action must have shape (2,), got joint shape {joint.shape}.")
        reward, truncated = self.world.step(joint[None])
        observations = self._observation_dict()
        agents = self.agents
        rewards = dict.fromkeys(agents, float(reward[0]))
        terminations = dict.fromkeys(agents, False)
        truncations = dict.fromkeys(agents, bool(truncated[0]))
        infos = {agent: {} for agent in agents}
        if truncated[0]:
            self.agents = []
        return observations, rewards, terminations, truncations, infos

    def _observation_dict(self) -> dict[str, np.ndarray]:
        obs = self.world.observations()[0]
        return dict(zip(self.possible_agents, obs))

    def state(self) -> np.ndarray:
        """:return: the global state, ``state_space``-shaped float32 (see ``BatchedWorld.state``)"""
        return self.world.state()[0]

    def render(self) -> np.ndarray | None:
        """:return: a ``(render_size, render_size, 3)`` uint8 RGB frame (256 x 256 by default), or ``None``"""
        if self.render_mode is None:
            logger.warn("render() was called without a render_mode; pass render_mode='rgb_array' to the constructor.")
            return None
        return self.world.render(0)

    def close(self) -> None:
        pass


def scenario_faces(world_class: type[BatchedWorld], name: str, label: str) -> tuple[type, Callable, Callable]:
    """
    One scenario's PettingZoo faces, the same for all four: its ``ParallelEnv`` class (``world_class`` at batch 1),
    ``parallel_env(**kwargs)`` and ``env(**kwargs)`` (the AEC version: agents act in turn, and the world steps once
    all have acted). They belong to ``world_class``'s module, under the names that module gives them, so that they
    pickle by reference.

    :param world_class: the scenario's batched simulator
    :param name: the PettingZoo name (``"going_together_v0"``), also the module's
    :param label: the scenario's name in prose (``"going together"``)
    """
    module = world_class.__module__
    class_name = world_class.__name__.replace("World", "Env")

    def __init__(self: MPEParallelEnv, render_mode: str | None = None, **kwargs: Any) -> None:
        MPEParallelEnv.__init__(self, world_class(n_envs=1, **kwargs), render_mode=render_mode)

    doc = (
        f"PettingZoo ``ParallelEnv`` of AdaMa's {label} (Jiang & Lu, AAMAS 2023): :class:`{world_class.__name__}` at "
        f"batch 1.\n\n:param render_mode: ``\"rgb_array\"`` or ``None``\n:param kwargs: the scenario's arguments, see "
        f":class:`{world_class.__name__}` (all but ``n_envs``)"
    )
    metadata = {**MPEParallelEnv.metadata, "name": name}
    namespace = {"__init__": __init__, "__doc__": doc, "__module__": module, "metadata": metadata}
    env_class = type(class_name, (MPEParallelEnv,), namespace)

    def parallel_env(**kwargs: Any) -> MPEParallelEnv:
        return env_class(**kwargs)

    def env(**kwargs: Any) -> AECEnv:
        return parallel_to_aec(parallel_env(**kwargs))

    for function, text in ((parallel_env, f"The {label} ``ParallelEnv``: :param kwargs: see :class:`{class_name}`"),
                           (env, f"The AEC version of {label}: agents act in turn, and the world steps once all have "
                                 f"acted. :param kwargs: see :class:`{class_name}`")):  # fmt: skip
        function.__module__, function.__qualname__, function.__doc__ = module, function.__name__, text
    return env_class, parallel_env, env
