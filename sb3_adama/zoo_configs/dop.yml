# Deterministic DOP with AdaMa at the settings of Jiang & Lu, "Adaptive Learning Rates for Multi-Agent Reinforcement
# Learning" (AAMAS 2023), Table 2 (multi-agent MuJoCo; the paper runs DOP there only). rl-baselines3-zoo's format:
#
#   python -m sb3_adama.zoo train --algo dop --env sb3_adama/HalfCheetah-2x3-v0 --conf-file zoo_configs/dop.yml
#
# Needs the `mujoco` extra. Every entry trains AdaMa on SGD; lr_controller_kwargs holds every controller's settings
# keyed by alias (see zoo_configs/maddpg.yml), so `-params lr_controller:"'fixed'"` trains the SGD baseline;
# actor_floor: 0.0 is the paper's eq. (1) as written (the package's AdaMa keeps each actor's share at least 0.5 / sqrt(N)).
# The l of eq. (2) is lr_controller_kwargs' `l` (a number in `learning_rate` is read as l too; a lin_ schedule is not).
# Not in the paper, chosen here: n_timesteps (2e6 steps) and learning_starts (one batch before the first update).

# Table 2 (multi-agent MuJoCo), 2-agent HalfCheetah (2x3); horizon T = 1000, MaMuJoCo's own.
# fixed (the SGD and RMSprop baselines): l_c = l_a_i = 1e-4 for each of the 2 actors, so ||l_a|| = 1e-4 sqrt(2).
sb3_adama/HalfCheetah-2x3-v0:
  n_timesteps: 2000000  # 2e3 episodes of 1000 steps
  policy: MlpPolicy
  gamma: 0.96
  buffer_size: 1000000
  batch_size: 1024
  learning_starts: 1024
  train_freq: [1, episode]  # one update per episode
  gradient_steps: 1
  tau: 0.02  # Polyak update ratio 0.98 ...
  target_update_interval: 1  # ... at every update
  exploration_initial_eps: 1.0  # (1 - eps) a + eps U[-1, 1], eps from 1.0 to 0.05 over 1e3 episodes
  exploration_final_eps: 0.05
  exploration_episodes: 1000
  policy_kwargs: "dict(net_arch=[64, 64], activation_fn=nn.ReLU, optimizer_class=th.optim.SGD)"
  lr_controller: adama
  lr_controller_kwargs:
    adama: &hc-adama {l: 1.0e-4, m: 1000, alpha: 0.99, epsilon: 0.05, actor_floor: 0.0}
    adaptive_magnitude: *hc-adama
    fixed: &hc-fixed {critic_lr: 1.0e-4, actor_lr_norm: 1.4142135623730951e-4}
    adaptive_direction: {<<: *hc-fixed, alpha: 0.99, actor_floor: 0.0}
  callback: sb3_adama.common.callbacks.LearningRateLogger

# Table 2 (multi-agent MuJoCo), 4-agent Ant (4x2); horizon T = 1000, MaMuJoCo's own.
# fixed (the SGD and RMSprop baselines): l_c = l_a_i = 1e-4 for each of the 4 actors, so ||l_a|| = 2e-4.
sb3_adama/Ant-4x2-v0:
  n_timesteps: 2000000  # 2e3 episodes of at most 1000 steps
  policy: MlpPolicy
  gamma: 0.96
  buffer_size: 1000000
  batch_size: 1024
  learning_starts: 1024
  train_freq: [1, episode]
  gradient_steps: 1
  tau: 0.02
  target_update_interval: 1
  exploration_initial_eps: 1.0
  exploration_final_eps: 0.05
  exploration_episodes: 1000
  policy_kwargs: "dict(net_arch=[64, 64], activation_fn=nn.ReLU, optimizer_class=th.optim.SGD)"
  lr_controller: adama
  lr_controller_kwargs:
    adama: &ant-adama {l: 1.0e-4, m: 100, alpha: 0.99, epsilon: 0.05, actor_floor: 0.0}
    adaptive_magnitude: *ant-adama
    fixed: &ant-fixed {critic_lr: 1.0e-4, actor_lr_norm: 2.0e-4}
    adaptive_direction: {<<: *ant-fixed, alpha: 0.99, actor_floor: 0.0}
  callback: sb3_adama.common.callbacks.LearningRateLogger
