"""A PX4-style multicopter cascade, flown in the SIL beside the MPC, SE(3) and the PIVs.

The structure of PX4's ``mc_pos_control``, ``mc_att_control`` and ``mc_rate_control`` (as the
PX4 user guide's controller diagrams and the public sources describe them), written here in
the SIL's frame (world z up, body z up) on the SIL's sensors. Two loops:

``px4_pos`` at ``pos_rate`` (default 120 Hz: every motion-capture frame; PX4 runs it at the
rate of its position estimate), position P to velocity PID to acceleration, thrust and
attitude set-points:

- state: the mocap position and the filtered-difference velocity as they come (with
  ``predict``, moved to the loop's time by the accelerometer, ``v + a age_v``, ``p + v age_x``
  with the ages of :mod:`firmware_sim.flight.se3`, as PX4's EKF2 output predictor does with a
  delayed external-vision position: off by default, the sweep's variants fly worse with it,
  the 5 Hz acceleration lagging the manoeuvres it should predict); the acceleration
  ``a = R f - g e3`` from the accelerometer, low-passed at ``Params.veld_lp`` Hz (PX4's
  velocity-derivative filter), for the derivative term;
- ``v_sp = v_r + K_p (p_r - p)``, horizontal part limited to ``vel_max_xy`` keeping the
  position component first, vertical to ``[-vel_max_dn, vel_max_up]``;
- ``a_sp = a_r + K_v (v_sp - v) + i - K_d a`` (derivative on the measurement);
- ``body_z = unit(a_x, a_y, g)`` (horizontal and vertical decoupled) limited to ``tilt_max``
  from e3; collective ``T = max(h (a_z + g) / g / cos(tilt), thr_min)`` with ``h`` the hover
  thrust ``m g / (4 thrust_max)`` (normalised: 1 = four rotors at ``vehicle.thrust_max``);
  the thrust vector ``T body_z``;
- vertical anti-windup: the z integral stops while the thrust is at ``thr_min`` or ``thr_max``
  in the direction of the error; vertical thrust at most ``sqrt(thr_max^2 - m^2)``, ``m`` the
  horizontal margin ``min(|T_xy|, thr_xy_margin)``, then the horizontal part limited to what
  is left; horizontal tracking anti-windup: the velocity error fed to the integral is reduced
  by ``2 / K_v`` times the acceleration the limits removed (Rundqwist 1990);
- the attitude set-point from ``body_z`` and the reference yaw (0); ``U1 = |T| 4 thrust_max``.

``px4_att`` at ``att_rate`` (default 300 Hz: the largest rate at most PX4's 400 Hz default
gyro rate that is a whole number of the SIL's 600 Hz ticks), the attitude P and the rate PID:

- quaternion attitude P with yaw weight: the reduced set-point (the shortest rotation of the
  body z axis onto the set-point's), the yaw part of the remaining rotation scaled by
  ``yaw_weight``; ``q_e = q^-1 q_d``, ``e = 2 sign(w_e) vec(q_e)``,
  ``w_sp = K_att e`` (the yaw gain divided by ``yaw_weight``), clipped per axis to
  ``rate_max``;
- rate PID ``u = K_P (w_sp - w) + i - K_D dw/dt`` on normalised torque (1 = the vehicle's
  torque limit, [1.09, 0.90, 0.098] N m, Quanser's stock stabiliser's: the authority PX4's
  control allocation normalises to), ``dw/dt`` the gyro's difference low-passed at
  ``dgyro_lp`` Hz; ``u`` clipped to [-1, 1]; the integral does not grow further into a
  saturated direction, is scaled by ``max(0, 1 - (e / 400 deg/s)^2)``, limited to
  ``rate_int_lim``; ``tau = u tau_max``.

Limits and their counting: a position-loop tick whose tilt or thrust limit binds reports
status 1 (as an MPC solve with a bound active does), else 0; ``limits_active`` counts them.

Gains (:class:`Params`) start at PX4's defaults (v1.14 parameter files: ``MPC_XY_P`` 0.95,
``MPC_XY_VEL_P_ACC`` 1.8, ``_I_ACC`` 0.4, ``_D_ACC`` 0.2, ``MPC_Z_P`` 1, ``MPC_Z_VEL_P_ACC`` 4,
``_I_ACC`` 2, ``MC_ROLL_P`` 6.5, ``MC_YAW_P`` 2.8, ``MC_YAW_WEIGHT`` 0.4, ``MC_ROLLRATE_P``
0.15, ``_I`` 0.2, ``_D`` 0.003, ``MC_YAWRATE_P`` 0.2, ``_I`` 0.1, ``MPC_TILTMAX_AIR`` 45 deg,
``MPC_THR_MIN`` 0.12, ``MPC_THR_XY_MARG`` 0.3, rate limits 220 / 220 / 200 deg/s). The
position gains are accelerations per error, independent of mass; the hover thrust scales
the vertical ones to the QDrone's mass. The rate gains act on normalised torque; on the QDrone
(``tau_max / J`` = 85 and 67 rad/s^2 in roll and pitch) PX4's 0.15 is 12.8 and 10.1 rad/s^2 per
rad/s, within 15 % of Quanser's stock rate gains (0.188 and 0.154 N m s/rad). The controller
flies :data:`TUNED`, the documented sweep's choice (``tools/tune_px4.py``, docs/baselines.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from firmware_sim.flight.frames import rotation as rotation_zyx  # the plant's Rz(psi) Ry(theta) Rx(phi)
from firmware_sim.flight.piv import TORQUE_MAX
from firmware_sim.flight.stepping import Loop, Measurements, Stepper, ticks as _ticks
from firmware_sim.scenarios import Scenario
from mpcgen.config.types import Config

DEG = math.pi / 180.0
E3 = np.array([0.0, 0.0, 1.0])
I_FACTOR_RATE = 400.0 * DEG  # rate error at which the rate integral stops growing


@dataclass(frozen=True)
class Params:
    """PX4's multicopter parameters, by their PX4 names in comments (SI units, radians)."""

    xy_p: float = 0.95  # MPC_XY_P, 1/s
    z_p: float = 1.0  # MPC_Z_P, 1/s
    xy_vel_p: float = 1.8  # MPC_XY_VEL_P_ACC, 1/s
    xy_vel_i: float = 0.4  # MPC_XY_VEL_I_ACC, 1/s^2
    xy_vel_d: float = 0.2  # MPC_XY_VEL_D_ACC, -
    z_vel_p: float = 4.0  # MPC_Z_VEL_P_ACC
    z_vel_i: float = 2.0  # MPC_Z_VEL_I_ACC
    z_vel_d: float = 0.0  # MPC_Z_VEL_D_ACC
    vel_max_xy: float = 12.0  # MPC_XY_VEL_MAX, m/s
    vel_max_up: float = 3.0  # MPC_Z_VEL_MAX_UP
    vel_max_dn: float = 1.5  # MPC_Z_VEL_MAX_DN
    tilt_max: float = 45.0 * DEG  # MPC_TILTMAX_AIR
    thr_min: float = 0.12  # MPC_THR_MIN (normalised)
    thr_max: float = 1.0  # MPC_THR_MAX
    thr_xy_margin: float = 0.3  # MPC_THR_XY_MARG
    veld_lp: float = 5.0  # MPC_VELD_LP, Hz
    att_p: tuple = (6.5, 6.5, 2.8)  # MC_ROLL_P, MC_PITCH_P, MC_YAW_P, 1/s
    yaw_weight: float = 0.4  # MC_YAW_WEIGHT
    rate_max: tuple = (220.0 * DEG, 220.0 * DEG, 200.0 * DEG)  # MC_ROLLRATE_MAX, ...
    rate_p: tuple = (0.15, 0.15, 0.2)  # MC_ROLLRATE_P, MC_PITCHRATE_P, MC_YAWRATE_P
    rate_i: tuple = (0.2, 0.2, 0.1)  # MC_ROLLRATE_I, ...
    rate_d: tuple = (0.003, 0.003, 0.0)  # MC_ROLLRATE_D, ...
    rate_int_lim: tuple = (0.3, 0.3, 0.3)  # MC_RR_INT_LIM, MC_PR_INT_LIM, MC_YR_INT_LIM
    dgyro_lp: float = 30.0  # IMU_DGYRO_CUTOFF, Hz


