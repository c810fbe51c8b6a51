"""A lean compiled reference of the 7-DOF substep, for ``benchmarks/throughput.py``.

Same per-substep arithmetic as :func:`otd_gym.physics.vehicle.integrate` (quasi-static
loads, wheel-frame slip for four wheels, the combined-slip Magic Formula with the same
transcendental calls, the implicit wheel spin with the Coulomb brake/rolling moment, the
explicit body and path update) but without the energy bookkeeping, the step-end
diagnostics and the motor-table lookups: the motor torque is ``action * T_peak``.
Written independently of the package (no imports from it) so that the ratio
``kernel / bare`` measures the package's overhead, not a shared cost.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

G = 9.81


@njit(cache=True, fastmath=False)
def _mf(x, b, c, d, e):
    bx = b * x
    return d * math.sin(c * math.atan(bx - e * (bx - math.atan(bx))))


@njit(cache=True, fastmath=False)
def _mf_slope(x, b, c, d, e):
    bx = b * x
    phi = bx - e * (bx - math.atan(bx))
    dphi = b - e * (b - b / (1.0 + bx * bx))
    return d * math.cos(c * math.atan(phi)) * c / (1.0 + phi * phi) * dphi


@njit(cache=True, fastmath=False)
def bare_integrate(state, action, delta, mu, prm, t_peak, n_sub, h):
    """state (n, 12): u v r w0..w3 X Y psi ax ay; prm: see :func:`bare_params`."""
    m, iz, a, b, tr, cda, gear, eta_g, rw, hc, jw, dlev = (
        prm[0], prm[1], prm[2], prm[3], prm[4], prm[5], prm[6], prm[7], prm[8], prm[9],
        prm[10], prm[11])
    bx0, cx, ex, by0, cy, ey, vlow = prm[12], prm[13], prm[14], prm[15], prm[16], prm[17], prm[18]
    half = 0.5 * tr
    l = a + b
    n = state.shape[0]
    for k in range(n):
        st = state[k]
        cd = math.cos(delta[k])
        sd = math.sin(delta[k])
        for _ in range(n_sub):
            u, v, r = st[0], st[1], st[2]
            ax0, ay0 = st[10], st[11]
            front = m * G * b / (2 * l) - m * ax0 * hc / (2 * l)
            rear = m * G * a / (2 * l) + m * ax0 * hc / (2 * l)
            lat_f = m * ay0 * hc * b / (tr * l)
            lat_r = m * ay0 * hc * a / (tr * l)
            sum_fx = 0.0
            sum_fy = 0.0
            mz = 0.0
            for i in range(4):
                if i == 0:
                    fz, xw, yw = max(front - lat_f, 0.0), a, half
                elif i == 1:
                    fz, xw, yw = max(front + lat_f, 0.0), a, -half
                elif i == 2:
                    fz, xw, yw = max(rear - lat_r, 0.0), -b, half
                else:
                    fz, xw, yw = max(rear + lat_r, 0.0), -b, -half
                cs = cd if i < 2 else 1.0
                sn = sd if i < 2 else 0.0
                vxb = u - r * yw
                vyb = v + r * xw
                vx = vxb * cs + vyb * sn
                vy = -vxb * sn + vyb * cs
                den = max(abs(vx), vlow)
                om = st[3 + i]
                kappa = (om * rw - vx) / den
                tan_a = -vy / den
                # combined-slip Magic Formula (same calls as the package's tyre)
                muk = mu[k, i]
                d = muk * fz
                bx = bx0 / muk
                by = by0 / muk
                sigma = math.sqrt(kappa * kappa + tan_a * tan_a)
                if sigma < 1e-9 or d <= 0.0:
                    fx0 = bx * cx * d * kappa
                    fy = by * cy * d * tan_a
                    dfx = bx * cx * d
                else:
                    gx = _mf(sigma, bx, cx, d, ex) / sigma
                    fx0 = kappa * gx
                    fy = tan_a * _mf(sigma, by, cy, d, ey) / sigma
                    w = kappa * kappa / (sigma * sigma)
                    dfx = gx + w * (_mf_slope(sigma, bx, cx, d, ex) - gx)
                kw = max(dfx, 0.0) * rw / den
                jeff = jw + h * rw * kw
                act = action[k, i]
                t_drive = 0.0
                t_brake = 0.0
                if act >= 0.0:
                    t_drive = act * t_peak * gear * eta_g
                else:
                    t_brake = -act * t_peak * gear / eta_g
                t_res = t_brake + fz * dlev
                om1 = om + h * (t_drive - rw * fx0) / jeff
                dec = h * t_res / jeff
                if abs(om1) > dec:
                    om_new = om1 - math.copysign(dec, om1)
                else:
                    om_new = 0.0
                fxa = fx0 + kw * (om_new - om)
                st[3 + i] = om_new
                fxb = fxa * cs - fy * sn
                fyb = fxa * sn + fy * cs
                sum_fx += fxb
                sum_fy += fyb
                mz += xw * fyb - yw * fxb
            drag = cda * u * abs(u)
            ax = (sum_fx - drag) / m
            ay = sum_fy / m
            u_new = u + h * (ax + v * r)
            v_new = v + h * (ay - u * r)
            r_new = r + h * mz / iz
            um = 0.5 * (u + u_new)
            vm = 0.5 * (v + v_new)
            rm = 0.5 * (r + r_new)
            psi = st[9]
            st[7] += h * (um * math.cos(psi) - vm * math.sin(psi))
            st[8] += h * (um * math.sin(psi) + vm * math.cos(psi))
            st[9] = psi + h * rm
            st[0], st[1], st[2] = u_new, v_new, r_new
            st[10], st[11] = ax, ay


def bare_params(p: np.ndarray) -> np.ndarray:
    """The package's packed parameter vector has the same order (19 entries)."""
    return np.ascontiguousarray(p[:19], dtype=np.float64)
