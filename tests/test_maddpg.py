import copy

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import DummyVecEnv, VecFrameStack
from torch import nn
from toy_envs import make_toy_env

from sb3_adama import DOP, MADDPG, FixedLR

FAST = dict(learning_starts=100, batch_size=32, exploration_episodes=20, buffer_size=10_000)


def flat_params(module: th.nn.Module) -> th.Tensor:
    return th.cat([p.detach().flatten() for p in module.parameters()])


class FixedBatchBuffer(ReplayBuffer):
    """Returns the same minibatch every time, so a test can redo the update by hand."""

    def sample(self, batch_size, env=None):
        if not hasattr(self, "fixed"):
            self.fixed = super().sample(batch_size, env)
        return self.fixed


@pytest.mark.parametrize("obs_sizes, action_sizes", [([4, 4], [2, 2]), ([3, 6, 4], [2, 1, 3])])
def test_update_rule_matches_hand_computation(obs_sizes, action_sizes):
    """With SGD, phi moves by exactly -l_c dδ/dφ and θ_i by exactly +l_a_i dJ/dθ_i, all at the old parameters."""
    env = make_toy_env(n_agents=len(obs_sizes), obs_sizes=obs_sizes, action_sizes=action_sizes)
    model = MADDPG(
        "MlpPolicy",
        env,
        lr_controller=FixedLR(critic_lr=0.05, actor_lr_norm=0.08),
        replay_buffer_class=FixedBatchBuffer,
        policy_kwargs=dict(net_arch=[8], optimizer_class=th.optim.SGD),
        gamma=0.9,
        tau=0.5,
        target_update_interval=1,
        seed=1,
        **FAST,
    )
    model.learn(200)  # fills the buffer (and trains a few steps)
    policy = model.policy
    before = copy.deepcopy(policy)
    batch = model.replay_buffer.sample(32)

    # By hand, on the copy: y, δ, J and their gradients.
    with th.no_grad():
        y = batch.rewards + (1 - batch.dones) * 0.9 * before.critic_target(
            batch.next_observations, before.target_action(batch.next_observations)
        )
    td_loss = ((before.critic(batch.observations, batch.actions) - y) ** 2).mean()
    critic_grads = th.autograd.grad(td_loss, list(before.critic.parameters()))
    joint = th.cat(
        [actor(batch.observations[:, a:b]) for actor, (a, b) in zip(before.actors, env.agent_layout["obs_slices"])], 1
    )
    objective = before.critic(batch.observations, joint).mean()
    actor_grads = [th.autograd.grad(objective, list(actor.parameters()), retain_graph=True) for actor in before.actors]

    model.train(gradient_steps=1, batch_size=32)

    l_c, l_a = 0.05, 0.08 / np.sqrt(len(obs_sizes))
    for new, old, grad in zip(policy.critic.parameters(), before.critic.parameters(), critic_grads):
        th.testing.assert_close(new, old - l_c * grad)
    for actor_new, actor_old, grads in zip(policy.actors, before.actors, actor_grads):
        for new, old, grad in zip(actor_new.parameters(), actor_old.parameters(), grads):
            th.testing.assert_close(new, old + l_a * grad)
    # Polyak step with tau=0.5 every gradient step.
    for new_t, old_t, new in zip(
        policy.critic_target.parameters(), before.critic_target.parameters(), policy.critic.parameters()
    ):
        th.testing.assert_close(new_t, 0.5 * new + 0.5 * old_t)


def test_controller_rates_reach_the_optimizers_and_sb3_cannot_overwrite_them():
    model = MADDPG("MlpPolicy", make_toy_env(n_agents=3), lr_controller=FixedLR(0.003, 0.006), seed=0, **FAST)
    model._update_learning_rate([model.policy.critic_optimizer, model.policy.actors_optimizer])
    assert model.policy.critic_optimizer.param_groups[0]["lr"] == pytest.approx(0.003)
    assert [g["lr"] for g in model.policy.actors_optimizer.param_groups] == pytest.approx([0.006 / np.sqrt(3)] * 3)
    model.learn(300)
    assert model.policy.critic_optimizer.param_groups[0]["lr"] == pytest.approx(0.003)


def test_public_surface():
    env = make_toy_env(n_agents=3, obs_sizes=[3, 4, 5], action_sizes=[1, 2, 3])
    model = MADDPG("MlpPolicy", env, seed=0, **FAST)
    policy = model.policy
    assert isinstance(policy.actors, th.nn.ModuleList) and len(policy.actors) == 3
    assert len(policy.actors_target) == 3
    obs = th.randn(7, 12)
    actions = policy(obs)
    assert actions.shape == (7, 6) and actions.requires_grad
    assert actions.abs().max() <= 1
    assert policy.critic(obs, actions).shape == (7, 1)
    assert policy.critic_target(obs, actions).shape == (7, 1)
    # Each actor reads only its own slice of the joint observation.
    assert policy.actors[1](obs[:, 3:7]).shape == (7, 2)
    th.testing.assert_close(actions[:, 1:3], policy.actors[1](obs[:, 3:7]))
    assert model.lr_controller is not None
    # Default network: (64, 64) ReLU (Table 1).
    linear = [m for m in policy.actors[0].modules() if isinstance(m, th.nn.Linear)]
    assert [m.out_features for m in linear] == [64, 64, 1]


