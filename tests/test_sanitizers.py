"""Sanitizers and analysers on the generated C.

- The C agreement checks as a standalone driver (mpcgen/targets/driver.c, the cross builds'
  driver too) with golden vectors from the Python reference written to a file: the explicit law (linear solve with H)
  and the box QP (OSQP, polished) to 1e-9 in double (1e-4 in float, where κ(H) allows it),
  plus bad inputs (safe output, workspace unchanged), iteration caps (status 2), overflow
  (NUMERICAL_ERROR), values at the guard and subnormals. Controllers: the shipped ones as
  shipped, on the "size" data route and with the explicit law (tests/test_reliability.py's
  guard configs), in double and in float. Every generated *.c is compiled (the file set of
  a config may change).
- That driver built with gcc -fsanitize=address,undefined -fno-sanitize-recover=all, and
  built without sanitizers and run under valgrind memcheck.
- cppcheck on the generated sources of the shipped config (fresh, double and float) and on
  the committed generated/ directories.

A test skips only when its tool is missing (make test installs them: SYSTEM_TOOLS in the
Makefile), and says so.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import warnings
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from helpers import sample_instance
from mpcgen import targets
from mpcgen.codegen import generate
from mpcgen.config import Law, load
from mpcgen.laws import all_law_data, explicit_move, explicit_plan
from mpcgen.precision import float_ok
from mpcgen.reference import BoxQP
from mpcgen.runtime import CController
from test_reliability import VARIANTS, guard_modules

pytestmark = pytest.mark.slow  # sanitizer, valgrind and cppcheck builds and runs

ROOT = Path(__file__).resolve().parent.parent
DRIVER = targets.DRIVER  # the one golden-vector driver, shared with the cross builds

# -O0: instrumentation finds the same errors and the large constant tables compile twice as
# fast. float-divide-by-zero is not undefined behaviour under IEEE 754 (C99 Annex F), but
# no divisor of the solver may ever be zero, so it is checked too.
ASAN_FLAGS = ("-std=c99", "-O0", "-g", "-fno-omit-frame-pointer",
              "-fsanitize=address,undefined", "-fsanitize=float-divide-by-zero",
              "-fno-sanitize-recover=all")
PLAIN_FLAGS = ("-std=c99", "-O1", "-g")
TOL = {"double": 1e-9, "float": 1e-4}
N_OK = {"asan": 120, "valgrind": 12}  # plain instances per controller (valgrind: the first ones)


def need(tool: str):
    if shutil.which(tool) is None:
        pytest.skip(f"{tool} is not installed (make test installs it with apt-get: "
                    f"SYSTEM_TOOLS in the Makefile)")


@pytest.fixture(scope="module")
def builds(tmp_path_factory):
    """{precision: (cfg, cffi module, generated source directory)} of the guard configs."""
    base = tmp_path_factory.getbasetemp() / "mpcgen-guard-builds"
    mods = guard_modules(base)
    return {prec: (cfg, mod, base / prec / "src") for prec, (cfg, mod) in mods.items()}


# ---- the driver ------------------------------------------------------------------------------


def compile_driver(src_dir: Path, out_dir: Path, flags, names) -> Path:
    """Compile every *.c of ``src_dir`` and the driver (objects in parallel), link them."""
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "driver_controllers.h").write_text(targets.driver_header(names))
    sources = sorted(src_dir.glob("*.c")) + [DRIVER]
    assert len(sources) > len(names), f"no generated sources in {src_dir}"

    def cc(src: Path) -> Path:
        obj = out_dir / (src.stem + ".o")
        extra = ["-Wall", "-Wextra"] if src == DRIVER else []
        r = subprocess.run(["gcc", *flags, *extra, "-I", str(out_dir), "-I", str(src_dir), "-c",
                            str(src), "-o", str(obj)], capture_output=True, text=True)
        assert r.returncode == 0, f"gcc {' '.join(flags)} {src.name}:\n{r.stderr}"
        return obj

    with ThreadPoolExecutor(max_workers=os.cpu_count() or 2) as pool:
        objs = list(pool.map(cc, sources))
    exe = out_dir / "agreement_driver"
    r = subprocess.run(["gcc", *flags, *map(str, objs), "-lm", "-o", str(exe)],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    return exe


def golden_records(cfg, mod, precision: str, n_ok: int, seed: int = 7):
    """Records for the driver (see its header): a list of (instance index, line), the index
    -1 for the special records (bad inputs, caps, the guard, overflow)."""
    real = np.float64 if precision == "double" else np.float32
    rnd = lambda a: np.asarray(a, float).astype(real).astype(float)
    rng = np.random.default_rng(seed)
    datas = all_law_data(cfg)
    lines = []

    def rec(name, op, expect, x, w, ud, ref=(), cap=-1, warm=1, init=0, index=-1):
        lines.append((index, targets.golden.record(name, op, expect, x, w, ud, ref, cap, warm, init, real)))

    bases = [n for n in cfg.controllers if not any(n.endswith(s) for s in VARIANTS if s)]
    for base in bases:
        d = datas[base]
        variants = [base + s for s in VARIANTS if base + s in cfg.controllers] or [base]
        ok = precision == "double" or float_ok(d)
        ref_qp = BoxQP(d.qp.H, d.lb, d.ub)
        instances = []
        for k in range(n_ok):
            x, w, ud = (rnd(a) for a in sample_instance(rng, d.spec, 0.5 if k % 2 else 1.5))
            if k == 3:
                x[0] = 5e-324 if precision == "double" else 1.4e-45  # a subnormal
            f = np.asarray(d.qp.gradient(x, w, ud), float)
            instances.append((x, w, ud, explicit_move(d, x, w, ud), ref_qp.solve(f),
                              np.clip(explicit_plan(d, x, w, ud), d.lb, d.ub)))
        for name in variants:
            spec = cfg.controllers[name]
            safe = np.clip(spec.u_ref, spec.u_min, spec.u_max)
            for k, (x, w, ud, u_e, z_qp, z_cl) in enumerate(instances):
                warm, init = (0, 0) if k % 7 == 5 else (1, 1 if k % 11 == 0 else 0)
                expect = "ok" if ok else "run"
                rec(name, "E", expect, x, w, ud, u_e if ok else (), index=k)
                rec(name, "Q", expect, x, w, ud, z_qp if ok else (), warm=warm, init=init, index=k)
                z_s = z_qp if spec.law is Law.QP else z_cl
                rec(name, "S", expect, x, w, ud, z_s if ok else (), warm=warm, index=k)
            x, w, ud = instances[0][:3]
            for op in "EQS":  # bad inputs: the safe output, the workspace unchanged
                for where, value in (("x", np.nan), ("w", np.inf), ("ud", -np.inf),
                                     ("x", 2 * spec.input_guard)):
                    a = {"x": x.copy(), "w": w.copy(), "ud": ud.copy()}
                    a[where][-1] = value
                    rec(name, op, "bad", a["x"], a["w"], a["ud"], safe)
                for where in ("x", "w", "ud") if spec.input_guard < 1e300 else ():
                    a = {"x": x.copy(), "w": w.copy(), "ud": ud.copy()}  # |v| = guard: accepted
                    a[where][0] = -spec.input_guard
                    rec(name, op, "run", a["x"], a["w"], a["ud"])
            if spec.law is Law.QP:  # iteration cap 1, cold: status 2, the plan the C gives
                ctl, found = CController(mod, name), 0
                for k in range(200):
                    x, w, ud = (rnd(a) for a in sample_instance(rng, spec, 1.0 + 0.05 * k))
                    ctl.init()
                    ctl.qp(x, w, ud)
                    if ctl.iterations < 2:
                        continue
                    ctl.init()
                    ctl.max_iter = 1
                    _, st = ctl.qp(x, w, ud)
                    assert st == 2
                    for op in "QS":
                        rec(name, op, "cap", x, w, ud, ctl.plan.ravel(), cap=1, init=1)
                    found += 1
                    if found == 3:
                        break
                assert found, f"{name}: no instance needing 2 or more iterations"
            if spec.input_guard > 1e300:  # overflow inside the solver, cold start
                big = np.full(1, 1.7e308)
                for op in "EQS":
                    rec(name, op, "num", np.resize(big, spec.nx), np.resize(big, spec.N * spec.ny),
                        np.resize(big, spec.nu), safe, init=1)
    return lines


@pytest.fixture(scope="module")
def golden(builds):
    return {prec: golden_records(cfg, mod, prec, N_OK["asan"]) for prec, (cfg, mod, _) in builds.items()}


def write_records(path: Path, records, max_index: int | None = None):
    lines = [line for k, line in records if max_index is None or k < max_index]
    path.write_text("\n".join(lines) + "\n")
    counts = {}
    for line in lines:
        e = line.split()[5]
        counts[e] = counts.get(e, 0) + 1
    return len(lines), counts


def run_driver(cmd, records: Path, tol: float, env=None, timeout=600, compare_ws=True):
    args = [*cmd, str(records), repr(tol)] + ([] if compare_ws else ["nows"])
    r = subprocess.run(args, capture_output=True, text=True, env=env, timeout=timeout)
    m = re.search(r"records (\d+) mismatches (\d+) worst (\S+)", r.stdout)
    return r, m


# ---- AddressSanitizer + UndefinedBehaviorSanitizer ------------------------------------------


def _sanitizers_work(tmp_path: Path) -> None:
    """Skip unless gcc can build and run an ASan/UBSan program; check that it does catch an
    error (so that a silently disabled sanitizer cannot pass the real test)."""
    need("gcc")
    probe = tmp_path / "probe.c"
    probe.write_text("#include <stdlib.h>\nint main(int c, char **v) { int *a = malloc(4 * sizeof *a);"
                     " int r; (void)v; a[0] = 0; r = a[c + 3]; free(a); return r; }\n")
    r = subprocess.run(["gcc", *ASAN_FLAGS, str(probe), "-o", str(tmp_path / "probe")],
                       capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"gcc cannot build with -fsanitize=address,undefined (libasan/libubsan "
                    f"missing?): {r.stderr.strip()[:300]}")
    r = subprocess.run([str(tmp_path / "probe")], capture_output=True, text=True)
    assert r.returncode != 0 and ("AddressSanitizer" in r.stderr or "runtime error" in r.stderr), \
        f"the sanitizers did not catch an out-of-bounds read in the probe: {r.stderr[-500:]}"


SAN_ENV = {
    "ASAN_OPTIONS": "detect_leaks=1:halt_on_error=1:detect_stack_use_after_return=1:"
                    "strict_init_order=1:check_initialization_order=1",
    "UBSAN_OPTIONS": "print_stacktrace=1:halt_on_error=1",
}


@pytest.mark.parametrize("precision", ["double", "float"])
def test_agreement_under_address_and_undefined_behaviour_sanitizers(builds, golden, tmp_path,
                                                                    precision, record_property):
    _sanitizers_work(tmp_path)
    cfg, mod, src = builds[precision]
    exe = compile_driver(src, tmp_path / "asan", ASAN_FLAGS, list(cfg.controllers))
    records = tmp_path / "golden.txt"
    n, counts = write_records(records, golden[precision])
    r, m = run_driver([str(exe)], records, TOL[precision], env={**os.environ, **SAN_ENV})
    report = f"stdout: {r.stdout[-2000:]}\nstderr: {r.stderr[-4000:]}"
    assert "runtime error" not in r.stderr and "Sanitizer" not in r.stderr, report
    assert r.returncode == 0 and m, report
    assert int(m.group(1)) == n and int(m.group(2)) == 0, report
    record_property(f"asan_records_{precision}", n)
    print(f"\nASan+UBSan ({precision}): {n} records {counts}, none flagged, "
          f"worst agreement error {m.group(3)}")


# ---- valgrind memcheck -----------------------------------------------------------------------


def test_agreement_under_valgrind_memcheck(builds, golden, tmp_path, record_property):
    """Double only (memcheck is slow; the float build runs the same code paths under ASan)."""
    need("gcc")
    need("valgrind")
    cfg, mod, src = builds["double"]
    exe = compile_driver(src, tmp_path / "plain", PLAIN_FLAGS, list(cfg.controllers))
    # the probe: memcheck must flag a conditional jump on uninitialised memory
    probe = tmp_path / "probe.c"
    probe.write_text("#include <stdlib.h>\nint main(void) { int *a = malloc(8 * sizeof *a), r;"
                     " r = a[3] > 0; free(a); return r ? 3 : 4; }\n")
    subprocess.run(["gcc", "-O0", "-g", str(probe), "-o", str(tmp_path / "probe")], check=True)
    vg = ["valgrind", "--error-exitcode=1", "--leak-check=full", "--errors-for-leak-kinds=all",
          "--track-origins=yes", "-q"]
    pr = subprocess.run([*vg, str(tmp_path / "probe")], capture_output=True, text=True)
    assert pr.returncode == 1, f"valgrind did not flag the probe: {pr.stderr[-1000:]}"
    records = tmp_path / "golden.txt"
    n, counts = write_records(records, golden["double"], N_OK["valgrind"])
    # no byte-wise workspace comparison here: the workspace is left uninitialised by the
    # driver (so that memcheck sees any read of scratch before it is written), and comparing
    # its never-written bytes would be the driver's own uninitialised read
    r, m = run_driver([*vg, str(exe)], records, TOL["double"], compare_ws=False)
    report = f"stdout: {r.stdout[-2000:]}\nstderr: {r.stderr[-4000:]}"
    assert r.returncode == 0 and m, report
    assert int(m.group(1)) == n and int(m.group(2)) == 0, report
    assert "Invalid" not in r.stderr and "uninitialised" not in r.stderr, report
    record_property("valgrind_records_double", n)
    print(f"\nvalgrind memcheck (double): {n} records {counts}, no error, no leak")


# ---- cppcheck --------------------------------------------------------------------------------

CPPCHECK = ["cppcheck", "-q", "--error-exitcode=1", "--enable=warning,style,performance,portability",
            "--std=c99", "--template={file}:{line}:{id}:{severity}:{message}"]


def false_positive_suppressions(src_dir: Path) -> list[str]:
    """Suppressions of three false positives of cppcheck 2.x on the generated C (the last two
    line-exact):

    - duplicateExpression on ``v - v == 0``: the template's branch-free finiteness test
      (false exactly for NaN and ±Inf under IEEE 754); cppcheck flags it for float, where it
      does not model NaN and Inf (it does not for double);
    - moduloofone on ``i % NAME_NU`` where a controller has one input: the template is
      generic in NU, and ``i % 1 == 0`` is the right index for every move then.

    Each is matched by its source pattern and suppressed at that file and line only, so a
    new instance elsewhere is still reported."""
    out = []
    # - ctuArrayIndex in the flight software's float build: cppcheck 2.10's whole-program pass
    #   sizes its callers' fixed arrays (acc_now[3], m_now[2]) at 0 there, not in double; the
    #   flight C runs clean under ASan and UBSan in float (test_flight_c_under_sanitizers)
    for f in sorted(src_dir.glob("*_flight.c")):
        out.append(f"--suppress=ctuArrayIndex:{f}")
    finite = re.compile(r"\(\s*([A-Za-z_][\w\[\]\->.]*)\s*-\s*\1\s*==\s*\w+_ZERO\s*\)")
    modulo = re.compile(r"%\s*[A-Z][A-Z0-9_]*_NU\b")
    for f in sorted(src_dir.glob("*.c")):
        for k, line in enumerate(f.read_text().splitlines(), start=1):
            if finite.search(line):
                out.append(f"--suppress=duplicateExpression:{f}:{k}")
            if modulo.search(line):
                out.append(f"--suppress=moduloofone:{f}:{k}")
    return out


def cppcheck_dirs(tmp_path: Path):
    """The shipped config generated afresh in double and in float, and every committed
    directory under generated/."""
    cfg = load(ROOT / "config.toml")
    dirs = []
    for prec in ("double", "float"):
        d = tmp_path / f"shipped_{prec}"
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            generate(cfg, d, precision=prec)
        dirs.append(d)
    dirs += sorted(p for p in (ROOT / "generated").iterdir() if p.is_dir() and any(p.glob("*.c")))
    return dirs


def run_cppcheck(d: Path, extra=()):
    cmd = [*CPPCHECK, *false_positive_suppressions(d), *extra, "-I", str(d),
           *map(str, sorted(d.glob("*.c")))]
    return subprocess.run(cmd, capture_output=True, text=True)


@pytest.fixture(scope="module")
def cppcheck_findings(tmp_path_factory):
    """{directory: [finding lines]} of one cppcheck run per directory (no suppression of
    variableScope: the two tests below split the findings)."""
    need("cppcheck")
    out = {}
    for d in cppcheck_dirs(tmp_path_factory.mktemp("cppcheck")):
        r = run_cppcheck(d)
        lines = [ln for ln in (r.stderr + r.stdout).splitlines() if ln.strip()]
        assert r.returncode == (1 if lines else 0), (d, r.returncode, lines)
        out[str(d)] = lines
    return out


# The template declares its loop indices at the top of a function (C89 style), which
# cppcheck's style check variableScope reports: the xfail test below.
def test_cppcheck_reports_nothing_on_the_generated_sources(cppcheck_findings):
    problems = {d: [ln for ln in lines if ":variableScope:" not in ln]
                for d, lines in cppcheck_findings.items()}
    problems = {d: v for d, v in problems.items() if v}
    assert not problems, problems
    assert len(cppcheck_findings) >= 3  # shipped double, shipped float, committed generated/


def test_cppcheck_itself_reports_a_planted_defect(tmp_path):
    """The analyser runs with these options and would fail the test above on a defect."""
    need("cppcheck")
    d = tmp_path / "planted"
    d.mkdir()
    (d / "bad.c").write_text("int bad(void) { int a[4]; int i; for (i = 0; i <= 4; ++i) a[i] = i;"
                             " return a[0]; }\n")
    r = run_cppcheck(d)
    assert r.returncode == 1 and "arrayIndexOutOfBounds" in r.stderr, r.stderr


def test_cppcheck_style_variable_scope(cppcheck_findings):
    found = {Path(d).name: [ln for ln in lines if ":variableScope:" in ln][:4]
             for d, lines in cppcheck_findings.items()}
    found = {d: v for d, v in found.items() if v}
    assert not found, found


@pytest.mark.parametrize("precision", ["double", "float"])
def test_flight_c_under_sanitizers(tmp_path, precision):
    """The generated flight software, driven by templates/firmware_main.c over 20 s of helix,
    under ASan and UBSan (every finding fatal): no report, and it still tracks."""
    need("gcc")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        generate(load(ROOT / "config.toml"), tmp_path / "g", precision=precision)
    exe = tmp_path / "fw"
    r = subprocess.run(["gcc", "-std=c99", "-O1", "-g", "-fsanitize=address,undefined",
                        "-fno-sanitize-recover=all", "-I", str(tmp_path / "g"),
                        str(ROOT / "templates/firmware_main.c"),
                        *map(str, sorted((tmp_path / "g").glob("*.c"))), "-lm", "-o", str(exe)],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    run = subprocess.run([str(exe)], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0 and "runtime error" not in run.stderr, run.stderr[-2000:]
    rmse = float(re.search(r"rmse (\S+)", run.stdout).group(1))
    assert rmse < 0.02, run.stdout
