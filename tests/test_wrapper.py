import importlib
import importlib.util
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from gymnasium.utils.env_checker import check_env as gym_check_env
from pettingzoo import ParallelEnv
from pettingzoo.utils.conversions import parallel_to_aec
from stable_baselines3.common.env_checker import check_env as sb3_check_env
from toy_envs import InfoReusingEnv, ToyTeamEnv, installed_simple_spread, make_toy_env

from sb3_adama import JointActionWrapper


@pytest.mark.parametrize(
    "obs_sizes, action_sizes",
    [([4, 4], [2, 2]), ([4, 7, 3], [2, 3, 1])],
    ids=["equal-sizes", "different-sizes"],
)
def test_shapes_dtypes_and_layout(obs_sizes, action_sizes):
    env = make_toy_env(n_agents=len(obs_sizes), obs_sizes=obs_sizes, action_sizes=action_sizes)
    assert env.observation_space.shape == (sum(obs_sizes),)
    assert env.action_space.shape == (sum(action_sizes),)
    assert env.observation_space.dtype == np.float32 and env.action_space.dtype == np.float32

    obs, info = env.reset(seed=3)
    assert obs.shape == (sum(obs_sizes),) and obs.dtype == np.float32
    assert isinstance(info, dict)
    layout = env.agent_layout
    assert layout["agents"] == env.agents
    assert [stop - start for start, stop in layout["obs_slices"]] == obs_sizes
    assert [stop - start for start, stop in layout["action_slices"]] == action_sizes
    assert layout["critic_obs_slice"] == [0, sum(obs_sizes)]

    # Each agent's slice of the joint observation is that agent's own observation.
    per_agent, _ = env.parallel_env.reset(seed=3)
    obs, _ = env.reset(seed=3)
    for agent, (start, stop) in zip(env.agents, layout["obs_slices"]):
        np.testing.assert_array_equal(obs[start:stop], per_agent[agent])

    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert obs.shape == (sum(obs_sizes),) and obs.dtype == np.float32
    assert isinstance(reward, float)
    assert isinstance(terminated, bool) and isinstance(truncated, bool)
    assert set(info["agent_rewards"]) == set(env.agents)
    assert reward == pytest.approx(np.mean(list(info["agent_rewards"].values())))


def test_actions_are_split_in_agent_order():
    seen = {}

    class Recorder(ToyTeamEnv):
        def step(self, actions):
            seen.update(actions)
            return super().step(actions)

    env = JointActionWrapper(Recorder(n_agents=2, action_sizes=[2, 3]))
    env.reset(seed=0)
    env.step(np.array([0.1, 0.2, 0.3, 0.4, 0.5], dtype=np.float32))
    np.testing.assert_allclose(seen["agent_0"], [0.1, 0.2])
    np.testing.assert_allclose(seen["agent_1"], [0.3, 0.4, 0.5])


def test_sum_reward_and_episode_end():
    env = JointActionWrapper(ToyTeamEnv(n_agents=3, horizon=4), reward="sum")
    env.reset(seed=0)
    for t in range(4):
        _, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert reward == pytest.approx(sum(info["agent_rewards"].values()))
        assert not terminated
        assert truncated == (t == 3)


def test_append_state_puts_global_state_after_observations():
    env = make_toy_env(n_agents=2, obs_sizes=[3, 5], append_state=True)
    base = env.parallel_env
    obs, _ = env.reset(seed=1)
    state_dim = base.state_space.shape[0]
    assert env.observation_space.shape == (8 + state_dim,)
    np.testing.assert_allclose(obs[8:], base.state())
    assert env.agent_layout["critic_obs_slice"] == [8, 8 + state_dim]
    assert env.agent_layout["obs_slices"] == [[0, 3], [3, 8]]


def test_non_unit_action_box_is_kept_for_sb3_to_rescale():
    # mpe2's continuous actions are Box(0, 1, (5,)), in simple_spread_v3 (mpe2 1.1) and _v4 (mpe2 1.2) alike.
    simple_spread = importlib.import_module(installed_simple_spread())

    env = JointActionWrapper(simple_spread.parallel_env(N=3, continuous_actions=True))
    assert env.action_space.shape == (15,)
    np.testing.assert_array_equal(env.action_space.low, 0.0)
    np.testing.assert_array_equal(env.action_space.high, 1.0)
    obs, _ = env.reset(seed=0)
    assert obs.shape == env.observation_space.shape


