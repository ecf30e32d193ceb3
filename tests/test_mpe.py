"""The four MPE scenarios of AdaMa: PettingZoo API, rewards on hand-set states, the prey's rule, rendering,
and agreement of the PettingZoo and SB3 faces of the one batched simulator."""

import copy
import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test, state_test
from stable_baselines3.common.env_checker import check_env
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.vec_env import VecCheckNan, VecMonitor

from sb3_adama.envs.mpe import (
    SCENARIOS,
    MPEVecEnv,
    clustering_v0,
    cooperative_navigation_v0,
    going_together_v0,
    make_vec_env,
    predator_prey_v0,
    register_mpe_envs,
)

NAMES = list(SCENARIOS)
MODULES = {name: scenario.module for name, scenario in SCENARIOS.items()}
# Table 1 of the paper, and the agents of Section 4.1.
HORIZONS = {"going_together": 10, "cooperative_navigation": 6, "predator_prey": 20, "clustering": 10}
N_AGENTS = {"going_together": 2, "cooperative_navigation": 4, "predator_prey": 4, "clustering": 8}


def random_actions(rng: np.random.Generator, env) -> dict[str, np.ndarray]:
    return {agent: rng.uniform(-1, 1, 2).astype(np.float32) for agent in env.agents}


def stepped(env, actions: dict[str, np.ndarray] | None = None):
    """One step with zero actions (or ``actions``); returns the common reward."""
    actions = actions or {agent: np.zeros(2, np.float32) for agent in env.agents}
    _, rewards, _, _, _ = env.step(actions)
    assert len(set(rewards.values())) == 1, "the reward is a team reward, the same for every agent"
    return next(iter(rewards.values()))


# ---------------------------------------------------------------- PettingZoo API


@pytest.mark.filterwarnings("ignore:Agent's (minimum|maximum) observation space value")  # unbounded, as in MPE
@pytest.mark.parametrize("name", NAMES)
def test_pettingzoo_api(name):
    module = MODULES[name]
    parallel_api_test(module.parallel_env(), num_cycles=60)
    api_test(module.env(), num_cycles=30)
    parallel_seed_test(module.parallel_env, num_cycles=30)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # PettingZoo warns about render modes it checks for, not an issue here
        state_test(module.env(), module.parallel_env())


@pytest.mark.parametrize("name", NAMES)
def test_paper_defaults_and_truncation_at_horizon(name):
    env = MODULES[name].parallel_env()
    obs, _ = env.reset(seed=0)
    assert len(env.possible_agents) == N_AGENTS[name]
    for agent in env.possible_agents:
        assert env.action_space(agent) == spaces.Box(-1, 1, (2,), np.float32)
        assert obs[agent].dtype == np.float32 and obs[agent] in env.observation_space(agent)
    rng = np.random.default_rng(0)
    for t in range(1, HORIZONS[name] + 1):
        _, _, terminations, truncations, _ = env.step(random_actions(rng, env))
        assert not any(terminations.values())
        assert all(truncations.values()) == (t == HORIZONS[name])
    assert env.agents == []
    with pytest.raises(RuntimeError, match="reset"):
        env.step({})


@pytest.mark.parametrize("name", NAMES)
def test_seeded_reset_is_reproducible(name):
    def rollout(env, seed):
        obs, _ = env.reset(seed=seed)
        rng = np.random.default_rng(1)
        trajectory = [np.concatenate(list(obs.values()))]
        while env.agents:
            obs, rewards, _, _, _ = env.step(random_actions(rng, env))
            trajectory.append(np.concatenate([*obs.values(), list(rewards.values())]))
        return np.concatenate(trajectory)

    module = MODULES[name]
    env = module.parallel_env()
    first = rollout(env, 3)
    np.testing.assert_array_equal(first, rollout(env, 3))
    np.testing.assert_array_equal(first, rollout(module.parallel_env(), 3))
    assert not np.array_equal(first, rollout(env, 4))


@pytest.mark.parametrize("name", NAMES)
def test_copies_simulate_on_their_own_state(name):
    env = MODULES[name].parallel_env()
    env.reset(seed=0)
    clones = [copy.deepcopy(env), pickle.loads(pickle.dumps(env))]
    actions = {agent: np.full(2, 0.5, np.float32) for agent in env.agents}
    expected = env.step(actions)[0]
    for clone in clones:
        assert np.shares_memory(clone.world.agent_pos, clone.world.flat_state)
        obs = clone.step(actions)[0]
        assert all(np.array_equal(obs[agent], expected[agent]) for agent in env.possible_agents)


