"""An adversarial review's cases, re-run: code in configs runs only with the
opt-in, and every value the review found accepted-but-broken is refused in one line or works.

Each case states the review's finding it re-runs. The observer's and the QP's cases are in
``test_observer_health.py`` and ``test_qp_truth.py``.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

import mpcgen
from mpcgen.cli import main
from mpcgen.config import ConfigError

ROOT = Path(__file__).resolve().parents[1]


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


def model_config(model: str, allow: bool | None = None, head: str = "") -> str:
    """A one-controller config whose model table is ``model``."""
    opt = "" if allow is None else f"allow_code = {str(allow).lower()}\n"
    return (f"{opt}{head}[controllers.c]\nTs = 0.1\nN = 10\nQ = [1.0]\nR = [0.1]\n"
            f"u_min = [-20.0]\nu_max = [20.0]\n[controllers.c.model]\n{model}\n")


def usermod(tmp_path: Path, body: str, name: str = "usermod") -> None:
    (tmp_path / f"{name}.py").write_text(textwrap.dedent(body))


PENDULUM = """
import casadi as ca

def f():
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 1)
    return ca.Function("f", [x, u], [ca.vertcat(x[1], {a} * x[0] + u[0])])
"""
CODE = 'python = "usermod:f"\nC = [[1.0, 0.0]]'


# ------------------------------------------------------------------------------------------
# 1. Code in configs runs only with the opt-in


def test_a_python_model_is_refused_without_the_opt_in_and_its_module_does_not_run(tmp_path, capsys):
    # review: `python = "module:function"` imported the module (its top level ran) in `check`
    marker = tmp_path / "ran"
    usermod(tmp_path, f"open({str(marker)!r}, 'w').write('x')\n" + PENDULUM.format(a=1.0))
    p = tmp_path / "c.toml"
    p.write_text(model_config(CODE))
    one_line_error(capsys, ["check", "--no-certify", p], "controllers.c.model.python", "--allow-code")
    assert not marker.exists()
    p.write_text(model_config(CODE, allow=False))
    one_line_error(capsys, ["check", "--no-certify", p], "allow_code = true")
    assert not marker.exists()


@pytest.mark.parametrize("how", ["flag", "key", "argument"])
def test_the_opt_in_runs_the_model(tmp_path, capsys, how):
    usermod(tmp_path, PENDULUM.format(a=1.0))
    p = tmp_path / "c.toml"
    p.write_text(model_config(CODE, allow=True if how == "key" else None))
    if how == "argument":
        A = mpcgen.load(p, allow_code=True).controllers["c"].model.A
        np.testing.assert_array_equal(A, [[0.0, 1.0], [1.0, 0.0]])
        return
    assert main(["check", "--no-certify", *(["--allow-code"] if how == "flag" else []), str(p)]) == 0


def test_a_native_casadi_file_is_refused_without_the_opt_in_and_its_library_is_not_loaded(tmp_path, capsys):
    # review: a .casadi file saved from casadi.external made `check` dlopen a native library
    marker = tmp_path / "constructor_ran"
    gen = ('import casadi as ca; x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 1); '
           'ca.Function("f", [x, u], [ca.vertcat(x[1], u[0])]).generate("f_gen.c")')
    subprocess.run([sys.executable, "-c", gen], cwd=tmp_path, check=True)  # it writes to the cwd
    (tmp_path / "ctor.c").write_text(
        '#include <stdio.h>\n__attribute__((constructor)) static void ran(void)\n'
        f'{{ FILE *f = fopen("{marker}", "w"); if (f) fclose(f); }}\n')
    subprocess.run(["cc", "-shared", "-fPIC", "-o", str(tmp_path / "libf.so"), str(tmp_path / "f_gen.c"),
                    str(tmp_path / "ctor.c")], check=True)
    # saving an external loads it here, in the test: the marker is then removed
    ca.external("f", str(tmp_path / "libf.so")).save(str(tmp_path / "ext.casadi"))
    marker.unlink()
    p = tmp_path / "c.toml"
    p.write_text(model_config('casadi = "ext.casadi"\nC = [[1.0, 0.0]]'))
    one_line_error(capsys, ["check", "--no-certify", p], "controllers.c.model.casadi", "shared library")
    assert not marker.exists()


def test_a_plain_casadi_file_needs_no_opt_in(capsys):
    assert main(["check", "--no-certify", str(ROOT / "configs" / "cartpole.toml")]) == 0


@pytest.mark.parametrize("body, needle", [
    ("import sys\nsys.exit(0)\n", "exit(0)"),                         # review: check exited 0
    ("import os\ndef f():\n    os.abort()\n", "SIGABRT"),              # review: exited 134
    ("def f():\n    raise KeyError('boom')\n", "boom"),
    ("def f():\n    import os\n    os._exit(7)\n", "status 7"),
    ("def f():\n    return 3\n", "returned int"),
])
def test_a_model_function_that_exits_aborts_or_raises_is_one_line(tmp_path, capsys, body, needle):
    usermod(tmp_path, body)
    p = tmp_path / "c.toml"
    p.write_text(model_config(CODE, allow=True))
    for cmd in (["check", "--no-certify"], ["build", "--no-compile", "--out", tmp_path / "g"]):
        one_line_error(capsys, [*cmd, p], "controllers.c.model.python", needle)
    assert not (tmp_path / "g" / "c.h").exists()


def test_a_standard_library_function_is_not_a_model(tmp_path, capsys):
    # review: python = "sys:exit" made check and build exit 0 having written nothing
    p = tmp_path / "c.toml"
    for v in ("sys:exit", "os:abort"):
        p.write_text(model_config(f'python = "{v}"\nC = [[1.0, 0.0]]', allow=True))
        one_line_error(capsys, ["check", "--no-certify", p], "a module file beside the config")


def test_two_configs_whose_modules_share_a_name_each_get_their_own(tmp_path):
    # review: mpcgen.load("A/cfg.toml"); mpcgen.load("B/cfg.toml") gave B the A matrix of A
    for folder, a in (("A", 1.0), ("B", -3.0)):
        (tmp_path / folder).mkdir()
        usermod(tmp_path / folder, PENDULUM.format(a=a))
        (tmp_path / folder / "cfg.toml").write_text(model_config(CODE, allow=True))
    A = mpcgen.load(tmp_path / "A" / "cfg.toml").controllers["c"].model.A
    B = mpcgen.load(tmp_path / "B" / "cfg.toml").controllers["c"].model.A
    assert A[1, 0] == 1.0 and B[1, 0] == -3.0
    assert "usermod" not in sys.modules


def test_a_damaged_casadi_file_is_refused_within_its_memory_limit(tmp_path, capsys):
    # one letter of configs/cartpole.casadi changed: a size field that asks for gigabytes
    # (loaded in-process this took 12 s and 2.1 GB, then crashed)
    text = list((ROOT / "configs" / "cartpole.casadi").read_text().strip())
    assert text[1199] == "a"
    text[1199] = "b"
    (tmp_path / "cartpole.casadi").write_text("".join(text))
    (tmp_path / "cartpole.toml").write_bytes((ROOT / "configs" / "cartpole.toml").read_bytes())
    one_line_error(capsys, ["check", "--no-certify", tmp_path / "cartpole.toml"],
                   "controllers.cartpole.model.casadi", "bad_alloc")


def test_allow_code_must_be_a_boolean(tmp_path):
    with pytest.raises(ConfigError, match="allow_code"):
        mpcgen.parse({"allow_code": "yes", "controllers": {}})


# ------------------------------------------------------------------------------------------
# 4. Every accepted value works: the review's broken values are refused in one line


DI_ROWS = {"model": {"A": [[0.0, 1.0], [0.0, 0.0]], "B": [[0.0], [1.0]], "C": [[1.0, 0.0]]},
           "Ts": 0.1, "N": 10, "Q": [1.0], "R": [0.1], "u_min": [-1.0], "u_max": [1.0]}


def rows_config(**constraint) -> dict:
    c = dict(DI_ROWS, constraint=[constraint])
    return {"name": "rows", "controllers": {"c": c}}


@pytest.mark.parametrize("changes, key", [
    # review: Q = 1e308 gave a traceback; with the drag model's smaller prediction matrices its
    # Hessian stays finite (1e305) and builds, so the weight that overflows H is R's
    ({"controllers.altitude.R": [1e308]}, "controllers.altitude"),
    ({"controllers.altitude.observer.initial_std": [1e200] * 4}, "initial_std"),  # bare inf in C
    ({"controllers.altitude.observer.initial_std": [0.0, 0.0, 1e15, 0.0]}, "initial_std"),
    ({"controllers.altitude.observer.rate": 1e-300}, "observer.rate"),       # review: LinAlgError
    ({"controllers.altitude.observer.rate": 1e6}, "observer.rate"),          # review: check > 240 s
    ({"controllers.altitude.observer.rate": 1e4, "controllers.altitude.observer.max_delay": 1.0},
     "observer.max_delay"),                                                   # review: 240 MB struct
    ({"sim.mocap_latency": 1e300}, "sim.mocap_latency"),                     # review: OverflowError
    ({"vehicle.drag_linear": [1e300, 0.5, 0.3]}, "vehicle.drag_linear[0]"),  # review: matplotlib
])
def test_the_reviews_broken_values_are_refused_in_one_line(tmp_path, capsys, changes, key):
    from config_variants import variant, write

    p = write(tmp_path, variant(changes))
    for cmd in (["check", "--no-certify"], ["build", "--no-compile", "--out", tmp_path / "g"]):
        one_line_error(capsys, [*cmd, p], key)
    assert not (tmp_path / "g" / "altitude.c").exists()


@pytest.mark.parametrize("constraint, key", [
    ({"Ax": [[1e200, 0.0]], "ub": [1.0]}, "constraint[0].Ax[0]"),  # review: nan in the C
    ({"Au": [[1e300]], "ub": [1.0]}, "constraint[0].Au[0]"),       # review: status 1, violated 9e299
    ({"Ax": [[0.0, 0.0]], "ub": [1.0]}, "constraint[0].Ax[0]"),    # a row of zeros
    ({"Ax": [[1.0, 0.0]], "ub": [1e200]}, "constraint[0].ub[0]"),
    ({"Ax": [[1.0, 0.0]] * 1000, "ub": [1.0] * 1000}, "controllers.c.constraint"),  # 10,000 rows
])
def test_constraint_rows_that_break_the_c_or_the_time_budget_are_refused(tmp_path, capsys, constraint, key):
    # review: a 10,000-row table ran `build` past 300 s (2,000 rows: `check` 83 s)
    from config_variants import write

    p = write(tmp_path, rows_config(**constraint))
    one_line_error(capsys, ["check", "--no-certify", p], key)


@pytest.mark.parametrize("argv, needle", [
    (["faults", "@", "--workers", "999"], "--workers"),            # review: hung, 500+ processes
    (["faults", "@", "--seeds", "1000000000"], "--seeds"),         # review: MemoryError
    (["faults", "@", "--faults", ""], "--faults"),                 # review: exit 0, empty report
    (["faults", "@", "--faults", "nosuch"], "--faults"),
    (["faults", "@", "--duration", "0"], "--duration"),            # review: named --seeds, no prefix
    (["faults", "@", "--duration", "3"], "--duration"),            # review: onset after the flight
                                                                   # counted as recovered
    (["campaign", "@", "--flights", "1000000000", "--vary", "mass=0.9..1.1"], "--flights"),
    (["campaign", "@", "--flights", "2", "--workers", "999", "--vary", "mass=0.9..1.1"], "--workers"),
])
def test_counts_and_workers_are_bounded(tmp_path, capsys, argv, needle):
    argv = [str(ROOT / "config.toml") if a == "@" else a for a in argv]
    one_line_error(capsys, [*argv, "--out", tmp_path / "o", "--quiet"], needle)
    assert not (tmp_path / "o" / "faults.md").exists()


# ------------------------------------------------------------------------------------------
# 6. The small ones


def test_two_configs_built_into_one_out_stay_owned_and_rebuild(tmp_path, capsys):
    # review: two configs built into one --out left orphans, and then the rebuild was refused
    import json

    from config_variants import write

    a = write(tmp_path, {"name": "one", "controllers": {"c": dict(DI_ROWS)}}, "a")
    b = write(tmp_path, {"name": "two", "controllers": {"d": dict(DI_ROWS)}}, "b")
    out = tmp_path / "g"
    for p in (a, b, a, b):
        assert main(["build", "--no-compile", "--out", str(out), str(p)]) == 0
    names = sorted(f.name for f in out.iterdir())
    assert names == ["c.c", "c.h", "d.c", "d.h", "manifest.json", "one_solver.c", "one_solver.h",
                     "two_solver.c", "two_solver.h"], names
    assert json.loads((out / "manifest.json").read_text())["other_files"] == {
        "c.c": "one", "c.h": "one", "one_solver.c": "one", "one_solver.h": "one"}
    # the same config with its controller renamed: its old files go, the other config's stay
    b2 = write(tmp_path, {"name": "two", "controllers": {"e": dict(DI_ROWS)}}, "b2")
    (out / "mine.txt").write_text("a user's file")
    assert main(["build", "--no-compile", "--out", str(out), str(b2)]) == 0
    assert not (out / "d.c").exists() and (out / "e.c").exists() and (out / "c.c").exists()
    assert (out / "mine.txt").read_text() == "a user's file"  # never mpcgen's to remove
    capsys.readouterr()


@pytest.mark.parametrize("kwargs, error", [
    ({"precision": "half"}, ValueError),    # review: KeyError
    ({"backend": "fortran"}, ValueError),
])
def test_compile_refuses_bad_arguments_in_words(kwargs, error):
    with pytest.raises(error, match="precision|backend"):
        mpcgen.compile({"name": "x", "controllers": {"c": dict(DI_ROWS)}}, **kwargs)


def test_compile_refuses_a_config_of_the_wrong_type():
    with pytest.raises(TypeError, match="config: got int"):  # review: AttributeError
        mpcgen.compile(123)
