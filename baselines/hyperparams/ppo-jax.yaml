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
  # counter-steers. Round 2 (seed 0, 8 M steps, greedy actions logged): the policy does reach exactly full
  # rudder (the action is clip(mean), no tanh squashing; max |a| 1.000, 7.5 % of steps saturated vs the PID's
  # 11 %), it releases it at |e| 0.4-1.0 rad (PID 0.34-0.43). error_cost 5 / scale 2, gamma 0.99,
  # train_episode_steps 200: 0.3627 (526 s, load 5-7); log_std_init -1.5: 0.5107 at 4 M (too little
  # exploration); log_std_init -1.0 (1024 envs): 0.3605 at 8 M, 0.3596 at 16 M (1346 s, load 7-9), still
  # creeping down (0.3608 at 11 M); the same with 2048 envs x 64 steps, 32 minibatches: 0.3597 at 8 M (273 s,
  # load 1-5), 0.3610 already at 4.6 M (1024 envs: 0.3698); this entry (16 M): 0.3590 (467 s, load 1-4), 0.1 %
  # short, still creeping down at the end. Not committed as a policy: no run has matched the PID yet
  n_timesteps: 16000000
  num_envs: 2048
  num_steps: 64
  update_epochs: 4
  num_minibatches: 32
  learning_rate: 3.0e-4
  gamma: 0.995  # 10 Hz control, heading changes take 10-20 s
  gae_lambda: 0.95
  clip_eps: 0.2
  hidden: [64, 64]
  log_std_init: -1.0
  reward_scale: 0.1
  eval_every: 5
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
  # Without waypoint_bonus this recipe (the QuadTrack one) games the metric: seeds 0/1/2 at 8 M steps reached
  # 0.207 / 0.228 / 0.229 m "RMSE" against the PID's 0.811 by hovering ~0.2 m from the first waypoint and never
  # entering its 0.15 m radius (0 % success vs the PID's 100 %): the next waypoint is 1-2 m away, so staying put
  # earns ~0.7 reward per step for 15 s (return 1000-1100 vs the PID's 65). waypoint_bonus 30 per waypoint
  # reached (a trainer-side reward term) removes that: probe seed 0, 4 M steps, 68 s: 0.723 m in training eval,
  # benchmark nominal 0.727 +- 0.167 m, 100 % success (PID 0.816, 100 %)
  # seeds 0/1/2, 6 M steps, 65-81 s: 0.423 / 0.432 / 0.444 m (PID 0.811), matched at 2.6 M steps (31-47 s)
  n_timesteps: 6000000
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
  waypoint_bonus: 30.0  # ~ the discounted value of hovering on (0.7 / (1 - gamma)): reaching must pay more
  train_episode_steps: 100  # 1 s training episodes, bootstrapped at the cut (later waypoints come as new targets)
  eval_every: 10
ROVStationKeep-v0:
  # probe (seed 0, 3 M steps, 146 s): best greedy RMSE 0.1997 m against the PID's 0.2161, matched at 2.0 M;
  # seeds 0/1/2, 6 M steps, 205-264 s: 0.1849 / 0.1822 / 0.1832 m (PID 0.2161), matched at 1.3 M steps (50-88 s)
  # Benchmark (seeds 0-15): RMSE 0.78-0.91 x the PID in every scenario, but ~8x the thruster energy (effort 0.19
  # vs 0.002 nominal: no power cost shapes it beyond the env's 0.1 P / P_max) and lower success under current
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
  # 0.66 M, 4.1 at 2.0 M, 2.64 at 2.6 M); full 150 s training episodes. Seeds 0/1/2, 8 M steps, 240-369 s:
  # 2.197 / 2.275 / 1.555 m (PID 2.525), matched at 2.6 / 5.9 / 2.6 M steps; the eval RMSE is noisy and drifts
  # up again late in seeds 0-1 (2.7 m at 8 M for seed 0), best_policy keeps the lowest. Benchmark (seeds 0-15,
  # nominal): 2.225 / 2.299 / 1.696 m vs PID 2.229, all 100 % success: seed 1 is 3 % worse there (the in-training
  # eval picks the best of 13 evals on its own 16 episodes); under current / noise_lag seeds 0-1 lose success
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
