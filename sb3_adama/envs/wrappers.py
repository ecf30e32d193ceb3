"""Adapters from PettingZoo multi-agent envs to the single-agent Gymnasium API that SB3 trains on."""

import math
import warnings
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from pettingzoo import AECEnv, ParallelEnv

from sb3_adama.envs.layout import AgentLayout, make_agent_layout

_REWARD_MODES = ("mean", "sum")
_FINISHED_AGENTS = ("zeros", "end")
_FLOAT32_MAX = float(np.finfo(np.float32).max)
# MPE's games of adversaries against good agents (mpe2's, and PettingZoo's older mpe), by their envs' metadata names.
_COMPETITIVE_MPE = ("simple_adversary", "simple_crypto", "simple_push", "simple_tag", "simple_world_comm")
# What PettingZoo's parallel API is, for envs written for an older one.
_PARALLEL_API = (
    "PettingZoo's parallel API is reset(seed=None, options=None) -> (observations, infos) and step(actions) -> "
    "(observations, rewards, terminations, truncations, infos), each a dict keyed by agent, a reward a number"
)


def _fits_float32(value: float) -> bool:
    """Whether a reward is finite once stored in float32 (the replay buffer's precision)."""
    return math.isfinite(value) and abs(value) <= _FLOAT32_MAX


def _reward_number(agent: Any, value: Any) -> float:
    """An agent's reward as a float: a number, or an array of one (some envs give shape (1,)); else a clear error."""
    try:
        return float(value)
    except (TypeError, ValueError):
        array = np.asarray(value)
        if array.size == 1 and np.issubdtype(array.dtype, np.number):
            return float(array.reshape(-1)[0])
        raise ValueError(f"The reward of agent {agent!r} is {value!r}, not a number: {_PARALLEL_API}.") from None


def _flat_box(space: spaces.Space, what: str, agent: str) -> spaces.Box:
    """Check that ``space`` is a ``Box`` and return it flattened to one dimension."""
    # What to do about it: an env's own continuous variant for actions; a wrapper that flattens for observations.
    passes = (
        "observations go through gymnasium.spaces.flatten"
        if what == "observation"
        else "actions go through gymnasium.spaces.unflatten on their way to the env"
    )
    own_wrapper = (
        f"wrap the parallel env in a wrapper of your own (pettingzoo.utils.BaseParallelWrapper) whose {what} space "
        f"is gymnasium.spaces.flatten_space(space) and whose {passes}"
    )
    if isinstance(space, (spaces.Discrete, spaces.MultiDiscrete, spaces.MultiBinary)):
        fix = (
            "MADDPG and DOP act in continuous actions only. Use the env's continuous variant where it has one "
            "(mpe2: `continuous_actions=True`); otherwise wrap the parallel env (pettingzoo.utils.BaseParallelWrapper) "
            "so that each agent's action space is a Box(-1, 1, (n,)) over its n choices, its step passing the argmax "
            "on, or train the discrete actions with an algorithm made for them."
        ) if what == "action" else (
            f"To feed it one-hot encoded, {own_wrapper}."
        )
        raise ValueError(
            f"Agent {agent!r} has a {type(space).__name__} {what} space; JointActionWrapper (MADDPG, DOP) needs "
            f"continuous Box {what}s. {fix}"
        )
    if not isinstance(space, spaces.Box):
        raise ValueError(
            f"Agent {agent!r} has a {type(space).__name__} {what} space; JointActionWrapper needs Box {what}s. "
            f"To flatten it to one, {own_wrapper}."
        )
    if what == "action":
        # The actors' tanh outputs are scaled into the bounds: a continuous, non-empty, bounded box only.
        if not np.issubdtype(space.dtype, np.floating):
            raise ValueError(
                f"Agent {agent!r} has a Box action space of dtype {space.dtype}; MADDPG and DOP act with continuous "
                "values, which JointActionWrapper would have to cut to that dtype. Declare a float Box, and round "
                f"in the env, or {own_wrapper} rounds them."
            )
        if space.shape is None or int(np.prod(space.shape)) == 0:
            raise ValueError(
                f"Agent {agent!r} has an empty action space {space}: every agent needs an actor with at least one "
                "action. Leave an agent that only observes out of possible_agents, and give its observation to "
                "the others (or as the state, with append_state=True)."
            )
        if not bounds_are_finite(space):
            raise ValueError(
                f"Agent {agent!r} has an action space with {UNBOUNDED_ACTIONS}, {space}; {BOUNDED_ACTIONS_ADVICE}"
            )
    return spaces.Box(
        low=space.low.reshape(-1).astype(np.float32),
        high=space.high.reshape(-1).astype(np.float32),
        dtype=np.float32,
    )