def test_observation_layout_is_pinned():
    # own velocity, own position, landmarks relative (landmark order), other agents relative (agent order), items
    env = cooperative_navigation_v0.parallel_env(n_agents=3)
    env.reset(seed=0)
    world = env.world
    world.agent_pos = [[[0.0, 0.0], [1.0, 0.0], [0.0, 2.0]]]
    world.landmark_pos = [[[1.0, 1.0], [-1.0, 0.0], [0.5, 0.5]]]
    obs, _, _, _, _ = env.step({agent: np.array([0.5, -0.5], np.float32) for agent in env.agents})
    # After a step at speed 1, dt 0.1, every agent moved by (0.05, -0.05).
    p = np.array([[0.05, -0.05], [1.05, -0.05], [0.05, 1.95]])
    landmarks = np.array([[1.0, 1.0], [-1.0, 0.0], [0.5, 0.5]])
    expected_1 = np.concatenate([[0.5, -0.5], p[1], *(landmarks - p[1]), p[0] - p[1], p[2] - p[1]])
    np.testing.assert_allclose(obs["agent_1"], expected_1, rtol=0, atol=1e-6)

    env = predator_prey_v0.parallel_env(n_predators=2)
    env.reset(seed=0)
    env.world.agent_pos = [[[0.0, 0.0], [0.5, 0.0]]]
    env.world.prey_pos = [[0.0, 0.9]]
    obs, _, _, _, _ = env.step({agent: np.zeros(2, np.float32) for agent in env.agents})
    prey = np.array([0.0, 1.0])  # fled straight up from predator_0 at 1.3, stopped by the wall at y = 1
    expected_0 = np.concatenate([[0, 0], [0, 0], [0.5, 0], prey, [0, 0]])  # the wall zeroed the prey's velocity
    np.testing.assert_allclose(obs["predator_0"], expected_0, rtol=0, atol=1e-6)
    assert env.observation_space("predator_0").shape == (4 + 2 + 4,)


# ---------------------------------------------------------------- rewards on hand-set states


def test_going_together_reward():
    env = going_together_v0.parallel_env()
    env.reset(seed=0)
    env.world.landmark_pos = [[[0.3, -0.2]]]
    env.world.agent_pos = [[[0.3, -0.2], [0.3, -0.2]]]
    assert stepped(env) == 0.0  # both agents on the landmark
    env.world.landmark_pos = [[[0.0, 0.0]]]
    env.world.agent_pos = [[[0.0, 0.0], [3.0, 4.0]]]
    assert stepped(env) == pytest.approx(-0.5 * (0.0 + 5.0) - 5.0)
    # The reward is computed after the move: agent 1 walks back toward the other two by 0.1.
    reward = stepped(env, {"agent_0": np.zeros(2, np.float32), "agent_1": np.array([-0.6, -0.8], np.float32)})
    assert reward == pytest.approx(-0.5 * 4.9 - 4.9)


def test_cooperative_navigation_reward_is_set_by_the_farthest_agent():
    env = cooperative_navigation_v0.parallel_env()
    env.reset(seed=0)
    landmarks = np.array([[0.5, 0.5], [-0.5, 0.5], [-0.5, -0.5], [0.5, -0.5]])
    env.world.landmark_pos = landmarks[None]
    positions = landmarks.copy()
    positions[2] += [0.0, 0.7]  # agent 2 is 0.7 away from its own landmark
    env.world.agent_pos = positions[None]
    assert stepped(env) == pytest.approx(-0.7)
    positions[0] += [0.3, 0.0]  # others moving (less than 0.7 from their landmark) changes nothing
    positions[3] += [0.0, -0.2]
    env.world.agent_pos = positions[None]
    assert stepped(env) == pytest.approx(-0.7)
    # Agent i is paired with landmark i, not with the nearest landmark.
    swapped = landmarks[[1, 0, 2, 3]]
    env.world.agent_pos = swapped[None]
    assert stepped(env) == pytest.approx(-1.0)


