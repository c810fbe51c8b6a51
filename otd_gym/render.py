"""Top-view rendering of :class:`otd_gym.envs.ev_env.EVEnv` (PIL, a few ms per frame).

The frame (default 480 x 640, uint8 RGB) has two parts:

* a **top view** (default 20 m x 12 m, fixed scale, world axes: x to the right, y up) that
  follows the car: the road's lane markings (dashed light lines every 3.5 m in world y) or,
  on a route (``otd_gym/EVRoute-v0``), the road itself from the route's table near the
  car: the lane the driver follows (edges at +-1.75 m of the centre line, solid; the
  centre line dashed; wet stretches, ``mu < 0.6``, tinted blue) on a green verge, so the
  road turns in the frame as it turns in the world;
  the reference path (blue) and the driven path (green) from the env's path history,
  optional cones (orange triangles), the body as a rotated rectangle (length a + b + 1 m,
  width track + 0.3 m), the four wheels (front ones turned by the steer angle) and at each
  wheel its friction circle (radius ``mu Fz``) with the tyre-force vector ``(Fx, Fy)``
  rotated into the world frame, both at the same force scale;
* a **strip** at the bottom: speed vs reference [km/h], yaw rate vs reference [rad/s],
  and the four mean motor torques as signed bars with their values [N m].

``render_mode="human"`` shows the same frame in a matplotlib window when a display and an
interactive matplotlib backend exist; otherwise (headless, Agg, inline, or the window cannot
be opened) it silently does nothing. ``render()`` returns None in that mode either way.
"""

from __future__ import annotations

import math
import os
import sys
import time
from collections.abc import Iterable
from typing import TYPE_CHECKING, Any

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from otd_gym.envs import layout as L
from otd_gym.physics import vehicle as V

if TYPE_CHECKING:  # the renderer reads an EnvCore's arrays through the layout, never calls it
    from otd_gym.envs.core import EnvCore

LANE_WIDTH_M = 3.5
LANE_OFFSET_M = LANE_WIDTH_M / 2  # markings at y = +-1.75 + 3.5 k: the car starts mid-lane
DASH_M = (3.0, 3.0)  # dash, gap [m] (fixed in the world frame, so motion is visible)
ROUTE_HALF_WIDTH_M = LANE_WIDTH_M / 2  # a route's lane edges, either side of its centre line
WET_MU = 0.6  # a route's stretch below this mu is drawn wet
ROUTE_CHUNK = 20  # road-table points per filled polygon (short pieces stay simple in tight turns)
FORCE_M_PER_N = 1.0 / 3000.0  # friction circles and force vectors: 3 kN per metre

BG_ROAD = (58, 60, 66)
WET_ROAD = (50, 68, 104)
VERGE = (62, 88, 56)
LANE = (205, 205, 205)
REF_PATH = (90, 180, 255)
ACT_PATH = (110, 235, 110)
BODY = (200, 45, 45)
BODY_EDGE = (255, 210, 210)
WHEEL = (15, 15, 15)
CIRCLE = (235, 235, 235)
FORCE = (255, 225, 0)
CONE = (255, 140, 0)
STRIP_BG = (24, 25, 30)
TEXT = (235, 235, 235)
DIM = (150, 150, 160)
BAR_POS = (90, 200, 120)
BAR_NEG = (230, 110, 90)

_NON_INTERACTIVE = {"agg", "cairo", "pdf", "pgf", "ps", "svg", "template"}


def display_available() -> bool:
    """True when a matplotlib window can be shown (a display and an interactive backend)."""
    if (sys.platform.startswith("linux") or "bsd" in sys.platform) and not (
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    ):
        return False
    try:
        import matplotlib
    except ImportError:
        return False
    try:
        backend = str(matplotlib.get_backend()).lower()
    except Exception:  # backend resolution failed: treat as headless
        return False
    return backend not in _NON_INTERACTIVE and "inline" not in backend


