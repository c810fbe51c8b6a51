# PPO hyperparameters keyed by env id in RL Zoo's format (python -m rl_zoo3.train --conf-file reads it
# as it is); train.py --hyperparams k=v overrides any key. The project's settings sit where RL Zoo
# has a place for them: env_wrapper (agents/wrappers.py), callback (agents/training/callbacks.py).
otd_gym/EVLaneChange-v0:
  n_envs: 8
  n_timesteps: 1500000
  # training reward: yaw tracking only (the evaluation drops the w_* keys: no physics in them)
  env_kwargs: {w_energy: 0.0, w_yaw: 4.0, w_speed: 2.0, w_sideslip: 6.0, mu_range: [0.3, 1.0], speed_range_kmh: [30.0, 70.0]}
  policy: MlpPolicy
  n_steps: 250
  batch_size: 250
  # 5 passes over each rollout (10 until a3e3100): six seeds of each learn the same
  # (docs/training.md, "Speed and the SBX backend"), in about 0.7 x the time
  n_epochs: 5
  gamma: 0.98
  gae_lambda: 0.95
  learning_rate: 0.0003
  ent_coef: 0.0
  clip_range: 0.2
  max_grad_norm: 0.5
  policy_kwargs: "dict(net_arch=[128, 128], log_std_init=-1.5)"
  normalize: {norm_obs: true, norm_reward: true}
  callback:
    - agents.training.callbacks.EvalVsOTD: {eval_freq: 50000}

otd_gym/EVCycle-v0:
  # speed-target residual on OTD (agents/residual.py, mode "speed"): the policy shifts the
  # driver's target by up to 0.5 m/s, one decision per 10 control steps (0.2 s), OTD
  # distributes every step. Reward: energy with kinetic-energy potential shaping, a small
  # quadratic speed term, a linear price on distance (w_progress) and the band penalty.
  # Raw-torque recipes did not beat OTD (agents/trained/REPORT.md); n_timesteps counts decisions.
  n_envs: 8
  n_timesteps: 600000
  env_kwargs: {cycle: nedc, window_s: 120, w_speed: 0.3, w_progress: 0.04, w_trace: 1.0}
  env_wrapper:
    - agents.wrappers.ResidualOnOTD: {scale: 0.5, mode: speed, hold: 10}
    - agents.wrappers.ActionRepeat: {repeat: 10}
    - agents.wrappers.KineticEnergyShaping: {gamma: 0.99}
  policy: MlpPolicy
  n_steps: 256
  batch_size: 256
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: 0.0003
  ent_coef: 0.0
  clip_range: 0.2
  max_grad_norm: 0.5
  policy_kwargs: "dict(net_arch=[128, 128], log_std_init=-2.0)"
  normalize: {norm_obs: true, norm_reward: true}
  callback:
    - agents.training.callbacks.EvalVsOTD: {eval_freq: 50000}

otd_gym/EVMixture-v0:
  # the PPO generalist (docs/generalist.md; agents/trained/generalist/ppo_gripnoke-seed0/1/2): the
  # SAC generalist's env and structure (sac.yml's entry: the look-ahead, a 3x sideslip weight, the
  # residual on OTD in mode plan+yaw-grip with the distance keeper at 0.005 1/s, no kinetic-energy
  # shaping), learnt by PPO in three times the steps in half the time.
  # `python train.py --algo ppo --env otd_gym/EVMixture-v0 --seed K` trains exactly it
  n_envs: 8
  n_timesteps: 6000000
  env_kwargs: {preview: true, w_sideslip: 3.0}
  env_wrapper:
    - agents.wrappers.ResidualOnOTD: {scale: 0.5, mode: plan+yaw-grip, distance_gain: 0.005}
  policy: MlpPolicy
  n_steps: 512
  batch_size: 512
  n_epochs: 5
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: 0.0003
  ent_coef: 0.0
  clip_range: 0.2
  max_grad_norm: 0.5
  policy_kwargs: "dict(net_arch=[128, 128], log_std_init=-2.0)"
  normalize: {norm_obs: true, norm_reward: true}
  callback:
    - agents.training.callbacks.EvalVsOTD: {eval_freq: 1000000}