# What an action box whose bounds fail bounds_are_finite is, and what to do (JointActionWrapper's per-agent check and
# MADDPG's for a plain env).
UNBOUNDED_ACTIONS = "infinite bounds (or bounds whose width high - low is not finite in float32)"
BOUNDED_ACTIONS_ADVICE = (
    "the actors' tanh outputs are scaled into the bounds, so they must be finite. Declare the range the env accepts, "
    "e.g. Box(-1, 1), and scale the actions in the env."
)


def bounds_are_finite(space: spaces.Box) -> bool:
    """
    Whether an action box's bounds and their width are finite in float32, the precision the actions are scaled in
    (SB3's ``unscale_action``): bounds of +-3.4e38 are finite, but their width overflows and every action is inf.
    """
    low, high = space.low.astype(np.float32), space.high.astype(np.float32)
    with np.errstate(over="ignore", invalid="ignore"):
        width = high - low
    return bool(np.all(np.isfinite(low)) and np.all(np.isfinite(high)) and np.all(np.isfinite(width)))


def _is_image(space: spaces.Box) -> bool:
    """A ``uint8`` box of 0 to 255, as SB3 reads images (SB3 scales those by 1/255; a flat joint box is not)."""
    return space.dtype == np.uint8 and bool(np.all(space.low == 0)) and bool(np.all(space.high == 255))


def _own_copy(value: Any) -> Any:
    """A copy of an info's containers and arrays: the wrapper's infos share no object with the inner env's, whatever
    that env reuses between calls (Gymnasium's ``check_env`` requires fresh infos)."""
    if isinstance(value, dict):
        return {key: _own_copy(item) for key, item in value.items()}
    if isinstance(value, list):
        return [_own_copy(item) for item in value]
    if type(value) is tuple:
        return tuple(_own_copy(item) for item in value)
    if isinstance(value, np.ndarray):
        return value.copy()
    return value


def _state_space(env: ParallelEnv, state_space: spaces.Space | None) -> spaces.Space:
    """The box of ``env.state()``: given, declared by the env, or its single-agent env's observation space."""
    if state_space is not None:
        return state_space
    declared = getattr(env, "state_space", None)
    if declared is not None:
        return declared
    # MaMuJoCo factorises one Gymnasium MuJoCo env and its state() is that env's (unwrapped) observation; the
    # unwrapped space is the one that matches state() even when observation wrappers sit on the single env.
    single_agent_env = getattr(env, "single_agent_env", None)
    if isinstance(single_agent_env, gym.Env):
        return single_agent_env.unwrapped.observation_space
    raise ValueError(
        f"append_state=True needs the box of the env's global state, but {type(env).__name__} has no "
        "`state_space` (nor a `single_agent_env` whose observation space it is). Pass it as "
        "JointActionWrapper(env, append_state=True, state_space=spaces.Box(low, high, shape)), or use "
        "append_state=False (the critic then sees the joint observation)."
    )


