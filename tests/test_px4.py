"""The PX4-style baseline: its pieces against independent computations (scipy's rotations,
the force balance, plain vector geometry), its anti-windup, and a short closed-loop flight."""

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from firmware_sim.flight.px4 import (
    PX4,
    Params,
    PositionControl,
    RateControl,
    attitude_error,
    attitude_from_body_z,
    constrain_xy,
    limit_tilt,
    quat_from_dcm,
)
from firmware_sim.harness import fly
from firmware_sim.scenarios import scenario


@pytest.fixture(scope="module")
def cfg(shipped_cfg):
    return shipped_cfg


def _wxyz(rot: Rotation) -> np.ndarray:
    x, y, z, w = rot.as_quat()
    q = np.array([w, x, y, z])
    return q if w >= 0 else -q


def test_quaternion_of_a_rotation_matrix_matches_scipy():
    rng = np.random.default_rng(0)
    for rot in Rotation.random(50, random_state=rng):
        assert np.allclose(quat_from_dcm(rot.as_matrix()), _wxyz(rot), atol=1e-12)


def test_attitude_error_with_full_yaw_weight_is_scipys_rotation_from_q_to_qd():
    # e = 2 sin(angle / 2) axis of q^-1 qd, in the body frame (angles below 180 deg)
    rng = np.random.default_rng(1)
    for _ in range(50):
        R = Rotation.random(random_state=rng)
        Rd = R * Rotation.from_rotvec(rng.normal(size=3) * 0.8)
        rv = (R.inv() * Rd).as_rotvec()
        ang = np.linalg.norm(rv)
        expected = 2 * math.sin(ang / 2) * rv / ang
        got = attitude_error(_wxyz(R), _wxyz(Rd), yaw_weight=1.0)
        assert np.allclose(got, expected, atol=1e-10)


def test_attitude_error_with_zero_yaw_weight_only_tilts_the_thrust_axis():
    # the shortest rotation of body z onto the set-point's z, in the body frame, by plain geometry
    rng = np.random.default_rng(2)
    for _ in range(50):
        R, Rd = Rotation.random(2, random_state=rng)
        if R.as_matrix()[:, 2] @ Rd.as_matrix()[:, 2] < -0.9:
            continue
        ez, ezd = R.as_matrix()[:, 2], Rd.as_matrix()[:, 2]
        axis_w = np.cross(ez, ezd)
        ang = math.atan2(np.linalg.norm(axis_w), ez @ ezd)
        expected = 2 * math.sin(ang / 2) * R.as_matrix().T @ axis_w / np.linalg.norm(axis_w)
        got = attitude_error(_wxyz(R), _wxyz(Rd), yaw_weight=0.0)
        assert np.allclose(got, expected, atol=1e-9)


def test_partial_yaw_weight_scales_a_pure_yaw_error():
    q = _wxyz(Rotation.from_euler("z", 0.0))
    qd = _wxyz(Rotation.from_euler("z", 0.6))
    e = attitude_error(q, qd, yaw_weight=0.4)
    assert np.allclose(e, [0.0, 0.0, 2 * math.sin(0.4 * 0.6 / 2)], atol=1e-12)


def test_attitude_set_point_has_the_thrust_axis_and_heading_asked_for():
    rng = np.random.default_rng(3)
    for _ in range(30):
        bz = rng.normal(size=3)
        bz[2] = abs(bz[2]) + 0.3
        bz /= np.linalg.norm(bz)
        yaw = rng.uniform(-math.pi, math.pi)
        R = Rotation.from_quat(np.roll(attitude_from_body_z(bz, yaw), -1)).as_matrix()
        assert np.allclose(R[:, 2], bz, atol=1e-12)
        # body x lies in the vertical plane of the heading: orthogonal to its horizontal normal
        assert abs(R[:, 0] @ [-math.sin(yaw), math.cos(yaw), 0.0]) < 1e-12
        assert R[:, 0] @ [math.cos(yaw), math.sin(yaw), 0.0] > 0


def test_tilt_limit_keeps_the_azimuth_and_stops_at_the_angle():
    v = np.array([3.0, 4.0, 1.0])
    v /= np.linalg.norm(v)
    out, hit = limit_tilt(v, math.radians(30))
    assert hit and math.isclose(math.degrees(math.acos(out[2])), 30.0, abs_tol=1e-9)
    assert math.isclose(math.atan2(out[1], out[0]), math.atan2(4, 3), abs_tol=1e-12)
    same, hit = limit_tilt(np.array([0.0, 0.1, 1.0]) / math.hypot(0.1, 1.0), math.radians(30))
    assert not hit


def test_constrain_xy_keeps_the_position_part_first():
    v0, v1 = np.array([3.0, 0.0]), np.array([0.0, 5.0])
    out = constrain_xy(v0, v1, 4.0)
    assert math.isclose(np.linalg.norm(out), 4.0) and math.isclose(out[0], 3.0)
    assert math.isclose(out[1], math.sqrt(16 - 9))
    out = constrain_xy(np.array([6.0, 8.0]), v1, 5.0)  # v0 alone too long: shortened
    assert np.allclose(out, [3.0, 4.0])
    assert np.allclose(constrain_xy(v0, v1, 10.0), [3.0, 5.0])