@pytest.mark.parametrize("kwargs", [dict(), dict(obs_sizes=[3, 5], action_sizes=[1, 4]), dict(append_state=True)])
def test_checkers_pass(kwargs):
    env = make_toy_env(**kwargs)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # infinite observation bounds are reported as warnings, not errors
        gym_check_env(env, skip_render_check=True)
        sb3_check_env(make_toy_env(**kwargs), warn=False)


def test_error_for_aec_env():
    with pytest.raises(ValueError, match="aec_to_parallel"):
        JointActionWrapper(parallel_to_aec(ToyTeamEnv()))


def test_error_for_something_else():
    with pytest.raises(ValueError, match="ParallelEnv"):
        JointActionWrapper(gym.make("Pendulum-v1"))


@pytest.mark.parametrize("kind", ["discrete", "multidiscrete"])
def test_error_for_discrete_actions(kind):
    with pytest.raises(ValueError, match="continuous actions only. Use the env's continuous variant.*argmax"):
        JointActionWrapper(ToyTeamEnv(action_space_kind=kind))


class _SpacesEnv(ToyTeamEnv):
    """The toy team with agent 0's action and observation spaces replaced."""

    def __init__(self, action=None, observation=None, **kwargs):
        super().__init__(**kwargs)
        self._action, self._observation = action, observation

    def action_space(self, agent):
        if agent == "agent_0" and self._action is not None:
            return self._action
        return super().action_space(agent)

    def observation_space(self, agent):
        if agent == "agent_0" and self._observation is not None:
            return self._observation
        return super().observation_space(agent)


_F32_MAX = float(np.finfo(np.float32).max)


@pytest.mark.parametrize(
    "space, message",
    [
        (spaces.Box(-3, 3, (2,), np.int64), r"'agent_0' has a Box action space of dtype int64.*float Box"),
        (spaces.Box(-1, 1, (0,), np.float32), r"'agent_0' has an empty action space.*possible_agents"),
        (spaces.Box(-np.inf, np.inf, (2,), np.float32), r"'agent_0' has an action space with infinite bounds"),
        (spaces.Box(np.array([0.0, 0.0]), np.array([1.0, np.inf]), dtype=np.float32), "infinite bounds"),
        # float32's largest bounds are finite, but their width is not: every scaled action would be inf.
        (spaces.Box(-_F32_MAX, _F32_MAX, (2,), np.float32), "high - low is not finite in float32"),
        (spaces.Box(-1e39, 1e39, (2,), np.float64), "infinite bounds"),  # finite in float64, inf in float32
    ],
    ids=["integer", "empty", "unbounded", "half-bounded", "float32-max", "beyond-float32"],
)
def test_action_spaces_the_actors_cannot_act_in_are_refused_naming_the_agent(space, message):
    # An integer box would have its continuous actions cut toward zero, an empty one fails at the first exploration
    # step, an unbounded one in SB3's bare assertion: each is said at construction, with the agent and the fix.
    with pytest.raises(ValueError, match=message):
        JointActionWrapper(_SpacesEnv(action=space))


def test_uint8_image_observations_are_warned_about_and_an_int_observation_box_is_read_as_floats():
    image = spaces.Box(0, 255, (4,), np.uint8)
    with pytest.warns(UserWarning, match=r"\['agent_0'\] observe uint8 images.*Box\(0, 1\)"):
        JointActionWrapper(_SpacesEnv(observation=image))
    counts = spaces.Box(0, 10, (4,), np.int64)  # not an image: no warning, and the joint box is float32
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env = JointActionWrapper(_SpacesEnv(observation=counts))
    assert env.observation_space.dtype == np.float32 and env.observation_space.high[0] == 10


def test_error_for_non_box_observations():
    # The fix for an observation is a flattening wrapper (the continuous variant is about actions).
    with pytest.raises(ValueError, match="Box observations. To flatten it.*BaseParallelWrapper.*flatten_space"):
        JointActionWrapper(ToyTeamEnv(obs_space_kind="dict"))


def test_error_when_an_agent_leaves_without_finishing():
    env = JointActionWrapper(ToyTeamEnv(n_agents=3, horizon=10, drop_agent_at=2))
    env.reset(seed=0)
    env.step(env.action_space.sample())
    with pytest.raises(ValueError, match=r"\['agent_2'\] left the episode without terminating or truncating"):
        env.step(env.action_space.sample())


