import subprocess
import sys
import textwrap
import warnings

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv

import sb3_adama
from sb3_adama import DOP, MADDPG
from sb3_adama.envs.mamujoco import PAPER_TASKS, TABLE2, learning_kwargs, make_mamujoco_env, table2_kwargs

HALFCHEETAH, ANT = "sb3_adama/HalfCheetah-2x3-v0", "sb3_adama/Ant-4x2-v0"
# Tiny budgets: the paper's settings (Table 2) with a short horizon, so that a few thousand steps hold enough
# episodes, and several gradient steps per episode.
TEST_BUDGET = dict(batch_size=64, buffer_size=5_000, learning_starts=200, exploration_episodes=5, gradient_steps=10)


def flat_params(module: th.nn.Module) -> th.Tensor:
    return th.cat([p.detach().flatten() for p in module.parameters()])


def test_import_and_registration_without_mujoco_installed():
    # A fresh interpreter in which mujoco and gymnasium_robotics cannot be imported.
    code = textwrap.dedent(
        """
        import sys
        sys.modules["mujoco"] = None
        sys.modules["gymnasium_robotics"] = None
        import gymnasium as gym
        import sb3_adama
        for env_id in ("sb3_adama/HalfCheetah-2x3-v0", "sb3_adama/Ant-4x2-v0", "sb3_adama/MaMuJoCo-v0"):
            assert env_id in gym.registry, env_id
        try:
            gym.make("sb3_adama/HalfCheetah-2x3-v0")
        except ImportError as error:
            print(error)
        """
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert 'pip install -e ".[mujoco]"' in result.stdout


@pytest.mark.parametrize("env_id, n_agents, obs_size, state_size", [(HALFCHEETAH, 2, 12, 17), (ANT, 4, 42, 105)])
def test_paper_tasks_actors_see_local_observations_and_critic_the_state(env_id, n_agents, obs_size, state_size):
    env = gym.make(env_id)
    layout = env.get_wrapper_attr("agent_layout")
    parallel_env = env.get_wrapper_attr("parallel_env")
    assert len(layout["agents"]) == n_agents
    assert [stop - start for start, stop in layout["obs_slices"]] == [obs_size] * n_agents
    assert layout["critic_obs_slice"] == [n_agents * obs_size, n_agents * obs_size + state_size]
    assert env.observation_space.shape == (n_agents * obs_size + state_size,)
    assert env.observation_space.dtype == np.float32
    # MaMuJoCo's own horizon: 1000 steps (Table 2).
    assert parallel_env.single_agent_env.spec.max_episode_steps == 1000

    obs, _ = env.reset(seed=0)
    assert obs.dtype == np.float32
    local = parallel_env._get_obs()  # the float64 local observations MaMuJoCo gives its agents
    for agent, (start, stop) in zip(layout["agents"], layout["obs_slices"]):
        np.testing.assert_allclose(obs[start:stop], local[agent], rtol=1e-6, atol=1e-6)
    start, stop = layout["critic_obs_slice"]
    np.testing.assert_allclose(obs[start:stop], parallel_env.state(), rtol=1e-6, atol=1e-6)

    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert obs.dtype == np.float32
    # The team reward is the robot's reward, which every agent gets.
    assert len(set(info["agent_rewards"].values())) == 1
    assert reward == pytest.approx(next(iter(info["agent_rewards"].values())))


@pytest.mark.parametrize("algo", [MADDPG, DOP])
def test_the_critic_reads_the_global_state(algo):
    env = make_mamujoco_env("HalfCheetah", "2x3")
    model = algo("MlpPolicy", env, seed=0, buffer_size=1_000)
    critic = model.policy.critic
    state_start, state_stop = env.agent_layout["critic_obs_slice"]
    obs = th.randn(5, env.observation_space.shape[0])
    actions = th.rand(5, env.action_space.shape[0]) * 2 - 1
    local_changed, state_changed = obs.clone(), obs.clone()
    local_changed[:, :state_start] += 1.0
    state_changed[:, state_start:state_stop] += 1.0
    with th.no_grad():
        if algo is MADDPG:
            # The joint critic reads the state and the joint action, not the local observations.
            th.testing.assert_close(critic(local_changed, actions), critic(obs, actions))
            assert not th.allclose(critic(state_changed, actions), critic(obs, actions))
        else:
            # DOP's mixing networks read the state; its utilities Q_i read each agent's local observation.
            th.testing.assert_close(critic.weights(local_changed), critic.weights(obs))
            th.testing.assert_close(critic.bias(local_changed), critic.bias(obs))
            assert not th.allclose(critic.weights(state_changed), critic.weights(obs))
            th.testing.assert_close(critic.agent_values(state_changed, actions), critic.agent_values(obs, actions))


def test_truncation_is_bootstrapped_through_dummy_vec_env_and_monitor():
    vec_env = DummyVecEnv([lambda: Monitor(make_mamujoco_env("HalfCheetah", "2x3", max_episode_steps=5))])
    vec_env.seed(0)
    vec_env.reset()
    for t in range(5):
        _, _, dones, infos = vec_env.step(np.array([vec_env.action_space.sample()]))
        assert dones[0] == (t == 4)
    assert infos[0]["TimeLimit.truncated"] is True
    assert infos[0]["episode"]["l"] == 5
    assert "terminal_observation" in infos[0]

    # The replay buffer keeps the bootstrap at a truncation: its sampled done is 0.
    model = MADDPG("MlpPolicy", vec_env, learning_starts=100, buffer_size=1_000, seed=0)
    model.learn(12)
    buffer = model.replay_buffer
    assert buffer.dones[:12, 0].tolist() == [float(t % 5 == 4) for t in range(12)]
    assert np.all((buffer.dones * (1 - buffer.timeouts))[:12] == 0)
    # The stored next observation of the last step is the episode's end, not the next episode's start.
    assert not np.allclose(buffer.next_observations[4], buffer.observations[5])


@pytest.mark.parametrize("custom_single_agent_env", [False, True])
def test_horizon_is_max_episode_steps(custom_single_agent_env):
    # MaMuJoCo takes the horizon for the envs it builds; a given gym_env gets a TimeLimit around the joint env.
    kwargs = dict(gym_env=gym.make("HalfCheetah-v5")) if custom_single_agent_env else {}
    env = make_mamujoco_env("HalfCheetah", "2x3", max_episode_steps=7, **kwargs)
    env.reset(seed=0)
    ends = [env.step(env.action_space.sample())[2:4] for _ in range(7)]
    assert ends == [(False, False)] * 6 + [(False, True)]


def test_termination_is_not_bootstrapped():
    # A healthy height the Ant never has: it terminates (falls) at every first step.
    env = make_mamujoco_env("Ant", "4x2", healthy_z_range=(5.0, 10.0))
    model = MADDPG("MlpPolicy", env, learning_starts=100, buffer_size=1_000, seed=0)
    model.learn(3)
    buffer = model.replay_buffer
    assert buffer.dones[:3, 0].tolist() == [1.0, 1.0, 1.0]
    assert buffer.timeouts[:3, 0].tolist() == [0.0, 0.0, 0.0]


@pytest.mark.parametrize("algo", [MADDPG, DOP])
def test_agents_with_unequal_observation_sizes(algo):
    env = gym.make("sb3_adama/MaMuJoCo-v0", scenario="Hopper", agent_conf="3x1", max_episode_steps=50)
    layout = env.get_wrapper_attr("agent_layout")
    obs_sizes = [stop - start for start, stop in layout["obs_slices"]]
    assert obs_sizes == [8, 9, 8]
    model = algo("MlpPolicy", env, seed=0, learning_starts=50, batch_size=16, gradient_steps=2, buffer_size=1_000)
    assert [actor.mu[0].in_features for actor in model.policy.actors] == obs_sizes
    if algo is DOP:
        assert [q_net[0].in_features for q_net in model.policy.critic.q_nets] == [size + 1 for size in obs_sizes]
    model.learn(300)
    assert model._n_updates > 0
    assert th.isfinite(flat_params(model.policy)).all()
    action, _ = model.predict(env.reset(seed=0)[0], deterministic=True)
    assert action.shape == (3,)


@pytest.mark.slow
@pytest.mark.parametrize("optimizer", ["adama", "sgd", "rmsprop"])
@pytest.mark.parametrize("env_id", [HALFCHEETAH, ANT])
@pytest.mark.parametrize("algo", [MADDPG, DOP])
def test_training_with_table2_settings_stays_finite(algo, env_id, optimizer):
    kwargs = table2_kwargs(algo.__name__.lower(), env_id, optimizer)
    kwargs.update(TEST_BUDGET)
    env = make_mamujoco_env(*PAPER_TASKS[env_id], max_episode_steps=200)
    model = algo("MlpPolicy", env, seed=0, **kwargs)
    expected = {"adama": th.optim.SGD, "sgd": th.optim.SGD, "rmsprop": th.optim.RMSprop}[optimizer]
    assert type(model.policy.critic_optimizer) is expected
    before = flat_params(model.policy)
    model.learn(2_000)
    after = flat_params(model.policy)
    assert model._n_updates >= 50
    assert th.isfinite(after).all()
    assert not th.equal(after, before)
    controller = model.lr_controller
    rates = np.array([controller.critic_lr, *controller.actor_lrs])
    assert np.all(np.isfinite(rates)) and np.all(rates > 0)
    if optimizer == "adama":
        # Eq. (2): the budget l is shared, l_c + ||l_a|| = l; and the rates did adapt (the controller has its m).
        assert controller.critic_lr + controller.actor_lr_norm == pytest.approx(kwargs["learning_rate"])
        assert controller.critic_lr != pytest.approx(kwargs["learning_rate"] / 2)


def test_table2_values_and_baseline_rates():
    for algo, rate, m_halfcheetah, m_ant in (("maddpg", 1e-3, 100, 50), ("dop", 1e-4, 1000, 100)):
        for env_id, m in ((HALFCHEETAH, m_halfcheetah), (ANT, m_ant)):
            entry = TABLE2[algo][env_id]
            assert entry["learning_rate"] == rate
            assert entry["lr_controller_kwargs"] == dict(m=m, alpha=0.99, epsilon=0.05, actor_floor=0.0)  # eq. (1)
            assert (entry["gamma"], entry["batch_size"], entry["buffer_size"]) == (0.96, 1024, 1_000_000)
            assert (entry["tau"], entry["target_update_interval"]) == (0.02, 1)  # Polyak ratio 0.98
            assert (entry["exploration_final_eps"], entry["exploration_episodes"]) == (0.05, 1000)
            assert entry["train_freq"] == (1, "episode") and entry["gradient_steps"] == 1
    # The baselines run Table 2's rates as they are: l_c = l_a_i = l for every actor, with no budget beside them
    # that the constructor would warn goes unused.
    with warnings.catch_warnings():
        warnings.filterwarnings("error", message="learning_rate=")
        model = DOP("MlpPolicy", ANT, **{**table2_kwargs("dop", ANT, "sgd"), "buffer_size": 1_000})
    assert model.lr_controller.critic_lr == pytest.approx(1e-4)
    np.testing.assert_allclose(model.lr_controller.actor_lrs, [1e-4] * 4)
    # table2_kwargs hands out copies.
    table2_kwargs("maddpg", ANT)["policy_kwargs"]["optimizer_class"] = th.optim.Adam
    assert TABLE2["maddpg"][ANT]["policy_kwargs"]["optimizer_class"] is th.optim.SGD
    # So does TABLE2 (SB3 fills in the policy_kwargs it is given: a second model must not see the first's layout).
    from sb3_adama.envs import mamujoco

    mamujoco.TABLE2["maddpg"][ANT]["policy_kwargs"]["agent_layout"] = "from another env"
    assert "agent_layout" not in mamujoco.TABLE2["maddpg"][ANT]["policy_kwargs"]


@pytest.mark.parametrize("env_id", [HALFCHEETAH, ANT])
@pytest.mark.parametrize("algo", [MADDPG, DOP])
def test_learning_kwargs_build_the_learning_configs_setting_and_train(algo, env_id):
    from stable_baselines3.common.noise import NormalActionNoise

    from sb3_adama.common.lr_controllers import AdaMa, FixedLR

    name = algo.__name__.lower()
    model = algo("MlpPolicy", env_id, **learning_kwargs(name, env_id))
    # The setting of zoo_configs/<algo>_mujoco.yml: one update per env step, batch 256, 256x256 Adam, tau 0.005.
    assert (model.batch_size, model.learning_starts, model.tau, model.gamma) == (256, 5000, 0.005, 0.99)
    assert (model.train_freq.frequency, model.train_freq.unit.value, model.gradient_steps) == (1, "step", 1)
    assert type(model.policy.critic_optimizer) is th.optim.Adam
    assert [layer.out_features for layer in model.actors[0].mu if isinstance(layer, th.nn.Linear)][:2] == [256, 256]
    # The default controller at the configs' budget l = 2e-3, with m chosen from the first updates.
    controller = model.lr_controller
    assert type(controller) is AdaMa and controller.auto_m
    assert controller.critic_lr + controller.actor_lr_norm == pytest.approx(2e-3)
    n_actions = {HALFCHEETAH: 6, ANT: 8}[env_id]
    if env_id == ANT:  # TD3's refinements and Gaussian exploration noise
        assert (model.policy_delay, model.target_policy_noise, model.target_noise_clip) == (2, 0.2, 0.5)
        assert model.policy.n_critics == 2
        assert isinstance(model.action_noise, NormalActionNoise)
        assert model.action_noise().shape == (n_actions,)
        np.testing.assert_allclose(model.action_noise._sigma, 0.1)
    else:  # eps-mixing, as the paper explores
        assert model.action_noise is None and model.exploration_final_eps == 0.1
    fixed = algo("MlpPolicy", env_id, **learning_kwargs(name, env_id, "fixed"))
    assert type(fixed.lr_controller) is FixedLR and type(fixed.policy.critic_optimizer) is th.optim.Adam
    assert fixed.lr_controller.critic_lr == pytest.approx(1e-3)
    np.testing.assert_allclose(fixed.lr_controller.actor_lrs, 1e-3)
    # It trains (a short warm-up here), and the rates stay finite and positive.
    kwargs = {**learning_kwargs(name, env_id), "learning_starts": 300, "buffer_size": 2_000}
    model = algo("MlpPolicy", make_mamujoco_env(*PAPER_TASKS[env_id], max_episode_steps=100), seed=0, **kwargs)
    model.learn(400)
    assert model._n_updates >= 90 and th.isfinite(flat_params(model.policy)).all()
    rates = np.array([model.lr_controller.critic_lr, *model.lr_controller.actor_lrs])
    assert np.all(np.isfinite(rates)) and np.all(rates > 0)


def test_learning_kwargs_hand_out_copies_and_refuse_what_they_do_not_cover():
    first = learning_kwargs("maddpg", ANT)
    first["policy_kwargs"]["net_arch"].append(7)
    first["action_noise"]._sigma[:] = 5.0
    second = learning_kwargs("maddpg", ANT)
    assert second["policy_kwargs"]["net_arch"] == [256, 256]
    np.testing.assert_allclose(second["action_noise"]._sigma, 0.1)
    with pytest.raises(ValueError, match="algorithms \\['maddpg', 'dop'\\], got 'td3'"):
        learning_kwargs("td3", ANT)
    with pytest.raises(ValueError, match="cover the envs.*scenario='Hopper'.*learning_kwargs\\('maddpg', 'sb3_"):
        learning_kwargs("maddpg", "sb3_adama/MaMuJoCo-v0")
    with pytest.raises(ValueError, match="controller must be one of \\('adama', 'fixed'\\), got 'adam'"):
        learning_kwargs("maddpg", ANT, "adam")


def test_errors_name_the_fix():
    with pytest.raises(ValueError, match="Unknown MaMuJoCo scenario"):
        make_mamujoco_env("Cheetah", "2x3")
    with pytest.raises(ValueError, match="no agent configuration '5x5' for HalfCheetah"):
        make_mamujoco_env("HalfCheetah", "5x5")
    with pytest.raises(ValueError, match=r"splits InvertedPendulum among no agents.*'InvertedPendulum', None"):
        make_mamujoco_env("InvertedPendulum", "1x1")
    with pytest.raises(ValueError, match="max_episode_steps must be an integer >= 1"):
        make_mamujoco_env("HalfCheetah", "2x3", max_episode_steps=0)
    with pytest.raises(ValueError, match="max_episode_steps <= 1000"):
        make_mamujoco_env("CoupledHalfCheetah", "1p1", max_episode_steps=2000)
    with pytest.raises(ValueError, match="scenario='Hopper', agent_conf='3x1'"):
        gym.make("sb3_adama/MaMuJoCo-v0")
    with pytest.raises(ValueError, match="sb3_adama/MaMuJoCo-v0"):
        gym.make(HALFCHEETAH, agent_conf="6x1")
    with pytest.raises(ValueError, match="optimizer must be one of"):
        table2_kwargs("maddpg", HALFCHEETAH, "adam")
    assert sb3_adama.envs.mamujoco.INSTALL_HINT == 'pip install -e ".[mujoco]"'


@pytest.mark.parametrize("algo", ["maddpg", "dop"])
def test_the_learning_configs_build_what_they_say_and_train(algo, tmp_path):
    # zoo_configs/<algo>_mujoco.yml: one gradient step per env step, 256x256 Adam; Ant with TD3's refinements and
    # Gaussian noise. Read by the experiments runner as it trains them (small buffer and batch for the test).
    from stable_baselines3.common.noise import NormalActionNoise

    from sb3_adama.experiments import plan_runs
    from sb3_adama.experiments.config import CONFIG_DIR, with_action_noise

    conf = CONFIG_DIR / f"{algo}_mujoco.yml"
    small = dict(batch_size=32, buffer_size=2_000, learning_starts=100)
    specs = plan_runs(
        algo, [HALFCHEETAH, ANT], {HALFCHEETAH: ["adama_adam"], ANT: ["adam_fixed"]}, [0], tmp_path,
        conf_file=conf, hyperparams=small, controller_overrides={},
    )  # fmt: skip
    algorithm = MADDPG if algo == "maddpg" else DOP
    for spec in specs:
        env = make_mamujoco_env(*PAPER_TASKS[spec.env_id], max_episode_steps=50)
        kwargs = with_action_noise(spec.constructor_kwargs(), env.action_space.shape[0])
        model = algorithm(env=env, seed=0, device="cpu", **kwargs)
        assert model.policy.optimizer_class is th.optim.Adam and model.policy.net_arch == [256, 256]
        assert model.train_freq.frequency == 1 and model.tau == 0.005 and model.batch_size == 32
        if spec.env_id == ANT:
            assert model.policy.n_critics == 2 and (model.policy_delay, model.target_policy_noise) == (2, 0.2)
            assert isinstance(model.action_noise, NormalActionNoise) and model.exploration_final_eps == 0.0
            assert model.lr_controller.critic_lr == pytest.approx(1e-3)
        else:
            assert model.policy.n_critics == 1 and model.action_noise is None
        model.learn(160)
        assert all(th.isfinite(p).all() for p in model.policy.parameters())


def test_coupled_halfcheetah_builds_or_is_refused_naming_the_upstream_cause():
    # MaMuJoCo's CoupledHalfCheetah indexes data.ten_J as a dense matrix; mujoco 4 stores it sparse.
    try:
        env = make_mamujoco_env("CoupledHalfCheetah", "1p1", max_episode_steps=20)
    except ValueError as error:
        assert "ten_J" in str(error) and "Use another scenario" in str(error)
    else:
        env.reset(seed=0)
        env.step(env.action_space.sample())
