"""Acting runs every actor in one batched forward: the same actions as the loop over the actors, always current."""

import numpy as np
import pytest
import torch as th
from toy_envs import make_toy_env

from sb3_adama import DOP, MADDPG
from sb3_adama.maddpg.policies import BatchedActors

LAYOUTS = {
    "equal": dict(n_agents=3),
    "heterogeneous": dict(n_agents=3, obs_sizes=[3, 7, 5], action_sizes=[1, 4, 2]),
    "with state": dict(n_agents=2, obs_sizes=[4, 6], action_sizes=[3, 2], append_state=True),
}


def model_for(layout: str, **kwargs) -> MADDPG:
    kwargs = {"seed": 0, "learning_starts": 50, "batch_size": 16, **kwargs}
    return MADDPG("MlpPolicy", make_toy_env(**LAYOUTS[layout]), **kwargs)


def loop_actions(policy, obs: th.Tensor) -> th.Tensor:
    with th.no_grad():
        return policy.joint_action(policy.actors, obs, policy.agent_layout["obs_slices"])


@pytest.mark.parametrize("layout", list(LAYOUTS))
@pytest.mark.parametrize("dtype", [th.float64, th.float32])
@pytest.mark.parametrize("batch", [1, 5, 1024])
@pytest.mark.parametrize("net_arch", [[64, 64], [4]], ids=["64x64", "4"])
def test_batched_actions_are_the_loops(layout, dtype, batch, net_arch):
    # Products on both sides of SMALL_PRODUCT: 64x64 layers at batch 1 and tiny ones at batch 1024 are batched,
    # tiny ones at batch 1 or 5 and every padded one are per agent in float64.
    policy = model_for(layout, policy_kwargs=dict(net_arch=net_arch)).policy.to(dtype)
    assert isinstance(policy.__dict__.get("_batched_actors"), (BatchedActors, type(None)))
    obs = th.randn(batch, policy.observation_space.shape[0], dtype=dtype, generator=th.Generator().manual_seed(1))
    batched, loop = policy.act(obs), loop_actions(policy, obs)
    assert batched.dtype == dtype and batched.shape == loop.shape
    if dtype == th.float64:
        assert th.equal(batched, loop), (batched - loop).abs().max()
    else:
        # The same terms, summed in another order where sizes are padded or small: float32 rounding.
        eps = th.finfo(dtype).eps
        assert th.allclose(batched, loop, rtol=8 * eps, atol=8 * eps), (batched - loop).abs().max()
    assert isinstance(policy.__dict__["_batched_actors"], BatchedActors)


@pytest.mark.parametrize("threads", [1, 2])
def test_wide_float64_actions_are_the_loops_with_several_threads(threads):
    # 256x256 layers at batch 8: with two threads torch's batched product and MKL's per-matrix one split the work
    # differently (a few units in the last place), so float64 acts per agent there.
    policy = model_for("equal", policy_kwargs=dict(net_arch=[256, 256])).policy.to(th.float64)
    obs = th.randn(8, policy.observation_space.shape[0], dtype=th.float64, generator=th.Generator().manual_seed(2))
    previous = th.get_num_threads()
    th.set_num_threads(threads)
    try:
        assert th.equal(policy.act(obs), loop_actions(policy, obs))
    finally:
        th.set_num_threads(previous)


def test_the_batched_weights_follow_every_change_of_the_actors(tmp_path):
    model = model_for("heterogeneous")
    policy = model.policy
    obs = th.randn(4, policy.observation_space.shape[0])
    before = policy.act(obs)
    model.learn(300)  # optimizer steps change the actors in place
    after_training = policy.act(obs)
    assert not th.allclose(before, after_training)
    assert th.allclose(after_training, loop_actions(policy, obs), atol=1e-6)
    model.save(tmp_path / "model.zip")
    # set_parameters from other weights, and load of a saved model.
    fresh = model_for("heterogeneous")
    fresh.policy.act(obs)
    fresh.set_parameters(str(tmp_path / "model.zip"))
    assert th.allclose(fresh.policy.act(obs), after_training, atol=1e-6)
    loaded = MADDPG.load(tmp_path / "model.zip")
    assert th.allclose(loaded.policy.act(obs), after_training, atol=1e-6)
    with th.no_grad():
        policy.actors[1].mu[0].weight.add_(1.0)  # a hand edit of one actor
    assert th.allclose(policy.act(obs), loop_actions(policy, obs), atol=1e-6)
    # Writes through .data, which no version counter records: SB3's polyak_update (copying another model's actors
    # in), .data.copy_, an init function on .data.
    from stable_baselines3.common.utils import polyak_update

    polyak_update(model_for("heterogeneous", seed=1).policy.actors.parameters(), policy.actors.parameters(), 1.0)
    copied = policy.act(obs)
    assert not th.allclose(copied, after_training) and th.allclose(copied, loop_actions(policy, obs), atol=1e-6)
    policy.actors[0].mu[-2].bias.data.copy_(th.full_like(policy.actors[0].mu[-2].bias, 3.0))
    th.nn.init.normal_(policy.actors[1].mu[0].weight.data)
    assert th.allclose(policy.act(obs), loop_actions(policy, obs), atol=1e-6)
    policy.actors[0].mu[0].weight = th.nn.Parameter(th.zeros_like(policy.actors[0].mu[0].weight))  # a new object
    assert th.allclose(policy.act(obs), loop_actions(policy, obs), atol=1e-6)
    np.testing.assert_allclose(
        model.predict(obs.numpy(), deterministic=True)[0],
        model.policy.unscale_action(loop_actions(policy, obs).numpy()),
        atol=1e-6,
    )


def test_the_batched_weights_are_no_parameters_and_predict_uses_them():
    model = model_for("equal")
    names_before = [name for name, _ in model.policy.named_parameters()]
    obs = np.random.default_rng(0).standard_normal((2, model.observation_space.shape[0])).astype(np.float32)
    action, _ = model.predict(obs, deterministic=True)
    assert isinstance(model.policy.__dict__["_batched_actors"], BatchedActors)
    assert [name for name, _ in model.policy.named_parameters()] == names_before
    assert "_batched_actors" not in model.policy.state_dict()
    expected = loop_actions(model.policy, th.as_tensor(obs)).numpy()
    np.testing.assert_allclose(action, model.policy.unscale_action(expected), atol=1e-6)


def test_dop_acts_batched_too():
    model = DOP("MlpPolicy", make_toy_env(**LAYOUTS["heterogeneous"]), seed=0)
    obs = th.randn(3, model.observation_space.shape[0])
    assert th.allclose(model.policy.act(obs), loop_actions(model.policy, obs), atol=1e-6)


def test_actors_that_cannot_be_stacked_fall_back_to_the_loop():
    model = model_for("equal", policy_kwargs=dict(activation_fn=th.nn.Tanh))
    model.policy.actors[0].mu.insert(1, th.nn.LayerNorm(64))  # not elementwise
    assert not BatchedActors.supports(model.policy.actors)
    obs = th.randn(2, model.observation_space.shape[0])
    assert th.equal(model.policy.act(obs), loop_actions(model.policy, obs))
