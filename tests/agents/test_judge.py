"""The generalist's judge: the issue's floors computed from per-row metrics."""

from __future__ import annotations

from agents.judge import floors, rows


def m(energy=100.0, whkm=100.0, yaw=0.01, valid=True, term=False, dist=11.0, speed=0.2, beta=0.01, ke=None):
    return {"energy_kJ": energy, "energy_kJ_ke": energy if ke is None else ke, "wh_per_km": whkm,
            "yaw_rate_rmse": yaw, "trace_valid": valid, "terminated": term, "distance_km": dist,
            "speed_rmse_kmh": speed, "max_abs_sideslip_rad": beta}


def verdict(res):
    return {(x["floor"], x["row"]): x["ok"] for x in floors(res, "pol", {"nedc": 11.0})}


def test_floors_pass_and_fail_where_the_issue_says():
    good = {
        "nedc": {"otd": m(4000, whkm=104.0), "pol": m(3900, whkm=100.8, dist=11.02)},
        "lane_change_mu055": {"otd": m(26, yaw=0.0126), "pol": m(25.9, yaw=0.009, speed=0.5)},
        "route_urban": {"otd": m(whkm=113, yaw=0.0012), "pol": m(whkm=112, yaw=0.0010)},
        "shared_udds": {"otd": m(whkm=92), "pol": m(whkm=91)},
        "mu_step_brake": {"otd": m(term=True), "pol": m(term=True)},  # otd loses it: not judged
    }
    v = verdict(good)
    assert all(v.values()) and ("1 control and trace", "mu_step_brake") not in v
    bad = {k: {a: dict(r) for a, r in runs.items()} for k, runs in good.items()}
    bad["nedc"]["pol"]["wh_per_km"] = 101.0  # only x0.971 of otd's
    # less battery energy, but it ended slower: with that speed's kinetic energy, more than otd
    bad["lane_change_mu055"]["pol"]["energy_kJ_ke"] = 26.1
    bad["route_urban"]["pol"]["trace_valid"] = False
    bad["shared_udds"]["pol"]["terminated"] = True
    v = verdict(bad)
    assert not v[("2 cycle Wh/km <= 0.97 x otd", "nedc")]
    assert not v[("3 lane change yaw and energy", "lane_change_mu055")]
    assert not v[("1 control and trace", "route_urban")] and not v[("1 control and trace", "shared_udds")]
    assert v[("3 route yaw and Wh/km", "route_urban")]
    far = {"nedc": {"otd": m(4000, whkm=104.0), "pol": m(3900, whkm=100.8, dist=11.1)}}  # 0.9 % off the trace's
    assert not verdict(far)[("2 cycle Wh/km <= 0.97 x otd", "nedc")]


def test_every_row_runs_with_the_look_ahead():
    scs = rows()
    assert {"nedc", "lane_change_mu055", "route_urban", "route_rural", "route_motorway"} <= {s.name for s in scs}
    assert all(s.env_kwargs.get("preview") is True for s in scs)


def test_report_rewrites_only_the_generalist_section(tmp_path):
    from agents.report import main

    (tmp_path / "generalist").mkdir()
    (tmp_path / "REPORT.md").write_text("# Trained policies against OTD\n\n## EVCycle-v0\n\nrows\n")
    (tmp_path / "generalist" / "JUDGE.md").write_text("# The generalist against OTD\n\n## Floors\n\n| a |\n")
    for _ in range(2):  # idempotent: the section is replaced, not appended again
        assert main(["--trained", str(tmp_path), "--generalist-only"]) == 0
    text = (tmp_path / "REPORT.md").read_text()
    assert text.startswith("# Trained policies against OTD\n\n## EVCycle-v0\n\nrows\n\n## Generalist: ")
    assert text.count("## Generalist: ") == 1 and "### Floors" in text


