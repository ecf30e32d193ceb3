import copy

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.buffers import ReplayBuffer
from toy_envs import make_toy_env

from sb3_adama import DOP, MADDPG, AdaMa, FixedLR
from sb3_adama.dop import DecomposedCritic, DOPPolicy
from sb3_adama.envs.layout import make_agent_layout
from sb3_adama.maddpg import MADDPGPolicy

FAST = dict(learning_starts=100, batch_size=32, exploration_episodes=20, buffer_size=10_000)
# Three agents of different sizes and a global state of 5 after their observations.
LAYOUT = make_agent_layout(["a", "b", "c"], obs_dims=[3, 6, 4], action_dims=[2, 1, 3], state_dim=5)
OBS_DIM, ACTION_DIM = 13 + 5, 6


def flat_params(module: th.nn.Module) -> th.Tensor:
    return th.cat([p.detach().flatten() for p in module.parameters()])


def random_critic(seed: int, activation_fn: type[th.nn.Module] = th.nn.ReLU) -> DecomposedCritic:
    th.manual_seed(seed)
    critic = DecomposedCritic(LAYOUT, [16, 16], [8], activation_fn)
    # Large weights of both signs, so that w(s) has negative entries the absolute value must fix.
    with th.no_grad():
        for param in critic.parameters():
            param.normal_(0.0, 2.0)
    return critic


@pytest.mark.parametrize("seed", range(5))
def test_weights_are_non_negative_and_q_tot_is_non_decreasing_in_each_utility(seed):
    critic = random_critic(seed)
    obs, actions = th.randn(64, OBS_DIM) * 3, th.rand(64, ACTION_DIM) * 2 - 1
    weights = critic.weights(obs)
    assert weights.shape == (64, 3)
    assert (weights >= 0).all()
    assert (critic.weight_net(obs[:, 13:]) < 0).any()  # the raw w(s) had negative entries

    values = critic.agent_values(obs, actions)
    q_tot = critic.mix(obs, values)
    # (D1): Q_tot = sum_i k_i(s) Q_i(o_i, a_i) + b(s), which is what the critic returns.
    th.testing.assert_close(q_tot, (weights * values).sum(1, keepdim=True) + critic.bias(obs))
    th.testing.assert_close(critic(obs, actions), q_tot)
    for i in range(3):
        raised = values.clone()
        raised[:, i] += th.rand(64) * 5
        assert (critic.mix(obs, raised) >= q_tot - 1e-5).all()
    # dQ_tot/dQ_i = k_i(s) >= 0.
    values.requires_grad_(True)
    (grad,) = th.autograd.grad(critic.mix(obs, values).sum(), values)
    th.testing.assert_close(grad, weights)


def test_each_utility_reads_only_its_agent_and_the_actor_gradient_is_weighted_by_k():
    critic = random_critic(0)
    obs, actions = th.randn(8, OBS_DIM), th.rand(8, ACTION_DIM) * 2 - 1
    values = critic.agent_values(obs, actions)
    # Change agent c's observation and action and the state: Q_a and Q_b stay, Q_c moves.
    obs2, actions2 = obs.clone(), actions.clone()
    obs2[:, 9:13] += 1.0
    obs2[:, 13:] += 1.0
    actions2[:, 3:6] = -actions2[:, 3:6]
    values2 = critic.agent_values(obs2, actions2)
    th.testing.assert_close(values2[:, :2], values[:, :2])
    assert not th.allclose(values2[:, 2], values[:, 2])

    # dQ_tot/da_i = k_i(s) dQ_i/da_i: actor i ascends its own utility, weighted by its credit.
    actions.requires_grad_(True)
    (dq_tot,) = th.autograd.grad(critic(obs, actions).sum(), actions)
    (dq_b,) = th.autograd.grad(critic.agent_values(obs, actions)[:, 1].sum(), actions)
    th.testing.assert_close(dq_tot[:, 2:3], critic.weights(obs)[:, 1:2] * dq_b[:, 2:3])


@pytest.mark.parametrize("activation_fn, piecewise_linear", [(th.nn.ReLU, True), (th.nn.Tanh, False)])
def test_piecewise_linear_flag_matches_the_action_hessian(activation_fn, piecewise_linear):
    env = make_toy_env(n_agents=2, obs_sizes=[3, 5], append_state=True)
    model = DOP("MlpPolicy", env, seed=0, policy_kwargs=dict(activation_fn=activation_fn), **FAST)
    assert model.policy.critic_is_piecewise_linear is piecewise_linear
    obs = th.randn(16, env.observation_space.shape[0])
    actions = (th.rand(16, env.action_space.shape[0]) * 2 - 1).requires_grad_(True)
    (grad,) = th.autograd.grad(model.critic(obs, actions).sum(), actions, create_graph=True)
    (hvp,) = th.autograd.grad(grad, actions, grad_outputs=th.randn_like(grad), allow_unused=True)
    hessian_is_zero = hvp is None or bool((hvp == 0).all())
    assert hessian_is_zero is piecewise_linear


class FixedBatchBuffer(ReplayBuffer):
    """Returns the same minibatch every time, so a test can redo the update by hand."""

    def sample(self, batch_size, env=None):
        if not hasattr(self, "fixed"):
            self.fixed = super().sample(batch_size, env)
        return self.fixed


