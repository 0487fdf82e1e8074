"""The paper's three flight scenarios as reference generators.

- ``helix`` (66): ``x = sin(0.5 t)``, ``y = cos(0.5 t)``, ``z = h0 + 0.5 sin(0.05 t)``, flown around
  the take-off altitude ``h0 = sim.takeoff_altitude`` (the printed z starts at 0 and goes
  negative after 63 s); 10,039 samples of 5 ms (50.19 s).
- ``lemniscate`` (67): ``x = 2 cos(t/45)``, ``y = sin(2t/45)``, ``z = sim.lemniscate_altitude``;
  9,026 samples (45.125 s).
- ``wind`` (68): hover at (-1.987, 0.21, 0.753) m for ``sim.wind_duration`` s with the gust of
  :mod:`firmware_sim.disturbances`.

``Scenario.reference(t)`` returns position, velocity and acceleration (each (..., 3)) at any
time (vectorised), so a controller can get the future over its horizon (preview).
The flight starts hovering at ``reference(0)`` position, at rest.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from mpcgen.config import SimSettings

LOG_DT = 0.005
SAMPLES = {"helix": 10039, "lemniscate": 9026}
WIND_POINT = (-1.987, 0.21, 0.753)
NAMES = ("helix", "lemniscate", "wind")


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
    else:
        raise ValueError(f"unknown scenario {name!r}, expected one of {NAMES}")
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
