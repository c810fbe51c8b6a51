"""agents.report's verdicts: a seed's figure counts only with the conditions held."""

import pytest

pytest.importorskip("stable_baselines3")

from agents.report import verdict  # noqa: E402

NEDC_KM = 11.0287
OTD = {"energy_kJ": 4128.5, "wh_per_km": 103.98, "distance_km": NEDC_KM, "trace_valid": True}


def cycle(seed_km: float) -> dict:
    seed = {"energy_kJ": 4032.3, "wh_per_km": 103.80, "distance_km": seed_km, "trace_valid": True}
    const = {"best": "(0)", "criterion": "lowest Wh/km", "eligible": 1, "run": 3,
             "metrics": {**OTD}}  # the structure at 0 is otd here
    return {"baselines": {"otd": OTD}, "policies": {"ppo": {"ppo-seed0": seed}}, "constants": {"ppo": const}}


def test_a_seed_that_drives_short_does_not_beat_its_constant():
    """103.80 against the constant's 103.98 Wh/km, but 2.2 % short of the trace: not counted."""
    short, kept = verdict("EVCycle-v0", cycle(10.791), NEDC_KM), verdict("EVCycle-v0", cycle(11.02), NEDC_KM)
    assert short[1].startswith("- ppo: every seed's wh_per_km below") and short[1].endswith("**no**")
    assert kept[1].endswith("**yes**")
    assert short[0].endswith("**no**") and kept[0].endswith("**yes**")  # against otd likewise