def test_report_shows_each_policy_beside_the_best_constant_of_its_structure(tmp_path):
    """agents.report's headline: the group's structure at the corners and centre of its action
    box, the best by the row's criterion (a manoeuvre: the lowest yaw RMSE among the constants
    that keep control at otd's energy_kJ_ke or less), energy with the kinetic energy given back
    (energy_kJ_ke), and a verdict against that constant."""
    import json
    import shutil
    from pathlib import Path

    from agents.report import main
    from otd_gym.evaluate import evaluate

    run = Path(__file__).resolve().parents[2] / "agents" / "trained" / "EVLaneChange-v0" / "ppo-seed0"
    task = tmp_path / "EVLaneChange-v0"
    shutil.copytree(run, task / "ppo-seed0", ignore=shutil.ignore_patterns("checkpoints", "tb"))
    assert main(["--trained", str(tmp_path), "--quick"]) == 0
    head = json.loads((tmp_path / "report.json").read_text())["EVLaneChange-v0"]["headline"]
    b = head["constants"]["ppo"]
    assert b["run"] == 17 and b["best"] is not None  # 2^4 corners and the centre of the raw-torque box
    otd = head["baselines"]["otd"]
    assert b["metrics"]["energy_kJ_ke"] <= otd["energy_kJ_ke"] and not b["metrics"]["terminated"]
    const = [float(v) for v in b["best"].strip("()").split(",")]
    again = evaluate(str(task / "ppo-seed0" / "model.zip"), "otd_gym/EVLaneChange-v0", {"mu": 0.55},
                     agent_kwargs={"constant": const})["episodes"][0]
    assert again["yaw_rate_rmse"] == b["metrics"]["yaw_rate_rmse"]
    md = (tmp_path / "REPORT.md").read_text()
    assert "| energy_kJ_ke |" in md and f"| ppo constant (no learning) {b['best']} |" in md
    seed = head["policies"]["ppo"]["ppo-seed0"]
    assert seed["yaw_rate_rmse"] < b["metrics"]["yaw_rate_rmse"]
    assert f"- ppo: every seed's yaw_rate_rmse below its structure's best constant {b['best']}" in md
    assert "**yes**" in md.split("below its structure's best constant", 1)[1].splitlines()[0]


# ---------------------------------------------------------------- the constant ablation (issue 24)

import json  # noqa: E402
import shutil  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from agents import judge as J  # noqa: E402

RUN = Path(__file__).resolve().parents[2] / "agents" / "trained" / "generalist" / "sac_gripnoke-seed0"
CORNERS_CENTRE = {(-1.0, -1.0), (-1.0, 1.0), (1.0, -1.0), (1.0, 1.0), (0.0, 0.0)}


def test_constants_are_the_corners_and_the_centre_and_the_grid_on_floor_rows():
    low, high = [-1.0, -1.0], [1.0, 1.0]
    assert J.constant_set(low, high, floor_row=False) == [(-1.0, -1.0), (-1.0, 1.0), (1.0, -1.0), (1.0, 1.0),
                                                          (0.0, 0.0)]
    grid = J.constant_set(low, high, floor_row=True)
    axis = (-1.0, -0.5, 0.0, 0.5, 1.0)
    assert set(grid) == {(a, b) for a in axis for b in axis} and len(grid) == 25
    assert set(grid[:5]) == CORNERS_CENTRE  # the corners and the centre run first
    assert J.constant_key((0.0, -0.5)) == "(0,-0.5)" and J.constant_key((-0.0, 1.0)) == "(0,1)"
    # more than two outputs: no grid, 2**n corners and the centre
    assert len(J.constant_set([-1] * 3, [1] * 3, floor_row=True)) == 9
    assert [r for r in ("nedc", "shared_wltc_3b", "lane_change_mu055", "route_urban", "route_rural",
                        "route_motorway", "lane_change_mu08", "shared_nedc", "dlc_iso3888_1_60")
            if J.is_floor_row(r)] == ["nedc", "shared_wltc_3b", "lane_change_mu055", "route_urban", "route_rural",
                                      "route_motorway"]


def test_the_committed_recipe_has_a_two_output_box():
    low, high = J.recipe_box(RUN / "model.zip")
    assert low.tolist() == [-1.0, -1.0] and high.tolist() == [1.0, 1.0]


def c(whkm=100.0, yaw=0.01, ke=25.0, valid=True, term=False, km=11.0):
    return {"wh_per_km": whkm, "yaw_rate_rmse": yaw, "energy_kJ_ke": ke, "trace_valid": valid, "terminated": term,
            "energy_kJ": ke - 1.0, "distance_km": km}