class _NonFiniteEnv(ToyTeamEnv):
    """The toy team whose agent_1 observes, or earns, ``value`` from step ``at`` on (in its state too, if asked)."""

    def __init__(self, value, where, at=2, **kwargs):
        super().__init__(**kwargs)
        self.value, self.where, self.at = value, where, at

    def state(self):
        state = super().state()
        if self.where == "state" and self.t >= self.at:
            state[0] = self.value
        return state

    def step(self, actions):
        obs, rewards, terminations, truncations, infos = super().step(actions)
        if self.t >= self.at and self.where == "observation":
            obs["agent_1"] = np.full(obs["agent_1"].shape, self.value)  # float64: 1e39 is finite until cast
        if self.t >= self.at and self.where == "reward":
            rewards["agent_1"] = self.value
        return obs, rewards, terminations, truncations, infos


@pytest.mark.parametrize(
    "value, where, message",
    [
        (np.nan, "observation", "observation of agent 'agent_1' is not finite"),
        (np.inf, "observation", "observation of agent 'agent_1' is not finite"),
        (1e39, "observation", "observation of agent 'agent_1' is not finite"),  # beyond float32
        (np.nan, "reward", r"rewards of agents \['agent_1'\] are not finite \(\[nan\];"),
        (-np.inf, "reward", "rewards of agents"),
        # Finite in float64, inf in the replay buffer's float32.
        (1e39, "reward", r"rewards of agents \['agent_1'\] are not finite \(\[1e\+39\]; NaN, inf, or beyond float32"),
        (np.nan, "state", "state\\(\\) is not finite"),
    ],
)
def test_non_finite_observations_rewards_and_states_are_refused_at_the_step(value, where, message):
    # Unrefused, one NaN turns every network NaN at the next update, and NaN actions go to the env from then on.
    env = JointActionWrapper(_NonFiniteEnv(value, where), append_state=where == "state")
    env.reset(seed=0)
    env.step(env.action_space.sample())  # step 1: finite
    with pytest.raises(ValueError, match=message):
        env.step(env.action_space.sample())
    # After a NaN action (a policy that diverged, which MADDPG warns of) the env's answer is not its fault: passed on.
    env.reset(seed=0)
    env.step(env.action_space.sample())
    obs, reward, *_ = env.step(np.full(env.action_space.shape, np.nan, np.float32))
    assert not (np.isfinite(obs).all() and np.isfinite(reward))


class _RewardEnv(ToyTeamEnv):
    """The toy team whose agents all earn ``value`` at every step."""

    def __init__(self, value, **kwargs):
        super().__init__(**kwargs)
        self.value = value

    def step(self, actions):
        obs, rewards, terminations, truncations, infos = super().step(actions)
        return obs, {agent: self.value for agent in rewards}, terminations, truncations, infos


def test_a_team_reward_summed_beyond_float32_is_refused_and_one_element_rewards_are_numbers():
    # Each agent's 3e38 fits float32; their sum does not, and would be inf in the replay buffer.
    env = JointActionWrapper(_RewardEnv(3e38), reward="sum")
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"team reward \(sum of .*beyond float32.*reward='mean'"):
        env.step(env.action_space.sample())
    env = JointActionWrapper(_RewardEnv(3e38))  # their mean fits
    env.reset(seed=0)
    assert env.step(env.action_space.sample())[1] == pytest.approx(3e38)
    # Some envs give each reward as an array of one value: read as that number. Anything else is refused.
    env = JointActionWrapper(_RewardEnv(np.array([0.5])))
    env.reset(seed=0)
    assert env.step(env.action_space.sample())[1] == 0.5
    env = JointActionWrapper(_RewardEnv(np.array([0.5, 1.0])))
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"reward of agent 'agent_0' is array\(\[0.5, 1. \]\), not a number"):
        env.step(env.action_space.sample())


class _OlderApiEnv(ToyTeamEnv):
    """The toy team written for an older PettingZoo API: one way of ``case``."""

    def __init__(self, case, **kwargs):
        super().__init__(**kwargs)
        self.case = case

    def reset(self, seed=None, options=None):
        obs, infos = super().reset(seed=seed)
        return obs if self.case == "reset_without_infos" else (obs, infos)

    def step(self, actions):
        obs, rewards, terminations, truncations, infos = super().step(actions)
        if self.case == "missing_reward":
            del rewards["agent_1"]
        if self.case == "four_dicts":
            return obs, rewards, truncations, infos
        return obs, rewards, terminations, truncations, infos


