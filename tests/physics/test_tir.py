"""PAC2002 .tir reader and its map onto TyreParams."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from otd_gym.params import TyreParams, VehicleParams
from otd_gym.physics.tir import (
    REQUIRED_KEYS,
    TirKeyError,
    combined_slip_keys_present,
    peak_mu_from_tir,
    read_tir,
    tyre_params_from_tir,
)
from otd_gym.physics.tyre import combined_forces, peak_slip

SEDAN = "chrono_sedan_pac2002_245_40R18.tir"
MICROBUS = "chrono_vw_microbus_pac2002_185_80R14.tir"
FILES = (SEDAN, MICROBUS)


def _tir_path(shared_data: Path, name: str) -> Path:
    path = shared_data / "tires" / name
    if not path.is_file():
        pytest.skip(f"{path} is absent")
    return path


def _hand_kx_per_load(t, fz: float) -> float:
    """Kx/Fz of MF 5.2 (Pacejka 2006 eq. 4.E15), written out from the file's coefficients."""
    fz0p = t.get("FNOMIN") * t.get("LFZO", 1.0)
    dfz = (fz - fz0p) / fz0p
    return (t.get("PKX1") + t.get("PKX2", 0.0) * dfz) * math.exp(t.get("PKX3", 0.0) * dfz) * t.get("LKX", 1.0)


def _hand_kya_per_load(t, fz: float) -> float:
    """|Kya|/Fz of MF 5.2 (eq. 4.E25) at zero camber."""
    fz0p = t.get("FNOMIN") * t.get("LFZO", 1.0)
    kya = t.get("PKY1") * fz0p * math.sin(2.0 * math.atan(fz / (t.get("PKY2") * fz0p))) * t.get("LKY", 1.0)
    return abs(kya) / fz


@pytest.mark.parametrize("name", FILES)
def test_shared_files_load_and_derive_valid_params(shared_data, name):
    t = read_tir(_tir_path(shared_data, name))
    assert t.get("PROPERTY_FILE_FORMAT") == "PAC2002"
    assert t.get("tyreside") == "LEFT"  # case-insensitive, quoted string
    assert t.get("fnomin") > 0.0
    assert "SHAPE" in t.sections and t.sections["SHAPE"] == {}  # the {radial width} table is skipped
    p = tyre_params_from_tir(t)
    assert isinstance(p, TyreParams)
    assert p.cx == pytest.approx(t.get("PCX1") * t.get("LCX", 1.0))
    assert p.cy == pytest.approx(t.get("PCY1") * t.get("LCY", 1.0))
    mu_x, mu_y = peak_mu_from_tir(t)
    assert 0.5 < mu_x < 1.5 and 0.5 < mu_y < 1.5


def test_crlf_file_parses_like_lf(shared_data, tmp_path):
    src = _tir_path(shared_data, SEDAN)
    raw = src.read_bytes()
    lf = raw.replace(b"\r\n", b"\n")
    crlf = lf.replace(b"\n", b"\r\n")
    (tmp_path / "lf.tir").write_bytes(lf)
    (tmp_path / "crlf.tir").write_bytes(crlf)
    a, b = read_tir(tmp_path / "lf.tir"), read_tir(tmp_path / "crlf.tir")
    assert a.sections == b.sections
    assert all(isinstance(k, str) and "\r" not in k for s in a.sections.values() for k in s)


@pytest.mark.parametrize("name", FILES)
def test_slip_stiffness_per_load_matches_hand_computation(shared_data, name):
    t = read_tir(_tir_path(shared_data, name))
    fnomin = t.get("FNOMIN")
    p = tyre_params_from_tir(t)
    assert p.slip_stiffness_per_load == pytest.approx(_hand_kx_per_load(t, fnomin), rel=1e-12)
    assert p.cornering_stiffness_per_load == pytest.approx(_hand_kya_per_load(t, fnomin), rel=1e-12)
    # at another load in the file's valid range
    fz = 0.6 * fnomin
    q = tyre_params_from_tir(t, fz=fz)
    assert q.slip_stiffness_per_load == pytest.approx(_hand_kx_per_load(t, fz), rel=1e-12)
    assert q.cornering_stiffness_per_load == pytest.approx(_hand_kya_per_load(t, fz), rel=1e-12)


def test_microbus_numbers_by_hand(shared_data):
    # LFZO = 1, so at FNOMIN dfz = 0 and Kx/Fz = PKX1 exactly
    t = read_tir(_tir_path(shared_data, MICROBUS))
    p = tyre_params_from_tir(t)
    assert p.slip_stiffness_per_load == pytest.approx(19.733, rel=1e-12)
    assert p.bx == pytest.approx(19.733 / 1.5587, rel=1e-12)
    assert p.ex == pytest.approx(0.27403 * (1.0 + 0.00026944), rel=1e-12)
    assert p.ey == pytest.approx(0.0040023 * (1.0 - 41.465), rel=1e-12)
    kya = 12.536 * 3800.0 * math.sin(2.0 * math.atan(1.0 / 1.3856))
    assert p.by == pytest.approx(kya / (1.4675 * 3800.0), rel=1e-12)
    assert peak_mu_from_tir(t) == pytest.approx((1.09, 0.94002), rel=1e-12)


