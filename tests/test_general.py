"""General linear MPC: user models (matrices in continuous or discrete time, with D and names;
CasADi functions from a file or a Python function) and the terminal cost (the Python API,
the SIL and the shipped examples in flight: test_general_sil.py).

Every check compares with an independent computation: a hand-derived linearisation, central
finite differences of the nonlinear function, a brute-force rollout of the cost, the LQR gain
from iterating the Riccati difference equation by hand.
"""

from __future__ import annotations

import sys
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from mpcgen.api import parse as api_parse
from mpcgen.cli import main
from mpcgen.condense import condense, steady_state_map
from mpcgen.config import load, parse
from mpcgen.discretise import DiscreteModel
from mpcgen.laws import PythonLaw, explicit_move, law_data

ROOT = Path(__file__).resolve().parent.parent
CONFIGS = ROOT / "configs"


def one_line_error(capsys, argv, *needles):
    """``mpcgen ARGV`` fails with one stderr line holding every needle, exit 2."""
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    assert "Traceback" not in err, err
    assert rc == 2, (rc, out, err)
    assert len(err.splitlines()) == 1, err
    assert err.startswith("mpcgen: error: "), err
    for n in needles:
        assert n in err, (n, err)
    return err


def controller_toml(model: str, extra: str = "", nu: int = 1, ny: int = 1, name: str = "c") -> str:
    """A controller table with the given model table body (TOML lines); a Python model's
    config opts in to running it."""
    opt_in = "allow_code = true\n" if "python =" in model else ""
    return (f"{opt_in}[controllers.{name}]\nTs = 0.1\nN = 10\nQ = {[1.0] * ny}\nR = {[0.1] * nu}\n"
            f"u_min = {[-20.0] * nu}\nu_max = {[20.0] * nu}\n{extra}\n"
            f"[controllers.{name}.model]\n{model}\n")


# ------------------------------------------------------------------------------------------
# Condensing with feedthrough, output offset and terminal cost, against a rollout


def rollout_cost(d: DiscreteModel, N, Q, R, P, x, u, w, ud):
    """Brute force: simulate, add the stage costs of y = C x + D u + e (the last move held
    at step N) and the terminal term ||x_N - x_s||_P with x_s from a least-squares solve."""
    ny, nx = d.C.shape
    J = 0.0
    for i in range(N):
        x = d.A @ x + d.B @ u[i] + d.c
        y = d.C @ x + d.Dm @ u[min(i + 1, N - 1)] + d.em
        e = y - w[i * ny:(i + 1) * ny]
        du = u[i] - ud
        J += e @ Q @ e + du @ R @ du
    if P is not None:
        M = np.block([[d.A - np.eye(nx), d.B], [d.C, d.Dm]])
        rhs = np.concatenate([-d.c, w[-ny:] - d.em])
        xs = np.linalg.lstsq(M, rhs, rcond=None)[0][:nx]
        J += (x - xs) @ P @ (x - xs)
    return J


@pytest.mark.parametrize("seed", range(6))
def test_condensed_cost_with_feedthrough_and_terminal_equals_rollout(seed):
    rng = np.random.default_rng(300 + seed)
    nx, nu, ny = int(rng.integers(1, 5)), int(rng.integers(1, 3)), int(rng.integers(1, 4))
    N = int(rng.integers(2, 12))
    A = rng.normal(size=(nx, nx)) * 0.5
    d = DiscreteModel(A=A, B=rng.normal(size=(nx, nu)), C=rng.normal(size=(ny, nx)),
                      c=rng.normal(size=nx), Ts=0.1,
                      D=rng.normal(size=(ny, nu)) if seed % 3 else None,
                      e=rng.normal(size=ny) if seed % 2 else None)
    Lq, Lr, Lp = rng.normal(size=(ny, ny)), rng.normal(size=(nu, nu)), rng.normal(size=(nx, nx))
    Q, R, P = Lq @ Lq.T, Lr @ Lr.T + 0.1 * np.eye(nu), (Lp @ Lp.T if seed != 5 else None)
    qp = condense(d, N, Q, R, P=P)
    x, w, ud = rng.normal(size=nx), rng.normal(size=N * ny), rng.normal(size=nu)
    J0 = rollout_cost(d, N, Q, R, P, x, np.zeros((N, nu)), w, ud)
    for _ in range(3):
        u = rng.normal(size=N * nu)
        Jr = rollout_cost(d, N, Q, R, P, x, u.reshape(N, nu), w, ud)
        assert qp.cost(u, x, w, ud) == pytest.approx(Jr - J0, rel=1e-9, abs=1e-9)
    # the predicted outputs, against the same rollout
    Yx, Yu, Yc = qp.output_prediction()
    u = rng.normal(size=(N, nu))
    xi, ys = x, []
    for i in range(N):
        xi = d.A @ xi + d.B @ u[i] + d.c
        ys.append(d.C @ xi + d.Dm @ u[min(i + 1, N - 1)] + d.em)
    np.testing.assert_allclose(Yx @ x + Yu @ u.ravel() + Yc, np.concatenate(ys), rtol=1e-10, atol=1e-10)


