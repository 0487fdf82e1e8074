"""The geometric SE(3) baseline: its SO(3) algebra against independent computations, and short
closed-loop flights in the SIL."""

import dataclasses

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from firmware_sim import run as simrun
from firmware_sim.flight.se3 import SE3, Gains, attitude_error, desired_attitude, hat, limit_tilt, rotation_zyx, vee
from firmware_sim.harness import fly
from firmware_sim.scenarios import scenario


@pytest.fixture(scope="module")
def cfg(shipped_cfg):
    return shipped_cfg


def _rot(rng):
    return Rotation.random(random_state=rng).as_matrix()


def _err(log):
    C = log.columns
    return np.column_stack([C["x_ref"] - C["x"], C["y_ref"] - C["y"], C["z_ref"] - C["z"]])


def test_hat_vee_and_euler_rotation_against_scipy():
    rng = np.random.default_rng(1)
    for _ in range(20):
        w, v = rng.normal(size=3), rng.normal(size=3)
        assert np.allclose(hat(w) @ v, np.cross(w, v), atol=1e-14)
        assert np.allclose(vee(hat(w)), w, atol=1e-14)
        phi, theta, psi = rng.uniform(-1.2, 1.2, 3)
        R = Rotation.from_euler("ZYX", [psi, theta, phi]).as_matrix()  # Rz Ry Rx
        assert np.allclose(rotation_zyx(phi, theta, psi), R, atol=1e-14)


def test_attitude_error_small_angles_is_the_euler_angle_error():
    # near hover, e_R ~ (phi - phi_d, theta - theta_d, psi - psi_d) to second order
    rng = np.random.default_rng(2)
    for _ in range(20):
        d = rng.uniform(-0.02, 0.02, 3)
        e = rng.uniform(-1e-3, 1e-3, 3)
        Rd, R = rotation_zyx(*d), rotation_zyx(*(d + e))
        assert np.allclose(attitude_error(R, Rd), e, atol=5e-5)


def test_attitude_error_zero_only_at_the_desired_attitude():
    rng = np.random.default_rng(3)
    for _ in range(20):
        Rd = _rot(rng)
        assert np.allclose(attitude_error(Rd, Rd), 0.0, atol=1e-15)
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        ang = rng.uniform(0.05, 3.0)  # below 180 deg: e_R = sin(angle) axis
        R = Rd @ Rotation.from_rotvec(ang * axis).as_matrix()
        e = attitude_error(R, Rd)
        assert np.allclose(e, np.sin(ang) * axis, atol=1e-12)
        assert np.linalg.norm(e) > 0.04


def test_attitude_error_is_the_gradient_of_the_configuration_error():
    # Lee et al.: Psi(R, Rd) = 1/2 tr(I - Rd^T R) has d/de Psi(R exp(e hat(eta))) = e_R . eta
    rng = np.random.default_rng(4)
    h = 1e-6
    for _ in range(20):
        R, Rd, eta = _rot(rng), _rot(rng), rng.normal(size=3)

        def psi(eps):
            Re = R @ Rotation.from_rotvec(eps * eta).as_matrix()
            return 0.5 * np.trace(np.eye(3) - Rd.T @ Re)

        fd = (psi(h) - psi(-h)) / (2 * h)
        assert abs(fd - attitude_error(R, Rd) @ eta) < 1e-8


def test_desired_attitude_points_the_thrust_along_the_force():
    rng = np.random.default_rng(5)
    for _ in range(20):
        F = rng.normal(size=3) + np.array([0, 0, 3.0])
        Rd = desired_attitude(F, 0.0)
        assert np.allclose(Rd.T @ Rd, np.eye(3), atol=1e-12)
        assert np.isclose(np.linalg.det(Rd), 1.0)
        assert np.allclose(Rd[:, 2], F / np.linalg.norm(F), atol=1e-12)
        # heading 0: b1 is e1 projected onto the plane normal to b3 (b2 normal to e1, b1 in
        # the plane of e1 and b3, pointing along e1)
        assert abs(Rd[0, 1]) < 1e-12 and Rd[0, 0] > 0
        assert abs(np.linalg.det(np.column_stack([Rd[:, 0], [1, 0, 0], Rd[:, 2]]))) < 1e-12
    F = limit_tilt(np.array([10.0, 0.0, 5.0]), np.radians(45))
    assert np.allclose(F, [5.0, 0.0, 5.0])  # horizontal part cut to 45 deg, vertical kept


def test_reference_angular_velocity_matches_the_log_map(cfg):
    # the feed-forward (W_d, dW_d), central differences of Rd(t), against the rotation between
    # two reference attitudes a short step apart, by scipy's log map
    sc = scenario("helix", cfg.sim)
    ctl = SE3(cfg, sc)
    g, m = cfg.vehicle.g, cfg.vehicle.mass
    D = np.array(cfg.vehicle.drag_linear)

    def w(t, h=1e-4):
        _, v, a = sc.reference(np.array([t - h, t + h]))
        F = m * (a + [0, 0, g]) + D * v
        R0, R1 = desired_attitude(F[0]), desired_attitude(F[1])
        return Rotation.from_matrix(R0.T @ R1).as_rotvec() / (2 * h)

    for t in (3.0, 11.0, 20.0):
        Wd, dWd = ctl._reference_attitude(t)
        assert np.linalg.norm(w(t)) > 1e-3
        assert np.allclose(Wd, w(t), rtol=1e-3, atol=1e-7)
        dw = (w(t + 0.01) - w(t - 0.01)) / 0.02
        assert np.linalg.norm(dw) > 1e-3
        assert np.allclose(dWd, dw, rtol=1e-2, atol=1e-6)