class _NoOptionsEnv(ToyTeamEnv):
    def reset(self, seed=None):
        return super().reset(seed=seed)


@pytest.mark.parametrize("n_agents", [2, 3])  # two agents' observation dict would unpack as (observations, infos)
@pytest.mark.parametrize(
    "case, message",
    [
        ("reset_without_infos", r"reset returned a dict, not \(observations, infos\): PettingZoo's parallel API"),
        ("four_dicts", r"step returned a tuple of 4, not five dicts: PettingZoo's parallel API"),
        ("missing_reward", r"Agents \['agent_1'\] observe but have no reward at this step"),
        ("no_options", r"reset does not take `options`.*reset\(seed=None, options=None\)"),
    ],
)
def test_an_env_written_for_another_api_is_told_what_pettingzoos_parallel_api_is(case, message, n_agents):
    inner = _NoOptionsEnv(n_agents=n_agents) if case == "no_options" else _OlderApiEnv(case, n_agents=n_agents)
    env = JointActionWrapper(inner)
    with pytest.raises((ValueError, TypeError), match=message):
        env.reset(seed=0)
        env.step(env.action_space.sample())


def test_agents_that_all_observe_nothing_are_refused():
    empty = spaces.Box(-1, 1, (0,), np.float32)
    env = ToyTeamEnv(obs_sizes=[0, 0])
    env.observation_space = lambda agent: empty
    with pytest.raises(ValueError, match="No agent observes anything.*append_state=True"):
        JointActionWrapper(env)
    JointActionWrapper(_SpacesEnv(observation=empty))  # one blind agent beside one that sees: its actor reads nothing


class _CheckedActionsEnv(_SpacesEnv):
    """``_SpacesEnv`` that asserts every action lies in its agent's action space, as some envs do."""

    def step(self, actions):
        for agent, action in actions.items():
            assert self.action_space(agent).contains(action), (agent, action)
        return super().step(actions)


def test_actions_of_a_float64_box_stay_in_it_though_float32_rounds_its_bounds(tmp_path):
    import torch as th

    from sb3_adama import MADDPG

    box = spaces.Box(0.1, 0.3, (2,), np.float64)  # 0.3 is 0.30000001 in float32, the joint action box's dtype
    assert np.float64(np.float32(0.3)) > 0.3
    env = JointActionWrapper(_CheckedActionsEnv(action=box))
    env.reset(seed=0)
    env.step(env.action_space.high)  # a saturated actor's action, scaled to the joint box
    env.step(env.action_space.low)
    # predict of an observation dict, with every actor saturated: the env is stepped with its actions directly.
    model = MADDPG("MlpPolicy", _CheckedActionsEnv(action=box), learning_starts=8, batch_size=8)
    model.save(tmp_path / "model")
    inner = _CheckedActionsEnv(action=box)
    observations, _ = inner.reset(seed=0)
    for acting in (model, MADDPG.load(tmp_path / "model")):  # the bounds come with the saved layout
        saturated = th.ones((1, *acting.action_space.shape))
        acting.policy._predict = lambda obs, deterministic=False, saturated=saturated: saturated
        actions, _ = acting.predict(observations, deterministic=True)
        assert actions["agent_0"].dtype == np.float64 and np.array_equal(actions["agent_0"], box.high)
        inner.step(actions)


def test_mpes_competitive_games_are_warned_about_and_its_cooperative_ones_are_not():
    versions = ("mpe2.simple_tag_v4", "mpe2.simple_tag_v3")
    tag = importlib.import_module(next(name for name in versions if importlib.util.find_spec(name)))
    with pytest.warns(UserWarning, match=r"simple_tag_v\d is a competitive game.*'adversary_0'.*one team, on the mean"):
        JointActionWrapper(tag.parallel_env(continuous_actions=True))
    spread = importlib.import_module(installed_simple_spread())
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        JointActionWrapper(spread.parallel_env(continuous_actions=True))