def test_predict_single_and_batched_and_deterministic():
    env = make_toy_env(action_low=0.0, action_high=1.0)
    model = MADDPG("MlpPolicy", env, seed=0, **FAST)
    obs, _ = env.reset(seed=0)
    action, state = model.predict(obs, deterministic=True)
    assert action.shape == (4,) and state is None
    assert np.all(action >= 0.0) and np.all(action <= 1.0)  # unscaled to the env's box
    batch = np.stack([obs, obs + 0.1, obs - 0.1])
    actions, _ = model.predict(batch, deterministic=True)
    assert actions.shape == (3, 4)
    np.testing.assert_allclose(actions[0], action, rtol=1e-6)
    again, _ = model.predict(obs, deterministic=True)
    np.testing.assert_array_equal(again, action)


def test_exploration_schedule_and_noise():
    kwargs = {**FAST, "learning_starts": 0, "exploration_episodes": 10}
    model = MADDPG("MlpPolicy", make_toy_env(horizon=10), seed=0, exploration_final_eps=0.1, **kwargs)
    assert model.exploration_rate == 1.0
    model.learn(50)  # 5 episodes
    assert model.exploration_rate == pytest.approx(1.0 - 0.9 * 5 / 10)
    model.learn(100)  # 15 episodes in all: annealed, then constant
    assert model.exploration_rate == pytest.approx(0.1)
    # The executed action is (1 - eps) a + eps U[-1, 1]: within eps of the deterministic action.
    obs = model._last_obs
    deterministic = model.policy.scale_action(model.predict(obs, deterministic=True)[0])
    _, buffer_action = model._sample_action(learning_starts=0, n_envs=1)
    assert np.abs(buffer_action - deterministic).max() <= 0.1 * 2 + 1e-6
    assert not np.allclose(buffer_action, deterministic)


def test_save_load_with_and_without_env(tmp_path):
    env = make_toy_env(obs_sizes=[3, 5], action_sizes=[2, 1])
    model = MADDPG("MlpPolicy", env, seed=0, **FAST)
    model.learn(400)
    model.save(tmp_path / "model.zip")
    obs = np.stack([env.observation_space.sample() for _ in range(5)])
    expected, _ = model.predict(obs, deterministic=True)

    for loaded in (MADDPG.load(tmp_path / "model.zip"), MADDPG.load(tmp_path / "model.zip", env=env)):
        actions, _ = loaded.predict(obs, deterministic=True)
        np.testing.assert_array_equal(actions, expected)
        th.testing.assert_close(flat_params(loaded.policy), flat_params(model.policy))
        assert loaded.policy.agent_layout == model.policy.agent_layout
        assert loaded.lr_controller.critic_lr == model.lr_controller.critic_lr
        np.testing.assert_array_equal(loaded.lr_controller.actor_lrs, model.lr_controller.actor_lrs)
        assert loaded.exploration_rate == model.exploration_rate
        saved_state = model.policy.actors_optimizer.state_dict()["state"]
        loaded_state = loaded.policy.actors_optimizer.state_dict()["state"]
        assert saved_state.keys() == loaded_state.keys()
        for key in saved_state:
            th.testing.assert_close(loaded_state[key]["exp_avg"], saved_state[key]["exp_avg"])


def test_load_with_new_rates_gives_the_model_a_controller_built_from_them(tmp_path):
    # SB3's way to change a loaded model's rate, custom_objects={"learning_rate": ...}, must reach the controller.
    env = make_toy_env()
    model = MADDPG("MlpPolicy", env, learning_rate=0.02, seed=0, **FAST)
    model.learn(300)
    model.save(tmp_path / "model.zip")
    path = tmp_path / "model.zip"

    slower = MADDPG.load(path, env=env, custom_objects={"learning_rate": 1e-4})
    assert type(slower.lr_controller).__name__ == "AdaMa" and slower.lr_controller.l == 1e-4
    slower.learn(300, reset_num_timesteps=False)
    assert slower.lr_controller.n_updates > 0  # it trained, within the new budget
    assert slower.lr_controller.critic_lr + np.linalg.norm(slower.lr_controller.actor_lrs) <= 1e-4 * (1 + 1e-6)
    assert slower.policy.critic_optimizer.param_groups[0]["lr"] <= 1e-4
    fixed = MADDPG.load(path, env=env, custom_objects={"lr_controller": "fixed"})  # an alias, as the constructor
    assert isinstance(fixed.lr_controller, FixedLR) and fixed.lr_controller.critic_lr == pytest.approx(0.01)
    assert MADDPG.load(path, lr_controller_kwargs={"l": 0.005}).lr_controller.l == 0.005  # keyword arguments too
    kept = MADDPG.load(path)  # nothing changed: the saved controller and its state go on
    assert kept.lr_controller.n_updates == model.lr_controller.n_updates > 0
    kept = MADDPG.load(path, custom_objects={"learning_rate": 0.0})  # rl-zoo's enjoy, a model only to act
    assert kept.lr_controller.n_updates == model.lr_controller.n_updates
    with pytest.raises(ValueError, match="learning_rate=-0.1: a new rate budget l is a positive float"):
        MADDPG.load(path, learning_rate=-0.1)

    # A learning_rate that the kwargs' own rates override is said, not dropped without a word.
    for alias, own in (("adama", {"l": 0.01}), ("fixed", {"critic_lr": 1e-3, "actor_lr_norm": 2e-3})):
        with pytest.warns(UserWarning, match="learning_rate=0.005 is not used"):
            model = MADDPG("MlpPolicy", env, learning_rate=0.005, lr_controller=alias, lr_controller_kwargs=own, **FAST)
        assert getattr(model.lr_controller, "l", None) == 0.01 or model.lr_controller.critic_lr == 1e-3
    with pytest.raises(ValueError, match="l only sets the rates that are not given"):
        MADDPG("MlpPolicy", env, lr_controller="fixed", lr_controller_kwargs={**own, "l": 0.1}, **FAST)
    assert MADDPG("MlpPolicy", env, learning_rate=0.004, lr_controller="fixed", **FAST).lr_controller.critic_lr == 0.002
    MADDPG("MlpPolicy", env, lr_controller_kwargs={"l": 0.02}, **FAST).save(tmp_path / "own_l.zip")
    with pytest.raises(ValueError, match="set the rates themselves.*lr_controller_kwargs"):
        MADDPG.load(tmp_path / "own_l.zip", custom_objects={"learning_rate": 1e-4})
    MADDPG("MlpPolicy", env, lr_controller=FixedLR(0.01, 0.01), **FAST).save(tmp_path / "instance.zip")
    with pytest.raises(ValueError, match="as an instance.*custom_objects=\\{'lr_controller'"):
        MADDPG.load(tmp_path / "instance.zip", custom_objects={"learning_rate": 1e-4})
    given = FixedLR(0.003, 0.004)
    assert MADDPG.load(tmp_path / "instance.zip", custom_objects={"lr_controller": given}).lr_controller is given
    # Another alias, and the saved kwargs are the first alias's own: asked for its own, not handed them.
    MADDPG("MlpPolicy", env, lr_controller_kwargs={"m": 5.0}, **FAST).save(tmp_path / "m.zip")
    with pytest.raises(ValueError, match="are 'adama''s: give 'fixed''s too"):
        MADDPG.load(tmp_path / "m.zip", custom_objects={"lr_controller": "fixed"})
    switched = MADDPG.load(tmp_path / "m.zip", custom_objects={"lr_controller": "fixed", "lr_controller_kwargs": None})
    assert isinstance(switched.lr_controller, FixedLR)


