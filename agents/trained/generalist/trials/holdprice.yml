otd_gym/EVMixture-v0:
  n_envs: 16
  n_timesteps: 1000000
  env_kwargs: {preview: true, w_sideslip: 3.0, w_progress: 0.016}
  env_wrapper:
    - agents.wrappers.ResidualOnOTD: {scale: 0.5, mode: plan+yaw-grip, distance_gain: 0.005, hold: 10}
    - agents.wrappers.ActionRepeat: {repeat: 10}
  policy: MlpPolicy
  buffer_size: 1000000
  learning_starts: 5000
  batch_size: 256
  gamma: 0.99
  tau: 0.02
  learning_rate: 0.0003
  train_freq: 1
  gradient_steps: 2
  ent_coef: auto
  policy_kwargs: "dict(net_arch=[128, 128])"
  normalize: {norm_obs: true, norm_reward: true}
  callback:
    - agents.training.callbacks.EvalVsOTD: {eval_freq: 1000000}