def _font(size: int) -> Any:
    try:
        return ImageFont.load_default(size=size)
    except (TypeError, OSError):  # old Pillow or no FreeType: fixed bitmap font
        return ImageFont.load_default()


def _rot(theta: float) -> np.ndarray:
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s], [s, c]])


class EVRenderer:
    """Draws frames of one car of an :class:`~otd_gym.envs.core.EnvCore`.

    Parameters
    ----------
    width, height : frame size [px]; the strip takes ``strip_px`` rows at the bottom
    view_width_m : metres across the top view (the scale is ``width / view_width_m`` px/m)
    human : show frames in a matplotlib window (when a display exists) instead of returning them
    fps : pacing of the human window [frames/s]
    """

    def __init__(self, width: int = 640, height: int = 480, view_width_m: float = 20.0,
                 strip_px: int = 96, human: bool = False, fps: float = 50.0) -> None:
        if not (width >= 200 and height >= strip_px + 100):
            raise ValueError(f"frame {width}x{height}; allowed: width >= 200, height >= strip_px + 100")
        self.width, self.height, self.strip_px = int(width), int(height), int(strip_px)
        self.view_h = self.height - self.strip_px
        self.ppm = self.width / float(view_width_m)
        # metres of a route drawn either side of the car's station: three half-diagonals of
        # the view, so a road that bends back into the view (a tight turn) is still drawn
        self.route_reach_m = 1.5 * math.hypot(self.width, self.view_h) / self.ppm
        self.human = human
        self.fps = float(fps)
        self.font = _font(12)
        self.font_big = _font(16)
        self._fig: Any = None
        self._img: Any = None
        self._shown = False
        self._last = 0.0
        self._human_ok: bool | None = None

    # -- public -----------------------------------------------------------------------------
    def render(self, core: EnvCore, path: Iterable[tuple[float, float, float, float]] | None = None,
               cones: Any = None, k: int = 0) -> np.ndarray | None:
        """Frame of car ``k``: uint8 (H, W, 3), or None in human mode (shown if possible)."""
        if self.human:
            if self._human_ok is None:
                self._human_ok = display_available()
            if not self._human_ok:
                return None
            self._show(self.draw(core, path, cones, k))
            return None
        return self.draw(core, path, cones, k)

    def draw(self, core: EnvCore, path: Iterable[tuple[float, float, float, float]] | None = None,
             cones: Any = None, k: int = 0) -> np.ndarray:
        st, info = core.state[k], core.info[k]
        route = bool(core.sm[k, L.SM_PATH_MODE] > 0)
        img = Image.new("RGB", (self.width, self.height), VERGE if route else BG_ROAD)
        d = ImageDraw.Draw(img)
        xc, yc = float(st[V.S_X]), float(st[V.S_Y])
        if route:
            self._route(d, core, k, xc, yc)
        else:
            self._road(d, xc, yc)
        if path is not None:
            hist = np.asarray(list(path) if not isinstance(path, np.ndarray) else path, float)
            if hist.ndim == 2 and hist.shape[0] >= 2:
                self._polyline(d, hist[:, 2:4], xc, yc, REF_PATH, 2)
                self._polyline(d, hist[:, 0:2], xc, yc, ACT_PATH, 2)
        if cones is not None:
            self._cones(d, np.asarray(cones, float).reshape(-1, 2), xc, yc)
        self._car(d, core, k, xc, yc)
        self._overlay(d, core, k, route)
        self._strip(d, core, info)
        return np.asarray(img, dtype=np.uint8)

    def close(self) -> None:
        if self._fig is not None:
            try:
                import matplotlib.pyplot as plt

                plt.close(self._fig)
            except Exception:
                pass
        self._fig = self._img = None
        self._shown = False

    # -- geometry -----------------------------------------------------------------------------
    def _px(self, pts: np.ndarray, xc: float, yc: float) -> np.ndarray:
        """World points (n, 2) [m] to pixel coordinates (n, 2) of the top view."""
        out = np.empty_like(pts, dtype=float)
        out[:, 0] = self.width / 2 + (pts[:, 0] - xc) * self.ppm
        out[:, 1] = self.view_h / 2 - (pts[:, 1] - yc) * self.ppm
        return out

    def _poly(self, pts: np.ndarray) -> list[tuple[float, float]]:
        return [(float(a), float(b)) for a, b in pts]

    def _road(self, d: ImageDraw.ImageDraw, xc: float, yc: float) -> None:
        half_w = self.width / (2 * self.ppm)
        half_h = self.view_h / (2 * self.ppm)
        j0 = math.floor((yc - half_h - LANE_OFFSET_M) / LANE_WIDTH_M)
        j1 = math.ceil((yc + half_h - LANE_OFFSET_M) / LANE_WIDTH_M)
        period = DASH_M[0] + DASH_M[1]
        x0 = math.floor((xc - half_w) / period) * period
        n = int(math.ceil(2 * half_w / period)) + 2
        starts = x0 + period * np.arange(n)
        for j in range(j0, j1 + 1):
            y = LANE_OFFSET_M + j * LANE_WIDTH_M
            py = self.view_h / 2 - (y - yc) * self.ppm
            for xs in starts:
                a = self.width / 2 + (xs - xc) * self.ppm
                b = a + DASH_M[0] * self.ppm
                d.line([(a, py), (b, py)], fill=LANE, width=2)

    def _route(self, d: ImageDraw.ImageDraw, core: EnvCore, k: int, xc: float, yc: float) -> None:
        """The road of a route near the car: its table rows within :attr:`route_reach_m` of
        the car's station (``C_STATION``), the lane filled (tinted where wet), its edges
        solid and its centre line dashed (fixed along the distance, so motion shows)."""
        sm = core.sm[k]
        n, ds = int(sm[L.SM_PATH_N]), float(sm[L.SM_PATH_DX])
        if n < 2 or not ds > 0:
            return
        j0 = int(core.state[k, L.C_STATION] / ds)
        reach = int(math.ceil(self.route_reach_m / ds))
        lo, hi = max(0, j0 - reach), min(n, j0 + reach + 1)
        if hi - lo < 2:
            return
        seg = core.path[k, lo * L.RT_N:hi * L.RT_N].reshape(hi - lo, L.RT_N)
        psi = seg[:, L.RT_PSI]
        off = ROUTE_HALF_WIDTH_M * np.column_stack((-np.sin(psi), np.cos(psi)))
        centre = seg[:, [L.RT_X, L.RT_Y]]
        left, right = self._px(centre + off, xc, yc), self._px(centre - off, xc, yc)
        mid = self._px(centre, xc, yc)
        # which rows could show: within the view plus a margin (the lane's width)
        pad = 2 * ROUTE_HALF_WIDTH_M * self.ppm
        vis = (mid[:, 0] > -pad) & (mid[:, 0] < self.width + pad) & (mid[:, 1] > -pad) & (mid[:, 1] < self.view_h + pad)
        if not vis.any():
            return
        wet = (seg[:, L.RT_MU] < WET_MU) if sm[L.SM_ROAD_MU] > 0 else np.zeros(hi - lo, np.bool_)
        # filled pieces: a new piece at every wet/dry change and every ROUTE_CHUNK rows
        cuts = set(range(0, hi - lo - 1, ROUTE_CHUNK)) | set((np.flatnonzero(np.diff(wet)) + 1).tolist())
        starts = sorted(cuts)
        ends = starts[1:] + [hi - lo - 1]
        for a, b in zip(starts, ends):
            if b <= a or not vis[a:b + 1].any():
                continue
            poly = np.concatenate((left[a:b + 1], right[a:b + 1][::-1]))
            d.polygon(self._poly(poly), fill=WET_ROAD if wet[a] else BG_ROAD)
        for edge in (left, right):
            d.line(self._poly(edge), fill=LANE, width=2)
        # centre line: dashes along the distance, only those in view
        s = (lo + np.arange(hi - lo)) * ds
        on = (np.mod(s, DASH_M[0] + DASH_M[1]) < DASH_M[0]) & vis
        edges = np.flatnonzero(np.diff(np.concatenate(([0], on.astype(np.int8), [0]))))
        for a, b in zip(edges[0::2], edges[1::2]):
            pts = mid[a:min(b + 1, hi - lo)]
            if pts.shape[0] >= 2:
                d.line(self._poly(pts), fill=LANE, width=2)

    def _polyline(self, d: ImageDraw.ImageDraw, pts: np.ndarray, xc: float, yc: float,
                  color: tuple[int, int, int], width: int) -> None:
        px = self._px(pts, xc, yc)
        m = 4 * self.width  # drop points far outside the view (PIL clips the rest)
        keep = (np.abs(px[:, 0] - self.width / 2) < m) & (np.abs(px[:, 1] - self.view_h / 2) < m)
        px = px[keep]
        if px.shape[0] >= 2:
            d.line(self._poly(px), fill=color, width=width, joint="curve")

    def _cones(self, d: ImageDraw.ImageDraw, cones: np.ndarray, xc: float, yc: float) -> None:
        s = max(3.0, 0.25 * self.ppm)
        for cx, cy in self._px(cones, xc, yc):
            if -s <= cx <= self.width + s and -s <= cy <= self.view_h + s:
                d.polygon([(cx, cy - s), (cx - 0.85 * s, cy + 0.6 * s), (cx + 0.85 * s, cy + 0.6 * s)],
                          fill=CONE, outline=(90, 40, 0))

    def _rect(self, center: np.ndarray, length: float, width: float, theta: float) -> np.ndarray:
        corners = np.array([[length / 2, width / 2], [length / 2, -width / 2],
                            [-length / 2, -width / 2], [-length / 2, width / 2]])
        return center + corners @ _rot(theta).T

    def _car(self, d: ImageDraw.ImageDraw, core: EnvCore, k: int, xc: float, yc: float) -> None:
        veh = core.cfg.vehicle
        st = core.state[k]
        psi = float(st[V.S_PSI])
        delta = float(core.info[k, L.I_DELTA])
        R = _rot(psi)
        cg = np.array([xc, yc])
        length, width = veh.a + veh.b + 1.0, veh.track + 0.3
        body_c = cg + R @ np.array([(veh.a - veh.b) / 2, 0.0])  # 0.5 m overhang each end
        body = self._px(self._rect(body_c, length, width, psi), xc, yc)
        d.polygon(self._poly(body), fill=BODY, outline=BODY_EDGE)
        # windscreen mark: shows which end is the front
        ws = np.array([[veh.a - 0.35, width / 2 - 0.15], [veh.a - 0.35, -width / 2 + 0.15]])
        d.line(self._poly(self._px(cg + ws @ R.T, xc, yc)), fill=BODY_EDGE, width=2)
        half_t = veh.track / 2
        pos = np.array([[veh.a, half_t], [veh.a, -half_t], [-veh.b, half_t], [-veh.b, -half_t]])
        centres = cg + pos @ R.T
        mu = core.mu[k]
        fz = st[V.S_FZ:V.S_FZ + 4]
        fx = st[V.S_FX:V.S_FX + 4]
        fy = st[V.S_FY:V.S_FY + 4]
        wl, ww = 2 * veh.wheel_radius, 0.22
        for i in range(4):
            th = psi + (delta if i < 2 else 0.0)
            wheel = self._px(self._rect(centres[i], wl, ww, th), xc, yc)
            d.polygon(self._poly(wheel), fill=WHEEL, outline=(110, 110, 110))
            c = self._px(centres[i:i + 1], xc, yc)[0]
            rad = max(0.0, float(mu[i] * fz[i])) * FORCE_M_PER_N * self.ppm
            if rad >= 1.0:
                d.ellipse([c[0] - rad, c[1] - rad, c[0] + rad, c[1] + rad], outline=CIRCLE, width=1)
            f = _rot(th) @ np.array([fx[i], fy[i]]) * FORCE_M_PER_N * self.ppm
            tip = (c[0] + f[0], c[1] - f[1])
            n = math.hypot(f[0], f[1])
            if n >= 1.0:
                d.line([(c[0], c[1]), tip], fill=FORCE, width=2)
                ux, uy = f[0] / n, -f[1] / n  # screen direction of the vector
                h = min(6.0, 0.4 * n)
                for sgn in (1.0, -1.0):
                    bx = tip[0] - h * (ux * 0.87 - sgn * uy * 0.5)
                    by = tip[1] - h * (uy * 0.87 + sgn * ux * 0.5)
                    d.line([tip, (bx, by)], fill=FORCE, width=2)

    def _overlay(self, d: ImageDraw.ImageDraw, core: EnvCore, k: int, route: bool = False) -> None:
        info = core.info[k]
        mu = core.mu[k]
        mu_txt = f"{mu[0]:.2f}" if np.all(mu == mu[0]) else "/".join(f"{m:.2f}" for m in mu)
        txt = (f"t {info[L.I_T]:6.2f} s   mu {mu_txt}   steer {math.degrees(info[L.I_DELTA]):5.2f} deg"
               f"   beta {math.degrees(info[L.I_B]):5.2f} deg   e_lat {info[L.I_ELAT]:5.2f} m")
        d.rectangle([0, 0, self.width, 18], fill=(30, 31, 36))
        d.text((6, 3), txt, fill=TEXT, font=self.font)
        # legend and a 5 m scale bar
        y = self.view_h - 12
        d.rectangle([0, y - 10, self.width, self.view_h], fill=(30, 31, 36))
        d.line([(8, y), (28, y)], fill=REF_PATH, width=3)
        d.text((32, y - 7), "reference", fill=TEXT, font=self.font)
        d.line([(100, y), (120, y)], fill=ACT_PATH, width=3)
        d.text((124, y - 7), "actual", fill=TEXT, font=self.font)
        d.line([(180, y), (200, y)], fill=FORCE, width=3)
        d.text((204, y - 7), f"tyre force ({1 / FORCE_M_PER_N / 1000:g} kN/m)", fill=TEXT, font=self.font)
        if route:
            d.rectangle([334, y - 5, 350, y + 4], fill=WET_ROAD)
            d.text((354, y - 7), f"wet (mu < {WET_MU:g})", fill=TEXT, font=self.font)
        x1 = self.width - 10
        x0 = x1 - 5 * self.ppm
        d.line([(x0, y), (x1, y)], fill=TEXT, width=2)
        d.line([(x0, y - 4), (x0, y + 4)], fill=TEXT, width=2)
        d.line([(x1, y - 4), (x1, y + 4)], fill=TEXT, width=2)
        d.text((x0 - 28, y - 7), "5 m", fill=TEXT, font=self.font)

    # -- strip --------------------------------------------------------------------------------
    def _gauge(self, d: ImageDraw.ImageDraw, x0: float, x1: float, y: float, val: float, ref: float,
               lo: float, hi: float, zero: float) -> None:
        def sx(v: float) -> float:
            return x0 + (min(max(v, lo), hi) - lo) / (hi - lo) * (x1 - x0)

        d.rectangle([x0, y - 7, x1, y + 7], outline=DIM)
        a, b = sorted((sx(zero), sx(val)))
        d.rectangle([a, y - 6, b, y + 6], fill=BAR_POS if val >= zero else BAR_NEG)
        r = sx(ref)
        d.line([(r, y - 11), (r, y + 11)], fill=REF_PATH, width=3)

    def _strip(self, d: ImageDraw.ImageDraw, core: EnvCore, info: np.ndarray) -> None:
        top = self.view_h
        d.rectangle([0, top, self.width, self.height], fill=STRIP_BG)
        third = self.width / 3
        for xs in (third, 2 * third):
            d.line([(xs, top + 4), (xs, self.height - 4)], fill=(60, 60, 70), width=1)
        # speed
        u, uref = 3.6 * float(info[L.I_U]), 3.6 * float(info[L.I_UREF])
        x0, x1 = 10, third - 12
        d.text((x0, top + 6), "speed [km/h]", fill=DIM, font=self.font)
        d.text((x0, top + 24), f"{u:6.1f}", fill=TEXT, font=self.font_big)
        d.text((x0 + 70, top + 28), f"ref {uref:6.1f}", fill=REF_PATH, font=self.font)
        hi = max(50.0, 1.25 * max(u, uref))
        self._gauge(d, x0, x1, top + 66, u, uref, 0.0, hi, 0.0)
        d.text((x0, top + 78), "0", fill=DIM, font=self.font)
        d.text((x1 - 24, top + 78), f"{hi:.0f}", fill=DIM, font=self.font)
        # yaw rate
        r, rref = float(info[L.I_R]), float(info[L.I_RREF])
        x0, x1 = third + 10, 2 * third - 12
        d.text((x0, top + 6), "yaw rate [rad/s]", fill=DIM, font=self.font)
        d.text((x0, top + 24), f"{r:+6.3f}", fill=TEXT, font=self.font_big)
        d.text((x0 + 78, top + 28), f"ref {rref:+6.3f}", fill=REF_PATH, font=self.font)
        lim = max(0.6, 1.2 * max(abs(r), abs(rref)))
        self._gauge(d, x0, x1, top + 66, r, rref, -lim, lim, 0.0)
        d.text((x0, top + 78), f"-{lim:.1f}", fill=DIM, font=self.font)
        d.text((x1 - 22, top + 78), f"+{lim:.1f}", fill=DIM, font=self.font)
        # motor torques
        tq = info[L.I_TQ:L.I_TQ + 4]
        tpk = float(core.cp[L.CP_TPEAK]) if core.cp[L.CP_TPEAK] > 0 else max(1.0, float(np.abs(tq).max()))
        x0 = 2 * third + 10
        d.text((x0, top + 6), f"motor torque [N m] (+-{tpk:.0f})", fill=DIM, font=self.font)
        y_mid, half = top + 52, 22
        bw = (self.width - x0 - 10) / 4
        d.line([(x0, y_mid), (self.width - 10, y_mid)], fill=DIM, width=1)
        for i, name in enumerate(("FL", "FR", "RL", "RR")):
            bx = x0 + i * bw
            h = float(np.clip(tq[i] / tpk, -1.0, 1.0)) * half
            a, b = sorted((y_mid, y_mid - h))
            d.rectangle([bx + 6, a, bx + bw - 26, b], fill=BAR_POS if tq[i] >= 0 else BAR_NEG)
            d.text((bx + bw - 24, y_mid - 14), name, fill=DIM, font=self.font)
            d.text((bx + 2, top + 78), f"{tq[i]:+.0f}", fill=TEXT, font=self.font)

    # -- human window ---------------------------------------------------------------------------
    def _show(self, frame: np.ndarray) -> None:
        try:
            import matplotlib.pyplot as plt

            if self._fig is None or not plt.fignum_exists(self._fig.number):
                self._fig = plt.figure(figsize=(self.width / 100, self.height / 100), dpi=100)
                ax = self._fig.add_axes((0, 0, 1, 1))
                ax.set_axis_off()
                self._img = ax.imshow(frame, interpolation="nearest")
                try:
                    self._fig.canvas.manager.set_window_title("otd_gym EVEnv")
                except AttributeError:
                    pass
                plt.show(block=False)
            else:
                self._img.set_data(frame)
            self._fig.canvas.draw_idle()
            self._fig.canvas.flush_events()
        except Exception:  # no usable window after all: stay silent from now on
            self._human_ok = False
            self.close()
            return
        wait = 1.0 / self.fps - (time.perf_counter() - self._last)
        if wait > 0:
            time.sleep(wait)
        self._last = time.perf_counter()
