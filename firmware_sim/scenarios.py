"""The paper's three flight scenarios as reference generators.

- ``helix`` (66): ``x = sin(0.5 t)``, ``y = cos(0.5 t)``, ``z = h0 + 0.5 sin(0.05 t)``, flown around
  the take-off altitude ``h0 = sim.takeoff_altitude`` (the printed z starts at 0 and goes
  negative after 63 s); 10,039 samples of 5 ms (50.19 s).
- ``lemniscate`` (67): ``x = 2 cos(t/45)``, ``y = sin(2t/45)``, ``z = sim.lemniscate_altitude``;
  9,026 samples (45.125 s).
- ``wind`` (68): hover at (-1.987, 0.21, 0.753) m for ``sim.wind_duration`` s with the gust of
  :mod:`firmware_sim.world.disturbances`.

Aggressive scenarios (:data:`AGGRESSIVE`; not the paper's): where the tilt and thrust limits bind
and the future matters. Each starts hovering at rest at its reference's start, and none asks for
more than the vehicle has (34 N of thrust, 1.504 kg: 22.6 m/s^2 along the body axis).

- ``figure8_fast``: a 3-D figure-eight in a 4 x 3 x 2 m room, ``x = 2 sin th``,
  ``y = 1.5 sin 2 th``, ``z = h0 + 0.5 + 0.5 sin th``, its phase rate ramped from 0 to 0.85 rad/s
  over 4 s (quintic smoothstep: the reference starts at rest, its acceleration continuous),
  then two laps (20 s). Peak speed 3.1 m/s, peak horizontal acceleration 4.5 m/s^2: 25 deg of
  tilt, just under the x-y MPC's per-axis bound (0.45 rad: 4.7 m/s^2 on one axis).
  Why: a fast smooth path, every axis moving, tilt near the MPC's bound.
- ``step_climb``: hover 2 s, then 2 m sideways (1.6 m in x, 1.2 m in y) and 1.5 m up in
  1.5 s on a minimum-jerk (quintic) profile, then hover to 8 s. Peak lateral speed 2.5 m/s,
  lateral acceleration 5.1 m/s^2, vertical 3.8 m/s^2: while braking the climb, the lateral
  deceleration needs 41 deg of tilt (the per-axis bound of the MPC allows 26 deg on each
  axis, the PX4 and SE(3) limit is 45 deg). Why: a large repositioning where the tilt limits
  bind; the reference is smooth (no jump to preview) but too fast to follow exactly.
- ``helix_gust``: the helix flown through the wind scenario's gust (same interval and noise,
  :mod:`firmware_sim.world.disturbances`), 30 s. Why: tracking and disturbance rejection at once
  (the paper's wind scenario is a hover).
- ``minsnap_gates``: a minimum-snap path (a C^6 degree-7 spline through the gates, at rest at
  both ends: the minimiser of the integral of the squared snap for the given times) through
  six gates of a 4 x 3 x 2 m room and back, its times scaled so the peak speed is 3.0 m/s,
  then 2 s of hover (9.7 s). Peak acceleration 7.2 m/s^2 (6.0 on the y axis alone; 41 deg of
  tilt). Why: the kind of path a racing planner sends, speed and acceleration changing
  everywhere, beyond the MPC's per-axis bound and near the 45 deg of PX4 and SE(3).

``Scenario.reference(t)`` returns position, velocity and acceleration (each (..., 3)) at any
time (vectorised), so a controller can get the future over its horizon (preview).
The flight starts hovering at ``reference(0)`` position, at rest.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, replace

import numpy as np
from scipy.interpolate import make_interp_spline

from mpcgen.config.types import SimSettings

LOG_DT = 0.005
SAMPLES = {"helix": 10039, "lemniscate": 9026}
WIND_POINT = (-1.987, 0.21, 0.753)
NAMES = ("helix", "lemniscate", "wind")  # the paper's scenarios
AGGRESSIVE = ("figure8_fast", "step_climb", "helix_gust", "minsnap_gates")
ALL = NAMES + AGGRESSIVE

FIG8_RATE, FIG8_RAMP, FIG8_DURATION = 0.85, 4.0, 20.0  # rad/s, s, s
STEP_START, STEP_TIME, STEP_DURATION = 2.0, 1.5, 8.0  # s
STEP_MOVE = (1.6, 1.2, 1.5)  # m: 2 m sideways, 1.5 m up
HELIX_GUST_DURATION = 30.0  # s: the gust's 7-23 s and its decay
# gates of a 4 x 3 x 2 m room (m, relative to (0, 0, h0)); the path starts and ends at the first
GATES = ((0.0, 0.0, 0.0), (1.35, -1.0, 0.4), (1.45, 1.0, 0.9), (0.0, 0.3, 0.5),
         (-1.45, 1.1, 0.2), (-1.35, -1.1, 0.8), (0.0, -0.4, 0.3), (0.0, 0.0, 0.0))
MINSNAP_SPEED, MINSNAP_HOVER = 3.0, 2.0  # m/s peak speed, s of hover after the path


def smoothstep_phase(t, rate: float, ramp: float):
    """Phase ``th`` and its first two derivatives for a phase rate ramped from 0 to ``rate``
    over ``ramp`` seconds by the quintic smoothstep ``s(u) = 10u^3 - 15u^4 + 6u^5``."""
    t = np.asarray(t, float)
    u = np.clip(t / ramp, 0.0, 1.0)
    s = u**3 * (10 - 15 * u + 6 * u * u)
    ds = 30 * u * u * (1 - u) ** 2 / ramp
    S = ramp * u**4 * (2.5 - 3 * u + u * u)  # integral of s over [0, min(t, ramp)]
    th = rate * (S + np.maximum(t - ramp, 0.0))
    return th, rate * s, rate * ds


def minimum_jerk(t, t0: float, T: float):
    """Fraction ``q`` of a minimum-jerk (quintic) move from ``t0`` over ``T`` seconds, and its
    first two time derivatives."""
    u = np.clip((np.asarray(t, float) - t0) / T, 0.0, 1.0)
    q = u**3 * (10 - 15 * u + 6 * u * u)
    dq = 30 * u * u * (1 - u) ** 2 / T
    ddq = 60 * u * (1 - u) * (1 - 2 * u) / T**2
    return q, dq, ddq


@functools.lru_cache(maxsize=4)
def minsnap_spline(h0: float, speed: float = MINSNAP_SPEED):
    """The minimum-snap path through :data:`GATES` (offset to altitude ``h0``): a degree-7
    spline interpolating the gates with the 6th derivative continuous and velocity,
    acceleration and jerk zero at both ends, which is the minimiser of the integral of the
    squared snap over those times. Segment times are proportional to the square roots of the
    gates' distances (times proportional to the distances overshoot the room by metres), then
    all scaled so the peak speed is ``speed``. Returns ``(spline, duration)``."""
    P = np.array(GATES, float) + np.array([0.0, 0.0, h0])
    d = np.linalg.norm(np.diff(P, axis=0), axis=1)
    knots = np.concatenate([[0.0], np.cumsum(np.sqrt(d))])
    bc = ([(1, np.zeros(3)), (2, np.zeros(3)), (3, np.zeros(3))],) * 2
    spl = make_interp_spline(knots, P, k=7, bc_type=bc)
    tt = np.linspace(0.0, knots[-1], 4001)
    vmax = float(np.max(np.linalg.norm(spl(tt, 1), axis=1)))
    scale = vmax / speed  # time stretch: speeds scale as 1 / scale
    spl = make_interp_spline(knots * scale, P, k=7, bc_type=bc)
    return spl, float(knots[-1] * scale)


@dataclass(frozen=True)
class Scenario:
    name: str
    duration: float  # s; log samples at 0, 5 ms, ..., duration
    kind: str
    h0: float
    wind: bool

    def reference(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Reference position, velocity, acceleration at time(s) ``t``; each of shape t.shape + (3,)."""
        t = np.asarray(t, float)
        z0 = np.zeros_like(t)
        if self.kind == "helix":
            p = np.stack([np.sin(0.5 * t), np.cos(0.5 * t), self.h0 + 0.5 * np.sin(0.05 * t)], -1)
            v = np.stack([0.5 * np.cos(0.5 * t), -0.5 * np.sin(0.5 * t),
                          0.025 * np.cos(0.05 * t)], -1)
            a = np.stack([-0.25 * np.sin(0.5 * t), -0.25 * np.cos(0.5 * t),
                          -0.00125 * np.sin(0.05 * t)], -1)
        elif self.kind == "lemniscate":
            w1, w2 = 1.0 / 45.0, 2.0 / 45.0
            p = np.stack([2 * np.cos(w1 * t), np.sin(w2 * t), z0 + self.h0], -1)
            v = np.stack([-2 * w1 * np.sin(w1 * t), w2 * np.cos(w2 * t), z0], -1)
            a = np.stack([-2 * w1 * w1 * np.cos(w1 * t), -w2 * w2 * np.sin(w2 * t), z0], -1)
        elif self.kind == "figure8":
            th, w, dw = smoothstep_phase(t, FIG8_RATE, FIG8_RAMP)
            s1, c1, s2, c2 = np.sin(th), np.cos(th), np.sin(2 * th), np.cos(2 * th)
            g = np.stack([2 * s1, 1.5 * s2, 0.5 + 0.5 * s1], -1)  # p(th) - (0, 0, h0)
            g1 = np.stack([2 * c1, 3 * c2, 0.5 * c1], -1)
            g2 = np.stack([-2 * s1, -6 * s2, -0.5 * s1], -1)
            p = g + np.array([0.0, 0.0, self.h0])
            v = g1 * w[..., None]
            a = g2 * (w * w)[..., None] + g1 * dw[..., None]
        elif self.kind == "step":
            q, dq, ddq = minimum_jerk(t, STEP_START, STEP_TIME)
            D = np.array(STEP_MOVE)
            p = q[..., None] * D + np.array([0.0, 0.0, self.h0])
            v = dq[..., None] * D
            a = ddq[..., None] * D
        elif self.kind == "minsnap":
            spl, T = minsnap_spline(self.h0)
            tc = np.clip(t, 0.0, T)
            moving = ((t >= 0.0) & (t <= T))[..., None]
            p = spl(tc)
            v = np.where(moving, spl(tc, 1), 0.0)
            a = np.where(moving, spl(tc, 2), 0.0)
        elif self.kind == "hover":
            p = np.stack([z0 + WIND_POINT[0], z0 + WIND_POINT[1], z0 + WIND_POINT[2]], -1)
            v = np.stack([z0, z0, z0], -1)
            a = v.copy()
        else:  # pragma: no cover
            raise ValueError(self.kind)
        return p, v, a

    def position(self, t) -> np.ndarray:
        return self.reference(t)[0]

    @property
    def samples(self) -> int:
        return int(round(self.duration / LOG_DT)) + 1


