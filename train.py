"""Train PPO or SAC on an otd_gym env and compare with OTD: see :mod:`agents.training.train`.

    python train.py --help
"""

import sys

from agents.training import main

if __name__ == "__main__":
    sys.exit(main())