@pytest.mark.parametrize("activation_fn", [th.nn.Hardsigmoid, th.nn.Hardshrink, th.nn.Softshrink, th.nn.RReLU])
def test_order_2_with_other_piecewise_linear_activations_trains_as_order_1(activation_fn):
    # Their action Hessian is zero, as ReLU's: said, and skipped (Hardsigmoid's has no double backward in torch).
    kwargs = dict(policy_kwargs=dict(activation_fn=activation_fn, net_arch=[16]), seed=0, **FAST)
    with pytest.warns(UserWarning, match="order 2 equals order 1"):
        second = MADDPG("MlpPolicy", make_toy_env(), lr_controller_kwargs=dict(order=2), **kwargs)
    second.learn(300)
    first = MADDPG("MlpPolicy", make_toy_env(), **kwargs)
    first.learn(300)
    assert second.policy.critic_is_piecewise_linear and second.lr_controller.n_updates > 0
    assert th.equal(flat_params(second.policy), flat_params(first.policy))


@pytest.mark.parametrize("lr_controller", ["fixed", "adama"])
def test_resume_equals_straight(tmp_path, lr_controller):
    kwargs = dict(lr_controller=lr_controller, seed=3, **FAST)
    straight = MADDPG("MlpPolicy", make_toy_env(), **kwargs)
    straight.learn(2000)
    straight.learn(2000, reset_num_timesteps=False)

    first = MADDPG("MlpPolicy", make_toy_env(), **kwargs)
    first.learn(2000)
    first.save(tmp_path / "model.zip")
    first.save_replay_buffer(tmp_path / "buffer.pkl")
    np.random.seed(12345)  # whatever happens to the global generators in between
    th.manual_seed(54321)
    resumed = MADDPG.load(tmp_path / "model.zip", env=first.get_env(), force_reset=False)
    resumed.load_replay_buffer(tmp_path / "buffer.pkl")
    resumed.learn(2000, reset_num_timesteps=False)

    assert resumed.num_timesteps == straight.num_timesteps == 4000
    assert resumed._n_updates == straight._n_updates
    assert th.equal(flat_params(resumed.policy), flat_params(straight.policy))
    assert resumed.lr_controller.critic_lr == straight.lr_controller.critic_lr


def test_seeded_runs_are_identical():
    runs = []
    for _ in range(2):
        model = MADDPG("MlpPolicy", make_toy_env(), seed=7, **FAST)
        model.learn(600)
        runs.append(flat_params(model.policy))
    assert th.equal(runs[0], runs[1])


def test_several_envs_update_once_per_finished_episode():
    horizon = 10
    venv = DummyVecEnv([lambda: make_toy_env(horizon=horizon)] * 2)
    model = MADDPG("MlpPolicy", venv, seed=0, **{**FAST, "learning_starts": 0})
    model.learn(400)
    episodes = model.num_timesteps // horizon
    assert model._n_updates == pytest.approx(episodes, abs=2)
    assert model.replay_buffer.size() * 2 == model.num_timesteps


def test_single_agent_gymnasium_env_trains_as_ddpg():
    model = MADDPG("MlpPolicy", gym.make("Pendulum-v1"), seed=0, **{**FAST, "learning_starts": 200})
    assert len(model.policy.actors) == 1
    model.learn(400)
    assert model._n_updates >= 1


