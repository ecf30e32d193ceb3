"""TD3's refinements as MADDPG options: twin critics, target policy smoothing, delayed actor updates."""

import numpy as np
import pytest
import torch as th
from toy_envs import make_toy_env

from sb3_adama import DOP, MADDPG, AdaMa
from sb3_adama.maddpg.policies import CriticEnsemble

OBS_SIZES, ACTION_SIZES = [3, 5], [2, 1]


def make(algo=MADDPG, n_critics=2, **kwargs):
    env = make_toy_env(n_agents=2, obs_sizes=OBS_SIZES, action_sizes=ACTION_SIZES)
    return algo(
        "MlpPolicy", env, seed=0, learning_starts=50, batch_size=32, buffer_size=2_000,
        policy_kwargs=dict(net_arch=[16, 16], n_critics=n_critics), **kwargs,
    )  # fmt: skip


def batch(model, size=32, seed=0):
    gen = th.Generator().manual_seed(seed)
    obs = th.randn(size, sum(OBS_SIZES), generator=gen)
    return obs, th.randn(size, 1, generator=gen), th.zeros(size, 1)


def test_the_td_target_takes_the_least_of_the_target_critics():
    model = make(n_critics=2)
    assert isinstance(model.critic, CriticEnsemble) and len(model.critic.critics) == 2
    obs, rewards, dones = batch(model)
    with th.no_grad():
        model.policy.critic_target.critics[1].q_net[-1].bias.add_(-5.0)  # the second target critic is lower
        actions = model.policy.target_action(obs)
        q1, q2 = (q(obs, actions) for q in model.policy.critic_target.critics)
    expected = rewards + model.gamma * th.minimum(q1, q2)
    assert th.equal(model._td_target(obs, rewards, dones, model.gamma), expected)
    assert th.equal(q2, th.minimum(q1, q2))  # the shift made the second the least everywhere
    # The actors ascend the first critic: critic(obs, a) is Q_1.
    assert th.equal(model.critic(obs, actions), model.critic.critics[0](obs, actions))


def test_target_policy_smoothing_adds_clipped_noise_and_stays_in_bounds():
    model = make(n_critics=1, target_policy_noise=10.0, target_noise_clip=0.3)
    obs, rewards, dones = batch(model)
    with th.no_grad():
        plain = model.policy.target_action(obs)
    seen = []
    original = model.policy.critic_target.forward

    def record(o, a):
        seen.append(a.clone())
        return original(o, a)

    model.policy.critic_target.forward = record
    model._td_target(obs, rewards, dones, model.gamma)
    (smoothed,) = seen
    shift = smoothed - plain
    assert th.all(shift.abs() <= 0.3 + 1e-6) and th.any(shift.abs() > 0.29)  # clipped at the noise clip
    assert th.all(smoothed.abs() <= 1.0)  # and kept within the action bounds
    assert not th.equal(smoothed, plain)


def test_delayed_actor_updates_leave_the_actors_controller_and_targets_until_their_step():
    model = make(n_critics=2, policy_delay=2, tau=0.5, target_update_interval=1)
    model.learn(60)  # past learning_starts: the buffer holds transitions

    def snapshot():
        return [th.cat([p.detach().flatten().clone() for p in module.parameters()]) for module in (
            model.actors, model.critic, model.policy.actors_target, model.policy.critic_target)]  # fmt: skip

    model._n_updates = 0
    before, rates = snapshot(), (model.lr_controller.critic_lr, model.lr_controller.actor_lr_norm)
    model.train(gradient_steps=1, batch_size=32)  # update 1: the critics only
    after = snapshot()
    assert th.equal(after[0], before[0]) and not th.equal(after[1], before[1])
    assert th.equal(after[2], before[2]) and th.equal(after[3], before[3])
    assert (model.lr_controller.critic_lr, model.lr_controller.actor_lr_norm) == rates
    model.train(gradient_steps=1, batch_size=32)  # update 2: actors, controller and targets too
    final = snapshot()
    assert all(not th.equal(x, y) for x, y in zip(final, after))


