"""agents.convert_runs: a run's observation statistics from its vecnormalize.pkl to plain arrays."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np

from agents.convert_runs import main
from agents.run_config import NORM, NormStats, RunConfig

TRAINED = Path(__file__).resolve().parents[2] / "agents" / "trained"


def test_a_run_without_its_plain_statistics_gets_the_committed_ones(tmp_path):
    name = "EVLaneChange-v0/sac-seed2"
    run = tmp_path / "run"
    shutil.copytree(TRAINED / name, run)
    committed = RunConfig.load(run)
    (run / NORM).unlink()
    assert main([str(run)]) == 0
    a, b = NormStats.load(run / NORM), NormStats.load(TRAINED / name / NORM)
    assert np.array_equal(a.mean, b.mean) and np.array_equal(a.var, b.var) and a.clip_obs == b.clip_obs
    assert main([str(run)]) == 0  # a second time: nothing to do, nothing changed
    assert RunConfig.load(run) == committed
