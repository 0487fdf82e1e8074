"""The PIV baselines on an idealised plant: what a "quick prototype" sees (see :mod:`.piv`).

Not part of the SIL. It flies the *same* :class:`~firmware_sim.flight.piv.PIV` code as the SIL, but on
the plant of a quick numpy prototype: a rigid body driven by U1..U4 directly
(no motors, hence no motor lag and no per-rotor thrust or PWM limits), exact state feedback
(no noise, no latency, the true velocity), fixed-step RK4, the PIV at ``rate`` Hz with the
integration step ``dt``. Drag is the config's (``drag=False`` removes it).

On this plant the x axis of the paper's PIV (Table 3 as printed) is still unstable, but its
oscillation is held by the controller's own saturations in a limit cycle, so a helix "RMSE"
comes out: ``python -m firmware_sim.flight.piv_ideal config.toml`` prints the table of readings.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys

import numpy as np

from firmware_sim.flight.piv import PIV
from firmware_sim.flight.stepping import Measurements
from firmware_sim.metrics import rmse_xyz
from firmware_sim.scenarios import LOG_DT, scenario
from mpcgen.config.loader import load
from mpcgen.config.types import Config


def perfect(x: np.ndarray, frame: int) -> Measurements:
    """The true state as measurements (position, yaw, velocity, roll/pitch, body rates)."""
    return Measurements(position=x[0:3], yaw=float(x[8]), frame=frame, velocity=x[3:6],
                        attitude=x[6:8], rates=x[9:12])


def rigid_body(x: np.ndarray, U: np.ndarray, m: float, g: float, J: np.ndarray,
               kd_lin: np.ndarray, kd_ang: np.ndarray) -> np.ndarray:
    """``xdot`` of ``[pos, vel, phi theta psi, p q r]`` under thrust U1 and torques U2..U4 (the
    plant of :mod:`.plant` without motors, battery and rotor gyroscopics)."""
    vel, (ph, th, ps), om = x[3:6], x[6:9], x[9:12]
    cf, sf, ct, st, cp, sp = (math.cos(ph), math.sin(ph), math.cos(th), math.sin(th),
                              math.cos(ps), math.sin(ps))
    zb = np.array([cp * st * cf + sp * sf, sp * st * cf - cp * sf, ct * cf])
    acc = (zb * U[0] - kd_lin * vel) / m - np.array([0.0, 0.0, g])
    p, q, r = om
    eta = np.array([p + (sf * q + cf * r) * st / ct, cf * q - sf * r, (sf * q + cf * r) / ct])
    omd = (U[1:4] - np.cross(om, J * om) - kd_ang * om) / J
    return np.concatenate([vel, acc, eta, omd])


def fly_ideal(cfg: Config, scenario_name: str = "helix", *, form: str = "paper",
              rate_derivative: bool = False, rate: float = 500.0, dt: float = 0.001,
              inertia=None, drag: bool = True, duration: float | None = None) -> dict:
    """Fly a PIV on the ideal plant; returns the RMSE (69) on 5 ms samples (keys x, y, z,
    xyz), ``"max_pitch_deg"`` and ``"finite"``."""
    sim = dataclasses.replace(cfg.sim, physics_dt=dt, piv_rate=rate)
    c = dataclasses.replace(cfg, sim=sim)
    sc = scenario(scenario_name, sim, duration)
    v = cfg.vehicle
    J = np.array(v.inertia if inertia is None else inertia, float)
    kl = np.array(v.drag_linear, float) if drag else np.zeros(3)
    ka = np.array(v.drag_angular, float) if drag else np.zeros(3)
    ctl = PIV(c, sc, form, rate_derivative=rate_derivative)
    x = np.zeros(12)
    x[0:3] = sc.position(0.0)
    ctl.reset(perfect(x, 0))
    n = int(round(sc.duration / dt))
    log_every = int(round(LOG_DT / dt))
    f = lambda x, U: rigid_body(x, U, v.mass, v.g, J, kl, ka)
    E, pitch = [], 0.0
    for k in range(n + 1):
        U = ctl.step(k * dt, perfect(x, k))  # the PIV runs when its period is due
        if k % log_every == 0:
            E.append(sc.position(k * dt) - x[0:3])
        if not np.all(np.isfinite(x)) or abs(x[2]) > 1e3:
            return {"x": math.inf, "y": math.inf, "z": math.inf, "xyz": math.inf,
                    "max_pitch_deg": math.inf, "finite": False}
        pitch = max(pitch, abs(x[7]))
        if k < n:
            k1 = f(x, U)
            k2 = f(x + dt / 2 * k1, U)
            k3 = f(x + dt / 2 * k2, U)
            k4 = f(x + dt * k3, U)
            x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    E = np.array(E)
    r = rmse_xyz(np.zeros_like(E), E)
    r.update(max_pitch_deg=math.degrees(pitch), finite=True)
    return r


READINGS = {
    "as printed, 500 Hz": {},
    "200 Hz stabilizer": {"rate": 200.0},
    "with -Kv_rate omega_dot": {"rate_derivative": True},
    "model inertia": {"inertia": "model"},
    "no drag": {"drag": False},
}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m firmware_sim.flight.piv_ideal", description=__doc__)
    p.add_argument("config")
    p.add_argument("--form", default="paper", choices=("paper", "stock"))
    a = p.parse_args(argv)
    cfg = load(a.config)
    print(f"{'reading':<26} {'scenario':<11} {'x':>6} {'y':>6} {'z':>6} {'3-D':>6} {'max pitch':>9}")
    for name, kw in READINGS.items():
        kw = dict(kw)
        if kw.get("inertia") == "model":
            kw["inertia"] = cfg.vehicle.model_inertia
        for s in ("helix", "lemniscate"):
            r = fly_ideal(cfg, s, form=a.form, **kw)
            print(f"{name:<26} {s:<11} {r['x']:6.3f} {r['y']:6.3f} {r['z']:6.3f} {r['xyz']:6.3f} "
                  f"{r['max_pitch_deg']:8.1f}°", flush=True)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
