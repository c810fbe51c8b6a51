"""Reader for PAC2002 / MF 5.2 tyre property files (``.tir``) and a map onto :class:`TyreParams`.

Reading
-------
:func:`read_tir` parses the ADAMS/TYDEX property-file layout: ``[SECTION]`` headers,
``KEY = value $comment`` lines, quoted strings (``'LEFT'``), comment lines starting with
``!`` or ``$``, table blocks such as ``{radial width}`` under ``[SHAPE]`` (skipped, rows
checked to be numeric), CRLF or LF line endings. A line that cannot be read (no ``=`` in a
parameter section, a non-numeric value in a section that holds numbers, a header without
``]``) raises ``ValueError`` naming the file, the line number and the text.

Mapping onto the project's tyre
-------------------------------
The project's tyre (:mod:`otd_gym.physics.tyre`) is a pure-slip Magic Formula with no
shifts, ``D = mu Fz`` and ``B = B0 / mu``, so that the slip stiffness ``B C D = B0 C Fz``
does not depend on the road. :func:`tyre_params_from_tir` evaluates the MF 5.2 pure-slip
coefficients at one load ``fz`` (default ``FNOMIN``), zero camber, with the scaling factors
``L*`` applied (default 1 when absent), and matches shape, curvature and slip stiffness::

    Fz0' = LFZO FNOMIN,   dfz = (Fz - Fz0') / Fz0'
    Cx   = PCX1 LCX
    Ex   = (PEX1 + PEX2 dfz + PEX3 dfz^2) (1 - PEX4) LEX           (kappa > 0 branch)
    Kx   = Fz (PKX1 + PKX2 dfz) exp(PKX3 dfz) LKX
    bx   = Kx / (Cx Fz)                                            (B0 C Fz = Kx)
    Cy   = PCY1 LCY
    Ey   = (PEY1 + PEY2 dfz) (1 - PEY3) LEY                        (alpha > 0 branch, gamma = 0)
    Kya  = |PKY1| Fz0' sin(2 atan(Fz / (PKY2 Fz0'))) LKY
    by   = Kya / (Cy Fz)

``dfz`` uses the scaled nominal load ``Fz0' = LFZO FNOMIN`` as MF 5.2 (Pacejka 2006,
eq. 4.E1-E2) and Chrono's ChPac02Tire do; with ``LFZO = 1`` it is ``(Fz - FNOMIN)/FNOMIN``.

* The MF curvature factors depend on the sign of the slip (``PEX4``, ``PEY3``); the
  project's curves are odd, so one branch is used: driving (``kappa > 0``) and the file's
  ``alpha > 0``.
* ``PKY1`` is negative in files written in the ISO/ADAMS sign convention (positive slip angle
  gives a negative ``Fy``); the project's convention is that a positive ``tan(alpha)`` gives a
  positive ``Fy``, so the magnitude of ``Kya`` is used.
* Shifts (``PH*``, ``PV*``), camber terms, the load dependence of ``C`` and ``E`` away from
  ``fz``, aligning moment, rolling resistance (``QSY*``) and relaxation are not represented:
  the map is exact for the slip stiffnesses, shapes and curvatures at the chosen load only.
* The tyre's own peak friction coefficients ``mu_x = (PDX1 + PDX2 dfz) LMUX`` and
  ``mu_y = (PDY1 + PDY2 dfz) LMUY`` are not part of :class:`TyreParams` (the env takes the
  road ``mu`` separately); :func:`peak_mu_from_tir` returns them. Passing ``mu_x`` as the
  env's ``mu`` reproduces the file's longitudinal curve at ``fz`` (peak ``mu_x Fz`` at the
  same slip); the lateral peak is then ``mu_x Fz`` rather than ``mu_y Fz`` because the
  project has one ``mu`` per wheel.
* Combined slip: the project uses the slip-vector method (``Fx = kappa/sigma Fx0(sigma)``,
  ``Fy = tan(alpha)/sigma Fy0(sigma)``), for which the Kamm circle ``Fx^2 + Fy^2 <= (mu Fz)^2``
  holds by construction. The MF combined-slip weighting keys (``RBX*``, ``RCX*``, ``RBY*``,
  ``RCY*``, ...) are read and reported (:func:`combined_slip_keys_present`) but not used.

Nothing is clamped: a derived value outside the range :class:`TyreParams` validates makes
:func:`tyre_params_from_tir` raise ``ValueError`` naming the file and the derived quantity.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path

from otd_gym.params import TyreParams

__all__ = [
    "COMBINED_SLIP_KEYS",
    "REQUIRED_KEYS",
    "TirFile",
    "TirKeyError",
    "combined_slip_keys_present",
    "peak_mu_from_tir",
    "read_tir",
    "tyre_params_from_tir",
]

#: Keys without which :func:`tyre_params_from_tir` cannot work.
REQUIRED_KEYS: tuple[str, ...] = (
    "FNOMIN",
    "PCX1",
    "PDX1",
    "PEX1",
    "PKX1",
    "PCY1",
    "PDY1",
    "PEY1",
    "PKY1",
    "PKY2",
)

#: Combined-slip weighting keys whose presence :func:`combined_slip_keys_present` reports.
COMBINED_SLIP_KEYS: tuple[str, ...] = ("RBX1", "RCX1", "RBY1", "RCY1")

#: Sections whose values may be unquoted strings; every other section must hold numbers.
_TEXT_SECTIONS = frozenset({"MDI_HEADER", "UNITS", "MODEL"})

_SECTION_RE = re.compile(r"^\[\s*([A-Za-z0-9_ ]+?)\s*\]$")
_KEY_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_MISSING = object()


class TirKeyError(ValueError):
    """A key the computation needs is absent from the ``.tir`` file."""


@dataclass
class TirFile:
    """A parsed ``.tir`` file: ``sections[SECTION][KEY] -> float | str`` (names as written)."""

    sections: dict[str, dict[str, float | str]]
    path: Path | None = None
    _index: dict[str, float | str] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        self._index = {}
        for values in self.sections.values():
            for key, value in values.items():
                # first occurrence wins when a key appears in several sections
                self._index.setdefault(key.upper(), value)

    @property
    def name(self) -> str:
        return str(self.path) if self.path is not None else "<tir>"

    def __contains__(self, key: object) -> bool:
        return isinstance(key, str) and key.upper() in self._index

    def get(self, key: str, default: object = _MISSING) -> float | str:
        """Value of ``key`` (case-insensitive, searched over all sections).

        Without ``default`` a missing key raises :class:`TirKeyError` naming the file and the key.
        """
        try:
            return self._index[key.upper()]
        except KeyError:
            if default is _MISSING:
                raise TirKeyError(f"{self.name}: required key {key.upper()!r} is missing") from None
            return default  # type: ignore[return-value]

    def number(self, key: str, default: float | None = None) -> float:
        """Value of ``key`` as a float; a missing key without ``default`` raises :class:`TirKeyError`,
        a string value raises ``ValueError``."""
        value = self.get(key) if default is None else self.get(key, default)
        if isinstance(value, str):
            raise ValueError(f"{self.name}: key {key.upper()!r} must be a number, got {value!r}")
        return float(value)


def _malformed(path: Path, lineno: int, text: str, why: str) -> ValueError:
    return ValueError(f"{path}: line {lineno}: {why}: {text.strip()!r}")


def _parse_number(text: str) -> float | None:
    """Float of ``text`` (Fortran ``D`` exponents accepted), or None when it is not a number."""
    t = text.strip()
    if not t:
        return None
    try:
        value = float(t)
    except ValueError:
        try:
            value = float(t.replace("D", "E").replace("d", "e"))
        except ValueError:
            return None
    return value


def _split_value(raw: str) -> tuple[str, bool, str]:
    """Split the right-hand side of ``KEY = ...`` into (value, quoted, rest after the value)."""
    s = raw.strip()
    if s[:1] in ("'", '"'):
        quote = s[0]
        end = s.find(quote, 1)
        if end < 0:
            return s, True, "\0unterminated"
        return s[1:end], True, s[end + 1 :].strip()
    cut = len(s)
    for mark in ("$", "!"):
        i = s.find(mark)
        if 0 <= i < cut:
            cut = i
    return s[:cut].strip(), False, ""


def _decode(data: bytes) -> str:
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        return data.decode("latin-1")


def read_tir(path: str | Path) -> TirFile:
    """Parse a PAC2002 / MF 5.2 ``.tir`` file (see the module docstring for the grammar)."""
    path = Path(path)
    text = _decode(path.read_bytes())
    sections: dict[str, dict[str, float | str]] = {}
    current: str | None = None
    in_table = False
    for lineno, line in enumerate(text.splitlines(), start=1):
        s = line.strip()
        if not s or s[0] in "!$":
            continue
        if s[0] == "[":
            m = _SECTION_RE.match(s)
            if m is None:
                raise _malformed(path, lineno, line, "malformed section header")
            current = m.group(1).strip()
            sections.setdefault(current, {})
            in_table = False
            continue
        if current is None:
            raise _malformed(path, lineno, line, "text before the first [SECTION] header")
        if s[0] == "{":
            if not s.endswith("}"):
                raise _malformed(path, lineno, line, "malformed table header")
            in_table = True
            continue
        if in_table and "=" not in s:
            if any(_parse_number(tok) is None for tok in s.split()):
                raise _malformed(path, lineno, line, "non-numeric row in a table")
            continue
        in_table = False
        if "=" not in s:
            raise _malformed(path, lineno, line, "expected 'KEY = value'")
        key, raw = s.split("=", 1)
        key = key.strip()
        if not _KEY_RE.match(key):
            raise _malformed(path, lineno, line, "invalid key")
        value_text, quoted, rest = _split_value(raw)
        if quoted:
            if rest and rest[0] not in "$!":
                raise _malformed(path, lineno, line, "unterminated string or text after the string")
            value: float | str = value_text
        else:
            number = _parse_number(value_text)
            if number is not None:
                value = number
            elif current.upper() in _TEXT_SECTIONS and value_text:
                value = value_text
            else:
                raise _malformed(path, lineno, line, f"non-numeric value for {key} in [{current}]")
        sections[current][key] = value
    return TirFile(sections=sections, path=path)


def combined_slip_keys_present(tir: TirFile) -> bool:
    """True when the MF combined-slip keys RBX1, RCX1, RBY1 and RCY1 are all present.

    They are reported only: the project's combined slip is the slip-vector method, which keeps
    the Kamm circle by construction and has no use for the MF weighting functions.
    """
    return all(k in tir for k in COMBINED_SLIP_KEYS)


@dataclass(frozen=True)
class _Derived:
    fz: float
    dfz: float
    fz0_prime: float
    cx: float
    ex: float
    kx: float
    mu_x: float
    cy: float
    ey: float
    kya: float
    mu_y: float


def _check_required(tir: TirFile) -> None:
    for key in REQUIRED_KEYS:
        tir.get(key)  # raises TirKeyError naming the file and the key


def _derive(tir: TirFile, fz: float | None) -> _Derived:
    _check_required(tir)

    def p(key: str) -> float:  # P* coefficients: 0 when absent
        return tir.number(key, 0.0)

    def lam(key: str) -> float:  # L* scaling factors: 1 when absent
        return tir.number(key, 1.0)

    fnomin = tir.number("FNOMIN")
    if not (math.isfinite(fnomin) and fnomin > 0.0):
        raise ValueError(f"{tir.name}: FNOMIN = {fnomin!r} must be a positive number")
    fz0_prime = fnomin * lam("LFZO")
    if not (math.isfinite(fz0_prime) and fz0_prime > 0.0):
        raise ValueError(f"{tir.name}: LFZO * FNOMIN = {fz0_prime!r} must be positive")
    load = fnomin if fz is None else float(fz)
    if not (math.isfinite(load) and load > 0.0):
        raise ValueError(f"{tir.name}: load fz = {fz!r} must be a positive number")
    dfz = (load - fz0_prime) / fz0_prime

    cx = p("PCX1") * lam("LCX")
    mu_x = (p("PDX1") + p("PDX2") * dfz) * lam("LMUX")
    # kappa > 0 (driving) branch of (1 - PEX4 sign(kappa))
    ex = (p("PEX1") + p("PEX2") * dfz + p("PEX3") * dfz * dfz) * (1.0 - p("PEX4")) * lam("LEX")
    kx = load * (p("PKX1") + p("PKX2") * dfz) * math.exp(p("PKX3") * dfz) * lam("LKX")

    cy = p("PCY1") * lam("LCY")
    mu_y = (p("PDY1") + p("PDY2") * dfz) * lam("LMUY")
    # gamma = 0 and alpha > 0 branch of (1 - (PEY3 + PEY4 gamma) sign(alpha))
    ey = (p("PEY1") + p("PEY2") * dfz) * (1.0 - p("PEY3")) * lam("LEY")
    pky2 = p("PKY2")
    if pky2 == 0.0:
        raise ValueError(f"{tir.name}: PKY2 = 0 makes the cornering stiffness undefined")
    kya = abs(p("PKY1") * fz0_prime * math.sin(2.0 * math.atan(load / (pky2 * fz0_prime))) * lam("LKY"))
    return _Derived(load, dfz, fz0_prime, cx, ex, kx, mu_x, cy, ey, kya, mu_y)


_DERIVATION = {
    "bx": "bx = Kx/(Cx*Fz)",
    "cx": "Cx = PCX1*LCX",
    "ex": "Ex = (PEX1 + PEX2*dfz + PEX3*dfz^2)*(1 - PEX4)*LEX",
    "by": "by = Kya/(Cy*Fz)",
    "cy": "Cy = PCY1*LCY",
    "ey": "Ey = (PEY1 + PEY2*dfz)*(1 - PEY3)*LEY",
}


def tyre_params_from_tir(tir: TirFile, fz: float | None = None) -> TyreParams:
    """:class:`TyreParams` matching the file's pure-slip curves at load ``fz`` [N] (default FNOMIN).

    See the module docstring for the map. A missing required key raises :class:`TirKeyError`;
    a derived value outside :class:`TyreParams`' range raises ``ValueError`` naming the file
    and the derived quantity (nothing is clamped).
    """
    d = _derive(tir, fz)
    values = {
        "bx": d.kx / (d.cx * d.fz) if d.cx != 0.0 else math.nan,
        "cx": d.cx,
        "ex": d.ex,
        "by": d.kya / (d.cy * d.fz) if d.cy != 0.0 else math.nan,
        "cy": d.cy,
        "ey": d.ey,
    }
    try:
        return TyreParams(**values)
    except ValueError as exc:
        m = re.search(r"TyreParams\.(\w+)", str(exc))
        name = m.group(1) if m else "?"
        how = _DERIVATION.get(name, name)
        raise ValueError(
            f"{tir.name}: derived {how} = {values.get(name)!r} at Fz = {d.fz:g} N "
            f"(dfz = {d.dfz:.4g}) is not a valid TyreParams value: {exc}"
        ) from exc


def peak_mu_from_tir(tir: TirFile, fz: float | None = None) -> tuple[float, float]:
    """The tyre's own peak friction coefficients ``(mu_x, mu_y)`` at load ``fz`` (default FNOMIN).

    ``mu_x = (PDX1 + PDX2 dfz) LMUX`` and ``mu_y = (PDY1 + PDY2 dfz) LMUY`` at zero camber.
    They are not part of :class:`TyreParams` (the env takes the road ``mu`` separately);
    passing ``mu_x`` as the env's ``mu`` reproduces the file's longitudinal peak ``mu_x Fz``.
    """
    d = _derive(tir, fz)
    for name, mu in (("mu_x = (PDX1 + PDX2*dfz)*LMUX", d.mu_x), ("mu_y = (PDY1 + PDY2*dfz)*LMUY", d.mu_y)):
        if not (math.isfinite(mu) and mu > 0.0):
            raise ValueError(f"{tir.name}: derived {name} = {mu!r} at Fz = {d.fz:g} N must be positive")
    return d.mu_x, d.mu_y
