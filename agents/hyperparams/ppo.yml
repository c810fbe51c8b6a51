# PPO hyperparameters keyed by env id (RL Zoo convention); train.py --hyperparams k=v overrides.
otd_gym/EVLaneChange-v0:
  n_envs: 8
  n_timesteps: 300000
  # training reward: yaw tracking only (the evaluation drops the w_* keys: no physics in them)
  env_kwargs: {w_energy: 0.0, w_yaw: 4.0, w_speed: 2.0, w_sideslip: 6.0, mu_range: [0.3, 1.0], speed_range_kmh: [30.0, 70.0]}
  residual: 0.0
  policy: MlpPolicy
  n_steps: 250
  batch_size: 250
  n_epochs: 10
  gamma: 0.98
  gae_lambda: 0.95
  learning_rate: 0.0003
  ent_coef: 0.0
  clip_range: 0.2
  max_grad_norm: 0.5
  policy_kwargs: "dict(net_arch=[128, 128], log_std_init=-1.5)"
  normalize: {norm_obs: true, norm_reward: true}
  eval_freq: 50000

otd_gym/EVCycle-v0:
  n_envs: 8
  n_timesteps: 1000000
  env_kwargs: {cycle: nedc, window_s: 120}
  residual: 0.0
  policy: MlpPolicy
  n_steps: 512
  batch_size: 512
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: 0.0003
  ent_coef: 0.0
  clip_range: 0.2
  max_grad_norm: 0.5
  policy_kwargs: "dict(net_arch=[128, 128], log_std_init=-2.0)"
  normalize: {norm_obs: true, norm_reward: true}
  eval_freq: 200000
