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

Why ``piv`` (Table 3 as printed) crashes, and why a prototype still got ~0.5 m
-------------------------------------------------------------------------------
Table 3 as printed gives an x axis that is unstable even in continuous time with ideal sensors
and actuators. With the pitch loop closed (``a = Kp_rate / Jyy = 0.154 / 0.0134``), the x axis
is ``s^4 + 12.64 s^3 + 137.9 s^2 + 2125 s + 2125`` (:func:`routh_x_paper`): Routh needs
``12.64 * 137.9 = 1743 > 2125`` and fails; the roots are ``0.89 +- 12.2j`` (a 1.9 Hz
oscillation doubling every 0.8 s), -13.3 and -1.07. The velocity gain ``Kv_x = pi/2`` (90 deg of
pitch per m/s) asks the x loop for a bandwidth (g Kv = 15 rad/s) above the pitch loop's own
(11.7 rad/s). The y axis (``Kv_y = pi/3``, roll) passes Routh. No reading of the controller
changes this: the ``-Kv_rate omega_dot`` term acts as added inertia (0.0134 + 0.003) and makes it
worse; the model inertia (0.01337) changes nothing; a faster stabilizer only approaches the
continuous-time result. In the SIL (40 ms motor lag, PWM within [0, 1], mocap latency, filtered
velocity) the oscillation grows until the PWM saturates and the drone crashes about 2.2 s into
the helix, whichever of those readings is used (crash at 2.0-2.3 s on the helix, 2.6-4.3 s on
the lemniscate, for: as printed, with ``-Kv_rate omega_dot``, 600 Hz stabilizer, plant inertia
= model inertia, no sensor noise).

A quick numpy prototype of this form comes close to the paper's PIV figures.
That is reproduced only with a plant that has *no motor lag and no per-rotor thrust or PWM limits*
(rigid body driven by U1..U4 directly, exact state feedback, RK4, 2 ms loop): the unstable mode
is then bounded by the controller's own saturations (theta_d at +-45 deg, rate references at
+-600 deg/s, pitch torque at +-0.9 N m) into a limit cycle of about +-54 deg of pitch at ~1.3 Hz.
:mod:`firmware_sim.flight.piv_ideal` flies this very class on that plant
(``python -m firmware_sim.flight.piv_ideal config.toml``, helix / lemniscate 3-D RMSE): as printed at
500 Hz 0.474 / 0.102; 200 Hz 0.474 / 0.112; with ``-Kv_rate omega_dot`` 0.728 / 0.495; model
inertia 0.457 / 0.101; no drag 0.560 / 0.239; max pitch 54-59 deg in every case. The RMSE is
that limit cycle plus the lag of a PIV that feeds back ``-Kv v`` (not
``Kv (v_d - v)``): on a sine of speed 0.5 m/s the x error is ``Kv/Kp * 0.5 = 0.5 m`` in amplitude
and the y error 0.33 m, which alone gives 0.43 m of 3-D RMSE. With the motor lag and the PWM
limits of this plant put back, the same limit cycle reaches the actuator limits and crashes
(in the SIL with only the motor lag and the PWM / rotor limits removed, sensors kept, it does
not crash but rides a +-55 deg limit cycle: helix 0.81, lemniscate 0.62).
None of this is a reading of the paper's controller: motor lag and rotor limits are properties
of the vehicle. So ``piv`` stays the literal form, and it crashes here; the paper's flights must
have used a controller that differs from Table 3 as printed (e.g. Quanser's stock scalings,
``piv_stock``, whose ``0.4 Kv`` makes the x axis pass Routh).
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
