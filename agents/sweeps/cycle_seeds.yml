# The committed energy recipe (agents/trained/EVCycle-v0/sac-seed*): SAC, the speed-target
# residual on OTD in agents/hyperparams/sac.yml, 250k decisions, seeds 0-2 (about 17 min per
# seed on one core; config.json train_minutes of the committed runs).
#   python -m agents.sweep --config agents/sweeps/cycle_seeds.yml   # -> runs/sweeps/EVCycle-v0/
name: EVCycle-v0  # DIR/EVCycle-v0/sac-seed<k>/: python -m agents.report --trained DIR reads it
algo: sac
env: otd_gym/EVCycle-v0
env_kwargs: {}
timesteps: 250000
seeds: [0, 1, 2]
hyperparams: {}
metric: energy_kJ
mode: min