def test_the_critic_contribution_with_twin_critics_is_eq_2_on_the_first():
    # c = |<p_c, dJ/dphi>| with phi both critics' parameters: J reads only Q_1, so dJ/dphi_2 = 0 and c is the
    # first critic's term. Checked against a finite difference of J along the critic step, in float64.
    env = make_toy_env(n_agents=2, obs_sizes=OBS_SIZES, action_sizes=ACTION_SIZES)
    model = MADDPG(
        "MlpPolicy", env, seed=0, lr_controller=AdaMa(l=0.01, m=1.0),
        policy_kwargs=dict(net_arch=[16, 16], n_critics=2, activation_fn=th.nn.Tanh, optimizer_class=th.optim.SGD),
    )  # fmt: skip
    model.policy.double()
    gen = th.Generator().manual_seed(3)
    obs = th.randn(16, sum(OBS_SIZES), generator=gen, dtype=th.float64)
    params = list(model.critic.parameters())
    critic_grads = [th.randn(p.shape, generator=gen, dtype=th.float64) for p in params]
    _, _, c, _ = model._actor_gradients_and_contributions(obs, critic_grads)

    def objective():
        with th.no_grad():
            return model.critic(obs, model.policy(obs)).mean().item()

    h = 1e-6
    j0 = objective()
    with th.no_grad():
        for p, g in zip(params, critic_grads):
            p.sub_(h * g)  # SGD's critic step direction, the descent of the TD loss
    derivative = (objective() - j0) / h
    assert c == pytest.approx(abs(derivative), rel=1e-4)
    assert np.isfinite(c) and c > 0


@pytest.mark.parametrize("algo", [MADDPG, DOP])
def test_td3_options_train_save_and_load(algo, tmp_path):
    model = make(algo, n_critics=2, policy_delay=2, target_policy_noise=0.2)
    model.learn(300)
    rates = np.array([model.lr_controller.critic_lr, *model.lr_controller.actor_lrs])
    assert np.all(np.isfinite(rates)) and np.all(rates > 0)
    assert all(th.isfinite(p).all() for p in model.policy.parameters())
    model.save(tmp_path / "model.zip")
    loaded = algo.load(tmp_path / "model.zip", device="cpu")
    assert (loaded.policy_delay, loaded.target_policy_noise, loaded.policy.n_critics) == (2, 0.2, 2)
    obs = np.random.default_rng(0).normal(size=(4, sum(OBS_SIZES))).astype(np.float32)
    np.testing.assert_array_equal(loaded.predict(obs)[0], model.predict(obs)[0])
    for a, b in zip(loaded.critic.parameters(), model.critic.parameters()):
        assert th.equal(a, b)


def test_a_state_dict_from_before_the_critics_were_named_critics_still_loads():
    model, other = make(), make()
    model.learn(100)  # other keeps its initial parameters
    old_names = {key.replace(".critics.", ".q_nets."): value for key, value in model.policy.state_dict().items()}
    assert any(".q_nets." in key for key in old_names)
    other.policy.load_state_dict(old_names)  # strict: no key missing or unexpected
    for a, b in zip(other.critic.parameters(), model.critic.parameters()):
        assert th.equal(a, b)


def test_bad_td3_options_name_the_fix():
    for kwargs, message in (
        (dict(policy_delay=0), "policy_delay must be an integer >= 1"),
        (dict(policy_delay=1.5), "policy_delay must be an integer >= 1"),
        (dict(target_policy_noise=-0.1), "target_policy_noise must be >= 0"),
        (dict(target_noise_clip=0.0), "target_noise_clip must be > 0"),
    ):
        with pytest.raises(ValueError, match=message):
            make(n_critics=1, **kwargs)
    with pytest.raises(ValueError, match="n_critics must be an integer >= 1"):
        make(n_critics=0)
