"""AdaMa's contributions against finite differences, on small float64 networks."""

import numpy as np
import pytest
import torch as th
from toy_envs import make_toy_env

from sb3_adama import MADDPG, AdaMa

OBS_SIZES, ACTION_SIZES = [3, 5, 4], [2, 1, 3]
BATCH = 16
H = 1e-5


def make_model(
    order=1, direction="optimizer", optimizer=th.optim.SGD, activation=th.nn.Tanh, warm_steps=0, layer_norm=False
):
    env = make_toy_env(n_agents=3, obs_sizes=OBS_SIZES, action_sizes=ACTION_SIZES)
    model = MADDPG(
        "MlpPolicy",
        env,
        lr_controller=AdaMa(l=0.01, m=1.0, order=order, direction=direction),
        policy_kwargs=dict(
            net_arch=[16, 16], activation_fn=activation, optimizer_class=optimizer, layer_norm=layer_norm
        ),
        seed=0,
        learning_starts=0,
    )
    model.policy.double()
    gen = th.Generator().manual_seed(1)
    obs = th.randn(BATCH, sum(OBS_SIZES), generator=gen, dtype=th.float64)
    critic_grads = tuple(th.randn(p.shape, generator=gen, dtype=th.float64) for p in model.critic.parameters())
    # Give stateful optimizers some history, so their direction differs from the gradient.
    for _ in range(warm_steps):
        for optimizer_ in (model.policy.critic_optimizer, model.policy.actors_optimizer):
            for group in optimizer_.param_groups:
                for p in group["params"]:
                    p.grad = th.randn(p.shape, generator=gen, dtype=th.float64) * 0.1
                group["lr"] = 1e-3
            optimizer_.step()
    return model, obs, critic_grads


def objective(model, obs, actions=None) -> float:
    with th.no_grad():
        actions = model.policy(obs) if actions is None else actions
        return model.critic(obs, actions).mean().item()


def actor_step_directions(model, obs):
    """p_i for each actor, read off a real optimizer step: Δθ_i / l (linear in l for every supported optimizer)."""
    actions = model.policy(obs)
    j = model.critic(obs, actions).mean()
    grads = [th.autograd.grad(j, list(actor.parameters()), retain_graph=True) for actor in model.actors]
    optimizer = model.policy.actors_optimizer
    saved = optimizer.state_dict()
    before = [[p.detach().clone() for p in actor.parameters()] for actor in model.actors]
    lr = 1e-3
    for group, g in zip(optimizer.param_groups, grads):
        group["lr"] = lr
        for p, gi in zip(group["params"], g):
            p.grad = -gi
    optimizer.step()
    directions = [
        [(p.detach() - b) / lr for p, b in zip(actor.parameters(), bs)] for actor, bs in zip(model.actors, before)
    ]
    with th.no_grad():
        for actor, bs in zip(model.actors, before):
            for p, b in zip(actor.parameters(), bs):
                p.copy_(b)
    optimizer.load_state_dict(saved)
    return grads, directions


def shifted_actors(model, directions, rates):
    """Actor parameters theta_i + l_i p_i, applied in place; returns an undo function."""
    backup = [[p.detach().clone() for p in actor.parameters()] for actor in model.actors]
    with th.no_grad():
        for actor, p_i, l_i in zip(model.actors, directions, rates):
            for p, d in zip(actor.parameters(), p_i):
                p.add_(l_i * d)

    def undo():
        with th.no_grad():
            for actor, bs in zip(model.actors, backup):
                for p, b in zip(actor.parameters(), bs):
                    p.copy_(b)

    return undo


def action_tangents(model, obs, directions):
    """u_i = (da_i/dtheta_i) p_i by central differences of each actor's output."""
    us = []
    for actor, p_i, (a, b) in zip(model.actors, directions, model.policy.agent_layout["obs_slices"]):
        outs = []
        for sign in (1.0, -1.0):
            with th.no_grad():
                for p, d in zip(actor.parameters(), p_i):
                    p.add_(sign * H * d)
                outs.append(actor(obs[:, a:b]))
                for p, d in zip(actor.parameters(), p_i):
                    p.sub_(sign * H * d)
        us.append((outs[0] - outs[1]) / (2 * H))
    return us


def linearised_gain(model, obs, us):
    """f(l) = mean Q(o, pi(o) + sum_j l_j u_j): the Q-value after the actors' linearised step."""
    base = model.policy(obs).detach()

    def f(rates):
        shift = th.cat([l_j * u_j for l_j, u_j in zip(rates, us)], dim=1)
        return objective(model, obs, base + shift)

    return f