def test_update_is_maddpgs_with_q_tot():
    """With SGD, phi moves by -l_c dδ/dφ of the TD loss of Q_tot and θ_i by +l_a_i dJ/dθ_i with J = mean Q_tot."""
    env = make_toy_env(n_agents=2, obs_sizes=[3, 5], action_sizes=[2, 1], append_state=True)
    model = DOP(
        "MlpPolicy",
        env,
        lr_controller=FixedLR(critic_lr=0.05, actor_lr_norm=0.08),
        replay_buffer_class=FixedBatchBuffer,
        policy_kwargs=dict(net_arch=[8], mixer_net_arch=[4], optimizer_class=th.optim.SGD),
        gamma=0.9,
        tau=0.5,
        target_update_interval=1,
        seed=1,
        **FAST,
    )
    model.learn(200)
    policy = model.policy
    before = copy.deepcopy(policy)
    batch = model.replay_buffer.sample(32)
    with th.no_grad():
        y = batch.rewards + (1 - batch.dones) * 0.9 * before.critic_target(
            batch.next_observations, before.target_action(batch.next_observations)
        )
    td_loss = ((before.critic(batch.observations, batch.actions) - y) ** 2).mean()
    critic_grads = th.autograd.grad(td_loss, list(before.critic.parameters()))
    objective = before.critic(batch.observations, before(batch.observations)).mean()
    actor_grads = [th.autograd.grad(objective, list(actor.parameters()), retain_graph=True) for actor in before.actors]

    model.train(gradient_steps=1, batch_size=32)

    for new, old, grad in zip(policy.critic.parameters(), before.critic.parameters(), critic_grads):
        th.testing.assert_close(new, old - 0.05 * grad)
    for actor_new, actor_old, grads in zip(policy.actors, before.actors, actor_grads):
        for new, old, grad in zip(actor_new.parameters(), actor_old.parameters(), grads):
            th.testing.assert_close(new, old + 0.08 / np.sqrt(2) * grad)


@pytest.mark.parametrize("order", [1, 2, "lookahead"])
def test_adama_contributions_apply_to_q_tot(order):
    env = make_toy_env(n_agents=3, obs_sizes=[3, 5, 4], append_state=True)
    model = DOP(
        "MlpPolicy",
        env,
        lr_controller=AdaMa(l=1e-2, m=1.0, order=order),
        policy_kwargs=dict(activation_fn=th.nn.Tanh, optimizer_class=th.optim.SGD),
        seed=0,
        **FAST,
    )
    model.learn(400)
    controller = model.lr_controller
    assert controller.n_updates > 0
    assert np.all(np.isfinite(controller.actor_contributions)) and np.isfinite(controller.critic_contribution)
    assert controller.critic_lr + controller.actor_lr_norm == pytest.approx(1e-2)
    assert th.isfinite(flat_params(model.policy)).all()


def test_save_load_round_trip(tmp_path):
    env = make_toy_env(n_agents=2, obs_sizes=[3, 5], action_sizes=[2, 1], append_state=True)
    model = DOP("MlpPolicy", env, seed=0, policy_kwargs=dict(mixer_net_arch=[16, 8]), **FAST)
    model.learn(300)
    model.save(tmp_path / "dop.zip")
    obs = np.stack([env.reset(seed=seed)[0] for seed in range(4)])
    actions, _ = model.predict(obs, deterministic=True)
    for loaded in (DOP.load(tmp_path / "dop.zip"), DOP.load(tmp_path / "dop.zip", env=env)):
        assert isinstance(loaded, DOP) and isinstance(loaded.policy, DOPPolicy)
        assert isinstance(loaded.policy.critic, DecomposedCritic)
        assert loaded.policy.mixer_net_arch == [16, 8]
        np.testing.assert_array_equal(loaded.predict(obs, deterministic=True)[0], actions)
        th.testing.assert_close(flat_params(loaded.policy), flat_params(model.policy))
        assert loaded.lr_controller.critic_lr == model.lr_controller.critic_lr
        np.testing.assert_array_equal(loaded.lr_controller.actor_lrs, model.lr_controller.actor_lrs)
    loaded.learn(100)  # and it trains on


def test_bad_inputs():
    env = make_toy_env(append_state=True)
    with pytest.raises(ValueError, match="decomposed critic"):
        DOP(MADDPGPolicy, env, **FAST)
    with pytest.raises(ValueError, match="mixer_net_arch must be a list"):
        DOP("MlpPolicy", env, policy_kwargs=dict(mixer_net_arch=64), **FAST)
    # MADDPG with DOP's policy is DOP's critic in MADDPG's loop: allowed, it is the same update.
    assert isinstance(MADDPG(DOPPolicy, env, **FAST).critic, DecomposedCritic)


def test_a_model_of_the_other_algorithm_is_named_at_load_and_dops_policy_arguments_in_maddpg(tmp_path):
    env = make_toy_env(append_state=True)
    MADDPG("MlpPolicy", env, **FAST).save(tmp_path / "maddpg")
    DOP("MlpPolicy", env, **FAST).save(tmp_path / "dop.zip")
    with pytest.raises(ValueError, match=r"maddpg holds a MADDPG model .*load it with MADDPG.load, not DOP.load"):
        DOP.load(tmp_path / "maddpg")  # SB3's name without .zip, as SB3 takes it
    with pytest.warns(UserWarning, match="holds DOP's policy .*DOP.load gives the DOP model"):
        loaded = MADDPG.load(tmp_path / "dop.zip")
    assert isinstance(loaded.critic, DecomposedCritic)  # MADDPG(DOPPolicy) is allowed: loaded, and said
    with pytest.raises(ValueError, match=r"mixer_net_arch \(DOP's mixing networks: use DOP\)"):
        MADDPG("MlpPolicy", env, policy_kwargs=dict(mixer_net_arch=[8]), **FAST)
    with pytest.raises(ValueError, match=r"net_arc \(did you mean net_arch\?\): not an argument of DOP's policy"):
        DOP("MlpPolicy", env, policy_kwargs=dict(net_arc=[8]), **FAST)
