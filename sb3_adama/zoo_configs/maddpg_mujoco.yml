# MADDPG in multi-agent MuJoCo at a setting meant to learn to run (issue 16), next to the paper's Table 2 entries of
# zoo_configs/maddpg.yml, which stay as they are. rl-baselines3-zoo's format:
#
#   python -m sb3_adama.zoo train --algo maddpg --env sb3_adama/HalfCheetah-2x3-v0 --conf-file zoo_configs/maddpg_mujoco.yml
#   python -m sb3_adama.experiments run --algo maddpg --env sb3_adama/HalfCheetah-2x3-v0 \
#       --conf-file zoo_configs/maddpg_mujoco.yml --methods adama_adam --controller l=0.002
#   MADDPG("MlpPolicy", env_id, **sb3_adama.envs.mamujoco.learning_kwargs("maddpg", env_id))  # from Python
#
# Status: the default and fixed Adam measured over three seeds in both robots, DOP too (zoo_configs/dop_mujoco.yml);
# the default in Ant with a layer-normalized critic (policy_kwargs layer_norm=True: 1,393 and 731 at 3e5) and without
# the contact forces in its observations (env_kwargs include_cfrc_ext_in_observation: false, local_categories
# without cfrc_ext: -70 and 2,394) does not reach Ant's goal either; for 4x2 Ant at 3e5 steps DOP's entry walks.
# HalfCheetah's entry is the setting the issue measured with fixed Adam (3,597 at 8e4 steps); with the default
# controller it reaches 6,335 +- 640 at 3e5 (mean +- s.e. over three seeds; the issue's goal is 5,000), fixed Adam
# 6,811 +- 866 (three seeds). Ant's adds TD3's refinements and Gaussian exploration, since that setting's actions saturated in
# Ant: 1,264 +- 523 with the default (1,100, 2,241, 452: one seed of three walks), 628 +- 243 with fixed Adam (three seeds; the
# issue's goal is 2,000): Ant does not walk reliably at it.
# docs/RESULTS.md ("Multi-agent MuJoCo that learns") says what was measured, and with which command.
# One gradient step per env step is the cost: docs/BENCHMARKS.md ("Multi-agent MuJoCo throughput").
# Every controller's settings are keyed by alias, as in zoo_configs/maddpg.yml: adama is the package's default
# controller at l = 2e-3 (AdaMa steering Adam, each actor's share of ||l_a|| at least 0.5 / sqrt(N)), fixed is Adam
# at 1e-3 for the critic and for each actor. The returns above were measured before that floor became part of the
# default (actor_floor: 0, eq. (1) as written: the study's method adama_adam); add `actor_floor: 0.0` to adama's
# settings for that controller. With the floor, this entry's adama in HalfCheetah: 5,611 +- 658 at 3e5 (three seeds;
# the goal met; docs/RESULTS.md, "The default on to 10^6 steps").

# 2-agent HalfCheetah (2x3); horizon 1000.
sb3_adama/HalfCheetah-2x3-v0:
  n_timesteps: 300000
  policy: MlpPolicy
  gamma: 0.99
  buffer_size: 1000000
  batch_size: 256
  learning_starts: 5000  # uniform random actions before the first update
  train_freq: [1, step]  # one gradient step per env step
  gradient_steps: 1
  tau: 0.005  # Polyak averaging at every update
  target_update_interval: 1
  exploration_initial_eps: 1.0  # (1 - eps) a + eps U[-1, 1], eps from 1.0 to 0.1 over 10 episodes
  exploration_final_eps: 0.1
  exploration_episodes: 10
  policy_kwargs: "dict(net_arch=[256, 256], activation_fn=nn.ReLU, optimizer_class=th.optim.Adam)"
  lr_controller: adama
  lr_controller_kwargs:
    adama: {l: 2.0e-3, m: auto}
    fixed: {critic_lr: 1.0e-3, actor_lr_norm: 0.0014142135623730952}  # 1e-3 per network, ||l_a|| = 1e-3 sqrt(2)
  callback: sb3_adama.common.callbacks.LearningRateLogger

# 4-agent Ant (4x2); horizon 1000; TD3's refinements (twin critics, smoothing, delay) and Gaussian noise.
sb3_adama/Ant-4x2-v0:
  n_timesteps: 300000
  policy: MlpPolicy
  gamma: 0.99
  buffer_size: 1000000
  batch_size: 256
  learning_starts: 5000  # uniform random actions before the first update
  train_freq: [1, step]  # one gradient step per env step
  gradient_steps: 1
  tau: 0.005  # Polyak averaging at every update
  target_update_interval: 1
  exploration_initial_eps: 0.0  # Gaussian exploration instead of eps-mixing
  exploration_final_eps: 0.0
  exploration_episodes: 0
  noise_type: normal
  noise_std: 0.1
  policy_delay: 2  # TD3: actors, controller and targets every second critic update
  target_policy_noise: 0.2  # TD3: target policy smoothing
  target_noise_clip: 0.5
  policy_kwargs: "dict(net_arch=[256, 256], activation_fn=nn.ReLU, optimizer_class=th.optim.Adam, n_critics=2)"
  lr_controller: adama
  lr_controller_kwargs:
    adama: {l: 2.0e-3, m: auto}
    fixed: {critic_lr: 1.0e-3, actor_lr_norm: 0.002}  # 1e-3 per network, ||l_a|| = 1e-3 sqrt(4)
  callback: sb3_adama.common.callbacks.LearningRateLogger
