"""Generated C as a product: deterministic bytes, strict C99, prefixed symbols, status codes."""

from __future__ import annotations

import re
import shutil
import subprocess
import warnings

import numpy as np
import pytest

from mpcgen.build import STRICT_CFLAGS
from mpcgen.cli import main as cli_main
from mpcgen.codegen import generate
from mpcgen.config import load
from mpcgen.laws import all_law_data
from mpcgen.precision import PrecisionWarning
from mpcgen.runtime import CController

LIBM = {"sqrt", "sqrtf", "fabs", "fabsf"}
# the flight software (NAME_flight.c) also rotates frames, points the thrust (sim.tilt_inversion)
# and compensates the battery
LIBM |= {f + p for f in ("cos", "sin", "sincos", "tan", "atan2", "pow", "remainder", "rint",
                         "floor", "ceil")
         for p in ("", "f")}


def test_committed_generated_sources_regenerate_byte_for_byte(shipped_cfg, root, tmp_path):
    files = generate(shipped_cfg, tmp_path / "gen")
    committed = root / "generated" / shipped_cfg.name
    assert sorted(p.name for p in committed.iterdir()) == sorted(files)
    for name, text in files.items():
        assert (committed / name).read_text() == text, \
            f"generated/{shipped_cfg.name}/{name} is stale: run `mpcgen build config.toml --no-compile`"


def test_two_generations_are_identical(shipped_cfg, tmp_path):
    a = generate(shipped_cfg, tmp_path / "a")
    b = generate(shipped_cfg, tmp_path / "b")
    assert a == b


def test_header_comment_names_config_hash_and_versions(shipped_cfg, tmp_path):
    import casadi

    files = generate(shipped_cfg, tmp_path)
    for name in shipped_cfg.controllers:
        for ext in ("c", "h"):
            first = files[f"{name}.{ext}"].splitlines()[0]
            assert f'config "{shipped_cfg.name}"' in first
            assert shipped_cfg.sha256[:16] in first
            assert f"CasADi {casadi.__version__}" in first and "mpcgen 0.1.0" in first


def test_no_paths_or_dates_in_output(shipped_cfg, tmp_path):
    files = generate(shipped_cfg, tmp_path)
    for name, text in files.items():
        assert str(tmp_path) not in text and "/work/" not in text and "/home/" not in text
        assert not re.search(r"20\d\d-\d\d-\d\d", text), name


def test_no_allocation_io_or_forbidden_calls(shipped_cfg, tmp_path):
    files = generate(shipped_cfg, tmp_path)
    for name, text in files.items():
        if name.endswith((".c", ".h")):
            code = re.sub(r"/\*.*?\*/", "", text, flags=re.S)
            for word in ("malloc", "calloc", "realloc", "free(", "printf", "alloca", "stdio.h"):
                assert word not in code, f"{name} contains {word}"


@pytest.mark.parametrize("compiler", ["gcc", "clang"])
@pytest.mark.parametrize("precision", ["double", "float"])
@pytest.mark.slow
def test_strict_warning_free_compile(shipped_cfg, tmp_path, compiler, precision):
    if shutil.which(compiler) is None:
        pytest.skip(f"{compiler} is not installed (make test installs it with apt-get)")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PrecisionWarning)
        generate(shipped_cfg, tmp_path, precision=precision)
    flags = list(STRICT_CFLAGS) + ["-O2", "-Wshadow", "-Wconversion"]
    if compiler == "gcc":
        flags.append("-Wstack-usage=4096")  # fixed, small stack frames (no VLA, no alloca)
    if precision == "float":
        flags.append("-Wdouble-promotion")
    for src in sorted(tmp_path.glob("*.c")):
        r = subprocess.run([compiler, *flags, "-c", str(src), "-o", str(src.with_suffix(".o"))],
                           capture_output=True, text=True)
        assert r.returncode == 0 and r.stderr == "", r.stderr