@pytest.mark.slow
def test_se3_hover_converges_from_an_offset(cfg):
    # a 0.41 m step: the chosen gains ring (about 1 Hz in x-y, decaying) before settling
    sc = dataclasses.replace(scenario("wind", cfg.sim, duration=6.0), wind=False)
    log = fly(cfg, sc, SE3(cfg, sc), seed=0, noise=False, start_offset=[0.3, -0.2, 0.2])
    e = np.linalg.norm(_err(log), axis=1)
    assert log.crashed_t is None and np.all(np.isfinite(e))
    assert e[0] > 0.4
    assert e[200:400].max() < 0.1  # within 10 cm after 1 s
    assert e[-200:].max() < 0.01  # within 1 cm in the last second
    assert e[-200:].max() < e[-600:-400].max() / 2  # and still decaying
    C = log.columns
    tilt = np.degrees(np.arccos(np.cos(C["phi"]) * np.cos(C["theta"])))
    assert tilt.max() < 45.5  # the tilt limit holds


@pytest.mark.slow
def test_se3_tracks_the_helix(cfg):
    # 4 s of the helix with sensor noise: the start at rest behind a moving reference is most
    # of this error; a PD without the velocity and acceleration feed-forward, or with a
    # quarter of the stiffness, is above the bound (checked below)
    sc = scenario("helix", cfg.sim, duration=4.0)
    e = _err(fly(cfg, sc, SE3(cfg, sc), seed=0))
    rmse = np.sqrt(np.mean(np.sum(e * e, axis=1)))
    late = np.sqrt(np.mean(np.sum(e[-200:] ** 2, axis=1)))  # the last second
    assert rmse < 0.032
    assert late < 0.01

    class NoFeedForward:  # the same references without velocity and acceleration
        def reference(self, t):
            p, v, a = sc.reference(t)
            return p, 0 * v, 0 * a

    weak = SE3(cfg, sc, Gains(25 / 4, 8 / 2, 300, 40))
    blind = SE3(cfg, sc)
    blind.scenario = NoFeedForward()
    for ctl in (weak, blind):
        e = _err(fly(cfg, sc, ctl, seed=0))
        assert np.sqrt(np.mean(np.sum(e * e, axis=1))) > 0.036


def test_se3_is_a_sim_controller(cfg):
    assert "se3" in simrun.CONTROLLERS
    sc = scenario("helix", cfg.sim, duration=0.5)
    ctl = simrun.make_controller(cfg, "se3", sc)
    assert isinstance(ctl, SE3) and ctl.kind == "se3"
    log = simrun.run_flight(cfg, "helix", "se3", duration=0.5, seed=0)
    assert log.controller == "se3" and log.loops["se3"]["period_s"] == pytest.approx(0.005)


def test_se3_gets_the_baselines_gust_interval(cfg):
    from firmware_sim.world.disturbances import TABLE5, gust_interval
    sim = dataclasses.replace(cfg.sim, gust_intervals="table5")
    assert gust_interval(sim, "se3") == gust_interval(sim, "piv") == TABLE5["piv"]
    assert gust_interval(sim, "mpc") != TABLE5["piv"]


@pytest.mark.slow
def test_se3_flies_the_fault_catalogue_holding_through_skipped_solves(cfg):
    from firmware_sim.faults import FAULTS, SKIPPED, fly_fault
    log, inj, ctl = fly_fault(cfg, FAULTS["skip_10"], {}, seed=0, duration=5.0,
                            controller="se3")
    assert isinstance(ctl, SE3)
    assert log.loops["se3"]["statuses"].get(SKIPPED) == 10
    C = log.columns
    st = np.asarray(C["status_se3"])
    held = np.flatnonzero(st == SKIPPED)
    assert held.size >= 9  # 10 periods of 5 ms, logged every 5 ms
    for k in ("U1", "U2", "U3"):
        u = np.asarray(C[k])[held]
        assert np.all(u == u[0])  # the command before the skip holds
        assert np.ptp(np.asarray(C[k])[held[0] - 10: held[0]]) > 0  # it moves otherwise
    assert np.isclose(inj.end - inj.onset, 0.05, atol=0.0051)


def test_integral_action_accumulates_the_position_error_and_stops_at_its_limit(cfg):
    # at hover attitude with a constant 1 cm x error: F_x changes by m Ki e dt per loop tick
    sc = scenario("wind", cfg.sim, 1.0)
    ctl = SE3(cfg, sc, integral=10.0, integral_limit=0.5, angular_ff=False, align=False)
    p_r = sc.reference(0.0)[0]
    pos = p_r + np.array([0.01, 0.0, 0.0])
    m = cfg.vehicle.mass
    ctl.control(0.0, pos, np.zeros(3), np.zeros(2), 0.0, np.zeros(3))
    e1 = ctl.e_int.copy()
    ctl.control(0.0, pos, np.zeros(3), np.zeros(2), 0.0, np.zeros(3))
    assert np.allclose(ctl.e_int - e1, [0.01 * ctl.dt, 0.0, 0.0], atol=1e-15)
    for _ in range(20000):
        ctl.control(0.0, pos, np.zeros(3), np.zeros(2), 0.0, np.zeros(3))
    # Ki |int e| capped at integral_limit: the integral's force is at most m * 0.5 N
    assert np.isclose(10.0 * ctl.e_int[0], 0.5) and m * 10.0 * ctl.e_int[0] <= m * 0.5 + 1e-12
    plain = SE3(cfg, sc)
    plain.control(0.0, pos, np.zeros(3), np.zeros(2), 0.0, np.zeros(3))
    assert np.all(plain.e_int == 0.0)