@pytest.mark.parametrize(
    "optimizer, activation, layer_norm",
    [
        (th.optim.SGD, th.nn.Tanh, False),
        (th.optim.Adam, th.nn.Tanh, False),
        (th.optim.RMSprop, th.nn.Tanh, False),
        (th.optim.Adagrad, th.nn.Tanh, False),
        (th.optim.Adam, th.nn.ReLU, True),  # a layer-normalized critic
    ],
)
def test_first_order_is_the_derivative_of_the_q_gain_at_zero(optimizer, activation, layer_norm):
    model, obs, critic_grads = make_model(
        order=1, optimizer=optimizer, activation=activation, warm_steps=3, layer_norm=layer_norm
    )
    _, _, _, d = model._actor_gradients_and_contributions(obs, critic_grads)
    _, directions = actor_step_directions(model, obs)
    for i in range(3):
        rates_plus, rates_minus = np.zeros(3), np.zeros(3)
        rates_plus[i], rates_minus[i] = H, -H
        undo = shifted_actors(model, directions, rates_plus)
        j_plus = objective(model, obs)
        undo()
        undo = shifted_actors(model, directions, rates_minus)
        j_minus = objective(model, obs)
        undo()
        assert d[i] == pytest.approx((j_plus - j_minus) / (2 * H), rel=1e-5, abs=1e-10)


@pytest.mark.parametrize(
    "optimizer, layer_norm",
    [(th.optim.Adam, False), (th.optim.AdamW, False), (th.optim.RMSprop, False), (th.optim.Adam, True)],
)
def test_optimizer_aware_prediction_matches_one_real_optimizer_step(optimizer, layer_norm):
    model, obs, critic_grads = make_model(order=1, optimizer=optimizer, warm_steps=3, layer_norm=layer_norm)
    _, descent_grads, c, d = model._actor_gradients_and_contributions(obs, critic_grads)
    rates = np.array([2e-6, 1e-6, 3e-6])
    j_before = objective(model, obs)
    for group, l_i, g in zip(model.policy.actors_optimizer.param_groups, rates, descent_grads):
        group["lr"] = l_i
        for p, gi in zip(group["params"], g):
            p.grad = gi
    model.policy.actors_optimizer.step()
    measured = objective(model, obs) - j_before
    assert measured == pytest.approx(float(rates @ d), rel=1e-3)

    # The critic's side: one real critic step changes J by -l_c <p_c, dJ/dphi> to first order.
    model2, obs2, critic_grads2 = make_model(order=1, optimizer=optimizer, warm_steps=3, layer_norm=layer_norm)
    actions = model2.policy(obs2).detach()
    j = model2.critic(obs2, actions).mean()
    dj_dphi = th.autograd.grad(j, list(model2.critic.parameters()))
    _, _, c2, _ = model2._actor_gradients_and_contributions(obs2, critic_grads2)
    l_c = 1e-6
    model2.policy.critic_optimizer.param_groups[0]["lr"] = l_c
    before = [p.detach().clone() for p in model2.critic.parameters()]
    for p, g in zip(model2.critic.parameters(), critic_grads2):
        p.grad = g
    model2.policy.critic_optimizer.step()
    step = [p.detach() - b for p, b in zip(model2.critic.parameters(), before)]
    assert c2 == pytest.approx(abs(sum(float((s * g).sum()) for s, g in zip(step, dj_dphi))) / l_c, rel=1e-6)
    measured_critic = objective(model2, obs2, actions) - j.item()
    assert abs(measured_critic) == pytest.approx(l_c * c2, rel=1e-3)


def test_critic_contribution_with_sgd_is_the_paper_formula():
    model, obs, critic_grads = make_model(order=1)
    actions = model.policy(obs).detach()
    dj_dphi = th.autograd.grad(model.critic(obs, actions).mean(), list(model.critic.parameters()))
    _, _, c, _ = model._actor_gradients_and_contributions(obs, critic_grads)
    expected = abs(sum(float((a * b).sum()) for a, b in zip(critic_grads, dj_dphi)))
    assert c == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize("order", [1, 2, "lookahead"])
def test_sgd_optimizer_direction_is_exactly_the_gradient_formula(order):
    model, obs, critic_grads = make_model(order=order, direction="optimizer")
    model.lr_controller.actor_lrs = np.array([0.3, 0.2, 0.1])
    model._plain_sgd = False  # go through the optimizer's direction, which MADDPG skips for plain SGD
    _, _, c_opt, d_opt = model._actor_gradients_and_contributions(obs, critic_grads)
    model.lr_controller.direction = "gradient"
    _, _, c_grad, d_grad = model._actor_gradients_and_contributions(obs, critic_grads)
    assert c_opt == c_grad
    np.testing.assert_array_equal(d_opt, d_grad)


