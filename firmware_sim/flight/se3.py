"""The geometric SE(3) tracking baseline (Lee, Leok and McClamroch 2010, "Geometric tracking
control of a quadrotor UAV on SE(3)"), flown in the SIL beside the MPC and the PIV baselines.

One loop at ``rate`` (default ``sim.piv_rate``, 200 Hz: the rate the PIV baselines' commander
and stabilizer run at on the same flight computer, above the 120 Hz motion capture that bounds
the position loop and well above the attitude loop's ~20 rad/s, so the sample-and-hold costs
little phase; ``tools/tune_se3.py --rates`` shows how the error moves with it). Same
sensors as the other controllers: mocap position and yaw (with their latency), the stack's
filtered-difference velocity, IMU roll, pitch and body rates; the output ``[U1, tau]`` goes
through the same T_m / battery-compensation chain.

Position (inertial frame, z up), with ``e_x = x - x_r``, ``e_v = v - v_r``::

    F = -kx e_x - kv e_v + m g e3 + m a_r + D v_r

With ``align`` (default), each measurement is compared with the reference at the time it
describes, not at the loop's time: the position with ``x_r(t - age_x)``, ``age_x`` the mocap
latency plus half a mocap period (the mean age of the latest frame at a loop tick); the
velocity with ``v_r(t - age_v)``, ``age_v = age_x + 1 / (2 pi sim.velocity_filter_hz)`` (the
low-pass's group delay) ``+`` half a mocap period (the backward difference). All three numbers
are the stack's own configuration. Without it, a drone tracking perfectly would see itself
behind the reference by ``v age`` and be pushed ahead of it.

``D v_r`` (``drag_ff``) feeds forward the vehicle's linear drag ``vehicle.drag_linear`` at the
reference velocity (a known term of the vehicle's model, as the MPC's models may carry it).
``F`` is limited to a tilt of ``tilt_max`` from e3 (the horizontal part is scaled down, the
vertical part kept) and ``U1 = F . R e3``, clipped to ``[0, 4 vehicle.thrust_max]``.

With ``integral`` (``Ki`` s^-3, default 0: Lee et al. have none; controller ``se3i`` flies
:data:`KI_SE3I`), ``F`` gains ``- m Ki int(e_x) dt``, the integral limited so that
``Ki |int e_x|`` stays within ``integral_limit`` (m/s^2, default 2: 3 N on the QDrone, above
the 2.5 N gust) and held (not grown) on a tick whose tilt or thrust limit binds
(conditional integration, the usual anti-windup). A loop tick whose tilt or thrust limit binds
reports status 1 (as an MPC solve with a bound active), else 0.

Attitude: ``b3d = F / |F|``, ``b1d`` from the reference yaw (0) projected onto the plane normal
to ``b3d``; ``Rd = [b2d x b3d, b3d x b1c / |.|, b3d]``. Errors on SO(3)::

    e_R = 1/2 vee(Rd^T R - R^T Rd),  e_W = W - R^T Rd W_d
    tau = -kR e_R - kW e_W + W x J W - J (hat(W) R^T Rd W_d - R^T Rd dW_d)

clipped to the vehicle's torque limits (the PIV's, Quanser's stock). Written as
``kW (w_sp - e_W)`` with the rate set-point ``w_sp = -(KR / KW) e_R``, which is the same law,
``w_sp`` is limited in norm to ``rate_max`` (default the PIV's 600 deg/s, Quanser's rate
limit), as a stack with an angle loop feeding a rate loop limits it. ``W_d`` and ``dW_d``
(``angular_ff``) are those of the attitude the reference alone asks for (``F`` without the
feedback terms), by central differences of that smooth function of time: differentiating the
full ``Rd`` would differentiate the sensor noise.

Gains are given per unit mass / inertia (:class:`Gains`): ``kx = m Kx``, ``kv = m Kv``,
``kR = J KR``, ``kW = J KW`` with ``J = vehicle.inertia``, the physically consistent inertia
(``vehicle.model_inertia``, the MPC setup script's, has a Jzz 32 % higher that breaks the
triangle inequality: with it the yaw loop's effective rate gain is that much higher, against
a 40 ms motor lag). The defaults come from the
documented sweep ``python tools/tune_se3.py config.toml`` (see ``docs/baselines.md``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from firmware_sim.flight.frames import rotation as rotation_zyx  # the plant's Rz(psi) Ry(theta) Rx(phi)
from firmware_sim.flight.piv import RATE_MAX, TORQUE_MAX
from firmware_sim.flight.stepping import Loop, Measurements, Stepper, ticks as _ticks
from firmware_sim.scenarios import Scenario
from mpcgen.config.types import Config

E3 = np.array([0.0, 0.0, 1.0])
TILT_MAX = math.radians(45.0)  # same limit as the PIV's angle saturation
KI_SE3I = 30.0  # s^-3, the integral gain of controller se3i (tools/tune_px4.py, stage 5)
FF_STEP = 0.01  # s, central-difference step of the reference attitude (angular feed-forward)


@dataclass(frozen=True)
class Gains:
    """SE(3) gains per unit mass (``Kx`` s^-2, ``Kv`` s^-1) and per unit inertia (``KR`` s^-2,
    ``KW`` s^-1). Defaults: the sweep's choice, from
    ``PYTHONPATH=. python tools/tune_se3.py config.toml --rates 100,200,600 --ablate``
    (three stages from 25 / 8 / 300 / 40, robustness corners, seeds 0-2; docs/baselines.md)."""

    Kx: float = 36.0
    Kv: float = 10.0
    KR: float = 375.0
    KW: float = 50.0


def hat(w) -> np.ndarray:
    """The skew-symmetric matrix of ``w``: ``hat(w) @ v = w x v``."""
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def vee(S) -> np.ndarray:
    """Inverse of :func:`hat`, applied to the skew-symmetric part of ``S``."""
    A = 0.5 * (np.asarray(S, float) - np.asarray(S, float).T)
    return np.array([A[2, 1], A[0, 2], A[1, 0]])


def attitude_error(R: np.ndarray, Rd: np.ndarray) -> np.ndarray:
    """``e_R = 1/2 vee(Rd^T R - R^T Rd)``: zero iff R = Rd (within 180 deg), ~ the rotation
    vector from Rd to R for small errors."""
    return 0.5 * vee(Rd.T @ R - R.T @ Rd)


def limit_tilt(F: np.ndarray, tilt_max: float) -> np.ndarray:
    """``F`` with its angle from e3 limited to ``tilt_max`` (horizontal part scaled, vertical
    part kept; a downward or zero vertical part becomes a small upward one)."""
    F = np.array(F, float)
    Fz = max(F[2], 1e-3)
    h = math.hypot(F[0], F[1])
    hmax = Fz * math.tan(tilt_max)
    if h > hmax:
        F[0:2] *= hmax / h
    F[2] = Fz
    return F


def desired_attitude(F: np.ndarray, yaw: float = 0.0) -> np.ndarray:
    """``Rd`` whose third axis is along ``F`` and whose first axis is the heading ``yaw``
    projected onto the plane normal to it."""
    b3 = F / np.linalg.norm(F)
    b1c = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    b2 = np.cross(b3, b1c)
    b2 /= np.linalg.norm(b2)
    return np.column_stack([np.cross(b2, b3), b2, b3])


class SE3(Stepper):
    """The geometric tracking controller on SE(3) as a SIL flight controller."""

    kind = "se3"

    def __init__(self, cfg: Config, scenario: Scenario, gains: Gains | None = None,
                 rate: float | None = None, drag_ff: bool = True, angular_ff: bool = True,
                 align: bool = True, rate_max: float = RATE_MAX, name: str = "se3",
                 integral: float = 0.0, integral_limit: float = 2.0):
        self.name = name
        self.cfg, self.scenario = cfg, scenario
        self.gains = gains if gains is not None else Gains()
        v = cfg.vehicle
        self.m, self.g = v.mass, v.g
        self.J = np.array(v.inertia, float)
        self.D = np.array(v.drag_linear, float) if drag_ff else np.zeros(3)
        self.angular_ff = angular_ff
        self.rate_max = rate_max
        sim = cfg.sim
        half = 0.5 / sim.mocap_rate
        self.age_x = sim.mocap_latency + half if align else 0.0
        self.age_v = (self.age_x + 1.0 / (2 * math.pi * sim.velocity_filter_hz) + half
                      if align else 0.0)
        self.U1_max = 4.0 * v.thrust_max
        self.ki, self.i_max = float(integral), float(integral_limit)
        self.e_int = np.zeros(3)
        self.limited = False
        G = self.gains
        self.kx, self.kv = self.m * G.Kx, self.m * G.Kv
        self.kR, self.kW = self.J * G.KR, self.J * G.KW
        rate = cfg.sim.piv_rate if rate is None else rate
        self.period = _ticks(1.0 / rate, cfg.sim.physics_dt, "1/(SE(3) rate)")
        self.dt = self.period * cfg.sim.physics_dt
        self.loops = [Loop(self.name, self.period, self._compute, self._apply, None)]
        self._schedule(cfg)
        self._U = np.array([self.m * self.g, 0.0, 0.0, 0.0])

    def reset(self, meas: Measurements) -> None:
        """Start a flight from the measurements ``meas`` (hover command until the first loop runs)."""
        self._start(meas)
        self._U = np.array([self.m * self.g, 0.0, 0.0, 0.0])
        self.e_int = np.zeros(3)
        self.limited = False

    def _reference_attitude(self, t: float):
        """``(W_d, dW_d)`` of the attitude the reference alone asks for, at time ``t``."""
        h = FF_STEP
        ts = t + h * np.arange(-1, 2)
        _, v, a = self.scenario.reference(ts)
        F = self.m * (a + self.g * E3) + v * self.D
        R = [desired_attitude(limit_tilt(f, TILT_MAX)) for f in F]
        Rdot = (R[2] - R[0]) / (2 * h)
        Rddot = (R[2] - 2 * R[1] + R[0]) / (h * h)
        W = vee(R[1].T @ Rdot)
        # d/dt (R^T Rdot) = Rdot^T Rdot + R^T Rddot = hat(dW); the first term is symmetric
        dW = vee(R[1].T @ Rddot)
        return W, dW

    def control(self, t: float, pos, vel, att, yaw: float, rates) -> np.ndarray:
        """``[U1, tau_phi, tau_theta, tau_psi]`` for the measurements at time ``t``."""
        ref = self.scenario.reference(np.array([t - self.age_x, t - self.age_v, t]))
        p_r, v_r = ref[0][0], ref[1][1]  # at the times the measurements describe
        v_f, a_f = ref[1][2], ref[2][2]  # feed-forward at the loop's time
        e_x = pos - p_r
        if self.ki > 0.0 and not self.limited:  # conditional integration
            lim = self.i_max / self.ki
            self.e_int = np.clip(self.e_int + e_x * self.dt, -lim, lim)
        F0 = (-self.kx * e_x - self.kv * (vel - v_r) + self.m * (self.g * E3 + a_f)
              + self.D * v_f - self.m * self.ki * self.e_int)
        F = limit_tilt(F0, TILT_MAX)
        R = rotation_zyx(att[0], att[1], yaw)
        Rd = desired_attitude(F, 0.0)
        U1_raw = float(F @ R[:, 2])
        U1 = min(max(U1_raw, 0.0), self.U1_max)
        self.limited = bool(np.any(np.abs(F - F0) > 1e-9) or U1 != U1_raw)
        W = np.asarray(rates, float)
        RtRd = R.T @ Rd
        if self.angular_ff:
            Wd, dWd = self._reference_attitude(t)
        else:
            Wd = dWd = np.zeros(3)
        e_R = attitude_error(R, Rd)
        e_W = W - RtRd @ Wd
        JW = self.J * W
        # -kR e_R - kW e_W = kW (w_sp - e_W) with w_sp = -(KR / KW) e_R, limited to rate_max
        w_sp = -(self.gains.KR / self.gains.KW) * e_R
        n = np.linalg.norm(w_sp)
        if n > self.rate_max:
            w_sp *= self.rate_max / n
        tau = (self.kW * (w_sp - e_W) + np.cross(W, JW)
               - self.J * (hat(W) @ RtRd @ Wd - RtRd @ dWd))
        tau = np.clip(tau, -TORQUE_MAX, TORQUE_MAX)
        return np.array([U1, tau[0], tau[1], tau[2]])

    def _compute(self, tick: int, t: float):
        s = self.meas
        U = self.control(t, s.position, s.velocity, s.attitude, s.yaw, s.rates)
        return U, int(self.limited), None

    def _apply(self, U) -> None:
        self._U = U

    def command(self) -> np.ndarray:
        """The command in force: ``[U1, tau_phi, tau_theta, tau_psi]``."""
        return self._U
