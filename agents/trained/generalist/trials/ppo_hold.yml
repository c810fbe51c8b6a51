otd_gym/EVMixture-v0:
  n_envs: 8
  n_timesteps: 400000
  env_kwargs: {preview: true, w_sideslip: 3.0}
  env_wrapper:
    - agents.wrappers.ResidualOnOTD: {scale: 0.5, mode: plan+yaw-grip, distance_gain: 0.005, hold: 25}
    - agents.wrappers.ActionRepeat: {repeat: 25}
  policy: MlpPolicy
  n_steps: 256
  batch_size: 512
  n_epochs: 5
  gamma: 0.98
  gae_lambda: 0.95
  learning_rate: 0.0003
  ent_coef: 0.0
  clip_range: 0.2
  max_grad_norm: 0.5
  policy_kwargs: "dict(net_arch=[128, 128], log_std_init=-2.0)"
  normalize: {norm_obs: true, norm_reward: true}
  callback:
    - agents.training.callbacks.EvalVsOTD: {eval_freq: 40000}
