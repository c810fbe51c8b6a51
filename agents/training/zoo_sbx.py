"""RL Zoo with SBX's algorithms, by RL Zoo's documented route for SBX (its guide page
"SBX": a train script that maps the algorithm names to SBX's classes, then runs RL Zoo's
``train``). Everything else is RL Zoo's command line, reading the same yml files::

    python -m agents.training.zoo_sbx --algo sac --env otd_gym/EVMixture-v0 --gym-packages otd_gym \\
        --conf-file agents/hyperparams/sac.yml

Needs the optional extra ``[sbx]`` (``pip install -e '.[sbx]'``). RL Zoo 2.9 has no flag of
its own for SBX; this is the mapping its guide gives, for the two algorithms the recipes use.
"""

from __future__ import annotations


def main() -> None:
    import rl_zoo3
    import rl_zoo3.exp_manager
    import rl_zoo3.train
    from sbx import PPO, SAC

    rl_zoo3.ALGOS["sac"] = SAC
    rl_zoo3.ALGOS["ppo"] = PPO
    rl_zoo3.train.ALGOS = rl_zoo3.ALGOS
    rl_zoo3.exp_manager.ALGOS = rl_zoo3.ALGOS
    rl_zoo3.train.train()


if __name__ == "__main__":
    main()
