"""The PIV baselines, in two forms (paper (56)-(65) and Quanser's stock scalings).

Both run the commander (position loop) and the stabilizer (attitude and rate loops) together at
``sim.piv_rate`` (200 Hz), on the same sensors as the MPC (mocap position/yaw, filtered-difference
velocity, IMU attitude and body rates), and through the same T_m / battery-compensation chain.

Commander, per axis ``u = Kp e + Ki int(e) - Kv v`` with ``v`` the *measured* velocity (that is what
makes it PIV); ``theta_d`` from x, ``phi_d`` from y and ``U1 = m g + (z output)``:

- the sign of (58) is flipped: a positive roll accelerates the drone towards -y ((18), (30)),
  so ``phi_d = -(Kp e_y + Ki int e_y - Kv v_y)``; as printed, y would be unstable;
- hover thrust feed-forward ``m g`` (missing from (57): docs/paper.md);
- angles saturated at +-45 deg, thrust at [0, 35] N.

Stabilizer: ``omega_ref = Kp_ang e_ang - Kv_ang omega`` saturated at +-600 deg/s (Quanser's limit;
the +-45 deg/s of the text does not fly), then the rate loop with its own gains
(erratum for (63)-(65)): ``tau = Kp_rate (omega_ref - omega) - Kv_rate omega_dot``, ``omega_dot``
from filtered differences of the IMU rates; torques saturated at +-[1.09, 0.90, 0.098] N m.

``form="paper"`` (controller ``piv``): Table 3 exactly as printed.
``form="stock"`` (controller ``piv_stock``): Quanser's scalings (its stock QDrone 2 flight model): position
``0.9 Kp``, ``0.01 Ki``, ``0.4 Kv`` on x, y; on z ``0.9 Kp``, ``1 Ki`` (our reading of "z uses
scalings 1 instead of 0.01"), ``0.4 Kv``; commander outputs through a 2nd-order low-pass
(wn = 100 rad/s, zeta = 0.707); rate-loop gains Kp_rate = [0.188, 0.154, 0.079],
Kv_rate = [0.0032, 0.0026, 0.01]. Angle-loop gains are Table 3's in both forms.

The rate-loop derivative term ``- Kv_rate omega_dot`` is OFF by default (``rate_derivative=False``):
in our plant (0.04 s motor lag, 200 Hz loop, omega_dot from differences of the IMU rates) it
destabilises the rate loop of both forms (tested with raw differences and with 50 / 100 Hz
filters); without it ``piv_stock`` flies the helix at the prototype's ~0.19 m.

Table 3 as printed (``piv``) has an x axis that fails Routh (:func:`routh_x_paper`) and crashes
in the SIL; docs/baselines.md ("PIV baselines") gives the analysis and why a prototype without
motor lag or rotor limits still flies it near the paper's figures.
"""

from __future__ import annotations

import math

import numpy as np

from firmware_sim.flight.stepping import Loop, Measurements, Stepper, ticks
from firmware_sim.scenarios import Scenario
from mpcgen.config.types import Config

DEG = math.pi / 180.0
KP_POS = np.array([math.pi / 2, math.pi / 2, 35.0])
KI_POS = np.array([0.0, 0.0, 6.0])
KV_POS = np.array([math.pi / 2, math.pi / 3, 28.0])
KP_ANG = np.array([12.0, 12.0, 15.0])
KV_ANG = np.array([0.1, 0.1, 4.0])
KP_RATE = np.array([0.188, 0.154, 0.040])
KV_RATE = np.array([0.003, 0.003, 0.0])
STOCK_POS_SCALE = (np.array([0.9, 0.9, 0.9]), np.array([0.01, 0.01, 1.0]), np.array([0.4, 0.4, 0.4]))
STOCK_KP_RATE = np.array([0.188, 0.154, 0.079])
STOCK_KV_RATE = np.array([0.0032, 0.0026, 0.01])
TORQUE_MAX = np.array([1.09, 0.90, 0.098])
ANGLE_MAX = 45 * DEG
RATE_MAX = 600 * DEG
THRUST_MAX = 35.0
LPF_WN, LPF_ZETA = 100.0, 0.707
RATE_DIFF_HZ = 50.0