@pytest.mark.parametrize("seed", range(4))
def test_size_route_reference_terms_rebuild_the_condensed_f2(seed):
    """The size route's reference term (Toeplitz T, feedthrough band Dt, last-reference gain
    WN) is the condensed F2, with feedthrough and a terminal cost (DARE or a given P)."""
    rng = np.random.default_rng(seed)
    for k in range(6):
        nx, nu, ny, N = (int(v) for v in rng.integers(1, [6, 4, 4, 9]))
        A = rng.normal(size=(nx, nx))
        model = {"A": 0.9 * A / max(1.0, np.abs(np.linalg.eigvals(A)).max()), "discrete": True,
                 "B": rng.normal(size=(nx, nu)), "C": rng.normal(size=(ny, nx))}
        if k % 2:
            model["D"] = rng.normal(size=(ny, nu))
        c = {"Ts": 0.1, "N": N, "Q": rng.random(ny) + 0.1, "R": rng.random(nu) + 0.5,
             "u_min": [-1.0] * nu, "u_max": [1.0] * nu, "model": model, "optimize": "size",
             "terminal": ["dare", np.eye(nx) * 2.0, None][k % 3]}
        c = {key: v for key, v in c.items() if v is not None}
        d = law_data(api_parse({"controllers": {"c": c}}).controllers["c"], None)
        T, Dt, WN = d.gradient_terms
        F2 = np.zeros_like(d.qp.F2)
        for m in range(N):
            for i in range(N):
                blk = (T[i - m] if i >= m else 0.0) + (Dt if i == m - 1 else 0.0)
                blk = blk + (WN[m * nu:(m + 1) * nu] if i == N - 1 else 0.0)
                F2[m * nu:(m + 1) * nu, i * ny:(i + 1) * ny] = blk
        assert np.abs(F2 - d.qp.F2).max() <= 1e-12 * (1 + np.abs(d.qp.F2).max()), (seed, k)


def test_steady_state_of_a_consistent_reference_is_an_equilibrium_with_that_output():
    rng = np.random.default_rng(5)
    nx, nu, ny = 4, 2, 2
    d = DiscreteModel(A=rng.normal(size=(nx, nx)) * 0.4, B=rng.normal(size=(nx, nu)),
                      C=rng.normal(size=(ny, nx)), c=rng.normal(size=nx), Ts=0.1,
                      D=rng.normal(size=(ny, nu)), e=rng.normal(size=ny))
    S, s0 = steady_state_map(d)
    w = rng.normal(size=ny)
    xs = S @ w + s0
    # nu = ny: the square system has one input u_s holding x_s; solve for it independently
    us = np.linalg.lstsq(d.B, xs - d.A @ xs - d.c, rcond=None)[0]
    np.testing.assert_allclose(d.A @ xs + d.B @ us + d.c, xs, atol=1e-10)
    np.testing.assert_allclose(d.C @ xs + d.D @ us + d.e, w, atol=1e-10)


def lqr_by_riccati_iteration(A, B, Qx, R, iters=20000):
    """The infinite-horizon LQR gain, from the Riccati difference equation iterated to its
    fixed point (independent of scipy's DARE solver)."""
    P = Qx.copy()
    for _ in range(iters):
        K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
        Pn = Qx + A.T @ P @ (A - B @ K)
        if np.abs(Pn - P).max() <= 1e-15 * np.abs(P).max():
            break
        P = Pn
    return np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)