PX4_DEFAULTS = Params()
# the sweep's choice (``PYTHONPATH=. python tools/tune_px4.py config.toml --ablate``): inner loops
# stiffened together (rate PID x2, attitude P 12), position / velocity P 3 / 7 (past PX4's
# parameter ranges, whose tops 2 / 5 are 2.3x worse on the mix), velocity I 4, z P 2 / 6
TUNED = Params(xy_p=3.0, z_p=2.0, xy_vel_p=7.0, xy_vel_i=4.0, z_vel_p=6.0,
               att_p=(12.0, 12.0, 2.8), rate_p=(0.3, 0.3, 0.2), rate_i=(0.4, 0.4, 0.1),
               rate_d=(0.006, 0.006, 0.0))


# --- quaternions [w, x, y, z], Hamilton product, body -> world -------------------------------

def quat_mul(a, b) -> np.ndarray:
    """The Hamilton product ``a b``."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw])


def quat_conj(q) -> np.ndarray:
    """The inverse of a unit quaternion."""
    return np.array([q[0], -q[1], -q[2], -q[3]])


def quat_from_dcm(R) -> np.ndarray:
    """The unit quaternion (w >= 0) of a rotation matrix (Shepperd's method)."""
    R = np.asarray(R, float)
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(1.0 + R[i, i] - R[j, j] - R[k, k])
        q = [0.0] * 4
        q[0] = (R[k, j] - R[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (R[j, i] + R[i, j]) / s
        q[1 + k] = (R[k, i] + R[i, k]) / s
    q = np.array(q)
    return q if q[0] >= 0.0 else -q


def quat_dcm_z(q) -> np.ndarray:
    """The third column of the rotation matrix of ``q`` (the body z axis in the world)."""
    w, x, y, z = q
    return np.array([2 * (w * y + x * z), 2 * (y * z - w * x), w * w - x * x - y * y + z * z])


def quat_between(u, v) -> np.ndarray:
    """The shortest rotation taking the unit vector ``u`` onto the unit vector ``v``."""
    c = float(np.dot(u, v))
    axis = np.cross(u, v)
    if c < -1.0 + 1e-9:  # opposite: any perpendicular axis, half a turn
        p = np.cross(u, [1.0, 0.0, 0.0])
        if np.linalg.norm(p) < 1e-6:
            p = np.cross(u, [0.0, 1.0, 0.0])
        p /= np.linalg.norm(p)
        return np.array([0.0, *p])
    q = np.array([1.0 + c, *axis])
    return q / np.linalg.norm(q)


def attitude_error(q, qd, yaw_weight: float = 1.0) -> np.ndarray:
    """PX4's attitude error: ``2 sign(w) vec(q^-1 q_mix)``, ``q_mix`` the set-point ``qd``
    with the part of its rotation about the thrust axis scaled by ``yaw_weight`` (1: the full
    error, ``2 sin(angle / 2)`` times the axis of ``q^-1 qd`` in the body frame)."""
    qd = np.asarray(qd, float)
    ez, ezd = quat_dcm_z(q), quat_dcm_z(qd)
    qd_red = quat_mul(quat_between(ez, ezd), q)  # q tilted to the set-point's thrust axis
    if abs(qd_red[1]) > 1 - 1e-5 or abs(qd_red[2]) > 1 - 1e-5:
        qd_red = qd
    q_mix = quat_mul(quat_conj(qd_red), qd)  # a rotation about the body z axis only
    if q_mix[0] < 0.0:
        q_mix = -q_mix
    w = min(max(q_mix[0], -1.0), 1.0)
    z = min(max(q_mix[3], -1.0), 1.0)
    qd = quat_mul(qd_red, [math.cos(yaw_weight * math.acos(w)), 0.0, 0.0,
                           math.sin(yaw_weight * math.asin(z))])
    qe = quat_mul(quat_conj(q), qd)
    return 2.0 * (qe[1:] if qe[0] >= 0.0 else -qe[1:])


def attitude_from_body_z(body_z, yaw: float) -> np.ndarray:
    """The attitude set-point whose body z axis is ``body_z`` and whose heading is ``yaw``
    (body x the horizontal heading's y axis crossed with body z), as a quaternion."""
    bz = np.asarray(body_z, float)
    bz = bz / np.linalg.norm(bz)
    y_c = np.array([-math.sin(yaw), math.cos(yaw), 0.0])
    bx = np.cross(y_c, bz)
    bx /= np.linalg.norm(bx)
    by = np.cross(bz, bx)
    return quat_from_dcm(np.column_stack([bx, by, bz]))


def limit_tilt(body_z, tilt_max: float) -> tuple[np.ndarray, bool]:
    """``body_z`` (unit) with its angle from e3 limited to ``tilt_max``; and whether it was."""
    c = min(max(float(body_z[2]), -1.0), 1.0)
    angle = math.acos(c)
    if angle <= tilt_max:
        return body_z, False
    rej = np.array([body_z[0], body_z[1], 0.0])
    n = np.linalg.norm(rej)
    rej = rej / n if n > 1e-9 else np.array([1.0, 0.0, 0.0])
    return math.cos(tilt_max) * E3 + math.sin(tilt_max) * rej, True


def constrain_xy(v0, v1, vmax: float) -> np.ndarray:
    """``v0 + v1`` limited in norm to ``vmax``, keeping ``v0`` first (PX4's constrainXY): if
    ``v0`` alone is too long it is shortened, else ``v1`` is scaled so the sum reaches ``vmax``."""
    v0, v1 = np.asarray(v0, float), np.asarray(v1, float)
    s = v0 + v1
    if np.linalg.norm(s) <= vmax:
        return s
    n0 = np.linalg.norm(v0)
    if n0 >= vmax:
        return v0 * (vmax / n0)
    # |v0 + k v1| = vmax, k in [0, 1]
    a, b, c = v1 @ v1, 2 * (v0 @ v1), v0 @ v0 - vmax * vmax
    k = (-b + math.sqrt(b * b - 4 * a * c)) / (2 * a)
    return v0 + k * v1


@dataclass
class PositionOut:
    """What the position loop hands the attitude loop."""

    q_sp: np.ndarray
    thrust: float  # normalised collective
    limited: bool


class PositionControl:
    """mc_pos_control's PID: velocity and acceleration set-points to a thrust vector."""

    def __init__(self, P: Params, hover_thrust: float, g: float):
        self.P, self.hover, self.g = P, hover_thrust, g
        self.kp = np.array([P.xy_p, P.xy_p, P.z_p])
        self.kv = np.array([P.xy_vel_p, P.xy_vel_p, P.z_vel_p])
        self.ki = np.array([P.xy_vel_i, P.xy_vel_i, P.z_vel_i])
        self.kd = np.array([P.xy_vel_d, P.xy_vel_d, P.z_vel_d])
        self.vel_int = np.zeros(3)

    def update(self, dt, pos, vel, acc, pos_sp, vel_ff, acc_ff):
        """One step: returns ``(thrust vector (normalised), limited)``."""
        P = self.P
        vp = self.kp * (np.asarray(pos_sp) - pos)
        vel_sp = np.empty(3)
        vel_sp[:2] = constrain_xy(vp[:2], np.asarray(vel_ff)[:2], P.vel_max_xy)
        vel_sp[2] = min(max(vp[2] + vel_ff[2], -P.vel_max_dn), P.vel_max_up)
        self.vel_int[2] = min(max(self.vel_int[2], -self.g), self.g)
        err = vel_sp - vel
        acc_sp = np.asarray(acc_ff, float) + self.kv * err + self.vel_int - self.kd * acc
        body_z = np.array([acc_sp[0], acc_sp[1], self.g])
        body_z, tilted = limit_tilt(body_z / np.linalg.norm(body_z), P.tilt_max)
        collective = max((acc_sp[2] + self.g) * self.hover / self.g / body_z[2], P.thr_min)
        thr = body_z * collective
        # vertical anti-windup: no integration into a saturated thrust
        if (thr[2] <= P.thr_min and err[2] <= 0.0) or (thr[2] >= P.thr_max and err[2] >= 0.0):
            err[2] = 0.0
        limited = tilted or collective <= P.thr_min
        nxy = math.hypot(thr[0], thr[1])
        margin = min(nxy, P.thr_xy_margin)
        zmax = math.sqrt(P.thr_max ** 2 - margin ** 2)
        if thr[2] > zmax:
            thr[2], limited = zmax, True
        xymax = math.sqrt(max(P.thr_max ** 2 - thr[2] ** 2, 0.0))
        if nxy > xymax:
            thr[:2] *= xymax / nxy
            limited = True
        # horizontal tracking anti-windup (Rundqwist): the acceleration the limits removed
        produced = thr[:2] * (self.g / self.hover)
        if acc_sp[:2] @ acc_sp[:2] > produced @ produced:
            err[:2] -= (2.0 / P.xy_vel_p) * (acc_sp[:2] - produced)
        self.vel_int += err * self.ki * dt
        return thr, limited


class RateControl:
    """mc_rate_control's PID on normalised torque, with its integral's anti-windup."""

    def __init__(self, P: Params):
        self.kp, self.ki, self.kd = (np.array(x, float) for x in (P.rate_p, P.rate_i, P.rate_d))
        self.lim = np.array(P.rate_int_lim, float)
        self.rate_int = np.zeros(3)

    def update(self, dt, rate_sp, rate, ang_acc) -> np.ndarray:
        """One step: the normalised torque in [-1, 1]."""
        e = np.asarray(rate_sp) - rate
        u = self.kp * e + self.rate_int - self.kd * ang_acc
        sat_pos, sat_neg = u >= 1.0, u <= -1.0
        e_i = np.where(sat_pos, np.minimum(e, 0.0), np.where(sat_neg, np.maximum(e, 0.0), e))
        factor = np.maximum(0.0, 1.0 - (e_i / I_FACTOR_RATE) ** 2)
        self.rate_int = np.clip(self.rate_int + factor * self.ki * e_i * dt, -self.lim, self.lim)
        return np.clip(u, -1.0, 1.0)


def _lowpass_alpha(dt: float, hz: float) -> float:
    a = 2 * math.pi * hz * dt
    return a / (1 + a)


class PX4(Stepper):
    """The PX4-style cascade as a SIL flight controller (two loops: position, attitude+rate)."""

    kind = "px4"

    def __init__(self, cfg: Config, scenario: Scenario, params: Params | None = None,
                 pos_rate: float = 120.0, att_rate: float = 300.0, predict: bool = False,
                 ff_vel: bool = True, ff_acc: bool = True, name: str = "px4"):
        self.name = name
        self.cfg, self.scenario = cfg, scenario
        self.P = params if params is not None else TUNED
        v = cfg.vehicle
        self.m, self.g = v.mass, v.g
        self.thr_full = 4.0 * v.thrust_max  # N at normalised thrust 1
        self.hover = self.m * self.g / self.thr_full
        self.ff_vel, self.ff_acc = ff_vel, ff_acc
        sim = cfg.sim
        half = 0.5 / sim.mocap_rate
        self.age_x = sim.mocap_latency + half if predict else 0.0
        self.age_v = (self.age_x + 1.0 / (2 * math.pi * sim.velocity_filter_hz) + half
                      if predict else 0.0)
        dt0 = sim.physics_dt
        self.pos_period = _ticks(1.0 / pos_rate, dt0, "1/(px4 position rate)")
        self.att_period = _ticks(1.0 / att_rate, dt0, "1/(px4 attitude rate)")
        self.dt_pos, self.dt_att = self.pos_period * dt0, self.att_period * dt0
        self.loops = [Loop(f"{name}_pos", self.pos_period, self._pos_compute, self._pos_apply),
                      Loop(f"{name}_att", self.att_period, self._att_compute, self._att_apply)]
        self._schedule(cfg)
        att_p = np.array(self.P.att_p, float)
        w = min(max(self.P.yaw_weight, 0.0), 1.0)
        if w > 1e-4:
            att_p[2] /= w
        self.att_p, self.yaw_w = att_p, w
        self.rate_max = np.array(self.P.rate_max, float)
        self.reset_state()

    def reset_state(self) -> None:
        self.pos_ctl = PositionControl(self.P, self.hover, self.g)
        self.rate_ctl = RateControl(self.P)
        self.sp = PositionOut(np.array([1.0, 0.0, 0.0, 0.0]), self.hover, False)
        self.acc = np.zeros(3)
        self.last_rates: np.ndarray | None = None
        self.ang_acc = np.zeros(3)
        self.yaw = 0.0
        self.limits_active = 0
        self._U = np.array([self.m * self.g, 0.0, 0.0, 0.0])

    def reset(self, meas: Measurements) -> None:
        """Start a flight from the measurements ``meas`` (hover until the loops run)."""
        self._start(meas)
        self.reset_state()
        if math.isfinite(meas.yaw):
            self.yaw = meas.yaw

    def _rotation(self, s: Measurements) -> np.ndarray:
        if math.isfinite(s.yaw):
            self.yaw = s.yaw
        return rotation_zyx(s.attitude[0], s.attitude[1], self.yaw)

    def _pos_compute(self, tick: int, t: float):
        s = self.meas
        R = self._rotation(s)
        a_meas = R @ s.specific_force - self.g * E3
        self.acc += _lowpass_alpha(self.dt_pos, self.P.veld_lp) * (a_meas - self.acc)
        vel = s.velocity + self.acc * self.age_v
        pos = s.position + vel * self.age_x
        p_r, v_r, a_r = (x for x in self.scenario.reference(t))
        v_ff = v_r if self.ff_vel else np.zeros(3)
        a_ff = a_r if self.ff_acc else np.zeros(3)
        thr, limited = self.pos_ctl.update(self.dt_pos, pos, vel, self.acc, p_r, v_ff, a_ff)
        n = float(np.linalg.norm(thr))
        q_sp = attitude_from_body_z(thr / n, 0.0)
        self.limits_active += int(limited)
        return PositionOut(q_sp, n, limited), int(limited), None

    def _pos_apply(self, out: PositionOut) -> None:
        self.sp = out
        self._U = np.array([out.thrust * self.thr_full, *self._U[1:]])

    def _att_compute(self, tick: int, t: float):
        s = self.meas
        q = quat_from_dcm(self._rotation(s))
        e = attitude_error(q, self.sp.q_sp, self.yaw_w)
        rate_sp = np.clip(self.att_p * e, -self.rate_max, self.rate_max)
        om = s.rates
        if self.last_rates is not None:
            raw = (om - self.last_rates) / self.dt_att
            self.ang_acc += _lowpass_alpha(self.dt_att, self.P.dgyro_lp) * (raw - self.ang_acc)
        self.last_rates = om.copy()
        u = self.rate_ctl.update(self.dt_att, rate_sp, om, self.ang_acc)
        return u * TORQUE_MAX, 0, None

    def _att_apply(self, tau) -> None:
        self._U = np.array([self._U[0], tau[0], tau[1], tau[2]])

    def command(self) -> np.ndarray:
        """The command in force: ``[U1, tau_phi, tau_theta, tau_psi]``."""
        return self._U