def test_clustering_reward():
    env = clustering_v0.parallel_env()
    env.reset(seed=0)
    env.world.agent_pos = np.full((1, 8, 2), 0.25)
    assert stepped(env) == 0.0  # all agents on their centre
    positions = np.random.default_rng(0).uniform(-1, 1, (8, 2))
    env.world.agent_pos = positions[None]
    expected = -np.linalg.norm(positions - positions.mean(axis=0), axis=1).sum()
    assert stepped(env) == pytest.approx(expected)


def test_predator_prey_reward_counts_touching_predators():
    env = predator_prey_v0.parallel_env()
    env.reset(seed=0)
    world = env.world
    catch = world.agent_size + world.prey_size
    # Cornered prey: it flees into the corner and the walls hold it there, so the step keeps the distances.
    world.prey_pos = [[1.0, 1.0]]
    d = 0.9 * catch / np.sqrt(2)
    world.agent_pos = [[[1 - d, 1 - d], [1.0, 1 - 0.9 * catch], [-0.5, -0.5], [-0.9, 0.9]]]
    assert stepped(env) == 2.0
    np.testing.assert_array_equal(world.prey_pos, [[1.0, 1.0]])
    # A third predator arrives; touching is a strict "closer than the sum of the radii".
    world.agent_pos[0, 2] = [1 - 0.99 * catch, 1.0]
    assert world.reward()[0] == 3.0
    world.agent_pos[0, 2] = [1 - 1.01 * catch, 1.0]
    assert world.reward()[0] == 2.0
    world.agent_pos = np.full((1, 4, 2), -1.0)
    assert world.reward()[0] == 0.0


def test_prey_is_faster_and_flees_the_nearest_predator():
    env = predator_prey_v0.parallel_env()
    env.reset(seed=0)
    world = env.world
    assert world.prey_max_speed > world.max_speed  # faster than every predator (all share max_speed)
    world.prey_pos = [[0.1, 0.0]]
    world.agent_pos = [[[0.1, -0.3], [0.9, 0.0], [-0.8, 0.0], [0.1, 0.8]]]  # predator_0 is the nearest
    full_speed = {agent: np.array([1.0, 1.0], np.float32) for agent in env.agents}
    obs, _, _, _, _ = env.step(full_speed)
    step = world.prey_max_speed * world.dt
    np.testing.assert_allclose(world.prey_pos, [[0.1, step]])  # straight away from predator_0
    np.testing.assert_allclose(obs["predator_1"][-2:], [0.0, world.prey_max_speed], rtol=1e-6)
    predator_speeds = np.linalg.norm(world.agent_vel[0], axis=1)
    assert np.all(world.prey_max_speed > predator_speeds)  # even against a predator at full speed on both axes
    # It keeps fleeing whoever is nearest, over many steps and wherever the predators go; nothing leaves the arena.
    rng = np.random.default_rng(0)
    while env.agents:
        before = world.prey_pos.copy()
        nearest = world.agent_pos[0][np.argmin(np.linalg.norm(world.agent_pos[0] - before, axis=1))]
        env.step(random_actions(rng, env))
        moved = world.prey_pos[0] - before[0]
        assert moved @ (before[0] - nearest) >= -1e-12  # never toward the nearest predator
        assert np.all(np.abs(world.agent_pos) <= 1.0) and np.all(np.abs(world.prey_pos) <= 1.0)


# ---------------------------------------------------------------- state and rendering


@pytest.mark.parametrize("name", NAMES)
def test_state_and_rendering(name):
    env = MODULES[name].parallel_env(render_mode="rgb_array")
    env.reset(seed=0)
    state = env.state()
    assert state in env.state_space and state.dtype == np.float32
    np.testing.assert_allclose(state[: 2 * N_AGENTS[name]], env.world.agent_pos.reshape(-1), rtol=1e-6)
    frame = env.render()
    assert frame.shape == (256, 256, 3) and frame.dtype == np.uint8
    assert (frame != 255).any(axis=2).sum() > 50  # something was drawn
    small = MODULES[name].parallel_env(render_mode="rgb_array", render_size=64)
    small.reset(seed=0)
    assert small.render().shape == (64, 64, 3)
    with pytest.warns(UserWarning, match="render_mode"):
        assert MODULES[name].parallel_env().render() is None


# ---------------------------------------------------------------- the SB3 face