def test_hover_trim_is_the_force_balance(cfg):
    # at the reference, at rest: thrust m g straight up
    v = cfg.vehicle
    hover = v.mass * v.g / (4 * v.thrust_max)
    pc = PositionControl(Params(), hover, v.g)
    thr, limited = pc.update(0.01, np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3),
                             np.zeros(3), np.zeros(3))
    assert not limited
    assert np.allclose(thr * 4 * v.thrust_max, [0.0, 0.0, v.mass * v.g], atol=1e-12)


def test_acceleration_set_point_gives_the_tilt_and_thrust_of_newton(cfg):
    # a feed-forward of 3 m/s^2 in x at the reference: tilt atan(3/g), vertical thrust m g
    v = cfg.vehicle
    hover = v.mass * v.g / (4 * v.thrust_max)
    pc = PositionControl(Params(xy_vel_d=0.0), hover, v.g)
    thr, _ = pc.update(0.01, np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3),
                       np.array([3.0, 0.0, 0.0]))
    F = thr * 4 * v.thrust_max
    assert math.isclose(F[2], v.mass * v.g, rel_tol=1e-12)
    assert math.isclose(F[0], v.mass * 3.0, rel_tol=1e-12)


def test_horizontal_integral_does_not_wind_up_at_the_tilt_limit(cfg):
    v = cfg.vehicle
    hover = v.mass * v.g / (4 * v.thrust_max)
    P = Params(xy_vel_i=2.0)
    far = np.array([50.0, 0.0, 0.0])  # asks for far more than 45 deg of tilt
    pc = PositionControl(P, hover, v.g)
    ints = []
    for k in range(2000):  # 20 s
        thr, limited = pc.update(0.01, np.zeros(3), np.zeros(3), np.zeros(3), far, np.zeros(3),
                                 np.zeros(3))
        assert limited
        ints.append(pc.vel_int[0])
    # without anti-windup it would grow by I e dt every step (2 * 12 * 0.01 = 0.24 per step)
    assert abs(ints[-1] - ints[999]) < 1e-6 * max(1.0, abs(ints[-1]))
    assert math.isclose(math.degrees(math.atan2(thr[0], thr[2])), 45.0, abs_tol=1e-9)


def test_vertical_integral_stops_at_the_thrust_limits(cfg):
    v = cfg.vehicle
    hover = v.mass * v.g / (4 * v.thrust_max)
    for z_sp in (100.0, -100.0):  # at thr_max (climb) and at thr_min (descent)
        pc = PositionControl(Params(vel_max_up=1e3, vel_max_dn=1e3), hover, v.g)
        for _ in range(100):
            thr, limited = pc.update(0.01, np.zeros(3), np.zeros(3), np.zeros(3),
                                     np.array([0.0, 0.0, z_sp]), np.zeros(3), np.zeros(3))
        assert limited and pc.vel_int[2] == 0.0


def test_rate_integral_stops_into_saturation_and_at_its_limit():
    P = Params()
    rc = RateControl(P)
    for _ in range(1000):  # a huge roll-rate error: output saturated at +1
        u = rc.update(0.0033, np.array([10.0, 0.0, 0.0]), np.zeros(3), np.zeros(3))
    assert u[0] == 1.0 and rc.rate_int[0] == 0.0
    rc = RateControl(P)
    e = math.radians(50.0)  # unsaturated (0.15 * 0.87 < 1): the integral reaches its clamp
    for _ in range(3000):
        rc.update(0.01, np.array([0.0, e, 0.0]), np.zeros(3), np.zeros(3))
    assert math.isclose(rc.rate_int[1], P.rate_int_lim[1])
    # the i-factor: 1 - (e / 400 deg/s)^2 slows the integration of large errors
    rc = RateControl(P)
    rc.update(1.0, np.array([0.0, 0.0, math.radians(200.0)]), np.zeros(3), np.zeros(3))
    assert math.isclose(rc.rate_int[2], 0.75 * 0.1 * math.radians(200.0), rel_tol=1e-12)


def test_px4_hovers_at_the_force_balance_and_tracks_the_helix_start(cfg):
    sc = scenario("wind", cfg.sim, 3.0)
    sc = type(sc)(sc.name, 3.0, sc.kind, sc.h0, False)  # hover, no gust
    log = fly(cfg, sc, PX4(cfg, sc), noise=False)
    U1 = log.columns["U1"][-200:]
    assert math.isclose(float(np.mean(U1)), cfg.vehicle.mass * cfg.vehicle.g, rel_tol=0.01)
    sc = scenario("helix", cfg.sim, 6.0)
    log = fly(cfg, sc, PX4(cfg, sc), seed=0)
    C = log.columns
    err = np.hypot(C["x"] - C["x_ref"], C["y"] - C["y_ref"])
    assert not log.crashed and err[-1] < 0.5 * err.max()  # catching up with the reference
