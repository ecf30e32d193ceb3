"""Layer normalization in the critic (``policy_kwargs=dict(layer_norm=True)``), beyond the paper."""

import numpy as np
import pytest
import torch as th
from toy_envs import make_toy_env

from sb3_adama import DOP, MADDPG

OBS_SIZES, ACTION_SIZES = [3, 5], [2, 1]


def make(algo=MADDPG, **policy_kwargs):
    env = make_toy_env(n_agents=2, obs_sizes=OBS_SIZES, action_sizes=ACTION_SIZES)
    return algo(
        "MlpPolicy", env, seed=0, learning_starts=50, batch_size=32, buffer_size=2_000,
        policy_kwargs=dict(net_arch=[16, 16], **policy_kwargs),
    )  # fmt: skip


def layer_norms(module):
    return [m for m in module.modules() if isinstance(m, th.nn.LayerNorm)]


def first_linear_layers(critic):
    """The first Linear layer of every network in the critic (the joint one, or DOP's utilities and mixers)."""
    nets = [m for m in critic.modules() if isinstance(m, th.nn.Sequential)]
    return [next(m for m in net if isinstance(m, th.nn.Linear)) for net in nets]


@pytest.mark.parametrize("algo", [MADDPG, DOP])
def test_layer_norm_normalizes_every_hidden_layer_of_the_critic_only(algo):
    model = make(algo, layer_norm=True, n_critics=2)
    # One per hidden layer: every Linear layer of the critic but each network's output layer.
    n_hidden = sum(isinstance(m, th.nn.Linear) for m in model.critic.modules()) - len(first_linear_layers(model.critic))
    assert n_hidden >= 4 and len(layer_norms(model.critic)) == n_hidden
    assert len(layer_norms(model.policy.critic_target)) == n_hidden
    assert not layer_norms(model.actors) and not layer_norms(model.policy.actors_target)

    # What the normalization buys: Q no longer depends on the scale of a layer's pre-activations.
    obs = th.randn(8, sum(OBS_SIZES), generator=th.Generator().manual_seed(0))
    actions = th.rand(8, sum(ACTION_SIZES), generator=th.Generator().manual_seed(1)) * 2 - 1
    for layer_norm in (True, False):
        model = make(algo, layer_norm=layer_norm)
        with th.no_grad():
            before = model.critic(obs, actions).clone()
            for linear in first_linear_layers(model.critic):
                linear.weight.mul_(10.0)
                linear.bias.mul_(10.0)
            after = model.critic(obs, actions)
        if layer_norm:
            th.testing.assert_close(after, before, rtol=1e-4, atol=1e-5)
        else:
            assert not th.allclose(after, before, rtol=1e-2)


@pytest.mark.parametrize("algo", [MADDPG, DOP])
def test_without_layer_norm_the_critic_and_its_parameter_names_are_as_before(algo):
    default, off = make(algo), make(algo, layer_norm=False)
    assert not default.policy.layer_norm and not layer_norms(default.critic)
    assert list(default.policy.state_dict()) == list(off.policy.state_dict())
    # SB3's create_mlp layout (Linear, ReLU, Linear, ReLU, Linear): saved models and checkpoints keep loading.
    assert "critic.q_net.4.weight" in default.policy.state_dict() or "critic.q_nets.0.4.weight" in (
        default.policy.state_dict()
    )


@pytest.mark.parametrize("algo", [MADDPG, DOP])
def test_a_layer_normalized_critic_trains_saves_and_loads(algo, tmp_path):
    model = make(algo, layer_norm=True, n_critics=2)
    model.learn(300)
    rates = np.array([model.lr_controller.critic_lr, *model.lr_controller.actor_lrs])
    assert np.all(np.isfinite(rates)) and np.all(rates > 0)
    assert all(th.isfinite(p).all() for p in model.policy.parameters())
    assert not model.policy.critic_is_piecewise_linear  # ReLU, but normalized: smooth in the actions
    model.save(tmp_path / "model.zip")
    loaded = algo.load(tmp_path / "model.zip", device="cpu")
    assert loaded.policy.layer_norm and len(layer_norms(loaded.critic)) == len(layer_norms(model.critic))
    obs = np.random.default_rng(0).normal(size=(4, sum(OBS_SIZES))).astype(np.float32)
    np.testing.assert_array_equal(loaded.predict(obs)[0], model.predict(obs)[0])
    for a, b in zip(loaded.critic.parameters(), model.critic.parameters()):
        assert th.equal(a, b)


def test_layer_norm_must_be_a_bool():
    for value in ("yes", 1, None):
        with pytest.raises(ValueError, match="layer_norm must be True or False"):
            make(layer_norm=value)

