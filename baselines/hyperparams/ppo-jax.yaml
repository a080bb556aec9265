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
  n_timesteps: 12000000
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
  action_bias: -0.11  # hover: a_i = 2 (w_hover / w_max)^2 - 1
  reward_scale: 0.1
  error_cost: 1.0
  eval_every: 20
