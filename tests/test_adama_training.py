"""MADDPG trained with each controller and optimizer, and the learning-rate logger."""

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3 import TD3
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
from toy_envs import make_toy_env

from sb3_adama import MADDPG, LearningRateLogger

FAST = dict(learning_starts=50, batch_size=32, exploration_episodes=20, buffer_size=5_000, target_update_interval=5)

CONTROLLERS = {
    "adama": ("adama", dict(auto_m_updates=5)),
    "adama-order2": ("adama", dict(order=2, auto_m_updates=5)),
    "adama-lookahead": ("adama", dict(order="lookahead", m=1.0)),
    "adama-gradient-direction": ("adama", dict(direction="gradient", m=1.0)),
    "fixed": ("fixed", dict(critic_lr=0.01, actor_lr_norm=0.005)),
    "adaptive_direction": ("adaptive_direction", dict(critic_lr=0.01, actor_lr_norm=0.005)),
    "adaptive_magnitude": ("adaptive_magnitude", dict(m=0.5)),
}


def assert_finite_rates(model):
    controller = model.lr_controller
    assert np.isfinite(controller.critic_lr) and controller.critic_lr >= 0
    assert np.all(np.isfinite(controller.actor_lrs)) and np.all(controller.actor_lrs >= 0)
    for p in model.policy.parameters():
        assert th.isfinite(p).all()


@pytest.mark.parametrize("optimizer", [th.optim.SGD, th.optim.Adagrad, th.optim.RMSprop, th.optim.Adam])
@pytest.mark.parametrize("name", list(CONTROLLERS))
def test_short_runs_stay_finite(name, optimizer):
    alias, kwargs = CONTROLLERS[name]
    policy_kwargs = dict(optimizer_class=optimizer, net_arch=[32, 32])
    if "order2" in name:
        policy_kwargs["activation_fn"] = th.nn.Tanh  # a smooth critic, so the Hessian term is not zero
    model = MADDPG(
        "MlpPolicy",
        make_toy_env(n_agents=3, obs_sizes=[4, 5, 6]),
        lr_controller=alias,
        lr_controller_kwargs=kwargs,
        policy_kwargs=policy_kwargs,
        seed=0,
        **FAST,
    )
    model.learn(300)
    assert model._n_updates >= 20
    assert_finite_rates(model)
    if alias in ("adama", "adaptive_direction"):
        # The direction adapted: the actors no longer share one rate.
        assert np.ptp(model.lr_controller.actor_lrs) > 0
    if alias == "adama" and kwargs.get("m") is None:
        assert model.lr_controller.m is not None and model.lr_controller.m > 0


def test_adama_keeps_lc_plus_norm_la_at_l():
    model = MADDPG("MlpPolicy", make_toy_env(), lr_controller="adama", lr_controller_kwargs=dict(l=0.03, m=1.0),
                   seed=0, **FAST)
    model.learn(300)
    controller = model.lr_controller
    assert controller.critic_lr + np.linalg.norm(controller.actor_lrs) == pytest.approx(0.03)
    assert model.policy.critic_optimizer.param_groups[0]["lr"] == controller.critic_lr


def read_scalars(log_dir):
    run_dir = next(p for p in log_dir.iterdir() if p.is_dir())
    events = EventAccumulator(str(run_dir))
    events.Reload()
    return {tag: [e.value for e in events.Scalars(tag)] for tag in events.Tags()["scalars"]}


