# MADDPG with AdaMa at the settings of Jiang & Lu, "Adaptive Learning Rates for Multi-Agent Reinforcement Learning"
# (AAMAS 2023): Table 1 for the four MPE scenarios, Table 2 for multi-agent MuJoCo. rl-baselines3-zoo's format:
#
#   python -m sb3_adama.zoo train --algo maddpg --env sb3_adama/GoingTogether-v0 --conf-file zoo_configs/maddpg.yml
#
# Every entry trains AdaMa on SGD (lr_controller: adama). lr_controller_kwargs holds the settings of every
# learning-rate controller, keyed by alias, so that changing lr_controller alone switches between the paper's methods:
#   adama, adaptive_magnitude ("Adaptive l_c and ||l_a||"): the budget l, m, alpha, epsilon (eq. 2, eq. 1)
#   fixed ("Fixed lr"), adaptive_direction ("Adaptive l_a direction"): l_c and ||l_a||, each actor at ||l_a|| / sqrt(N)
# and actor_floor: 0.0 wherever eq. (1) steers the actors: the paper's eq. (1) as written (the package's AdaMa
# otherwise keeps each actor's share of ||l_a|| at least 0.5 / sqrt(N), its default).
# e.g. `-params lr_controller:"'fixed'"` trains the Fixed-lr baseline with the rates of the paper's grid search.
# `python -m sb3_adama.experiments run` reads the same entries for its methods (AdaGrad, RMSprop, 2nd order, ...).
# The l of eq. (2) is lr_controller_kwargs' `l` (a number in `learning_rate` is read as l too; a lin_ schedule is not).
#
# Not in the paper, chosen here: n_timesteps (5e4 episodes in MPE, 5x the exploration annealing; 2e6 steps in
# MuJoCo) and learning_starts (one batch of transitions before the first update).

# Table 1 (MPE), going together (GT): 2 agents, 1 landmark.
sb3_adama/GoingTogether-v0:
  n_timesteps: 500000  # 5e4 episodes of 10 steps
  policy: MlpPolicy
  env_kwargs: {horizon: 10}
  gamma: 0.96
  buffer_size: 500000
  batch_size: 1024
  learning_starts: 1024
  train_freq: [1, episode]  # one update per episode
  gradient_steps: 1
  tau: 1.0  # hard target copy ...
  target_update_interval: 20  # ... every 20 updates (episodes)
  exploration_initial_eps: 1.0  # (1 - eps) a + eps U[-1, 1], eps from 1.0 to 0.1 over 1e4 episodes
  exploration_final_eps: 0.1
  exploration_episodes: 10000
  policy_kwargs: "dict(net_arch=[64, 64], activation_fn=nn.ReLU, optimizer_class=th.optim.SGD)"
  lr_controller: adama
  lr_controller_kwargs:
    adama: &gt-adama {l: 1.0e-2, m: 10, alpha: 0.99, epsilon: 0.1, actor_floor: 0.0}
    adaptive_magnitude: *gt-adama
    fixed: &gt-fixed {critic_lr: 8.0e-3, actor_lr_norm: 3.0e-3}  # Table 1's grid search
    adaptive_direction: {<<: *gt-fixed, alpha: 0.99, actor_floor: 0.0}
  callback: sb3_adama.common.callbacks.LearningRateLogger

# Table 1 (MPE), cooperative navigation (CN): 4 agents, 4 landmarks.
sb3_adama/CooperativeNavigation-v0:
  n_timesteps: 300000  # 5e4 episodes of 6 steps
  policy: MlpPolicy
  env_kwargs: {horizon: 6}
  gamma: 0.9
  buffer_size: 500000
  batch_size: 1024
  learning_starts: 1024
  train_freq: [1, episode]
  gradient_steps: 1
  tau: 1.0
  target_update_interval: 20
  exploration_initial_eps: 1.0
  exploration_final_eps: 0.1
  exploration_episodes: 10000
  policy_kwargs: "dict(net_arch=[64, 64], activation_fn=nn.ReLU, optimizer_class=th.optim.SGD)"
  lr_controller: adama
  lr_controller_kwargs:
    adama: &cn-adama {l: 1.0e-2, m: 5, alpha: 0.99, epsilon: 0.1, actor_floor: 0.0}
    adaptive_magnitude: *cn-adama
    fixed: &cn-fixed {critic_lr: 9.0e-3, actor_lr_norm: 2.0e-3}  # Table 1's grid search
    adaptive_direction: {<<: *cn-fixed, alpha: 0.99, actor_floor: 0.0}
  callback: sb3_adama.common.callbacks.LearningRateLogger