DOUBLE_INTEGRATOR = """
[controllers.di]
Ts = {Ts}
N = 20
Q = [1.0]
R = [0.1]
u_min = [-100.0]
u_max = [100.0]
{terminal}
[controllers.di.model]
A = [[0.0, 1.0], [0.0, 0.0]]
B = [[0.0], [1.0]]
C = [[1.0, 0.0]]
"""


def double_integrator(terminal: str, Ts: float = 0.1):
    import tomllib

    return parse(tomllib.loads(DOUBLE_INTEGRATOR.format(terminal=terminal, Ts=Ts))).controllers["di"]


def test_dare_terminal_gives_the_infinite_horizon_lqr_first_move():
    spec = double_integrator('terminal = "dare"')
    d = law_data(spec, None)
    m = d.model
    K = lqr_by_riccati_iteration(m.A, m.B, m.C.T @ spec.Q @ m.C, spec.R)
    rng = np.random.default_rng(0)
    law = PythonLaw(d)
    for _ in range(5):
        x = rng.normal(size=2)
        w = np.zeros(spec.N)
        u_mpc = explicit_move(d, x, w, np.zeros(1))
        np.testing.assert_allclose(u_mpc, -K @ x, rtol=1e-9, atol=1e-12)
        u_qp, st = law.solve(x, w, np.zeros(1))  # bounds far: the QP's first move is the same
        assert st == 0
        np.testing.assert_allclose(u_qp, -K @ x, rtol=1e-7, atol=1e-9)
    # without the terminal term the N = 20 move is clearly not the LQR's
    d0 = law_data(double_integrator(""), None)
    x = np.array([1.0, 0.0])
    assert abs(explicit_move(d0, x, np.zeros(20), np.zeros(1))[0] - (-K @ x)[0]) > 1e-2


def test_dare_terminal_tracks_a_step_without_the_short_horizon_overshoot():
    """Closed loop on the model itself, a unit step in position, N = 20 at Ts = 0.02 s: the
    short horizon alone overshoots and still oscillates after 4 s; with the DARE terminal
    weight the response is the LQR's."""
    def response(terminal):
        d = law_data(double_integrator(terminal, Ts=0.02), None)
        x = np.zeros(2)
        ps = []
        for _ in range(300):  # 6 s
            u = explicit_move(d, x, np.ones(20), np.zeros(1))
            x = d.model.A @ x + d.model.B @ u + d.model.c
            ps.append(x[0])
        ps = np.array(ps)
        return ps.max() - 1.0, np.abs(ps[200:] - 1.0).max()  # overshoot, error after 4 s

    os_dare, late_dare = response('terminal = "dare"')
    os_none, late_none = response("")
    assert os_dare < 0.06 and late_dare < 0.01
    assert os_none > 0.3 and late_none > 0.1


def test_given_terminal_matrix_is_the_weight_on_the_last_state():
    spec = double_integrator("terminal = [[3.0, 0.5], [0.5, 2.0]]")
    d = law_data(spec, None)
    np.testing.assert_array_equal(d.qp.P, [[3.0, 0.5], [0.5, 2.0]])
    spec = double_integrator("terminal = [4.0, 1.0]")
    np.testing.assert_array_equal(law_data(spec, None).qp.P, np.diag([4.0, 1.0]))


# ------------------------------------------------------------------------------------------
# Model forms: discrete time, D, names


def test_discrete_model_is_used_as_given(tmp_path):
    text = controller_toml("A = [[0.9, 0.1], [0.0, 0.8]]\nB = [[0.0], [0.1]]\nC = [[1.0, 0.0]]\n"
                           "affine = [0.01, 0.0]\ndiscrete = true\n"
                           'states = ["pos", "vel"]\ninputs = ["force"]\noutputs = ["position"]')
    p = tmp_path / "d.toml"
    p.write_text(text)
    d = law_data(load(p).controllers["c"], None)
    np.testing.assert_array_equal(d.model.A, [[0.9, 0.1], [0.0, 0.8]])
    np.testing.assert_array_equal(d.model.B, [[0.0], [0.1]])
    np.testing.assert_array_equal(d.model.c, [0.01, 0.0])
    # the names show in mpcgen check and in the generated header
    from mpcgen.codegen import render_header
    from mpcgen.precision import PRECISION
    cfg = load(p)
    hdr = render_header(cfg, d, PRECISION["double"])
    assert "pos, vel" in hdr and "force" in hdr and "position" in hdr