@pytest.mark.parametrize("name", FILES)
def test_longitudinal_peak_slip_in_plausible_range(shared_data, name):
    t = read_tir(_tir_path(shared_data, name))
    p = tyre_params_from_tir(t)
    mu_x, _ = peak_mu_from_tir(t)
    # with the road mu = the file's mu_x the project's curve is the file's curve at FNOMIN
    k_peak = peak_slip(p.bx / mu_x, p.cx, p.ex)
    assert 0.05 <= k_peak <= 0.25
    fz = t.get("FNOMIN")
    fx, _, _ = combined_forces(k_peak, 0.0, fz, mu_x, p.bx, p.cx, p.ex, p.by, p.cy, p.ey)
    assert fx == pytest.approx(mu_x * fz, rel=1e-9)


@pytest.mark.parametrize("key", ["PKY2", "FNOMIN"])
def test_missing_required_key_names_the_key(shared_data, tmp_path, key):
    assert key in REQUIRED_KEYS
    src = _tir_path(shared_data, MICROBUS)
    lines = src.read_text().splitlines(keepends=True)
    kept = [ln for ln in lines if ln.split("=")[0].strip().upper() != key]
    assert len(kept) == len(lines) - 1
    bad = tmp_path / "missing.tir"
    bad.write_text("".join(kept))
    t = read_tir(bad)
    with pytest.raises(TirKeyError, match=key) as info:
        tyre_params_from_tir(t)
    assert str(bad) in str(info.value)
    assert isinstance(info.value, ValueError)
    with pytest.raises(TirKeyError, match=key):
        peak_mu_from_tir(t)


@pytest.mark.parametrize(
    ("replacement", "why"),
    [
        ("PCX1  1.5587   $no equals sign\n", "expected 'KEY = value'"),
        ("PCX1 = one.five $not a number\n", "non-numeric value"),
    ],
)
def test_malformed_line_names_line_number(shared_data, tmp_path, replacement, why):
    src = _tir_path(shared_data, MICROBUS)
    lines = src.read_text().splitlines(keepends=True)
    idx = next(i for i, ln in enumerate(lines) if ln.startswith("PCX1"))
    lines[idx] = replacement
    bad = tmp_path / "malformed.tir"
    bad.write_text("".join(lines))
    with pytest.raises(ValueError, match=f"line {idx + 1}:") as info:
        read_tir(bad)
    msg = str(info.value)
    assert str(bad) in msg and why in msg and replacement.split("$")[0].strip() in msg


def test_out_of_range_derived_value_names_file_and_quantity(shared_data, tmp_path):
    src = _tir_path(shared_data, MICROBUS)
    text = src.read_text().replace("PCX1                     = 1.5587", "PCX1                     = 2.5")
    bad = tmp_path / "bad_cx.tir"
    bad.write_text(text)
    with pytest.raises(ValueError, match="Cx = PCX1") as info:
        tyre_params_from_tir(read_tir(bad))
    assert str(bad) in str(info.value)


def test_combined_slip_keys_reported(shared_data):
    sedan = read_tir(_tir_path(shared_data, SEDAN))
    bus = read_tir(_tir_path(shared_data, MICROBUS))
    assert not combined_slip_keys_present(sedan)
    assert "QSY1" not in sedan
    assert combined_slip_keys_present(bus)
    assert bus.get("rbx1") == pytest.approx(14.927)


def test_microbus_cornering_stiffness_sanity(shared_data):
    """Steady-state cornering stiffness of the project's tyre vs the file's Kya/Fz."""
    t = read_tir(_tir_path(shared_data, MICROBUS))
    p = tyre_params_from_tir(t)
    mu_x, _ = peak_mu_from_tir(t)
    h = 1e-4  # small slip angle [rad]
    loads = [t.get("FNOMIN"), *sorted(set(VehicleParams().static_loads))]
    for fz in loads:
        _, fy, _ = combined_forces(0.0, math.tan(h), fz, mu_x, p.bx, p.cx, p.ex, p.by, p.cy, p.ey)
        c_alpha_per_load = fy / math.tan(h) / fz
        assert c_alpha_per_load == pytest.approx(_hand_kya_per_load(t, fz), rel=0.30)
    # exact at the load the params were derived for
    fz = t.get("FNOMIN")
    _, fy, _ = combined_forces(0.0, math.tan(h), fz, mu_x, p.bx, p.cx, p.ex, p.by, p.cy, p.ey)
    assert fy / math.tan(h) / fz == pytest.approx(_hand_kya_per_load(t, fz), rel=1e-5)


def test_parser_grammar(tmp_path):
    f = tmp_path / "mini.tir"
    f.write_bytes(
        b"$ header comment\r\n"
        b"[MODEL]\r\n"
        b"PROPERTY_FILE_FORMAT ='PAC2002' $ quoted\r\n"
        b"FITTYP = 6\r\n"
        b"[SHAPE]\r\n"
        b"{radial width}\r\n"
        b" 1.0 0.0\r\n"
        b" 0.9 1.0\r\n"
        b"[VERTICAL]\r\n"
        b"! bang comment\r\n"
        b"FNOMIN = 4.0D+03 $Fortran exponent\r\n"
        b"[lateral_coefficients]\r\n"
        b"pky1 = -1.5e+001\r\n"
    )
    t = read_tir(f)
    assert t.get("property_file_format") == "PAC2002"
    assert t.get("FITTYP") == 6.0
    assert t.get("FNOMIN") == 4000.0
    assert t.get("PKY1") == -15.0
    assert "PKY2" not in t
    with pytest.raises(TirKeyError, match="PKY2"):
        t.get("PKY2")
    assert t.get("PKY2", 0.0) == 0.0
    bad = tmp_path / "bad_table.tir"
    bad.write_text("[SHAPE]\n{radial width}\n 1.0 x\n")
    with pytest.raises(ValueError, match="line 3:"):
        read_tir(bad)
