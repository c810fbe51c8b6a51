"""``python -m otd_gym reproduce-paper``: the Table 3 builder, the target check, the outputs."""

from __future__ import annotations

import json
import math

import pytest

from otd_gym.__main__ import build_parser
from otd_gym.evaluate import evaluate
from otd_gym.reproduce import (
    AGENTS,
    FILES,
    PAPER_TABLE3,
    build_table3,
    check_targets,
    reproduce,
    run_recorded,
    saving_pct,
    table3_markdown,
    targets_paragraph,
)

ECE = {"ece15": ("one ECE-15", "ece15")}
ROW_KEYS = {"stage", "label", "cycle", "energy_kJ", "distance_km", "trace_valid",
            "saving_vs_ed_pct", "saving_vs_fwd_pct", "paper"}


def _fake_runner(energies: dict[str, float]):
    """A runner returning fixed energies per baseline name (no simulation)."""
    calls = []

    def run(name, env_id, env_kwargs, seed=0, record=False):
        calls.append((name, env_id, dict(env_kwargs), seed, record))
        return {"energy_kJ": energies[name], "distance_km": 11.0, "trace_valid": True}, None

    run.calls = calls
    return run


def test_saving_is_relative_to_the_other_distribution():
    assert saving_pct(100.0, 97.0) == pytest.approx(3.0)
    assert saving_pct(50.0, 55.0) == pytest.approx(-10.0)
    # the paper's printed savings follow from its kJ with this definition
    for row in PAPER_TABLE3.values():
        assert saving_pct(row["ed"], row["otd"]) == pytest.approx(row["saving_vs_ed_pct"], abs=1e-3)
        assert saving_pct(row["fwd"], row["otd"]) == pytest.approx(row["saving_vs_fwd_pct"], abs=1e-3)


def test_builder_with_fixed_energies_and_target_check():
    run = _fake_runner({"otd": 96.0, "even": 100.0, "fwd": 98.0})
    table, traces = build_table3({"whole": ("whole NEDC", "nedc")}, regen=False, mu=0.8, runner=run)
    assert traces == {}
    assert {c[0] for c in run.calls} == set(AGENTS.values())
    assert all(c[2] == {"cycle": "nedc", "regen": False, "mu": 0.8} for c in run.calls)
    row = table["rows"][0]
    assert row["saving_vs_ed_pct"] == pytest.approx(4.0)  # (100 - 96) / 100
    assert row["saving_vs_fwd_pct"] == pytest.approx(100 * 2 / 98)  # (98 - 96) / 98
    assert row["paper"] == PAPER_TABLE3["whole"]
    check = check_targets(table)
    assert [c["passed"] for c in check["checks"]] == [True, True, True] and check["all_passed"]
    assert targets_paragraph(check, table).startswith("**All targets hold.**")

    # FWD worse than ED breaks the ordering; a 0.1 % saving vs FWD is below 0.5 %
    bad, _ = build_table3({"whole": ("whole NEDC", "nedc")},
                          runner=_fake_runner({"otd": 96.0, "even": 100.0, "fwd": 96.1}))
    check = check_targets(bad)
    assert [c["passed"] for c in check["checks"]] == [True, True, False]
    assert not check["all_passed"]
    text = targets_paragraph(check, bad)
    assert text.startswith("**Not all targets hold.**") and "does NOT hold" in text


def test_builder_on_one_ece15_block():
    """Real runs of OTD, ED and FWD on one ECE-15 (paper mode): schema, savings, consistency
    with ``evaluate``."""
    table, traces = build_table3(ECE, regen=False, mu=0.8, record=("ece15",))
    assert set(table) == {"env", "regen", "mu", "seed", "rows"}
    assert table["regen"] is False and table["mu"] == 0.8
    (row,) = table["rows"]
    assert set(row) == ROW_KEYS and row["paper"] is None
    e = row["energy_kJ"]
    assert set(e) == set(AGENTS) and all(v > 0 and math.isfinite(v) for v in e.values())
    assert all(row["trace_valid"].values())
    assert row["saving_vs_ed_pct"] == pytest.approx(100 * (e["ed"] - e["otd"]) / e["ed"])
    assert row["saving_vs_fwd_pct"] == pytest.approx(100 * (e["fwd"] - e["otd"]) / e["fwd"])
    # the same energy as `evaluate` reports
    ev = evaluate("even", "otd_gym/EVCycle-v0", {"cycle": "ece15", "regen": False, "mu": 0.8})
    assert ev["mean"]["energy_kJ"] == pytest.approx(e["ed"], rel=1e-12)
    # recorded traces: battery energy ends at the reported energy; losses below it
    tr = traces[("ece15", "otd")]
    assert tr["battery_energy_J"][-1] / 1e3 == pytest.approx(e["otd"], rel=1e-9)
    assert 0 < tr["loss_energy_J"][-1] < tr["battery_energy_J"][-1]
    assert tr["motor_torque_Nm"].shape == (tr["time_s"].size, 4)
    assert math.isnan(tr["w"][0]) and all(0.0 <= w <= 1.0 for w in tr["w"][1:])
    assert "w" not in traces[("ece15", "ed")]
    json.dumps(table, allow_nan=False)  # strict JSON


def test_lane_change_trace_records_the_fuzzy_weight():
    m, tr = run_recorded("otd", "otd_gym/EVLaneChange-v0", {"mu": 0.55, "regen": False}, record=True)
    assert tr is not None and m["trace_valid"]
    assert tr["w"].size == tr["time_s"].size
    assert max(tr["w"][1:]) > 0.1  # the weight rises during the manoeuvre


def test_cli_registers_reproduce_paper():
    args = build_parser().parse_args(["reproduce-paper"])
    assert str(args.out) == "docs/paper" and args.progress is True
    args = build_parser().parse_args(["reproduce-paper", "--out", "x", "--no-progress"])
    assert str(args.out) == "x" and args.progress is False


@pytest.mark.slow
def test_reproduce_whole(tmp_path):
    """The whole command (NEDC parts in both modes, lane changes, figures): ~1 min."""
    result = reproduce(tmp_path, progress=False)
    for name in FILES:
        assert (tmp_path / name).is_file(), name
    data = json.loads((tmp_path / "table3.json").read_text())
    assert data == result
    for mode, regen in (("paper_mode", False), ("regen_mode", True)):
        t = data[mode]
        assert t["regen"] is regen and [r["stage"] for r in t["rows"]] == ["urban", "extra_urban", "whole"]
        for r in t["rows"]:
            e = r["energy_kJ"]
            assert r["saving_vs_ed_pct"] == pytest.approx(100 * (e["ed"] - e["otd"]) / e["ed"])
    assert isinstance(data["targets"]["all_passed"], bool)
    assert len(data["lane_change"]) == 4
    md = (tmp_path / "table3.md").read_text()
    assert md == table3_markdown(data)
    assert ("All targets hold" in md) == data["targets"]["all_passed"]
