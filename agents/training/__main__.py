"""``python -m agents.training``: the same as ``python train.py``."""

import sys

from agents.training import main

sys.exit(main())