def test_learning_rate_logger_writes_the_papers_figures_to_tensorboard(tmp_path):
    model = MADDPG("MlpPolicy", make_toy_env(n_agents=2), lr_controller="adama",
                   lr_controller_kwargs=dict(auto_m_updates=5), tensorboard_log=str(tmp_path), seed=0, **FAST)
    model.learn(400, callback=LearningRateLogger(log_freq=1))
    scalars = read_scalars(tmp_path)
    for key in ["lr/critic", "lr/actor_norm", "adama/critic_contribution", "adama/m"]:
        assert key in scalars, key
    for agent in ["agent_0", "agent_1"]:
        for prefix in ["lr/actor/", "lr/actor_direction/", "adama/actor_contribution/"]:
            assert prefix + agent in scalars, prefix + agent
    # One record per gradient step, and the logged rates are the controller's.
    assert len(scalars["lr/critic"]) == model._n_updates
    assert scalars["lr/critic"][-1] == pytest.approx(model.lr_controller.critic_lr, rel=1e-6)
    directions = np.array([scalars[f"lr/actor_direction/agent_{i}"][-1] for i in range(2)])
    assert np.linalg.norm(directions) == pytest.approx(1.0, rel=1e-5)


def test_learning_rate_logger_log_freq(tmp_path):
    model = MADDPG("MlpPolicy", make_toy_env(), lr_controller="fixed", tensorboard_log=str(tmp_path), seed=0, **FAST)
    model.learn(400, callback=LearningRateLogger(log_freq=5))
    assert len(read_scalars(tmp_path)["lr/critic"]) == model._n_updates // 5
    with pytest.raises(ValueError, match="log_freq"):
        LearningRateLogger(log_freq=0)


def test_learning_rate_logger_on_sb3_td3(tmp_path):
    model = TD3("MlpPolicy", gym.make("Pendulum-v1"), learning_starts=50, tensorboard_log=str(tmp_path), seed=0)
    model.learn(150, callback=LearningRateLogger())
    scalars = read_scalars(tmp_path)
    assert scalars["lr/actor"][-1] == pytest.approx(1e-3)
    assert scalars["lr/critic"][-1] == pytest.approx(1e-3)


def read_steps(log_dir, tag):
    run_dir = next(p for p in log_dir.iterdir() if p.is_dir())
    events = EventAccumulator(str(run_dir))
    events.Reload()
    return [e.step for e in events.Scalars(tag)]


@pytest.mark.parametrize("kwargs", [dict(gradient_steps=4), dict(gradient_steps=4, policy_delay=2)])
def test_the_logger_writes_every_controller_step_of_a_train_call_that_makes_several(tmp_path, kwargs):
    # Several gradient steps per train() call (several env copies do the same): each controller step is a point,
    # with TD3's delay only the steps where the controller moved, at env steps spread over the rollout.
    model = MADDPG("MlpPolicy", make_toy_env(), lr_controller="adama", tensorboard_log=str(tmp_path), seed=0,
                   **dict(FAST, train_freq=(4, "step"), **kwargs))  # fmt: skip
    model.learn(400, callback=LearningRateLogger(log_freq=1))
    controller_steps = model._n_updates // kwargs.get("policy_delay", 1)
    contributions = read_scalars(tmp_path)["adama/critic_contribution"]
    assert len(contributions) == controller_steps == model.lr_controller.n_updates
    steps = read_steps(tmp_path, "adama/critic_contribution")
    assert steps == sorted(steps) and len(set(steps)) == len(steps) and steps[-1] <= model.num_timesteps
    assert contributions[-1] == pytest.approx(model.lr_controller.critic_contribution, rel=1e-6)
    assert model.controller_trace is None  # nothing is recorded once the logger is done


def test_the_logger_keeps_every_log_freq_th_of_several_steps_per_train_call(tmp_path):
    model = MADDPG("MlpPolicy", make_toy_env(), lr_controller="fixed", tensorboard_log=str(tmp_path), seed=0,
                   **dict(FAST, train_freq=(4, "step"), gradient_steps=4))  # fmt: skip
    model.learn(400, callback=LearningRateLogger(log_freq=3))
    assert len(read_scalars(tmp_path)["lr/critic"]) == model._n_updates // 3
    for bad in (2.5, "3", True):
        with pytest.raises(ValueError, match="log_freq"):
            LearningRateLogger(log_freq=bad)
