# The committed lane-change recipe (agents/trained/EVLaneChange-v0/ppo-seed*): PPO, the
# recipe in agents/hyperparams/ppo.yml, 1.5M steps, seeds 0-2 (about 5 min per seed on one core).
#   python -m agents.sweep --config agents/sweeps/lane_change_seeds.yml   # -> runs/sweeps/EVLaneChange-v0/
name: EVLaneChange-v0  # DIR/EVLaneChange-v0/ppo-seed<k>/: python -m agents.report --trained DIR reads it
algo: ppo
env: otd_gym/EVLaneChange-v0
env_kwargs: {}
timesteps: 1500000
seeds: [0, 1, 2]
hyperparams: {}
metric: yaw_rate_rmse
mode: min