def test_the_best_constant_is_the_best_by_the_rows_own_criterion():
    cells = {"(-1,-1)": c(whkm=95, valid=False), "(-1,1)": c(whkm=96, term=True), "(0,-1)": c(whkm=101, yaw=0.001),
             "(0,0)": c(whkm=100, yaw=0.02)}
    b = J.best_constant("nedc", cells, c(whkm=104))  # Wh/km among those that keep control and the trace
    assert b["best"] == "(0,0)" and b["eligible"] == 2 and b["run"] == 4 and "lowest_energy" not in b
    assert J.best_constant("route_urban", cells, None)["best"] == "(0,0)"
    assert J.best_constant("shared_wltc_3b", {"(1,1)": c(valid=False)}, None)["best"] is None


def test_a_constant_that_drives_short_does_not_set_the_cycle_bar():
    # floor 2 asks a policy for the distance within 0.5 % of the trace's; the best constant is held to it too
    cells = {"(-1)": c(whkm=102.54, km=10.582), "(1)": c(whkm=103.9, km=11.06), "(0)": c(whkm=103.95, km=11.02)}
    assert J.best_constant("nedc", cells, None)["best"] == "(-1)"  # the trace's distance unknown: Wh/km alone
    b = J.best_constant("nedc", cells, None, trace_km=11.0287)
    assert b["best"] == "(1)" and b["eligible"] == 2 and "0.5 %" in b["criterion"]
    assert J.best_constant("nedc", {"(-1)": cells["(-1)"]}, None, trace_km=11.0287)["best"] is None
    # a manoeuvre: the lowest yaw RMSE among those with energy_kJ_ke <= otd's; the lowest energy beside it
    cells = {"(-1,1)": c(yaw=0.005, ke=26.4), "(-1,-0.5)": c(yaw=0.009, ke=25.2), "(-1,-1)": c(yaw=0.0125, ke=24.3),
             "(0,1)": c(yaw=0.001, ke=20.0, term=True), "(-0.5,-0.5)": c(yaw=0.0092, ke=25.6)}
    b = J.best_constant("lane_change_mu055", cells, c(ke=25.67, yaw=0.0126))
    assert b["best"] == "(-1,-0.5)" and b["lowest_energy"] == "(-1,-1)" and b["eligible"] == 3
    assert J.best_constant("lane_change_mu055", cells, c(ke=20.0))["best"] is None
    assert J.best_constant("lane_change_mu055", cells, None)["best"] == "(-1,1)"  # otd's unknown: every one


def test_bound_share_per_output():
    out = np.array([[-1.0, 1.0], [-0.96, 0.2], [-0.94, 0.951], [0.0, -1.0]])
    s = J.bound_share(out, [-1, -1], [1, 1])
    assert s["steps"] == 4 and s["low"] == [0.5, 0.25] and s["high"] == [0.0, 0.5]
    s = J.bound_share([np.array([[1.0, -1.0]])] * 3, [-1, -1], [1, 1])  # one (1, n) array per step
    assert s["low"] == [0.0, 1.0] and s["high"] == [1.0, 0.0]
    assert J.bound_share(np.zeros((0, 2)), [-1, -1], [1, 1])["steps"] == 0


def test_floor_4_compares_with_the_best_constant():
    res = {"nedc": {"otd": m(4000, whkm=104), "pol": m(3900, whkm=101, dist=11.0)},
           "lane_change_mu055": {"otd": m(26, yaw=0.0126), "pol": m(25.9, yaw=0.0085, speed=0.5)},
           "route_urban": {"otd": m(whkm=113, yaw=0.0012), "pol": m(whkm=109, yaw=0.0010)}}
    best = {"nedc": m(whkm=102), "lane_change_mu055": m(yaw=0.009), "route_urban": m(whkm=108.5)}
    v = {(x["floor"], x["row"]): x["ok"] for x in floors(res, "pol", {"nedc": 11.0}, best)}
    assert v[("4 beats the best constant", "nedc")] is False  # 101 > 0.99 x 102
    assert v[("4 beats the best constant", "lane_change_mu055")] is False  # 0.0085 > 0.9 x 0.009
    assert v[("4 beats the best constant", "route_urban")] is False
    best = {"nedc": m(whkm=103), "lane_change_mu055": m(yaw=0.0095), "route_urban": m(whkm=109)}
    v = {(x["floor"], x["row"]): x["ok"] for x in floors(res, "pol", {"nedc": 11.0}, best)}
    assert all(ok for (f, _), ok in v.items() if f.startswith("4"))
    assert len([f for f, _ in v if f.startswith("4")]) == 3