class _EarlyFinishEnv(ParallelEnv):
    """
    Agent i finishes at step ``finish_at[i]`` (terminating, or truncating if ``truncate[i]``) and leaves
    ``env.agents``, as PettingZoo's parallel API has it. Each agent observes [its index + 1, t], earns 1 a step,
    reports is_success = ``success[i]`` when it finishes, and the env refuses actions of agents no longer in it.
    """

    metadata = {"name": "early_finish_v0"}

    def __init__(self, finish_at=(2, 5), truncate=(False, True), success=(True, True)):
        self.possible_agents = [f"agent_{i}" for i in range(len(finish_at))]
        self.finish_at, self.truncate, self.success = finish_at, truncate, success
        self.received = []  # the agents given actions, step by step

    def observation_space(self, agent):
        return spaces.Box(-10, 10, (2,), np.float32)

    def action_space(self, agent):
        return spaces.Box(-1, 1, (1,), np.float32)

    def _obs(self):
        return {a: np.array([self.possible_agents.index(a) + 1, self.t], np.float32) for a in self.agents}

    def reset(self, seed=None, options=None):
        self.agents, self.t = list(self.possible_agents), 0
        return self._obs(), {a: {} for a in self.agents}

    def step(self, actions):
        assert set(actions) == set(self.agents), f"actions for {sorted(actions)}, agents {self.agents}"
        self.received.append(sorted(actions))
        self.t += 1
        finishing = {a: self.t >= self.finish_at[self.possible_agents.index(a)] for a in self.agents}
        index = self.possible_agents.index
        obs, rewards = self._obs(), {a: 1.0 for a in self.agents}
        terminations = {a: finishing[a] and not self.truncate[index(a)] for a in self.agents}
        truncations = {a: finishing[a] and self.truncate[index(a)] for a in self.agents}
        infos = {a: {"is_success": self.success[index(a)]} if finishing[a] else {} for a in self.agents}
        self.agents = [a for a in self.agents if not finishing[a]]
        return obs, rewards, terminations, truncations, infos


def test_an_agent_that_finishes_early_observes_zeros_while_the_others_go_on():
    inner = _EarlyFinishEnv(finish_at=(5, 2), truncate=(True, False), success=(True, False))
    env = JointActionWrapper(inner)
    obs, _ = env.reset()
    steps = []
    for _ in range(5):
        obs, reward, terminated, truncated, info = env.step(np.zeros(2, np.float32))
        steps.append((obs.tolist(), reward, terminated, truncated, info.get("is_success")))
    # agent_1 terminates at step 2 (its final observation in that step's), then observes zeros, earns 0 and is
    # given no action; agent_0 runs on to step 5, whose truncation makes the team's end a truncation.
    assert [obs for obs, *_ in steps] == [[1, 1, 2, 1], [1, 2, 2, 2], [1, 3, 0, 0], [1, 4, 0, 0], [1, 5, 0, 0]]
    assert [reward for _, reward, *_ in steps] == [1.0, 1.0, 0.5, 0.5, 0.5]
    assert [(terminated, truncated) for _, _, terminated, truncated, _ in steps] == [(False, False)] * 4 + [
        (False, True)
    ]
    assert inner.received == [["agent_0", "agent_1"]] * 2 + [["agent_0"]] * 3
    # The team's is_success once both have reported: agent_1 failed.
    assert [success for *_, success in steps] == [None, None, None, None, False]
    env.reset()  # a new episode: every agent acts again
    env.step(np.zeros(2, np.float32))
    assert inner.received[-1] == ["agent_0", "agent_1"]


class _ComingAndGoingEnv(ParallelEnv):
    """
    agent_0 alone at the start; agent_1 joins after step 1; agent_0 terminates at step 2 and comes back after step
    3; both truncate at step 5. Each agent observes [its index + 1, t] and earns 1 a step it acted.
    """

    metadata = {"name": "coming_and_going_v0"}
    listed = {0: ["agent_0"], 1: ["agent_0", "agent_1"], 2: ["agent_1"], 3: ["agent_0", "agent_1"]}

    def __init__(self):
        self.possible_agents = ["agent_0", "agent_1"]
        self.received = []

    def observation_space(self, agent):
        return spaces.Box(-10, 10, (2,), np.float32)

    def action_space(self, agent):
        return spaces.Box(-1, 1, (1,), np.float32)

    def reset(self, seed=None, options=None):
        self.t, self.agents = 0, list(self.listed[0])
        return {a: np.array([int(a[-1]) + 1, 0], np.float32) for a in self.agents}, {}

    def step(self, actions):
        assert set(actions) == set(self.agents), f"actions for {sorted(actions)}, agents {self.agents}"
        self.received.append(sorted(actions))
        self.t += 1
        acted = list(self.agents)
        self.agents = list(self.listed.get(self.t, self.listed[3])) if self.t < 5 else []
        seen = set(acted) | set(self.agents)
        obs = {a: np.array([self.possible_agents.index(a) + 1, self.t], np.float32) for a in seen}
        terminations = {a: a not in self.agents and self.t < 5 for a in acted}
        truncations = {a: self.t >= 5 for a in acted}
        return obs, {a: 1.0 for a in acted}, terminations, truncations, {a: {} for a in seen}