@pytest.mark.parametrize("activation, layer_norm", [(th.nn.Tanh, False), (th.nn.ReLU, True)])
def test_second_order_with_smooth_critic_matches_finite_differences(activation, layer_norm, recwarn):
    # With layer normalization a ReLU critic is smooth in the actions too: order 2 takes its Hessian, no warning.
    model, obs, critic_grads = make_model(order=2, activation=activation, layer_norm=layer_norm)
    assert not [w for w in recwarn if "piecewise-linear" in str(w.message)]
    rates = np.array([8.0, 5.0, 12.0])  # large, so the second-order term is far from negligible
    model.lr_controller.actor_lrs = rates.copy()
    _, _, _, d = model._actor_gradients_and_contributions(obs, critic_grads)
    grads, directions = actor_step_directions(model, obs)
    first = np.array([sum(float((g * g).sum()) for g in g_i) for g_i in grads])
    f = linearised_gain(model, obs, action_tangents(model, obs, directions))

    step = 1e-3
    n = 3
    hessian = np.zeros((n, n))
    for i in range(n):
        for j in range(n):
            e_i, e_j = np.eye(n)[i] * step, np.eye(n)[j] * step
            hessian[i, j] = (f(e_i + e_j) - f(e_i - e_j) - f(-e_i + e_j) + f(-e_i - e_j)) / (4 * step**2)
    expected = first + hessian @ rates
    second = hessian @ rates
    assert np.abs(second).max() > 1e-2 * np.abs(first).max()  # the test can tell order 2 from order 1
    np.testing.assert_allclose(d, expected, rtol=1e-4, atol=1e-8)


def test_lookahead_is_the_derivative_of_the_linearised_q_gain():
    model, obs, critic_grads = make_model(order="lookahead", activation=th.nn.ReLU)
    rates = np.array([0.8, 0.5, 1.2])
    model.lr_controller.actor_lrs = rates.copy()
    _, _, _, d = model._actor_gradients_and_contributions(obs, critic_grads)
    _, directions = actor_step_directions(model, obs)
    f = linearised_gain(model, obs, action_tangents(model, obs, directions))
    step = 1e-6
    fd = np.array([(f(rates + np.eye(3)[i] * step) - f(rates - np.eye(3)[i] * step)) / (2 * step) for i in range(3)])
    np.testing.assert_allclose(d, fd, rtol=1e-4, atol=1e-8)

    # At l_a -> 0 it is order 1; for small rates it follows the actual (not linearised) Q gain's derivative.
    model.lr_controller.actor_lrs = np.full(3, 1e-4)
    _, _, _, d_small = model._actor_gradients_and_contributions(obs, critic_grads)
    model.lr_controller.order = 1
    _, _, _, d_first = model._actor_gradients_and_contributions(obs, critic_grads)
    np.testing.assert_allclose(d_small, d_first, rtol=1e-2)

    def actual(rates_):
        undo = shifted_actors(model, directions, rates_)
        value = objective(model, obs)
        undo()
        return value

    small = np.full(3, 1e-4)
    fd_actual = np.array(
        [(actual(small + np.eye(3)[i] * step) - actual(small - np.eye(3)[i] * step)) / (2 * step) for i in range(3)]
    )
    np.testing.assert_allclose(d_small, fd_actual, rtol=1e-2)


def test_second_order_with_relu_critic_is_first_order_and_warns():
    with pytest.warns(UserWarning, match="piecewise-linear"):
        model, obs, critic_grads = make_model(order=2, activation=th.nn.ReLU)
    model.lr_controller.actor_lrs = np.array([0.8, 0.5, 1.2])
    _, _, _, d2 = model._actor_gradients_and_contributions(obs, critic_grads)
    model.lr_controller.order = 1
    _, _, _, d1 = model._actor_gradients_and_contributions(obs, critic_grads)
    np.testing.assert_array_equal(d1, d2)


def test_fixed_rates_compute_no_contributions():
    env = make_toy_env()
    model = MADDPG("MlpPolicy", env, lr_controller="fixed", seed=0)
    obs = th.randn(8, env.observation_space.shape[0])
    critic_grads = tuple(th.zeros_like(p) for p in model.critic.parameters())
    _, actor_grads, c, d = model._actor_gradients_and_contributions(obs, critic_grads)
    assert c is None and d is None and len(actor_grads) == 2
