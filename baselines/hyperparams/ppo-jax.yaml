# JAX-native PPO (python -m sixdof.baselines.train --algo ppo-jax --env ID), keyed by env id.
# Keys: sixdof.baselines.ppo_jax.PPOJaxConfig. Rollouts and updates run in one jitted call per iteration
# over num_envs native JAX envs; n_timesteps is rounded up to whole iterations (num_envs x num_steps).
default:
  n_timesteps: 10000000
  num_envs: 1024
  num_steps: 32
  update_epochs: 4
  num_minibatches: 16
  learning_rate: 3.0e-4
  gamma: 0.99
  gae_lambda: 0.95
  clip_eps: 0.2
  hidden: [64, 64]
  log_std_init: -1.0
  reward_scale: 0.1
  error_cost: 1.0
  eval_every: 20
QuadHover-v0:
  n_timesteps: 16000000
  num_envs: 2048
  num_steps: 32
  update_epochs: 4
  num_minibatches: 32
  learning_rate: 3.0e-4
  gamma: 0.99
  gae_lambda: 0.95
  clip_eps: 0.2
  hidden: [64, 64]
  log_std_init: -0.5
  action_bias: -0.11  # hover: a_i = 2 (w_hover / w_max)^2 - 1
  reward_scale: 0.1
  # 1 s training episodes (bootstrapped at the cut): 5x more starts per sample than the 5 s episodes, and the
  # approach from the start is what the RMSE is made of (12M steps: 0.114 m with 5 s episodes, 0.101 with 1 s)
  train_episode_steps: 100
  eval_every: 10
  # the nominal env: with wind_speed 1.5 and randomize {vehicle.mass: 0.2, motor.gain: 0.3} the same budget
  # reached only 0.139 m at 8.5 M steps (PID 0.108), against 0.101 m at 9.8 M nominal
AUVDepth-v0:
  n_timesteps: 10000000
  num_envs: 1024
  num_steps: 64
  update_epochs: 4
  num_minibatches: 16
  learning_rate: 3.0e-4
  gamma: 0.995  # 10 Hz control, depth responses take 10-20 s
  gae_lambda: 0.95
  clip_eps: 0.2
  hidden: [64, 64]
  log_std_init: -0.5
  reward_scale: 0.1
  eval_every: 10
  # train on stronger currents, noisier sensors, randomised buoyancy (+-1 %) and fin effectiveness (+-30 %)
  env_kwargs:
    current_speed: 1.0
    sensor_noise_scale: 2.0
    randomize: {vehicle.volume: 0.01, actuator.gain: 0.3}
AUVHeading-v0:
  # measured once (seed 0, 10 M steps, 195 s): best greedy RMSE 0.360 rad against the PID's 0.359 on the same
  # 16 episodes, a tie; not committed as a policy
  n_timesteps: 10000000
  num_envs: 1024
  num_steps: 64
  update_epochs: 4
  num_minibatches: 16
  learning_rate: 3.0e-4
  gamma: 0.995  # 10 Hz control, heading changes take 10-20 s
  gae_lambda: 0.95
  clip_eps: 0.2
  hidden: [64, 64]
  log_std_init: -0.5
  reward_scale: 0.1
  eval_every: 10
QuadTrack-v0:
  n_timesteps: 16000000
  num_envs: 2048
  num_steps: 32
  update_epochs: 4
  num_minibatches: 32
  learning_rate: 3.0e-4
  gamma: 0.99
  gae_lambda: 0.95
  clip_eps: 0.2
  hidden: [64, 64]
  log_std_init: -0.5
  action_bias: -0.11  # hover: a_i = 2 (w_hover / w_max)^2 - 1
  reward_scale: 0.1
  train_episode_steps: 100  # as QuadHover: 1 s training episodes, bootstrapped at the cut
  eval_every: 10