# Table 1 (MPE), predator-prey (PP): 4 predators chase a faster rule-based prey.
sb3_adama/PredatorPrey-v0:
  n_timesteps: 1000000  # 5e4 episodes of 20 steps
  policy: MlpPolicy
  env_kwargs: {horizon: 20}
  gamma: 0.97
  buffer_size: 1000000
  batch_size: 1024
  learning_starts: 1024
  train_freq: [1, episode]
  gradient_steps: 1
  tau: 1.0
  target_update_interval: 20
  exploration_initial_eps: 1.0
  exploration_final_eps: 0.1
  exploration_episodes: 10000
  policy_kwargs: "dict(net_arch=[64, 64], activation_fn=nn.ReLU, optimizer_class=th.optim.SGD)"
  lr_controller: adama
  lr_controller_kwargs:
    adama: &pp-adama {l: 1.0e-2, m: 50, alpha: 0.99, epsilon: 0.1, actor_floor: 0.0}
    adaptive_magnitude: *pp-adama
    fixed: &pp-fixed {critic_lr: 7.0e-3, actor_lr_norm: 2.0e-3}  # Table 1's grid search
    adaptive_direction: {<<: *pp-fixed, alpha: 0.99, actor_floor: 0.0}
  callback: sb3_adama.common.callbacks.LearningRateLogger

# Table 1 (MPE), clustering (CL): 8 agents gather around their moving centre.
sb3_adama/Clustering-v0:
  n_timesteps: 500000  # 5e4 episodes of 10 steps
  policy: MlpPolicy
  env_kwargs: {horizon: 10}
  gamma: 0.95
  buffer_size: 1000000
  batch_size: 1024
  learning_starts: 1024
  train_freq: [1, episode]
  gradient_steps: 1
  tau: 1.0
  target_update_interval: 20
  exploration_initial_eps: 1.0
  exploration_final_eps: 0.1
  exploration_episodes: 10000
  policy_kwargs: "dict(net_arch=[64, 64], activation_fn=nn.ReLU, optimizer_class=th.optim.SGD)"
  lr_controller: adama
  lr_controller_kwargs:
    adama: &cl-adama {l: 1.0e-2, m: 80, alpha: 0.99, epsilon: 0.1, actor_floor: 0.0}
    adaptive_magnitude: *cl-adama
    fixed: &cl-fixed {critic_lr: 8.0e-3, actor_lr_norm: 1.0e-3}  # Table 1's grid search
    adaptive_direction: {<<: *cl-fixed, alpha: 0.99, actor_floor: 0.0}
  callback: sb3_adama.common.callbacks.LearningRateLogger

# Table 2 (multi-agent MuJoCo), 2-agent HalfCheetah (2x3); horizon T = 1000, MaMuJoCo's own. Needs the `mujoco` extra.
# fixed (the SGD and RMSprop baselines): l_c = l_a_i = 1e-3 for each of the 2 actors, so ||l_a|| = 1e-3 sqrt(2).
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
  exploration_initial_eps: 1.0  # eps from 1.0 to 0.05 over 1e3 episodes
  exploration_final_eps: 0.05
  exploration_episodes: 1000
  policy_kwargs: "dict(net_arch=[64, 64], activation_fn=nn.ReLU, optimizer_class=th.optim.SGD)"
  lr_controller: adama
  lr_controller_kwargs:
    adama: &hc-adama {l: 1.0e-3, m: 100, alpha: 0.99, epsilon: 0.05, actor_floor: 0.0}
    adaptive_magnitude: *hc-adama
    fixed: &hc-fixed {critic_lr: 1.0e-3, actor_lr_norm: 1.4142135623730951e-3}
    adaptive_direction: {<<: *hc-fixed, alpha: 0.99, actor_floor: 0.0}
  callback: sb3_adama.common.callbacks.LearningRateLogger

# Table 2 (multi-agent MuJoCo), 4-agent Ant (4x2); horizon T = 1000, MaMuJoCo's own. Needs the `mujoco` extra.
# fixed (the SGD and RMSprop baselines): l_c = l_a_i = 1e-3 for each of the 4 actors, so ||l_a|| = 2e-3.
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
    adama: &ant-adama {l: 1.0e-3, m: 50, alpha: 0.99, epsilon: 0.05, actor_floor: 0.0}
    adaptive_magnitude: *ant-adama
    fixed: &ant-fixed {critic_lr: 1.0e-3, actor_lr_norm: 2.0e-3}
    adaptive_direction: {<<: *ant-fixed, alpha: 0.99, actor_floor: 0.0}
  callback: sb3_adama.common.callbacks.LearningRateLogger