def scenario(name: str, sim: SimSettings, duration: float | None = None) -> Scenario:
    """The named scenario; ``duration`` (s) shortens it (tests)."""
    if name == "helix":
        s = Scenario("helix", (SAMPLES["helix"] - 1) * LOG_DT, "helix", sim.takeoff_altitude, False)
    elif name == "lemniscate":
        s = Scenario("lemniscate", (SAMPLES["lemniscate"] - 1) * LOG_DT, "lemniscate",
                     sim.lemniscate_altitude, False)
    elif name == "wind":
        s = Scenario("wind", sim.wind_duration, "hover", WIND_POINT[2], True)
    elif name == "figure8_fast":
        s = Scenario(name, FIG8_DURATION, "figure8", sim.takeoff_altitude, False)
    elif name == "step_climb":
        s = Scenario(name, STEP_DURATION, "step", sim.takeoff_altitude, False)
    elif name == "helix_gust":
        s = Scenario(name, HELIX_GUST_DURATION, "helix", sim.takeoff_altitude, True)
    elif name == "minsnap_gates":
        T = minsnap_spline(sim.takeoff_altitude)[1]
        s = Scenario(name, round((T + MINSNAP_HOVER) / LOG_DT) * LOG_DT, "minsnap",
                     sim.takeoff_altitude, False)
    else:
        raise ValueError(f"unknown scenario {name!r}, expected one of {ALL}")
    if duration is not None:
        s = Scenario(s.name, float(duration), s.kind, s.h0, s.wind)
    return s


def flight_scenario(name: str, sim: SimSettings, duration: float | None = None, *,
                    wind: bool = False) -> Scenario:
    """The scenario a campaign flight flies: a named one, or ``"hover"`` (the wind scenario's
    hover point without its gust); ``wind`` turns the gust on where the scenario has none."""
    if name == "hover":
        sc = replace(scenario("wind", sim, duration), name="hover", wind=False)
    else:
        sc = scenario(name, sim, duration)
    return replace(sc, wind=True) if wind and not sc.wind else sc