def test_names_show_in_check(tmp_path, capsys):
    p = tmp_path / "n.toml"
    p.write_text(controller_toml('A = [[-1.0]]\nB = [[2.0]]\nC = [[1.0]]\nD = [[0.5]]\n'
                                 'states = ["speed"]\ninputs = ["volts"]\noutputs = ["rpm"]'))
    assert main(["check", "--no-certify", str(p)]) == 0
    out = capsys.readouterr().out
    assert "states 1 (speed), inputs 1 (volts), outputs 1 (rpm)" in out
    assert "Kx.speed" in out


BAD_MODELS = [
    ('A = [[-1.0]]\nB = [[1.0]]\nC = [[1.0]]\nD = [[1.0, 2.0]]', "controllers.c.model.D", "1x1"),
    ('A = [[-1.0]]\nB = [[1.0]]\nC = [[1.0]]\ndiscrete = 1', "controllers.c.model.discrete", "true or false"),
    ('A = [[-1.0]]\nB = [[1.0]]\nC = [[1.0]]\nstates = ["a", "b"]', "controllers.c.model.states", "1 names"),
    ('A = [[-1.0]]\nB = [[1.0]]\nC = [[1.0]]\ninputs = ["a b"]', "controllers.c.model.inputs", "names"),
    ('casadi = "missing.casadi"', "controllers.c.model.casadi", "an existing file"),
    ('casadi = "bad.casadi"', "controllers.c.model.casadi", "Function.save"),
    ('python = "nosuchmodule_xyz:f"', "controllers.c.model.python", "a module file beside the config"),
    ('python = "nocolon"', "controllers.c.model.python", "module:function"),
    ('python = "usermod:not_a_function"', "controllers.c.model.python", "returning a casadi.Function"),
    ('python = "usermod:wrong_signature"', "controllers.c.model.python", "(x, u) -> xdot"),
    ('python = "usermod:pendulum"\nx_op = [0.5, 0.0]', "controllers.c.model.C", "required"),
    ('python = "usermod:pendulum"\nx_op = [0.5, 0.3]\nC = [[1.0, 0.0]]', "controllers.c.model.x_op",
     "no u makes f(x_op, u) = 0"),
    ('python = "usermod:pendulum"\nx_op = [0.5]\nC = [[1.0, 0.0]]', "controllers.c.model.x_op", "2 numbers"),
    ('python = "usermod:with_y"\nC = [[1.0, 0.0]]', "controllers.c.model.C", "second output"),
    ('python = "usermod:pendulum"\ncasadi = "x.casadi"\nC = [[1.0, 0.0]]', "controllers.c.model.python", "not both"),
]

USERMOD = '''
import casadi as ca

def pendulum():
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 1)
    return ca.Function("pendulum", [x, u], [ca.vertcat(x[1], -9.81 / 0.5 * ca.sin(x[0]) - 0.2 * x[1] + u[0])])

def with_y():
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 1)
    return ca.Function("f", [x, u], [ca.vertcat(x[1], u[0]), x[0] ** 2])

def wrong_signature():
    x = ca.SX.sym("x", 2)
    return ca.Function("f", [x], [x])

not_a_function = 3
'''


@pytest.fixture()
def model_dir(tmp_path):
    (tmp_path / "usermod.py").write_text(USERMOD)
    (tmp_path / "bad.casadi").write_text("not a casadi file")
    yield tmp_path
    sys.modules.pop("usermod", None)


@pytest.mark.parametrize(("model", "key", "expected"), BAD_MODELS)
def test_bad_model_table_is_one_line_exit_2(model_dir, capsys, model, key, expected):
    p = model_dir / "cfg.toml"
    p.write_text(controller_toml(model, ny=1))
    path_before = list(sys.path)
    one_line_error(capsys, ["check", "--no-certify", p], key, expected)
    assert sys.path == path_before