def _runs(tmp_path: Path, seeds=(0, 1)) -> Path:
    runs = tmp_path / "runs"
    for k in seeds:
        d = runs / f"sac_gripnoke-seed{k}"
        d.mkdir(parents=True)
        shutil.copy(RUN / "config.json", d / "config.json")
        (d / "model.zip").write_bytes(b"")  # the episodes are faked: no model is read
    return runs


def test_the_judge_runs_the_constants_of_each_row_once_and_reuses_them(tmp_path, monkeypatch):
    ran: list[tuple] = []

    def fake(job):
        ran.append(job)
        if job[0] == "const":
            a0, a1 = job[4]
            return {"energy_kJ": 20.0 + a0, "energy_kJ_ke": 25.0 + a0 - a1, "wh_per_km": 100.0 + a0 + a1 ** 2,
                    "yaw_rate_rmse": 0.01 - 0.002 * a1, "trace_valid": True, "terminated": False, "distance_km": 11.0}
        out = {"energy_kJ": 21.0, "energy_kJ_ke": 25.5, "wh_per_km": 101.0, "yaw_rate_rmse": 0.006,
               "trace_valid": True, "terminated": False, "distance_km": 11.0, "speed_rmse_kmh": 0.5,
               "max_abs_sideslip_rad": 0.01}
        if job[4] is True:  # a policy: its outputs recorded
            out["bound_share"] = J.bound_share([[-1.0, 1.0]] * 3 + [[0.0, 0.0]], [-1, -1], [1, 1])
        return out

    monkeypatch.setattr(J, "_do", fake)
    runs = _runs(tmp_path)
    only = "lane_change_mu08,lane_change_mu055,nedc"
    assert J.main(["--runs", str(runs), "--agents", "otd", "--only", only]) == 0
    const = [j for j in ran if j[0] == "const"]
    per_row = {r: {j[4] for j in const if j[1] == r} for r in only.split(",")}
    assert per_row["lane_change_mu08"] == CORNERS_CENTRE  # one recipe: its constants once, not per seed
    assert len(per_row["lane_change_mu055"]) == 25 and len(per_row["nedc"]) == 25
    assert {j[2] for j in ran if j[0] == "cell"} == {"otd", "sac_gripnoke-seed0", "sac_gripnoke-seed1"}
    assert len(ran) == 5 + 25 + 25 + 3 * 3
    data = json.loads((runs / "judge.json").read_text())
    b = data["best_constants"]
    assert b["nedc"]["sac_gripnoke"]["best"] == "(-1,0)"  # the lowest Wh/km: 100 - 1 + 0
    assert b["lane_change_mu055"]["sac_gripnoke"]["best"] == "(-1,1)"  # ke 23 <= 25.5, the lowest yaw
    assert data["pending"] == []
    md = (runs / "JUDGE.md").read_text()
    assert "sac_gripnoke constant (no learning)" in md and "a0 75.0 / 0.0, a1 0.0 / 75.0" in md
    assert "4 beats the best constant" in md
    # a rerun pays only the new cells: a row added, the others' cells (constants too) reused and kept
    ran.clear()
    reuse = tmp_path / "old.json"
    shutil.copy(runs / "judge.json", reuse)
    assert J.main(["--runs", str(runs), "--agents", "otd", "--only", "route_urban", "--reuse", str(reuse)]) == 0
    assert {j[1] for j in ran} == {"route_urban"} and len(ran) == 3 + 25
    data = json.loads((runs / "judge.json").read_text())
    assert set(data["results"]) == {*only.split(","), "route_urban"}
    assert len(data["constants"]["nedc"]["sac_gripnoke"]) == 25
    ran.clear()
    shutil.copy(runs / "judge.json", reuse)
    assert J.main(["--runs", str(runs), "--agents", "otd", "--only", only + ",route_urban", "--reuse",
                   str(reuse)]) == 0
    assert ran == []
    # an older judge's policy cell (no recorded outputs) runs again; --skip-missing only lists it
    old = json.loads(reuse.read_text())
    del old["results"]["nedc"]["sac_gripnoke-seed1"]["bound_share"]
    del old["constants"]["nedc"]["sac_gripnoke"]["(0.5,0.5)"]
    reuse.write_text(json.dumps(old))
    assert J.main(["--runs", str(runs), "--agents", "otd", "--only", "nedc", "--reuse", str(reuse),
                   "--skip-missing"]) == 0
    assert ran == []
    data = json.loads((runs / "judge.json").read_text())
    assert sorted(map(tuple, data["pending"])) == [("cell", "nedc", "sac_gripnoke-seed1", None),
                                                   ("const", "nedc", "sac_gripnoke", "(0.5,0.5)")]
    assert "## Pending cells" in (runs / "JUDGE.md").read_text()
    assert J.main(["--runs", str(runs), "--agents", "otd", "--only", "nedc", "--reuse", str(reuse)]) == 0
    assert sorted((j[0], j[2]) for j in ran) == [("cell", "sac_gripnoke-seed1"), ("const", "sac_gripnoke")]
    # --jobs N: the same cells through a pool (threads here, worker processes in use)
    from concurrent.futures import ThreadPoolExecutor

    monkeypatch.setattr(J, "_executor", lambda n: ThreadPoolExecutor(max_workers=n))
    ran.clear()
    assert J.main(["--runs", str(runs), "--agents", "otd", "--only", "lane_change_mu08,route_urban",
                   "--jobs", "2"]) == 0
    assert len(ran) == 3 + 5 + 3 + 25
    data = json.loads((runs / "judge.json").read_text())
    assert data["pending"] == [] and len(data["constants"]["route_urban"]["sac_gripnoke"]) == 25