def test_agents_that_join_late_or_come_back_act_from_the_step_they_are_listed():
    # agent_1 absent at reset used to be refused; agent_0 listed again after it finished was silently ignored
    # (zeros, no action), and an env checking that every listed agent acted failed on its own KeyError.
    inner = _ComingAndGoingEnv()
    env = JointActionWrapper(inner)
    obs, _ = env.reset()
    steps = [(obs.tolist(), None, False, False)]
    for _ in range(5):
        obs, reward, terminated, truncated, _ = env.step(np.zeros(2, np.float32))
        steps.append((obs.tolist(), reward, terminated, truncated))
    assert inner.received == [["agent_0"], ["agent_0", "agent_1"], ["agent_1"], ["agent_0", "agent_1"],
                              ["agent_0", "agent_1"]]  # fmt: skip
    assert [obs for obs, *_ in steps] == [[1, 0, 0, 0], [1, 1, 2, 1], [1, 2, 2, 2], [1, 3, 2, 3], [1, 4, 2, 4],
                                          [1, 5, 2, 5]]  # fmt: skip
    assert [reward for _, reward, *_ in steps[1:]] == [0.5, 1.0, 0.5, 1.0, 1.0]
    assert [(terminated, truncated) for *_, terminated, truncated in steps] == [(False, False)] * 5 + [(False, True)]
    from sb3_adama import MADDPG

    MADDPG("MlpPolicy", _ComingAndGoingEnv(), learning_starts=5, batch_size=4, seed=0).learn(30)
    inner.listed = {0: ["agent_2"]}
    with pytest.raises(ValueError, match=r"\['agent_2'\] are not in its possible_agents.*List every agent"):
        env.reset()
    inner.listed = {0: []}
    with pytest.raises(ValueError, match="with agents \\[\\], none: .*at least one of them"):
        env.reset()


def test_a_team_whose_last_agents_terminate_ends_terminated_and_end_mode_ends_at_the_first():
    env = JointActionWrapper(_EarlyFinishEnv(finish_at=(2, 3), truncate=(True, False)))
    env.reset()
    ends = [env.step(np.zeros(2, np.float32))[2:4] for _ in range(3)]
    assert ends == [(False, False), (False, False), (True, False)]  # agent_0's truncation came before
    env = JointActionWrapper(_EarlyFinishEnv(finish_at=(2, 5), truncate=(False, True)), finished_agents="end")
    env.reset()
    ends = [env.step(np.zeros(2, np.float32))[2:4] for _ in range(2)]
    assert ends == [(False, False), (True, False)]
    with pytest.raises(ValueError, match="finished_agents must be one of"):
        JointActionWrapper(_EarlyFinishEnv(), finished_agents="wait")


def test_maddpg_trains_through_episodes_of_agents_that_finish_early():
    from sb3_adama import MADDPG

    model = MADDPG("MlpPolicy", _EarlyFinishEnv(finish_at=(3, 6)), learning_starts=6, batch_size=8, seed=0)
    model.learn(60)
    lengths = [info["l"] for info in model.ep_info_buffer]
    assert lengths and set(lengths) == {6}  # Monitor's episodes last until the last agent finishes
    # Its end is a truncation: stored as a timeout, so the critic bootstraps through it.
    buffer = model.replay_buffer
    assert buffer.dones[: buffer.pos].sum() == len(lengths) and buffer.timeouts[: buffer.pos].sum() == len(lengths)