def test_callbacks_and_tensorboard_keys(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    class Count(BaseCallback):
        calls = 0

        def _on_step(self) -> bool:
            Count.calls += 1
            return True

    class Rates(BaseCallback):
        """The controller's rates as each rollout starts: those of the train() call before it."""

        after_train: list[tuple[int, dict[str, float]]] = []

        def _on_rollout_start(self) -> None:
            controller, agents = self.model.lr_controller, self.model.policy.agent_layout["agents"]
            rates = {"critic": controller.critic_lr, "actor_norm": float(np.linalg.norm(controller.actor_lrs))}
            rates |= {f"actor/{agent}": lr for agent, lr in zip(agents, controller.actor_lrs)}
            Rates.after_train.append((self.num_timesteps, rates))

        def _on_step(self) -> bool:
            return True

    model = MADDPG(
        "MlpPolicy", make_toy_env(), seed=0, tensorboard_log=str(tmp_path), lr_controller="adama",
        lr_controller_kwargs=dict(l=0.03, m=1.0), **FAST,
    )  # fmt: skip
    model.learn(400, callback=[Count(), Rates()], log_interval=1, progress_bar=True)
    assert Count.calls == 400
    run_dir = next(tmp_path.iterdir())
    events = EventAccumulator(str(run_dir))
    events.Reload()
    tags = set(events.Tags()["scalars"])
    assert {"train/critic_loss", "train/actor_loss", "rollout/ep_rew_mean", "rollout/exploration_rate"} <= tags
    # The learning rates are visible without LearningRateLogger, as SB3 logs train/learning_rate: a dump within a
    # rollout writes the rates of the train() call before that rollout.
    critic = events.Scalars("train/learning_rate/critic")
    assert len({point.value for point in critic}) > 1, "the rates adapt over the run"
    for name in Rates.after_train[-1][1]:
        for point in events.Scalars(f"train/learning_rate/{name}"):
            expected = [rates[name] for start, rates in Rates.after_train if start < point.step][-1]
            assert point.value == pytest.approx(expected, rel=1e-6), (name, point.step)


@pytest.mark.parametrize("algo", [MADDPG, DOP])
def test_no_env_is_refused_saying_what_to_give_and_load_still_needs_none(algo, tmp_path):
    # SB3 itself fails on a missing observation_space attribute.
    with pytest.raises(ValueError, match=rf"needs an env .*{algo.__name__}\.load"):
        algo("MlpPolicy", None)
    env = make_toy_env(append_state=algo is DOP)
    algo("MlpPolicy", env, **FAST).save(tmp_path / "model.zip")
    loaded = algo.load(tmp_path / "model.zip")  # no env: SB3's load builds the model without one
    assert loaded.get_env() is None and loaded.predict(env.observation_space.sample())[0] in env.action_space


@pytest.mark.parametrize(
    "name, value",
    [
        ("batch_size", 0), ("batch_size", -5), ("batch_size", 8.5), ("buffer_size", 0), ("learning_starts", -1),
        ("learning_starts", "100"), ("gradient_steps", 1.5), ("gamma", "abc"), ("gamma", 1.5), ("tau", -0.1),
        ("tau", 2.0), ("learning_rate", "0.01"),
    ],
)  # fmt: skip
def test_sizes_and_rates_sb3_leaves_unchecked_are_refused_at_construction(name, value):
    # Unchecked, batch_size=0 trains on NaN losses and gamma="abc" fails only at the first gradient step.
    with pytest.raises(ValueError, match=name):
        MADDPG("MlpPolicy", make_toy_env(), **{name: value})
    with pytest.raises(ValueError, match=name):
        DOP("MlpPolicy", make_toy_env(append_state=True), **{name: value})


def test_whole_numbers_written_as_floats_are_counts_and_the_edges_sb3_accepts_still_are():
    # YAML's 1e4 and --hyperparams learning_starts=1e4 (literal_eval) are floats.
    model = MADDPG("MlpPolicy", make_toy_env(), learning_starts=1e4, buffer_size=np.float64(5e3), batch_size=32.0)
    assert (model.learning_starts, model.buffer_size, model.batch_size) == (10_000, 5_000, 32)
    assert all(type(value) is int for value in (model.learning_starts, model.buffer_size, model.batch_size))
    for kwargs in (dict(gradient_steps=0), dict(gradient_steps=-1), dict(tau=0.0), dict(tau=1.0), dict(gamma=1.0)):
        MADDPG("MlpPolicy", make_toy_env(), **kwargs)


def test_an_observation_wrapper_outside_the_joint_wrapper_is_refused_not_half_read():
    # VecFrameStack doubles the observation while the agent layout (read from the inner wrapper) describes one
    # frame: the networks would read only the oldest frame.
    stacked = VecFrameStack(DummyVecEnv([make_toy_env]), n_stack=2)
    with pytest.raises(ValueError, match=r"leaves observation entries \[\[8, 16\]\] of 16 unread"):
        MADDPG("MlpPolicy", stacked)
    MADDPG("MlpPolicy", DummyVecEnv([make_toy_env]))  # the same env without the stacking is fine


def test_a_constant_schedule_is_its_number_and_other_schedules_are_refused(tmp_path):
    # rl-zoo wraps every learning_rate of a config in a schedule, a number in SB3's ConstantSchedule.
    constant = pytest.importorskip("stable_baselines3.common.utils").ConstantSchedule
    model = MADDPG("MlpPolicy", make_toy_env(), learning_rate=constant(0.004), lr_controller="adama")
    assert model.learning_rate == 0.004 and model.lr_controller.l == 0.004
    fixed = MADDPG("MlpPolicy", make_toy_env(), learning_rate=constant(0.004), lr_controller="fixed")
    assert fixed.lr_controller.critic_lr == fixed.lr_controller.fixed_actor_lr_norm == 0.002
    model.save(tmp_path / "model")
    assert MADDPG.load(tmp_path / "model").lr_controller.l == 0.004
    # rl-zoo's --trained-agent loads with the config's hyperparameters, learning_rate wrapped as well.
    assert MADDPG.load(tmp_path / "model", learning_rate=constant(0.006)).lr_controller.l == 0.006
    assert MADDPG.load(tmp_path / "model", custom_objects={"learning_rate": constant(0.0)}).lr_controller.l == 0.004
    with pytest.raises(ValueError, match="not from a schedule: give a number"):
        MADDPG("MlpPolicy", make_toy_env(), learning_rate=lambda progress: 1e-3 * progress)


def test_bad_arguments_raise_clear_errors():
    env = make_toy_env()
    with pytest.raises(ValueError, match="not from a schedule: give a number"):
        MADDPG("MlpPolicy", env, learning_rate=lambda progress: 1e-3)
    with pytest.raises(ValueError, match="learning_rate"):
        MADDPG("MlpPolicy", env, learning_rate=-1.0)
    with pytest.raises(ValueError, match="target_update_interval"):
        MADDPG("MlpPolicy", env, target_update_interval=0)
    with pytest.raises(ValueError, match="lr"):
        MADDPG("MlpPolicy", env, policy_kwargs=dict(optimizer_kwargs=dict(lr=0.1)))
    with pytest.raises(ValueError, match="maximize=True would make the critic ascend"):
        MADDPG("MlpPolicy", env, policy_kwargs=dict(optimizer_kwargs=dict(maximize=True)))
    # SB3's features-extractor arguments are named with what to do, for MADDPG and DOP alike.
    for algo in (MADDPG, DOP):
        with pytest.raises(ValueError, match="no features extractor"):
            algo("MlpPolicy", env, policy_kwargs=dict(features_extractor_kwargs=dict(features_dim=8)))
    # An optimizer whose update AdaMa cannot follow is said when the model is built, not at its first update.
    nadam = dict(optimizer_class=th.optim.NAdam)
    with pytest.raises(ValueError, match="does not know the update of NAdam"):
        MADDPG("MlpPolicy", env, policy_kwargs=nadam)
    MADDPG("MlpPolicy", env, policy_kwargs=nadam, lr_controller_kwargs=dict(direction="gradient"))  # along gradients
    MADDPG("MlpPolicy", env, policy_kwargs=nadam, lr_controller="fixed")  # no contribution measured
    with pytest.raises(ValueError, match=r"\['m'\] are not arguments of lr_controller='fixed'.*critic_lr"):
        MADDPG("MlpPolicy", env, lr_controller="fixed", lr_controller_kwargs=dict(m=5.0))
    with pytest.raises(ValueError, match="reads beyond the observation"):
        MADDPG("MlpPolicy", env, policy_kwargs=dict(agent_layout=make_toy_env(n_agents=3).agent_layout))
    layout = env.agent_layout
    # A layout given on purpose may leave entries unread (here: both actors and the critic read the first agent's).
    unread = dict(layout, obs_slices=[[0, 4], [0, 4]], critic_obs_slice=[0, 4])
    MADDPG("MlpPolicy", env, policy_kwargs=dict(agent_layout=unread))
    with pytest.raises(ValueError, match="action slices"):
        MADDPG("MlpPolicy", env, policy_kwargs=dict(agent_layout=dict(layout, action_slices=[[0, 1], [1, 2]])))
    with pytest.raises(ValueError, match="action_shapes"):
        MADDPG("MlpPolicy", env, policy_kwargs=dict(agent_layout=dict(layout, action_shapes=[[2, 2], [2]])))
    # Agents may share observation entries (overlapping slices), as long as every entry is read.
    MADDPG("MlpPolicy", env, policy_kwargs=dict(agent_layout=dict(layout, obs_slices=[[0, 6], [2, 8]])))


def test_one_controller_instance_is_not_shared_by_two_models():
    from sb3_adama import AdaMa

    controller = AdaMa(l=0.02, m=5.0)
    MADDPG("MlpPolicy", make_toy_env(), lr_controller=controller, learning_starts=20, batch_size=8)
    with pytest.raises(ValueError, match="already in use by another model"):
        MADDPG("MlpPolicy", make_toy_env(), lr_controller=controller, learning_starts=20, batch_size=8)


def test_a_controller_of_the_users_own_that_hands_out_a_bad_rate_stops_training_with_its_name():
    from sb3_adama.common.lr_controllers import LRController

    class Flipping(LRController):
        """Fine at first, then a negative actor rate (descent turned into ascent) or a NaN critic rate."""

        def __init__(self, bad: str) -> None:
            super().__init__()
            self.bad = bad

        def _initial_rates(self) -> None:
            self.critic_lr, self.actor_lrs = 1e-3, np.full(self.n_agents, 1e-3)

        def _update(self, critic_contribution, actor_contributions) -> None:
            if self.bad == "negative":
                self.actor_lrs = -self.actor_lrs
            elif self.bad == "nan":
                self.critic_lr = float("nan")
            elif self.bad == "short":  # one rate for two agents: the other would keep the optimizer's first rate
                self.actor_lrs = self.actor_lrs[:1]
            elif self.bad == "long":
                self.actor_lrs = np.full(self.n_agents + 1, 1e-3)
            elif self.bad == "matrix":
                self.actor_lrs = np.full((self.n_agents, 1), 1e-3)
            else:
                self.critic_lr = [1e-3]

    for bad in ("negative", "nan"):
        model = MADDPG("MlpPolicy", make_toy_env(), lr_controller=Flipping(bad), learning_starts=20, batch_size=8)
        with pytest.raises(ValueError, match="Flipping gave the rates .* must be finite and >= 0"):
            model.learn(60)
    for bad in ("short", "long", "matrix", "critic list"):
        model = MADDPG("MlpPolicy", make_toy_env(), lr_controller=Flipping(bad), learning_starts=20, batch_size=8)
        with pytest.raises(ValueError, match=r"Flipping gave l_c = .* l_c must be one number and l_a one number per "
                                             r"agent, shape \(2,\)"):  # fmt: skip
            model.learn(60)


def test_a_critic_that_diverges_is_said_once():
    # Rewards of 1e30 and plain SGD: the TD loss overflows within a few updates.
    from toy_envs import ToyTeamEnv

    from sb3_adama import JointActionWrapper

    class Huge(ToyTeamEnv):
        def step(self, actions):
            obs, rewards, terminations, truncations, infos = super().step(actions)
            return obs, {agent: 1e30 for agent in rewards}, terminations, truncations, infos

    model = MADDPG("MlpPolicy", JointActionWrapper(Huge()), lr_controller="fixed", learning_starts=20, batch_size=8,
                   policy_kwargs=dict(optimizer_class=th.optim.SGD))  # fmt: skip
    with pytest.warns(RuntimeWarning, match="training has diverged") as caught:
        model.learn(200)
    assert sum("diverged" in str(w.message) for w in caught) == 1
    assert np.isfinite(model.lr_controller.critic_lr)


def test_action_noise_sized_for_another_env_is_refused_at_construction():
    from stable_baselines3.common.noise import NormalActionNoise

    env = make_toy_env(n_agents=2)  # a joint action of 4
    with pytest.raises(ValueError, match=r"has 8 entries, the env's joint action 4.*np.zeros\(4\)"):
        MADDPG("MlpPolicy", env, action_noise=NormalActionNoise(np.zeros(8), 0.1 * np.ones(8)), **FAST)
    for size in (1, 4):  # one value for every entry, or one per entry
        noise = NormalActionNoise(np.zeros(size), 0.1 * np.ones(size))
        MADDPG("MlpPolicy", make_toy_env(n_agents=2), action_noise=noise, **FAST).learn(150)


@pytest.mark.parametrize(
    ("net_arch", "name"),
    [("big", "net_arch"), ([0], "net_arch"), ([64, "a"], "net_arch"), ([64.0], "net_arch"),
     (dict(pi="x", qf=[8]), r"net_arch\['pi'\]"), (dict(pi=[8], qf=[True]), r"net_arch\['qf'\]")],
)  # fmt: skip
def test_bad_net_arch_is_refused_with_its_form(net_arch, name):
    with pytest.raises(ValueError, match=rf"{name} must be a list of hidden layer sizes.*\[256, 256\]"):
        MADDPG("MlpPolicy", make_toy_env(), policy_kwargs=dict(net_arch=net_arch), **FAST)


@pytest.mark.parametrize("activation_fn", ["relu", "nn.ReLU", th.relu, nn.ReLU()])
def test_an_activation_that_is_not_a_module_class_is_refused_with_its_form(activation_fn):
    with pytest.raises(ValueError, match="activation_fn must be a torch.nn.Module class such as torch.nn.ReLU"):
        MADDPG("MlpPolicy", make_toy_env(), policy_kwargs=dict(activation_fn=activation_fn), **FAST)
    MADDPG("MlpPolicy", make_toy_env(), policy_kwargs=dict(activation_fn=nn.Tanh), **FAST)


def test_load_of_a_file_that_is_no_model_of_the_package_says_what_it_is(tmp_path):
    import zipfile

    from stable_baselines3 import TD3

    with zipfile.ZipFile(tmp_path / "notes.zip", "w") as archive:
        archive.writestr("notes.txt", "not a model")
    with pytest.raises(ValueError, match="notes.zip is a zip file but not a saved model.*MADDPG.save"):
        MADDPG.load(tmp_path / "notes.zip")
    TD3("MlpPolicy", "Pendulum-v1", buffer_size=100).save(tmp_path / "td3")
    with pytest.raises(ValueError, match="td3 holds a model of stable_baselines3.s TD3.*TD3.load"):
        MADDPG.load(tmp_path / "td3")
    from stable_baselines3 import PPO

    PPO("MlpPolicy", "Pendulum-v1", n_steps=64, batch_size=64).save(tmp_path / "ppo")  # a policy from common/
    with pytest.raises(ValueError, match="ppo holds a model of another stable_baselines3 algorithm"):
        MADDPG.load(tmp_path / "ppo")
    MADDPG("MlpPolicy", make_toy_env(), **FAST).save(tmp_path / "maddpg")
    assert isinstance(MADDPG.load(tmp_path / "maddpg"), MADDPG)


def test_net_arch_forms_build_those_layers():
    for net_arch, actor, critic in (([], [], []), ((16, 8), [16, 8], [16, 8]), (dict(pi=[4], qf=[6, 6]), [4], [6, 6])):
        model = MADDPG("MlpPolicy", make_toy_env(), policy_kwargs=dict(net_arch=net_arch), **FAST)
        hidden = [layer.out_features for layer in model.actors[0].modules() if isinstance(layer, th.nn.Linear)][:-1]
        assert hidden == actor
        critic_layers = [m for m in model.critic.modules() if isinstance(m, th.nn.Linear)]
        assert [layer.out_features for layer in critic_layers][:-1] == critic


def test_a_controller_of_the_users_own_with_an_unknown_order_or_direction_is_refused_when_the_model_is_built():
    from sb3_adama.common.lr_controllers import FixedLR

    for attribute, value in (("order", 3), ("order", "2"), ("direction", "bar")):
        controller = FixedLR(1e-3, 1e-3)
        setattr(controller, attribute, value)
        with pytest.raises(ValueError, match=f"FixedLR.{attribute} must be one of"):
            MADDPG("MlpPolicy", make_toy_env(), lr_controller=controller, **FAST)


@pytest.mark.parametrize("n_steps", [0, 2.5, True])
def test_bad_n_steps_is_refused(n_steps):
    with pytest.raises(ValueError, match="n_steps must be an integer >= 1"):
        MADDPG("MlpPolicy", make_toy_env(), n_steps=n_steps, **FAST)


@pytest.mark.parametrize("optimizer_class", [th.optim.LBFGS, "Adam", th.nn.Linear])
def test_an_optimizer_class_the_update_cannot_step_is_refused(optimizer_class):
    with pytest.raises(ValueError, match="optimizer_class must be a torch optimizer that steps without a closure"):
        MADDPG("MlpPolicy", make_toy_env(), policy_kwargs=dict(optimizer_class=optimizer_class), **FAST)


class _PlainEnv(gym.Env):
    """A one-agent Gymnasium env of given spaces, episodes of ``horizon`` steps (random observations, reward 0)."""

    def __init__(self, observation_space, action_space, horizon=10):
        self.observation_space, self.action_space, self.horizon = observation_space, action_space, horizon
        self.received = []

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return self.observation_space.sample(), {}

    def step(self, action):
        self.received.append(np.asarray(action))
        self.t += 1
        return self.observation_space.sample(), 0.0, False, self.t >= self.horizon, {}


def test_a_plain_env_with_float64_observations_trains_and_predicts_as_sb3_reads_a_box():
    # Gymnasium's MuJoCo envs (Hopper-v5, Ant-v5) observe float64: the networks read them as float32.
    env = _PlainEnv(gym.spaces.Box(-1, 1, (3,), np.float64), gym.spaces.Box(0.0, 5.0, (2,), np.float32))
    model = MADDPG("MlpPolicy", env, seed=0, **{**FAST, "learning_starts": 20, "batch_size": 8})
    model.learn(60)
    assert model._n_updates >= 1 and np.all(np.isfinite(model.policy.parameters_to_vector()))
    action, _ = model.predict(env.observation_space.sample(), deterministic=True)
    assert action.shape == (2,) and np.all((action >= 0.0) & (action <= 5.0))


@pytest.mark.parametrize(
    "observation_space, action_space, message",
    [
        (gym.spaces.Box(-1, 1, (2, 3)), gym.spaces.Box(-1, 1, (2,)), "one flat Box observation.*FlattenObservation"),
        (gym.spaces.Dict({"a": gym.spaces.Box(-1, 1, (2,))}), gym.spaces.Box(-1, 1, (2,)), "FlattenObservation"),
        (gym.spaces.Box(-1, 1, (3,)), gym.spaces.Discrete(3), "continuous Box actions"),
        (gym.spaces.Box(-1, 1, (3,)), gym.spaces.Box(-1, 1, (2, 2)), "one flat Box action.*Reshape"),
        (gym.spaces.Box(-1, 1, (3,)), gym.spaces.Box(-1, 1, ()), "one flat Box action"),
        (gym.spaces.Box(-1, 1, (3,)), gym.spaces.Box(-3, 3, (2,), np.int64), "dtype int64.*float Box"),
        (gym.spaces.Box(-1, 1, (3,)), gym.spaces.Box(-3.4e38, 3.4e38, (2,)), "not finite in float32"),
        # SB3 puts an image channel-first before the check: the refusal names the space as the env declares it.
        (gym.spaces.Box(0, 255, (8, 8, 3), np.uint8), gym.spaces.Box(-1, 1, (2,)), r"Box\(0, 255, \(8, 8, 3\)"),
    ],
    ids=["2d-observation", "dict-observation", "discrete-action", "2d-action", "scalar-action", "int-action",
         "huge-bounds", "image"],  # fmt: skip
)
def test_plain_env_spaces_the_networks_cannot_read_are_refused(observation_space, action_space, message):
    with pytest.raises(ValueError, match=message):
        MADDPG("MlpPolicy", _PlainEnv(observation_space, action_space))


@pytest.mark.parametrize("cls", [MADDPG, DOP])
def test_a_policy_name_the_algorithm_lacks_is_refused_with_the_ones_it_has(cls):
    with pytest.raises(ValueError, match=r"'CnnPolicy' unknown: \w+ has \['MlpPolicy'\].*one flat vector"):
        cls("CnnPolicy", make_toy_env())


def test_learn_stops_at_its_budget_inside_an_episode_and_the_next_call_goes_on():
    # SB3 with train_freq in episodes runs on to the episode's end (for ever, where episodes never end).
    env = _PlainEnv(gym.spaces.Box(-1, 1, (3,)), gym.spaces.Box(-1, 1, (2,)), horizon=50)
    model = MADDPG("MlpPolicy", env, seed=0, **{**FAST, "learning_starts": 5, "batch_size": 8})
    model.learn(20)
    assert model.num_timesteps == 20 and model._n_updates == 0  # no episode has finished: no update yet
    model.learn(30, reset_num_timesteps=False)
    assert model.num_timesteps == 50 and model._n_updates == 1  # the episode finished: its update


class _RolloutCounter(BaseCallback):
    def __init__(self):
        super().__init__()
        self.starts = self.ends = self.steps = 0

    def _on_rollout_start(self):
        self.starts += 1

    def _on_rollout_end(self):
        self.ends += 1

    def _on_step(self):
        self.steps += 1
        return True


def test_episodes_short_of_train_freq_are_carried_and_rollout_callbacks_fire_once_per_rollout():
    # 3 envs finish 3 episodes at once; train_freq=(2, "episode"): 3 updates per 2 rounds, not round(1.5) = 2 per round.
    horizon = 10
    venv = DummyVecEnv([lambda: make_toy_env(horizon=horizon)] * 3)
    model = MADDPG("MlpPolicy", venv, seed=0, train_freq=(2, "episode"), **{**FAST, "learning_starts": 0})
    counter = _RolloutCounter()
    model.learn(10 * 3 * horizon, callback=counter)
    assert model._n_updates == 30 // 2  # 30 episodes
    assert counter.steps == 10 * horizon and counter.starts == counter.ends == 10  # one rollout per round


def test_a_learn_cut_short_leaves_no_learning_rate_trace_growing():
    from sb3_adama import LearningRateLogger

    class Boom(BaseCallback):
        def _on_step(self):
            if self.num_timesteps == 150:
                raise RuntimeError("stop")
            return True

    model = MADDPG("MlpPolicy", make_toy_env(), seed=0, train_freq=1, **FAST)
    with pytest.raises(RuntimeError, match="stop"):
        model.learn(300, callback=[LearningRateLogger(), Boom()])
    assert model.controller_trace is None
    model.learn(100)
    assert model.controller_trace is None


def test_an_env_of_other_action_bounds_and_a_new_env_without_a_reset_say_what_to_do(tmp_path):
    from gymnasium import spaces

    class Narrow(gym.ActionWrapper):  # Pendulum's sizes, other bounds
        def __init__(self, env):
            super().__init__(env)
            self.action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)

        def action(self, action):
            return action

    model = MADDPG("MlpPolicy", "Pendulum-v1", **FAST)
    model.save(tmp_path / "model.zip")
    narrow = Narrow(gym.make("Pendulum-v1"))
    calls = {"set_env": lambda: model.set_env(narrow), "load": lambda: MADDPG.load(tmp_path / "model.zip", env=narrow)}
    for name, call in calls.items():
        with pytest.raises(ValueError, match=rf"the env given to {name} has the model's action sizes but other bounds"):
            call()
    # Loaded onto a new env with force_reset=False: SB3's Monitor refuses the first step, and the fix is said.
    resumed = MADDPG.load(tmp_path / "model.zip", env=gym.make("Pendulum-v1"), force_reset=False)
    model.learn(10)
    resumed._last_obs = model._last_obs  # as a model saved mid-training has it
    with pytest.raises(RuntimeError, match=r"needs reset: .*env the model was trained with \(model.get_env\(\)\)"):
        resumed.learn(10, reset_num_timesteps=False)


