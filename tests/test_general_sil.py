"""General linear MPC from Python and in the SIL: the Python API, ``mpcgen sim`` for any
config that is not the quadrotor cascade, and the shipped examples checked, built and flown.

Independent references: the Python reference law for the compiled C, scipy's integrator for
the SIL's CVODES plant, the exact ZOH of the double integrator by hand for the linear plant.
"""

from __future__ import annotations

import csv as _csv
import json
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from mpcgen.cli import main
from mpcgen.config import load
from mpcgen.laws import law_data
from test_general import CONFIGS, ROOT, controller_toml, one_line_error

# ------------------------------------------------------------------------------------------
# The Python API


def cartpole_dict():
    """The shipped cart-pole config as a dict with numpy values and the CasADi function itself."""
    import tomllib

    data = tomllib.loads((CONFIGS / "cartpole.toml").read_text())
    c = data["controllers"]["cartpole"]
    c["Q"], c["R"] = np.array(c["Q"]), np.array(c["R"])
    c["u_min"], c["u_max"], c["N"] = np.array(c["u_min"]), np.array(c["u_max"]), np.int64(c["N"])
    c["model"]["casadi"] = ca.Function.load(str(CONFIGS / "cartpole.casadi"))
    c["model"]["x_op"] = np.zeros(4)
    return data


def test_parse_takes_numpy_and_a_casadi_function_like_the_file():
    import mpcgen

    a = law_data(mpcgen.parse(cartpole_dict()).controllers["cartpole"], None)
    b = law_data(mpcgen.load(CONFIGS / "cartpole.toml").controllers["cartpole"], None)
    np.testing.assert_array_equal(a.qp.H, b.qp.H)
    np.testing.assert_array_equal(a.G, b.G)


@pytest.mark.slow
def test_compiled_controller_solves_like_the_reference_and_reset_clears_the_warm_start(tmp_path):
    import mpcgen

    cfg = mpcgen.load(CONFIGS / "dcmotor.toml")
    ctl = mpcgen.compile(cfg, build_dir=tmp_path / "a")["servo"]
    ref = mpcgen.compile(cfg, backend="python")["servo"]
    assert ctl.states == ("theta", "omega", "i") and ctl.inputs == ("V",)
    rng = np.random.default_rng(3)
    saturated = 0
    for _ in range(8):  # one output reference held (ny,), or the full (N, ny) array
        x, w = rng.normal(size=3) * [0.5, 5.0, 0.2], rng.normal(size=1) * 0.5
        u, st = ctl.solve(x, w)
        u_ref, st_ref = ref.solve(x, np.tile(w, (40, 1)))
        assert st == st_ref and st >= 0
        saturated += st == 1
        np.testing.assert_allclose(u, u_ref, atol=1e-8)
        np.testing.assert_allclose(ctl.plan, ref.plan, atol=1e-8)
        assert ctl.plan.shape == (40, 1) and np.all(np.abs(ctl.plan) <= 10.0)
    assert saturated >= 2
    # after reset() the next solve is a cold start: bit for bit the one of a fresh controller
    x, w = np.array([3.0, 0.0, 0.0]), np.zeros(1)  # 3 rad off: the first moves saturate
    ctl.solve(x, w)
    ctl.solve(x, w)  # warm: the active set of the same instance
    warm_iters = ctl.iterations
    ctl.reset()
    u1, _ = ctl.solve(x, w)
    fresh = mpcgen.compile(cfg, build_dir=tmp_path / "b")["servo"]
    u2, _ = fresh.solve(x, w)
    assert np.array_equal(u1, u2) and np.array_equal(ctl.plan, fresh.plan)
    assert ctl.iterations == fresh.iterations > warm_iters
    with pytest.raises(ValueError, match="w has 3 entries"):
        ctl.solve(x, np.zeros(3))


# ------------------------------------------------------------------------------------------
# Any config in the SIL, and the shipped examples


def sim(capsys, cfg, out, *extra):
    rc = main(["sim", str(cfg), "--out", str(out), "--quiet", *map(str, extra)])
    o, err = capsys.readouterr()
    assert rc == 0, err
    return json.loads((Path(out) / "summary.json").read_text()), o


