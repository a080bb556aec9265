# PPO hyperparameters for sixdof envs, keyed by env id (rl-zoo3 style; "default" is the fallback).
# Special keys: n_timesteps, n_envs, policy, normalize, env_kwargs, vec_env (native|dummy|subproc),
# n_eval_envs, action_bias, train_episode_steps, best_by, eval_freq, save_freq (see baselines/train.py);
# every other key is a stable_baselines3.PPO argument. Override any of them with
#   python -m sixdof.baselines.train --algo ppo --env ID --hyperparams key:value ...
# vec_env: native (the batched JAX env through wrappers/sb3.py) is picked wherever n_envs > 1: it
# measured 20-60x the env-step throughput of DummyVecEnv on this 2-core machine (baselines/policies/README.md).

default:
  vec_env: native
  n_envs: 64
  n_timesteps: 1.0e6
  policy: MlpPolicy
  normalize: {norm_obs: true, norm_reward: true, clip_obs: 10.0}
  n_steps: 128
  batch_size: 2048
  n_epochs: 5
  learning_rate: 3.0e-4
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  max_grad_norm: 0.5
  policy_kwargs: {net_arch: {pi: [64, 64], vf: [64, 64]}, log_std_init: -1.0, activation_fn: tanh}

QuadHover-v0:
  # the ppo-jax recipe (hyperparams/ppo-jax.yaml QuadHover-v0) on SB3: 2048 native envs x 32 steps, 1 s training
  # episodes (train_episode_steps 100, TimeLimit.truncated, so PPO bootstraps at the cut; the evaluation keeps the
  # 5 s episode), the initial mean action at the hover command, log_std_init -0.5, the nominal env.
  # best_policy.zip = lowest greedy RMSE on the 16 seeded episodes that give the PID's figure (curve.csv)
  vec_env: native
  n_envs: 2048
  n_timesteps: 1.6e7
  policy: MlpPolicy
  normalize: {norm_obs: true, norm_reward: true, clip_obs: 10.0}
  n_steps: 32
  batch_size: 2048
  n_epochs: 4
  learning_rate: lin_3e-4
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  max_grad_norm: 0.5
  policy_kwargs: {net_arch: {pi: [64, 64], vf: [64, 64]}, log_std_init: -0.5, activation_fn: tanh}
  action_bias: hover  # a_i = 2 (w_hover / w_max)^2 - 1 (-0.11 for the Crazyflie)
  train_episode_steps: 100
  best_by: rmse
  eval_freq: 655360  # every 10 rollouts (as ppo-jax's eval_every 10)
  save_freq: 0

AUVDepth-v0:
  vec_env: native
  n_envs: 64
  n_timesteps: 1.5e6
  policy: MlpPolicy
  normalize: {norm_obs: true, norm_reward: true, clip_obs: 10.0}
  n_steps: 256
  batch_size: 4096
  n_epochs: 10
  learning_rate: 3.0e-4
  gamma: 0.995  # 10 Hz control, depth responses take 10-20 s
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  max_grad_norm: 0.5
  policy_kwargs: {net_arch: {pi: [64, 64], vf: [64, 64]}, log_std_init: -1.0, activation_fn: tanh}
  # train on stronger currents, noisier sensors, randomised buoyancy (+-1 %) and fin effectiveness (+-30 %)
  env_kwargs:
    current_speed: 1.0
    sensor_noise_scale: 2.0
    randomize: {vehicle.volume: 0.01, actuator.gain: 0.3}