@pytest.mark.parametrize("algo", [MADDPG, DOP])
def test_agents_whose_names_sb3s_table_would_cut_alike_log_their_rates_without_failing(algo, tmp_path):
    # SB3's stdout table cuts keys to 36 characters and refuses two that cut alike: per-agent rates go to the other
    # outputs (here csv) only, with or without LearningRateLogger.
    from stable_baselines3.common.logger import configure
    from toy_envs import ToyTeamEnv

    from sb3_adama import JointActionWrapper, LearningRateLogger

    class LongNames(ToyTeamEnv):
        def __init__(self):
            super().__init__()
            self.possible_agents = ["walker_robot_left_leg_0", "walker_robot_left_leg_1"]

    model = algo("MlpPolicy", JointActionWrapper(LongNames(), append_state=algo is DOP), seed=0, **FAST)
    model.set_logger(configure(str(tmp_path), ["stdout", "csv"]))
    model.learn(300, callback=LearningRateLogger(), log_interval=1)
    header = (tmp_path / "progress.csv").read_text().splitlines()[0].split(",")
    for agent in ("walker_robot_left_leg_0", "walker_robot_left_leg_1"):
        assert {f"train/learning_rate/actor/{agent}", f"lr/actor/{agent}", f"lr/actor_direction/{agent}"} <= set(
            header
        )