@pytest.mark.slow
def test_objects_need_only_libm_and_export_only_prefixed_symbols(shipped_cfg, tmp_path):
    files = generate(shipped_cfg, tmp_path)
    objs = []
    for f in sorted(files):
        if f.endswith(".c"):
            objs.append(tmp_path / (f[:-2] + ".o"))
            subprocess.run(["gcc", "-std=c99", "-O2", "-c", str(tmp_path / f), "-o", str(objs[-1])], check=True)
    whole = tmp_path / "all.o"  # everything the config emits, linked together
    subprocess.run(["ld", "-r", *map(str, objs), "-o", str(whole)], check=True)
    undefined = set(subprocess.run(["nm", "-u", str(whole)], capture_output=True, text=True,
                                   check=True).stdout.split()) - {"U"}
    assert undefined <= LIBM, f"the generated code needs {undefined - LIBM}"
    defined = subprocess.run(["nm", "-g", "--defined-only", str(whole)], capture_output=True,
                             text=True, check=True).stdout.split()[2::3]
    prefixes = tuple(f"{n}_" for n in shipped_cfg.controllers) + (f"{shipped_cfg.name}_",)
    assert defined and all(sym.startswith(prefixes) for sym in defined), defined


def test_float_literals_carry_the_f_suffix(shipped_cfg, tmp_path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PrecisionWarning)
        files = generate(shipped_cfg, tmp_path, precision="float")
    src = files["xy.c"]
    code = re.sub(r"/\*.*?\*/", "", src, flags=re.S)
    numbers = re.findall(r"(?<![\w.])-?\d+\.\d*(?:e[-+]?\d+)?f?", code)
    assert numbers and all(n.endswith("f") for n in numbers)
    assert "typedef float mpcgen_real;" in files[f"{shipped_cfg.name}_solver.h"]
    for f in (f"{shipped_cfg.name}_solver.h", f"{shipped_cfg.name}_solver.c"):
        assert all(n.endswith("f") for n in re.findall(r"(?<![\w.])-?\d+\.\d*(?:e[-+]?\d+)?f?",
                   re.sub(r"/\*.*?\*/", "", files[f], flags=re.S)))
    assert "#define CFG_ZERO 0.0f" in files[f"{shipped_cfg.name}_solver.h"]


def test_float_build_warns_naming_the_ill_conditioned_controllers(shipped_cfg, root, capsys, tmp_path):
    rc = cli_main(["build", str(root / "config.toml"), "--precision", "float", "--no-compile",
                   "--out", str(tmp_path)])
    assert rc == 0
    err = capsys.readouterr().err
    for name, d in all_law_data(shipped_cfg).items():
        too_large = d.cond_H * 2.0**-24 > 1e-5  # the criterion of the issue, computed here
        assert (f"controller '{name}'" in err) == too_large, (name, d.cond_H)
    # not vacuous: the shipped config has a controller too ill-conditioned for float
    assert any(d.cond_H * 2.0**-24 > 1e-5 for d in all_law_data(shipped_cfg).values())


MATRIX_CONFIG = """
name = "other"
[controllers.pend]
Ts = 0.01
N = 5
Q = [1.0]
R = [0.1]
u_min = [-2.0]
u_max = [2.0]
[controllers.pend.model]
A = [[0.0, 1.0], [9.0, 0.0]]
B = [[0.0], [1.0]]
C = [[1.0, 0.0]]
"""

DRIVER = r"""
#include "altitude.h"
#include "xy.h"
#include "attitude.h"
#include "pend.h"
int main(void) {
    altitude_workspace wa; xy_workspace wx; attitude_workspace wt; pend_workspace wp;
    double xa[2] = {0.9, 0.0}, wa_ref[ALTITUDE_N * ALTITUDE_NY], uda[1] = {14.75424}, ua[1];
    double xx[4] = {0.1, 0.0, -0.1, 0.0}, wx_ref[XY_N * XY_NY] = {0}, udx[2] = {0}, ux[2];
    double xt[6] = {0}, wt_ref[ATTITUDE_N * ATTITUDE_NY] = {0}, udt[3] = {0}, ut[3];
    double xp[2] = {0.1, 0.0}, wp_ref[PEND_N * PEND_NY] = {0}, udp[1] = {0}, up[1];
    int i, bad = 0;
    for (i = 0; i < ALTITUDE_N * ALTITUDE_NY; ++i) wa_ref[i] = 1.0;
    altitude_init(&wa); xy_init(&wx); attitude_init(&wt); pend_init(&wp);
    bad |= altitude_solve(&wa, xa, wa_ref, uda, ua) < 0;
    bad |= xy_solve(&wx, xx, wx_ref, udx, ux) < 0;
    bad |= attitude_solve(&wt, xt, wt_ref, udt, ut) < 0;
    bad |= pend_solve(&wp, xp, wp_ref, udp, up) < 0;
    return bad || !(ua[0] > 14.75424) || !(ux[0] < 0.0) || !(up[0] < 0.0);
}
"""