def test_a_wrapper_pickled_before_finished_agents_goes_on_ending_at_the_first():
    import pickle

    env = JointActionWrapper(_EarlyFinishEnv(finish_at=(2, 5), truncate=(False, True)))
    state = pickle.loads(pickle.dumps(env)).__dict__
    for name in ("finished_agents", "_active", "_success"):
        del state[name]
    old = JointActionWrapper.__new__(JointActionWrapper)
    old.__setstate__(state)
    old.reset()
    assert [old.step(np.zeros(2, np.float32))[2] for _ in range(2)] == [False, True]


def test_error_for_bad_reward_mode_and_missing_state():
    with pytest.raises(ValueError, match="reward must be one of"):
        JointActionWrapper(ToyTeamEnv(), reward="max")

    env = ToyTeamEnv()
    del env.state_space
    with pytest.raises(ValueError, match="state_space"):
        JointActionWrapper(env, append_state=True)


def test_error_for_wrong_joint_action_shape():
    env = make_toy_env()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="joint action of shape"):
        env.step(np.zeros(3, dtype=np.float32))


def test_render_passes_through():
    env = JointActionWrapper(ToyTeamEnv(render_mode="rgb_array"))
    env.reset(seed=0)
    assert env.render().shape == (8, 8, 3)
    assert isinstance(env.observation_space, spaces.Box)


class _SingleAgentView(gym.Env):
    """Stands for the single-agent env a MaMuJoCo-like env factorises: only its observation space matters."""

    def __init__(self, size: int) -> None:
        self.observation_space = spaces.Box(-5.0, 5.0, (size,), np.float64)
        self.action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)


def test_state_box_falls_back_to_the_single_agent_env_then_to_the_argument():
    # MaMuJoCo's parallel env has state() but no state_space; its single_agent_env's observation is the state.
    base = ToyTeamEnv(n_agents=2, obs_sizes=[3, 5])
    state_dim = base.state_space.shape[0]
    del base.state_space
    base.single_agent_env = _SingleAgentView(state_dim)
    env = JointActionWrapper(base, append_state=True)
    assert env.observation_space.shape == (8 + state_dim,)
    np.testing.assert_array_equal(env.observation_space.low[8:], -5.0)
    assert env.observation_space.dtype == np.float32
    obs, _ = env.reset(seed=2)
    assert obs.dtype == np.float32
    np.testing.assert_allclose(obs[8:], base.state(), rtol=1e-6)
    assert env.agent_layout["critic_obs_slice"] == [8, 8 + state_dim]

    # An explicit box wins over everything the env declares.
    explicit = spaces.Box(-1.0, 1.0, (state_dim,), np.float32)
    env = JointActionWrapper(base, append_state=True, state_space=explicit)
    np.testing.assert_array_equal(env.observation_space.low[8:], -1.0)


def test_state_box_of_the_wrong_size_and_state_space_without_append_state_are_errors():
    base = ToyTeamEnv(n_agents=2)
    del base.state_space
    base.single_agent_env = _SingleAgentView(3)  # the state really has 6 entries
    env = JointActionWrapper(base, append_state=True)
    with pytest.raises(ValueError, match="state\\(\\) has 6 entries, but its state box has 3"):
        env.reset(seed=0)
    with pytest.raises(ValueError, match="with append_state=True"):
        JointActionWrapper(ToyTeamEnv(), state_space=spaces.Box(-1.0, 1.0, (6,)))


def test_infos_share_no_object_with_the_inner_envs_or_between_calls():
    # The inner env hands out the same dicts at every call; Gymnasium's checker fails an env whose infos share an
    # object, and a user who keeps an info must not see it change.
    env = JointActionWrapper(InfoReusingEnv(n_agents=2))
    _, first = env.reset(seed=0)
    kept = first["agent_infos"]["agent_0"]["shared"]["counter"].copy()
    _, _, _, _, second = env.step(env.action_space.sample())
    assert first["agent_infos"]["agent_0"]["shared"]["counter"] == kept
    assert second["agent_infos"]["agent_0"]["shared"]["counter"] == kept + 1
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # infinite observation bounds are reported as warnings, not errors
        gym_check_env(JointActionWrapper(InfoReusingEnv(n_agents=2)), skip_render_check=True)


