"""agents.convert_runs: format-1 run directories to format 2, statistics to plain arrays."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from agents.convert_runs import main
from agents.run_config import NORM, NormStats, RunConfig

TRAINED = Path(__file__).resolve().parents[2] / "agents" / "trained"
NEW_IN_FORMAT_2 = ("format", "history", "action_repeat", "eval_freq", "checkpoint_freq", "checkpoint_minutes")


# committed runs that were trained in run format 1 and converted (their history says so)
@pytest.mark.parametrize("name", ["EVCycle-v0/sac-seed1", "EVLaneChange-v0/sac-seed2"])
def test_a_format_1_run_converts_to_the_committed_format_2_files(tmp_path, name):
    run = tmp_path / "run"
    shutil.copytree(TRAINED / name, run)
    committed = RunConfig.load(run)
    assert committed.history[0]["note"].startswith("converted from run format 1")
    old = {k: v for k, v in committed.to_json().items() if k not in NEW_IN_FORMAT_2}
    (run / "config.json").write_text(json.dumps(old))
    (run / NORM).unlink()
    assert main([str(run)]) == 0
    assert RunConfig.load(run) == committed
    a, b = NormStats.load(run / NORM), NormStats.load(TRAINED / name / NORM)
    assert np.array_equal(a.mean, b.mean) and np.array_equal(a.var, b.var) and a.clip_obs == b.clip_obs
    assert main([str(run)]) == 0  # a second time: nothing to do, nothing changed
    assert RunConfig.load(run) == committed