def test_sil_plant_integrates_the_nonlinear_model():
    """The SIL's CVODES step against scipy's integrator on the same CasADi function."""
    from scipy.integrate import solve_ivp

    from firmware_sim.generic import Plant

    cfg = load(CONFIGS / "cartpole.toml")
    spec = cfg.controllers["cartpole"]
    plant = Plant(spec, cfg)
    f = spec.model.function
    x0, u = np.array([0.1, -0.2, 0.4, 0.3]), np.array([0.7])
    sol = solve_ivp(lambda t, x: np.array(f(x, u)[0], dtype=float).ravel(), (0, spec.Ts), x0,
                    method="DOP853", rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(plant.step(x0, u), sol.y[:, -1], rtol=1e-7, atol=1e-9)


@pytest.mark.parametrize("example", ["cartpole", "dcmotor"])
@pytest.mark.slow
def test_shipped_example_checks_builds_and_flies(example, tmp_path, capsys):
    cfg = CONFIGS / f"{example}.toml"
    assert main(["check", str(cfg), "--samples", "200"]) == 0
    out = capsys.readouterr().out
    assert "linearised at x_op" in out and "terminal cost from the discrete Riccati" in out
    assert main(["build", str(cfg), "--out", str(tmp_path / "gen"), "--build-dir", str(tmp_path / "b")]) == 0
    capsys.readouterr()
    assert (tmp_path / "gen" / f"{'cartpole' if example == 'cartpole' else 'servo'}.h").is_file()
    summary, _ = sim(capsys, cfg, tmp_path / "sim", "--build-dir", tmp_path / "b")
    for scen, per in summary.items():
        for entry in per.values():
            assert not entry["diverged"] and entry["plant"].startswith("nonlinear CasADi")
            assert (tmp_path / "sim" / f"{scen}.png").stat().st_size > 10000
            assert set(entry["statuses"]) <= {"0", "1"}
    if example == "cartpole":
        tilt, step = summary["tilt"]["cartpole"]["outputs"], summary["step"]["cartpole"]["outputs"]
        assert tilt["theta"]["settling_s"] < 2.8 and tilt["theta"]["final_abs_error"] < 0.01
        assert step["p"]["settling_s"] < 2.0 and step["p"]["final_abs_error"] < 0.01
        # the (soft) state constraints hold on the nonlinear plant to a few mm and mrad, and
        # they are active: the cart stops at -0.1 m in the tilt scenario, the pole at -0.2 rad
        # in the step
        def column(scen, name):
            with open(tmp_path / "sim" / f"{scen}_cartpole.csv") as fh:
                return np.array([float(r[name]) for r in _csv.DictReader(fh)])
        assert -0.1 - 3e-3 <= column("tilt", "y_p").min() <= -0.1 + 3e-3
        assert -0.2 - 3e-3 <= column("step", "y_theta").min() <= -0.2 + 3e-3
        assert np.abs(column("step", "y_theta")).max() <= 0.2 + 3e-3
        assert column("step", "y_p").max() <= 1.05
        assert summary["tilt"]["cartpole"]["statuses"]["1"] > 10
    else:
        step, sine = summary["step"]["servo"]["outputs"]["theta"], summary["sine"]["servo"]["outputs"]["theta"]
        assert step["settling_s"] < 0.4 and step["final_abs_error"] < 0.01
        assert sine["rmse"] < 0.01  # with preview, 1 Hz is tracked to a few mrad
    csv = sorted((tmp_path / "sim").glob("*.csv"))
    assert len(csv) == 2
    head = csv[0].read_text().splitlines()[0].split(",")
    assert head[0] == "t" and "status" in head and "solve_us" in head


MATRIX_SIM = """
name = "di"
[controllers.di]
Ts = 0.05
N = 30
Q = [10.0]
R = [0.1]
u_min = [-1.0]
u_max = [1.0]
terminal = "dare"
[controllers.di.model]
A = [[0.0, 1.0], [0.0, 0.0]]
B = [[0.0], [1.0]]
C = [[1.0, 0.0]]
states = ["pos", "vel"]
inputs = ["acc"]
outputs = ["pos"]
[sim]
seed = 4
[[sim.scenario]]
name = "step"
duration = 8.0
reference = [{ output = "pos", step = 2.0, at = 0.5 }]
noise = 0.001
[[sim.scenario]]
name = "sine"
duration = 6.0
x0 = [0.5, 0.0]
reference = [{ output = 0, sine = 0.3, period = 4.0, at = 1.0 }]
"""


@pytest.mark.slow
def test_matrix_config_without_vehicle_is_flown_on_its_linear_model(tmp_path, capsys):
    p = tmp_path / "di.toml"
    p.write_text(MATRIX_SIM)
    summary, table = sim(capsys, p, tmp_path / "out", "--law", "python")
    st = summary["step"]["di"]
    assert st["plant"] == "linear model (exact ZOH)" and not st["diverged"]
    assert st["input_at_bound_fraction"] > 0.05  # a 2 m step at |acc| <= 1 saturates
    assert st["outputs"]["pos"]["final_abs_error"] < 0.01 and st["outputs"]["pos"]["settling_s"] < 6
    assert "step" in table and "sine" in table
    # the logged flight, against an independent closed loop: the exact ZOH of the double
    # integrator by hand and the reference law, with the logged (noisy) measurements
    with open(tmp_path / "out" / "step_di.csv") as fh:
        rows = list(_csv.DictReader(fh))
    t = np.array([float(r["t"]) for r in rows])
    u = np.array([float(r["u_acc"]) for r in rows])
    pos = np.array([float(r["x_pos"]) for r in rows])
    vel = np.array([float(r["x_vel"]) for r in rows])
    Ts = 0.05
    np.testing.assert_allclose(pos[1:], pos[:-1] + Ts * vel[:-1] + Ts**2 / 2 * u[:-1], atol=1e-12)
    np.testing.assert_allclose(vel[1:], vel[:-1] + Ts * u[:-1], atol=1e-12)
    np.testing.assert_allclose(np.diff(t), Ts, atol=1e-12)
    assert np.all(np.abs(u) <= 1.0 + 1e-12)


SIM_ERRORS = [
    ("", "sim.scenario", "at least one [[sim.scenario]]"),
    ('[[sim.scenario]]\nname = "a"\nspeed = 1\n', "sim.scenario[0].speed", "known keys"),
    ('[[sim.scenario]]\nname = "a"\nx0 = [1.0]\n', "sim.scenario[0].x0", "2 numbers"),
    ('[[sim.scenario]]\nname = "a"\nreference = [{ output = "vel", step = 1.0 }]\n',
     "sim.scenario[0].reference[0].output", "one of ['pos']"),
    ('[[sim.scenario]]\nname = "a"\nreference = [{ sine = 1.0 }]\n',
     "sim.scenario[0].reference[0].period", "period"),
    ('[[sim.scenario]]\nname = "a"\nreference = [{ step = 1.0, sine = 1.0, period = 1.0 }]\n',
     "sim.scenario[0].reference[0]", "exactly one of"),
    ('[[sim.scenario]]\nname = "a b"\n', "sim.scenario[0].name", "letters"),
    ('[[sim.scenario]]\nname = "a"\nduration = -1\n', "sim.scenario[0].duration", "> 0"),
]


@pytest.mark.parametrize(("extra", "key", "expected"), SIM_ERRORS)
def test_sim_of_what_it_cannot_fly_is_one_line_exit_2(tmp_path, capsys, extra, key, expected):
    p = tmp_path / "c.toml"
    base = MATRIX_SIM[: MATRIX_SIM.index("[sim]")]
    p.write_text(base + extra)
    one_line_error(capsys, ["sim", p, "--out", tmp_path / "o", "--law", "python"], key, expected)


@pytest.mark.parametrize(("extra", "key", "expected"), SIM_ERRORS[1:])
def test_check_finds_a_bad_scenario_table_as_sim_does(tmp_path, capsys, extra, key, expected):
    # a config without [[sim.scenario]] checks (it only cannot be flown); a bad table does not
    p = tmp_path / "c.toml"
    base = MATRIX_SIM[: MATRIX_SIM.index("[sim]")]
    p.write_text(base + extra)
    one_line_error(capsys, ["check", p, "--no-certify"], key, expected)


def test_check_counts_good_scenario_tables_and_ignores_none(tmp_path, capsys):
    p = tmp_path / "c.toml"
    p.write_text(MATRIX_SIM)
    assert main(["check", str(p), "--no-certify"]) == 0
    n = MATRIX_SIM.count("[[sim.scenario]]")
    assert f"1 controller(s), {n} sim scenario(s), valid" in capsys.readouterr().out
    p.write_text(MATRIX_SIM[: MATRIX_SIM.index("[sim]")])
    assert main(["check", str(p), "--no-certify"]) == 0
    assert "1 controller(s), valid" in capsys.readouterr().out


def test_sim_of_a_matrix_cascade_or_an_unknown_scenario_is_one_line(tmp_path, capsys):
    p = tmp_path / "c.toml"
    two = controller_toml("A = [[-1.0]]\nB = [[1.0]]\nC = [[1.0]]", name="a") + \
        controller_toml("A = [[-1.0]]\nB = [[1.0]]\nC = [[1.0]]", name="b")
    p.write_text(two + '[[cascade]]\nfrom = "a"\nto = "b"\ninto = [0]\n'
                 '[[sim.scenario]]\nname = "s"\ncontroller = "a"\n')
    one_line_error(capsys, ["sim", p, "--out", tmp_path / "o"], "cascade", "no [[cascade]]")
    p.write_text(MATRIX_SIM)
    one_line_error(capsys, ["sim", p, "--out", tmp_path / "o", "--scenario", "helix"], "--scenario", "'step'")
    one_line_error(capsys, ["sim", ROOT / "config.toml", "--out", tmp_path / "o", "--scenario", "step"],
                   "--scenario", "helix")


@pytest.mark.slow
def test_generic_sil_flies_the_compiled_c_as_the_reference_law(tmp_path):
    """The same noisy flight with the compiled C and with the Python reference law."""
    from firmware_sim.generic import fly, scenarios
    from mpcgen.laws import PythonLaw
    from mpcgen.runtime import c_laws

    cfg = load(CONFIGS / "dcmotor.toml")
    sc = next(s for s in scenarios(cfg) if s.name == "step")  # the voltage saturates
    spec = cfg.controllers["servo"]
    c = fly(cfg, sc, c_laws(cfg, tmp_path)["servo"])
    p = fly(cfg, sc, PythonLaw(law_data(spec, None)))
    assert (c.u == spec.u_max).any() and (c.u == spec.u_min).any()
    np.testing.assert_allclose(c.u, p.u, atol=1e-7)
    np.testing.assert_allclose(c.y, p.y, atol=1e-8)
    np.testing.assert_array_equal(c.status, p.status)


@pytest.mark.slow
def test_discrete_matrix_model_is_flown_as_given(tmp_path, capsys):
    """A discrete-time model with feedthrough: the logged states follow x+ = A x + B u + c and
    the logged outputs y = C x + D u, with the matrices as written in the config."""
    model = ("A = [[0.9, 0.1], [0.0, 0.8]]\nB = [[0.0], [0.1]]\nC = [[1.0, 0.0]]\nD = [[0.05]]\n"
             "affine = [0.01, 0.0]\ndiscrete = true\n"
             'states = ["a", "b"]\ninputs = ["v"]\noutputs = ["y"]\n')
    p = tmp_path / "d.toml"
    p.write_text(controller_toml(model, 'terminal = "dare"')
                 + '[[sim.scenario]]\nname = "s"\nduration = 3.0\nnoise = 0.01\n'
                 'reference = [{ output = "y", step = 1.0, at = 0.5 }]\n')
    summary, _ = sim(capsys, p, tmp_path / "o", "--law", "python")
    e = summary["s"]["c"]
    assert e["plant"] == "linear model (discrete)" and not e["diverged"]
    with open(tmp_path / "o" / "s_c.csv") as fh:
        rows = list(_csv.DictReader(fh))
    x = np.array([[float(r["x_a"]), float(r["x_b"])] for r in rows])
    u = np.array([float(r["u_v"]) for r in rows])
    y = np.array([float(r["y_y"]) for r in rows])
    A, B, c = np.array([[0.9, 0.1], [0.0, 0.8]]), np.array([0.0, 0.1]), np.array([0.01, 0.0])
    np.testing.assert_allclose(x[1:], x[:-1] @ A.T + np.outer(u[:-1], B) + c, atol=1e-12)
    np.testing.assert_allclose(y, x[:, 0] + 0.05 * u, atol=1e-12)
