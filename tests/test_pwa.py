"""Explicit MPC (law "pwa": mpcgen/pwa.py, mpcgen/codegen/pwa.py, templates/pwa.c) against the
generated QP solver: the same first move on instances of the region, through the compiled C."""

import ctypes
import subprocess

import numpy as np
import pytest

from mpcgen.build import STRICT_CFLAGS
from mpcgen.cli import main
from mpcgen.codegen.pwa import render_pwa
from mpcgen.config import load
from mpcgen.config.region import region_of_spec, sample
from mpcgen.laws import QP_FALLBACK, PythonLaw, law_data
from mpcgen.pwa import explicit_law
from mpcgen.runtime import CController, compile_config

_D = ctypes.POINTER(ctypes.c_double)


def _pwa_config(root, tmp_path, name="dint", src="configs/double_integrator.toml"):
    text = (root / src).read_text().replace("\nN = ", '\nlaw = "pwa"\nN = ', 1)
    path = tmp_path / f"{name}_pwa.toml"
    path.write_text(text)
    return path


def _agreement(cfg, mod, name, n, seed):
    """Largest |u_pwa - u_qp| over n instances of the region, and how many found no region."""
    spec = cfg.controllers[name]
    fn = getattr(ctypes.CDLL(mod.__file__), f"{name}_pwa")
    fn.restype = ctypes.c_int
    ctl = CController(mod, name)
    X, W, UD, _ = sample(spec, region_of_spec(spec), np.random.default_rng(seed), n)
    u = np.zeros(spec.nu)
    err, outside = 0.0, 0
    for k in range(n):
        ctl.init()
        uq, st = ctl.qp(X[k], W[k], UD[k])
        x, w, ud = (np.ascontiguousarray(a, float) for a in (X[k], W[k], UD[k]))
        s = fn(x.ctypes.data_as(_D), w.ctypes.data_as(_D), ud.ctypes.data_as(_D), u.ctypes.data_as(_D))
        if s == 4:
            outside += 1
            continue
        assert s == st, f"instance {k}: pwa status {s}, QP status {st}"
        err = max(err, float(np.max(np.abs(np.asarray(uq) - u))))
    return err, outside


def test_pwa_c_equals_the_reference_qp_on_a_short_double_integrator(root, tmp_path):
    # Given the double integrator with N = 2 (4 bounds), its explicit law over its region,
    # rendered alone and compiled under the strict flags (and as C++)
    text = (root / "configs" / "double_integrator.toml").read_text().replace("N = 5 ", "N = 2 ")
    (tmp_path / "d3.toml").write_text(text)
    cfg = load(tmp_path / "d3.toml")
    spec = cfg.controllers["dint"]
    data = law_data(spec, None)
    ex = explicit_law(data, region_of_spec(spec))
    for f, t in render_pwa(spec, ex, banner="test").items():
        (tmp_path / f).write_text(t)
    so = tmp_path / "pwa.so"
    subprocess.run(["cc", *STRICT_CFLAGS, "-O1", "-shared", "-fPIC", "-o", str(so),
                    str(tmp_path / "dint_pwa.c")], check=True)
    subprocess.run(["c++", "-fsyntax-only", "-x", "c++", "-Wall", "-Werror",
                    str(tmp_path / "dint_pwa.c")], check=True)
    fn = ctypes.CDLL(str(so)).dint_pwa
    ref = PythonLaw(data)  # the QP by the reference solver (OSQP, polished), not the C
    # When 300 instances of the region go through both
    X, W, UD, _ = sample(spec, region_of_spec(spec), np.random.default_rng(3), 300)
    u = np.zeros(1)
    for k in range(len(X)):
        x, w, ud = (np.ascontiguousarray(a, float) for a in (X[k], W[k], UD[k]))
        st = fn(x.ctypes.data_as(_D), w.ctypes.data_as(_D), ud.ctypes.data_as(_D), u.ctypes.data_as(_D))
        ur, sr = ref.solve(x, w, ud)
        # Then each finds its critical region and the first moves agree to 1e-9
        assert st == sr and abs(u[0] - ur[0]) <= 1e-9, (k, st, sr, u, ur)


@pytest.mark.slow
def test_pwa_equals_the_qp_law_on_the_double_integrator(root, tmp_path):
    # Given the double integrator (N = 5, 10 bounds) with law "pwa", built
    cfg = load(_pwa_config(root, tmp_path))
    mod = compile_config(cfg, tmp_path / "build")
    # When 5,000 instances of its region go through dint_pwa and through the QP (dint_qp)
    err, outside = _agreement(cfg, mod, "dint", 5000, seed=11)
    # Then the first moves agree to 1e-9, and every instance finds its critical region
    assert err <= 1e-9 and outside == 0
    # and outside the region the law was computed over it says so rather than guess
    fn = getattr(ctypes.CDLL(mod.__file__), "dint_pwa")
    x, w, ud, u = (np.array(v, float) for v in ([400.0, -90.0], np.zeros(5), [0.0], [7.0]))
    assert fn(x.ctypes.data_as(_D), w.ctypes.data_as(_D), ud.ctypes.data_as(_D), u.ctypes.data_as(_D)) == 4
    assert u[0] == 7.0
    x[0] = np.nan
    assert fn(x.ctypes.data_as(_D), w.ctypes.data_as(_D), ud.ctypes.data_as(_D), u.ctypes.data_as(_D)) == -1


