"""External forces on the plant: the wind gust of scenario 3 (a free-jet estimate of the paper's blower).

A gust over ``[start, end]`` is a force in the x-y plane at ``sim.gust_direction_deg`` with
magnitude ``F(t) = sim.gust_force * env(t) * (1 + n(t))``:

- ``env`` rises with a 1-cos ramp over ``sim.gust_ramp`` seconds after ``start`` and falls with
  a 1-cos ramp over the last ``sim.gust_ramp`` seconds before ``end``;
- ``n`` is coloured noise: an Ornstein-Uhlenbeck process with time constant ``sim.gust_tau`` and
  stationary standard deviation ``sim.gust_noise / 2``, clipped to ``+-sim.gust_noise`` (so
  "+-25 %" is its 2-sigma band and a hard bound).

Intervals (Table 5 of the paper): the paper applied the blower over 7.005-22.965 s to the PIV
flight and 9.645-23 s to the MPC flight. By default (``sim.gust_intervals = "common"``) every
controller gets the same gust over 7.005-23 s, the union of both rows, with the same noise
sequence (same seed), so the comparison is fair. ``"table5"`` uses each controller's own row
(PIV's for ``piv`` and ``piv_stock``).

The two rows differ only because the paper's two flights were two experiments with the blower
switched by hand; nothing about a controller sets them. A baseline the paper did not fly
(``se3``, ``px4``) gets the row of the paper's baseline flight, the PIV's: the same gust as the other
baselines, and the longer of the two (it starts 2.6 s earlier), so no baseline is given an
easier gust than the one the MPC is compared against in the paper.
"""

from __future__ import annotations

import math

import numpy as np

from mpcgen.config.types import SimSettings

TABLE5 = {"piv": (7.005, 22.965), "mpc": (9.645, 23.0)}
TABLE5_ROW = {"mpc": "mpc", "piv": "piv", "se3": "piv", "px4": "piv"}  # controller kind -> its Table 5 row
COMMON = (7.005, 23.0)


def gust_interval(sim: SimSettings, controller: str) -> tuple[float, float]:
    """The gust interval a wind flight of a controller of kind ``controller`` uses."""
    if sim.gust_intervals == "common":
        return COMMON
    if sim.gust_intervals == "table5":
        return TABLE5[TABLE5_ROW.get(controller, "piv")]
    raise ValueError(f'sim.gust_intervals: got {sim.gust_intervals!r}, expected "common" or "table5"')


def gust_envelope(t: np.ndarray, start: float, end: float, ramp: float) -> np.ndarray:
    """0..1 envelope: 1-cos ramps up after ``start`` and down before ``end``."""
    t = np.asarray(t, float)
    ramp = max(min(ramp, 0.5 * (end - start)), 1e-9)
    up = np.clip((t - start) / ramp, 0.0, 1.0)
    down = np.clip((end - t) / ramp, 0.0, 1.0)
    return 0.5 * (1 - np.cos(np.pi * up)) * 0.5 * (1 - np.cos(np.pi * down))


def gust_force(sim: SimSettings, n_ticks: int, interval: tuple[float, float],
               rng: np.random.Generator) -> np.ndarray:
    """External force on the plant for ticks 0..n_ticks-1, shape (n_ticks, 3), in N."""
    dt = sim.physics_dt
    t = np.arange(n_ticks) * dt
    env = gust_envelope(t, interval[0], interval[1], sim.gust_ramp)
    a = math.exp(-dt / sim.gust_tau)
    sigma = sim.gust_noise / 2.0
    w = rng.normal(0.0, sigma * math.sqrt(1 - a * a), n_ticks)
    n = np.empty(n_ticks)
    acc = rng.normal(0.0, sigma)
    for i in range(n_ticks):  # OU process, exact discretisation
        acc = a * acc + w[i]
        n[i] = acc
    n = np.clip(n, -sim.gust_noise, sim.gust_noise)
    mag = sim.gust_force * env * (1.0 + n)
    ang = math.radians(sim.gust_direction_deg)
    F = np.zeros((n_ticks, 3))
    F[:, 0] = mag * math.cos(ang)
    F[:, 1] = mag * math.sin(ang)
    return F