def test_terminal_errors_are_one_line(model_dir, capsys):
    p = model_dir / "t.toml"
    base = "A = [[-1.0]]\nB = [[1.0]]\nC = [[1.0]]"
    p.write_text(controller_toml(base, 'terminal = "lqr"'))
    one_line_error(capsys, ["check", "--no-certify", p], "controllers.c.terminal", '"dare"')
    p.write_text(controller_toml(base, "terminal = [[1.0, 0.0]]"))
    one_line_error(capsys, ["check", "--no-certify", p], "controllers.c.terminal", "1x1")
    # an unstabilisable model has no stabilising Riccati solution
    p.write_text(controller_toml("A = [[1.0, 0.0], [0.0, 2.0]]\nB = [[1.0], [0.0]]\nC = [[1.0, 1.0]]",
                                 'terminal = "dare"'))
    one_line_error(capsys, ["check", "--no-certify", p], "controllers.c.terminal", "Riccati")


# ------------------------------------------------------------------------------------------
# CasADi models


def finite_difference_jacobians(fun, x, u, h=1e-6):
    fx = lambda x, u: np.array(fun(x, u), dtype=float).ravel()
    A = np.column_stack([(fx(x + h * e, u) - fx(x - h * e, u)) / (2 * h) for e in np.eye(x.size)])
    B = np.column_stack([(fx(x, u + h * e) - fx(x, u - h * e)) / (2 * h) for e in np.eye(u.size)])
    return A, B


def test_python_model_trim_and_jacobians(model_dir):
    p = model_dir / "p.toml"
    p.write_text(controller_toml('python = "usermod:pendulum"\nx_op = [0.5, 0.0]\nC = [[1.0, 0.0]]'))
    before = list(sys.path)
    spec = load(p).controllers["c"]
    assert sys.path == before
    m = spec.model
    # trim: 0 = -g/l sin(0.5) + u  =>  u = g/l sin(0.5), and u_ref defaults to it
    u_trim = 9.81 / 0.5 * np.sin(0.5)
    np.testing.assert_allclose(m.u_op, [u_trim], rtol=1e-12)
    np.testing.assert_allclose(spec.u_ref, [u_trim], rtol=1e-12)
    f = m.function
    A_fd, B_fd = finite_difference_jacobians(f, np.array([0.5, 0.0]), np.array([u_trim]))
    np.testing.assert_allclose(m.A, A_fd, rtol=1e-7, atol=1e-8)
    np.testing.assert_allclose(m.B, B_fd, rtol=1e-7, atol=1e-8)
    # the hand-derived linearisation and the affine term c = f0 - A x_op - B u_op, f0 = 0
    np.testing.assert_allclose(m.A, [[0, 1], [-9.81 / 0.5 * np.cos(0.5), -0.2]], rtol=1e-14)
    np.testing.assert_allclose(m.affine, -m.A @ [0.5, 0.0] - m.B @ [u_trim], rtol=1e-12, atol=1e-12)


def test_off_equilibrium_linearisation_with_u_op_and_output(model_dir):
    """With u_op given the model is linearised where it is (f0 != 0), and a second output
    y gives C, D and the output offset: y(x_op) = C x_op + D u_op + e."""
    p = model_dir / "q.toml"
    p.write_text(controller_toml('python = "usermod:with_y"\nx_op = [0.7, -0.2]\nu_op = [0.3]'))
    m = load(p).controllers["c"].model
    x0, u0 = np.array([0.7, -0.2]), np.array([0.3])
    f = m.function
    A_fd, B_fd = finite_difference_jacobians(lambda x, u: f(x, u)[0], x0, u0)
    C_fd, D_fd = finite_difference_jacobians(lambda x, u: f(x, u)[1], x0, u0)
    np.testing.assert_allclose(m.A, A_fd, atol=1e-8)
    np.testing.assert_allclose(m.B, B_fd, atol=1e-8)
    np.testing.assert_allclose(m.C, C_fd, atol=1e-8)
    assert m.D is None  # dy/du = 0
    np.testing.assert_allclose(D_fd, 0, atol=1e-8)
    f0 = np.array([-0.2, 0.3])
    np.testing.assert_allclose(m.A @ x0 + m.B @ u0 + m.affine, f0, atol=1e-14)
    np.testing.assert_allclose(m.C @ x0 + m.y_offset, [0.49], atol=1e-14)


