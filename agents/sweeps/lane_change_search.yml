# Optuna (TPE) over PPO's learning rate and entropy coefficient on the lane change: 8
# configurations, each trained on seeds 0-2 (24 trials of 1.5M steps, about 2 CPU-hours);
# Optuna is told each configuration's mean over its seeds.
#   python -m agents.sweep --config agents/sweeps/lane_change_search.yml --max-concurrent 6
algo: ppo
env: otd_gym/EVLaneChange-v0
env_kwargs: {}
timesteps: 1500000
seeds: [0, 1, 2]
hyperparams: {}
search:
  learning_rate: {loguniform: [1.0e-4, 1.0e-3]}
  ent_coef: {choice: [0.0, 0.001, 0.01]}
num_samples: 8
metric: yaw_rate_rmse
mode: min
