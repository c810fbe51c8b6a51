# SAC hyperparameters keyed by env id in RL Zoo's format (python -m rl_zoo3.train --conf-file reads it
# as it is); train.py --hyperparams k=v overrides any key. The project's settings sit where RL Zoo
# has a place for them: env_wrapper (agents/wrappers.py), callback (agents/training/callbacks.py).
otd_gym/EVLaneChange-v0:
  n_envs: 4
  n_timesteps: 100000
  env_kwargs: {w_energy: 0.0, w_yaw: 4.0, w_speed: 2.0, w_sideslip: 6.0, mu_range: [0.3, 1.0], speed_range_kmh: [30.0, 70.0]}
  policy: MlpPolicy
  buffer_size: 200000
  learning_starts: 2000
  batch_size: 256
  gamma: 0.98
  tau: 0.02
  learning_rate: 0.0003
  train_freq: 4
  gradient_steps: 2
  ent_coef: auto
  policy_kwargs: "dict(net_arch=[128, 128])"
  normalize: {norm_obs: true, norm_reward: false}
  callback:
    - agents.training.callbacks.EvalVsOTD: {eval_freq: 25000}

otd_gym/EVCycle-v0:
  # the PPO recipe's speed-target residual, reward and shaping (see ppo.yml), plus the
  # residual's distance keeper (agents/residual.py: -0.02 1/s x the distance ahead of the trace)
  n_envs: 4
  n_timesteps: 250000
  env_kwargs: {cycle: nedc, window_s: 120, w_speed: 0.3, w_progress: 0.04, w_trace: 1.0}
  env_wrapper:
    - agents.wrappers.ResidualOnOTD: {scale: 0.5, mode: speed, hold: 10, distance_gain: 0.02}
    - agents.wrappers.ActionRepeat: {repeat: 10}
    - agents.wrappers.KineticEnergyShaping: {gamma: 0.99}
  policy: MlpPolicy
  buffer_size: 250000
  learning_starts: 2000
  batch_size: 256
  gamma: 0.99
  tau: 0.02
  learning_rate: 0.0003
  train_freq: 8
  gradient_steps: 2
  ent_coef: auto
  policy_kwargs: "dict(net_arch=[128, 128])"
  normalize: {norm_obs: true, norm_reward: true}
  callback:
    - agents.training.callbacks.EvalVsOTD: {eval_freq: 25000}

otd_gym/EVMixture-v0:
  # the reported generalist (docs/generalist.md; agents/trained/generalist/sac_gripnoke-seed0/1/2):
  # the task mixture with the look-ahead and a 3x sideslip weight, a residual on OTD in mode
  # plan+yaw-grip (agents/residual.py: a correction of the distilled eco planner's target speed,
  # up to 0.5 m/s, and a gain on OTD's yaw correction; the distance keeper at 0.005 1/s) and no
  # kinetic-energy shaping. `python train.py --algo sac --env otd_gym/EVMixture-v0 --seed K` trains
  # exactly it; the recipes tried before it are in docs/experiments.md
  n_envs: 4
  n_timesteps: 2000000
  env_kwargs: {preview: true, w_sideslip: 3.0}
  env_wrapper:
    - agents.wrappers.ResidualOnOTD: {scale: 0.5, mode: plan+yaw-grip, distance_gain: 0.005}
  policy: MlpPolicy
  buffer_size: 1000000
  learning_starts: 5000
  batch_size: 256
  gamma: 0.99
  tau: 0.02
  learning_rate: 0.0003
  train_freq: 8
  gradient_steps: 2
  ent_coef: auto
  policy_kwargs: "dict(net_arch=[128, 128])"
  normalize: {norm_obs: true, norm_reward: true}
  callback:
    - agents.training.callbacks.EvalVsOTD: {eval_freq: 200000}