@pytest.mark.parametrize("name", NAMES)
def test_faces_agree_across_auto_reset(name):
    n_envs, seed = 3, 11
    vec_env = make_vec_env(name, n_envs, seed=seed)
    envs = [MODULES[name].parallel_env() for _ in range(n_envs)]
    vec_obs = vec_env.reset()
    obs = [np.concatenate(list(env.reset(seed=seed + i)[0].values())) for i, env in enumerate(envs)]
    np.testing.assert_array_equal(vec_obs, np.stack(obs))
    # Copy 0 starts 2 steps into its episode, so that copies also end (and auto-reset) apart.
    vec_env.world.t[0] = envs[0].world.t[0] = 2
    rng = np.random.default_rng(0)
    n_ends, partial_ends = 0, 0
    for _ in range(2 * HORIZONS[name] + 3):  # crosses two auto-resets
        joint = rng.uniform(-1.2, 1.2, (n_envs, vec_env.action_space.shape[0])).astype(np.float32)
        vec_obs, vec_rewards, dones, infos = vec_env.step(joint)
        partial_ends += dones.any() and not dones.all()
        for i, env in enumerate(envs):
            actions = dict(zip(env.possible_agents, joint[i].reshape(-1, 2)))
            obs, rewards, _, truncations, _ = env.step(actions)
            assert vec_rewards[i] == np.float32(rewards[env.possible_agents[0]])
            assert dones[i] == truncations[env.possible_agents[0]]
            if dones[i]:
                np.testing.assert_array_equal(infos[i]["terminal_observation"], np.concatenate(list(obs.values())))
                assert infos[i]["TimeLimit.truncated"] is True
                obs, _ = env.reset()  # no seed: continues the generator, as the vector env's auto-reset does
                n_ends += 1
            np.testing.assert_array_equal(vec_obs[i], np.concatenate(list(obs.values())))
    assert n_ends == 2 * n_envs and partial_ends > 0


@pytest.mark.parametrize("name", NAMES)
def test_vec_env_contract(name):
    n_envs = 4
    vec_env = VecCheckNan(make_vec_env(name, n_envs, seed=0), raise_exception=True)
    base = vec_env.unwrapped
    assert isinstance(base, MPEVecEnv) and vec_env.num_envs == n_envs
    n_agents, obs_dim = N_AGENTS[name], base.world.obs_dim
    assert vec_env.observation_space == spaces.Box(-np.inf, np.inf, (n_agents * obs_dim,), np.float32)
    assert vec_env.action_space == spaces.Box(-1, 1, (2 * n_agents,), np.float32)
    layouts = vec_env.get_attr("agent_layout")
    assert len(layouts) == n_envs
    layout = layouts[0]
    assert layout["agents"] == base.possible_agents
    assert list(layout["obs_slices"][-1]) == [(n_agents - 1) * obs_dim, n_agents * obs_dim]
    assert list(layout["action_slices"][1]) == [2, 4]
    assert list(layout["critic_obs_slice"]) == [0, n_agents * obs_dim]

    obs = vec_env.reset()
    assert obs.shape == (n_envs, n_agents * obs_dim) and obs.dtype == np.float32
    returns = np.zeros(n_envs)
    for t in range(1, HORIZONS[name] + 1):
        actions = np.stack([vec_env.action_space.sample() for _ in range(n_envs)])
        obs, rewards, dones, infos = vec_env.step(actions)
        assert obs.dtype == np.float32 and all(o in vec_env.observation_space for o in obs)
        assert rewards.shape == (n_envs,) and rewards.dtype == np.float32
        assert dones.dtype == bool and isinstance(infos, list) and len(infos) == n_envs
        returns += rewards
        assert dones.all() == (t == HORIZONS[name]) and dones.any() == dones.all()
    for i, info in enumerate(infos):
        assert info["terminal_observation"] in vec_env.observation_space
        assert info["episode"]["l"] == HORIZONS[name]
        assert info["episode"]["r"] == pytest.approx(returns[i], abs=1e-4)