def test_pwa_above_the_region_limit_is_refused_in_one_line(root, tmp_path, capsys, monkeypatch):
    import mpcgen.pwa

    monkeypatch.setattr(mpcgen.pwa, "MAX_REGIONS", 5)
    path = _pwa_config(root, tmp_path)
    path.write_text(path.read_text().replace("N = 5 ", "N = 3 "))
    assert main(["build", str(path), "--out", str(tmp_path / "out"), "--no-compile"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("mpcgen: error: controllers.dint.law")
    assert "above the limit 5" in err[0]


@pytest.mark.slow
@pytest.mark.parametrize("name, src", [("dint", "configs/double_integrator.toml"),
                                       ("altitude", "config.toml")])
def test_pwa_equals_the_qp_law_on_100000_instances(root, tmp_path, name, src):
    # Given the double integrator, and the shipped altitude loop over its default region (a ramp
    # reference), with law "pwa"
    text = (root / src).read_text()
    if name == "altitude":
        head, tail = text.split("[controllers.altitude]\n", 1)
        text = head + "[controllers.altitude]\n" + tail.replace('law = "qp"', 'law = "pwa"', 1)
        assert 'law = "pwa"' in text
        path = tmp_path / "alt_pwa.toml"
        path.write_text(text)
    else:
        path = _pwa_config(root, tmp_path)
    cfg = load(path)
    mod = compile_config(cfg, tmp_path / "build")
    # When 100,000 instances of the region go through NAME_pwa and NAME_qp
    err, outside = _agreement(cfg, mod, name, 100_000, seed=5)
    # Then they agree to 1e-9, and (but for thin slivers the partition skips) all find a region
    assert err <= 1e-9 and outside <= 10


def test_solve_flies_the_pwa_law_and_falls_back_to_the_qp_outside(root, tmp_path):
    # Given the double integrator with N = 2 and law "pwa" over a region of states within 1 of
    # the origin (5 of its 9 critical regions), compiled (NAME_solve, NAME_pwa.c)
    text = (root / "configs" / "double_integrator.toml").read_text().replace("N = 5 ", "N = 2 ")
    text = text.replace("state = [[-5.0, 5.0], [-2.0, 2.0]]", "state = [[-1.0, 1.0], [-1.0, 1.0]]")
    assert "[-1.0, 1.0]]" in text
    path = _pwa_config(root, tmp_path)
    path.write_text(text.replace("\nN = ", '\nlaw = "pwa"\nN = ', 1))
    cfg = load(path)
    spec = cfg.controllers["dint"]
    mod = compile_config(cfg, tmp_path / "build")
    ctl = CController(mod, "dint")
    ref = PythonLaw(law_data(spec, None))  # the QP by OSQP (polished), not the C
    # When 300 instances of the region go through dint_solve
    X, W, UD, _ = sample(spec, region_of_spec(spec), np.random.default_rng(7), 300)
    for k in range(len(X)):
        u, st = ctl.solve(X[k], W[k], UD[k])
        ur, sr = ref.solve(X[k], W[k], UD[k])
        # Then the explicit law ran (no QP iteration), and its move and plan are the QP's to 1e-9
        assert st == sr and ctl.iterations == 0, (k, st, sr)
        assert np.max(np.abs(u - ur)) <= 1e-9 and np.max(np.abs(ctl.plan - ref.plan)) <= 1e-9
    # and a state outside the region, in a critical region the law lacks (position 4, velocity
    # -2: the second move at its bound, the first free), is solved by the QP, the status says so
    x, w, ud = np.array([4.0, -2.0]), np.zeros(2), np.zeros(1)
    u, st = ctl.solve(x, w, ud)
    assert st == QP_FALLBACK and ctl.iterations > 0
    assert abs(u[0] - ref.solve(x, w, ud)[0][0]) <= 1e-9
    # and so is every instance under input bounds other than the config's
    assert ctl.set_u_bounds([-0.5], [0.5]) == 0 and ref.set_bounds("u", [-0.5], [0.5]) == 0
    u, st = ctl.solve(X[0], W[0], UD[0])
    assert st == QP_FALLBACK and abs(u[0] - ref.solve(X[0], W[0], UD[0])[0][0]) <= 1e-9