class PIV(Stepper):
    """A PIV flight controller; ``form`` is ``"paper"`` or ``"stock"``."""

    kind = "piv"

    def __init__(self, cfg: Config, scenario: Scenario, form: str = "paper",
                 rate_derivative: bool = False):
        if form not in ("paper", "stock"):
            raise ValueError(f"PIV form: got {form!r}, expected 'paper' or 'stock'")
        self.name = "piv" if form == "paper" else "piv_stock"
        self.form = form
        self.cfg, self.scenario = cfg, scenario
        v = cfg.vehicle
        self.m, self.g = v.mass, v.g
        self.period = ticks(1.0 / cfg.sim.piv_rate, cfg.sim.physics_dt, "1/sim.piv_rate",
                             "sim.piv_rate", cfg.sim.piv_rate)
        self.dt = self.period * cfg.sim.physics_dt
        if form == "paper":
            self.kp, self.ki, self.kv = KP_POS, KI_POS, KV_POS
            self.kp_rate, self.kv_rate = KP_RATE, KV_RATE
        else:
            sp, si, sv = STOCK_POS_SCALE
            self.kp, self.ki, self.kv = KP_POS * sp, KI_POS * si, KV_POS * sv
            self.kp_rate, self.kv_rate = STOCK_KP_RATE, STOCK_KV_RATE
        if not rate_derivative:
            self.kv_rate = np.zeros(3)
        self.loops = [Loop(self.name, self.period, self._compute, self._apply, None)]
        self._schedule(cfg)
        self._U = np.array([self.m * self.g, 0.0, 0.0, 0.0])

    def reset(self, meas: Measurements) -> None:
        self._start(meas)
        self.integ = np.zeros(3)
        self.lpf = np.zeros((3, 2))  # state (y, ydot) of each 2nd-order filter
        self.lpf[2, 0] = self.m * self.g
        self.last_rates = None
        self.rate_dot = np.zeros(3)
        self._U = np.array([self.m * self.g, 0.0, 0.0, 0.0])

    def _lowpass(self, u: np.ndarray) -> np.ndarray:
        """2nd-order low-pass, one semi-implicit Euler step per call (sub-stepped)."""
        h = self.dt / 4
        y = self.lpf
        for _ in range(4):
            acc = LPF_WN**2 * (u - y[:, 0]) - 2 * LPF_ZETA * LPF_WN * y[:, 1]
            y[:, 1] += h * acc
            y[:, 0] += h * y[:, 1]
        return y[:, 0].copy()

    def _compute(self, tick: int, t: float):
        s = self.meas
        ref = self.scenario.position(t)
        e = ref - s.position
        self.integ += e * self.dt
        out = self.kp * e + self.ki * self.integ - self.kv * s.velocity
        cmd = np.array([out[0], -out[1], self.m * self.g + out[2]])  # theta_d, phi_d, U1
        if self.form == "stock":
            cmd = self._lowpass(cmd)
        theta_d = min(max(cmd[0], -ANGLE_MAX), ANGLE_MAX)
        phi_d = min(max(cmd[1], -ANGLE_MAX), ANGLE_MAX)
        U1 = min(max(cmd[2], 0.0), THRUST_MAX)

        ang = np.array([s.attitude[0], s.attitude[1], s.yaw])
        e_ang = np.array([phi_d, theta_d, 0.0]) - ang
        e_ang[2] = (e_ang[2] + math.pi) % (2 * math.pi) - math.pi
        om = s.rates
        w_ref = np.clip(KP_ANG * e_ang - KV_ANG * om, -RATE_MAX, RATE_MAX)
        if self.last_rates is not None:
            raw = (om - self.last_rates) / self.dt
            a = self.dt * 2 * math.pi * RATE_DIFF_HZ
            self.rate_dot += a / (1 + a) * (raw - self.rate_dot)
        self.last_rates = om.copy()
        tau = np.clip(self.kp_rate * (w_ref - om) - self.kv_rate * self.rate_dot,
                      -TORQUE_MAX, TORQUE_MAX)
        return np.array([U1, tau[0], tau[1], tau[2]]), 0, None

    def _apply(self, U) -> None:
        self._U = U

    def command(self) -> np.ndarray:
        return self._U


def routh_x_paper(inertia_yy: float, g: float, form: str = "paper") -> np.ndarray:
    """Closed-loop characteristic polynomial of the x axis (continuous time, ideal sensors and
    actuators, no rate derivative): pitch loop ``J s^2 = Kr (Ka (theta_d - theta) - (1 + Kva) s theta)``,
    ``theta_d = Kp (x_r - x) - Kv s x``, ``s^2 x = g theta``. Returns its coefficients."""
    if form == "paper":
        kr, kp, kv = KP_RATE[1], KP_POS[0], KV_POS[0]
    else:
        kr, kp, kv = STOCK_KP_RATE[1], KP_POS[0] * 0.9, KV_POS[0] * 0.4
    a = kr / inertia_yy
    return np.array([1.0, a * (1 + KV_ANG[1]), a * KP_ANG[1], a * KP_ANG[1] * g * kv,
                     a * KP_ANG[1] * g * kp])
