"""The linear models come from the CasADi nonlinear model and must equal the paper's (35)-(38)."""

import dataclasses

import numpy as np
import pytest

from mpcgen.config import Vehicle
from mpcgen.models import continuous_model, linearise_at_hover, quadrotor_dynamics


@pytest.fixture(scope="module")
def paper_cfg(shipped_cfg):
    """The shipped config with the paper's drag-free named models (config.toml ships
    ``vehicle.model_drag = true``)."""
    return dataclasses.replace(shipped_cfg, vehicle=dataclasses.replace(shipped_cfg.vehicle,
                                                                         model_drag=False))


def test_altitude_model_equals_paper_35(paper_cfg):
    v = paper_cfg.vehicle
    m = continuous_model(paper_cfg.controllers["altitude"], v)
    # (35)-(36), typed from the paper: zddot = U1/m - g
    np.testing.assert_allclose(m.A, [[0, 1], [0, 0]], atol=1e-15)
    np.testing.assert_allclose(m.B, [[0], [1 / v.mass]], rtol=1e-14)
    np.testing.assert_allclose(m.c, [0, -v.g], rtol=1e-14)
    np.testing.assert_allclose(m.C, [[1, 0]])


def test_xy_model_equals_paper_37(paper_cfg):
    g = paper_cfg.vehicle.g
    m = continuous_model(paper_cfg.controllers["xy"], paper_cfg.vehicle)
    A = np.array([[0, 1, 0, 0], [0, 0, 0, 0], [0, 0, 0, 1], [0, 0, 0, 0]])
    B = np.array([[0, 0], [g, 0], [0, 0], [0, -g]])  # inputs (theta_d, phi_d)
    np.testing.assert_allclose(m.A, A, atol=1e-15)
    np.testing.assert_allclose(m.B, B, rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(m.c, 0, atol=1e-15)
    np.testing.assert_allclose(m.C, [[1, 0, 0, 0], [0, 0, 1, 0]])


def _paper_38(v):
    A = np.zeros((6, 6))
    A[0, 1] = A[2, 3] = A[4, 5] = 1
    B = np.zeros((6, 3))
    B[1, 0], B[3, 1], B[5, 2] = (1 / j for j in v.model_inertia)
    return A, B


def test_attitude_model_equals_paper_38_with_model_inertia(paper_cfg):
    v = paper_cfg.vehicle
    spec = dataclasses.replace(paper_cfg.controllers["attitude"], model="quadrotor.attitude")
    m = continuous_model(spec, v)
    A, B = _paper_38(v)
    np.testing.assert_allclose(m.A, A, atol=1e-15)
    np.testing.assert_allclose(m.B, B, rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(m.c, 0, atol=1e-15)


def test_attitude_lag_model_is_paper_38_behind_the_motor_lag(paper_cfg):
    """quadrotor.attitude_lag: (38) driven by the delivered torques, which follow the
    commands with the motors' time constant: d/dt u_act = (u - u_act) / tau."""
    v = paper_cfg.vehicle
    spec = dataclasses.replace(paper_cfg.controllers["attitude"], model="quadrotor.attitude_lag")
    m = continuous_model(spec, v)
    A38, B38 = _paper_38(v)
    A = np.zeros((9, 9))
    A[:6, :6], A[:6, 6:] = A38, B38
    A[6:, 6:] = -np.eye(3) / v.motor_tau
    B = np.vstack([np.zeros((6, 3)), np.eye(3) / v.motor_tau])
    np.testing.assert_allclose(m.A, A, rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(m.B, B, rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(m.C, np.eye(9)[[0, 2, 4]])
    np.testing.assert_allclose(m.c, 0, atol=1e-15)
    # a held torque command reaches the rate derivative only through the lag: zero at once
    np.testing.assert_allclose((m.B)[1], 0.0)


def test_hover_is_an_equilibrium_of_the_nonlinear_model():
    v = Vehicle()
    f = quadrotor_dynamics(v)
    xdot = np.array(f(np.zeros(12), [v.mass * v.g, 0, 0, 0], 0, np.zeros(3))).ravel()
    np.testing.assert_allclose(xdot, 0, atol=1e-14)


def test_linearisation_matches_finite_differences_of_the_nonlinear_model():
    v = Vehicle()
    lin = linearise_at_hover(v)
    f = quadrotor_dynamics(v, inertia=v.model_inertia, drag=False, gyro=False)
    X0, U0 = np.zeros(12), np.array([v.mass * v.g, 0, 0, 0])
    fx = lambda X, U: np.array(f(X, U, 0, np.zeros(3))).ravel()
    h = 1e-6
    for i in range(12):
        e = np.zeros(12)
        e[i] = h
        col = (fx(X0 + e, U0) - fx(X0 - e, U0)) / (2 * h)
        np.testing.assert_allclose(lin.A[:, i], col, atol=1e-6)
    for i in range(4):
        e = np.zeros(4)
        e[i] = h
        col = (fx(X0, U0 + e) - fx(X0, U0 - e)) / (2 * h)
        np.testing.assert_allclose(lin.B[:, i], col, atol=1e-6)


@pytest.mark.parametrize("angle", [0.2, -0.3])
def test_thrust_tilts_with_pitch_as_eq_17(angle):
    v = Vehicle()
    f = quadrotor_dynamics(v, drag=False, gyro=False)
    X = np.zeros(12)
    X[7] = angle  # theta
    xdot = np.array(f(X, [10.0, 0, 0, 0], 0, np.zeros(3))).ravel()
    assert xdot[3] == pytest.approx(10.0 / v.mass * np.sin(angle), rel=1e-12)
    assert xdot[5] == pytest.approx(10.0 / v.mass * np.cos(angle) - v.g, rel=1e-12)


def test_model_drag_adds_the_linear_drag_to_the_named_models(paper_cfg):
    """With vehicle.model_drag, the x-y and altitude models' velocity rows carry -k_d / m
    (the values of [vehicle] drag_linear), and nothing else changes."""
    import dataclasses

    v = paper_cfg.vehicle
    vd = dataclasses.replace(v, model_drag=True)
    for name, axis_rows in (("xy", ((1, 0), (3, 1))), ("altitude", ((1, 2),))):
        spec = paper_cfg.controllers[name]
        a, b = continuous_model(spec, v), continuous_model(spec, vd)
        diff = b.A - a.A
        for row, axis in axis_rows:
            assert diff[row, row] == pytest.approx(-v.drag_linear[axis] / v.mass, rel=1e-12)
            diff[row, row] = 0.0
        assert not diff.any() and np.array_equal(a.B, b.B)