@pytest.mark.slow
def test_controllers_of_two_configs_link_into_one_binary(shipped_cfg, tmp_path):
    generate(shipped_cfg, tmp_path)
    other = tmp_path / "other.toml"
    other.write_text(MATRIX_CONFIG)
    generate(load(other), tmp_path)
    (tmp_path / "main.c").write_text(DRIVER)
    srcs = [str(p) for p in sorted(tmp_path.glob("*.c")) if p.name != "main.c"]
    exe = tmp_path / "cascade"
    subprocess.run(["gcc", *STRICT_CFLAGS, "-O2", "-I", str(tmp_path), str(tmp_path / "main.c"), *srcs,
                    "-lm", "-o", str(exe)], check=True, capture_output=True)
    assert subprocess.run([str(exe)]).returncode == 0


# ---- runtime behaviour of the status contract ----------------------------------------------


def ws_bytes(ctl: CController) -> bytes:
    return bytes(ctl.ffi.buffer(ctl.ws))


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf, 1e7])
@pytest.mark.parametrize("where", ["x", "w", "ud"])
def test_bad_input_gives_status_and_safe_output_and_keeps_workspace(shipped_module, bad, where):
    ctl = CController(shipped_module, "xy")
    x, w, ud = np.array([0.5, 0.0, -0.3, 0.0, 0.01, -0.01]), np.zeros(20), np.zeros(2)
    ctl.qp(x, w, ud)  # a warm start worth keeping
    before = ws_bytes(ctl)
    args = {"x": x.copy(), "w": w.copy(), "ud": ud.copy()}
    args[where][1] = bad
    for fn in (ctl.qp, ctl.solve, ctl.explicit):
        u, st = fn(args["x"], args["w"], args["ud"])
        assert st < 0
        np.testing.assert_array_equal(u, [0.0, 0.0])  # u_ref clipped to the bounds
        assert ws_bytes(ctl) == before
    u, st = ctl.qp(x, w, ud)  # the next good call solves normally
    assert st in (0, 1) and np.all(np.isfinite(u))


def test_safe_output_is_u_ref_clipped(shipped_module, shipped_cfg):
    ctl = CController(shipped_module, "altitude")
    u_ref = shipped_cfg.controllers["altitude"].u_ref[0]
    u, st = ctl.qp([np.nan, 0.0, 0.0], np.ones(10), [u_ref])
    assert st == -1 and u[0] == u_ref


def test_iteration_cap_gives_status_2_and_a_feasible_output(shipped_module, shipped_cfg):
    ctl = CController(shipped_module, "attitude")
    s = shipped_cfg.controllers["attitude"]
    x = np.r_[0.6, 0.0, -0.6, 0.0, 0.5, 0.0, np.zeros(s.nx - 6)]  # far from level: many bounds active
    ctl.init()
    u_full, st_full = ctl.qp(x, np.zeros(45), np.zeros(3))
    assert st_full == 1 and ctl.iterations > 1
    ctl.init()
    ctl.max_iter = 1
    u, st = ctl.qp(x, np.zeros(45), np.zeros(3))
    assert st == 2
    assert np.all(np.isfinite(u)) and np.all(u >= s.u_min) and np.all(u <= s.u_max)
    assert np.all(ctl.plan >= s.u_min) and np.all(ctl.plan <= s.u_max)


@pytest.mark.slow
def test_float_sources_go_beside_the_double_ones(root, tmp_path):
    # Given no --out, when a float and then a double build run in one directory, then the
    # float sources are in generated/<name>/float/ and the double ones in generated/<name>/
    import json
    import sys

    for prec in ("float", "double"):
        r = subprocess.run([sys.executable, "-m", "mpcgen", "build", str(root / "config.toml"), "--no-compile",
                            "--precision", prec], cwd=tmp_path, capture_output=True, text=True, timeout=600)
        assert r.returncode == 0, r.stderr
    base = tmp_path / "generated" / "qdrone2"
    assert json.loads((base / "manifest.json").read_text())["precision"] == "double"
    assert json.loads((base / "float" / "manifest.json").read_text())["precision"] == "float"
    assert "typedef float mpcgen_real;" in (base / "float" / "qdrone2_solver.h").read_text()
    assert "typedef double mpcgen_real;" in (base / "qdrone2_solver.h").read_text()