def test_vec_env_seeding_append_state_and_monitor():
    first = make_vec_env("predator_prey", 2, seed=5)
    second = make_vec_env("sb3_adama/PredatorPrey-v0", 2)
    second.seed(5)
    np.testing.assert_array_equal(first.reset(), second.reset())
    assert not np.array_equal(first.reset(), make_vec_env("pp", 2, seed=6).reset())

    with_state = make_vec_env("going_together", 2, seed=0, append_state=True)
    obs = with_state.reset()
    layout = with_state.get_attr("agent_layout")[0]
    start, stop = layout["critic_obs_slice"]
    assert [start, stop] == [16, 16 + 10] and obs.shape == (2, stop)
    np.testing.assert_array_equal(obs[:, start:], with_state.env_method("state", indices=[0, 1]))

    with pytest.warns(UserWarning, match="overwritten"):
        monitored = VecMonitor(make_vec_env("cooperative_navigation", 2, seed=0))
    monitored.reset()
    for _ in range(6):
        _, _, dones, infos = monitored.step(np.zeros((2, 8), np.float32))
    assert dones.all() and all(info["episode"]["l"] == 6 for info in infos)

    images = make_vec_env("clustering", 4, seed=0, render_mode="rgb_array")
    images.reset()
    assert images.render().shape == (512, 512, 3)  # SB3 tiles the copies' 256 x 256 frames 2 x 2


def test_vec_env_logs_episodes_for_sb3_algorithms():
    from stable_baselines3 import TD3

    model = TD3("MlpPolicy", make_vec_env("going_together", 4, seed=0), learning_starts=40, train_freq=1,
                gradient_steps=1, batch_size=16, policy_kwargs={"net_arch": [8]}, seed=0)
    model.learn(120)
    assert len(model.ep_info_buffer) >= 8 and model.ep_info_buffer[0]["l"] == 10
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no "not wrapped with a Monitor" warning: the episode infos are used
        returns, lengths = evaluate_policy(model, model.get_env(), n_eval_episodes=4, return_episode_rewards=True)
    assert lengths == [10] * 4 and len(returns) == 4


def test_bad_arguments_are_rejected():
    with pytest.raises(ValueError, match="Unknown MPE scenario"):
        make_vec_env("simple_spread", 2)
    with pytest.raises(ValueError, match="n_agents"):
        going_together_v0.parallel_env(n_agents=1)
    with pytest.raises(ValueError, match="horizon"):
        clustering_v0.parallel_env(horizon=0)
    with pytest.raises(ValueError, match="n_envs"):
        make_vec_env("clustering", 0)
    with pytest.raises(ValueError, match="prey_max_speed"):
        predator_prey_v0.parallel_env(prey_max_speed=-1.0)
    with pytest.raises(ValueError, match="render_mode"):
        going_together_v0.parallel_env(render_mode="human")
    env = going_together_v0.parallel_env()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="no action was given"):
        env.step({"agent_0": np.zeros(2)})
    with pytest.raises(ValueError, match="shape"):
        env.step({"agent_0": np.zeros(3), "agent_1": np.zeros(3)})
    vec_env = make_vec_env("going_together", 2)
    vec_env.reset()
    with pytest.raises(ValueError, match="shape"):
        vec_env.step(np.zeros((2, 3), np.float32))


# ---------------------------------------------------------------- Gymnasium registration


def test_registration():
    register_mpe_envs()
    register_mpe_envs()  # idempotent
    for name, scenario in SCENARIOS.items():
        env_id = scenario.gym_id
        assert gym.spec(env_id).entry_point == f"sb3_adama.envs.mpe.registration:make_{name}"
    for name, scenario in SCENARIOS.items():
        env = gym.make(scenario.gym_id, horizon=3)
        vec_env = make_vec_env(name, 1, horizon=3)
        assert env.observation_space == vec_env.observation_space
        assert env.action_space == vec_env.action_space
        assert env.unwrapped.agent_layout == vec_env.agent_layout
        check_env(env.unwrapped)
        obs, _ = env.reset(seed=2)
        vec_env.seed(2)
        np.testing.assert_array_equal(obs, vec_env.reset()[0])
        action = env.action_space.sample()
        obs, reward, terminated, truncated, _ = env.step(action)
        vec_obs, vec_reward, _, _ = vec_env.step(action[None])
        np.testing.assert_array_equal(obs, vec_obs[0])
        assert np.float32(reward) == pytest.approx(vec_reward[0]) and not terminated and not truncated
    frames = gym.make("sb3_adama/Clustering-v0", render_mode="rgb_array")
    frames.reset(seed=0)
    assert frames.render().shape == (256, 256, 3)