def test_recipes_of_one_structure_share_their_constants(tmp_path, monkeypatch):
    """Two recipes that differ only in what the learner did (here n_envs and gamma) drive the
    same structure under a constant: its cells run once and stand beside both; another keeper
    gain is another structure."""
    ran: list[tuple] = []

    def fake(job):
        ran.append(job)
        return {"energy_kJ": 21.0, "energy_kJ_ke": 25.5, "wh_per_km": 101.0, "yaw_rate_rmse": 0.006,
                "trace_valid": True, "terminated": False, "distance_km": 11.0, "speed_rmse_kmh": 0.5,
                "max_abs_sideslip_rad": 0.01}

    monkeypatch.setattr(J, "_do", fake)
    runs = _runs(tmp_path, seeds=(0,))
    cfg = json.loads((RUN / "config.json").read_text())
    for name, change in (("fast-seed0", {"n_envs": 16, "hyperparams": {**cfg["hyperparams"], "gamma": 0.999}}),
                         ("keep-seed0", {"residual_distance_gain": 0.02})):
        d = runs / name
        d.mkdir()
        (d / "config.json").write_text(json.dumps({**cfg, **change}))
        (d / "model.zip").write_bytes(b"")
    assert J.main(["--runs", str(runs), "--agents", "otd", "--only", "lane_change_mu08"]) == 0
    const = [j for j in ran if j[0] == "const"]
    owners = {j[2] for j in const}  # one recipe per structure runs them (the first by name)
    assert owners == {"fast", "keep"}
    assert len(const) == 2 * len(CORNERS_CENTRE)
    data = json.loads((runs / "judge.json").read_text())
    c = data["constants"]["lane_change_mu08"]
    assert c["fast"] == c["sac_gripnoke"] and set(c) == {"fast", "keep", "sac_gripnoke"}
    md = (runs / "JUDGE.md").read_text()
    assert "the same cells as sac_gripnoke's" in md
    header = next(line for line in md.splitlines() if line.startswith("| row | otd |"))  # the "Every row" table
    assert header.count("constant (no learning)") == 2  # one column per structure, not per recipe
    assert "| fast / sac_gripnoke constant (no learning) |" in header and "| keep constant (no learning) |" in header
    assert J.structure_of(runs / "fast-seed0" / "model.zip") != J.structure_of(runs / "keep-seed0" / "model.zip")