def test_cartpole_linearisation_equals_the_hand_derived_one():
    """At upright, sin(theta) ~ theta, cos ~ 1, omega^2 ~ 0 (M = m = 1, l = 0.5):
    vdot = 100 u - 10 v + 9.81 theta; omegadot = 4 (9.81 theta + 50 u - 5 v)."""
    spec = load(CONFIGS / "cartpole.toml").controllers["cartpole"]
    m = spec.model
    A = [[0, 1, 0, 0], [0, -10, 9.81, 0], [0, 0, 0, 1], [0, -20, 39.24, 0]]
    np.testing.assert_allclose(m.A, A, rtol=1e-14, atol=1e-14)
    np.testing.assert_allclose(m.B.ravel(), [0, 100, 0, 200], rtol=1e-14)
    np.testing.assert_allclose(m.C, [[1, 0, 0, 0], [0, 0, 1, 0]])
    np.testing.assert_allclose(m.affine, 0, atol=1e-15)
    np.testing.assert_array_equal(m.u_op, [0.0])
    assert spec.labels["states"] == ("p", "v", "theta", "omega")


def test_shipped_cartpole_file_is_its_python_source():
    sys.path.insert(0, str(CONFIGS))
    try:
        import cartpole_model
    finally:
        sys.path.remove(str(CONFIGS))
        sys.modules.pop("cartpole_model", None)
    src = cartpole_model.dynamics()
    saved = ca.Function.load(str(CONFIGS / "cartpole.casadi"))
    rng = np.random.default_rng(1)
    for _ in range(20):
        x, u = rng.normal(size=4), rng.normal(size=1)
        for a, b in zip(src(x, u), saved(x, u)):
            np.testing.assert_array_equal(np.array(a), np.array(b))


def test_config_hash_covers_the_model_function(model_dir):
    """... and a loaded config reads the model module as it is now (it is reloaded)."""
    p = model_dir / "h.toml"
    p.write_text(controller_toml('python = "usermod:pendulum"\nx_op = [0.5, 0.0]\nC = [[1.0, 0.0]]'))
    h1, h2 = load(p).sha256, load(p).sha256
    (model_dir / "usermod.py").write_text(USERMOD.replace("- 0.2 * x[1]", "- 0.25 * x[1]"))
    assert h1 == h2 != load(p).sha256


def test_trim_of_the_quadrotor_is_the_hover_thrust():
    """The nonlinear quadrotor as a user's CasADi function: at rest, level, the trim input is
    (m g, 0, 0, 0), and the linearisation there is the built-in hover model's."""
    import mpcgen
    from mpcgen.config import Vehicle
    from mpcgen.models import linearise_at_hover, quadrotor_dynamics

    v = Vehicle()
    q = quadrotor_dynamics(v, inertia=v.model_inertia, drag=False, gyro=False)
    x, u = ca.SX.sym("x", 12), ca.SX.sym("u", 4)
    f = ca.Function("quad", [x, u], [q(x, u, 0, ca.DM.zeros(3))])
    C = np.zeros((3, 12))
    C[0, 0] = C[1, 1] = C[2, 2] = 1.0
    cfg = mpcgen.parse({"controllers": {"quad": {
        "Ts": 0.02, "N": 10, "Q": np.ones(3), "R": np.ones(4), "u_min": [0.0, -1, -1, -1],
        "u_max": [40.0, 1, 1, 1], "model": {"casadi": f, "C": C}}}})
    m = cfg.controllers["quad"].model
    np.testing.assert_allclose(m.u_op, [v.mass * v.g, 0, 0, 0], atol=1e-9)
    hover = linearise_at_hover(v)
    np.testing.assert_allclose(m.A, hover.A, atol=1e-12)
    np.testing.assert_allclose(m.B, hover.B, atol=1e-12)
    np.testing.assert_allclose(m.affine, hover.c, atol=1e-9)