def test_mpe2_simple_spread_of_the_installed_mpe2_passes_the_checkers():
    simple_spread = importlib.import_module(installed_simple_spread())
    env = JointActionWrapper(simple_spread.parallel_env(N=3, continuous_actions=True, max_cycles=25))
    assert env.agent_layout["obs_slices"] == [[0, 18], [18, 36], [36, 54]]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        gym_check_env(env, skip_render_check=True)
        sb3_check_env(JointActionWrapper(simple_spread.parallel_env(N=3, continuous_actions=True)), warn=False)
    env.reset(seed=0)
    for _ in range(25):
        _, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert np.isfinite(reward) and sorted(info["agent_rewards"]) == env.agents
    assert truncated and not terminated


class _WrongSizeObservation(ToyTeamEnv):
    """Declares 4 observation values per agent, returns 1 for agent_0 (numpy would broadcast it silently)."""

    def _obs(self):
        obs = super()._obs()
        if "agent_0" in obs:
            obs["agent_0"] = obs["agent_0"][:1]
        return obs


def test_an_observation_that_does_not_fit_its_declared_space_names_the_agent():
    env = JointActionWrapper(_WrongSizeObservation())
    with pytest.raises(ValueError, match="'agent_0'.* 1 values"):
        env.reset(seed=0)


class _MatrixActions(ToyTeamEnv):
    """Agents whose actions are 2 x 2 boxes, checked by the env as it receives them."""

    def action_space(self, agent):
        return spaces.Box(-1.0, 1.0, (2, 2), np.float32)

    def step(self, actions):
        for agent, action in actions.items():
            assert self.action_space(agent).contains(action), (agent, np.shape(action))
        return super().step({agent: np.ravel(action) for agent, action in actions.items()})


def test_predict_of_an_observation_dict_gives_each_agent_an_action_of_its_own_shape(tmp_path):
    from sb3_adama import MADDPG

    env = _MatrixActions()
    model = MADDPG("MlpPolicy", env, learning_starts=8, batch_size=8)
    assert model.policy.agent_layout["action_shapes"] == [[2, 2], [2, 2]]
    model.learn(20)
    observations, _ = env.reset(seed=0)
    actions, _ = model.predict(observations, deterministic=True)
    assert all(action.shape == (2, 2) for action in actions.values())
    env.step(actions)  # the env's own check of its action boxes
    model.save(tmp_path / "model")
    loaded = MADDPG.load(tmp_path / "model")  # no env: the shapes come with the saved layout
    again, _ = loaded.predict(observations, deterministic=True)
    assert all(np.array_equal(again[agent], actions[agent]) for agent in actions)
    # Flat float32 actions keep the layout's format of before (no action_shapes or action_dtypes key).
    assert not {"action_shapes", "action_dtypes"} & set(make_toy_env().agent_layout)


def test_predict_of_an_observation_dict_gives_each_agent_an_action_of_its_own_dtype(tmp_path):
    from sb3_adama import MADDPG

    doubles = spaces.Box(-1.0, 1.0, (2,), np.float64)
    model = MADDPG("MlpPolicy", _SpacesEnv(action=doubles), learning_starts=8, batch_size=8)
    assert model.policy.agent_layout["action_dtypes"] == ["float64", "float32"]
    model.save(tmp_path / "model")
    observations, _ = _SpacesEnv(action=doubles).reset(seed=0)
    for acting in (model, MADDPG.load(tmp_path / "model")):  # saved with the layout
        actions, _ = acting.predict(observations, deterministic=True)
        assert actions["agent_0"].dtype == np.float64 and actions["agent_1"].dtype == np.float32


@pytest.mark.parametrize("names", [[1, 0], [0, "b"]])
def test_agents_named_by_integers_or_by_mixed_types_train_and_act_through_predicts_dict(names):
    # PettingZoo allows any hashable agent name; the saved layout keeps them as text.
    from toy_envs import ToyTeamEnv

    from sb3_adama import MADDPG

    env = ToyTeamEnv(obs_sizes=[3, 5], action_sizes=[1, 2])
    env.possible_agents = list(names)
    model = MADDPG("MlpPolicy", env, learning_starts=8, batch_size=8, seed=0)
    model.learn(30)
    observations, _ = env.reset(seed=0)
    actions, _ = model.predict(observations, deterministic=True)
    assert list(actions) == names and [actions[agent].shape for agent in names] == [(1,), (2,)]
    joint = np.concatenate([observations[agent] for agent in names])[None]
    np.testing.assert_array_equal(np.concatenate([actions[a] for a in names]), model.predict(joint, True)[0][0])
    env.step(actions)