class JointActionWrapper(gym.Env):
    """
    A PettingZoo ``ParallelEnv`` of cooperating agents seen as one Gymnasium env with a joint action.

    The observation is the agents' observations concatenated in ``possible_agents`` order (and, with
    ``append_state=True``, the env's global ``state()`` after them), the action is the agents' actions
    concatenated in the same order, and the reward is one team reward. This is the centralised view that
    MADDPG's joint critic (Jiang & Lu, "Adaptive Learning Rates for Multi-Agent Reinforcement Learning",
    AAMAS 2023, Section 3.1) trains on, while each actor reads only its own slice, described by
    ``agent_layout``. Agents may differ in observation and action sizes; nothing is padded. Action boxes
    other than [-1, 1] are fine: SB3 rescales actions to the joint box's bounds.

    ``info`` holds the agents' own rewards under ``"agent_rewards"`` and their infos under
    ``"agent_infos"``; once every agent has reported an ``"is_success"`` in its info, ``info["is_success"]`` is
    whether all of them succeeded (their latest reports), where SB3's ``EvalCallback`` and ``Monitor`` read it.

    Agents that finish before the others (PettingZoo drops them from ``env.agents``): by default
    (``finished_agents="zeros"``) the team's episode goes on until every agent has finished; a finished agent
    observes zeros, earns 0 and its action is not passed to the env (the idea of SuperSuit's ``black_death``
    wrapper). The episode then ends as ``terminated`` if the agents that finished last terminated, else as
    ``truncated`` (the team's future value is bootstrapped). With ``finished_agents="end"`` the episode ends for
    all as soon as any agent's does, ``terminated`` / ``truncated`` as that agent's.

    Agents that join later (PettingZoo lets ``env.agents`` grow): an agent of ``possible_agents`` that is not in
    ``env.agents`` at ``reset``, or that comes back into ``env.agents`` after it finished, observes zeros and is
    given no action until the step at which the env lists it in ``env.agents`` with an observation; from then on it
    acts, observes and earns as the others.

    :param env: the PettingZoo parallel env (an AEC env must be converted first with
        ``pettingzoo.utils.conversions.aec_to_parallel``)
    :param append_state: append the env's global ``state()`` to the joint observation; the critic then
        sees the state while each actor keeps its local observation (the MaMuJoCo setting). The state's box is,
        in this order: ``state_space`` below, the env's ``state_space`` (PettingZoo's convention), or the
        observation space of the single-agent env the multi-agent env factorises, when it exposes one as
        ``single_agent_env`` (MaMuJoCo, whose ``state()`` is that env's observation). The box is not inferred
        from a ``state()`` call, which would need a reset at construction and could not know the bounds; the
        state's size is checked against the box at every observation instead.
    :param reward: how the agents' rewards become the team reward: ``"mean"`` (default) or ``"sum"``
    :param state_space: the box of ``state()``, for envs with ``append_state=True`` that declare none
    :param finished_agents: ``"zeros"`` (default) or ``"end"``: what happens when an agent finishes before the
        others, as above
    """

    def __init__(
        self,
        env: ParallelEnv,
        append_state: bool = False,
        reward: str = "mean",
        state_space: spaces.Box | None = None,
        finished_agents: str = "zeros",
    ) -> None:
        if isinstance(env, AECEnv):
            raise ValueError(
                "JointActionWrapper needs a PettingZoo ParallelEnv, got an AEC env. Convert it with "
                "`pettingzoo.utils.conversions.aec_to_parallel(env)` (or use the module's `parallel_env()`)."
            )
        if not all(hasattr(env, name) for name in ("possible_agents", "reset", "step", "action_space")):
            raise ValueError(
                f"JointActionWrapper needs a PettingZoo ParallelEnv, got {type(env).__name__}, which lacks "
                "`possible_agents`, `reset`, `step` or `action_space`."
            )
        if reward not in _REWARD_MODES:
            raise ValueError(f"reward must be one of {_REWARD_MODES}, got {reward!r}.")
        if finished_agents not in _FINISHED_AGENTS:
            raise ValueError(
                f"finished_agents must be one of {_FINISHED_AGENTS} (an agent that finishes early observes zeros "
                f"while the others go on, or ends the episode for all), got {finished_agents!r}."
            )
        super().__init__()
        self.parallel_env = env
        self.append_state = append_state
        self.reward_mode = reward
        self.finished_agents = finished_agents
        self.agents: list[str] = list(env.possible_agents)
        if len(self.agents) == 0:
            raise ValueError("The env has no agents (`possible_agents` is empty).")

        obs_boxes = [_flat_box(env.observation_space(agent), "observation", agent) for agent in self.agents]
        images = [agent for agent in self.agents if _is_image(env.observation_space(agent))]
        if images:
            warnings.warn(
                f"Agents {images} observe uint8 images (0 to 255): the joint observation is one flat float box, "
                "so SB3's image scaling (by 1/255) does not apply, and the networks read the raw values. Scale "
                "them in a wrapper of the parallel env (pettingzoo.utils.BaseParallelWrapper) whose observation "
                "space is a float Box(0, 1).",
                UserWarning,
                stacklevel=2,
            )
        action_boxes = [_flat_box(env.action_space(agent), "action", agent) for agent in self.agents]
        self._agent_action_spaces = [env.action_space(agent) for agent in self.agents]
        state_dim = None
        if state_space is not None and not append_state:
            raise ValueError("state_space is the box of the appended state: pass it with append_state=True.")
        if append_state:
            if not callable(getattr(env, "state", None)):
                raise ValueError(
                    f"append_state=True needs the env's global state, but {type(env).__name__} has no `state()`. "
                    "Use append_state=False (the critic then sees the joint observation)."
                )
            state_box = _flat_box(_state_space(env, state_space), "state", "<global state>")
            obs_boxes.append(state_box)
            state_dim = state_box.shape[0]
        self._state_dim = state_dim

        self.observation_space = spaces.Box(
            low=np.concatenate([box.low for box in obs_boxes]),
            high=np.concatenate([box.high for box in obs_boxes]),
            dtype=np.float32,
        )
        self.action_space = spaces.Box(
            low=np.concatenate([box.low for box in action_boxes]),
            high=np.concatenate([box.high for box in action_boxes]),
            dtype=np.float32,
        )
        self.agent_layout: AgentLayout = make_agent_layout(
            self.agents,
            [box.shape[0] for box in obs_boxes[: len(self.agents)]],
            [box.shape[0] for box in action_boxes],
            state_dim=state_dim,
            action_shapes=[space.shape for space in self._agent_action_spaces],
            action_dtypes=[space.dtype for space in self._agent_action_spaces],
            action_bounds=[(space.low, space.high) for space in self._agent_action_spaces],
        )
        # Per step, without recomputing: each agent's action slice, shape and dtype, and each observation's slice.
        self._action_parts = [
            (agent, start, stop, space.shape, space.dtype)
            for agent, (start, stop), space in zip(
                self.agents, self.agent_layout["action_slices"], self._agent_action_spaces, strict=True
            )
        ]
        self._obs_parts = [(agent, start, stop) for agent, (start, stop) in zip(
            self.agents, self.agent_layout["obs_slices"], strict=True
        )]  # fmt: skip
        self._obs_size = self.observation_space.shape[0]
        if self._obs_size == 0:
            raise ValueError(
                "No agent observes anything (every observation space has 0 entries, and no state is appended): the "
                "actors and the critic would read nothing. Give the agents observations, or append_state=True."
            )
        # An action box wider than float32 (float64) has bounds the float32 joint box rounds (0.3 to 0.30000001):
        # a saturated actor's action, cast back, would lie just outside its box. Those agents' actions are clipped
        # to their own bounds, in their dtype.
        self._action_bounds = {
            agent: (space.low, space.high)
            for agent, space in zip(self.agents, self._agent_action_spaces, strict=True)
            if np.dtype(space.dtype) != np.float32
        }
        # The agents still in the episode (the others observe zeros), and the agents' latest "is_success".
        self._active: set[Any] = set(self.agents)
        self._success: dict[Any, bool] = {}
        self.metadata = dict(getattr(env, "metadata", {}))
        name = str(self.metadata.get("name", ""))
        if any(name == game or name.startswith(f"{game}_v") for game in _COMPETITIVE_MPE):
            warnings.warn(
                f"{name} is a competitive game (adversaries against good agents): JointActionWrapper trains all of "
                f"its agents {self.agents} as one team, on the {reward} of their rewards, which is not that game. "
                "The package trains cooperating agents only.",
                UserWarning,
                stacklevel=2,
            )
        self.render_mode = getattr(env, "render_mode", None)

    def __setstate__(self, state: dict[str, Any]) -> None:
        # A wrapper pickled by an sb3-adama before finished_agents (a run's checkpoint) goes on as it was made.
        self.__dict__.update(state)
        self.__dict__.setdefault("finished_agents", "end")
        self.__dict__.setdefault("_active", set(self.agents))
        self.__dict__.setdefault("_success", {})

    def _joint_obs(self, observations: dict[str, Any], check_finite: bool = True) -> np.ndarray:
        # A new array every call, filled in place (it shares no memory with the env's observations).
        joint = np.zeros(self._obs_size, dtype=np.float32)
        try:
            for agent, start, stop in self._obs_parts:
                if agent not in self._active:
                    continue  # finished at an earlier step: zeros
                own = np.ravel(observations[agent])
                if own.shape[0] != stop - start:
                    raise ValueError(
                        f"The observation of agent {agent!r} has {own.shape[0]} values, but its observation space "
                        f"{self.parallel_env.observation_space(agent)} has {stop - start}: the env returned an "
                        "observation that does not fit the space it declares."
                    )
                joint[start:stop] = own
        except KeyError:
            missing = [agent for agent in self.agents if agent not in observations]
            raise ValueError(
                f"Agents {missing} have no observation: the agent set changed during the episode, or the env left "
                "the final observation of an agent whose episode ended at this step out (PettingZoo's parallel API "
                "returns one for every agent that acted in the step). JointActionWrapper needs every agent present "
                "until the episode ends; wrap the env so that finished agents keep acting (or end the episode for "
                "all agents at once), and give every agent's final observation."
            ) from None
        if self.append_state:
            state = np.ravel(self.parallel_env.state())
            if state.shape[0] != self._state_dim:
                raise ValueError(
                    f"The env's state() has {state.shape[0]} entries, but its state box has {self._state_dim}. "
                    "Pass the right box as JointActionWrapper(..., state_space=spaces.Box(...))."
                )
            joint[self._obs_size - self._state_dim :] = state
        if check_finite and not np.isfinite(joint).all():
            self._refuse_non_finite(joint)
        return joint

    def _refuse_non_finite(self, joint: np.ndarray) -> None:
        """Say which part of a joint observation that is not finite came so (one check per step finds that it is)."""
        for agent, start, stop in self._obs_parts:
            if not np.isfinite(joint[start:stop]).all():
                raise ValueError(
                    f"The observation of agent {agent!r} is not finite (NaN or inf, or beyond float32): the "
                    "networks would turn NaN at their first update. Fix the env, or clip and scale the "
                    "observation in a wrapper of the parallel env."
                )
        raise ValueError(
            "The env's state() is not finite (NaN or inf, or beyond float32): the critic would turn NaN at "
            "its first update. Fix the env, or use append_state=False."
        )

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        try:
            result = self.parallel_env.reset(seed=seed, options=options)
        except TypeError as error:
            if "options" not in str(error):
                raise
            raise TypeError(
                f"{type(self.parallel_env).__name__}.reset does not take `options` ({error}): {_PARALLEL_API}."
            ) from error
        if not (isinstance(result, tuple) and len(result) == 2 and isinstance(result[0], dict)):
            raise ValueError(
                f"{type(self.parallel_env).__name__}.reset returned a {type(result).__name__}"
                f"{f' of {len(result)}' if isinstance(result, tuple) else ''}, not (observations, infos): "
                f"{_PARALLEL_API}."
            )
        observations, infos = result
        live = list(getattr(self.parallel_env, "agents", self.agents))
        unknown = [agent for agent in live if agent not in self.agents]
        if unknown or not live:
            raise ValueError(
                f"The env started an episode with agents {live}"
                + (f", of which {unknown} are not in its possible_agents {self.agents}" if unknown else ", none")
                + ": the joint action and observation have a place for each agent of possible_agents, fixed when "
                "the wrapper is made. List every agent that can ever take part in possible_agents, and start each "
                "episode with at least one of them."
            )
        # Agents absent at the start observe zeros until they join (see the class's text).
        self._active = set(live)
        self._success = {}
        return self._joint_obs(observations), self._info({"agent_infos": _own_copy(infos)}, infos)

    def _info(self, info: dict[str, Any], infos: dict[Any, Any]) -> dict[str, Any]:
        """``info`` with the team's ``is_success`` once every agent has reported one (their latest reports)."""
        for agent, agent_info in infos.items():
            if isinstance(agent_info, dict) and "is_success" in agent_info:
                self._success[agent] = bool(agent_info["is_success"])
        if self._success and len(self._success) == len(self.agents):
            info["is_success"] = all(self._success.values())
        return info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        action = np.asarray(action).reshape(-1)
        if action.shape != self.action_space.shape:
            raise ValueError(f"Expected a joint action of shape {self.action_space.shape}, got {action.shape}.")
        # Copies (astype), so that an env that keeps its actions cannot see them change. Only the agents still in
        # the episode act (PettingZoo's parallel API: actions for env.agents).
        actions = {
            agent: action[start:stop].reshape(shape).astype(dtype)
            for agent, start, stop, shape, dtype in self._action_parts
            if agent in self._active
        }
        for agent, (low, high) in self._action_bounds.items():
            if agent in actions:
                np.clip(actions[agent], low, high, out=actions[agent])
        result = self.parallel_env.step(actions)
        if not (isinstance(result, tuple) and len(result) == 5):
            raise ValueError(
                f"{type(self.parallel_env).__name__}.step returned a {type(result).__name__}"
                f"{f' of {len(result)}' if isinstance(result, tuple) else ''}, not five dicts: {_PARALLEL_API}."
            )
        observations, rewards, terminations, truncations, infos = result
        agent_rewards = {
            agent: _reward_number(agent, rewards.get(agent, 0.0)) if agent in self._active else 0.0
            for agent in self.agents
        }
        # What the env gives back is checked only for finite actions: after NaN actions (a policy that diverged,
        # which MADDPG warns of) a NaN observation is not the env's fault, and training goes on as it did.
        check_finite = bool(np.isfinite(action).all())
        bad = [agent for agent, value in agent_rewards.items() if not _fits_float32(value)]
        if bad and check_finite:
            raise ValueError(
                f"The rewards of agents {bad} are not finite ({[agent_rewards[agent] for agent in bad]}; NaN, inf, "
                "or beyond float32, the replay buffer's precision): the critic would turn NaN at its first update. "
                "Fix the env, or clip or scale its rewards in a wrapper of the parallel env."
            )
        total = math.fsum(agent_rewards.values())
        team_reward = total if self.reward_mode == "sum" else total / len(self.agents)
        if check_finite and not _fits_float32(team_reward):
            raise ValueError(
                f"The team reward ({self.reward_mode} of the agents' rewards {list(agent_rewards.values())}) is "
                f"{team_reward}, beyond float32 (the replay buffer's precision): the critic would turn NaN at its "
                "first update. Scale the rewards in a wrapper of the parallel env, or use reward='mean'."
            )
        finishing = [
            agent
            for agent in self._active
            if bool(terminations.get(agent, False)) or bool(truncations.get(agent, False))
        ]
        absent = [
            agent
            for agent in self.agents
            if agent in self._active and agent not in finishing and (agent not in rewards or agent not in observations)
        ]
        no_reward = [agent for agent in absent if agent in observations]
        if no_reward and (self.finished_agents == "zeros" or not finishing):
            raise ValueError(
                f"Agents {no_reward} observe but have no reward at this step: {_PARALLEL_API}, with a reward for "
                "every agent that acted."
            )
        if absent and (self.finished_agents == "zeros" or not finishing):
            raise ValueError(
                f"Agents {absent} left the episode without terminating or truncating: an agent that leaves must "
                "say so in `terminations` or `truncations` at the step it leaves (and give its final observation)."
            )
        # Agents that join at this step (listed in env.agents again, or for the first time, with an observation).
        listed = getattr(self.parallel_env, "agents", None)
        if listed is not None:
            joining = [agent for agent in listed if agent in self.agents and agent not in self._active]
            self._active.update(agent for agent in joining if agent in observations)
        joint_obs = self._joint_obs(observations, check_finite)  # the finishing agents' final observations included
        if self.finished_agents == "end":
            terminated = any(bool(terminations.get(agent, False)) for agent in self.agents)
            truncated = any(bool(truncations.get(agent, False)) for agent in self.agents)
        else:
            self._active.difference_update(finishing)
            done = not self._active
            # The team's state is terminal only if the agents that finished last reached terminal states.
            terminated = done and all(bool(terminations.get(agent, False)) for agent in finishing)
            truncated = done and not terminated
        info = self._info({"agent_rewards": agent_rewards, "agent_infos": _own_copy(infos)}, infos)
        return joint_obs, team_reward, terminated, truncated, info

    def render(self) -> Any:
        return self.parallel_env.render()

    def close(self) -> None:
        self.parallel_env.close()
