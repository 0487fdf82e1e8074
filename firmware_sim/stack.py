"""The cascaded MPC flight stack (paper Section 4.2, Figure 4) around three control laws.

Loops (each at its ``spec.Ts``; run outer to inner in the same tick):

- altitude (``quadrotor.altitude``): state ``[z, zdot]`` from mocap z and the filtered-difference
  velocity; references z over its horizon; output U1 (N).
- x-y (``quadrotor.xy``): state ``[x, xdot, y, ydot]``; references x, y; outputs
  ``[theta_d, phi_d]`` which, through ``cfg.cascade`` (``into = [1, 0]``), become the attitude
  MPC's references for theta and phi.
- attitude (``quadrotor.attitude``): state ``[phi, p, theta, q, psi, r]`` (IMU roll, pitch and
  body rates, mocap yaw); references phi, theta from the x-y MPC and psi = 0; outputs U2..U4.

References over a horizon: with ``sim.preview`` the trajectory's known future at
``t + (i+1) Ts``, i = 0..N-1; otherwise the current reference held over the horizon. With
``sim.attitude_reference = "planned"`` the attitude horizon follows the x-y MPC's planned moves
(``law.plan``, zero-order hold at the x-y rate, resampled at the attitude rate, last move held
past its horizon); with ``"held"`` the current x-y command is held.

Each ``law.solve`` is timed (the harness holds it against the loop's budget). A status < 0 is a
rejected (bad) input: the law's safe output is applied as it returned it, and the status counted.

With ``record=True`` the stack keeps every solve's instance in ``self.instances`` as tuples
``(controller name, x, w, ud, u, status)`` (the recorded instance sequence of a flight, for
replaying it through another build, e.g. float vs double).
"""

from __future__ import annotations

import math
import time

import numpy as np

from mpcgen.config import Config

from .harness import Loop, budget_us
from .scenarios import Scenario
from .sensors import _ticks

MODELS = ("quadrotor.altitude", "quadrotor.xy", "quadrotor.attitude")
clock = time.perf_counter_ns  # the solve timer (a module attribute, so tests can replace it)


class MPCStack:
    """The cascaded MPC; ``laws`` maps controller name -> law (``python_laws`` or ``c_laws``)."""

    kind = "mpc"

    def __init__(self, cfg: Config, laws: dict, scenario: Scenario, name: str = "mpc",
                 record: bool = False):
        self.name = name
        self.instances: list | None = [] if record else None
        self.cfg, self.scenario = cfg, scenario
        specs = []
        for m in MODELS:
            spec = cfg.controller_for(m)
            if spec is None:
                raise ValueError(f"the MPC stack needs a controller with model {m!r}")
            if spec.name not in laws:
                raise ValueError(f"no law for controller {spec.name!r}")
            specs.append(spec)
        self.alt, self.xy, self.att = specs
        self.laws = {s.name: laws[s.name] for s in specs}
        # cascade: input j of xy -> output into[j] of attitude
        into = (1, 0)
        for link in cfg.cascade:
            if link.source == self.xy.name and link.target == self.att.name:
                into = link.into
        self.into = tuple(into)
        dt = cfg.sim.physics_dt
        self.dt = dt
        self.loops = [
            Loop(s.name, _ticks(s.Ts, dt, f"controllers.{s.name}.Ts", f"controllers.{s.name}.Ts", s.Ts), fn, ap,
                 budget_us(cfg, s.name, s.Ts))
            for s, fn, ap in (
                (self.alt, self._alt, self._apply_alt),
                (self.xy, self._xy, self._apply_xy),
                (self.att, self._att, self._apply_att),
            )
        ]
        self._reset_outputs()

    def _reset_outputs(self) -> None:
        self.U1 = float(np.clip(self.alt.u_ref, self.alt.u_min, self.alt.u_max)[0])
        self.ang_cmd = np.zeros(self.xy.nu)
        self.xy_plan = np.zeros((self.xy.N, self.xy.nu))
        self.xy_t = 0.0
        self.tau = np.zeros(3)

    def reset(self, sensors, x0) -> None:
        self.sensors = sensors
        self._reset_outputs()

    # ---------------------------------------------------------------------------------------
    def _horizon(self, t: float, spec) -> np.ndarray:
        """Reference times of a horizon: t + (i+1) Ts with preview, else t held."""
        if self.cfg.sim.preview:
            return t + spec.Ts * np.arange(1, spec.N + 1)
        return np.full(spec.N, t)

    def _timed(self, spec, x, w):
        law = self.laws[spec.name]
        t0 = clock()
        u, status = law.solve(x, w, spec.u_ref)
        ns = clock() - t0
        u = np.array(u, dtype=float).ravel()
        if self.instances is not None:
            self.instances.append((spec.name, np.array(x, float), np.array(w, float),
                                   np.array(spec.u_ref, float), u.copy(), int(status)))
        return u, int(status), ns

    def _alt(self, tick: int, t: float):
        s = self.sensors
        x = np.array([s.pos[2], s.vel[2]])
        w = self.scenario.position(self._horizon(t, self.alt))[:, 2].copy()
        u, st, ns = self._timed(self.alt, x, w)
        return u, st, ns

    def _apply_alt(self, u) -> None:
        self.U1 = float(u[0])

    def _xy(self, tick: int, t: float):
        s = self.sensors
        x = np.array([s.pos[0], s.vel[0], s.pos[1], s.vel[1]])
        w = self.scenario.position(self._horizon(t, self.xy))[:, 0:2].ravel()
        u, st, ns = self._timed(self.xy, x, w)
        plan = None
        if self.cfg.sim.attitude_reference == "planned":
            plan = np.asarray(self.laws[self.xy.name].plan, float).reshape(self.xy.N, self.xy.nu)
        return (u, plan, t), st, ns

    def _apply_xy(self, out) -> None:
        u, plan, t = out
        self.ang_cmd = u
        if plan is not None:
            self.xy_plan, self.xy_t = plan, t

    def attitude_references(self, t: float) -> np.ndarray:
        """The attitude MPC's reference horizon (N, ny) at time ``t``."""
        spec = self.att
        W = np.zeros((spec.N, spec.ny))
        if self.cfg.sim.attitude_reference == "planned":
            times = t + spec.Ts * np.arange(1, spec.N + 1)
            m = np.floor((times - self.xy_t) / self.xy.Ts + 1e-9).astype(int)
            moves = self.xy_plan[np.clip(m, 0, self.xy.N - 1)]
        else:
            moves = np.tile(self.ang_cmd, (spec.N, 1))
        for j, k in enumerate(self.into):
            W[:, k] = moves[:, j]
        return W  # psi reference stays 0

    def _att(self, tick: int, t: float):
        s = self.sensors
        x = np.array([s.att[0], s.rates[0], s.att[1], s.rates[1],
                      math.remainder(s.yaw, 2 * math.pi), s.rates[2]])
        w = self.attitude_references(t).ravel()
        return self._timed(self.att, x, w)

    def _apply_att(self, u) -> None:
        self.tau = u

    def command(self) -> np.ndarray:
        return np.array([self.U1, self.tau[0], self.tau[1], self.tau[2]])
