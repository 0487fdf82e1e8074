"""Discretisation and condensing, checked against brute force: numerical integration of
the continuous model and a rollout of the discrete model."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from mpcgen.condense import condense
from mpcgen.discretise import zoh
from mpcgen.models import LinearModel


def random_model(rng, nx, nu, ny, affine=True):
    return LinearModel(
        A=rng.normal(size=(nx, nx)) * 0.8, B=rng.normal(size=(nx, nu)),
        C=rng.normal(size=(ny, nx)), c=rng.normal(size=nx) if affine else np.zeros(nx),
    )


@pytest.mark.parametrize("seed", range(5))
def test_zoh_matches_numerical_integration(seed):
    rng = np.random.default_rng(seed)
    m = random_model(rng, 3, 2, 1)
    Ts = 0.1 + 0.3 * rng.random()
    d = zoh(m, Ts)
    x0, u = rng.normal(size=3), rng.normal(size=2)
    sol = solve_ivp(lambda t, x: m.A @ x + m.B @ u + m.c, (0, Ts), x0, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(d.A @ x0 + d.B @ u + d.c, sol.y[:, -1], rtol=1e-9, atol=1e-10)


def test_zoh_of_gravity_is_the_double_integrator_formula():
    # erratum of the paper's (35) (docs/paper.md): g_d = [-g Ts^2 / 2, -g Ts] for the altitude model
    m = LinearModel(np.array([[0.0, 1], [0, 0]]), np.array([[0.0], [1 / 1.5]]), np.array([[1.0, 0]]),
                    np.array([0, -9.81]))
    d = zoh(m, 0.25)
    np.testing.assert_allclose(d.c, [-9.81 * 0.25**2 / 2, -9.81 * 0.25], rtol=1e-14)


def rollout_cost(d, N, Q, R, x, u_seq, w, ud):
    """Brute force: simulate x(k+1) = A x + B u + c and add up the stage costs (46)."""
    J = 0.0
    ny = d.C.shape[0]
    for i in range(N):
        x = d.A @ x + d.B @ u_seq[i] + d.c
        e = d.C @ x - w[i * ny:(i + 1) * ny]
        du = u_seq[i] - ud
        J += e @ Q @ e + du @ R @ du
    return J


@pytest.mark.parametrize("seed", range(8))
def test_condensed_cost_equals_rollout(seed):
    rng = np.random.default_rng(100 + seed)
    nx, nu, ny = rng.integers(1, 6), rng.integers(1, 4), rng.integers(1, 4)
    N = int(rng.integers(1, 15))
    d = zoh(random_model(rng, nx, nu, ny), 0.1)
    Lq, Lr = rng.normal(size=(ny, ny)), rng.normal(size=(nu, nu))
    Q, R = Lq @ Lq.T, Lr @ Lr.T + 0.1 * np.eye(nu)
    qp = condense(d, N, Q, R)
    x, w, ud = rng.normal(size=nx), rng.normal(size=N * ny), rng.normal(size=nu)
    # J(u) - J(0) is exactly the condensed cost without its constant
    J0 = rollout_cost(d, N, Q, R, x, np.zeros((N, nu)), w, ud)
    for _ in range(3):
        u = rng.normal(size=N * nu)
        Jr = rollout_cost(d, N, Q, R, x, u.reshape(N, nu), w, ud)
        assert qp.cost(u, x, w, ud) == pytest.approx(Jr - J0, rel=1e-9, abs=1e-9)


@pytest.mark.parametrize("seed", range(5))
def test_gradient_of_rollout_vanishes_at_condensed_optimum(seed):
    rng = np.random.default_rng(200 + seed)
    nx, nu, ny, N = 4, 2, 2, 8
    d = zoh(random_model(rng, nx, nu, ny), 0.05)
    Q, R = np.diag(rng.random(ny) + 0.5), np.diag(rng.random(nu) + 0.1)
    qp = condense(d, N, Q, R)
    x, w, ud = rng.normal(size=nx), rng.normal(size=N * ny), rng.normal(size=nu)
    u_opt = -np.linalg.solve(qp.H, qp.gradient(x, w, ud))
    h = 1e-6
    J = lambda u: rollout_cost(d, N, Q, R, x, u.reshape(N, nu), w, ud)
    scale = max(1.0, abs(J(u_opt)))
    for i in range(N * nu):
        e = np.zeros(N * nu)
        e[i] = h
        g = (J(u_opt + e) - J(u_opt - e)) / (2 * h)
        assert abs(g) < 1e-5 * scale


def test_prediction_matrices_reproduce_the_rollout():
    rng = np.random.default_rng(7)
    d = zoh(random_model(rng, 3, 2, 2), 0.1)
    N = 6
    qp = condense(d, N, np.eye(2), np.eye(2))
    x0, u = rng.normal(size=3), rng.normal(size=(N, 2))
    x, traj = x0, []
    for i in range(N):
        x = d.A @ x + d.B @ u[i] + d.c
        traj.append(x)
    np.testing.assert_allclose(qp.Phi @ x0 + qp.Psi @ u.ravel() + qp.Theta_g, np.concatenate(traj),
                               rtol=1e-12, atol=1e-12)
