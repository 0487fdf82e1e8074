"""Linear MPC as its users know it: large horizons, control horizon and move
blocking, observers with constraints, soft outputs, infeasibility.

Every plan of the generated C is compared with an independent computation: the problem in
its sparse state-space form (tests/sparse_mpc.py: states and every move as variables,
dynamics and blocking as equality rows), solved by Clarabel and polished on its active set.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
import sparse_mpc

from mpcgen.config import ConfigError, parse
from mpcgen.discretise import discrete_model
from mpcgen.laws import law_data, python_laws
from mpcgen.runtime import c_controllers, compile_config

TOL = 1e-9


def rel_err(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.abs(a - b).max() / (1.0 + np.abs(b).max()))


def masses(n: int):
    """n unit masses in a chain of unit springs with light damping, a force on each: (A, B, C)
    of the positions and velocities, the positions measured."""
    nx = 2 * n
    A, B, C = np.zeros((nx, nx)), np.zeros((nx, n)), np.zeros((n, nx))
    for i in range(n):
        A[2 * i, 2 * i + 1] = 1.0
        A[2 * i + 1, 2 * i + 1] = -0.1
        A[2 * i + 1, 2 * i] = -1.0 - (i > 0) - (i < n - 1)  # a spring to the wall, and to each neighbour
        if i > 0:
            A[2 * i + 1, 2 * i - 2] = 1.0
        if i < n - 1:
            A[2 * i + 1, 2 * i + 2] = 1.0
        B[2 * i + 1, i] = 1.0
        C[i, 2 * i] = 1.0
    return A, B, C


def servo(**extra) -> dict:
    """A double integrator (position, velocity), |u| <= 1, plus ``extra`` keys."""
    t = {"Ts": 0.1, "N": 12, "Q": [10.0], "R": [0.1], "u_min": [-1.0], "u_max": [1.0],
         "model": {"A": [[0.0, 1.0], [0.0, 0.0]], "B": [[0.0], [1.0]], "C": [[1.0, 0.0]]}}
    t.update(extra)
    return t


def problem_of(law, **kw) -> sparse_mpc.Problem:
    """The independent problem of a controller (its discrete model and configured keys)."""
    s, m = law.spec, law.data.model
    return sparse_mpc.Problem(
        A=m.A, B=m.B, C=m.C, c=m.c, N=s.N, Q=s.Q, R=s.R, u_min=law.u_min, u_max=law.u_max,
        Rd=s.Rd, du_min=s.du_min, du_max=s.du_max, y_min=s.y_min, y_max=s.y_max,
        blocks=s.move_blocks, y_soft=s.y_soft, soft_weight=s.soft_weight, soft_l1=s.soft_l1, **kw)


def fly_against_sparse(ctl, law, rng, steps: int, amplitude: float = 1.0, **kw):
    """Closed loop on the model with the C; at each step the C's plan against the sparse
    reference's. Returns (worst relative error, steps with an active row, infeasible steps)."""
    s, m = law.spec, law.data.model
    prob = problem_of(law, **kw)
    x = np.zeros(s.nx)
    worst, active, infeasible = 0.0, 0, 0
    for k in range(steps):
        level = amplitude * (1.0 if (k // 20) % 2 == 0 else -1.0)
        w = np.full(s.N * s.ny, level) + 0.2 * np.sin(0.3 * k + np.arange(s.N * s.ny))
        u_prev = ctl.u_prev.copy()
        ref = sparse_mpc.solve(prob, x, w, s.u_ref, u_prev)
        u, st = ctl.solve(x, w, s.u_ref)
        if ref is None:
            infeasible += 1
            assert st == -3, f"step {k}: status {st} where the problem is infeasible"
        else:
            assert st in (0, 1), f"step {k}: status {st}"
            worst = max(worst, rel_err(ctl.plan, ref))
            active += st == 1
        x = m.A @ x + m.B @ u + m.c + 0.01 * rng.normal(size=s.nx)
    return worst, active, infeasible


@pytest.fixture(scope="module")
def blocked(tmp_path_factory):
    cfg = parse({"name": "blk", "controllers": {
        "nc": servo(Nc=3, du_min=[-0.3], du_max=[0.3], y_min=[-0.5], y_max=[0.6]),
        "mb": servo(move_blocks=[1, 1, 2, 4, 4], Rd=[0.2], y_min=[-0.8], y_max=[0.7],
                    constraint=[{"Ax": [[0.0, 1.0]], "lb": [-0.4], "ub": [0.4]}]),
    }})
    return cfg, compile_config(cfg, tmp_path_factory.mktemp("blk"))


def test_nc_is_blocks_of_one_then_the_rest():
    cfg = parse({"name": "b", "controllers": {"c": servo(Nc=3)}})
    assert cfg.controllers["c"].move_blocks == (1, 1, 10)
    assert law_data(cfg.controllers["c"], None).nz == 3


@pytest.mark.parametrize("name", ["nc", "mb"])
def test_blocked_c_equals_the_independent_blocked_qp(blocked, name):
    cfg, mod = blocked
    ctl, law = c_controllers(mod, cfg)[name], python_laws(cfg)[name]
    steps = [] if name == "nc" else [(np.array([[0.0, 1.0]]), [-0.4], [0.4], range(1, 13))]
    worst, active, infeasible = fly_against_sparse(ctl, law, np.random.default_rng(0), 80,
                                                   x_rows=steps)
    assert worst <= TOL, f"plan differs by {worst:.3g}"
    assert active >= 20, f"constraints active on {active} of 80 steps only"
    # the plan holds each input over its block
    s = cfg.controllers[name]
    starts = np.cumsum((0,) + s.move_blocks[:-1])
    for b, (i0, n) in enumerate(zip(starts, s.move_blocks)):
        assert np.all(ctl.plan[i0:i0 + n] == ctl.plan[i0])


@pytest.mark.parametrize("key, value, needle", [
    ("move_blocks", [1, 2, 3], "summing to N = 12"),
    ("move_blocks", [0, 12], "move_blocks[0]"),
    ("Nc", 13, "Nc"),
])
def test_bad_blocking_names_the_key(key, value, needle):
    with pytest.raises(ConfigError, match=needle.replace("[", r"\[").replace("]", r"\]")):
        parse({"name": "b", "controllers": {"c": servo(**{key: value})}})


def masses_controller(n: int, N: int, **extra) -> dict:
    A, B, C = masses(n)
    t = {"Ts": 0.1, "N": N, "Q": [10.0] * n, "R": [0.1] * n, "u_min": [-1.0] * n,
         "u_max": [1.0] * n, "model": {"A": A.tolist(), "B": B.tolist(), "C": C.tolist()}}
    t.update(extra)
    return t


def test_size_bounds_accept_nz_1000_and_n_500():
    ok = parse({"name": "big", "controllers": {"c": masses_controller(2, 500)}})
    assert ok.controllers["c"].N * ok.controllers["c"].nu == 1000  # built: test_nz_1000_builds_...
    with pytest.raises(ConfigError, match="N"):
        parse({"name": "big", "controllers": {"c": masses_controller(1, 501)}})
    with pytest.raises(ConfigError, match="1000"):
        parse({"name": "big", "controllers": {"c": masses_controller(3, 334)}})


@pytest.mark.slow
@pytest.mark.parametrize("n, N", [(2, 100), (4, 50)])
def test_long_horizons_build_and_equal_the_independent_qp(n, N, tmp_path):
    """N = 100 with two inputs and N = 50 with four: the C's plans
    equal the sparse reference's, input bounds active on most steps."""
    cfg = parse({"name": f"m{n}", "controllers": {"c": masses_controller(n, N, y_min=[-0.9] * n,
                                                                          y_max=[0.9] * n)}})
    mod = compile_config(cfg, tmp_path)
    ctl, law = c_controllers(mod, cfg)["c"], python_laws(cfg)["c"]
    worst, active, _ = fly_against_sparse(ctl, law, np.random.default_rng(1), 12)
    assert worst <= TOL, f"plan differs by {worst:.3g}"
    assert active >= 6


def loaded_servo(**extra) -> dict:
    """A damped mass (position, velocity) under a constant input load the controller does not
    know, with an offset-free observer of the position (one observer step per sample)."""
    t = servo(N=20, Q=[10.0], R=[0.01], u_min=[-2.0], u_max=[2.0],
              model={"A": [[0.0, 1.0], [0.0, -0.5]], "B": [[0.0], [1.0]], "C": [[1.0, 0.0]]},
              observer={"disturbance": "input", "rate": 10.0, "delay": 0.0,
                        "process_noise": [1e-6, 1e-6, 1e-4], "measurement_noise": [1e-4]})
    t.update(extra)
    return t


def fly_loaded(cfg, mod, name, w_level: float, load: float, steps: int = 400, settle: int = 100):
    """Closed loop of the C controller, the reference observer and the true plant (the model
    plus the load on its input): reference 0 while the observer learns the load (``settle``
    steps), then ``w_level``; returns the states after the settling, the C's and the
    reference's worst plan difference."""
    from mpcgen.observer import PythonObserver, observer_designs

    s = cfg.controllers[name]
    ctl, law = c_controllers(mod, cfg)[name], python_laws(cfg)[name]
    obs = PythonObserver(observer_designs(cfg)[name])
    m = law.data.model
    n = s.nx_model
    A, B = m.A[:n, :n], m.B[:n]
    x = np.zeros(n)
    u = np.array(s.u_ref, float)
    worst, xs = 0.0, []
    for k in range(steps):
        obs.update(m.C[:, :n] @ x, True, u)
        xa, ud = obs.mpc_input(s.u_ref)
        w = np.full(s.N * s.ny, w_level if k >= settle else 0.0)
        u, st = ctl.solve(xa, w, ud)
        ur, sr = law.solve(xa, w, ud)
        assert st in (0, 1) and sr == st
        worst = max(worst, rel_err(ctl.plan, law.plan))
        x = A @ x + B @ (u + load)  # the load: a constant force the model does not have
        xs.append(x.copy())
    return np.array(xs[settle:]), worst


@pytest.fixture(scope="module")
def loaded(tmp_path_factory):
    rows = [{"Ax": [[0.0, 1.0]], "lb": [-0.3], "ub": [0.3]}]
    cfg = parse({"name": "ld", "controllers": {
        # a velocity bound active on the way, a terminal cost and a control horizon
        "vel": loaded_servo(constraint=rows, terminal="dare", Nc=6),
        # a position bound below the reference: the position rests on it
        "pos": loaded_servo(constraint=[{"Ax": [[1.0, 0.0]], "ub": [0.8]}], terminal="dare",
                            move_blocks=[1, 1, 2, 4, 12]),
    }})
    return cfg, compile_config(cfg, tmp_path_factory.mktemp("ld"))


def test_observer_with_constraints_terminal_and_nc_is_offset_free(loaded):
    """A constant load of 0.4 on the input, learnt at rest: after a step of the reference the
    position reaches it to 1e-9, the velocity bound |v| <= 0.3 held by the plant (to the
    observer's residual error) and active on the way."""
    cfg, mod = loaded
    xs, worst = fly_loaded(cfg, mod, "vel", 1.0, 0.4)
    assert worst <= TOL
    assert abs(xs[-1, 0] - 1.0) < 1e-9, f"steady-state error {xs[-1, 0] - 1.0:.3g}"
    assert np.max(np.abs(xs[:, 1])) <= 0.3 + 1e-6
    assert np.sum(np.abs(xs[:, 1]) > 0.3 - 1e-3) >= 3, "the velocity bound is never active"


def test_disturbance_enters_the_constraint_rows_prediction(loaded):
    """Reference 1 above the bound x <= 0.8, under the load: the plant's position settles on
    the bound itself (0.8 to 1e-9), not 0.8 plus an offset the load would leave."""
    cfg, mod = loaded
    xs, worst = fly_loaded(cfg, mod, "pos", 1.0, 0.4)
    # at rest 20 rows on one position over 5 free moves are dependent: the C meets them to
    # its row tolerance 1e-9 (1 + |side|), which moves its plan from the reference's by ~1e-8
    assert worst <= 1e-7
    assert abs(xs[-1, 0] - 0.8) < 1e-9, f"rests at {xs[-1, 0]:.12g}"


INFEASIBLE_SIM = """
name = "ifs"
[controllers.di]
Ts = 0.1
N = 10
Q = [10.0]
R = [0.1]
u_min = [-1.0]
u_max = [1.0]
y_min = [-0.5]
y_max = [0.5]
[controllers.di.model]
A = [[0.0, 1.0], [0.0, 0.0]]
B = [[0.0], [1.0]]
C = [[1.0, 0.0]]
outputs = ["pos"]
[[sim.scenario]]
name = "far"                 # starts 3 m out: |u| <= 1 cannot bring it within 0.5 m soon
duration = 2.0
x0 = [3.0, 0.0]
reference = [{ output = "pos", step = 0.0, at = 0.0 }]
[[sim.scenario]]
name = "near"                # starts inside its bounds, stays there
duration = 2.0
x0 = [0.2, 0.0]
reference = [{ output = "pos", step = 0.3, at = 0.5 }]
"""


def test_sim_counts_statuses_and_fails_an_infeasible_flight(tmp_path, capsys):
    import json

    from mpcgen.cli import main

    p = tmp_path / "ifs.toml"
    p.write_text(INFEASIBLE_SIM)
    rc = main(["sim", str(p), "--out", str(tmp_path / "out"), "--quiet", "--law", "python"])
    table, err = capsys.readouterr()
    assert rc == 0, err
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    far, near = summary["far"]["di"], summary["near"]["di"]
    # 3 m out at |u| <= 1: y within 0.5 is out of reach for the first steps (x = 3 - t^2 / 2
    # at best), and the output is outside its bounds
    assert far["statuses"].get("-3", 0) >= 10 and far["failed"]
    assert any("left its bounds" in w for w in far["failures"])
    assert not near["failed"] and "-3" not in near["statuses"]
    assert sum(near["statuses"].values()) == near["samples"]
    far_line = next(ln for ln in table.splitlines() if ln.startswith("far"))
    assert "FAILED" in far_line and f"-3:{far['statuses']['-3']}" in far_line


@pytest.fixture(scope="module")
def soft_outputs(tmp_path_factory):
    y = {"y_min": [-0.5], "y_max": [0.6], "du_min": [-0.4], "du_max": [0.4]}
    cfg = parse({"name": "so", "controllers": {
        "l1": servo(y_soft=[True], soft_l1=1e3, soft_weight=1.0, **y),
        "quad": servo(y_soft=[True], soft_weight=10.0, **y),
    }})
    return cfg, compile_config(cfg, tmp_path_factory.mktemp("so"))


def test_exact_l1_soft_outputs_equal_the_hard_optimum_where_feasible(soft_outputs):
    """With an L1 weight above the hard problem's multipliers the soft optimum is the hard
    one (an exact penalty): the C's plan equals the hard sparse reference's to 1e-9 on every
    feasible instant, and the soft one's (with its slacks) everywhere, solving (status 0/1)
    where the hard problem has no solution. (The Python reference's OSQP polish misses the
    optimum on some of these instances by up to 0.3: it is not the reference here.)"""
    cfg, mod = soft_outputs
    ctl, law = c_controllers(mod, cfg)["l1"], python_laws(cfg)["l1"]
    hard = problem_of(law)
    hard.y_soft = None
    soft = problem_of(law)
    rng = np.random.default_rng(5)
    worst, feasible, infeasible, active = 0.0, 0, 0, 0
    for k in range(120):
        x = rng.normal(size=2) * (0.3 if k % 4 else 1.5)
        w = np.full(12, rng.uniform(-1.5, 1.5))
        ref = sparse_mpc.solve(hard, x, w, [0.0], ctl.u_prev.copy())
        ref_soft = sparse_mpc.solve(soft, x, w, [0.0], ctl.u_prev.copy())
        u, st = ctl.solve(x, w, [0.0])
        assert st in (0, 1), f"step {k}: status {st}"
        worst = max(worst, rel_err(ctl.plan, ref_soft))
        if ref is None:
            infeasible += 1
        else:
            feasible += 1
            active += st == 1
            worst = max(worst, rel_err(ctl.plan, ref))
    assert worst <= TOL, f"soft L1 optimum differs from the hard one by {worst:.3g}"
    assert feasible >= 40 and infeasible >= 5 and active >= 20, (feasible, infeasible, active)


def test_quadratic_soft_outputs_are_the_independent_soft_qp(soft_outputs):
    cfg, mod = soft_outputs
    ctl, law = c_controllers(mod, cfg)["quad"], python_laws(cfg)["quad"]
    prob = problem_of(law)
    rng = np.random.default_rng(6)
    worst = 0.0
    for _ in range(60):
        x = rng.normal(size=2)
        w = np.full(12, rng.uniform(-1.5, 1.5))
        ref = sparse_mpc.solve(prob, x, w, [0.0], ctl.u_prev.copy())
        u, st = ctl.solve(x, w, [0.0])
        assert st in (0, 1)
        worst = max(worst, rel_err(ctl.plan, ref))
    assert worst <= TOL, worst


@pytest.mark.parametrize("extra, needle", [
    ({"y_soft": [True]}, "y_min or y_max"),
    ({"y_min": [-1.0], "y_soft": [True]}, "soft_weight or soft_l1"),
    ({"y_min": [-1.0], "y_soft": [1], "soft_l1": 1.0}, "booleans"),
    ({"soft_l1": 1.0}, "y_soft beside it"),
    ({"y_min": [-1.0], "y_soft": [True], "soft_l1": -1.0}, "soft_l1"),
])
def test_bad_soft_output_keys_name_the_key(extra, needle):
    with pytest.raises(ConfigError, match=needle):
        parse({"name": "b", "controllers": {"c": servo(**extra)}})


@pytest.mark.slow
def test_the_python_reference_equals_the_c_on_exact_l1_soft_outputs(soft_outputs):
    """The Python reference law (OSQP, polished on its active set) on the exact-L1 instances
    where OSQP's adaptive step stalls (residual 1e-4 after 400,000 iterations, the reference
    then off by up to 0.3): its plan equals the C's, which equals the sparse reference's (the
    test above), to 1e-9."""
    cfg, mod = soft_outputs
    ctl, law = c_controllers(mod, cfg)["l1"], python_laws(cfg)["l1"]
    rng = np.random.default_rng(5)
    worst, active = 0.0, 0
    for k in range(60):
        x = rng.normal(size=2) * (0.3 if k % 4 else 1.5)
        w = np.full(12, rng.uniform(-1.5, 1.5))
        law.set_u_prev(ctl.u_prev.copy())
        u, st = ctl.solve(x, w, [0.0])
        ur, sr = law.solve(x, w, [0.0])
        assert sr == st, (k, sr, st)
        active += st == 1
        worst = max(worst, rel_err(law.plan, ctl.plan))
    assert worst <= TOL, f"the Python reference differs from the C by {worst:.3g}"
    assert active >= 20


@pytest.mark.slow
def test_nz_1000_builds_and_equals_the_independent_qp(tmp_path):
    """nz = N nu = 1000 (two masses, N = 500), output bounds active: the C's plans equal the
    sparse reference's (Clarabel on the state-space form, polished) to 1e-9."""
    cfg = parse({"name": "m1000", "controllers": {"c": masses_controller(2, 500, y_min=[-0.9] * 2,
                                                                          y_max=[0.9] * 2)}})
    mod = compile_config(cfg, tmp_path)
    ctl, spec = c_controllers(mod, cfg)["c"], cfg.controllers["c"]
    # what the sparse reference reads of a law: the spec, the discrete model and the bounds
    # (python_laws would condense the QP a second time, a minute at nz = 1000)
    law = SimpleNamespace(spec=spec, data=SimpleNamespace(model=discrete_model(spec, None)),
                          u_min=spec.u_min.copy(), u_max=spec.u_max.copy())
    assert ctl.nz == 1000
    worst, active, _ = fly_against_sparse(ctl, law, np.random.default_rng(1), 4)
    assert worst <= TOL, f"plan differs by {worst:.3g}"
    assert active >= 2
