"""The generalist's judge: the issue's floors computed from per-row metrics."""

from __future__ import annotations

from agents.judge import floors, rows


def m(energy=100.0, whkm=100.0, yaw=0.01, valid=True, term=False, dist=11.0, speed=0.2, beta=0.01):
    return {"energy_kJ": energy, "wh_per_km": whkm, "yaw_rate_rmse": yaw, "trace_valid": valid, "terminated": term,
            "distance_km": dist, "speed_rmse_kmh": speed, "max_abs_sideslip_rad": beta}


def verdict(res):
    return {(x["floor"], x["row"]): x["ok"] for x in floors(res, "pol", {"nedc": 11.0})}


def test_floors_pass_and_fail_where_the_issue_says():
    good = {
        "nedc": {"otd": m(4000), "pol": m(3900, dist=11.02)},
        "lane_change_mu055": {"otd": m(26, yaw=0.0126), "pol": m(25.9, yaw=0.009, speed=0.5)},
        "route_urban": {"otd": m(whkm=113, yaw=0.0012), "pol": m(whkm=112, yaw=0.0010)},
        "shared_udds": {"otd": m(whkm=92), "pol": m(whkm=91)},
        "mu_step_brake": {"otd": m(term=True), "pol": m(term=True)},  # otd loses it: not judged
    }
    v = verdict(good)
    assert all(v.values()) and ("1 control and trace", "mu_step_brake") not in v
    bad = {k: {a: dict(r) for a, r in runs.items()} for k, runs in good.items()}
    bad["nedc"]["pol"]["energy_kJ"] = 3930  # only -1.75 %
    bad["lane_change_mu055"]["pol"]["energy_kJ"] = 26.1  # yaw better, energy not
    bad["route_urban"]["pol"]["trace_valid"] = False
    bad["shared_udds"]["pol"]["terminated"] = True
    v = verdict(bad)
    assert not v[("2 NEDC energy -2 %", "nedc")] and not v[("3 lane change yaw and energy", "lane_change_mu055")]
    assert not v[("1 control and trace", "route_urban")] and not v[("1 control and trace", "shared_udds")]
    assert v[("3 route yaw and Wh/km", "route_urban")]
    far = {"nedc": {"otd": m(4000), "pol": m(3900, dist=11.1)}}  # 0.9 % short of the trace's distance
    assert not verdict(far)[("2 NEDC energy -2 %", "nedc")]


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
