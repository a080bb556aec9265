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
  # 16 episodes, a tie; not committed as a policy. Seed-0 probes with train_episode_steps 200 (bootstrapped):
  # error_cost 1 / error_scale 0.2, 3 M steps: 0.3624; error_cost 2 / scale 1, gamma 0.99, 5 M: 0.3623;
  # error_cost 5 / scale 2 (near-quadratic bonus), gamma 0.99, 4 M: 0.3618 (PID 0.3586). The policy is 1-2 %
  # worse on every one of the 16 episodes: both hold full rudder through the turn (rate-limited), but the
  # policy eases off at |e| ~ 0.7 rad and creeps in, where the PID holds full rudder to ~0.35 rad and
  # counter-steers (untried: a smaller log_std_init for a sharper switch, longer runs)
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
QuadWaypoint-v0:
  # the QuadTrack recipe (1 s bootstrapped training episodes); seeds 0/1/2, 8 M steps, 111-149 s: best greedy RMSE
  # 0.207 / 0.228 / 0.229 m against the PID's 0.811 on the same 16 episodes, matched at 2.0-2.6 M steps (33-64 s);
  # the eval RMSE is not monotonic (0.285 -> 0.56 m at 3.3-4 M in a 4 M probe), best_policy keeps the lowest
  n_timesteps: 8000000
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
  train_episode_steps: 100  # 1 s training episodes, bootstrapped at the cut (later waypoints come as new targets)
  eval_every: 10
ROVStationKeep-v0:
  # probe (seed 0, 3 M steps, 146 s): best greedy RMSE 0.1997 m against the PID's 0.2161, matched at 2.0 M;
  # seeds 0/1/2, 6 M steps, 205-264 s: 0.1849 / 0.1822 / 0.1832 m (PID 0.2161), matched at 1.3 M steps (50-88 s)
  n_timesteps: 6000000
  num_envs: 1024
  num_steps: 64
  update_epochs: 4
  num_minibatches: 16
  learning_rate: 3.0e-4
  gamma: 0.99  # 10 Hz, the station is 1 m away at the start: a 10 s horizon covers the approach
  gae_lambda: 0.95
  clip_eps: 0.2
  hidden: [64, 64]
  log_std_init: -0.5
  reward_scale: 0.1
  error_cost: 1.0  # bounded tracking bonus on the 3-D position error, half value at 0.3 m
  error_scale: 0.3
  train_episode_steps: 200  # 20 s training episodes (bootstrapped at the cut) out of the 100 s episode
  eval_every: 10
AUVWaypoint-v0:
  # probe (seed 0, 3 M steps, 138 s): best greedy cross-track RMSE 2.61 m against the PID's 2.52 (10.4 m at
  # 0.66 M, 4.1 at 2.0 M, 2.64 at 2.6 M); full 150 s training episodes
  n_timesteps: 8000000
  num_envs: 1024
  num_steps: 64
  update_epochs: 4
  num_minibatches: 16
  learning_rate: 3.0e-4
  gamma: 0.995  # 10 Hz control, legs take 13-27 s at 1.5 m/s
  gae_lambda: 0.95
  clip_eps: 0.2
  hidden: [64, 64]
  log_std_init: -0.5
  reward_scale: 0.1
  error_cost: 1.0  # bounded bonus on the cross-track error, half value at the 2 m tolerance
  error_scale: 2.0
  eval_every: 10