def test_an_ablation_runs_its_own_constants_on_the_ablation_rows_only(tmp_path, monkeypatch):
    """An ablated structure's constants: the corners and the centre on the ablation section's
    rows (no grid there), none elsewhere; its best stands beside its seeds, and floor 4 judges
    the ablation's seeds against it."""
    ran: list[tuple] = []

    def fake(job):
        ran.append(job)
        base = {"energy_kJ": 21.0, "energy_kJ_ke": 25.5, "wh_per_km": 101.0, "yaw_rate_rmse": 0.006,
                "trace_valid": True, "terminated": job[2] == "nocorr-seed0", "distance_km": 11.0,
                "speed_rmse_kmh": 0.5, "max_abs_sideslip_rad": 0.01}
        if job[0] == "const":
            a0, a1 = job[4]
            base.update(energy_kJ_ke=25.0 + a0, yaw_rate_rmse=0.01 - 0.002 * a1 + (0.001 if job[2] == "nocorr" else 0))
        return base

    monkeypatch.setattr(J, "_do", fake)
    runs = _runs(tmp_path, seeds=(0,))
    cfg = json.loads((RUN / "config.json").read_text())
    d = runs / "nocorr-seed0"
    d.mkdir()
    (d / "config.json").write_text(json.dumps({**cfg, "residual_without": ["corridor"]}))
    (d / "model.zip").write_bytes(b"")
    assert J.ablated_parts(d / "model.zip") == ("corridor",)
    assert J.structure_of(d / "model.zip", whole=True) == J.structure_of(runs / "sac_gripnoke-seed0" / "model.zip")
    assert J.main(["--runs", str(runs), "--agents", "otd", "--only", "lane_change_mu055,lane_change_mu08"]) == 0
    const = [j for j in ran if j[0] == "const"]
    mine = {(j[1], j[4]) for j in const if j[2] == "nocorr"}
    assert mine == {("lane_change_mu055", c) for c in CORNERS_CENTRE}  # not on lane_change_mu08, no grid
    assert len([j for j in const if j[2] == "sac_gripnoke"]) == 25 + len(CORNERS_CENTRE)
    md = (runs / "JUDGE.md").read_text()
    section = md.split("## Ablations")[1].split("##")[0]
    lines = [ln for ln in section.splitlines() if ln.startswith(("| sac_gripnoke-seed0", "| nocorr"))]
    assert len(lines) == 3 and "| nocorr-seed0 | corridor | 0/2 (lane_change_mu055, lane_change_mu08) |" in lines[1]
    # the lowest yaw RMSE with energy_kJ_ke <= otd's 25.5: a0 = -1 (ke 24), a1 = 1
    assert lines[2].startswith("| nocorr constant (no learning) | corridor |") and "(-1,1)" in lines[2]
    assert "0.00900" in lines[2]  # its own structure's figure, not the whole recipe's 0.008
    data = json.loads((runs / "judge.json").read_text())
    assert data["best_constants"]["lane_change_mu055"]["nocorr"]["best"] == "(-1,1)"
    f4 = [x for x in data["floors"]["nocorr-seed0"] if x["floor"] == "4 beats the best constant"]
    assert [x["row"] for x in f4] == ["lane_change_mu055"] and "0.00900" in f4[0]["detail"]
    assert "## nocorr: constant" not in md  # no full constants section for an ablation


def test_the_judge_end_to_end_on_one_cheap_row(tmp_path):
    """About 20 s on a loaded 2-core machine: 7 episodes of a 5 s manoeuvre, most of it loading."""
    runs = tmp_path / "runs"
    (runs / RUN.name).mkdir(parents=True)
    for f in ("config.json", "model.zip", "normalization.npz"):
        shutil.copy(RUN / f, runs / RUN.name / f)
    assert J.main(["--runs", str(runs), "--agents", "otd", "--only", "lane_change_mu08"]) == 0
    data = json.loads((runs / "judge.json").read_text())
    row = data["results"]["lane_change_mu08"]
    assert set(data["constants"]["lane_change_mu08"]["sac_gripnoke"]) == {J.constant_key(x) for x in CORNERS_CENTRE}
    share = row[RUN.name]["bound_share"]
    assert share["steps"] == 250 and len(share["low"]) == 2  # one output per step of the 5 s manoeuvre
    # recording changes nothing: the policy's figures are those of a plain episode
    from otd_gym.scenario_table import run_one

    plain, _ = run_one(J._scenarios()["lane_change_mu08"], str(runs / RUN.name / "model.zip"))
    assert row[RUN.name]["energy_kJ"] == pytest.approx(plain["energy_kJ"], rel=1e-12)
    assert row[RUN.name]["yaw_rate_rmse"] == pytest.approx(plain["yaw_rate_rmse"], rel=1e-12)
    assert data["best_constants"]["lane_change_mu08"]["sac_gripnoke"]["best"] is not None
