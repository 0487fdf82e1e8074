"""Embedded targets: the aarch64 build run under qemu against golden vectors of the
Python reference, the compile-only Cortex-M4 build and its size/stack report, and the
firmware-shaped example templates/firmware_main.c flown on the host."""

from __future__ import annotations

import re
import shutil
import subprocess
import warnings

import numpy as np
import pytest

from mpcgen import targets
from mpcgen.build import STRICT_CFLAGS
from mpcgen.cli import main as cli_main
from mpcgen.codegen import generate
from mpcgen.laws import all_law_data
from mpcgen.precision import PrecisionWarning, float_ok

N_GOLDEN = 200


def need(tools):
    miss = targets.missing_tools(tools)
    if miss:
        pytest.skip("not installed: " + ", ".join(miss) + " (make test installs them with apt-get)")


@pytest.fixture(scope="module")
def goldens(shipped_cfg):
    return targets.golden_vectors(shipped_cfg, N_GOLDEN)


@pytest.fixture(scope="module")
def datas(shipped_cfg):
    return all_law_data(shipped_cfg)


# ---- aarch64 under qemu ---------------------------------------------------------------------


def check_run(run, n, datas):
    assert run.diagnostics == "", f"aarch64-linux-gnu-gcc warned:\n{run.diagnostics}"
    for name, a in run.agreement.items():
        assert a.n == n
        assert a.bad_status == 0, f"{name}: {a.bad_status} unexpected statuses"
        assert a.infeasible == 0, f"{name}: {a.infeasible} plans outside the bounds"
        assert a.active_share >= 0.2, f"{name}: bounds active in only {a.active_share:.0%}"


@pytest.mark.slow
def test_aarch64_double_build_agrees_with_the_python_reference(shipped_cfg, goldens, datas, tmp_path):
    need(targets.AARCH64_TOOLS)
    run = targets.aarch64_run(shipped_cfg, tmp_path, "double", goldens)
    check_run(run, N_GOLDEN, datas)
    for name, a in run.agreement.items():
        assert a.explicit <= 1e-12, f"{name}: explicit law differs by {a.explicit:.3g}"
        # The QP stops at its bound tolerance (1e-10 relative) and the altitude MPC has
        # kappa(H) ~ 1e6, so the QP is held to the host build's bound (test_c_agreement)...
        assert max(a.qp_u, a.qp_plan) <= 1e-9, f"{name}: QP differs by {max(a.qp_u, a.qp_plan):.3g}"
    # ... and the port itself adds nothing: the x86-64 build of the same C gives the same
    # outputs (bit for bit, in practice: no FMA contraction in ISO C mode).
    diff = targets.platform_difference(run.outputs, targets.host_outputs(run, tmp_path))
    for name, (worst, _identical) in diff.items():
        assert worst <= 1e-14, f"{name}: aarch64 and x86-64 differ by {worst:.3g}"


@pytest.mark.slow
def test_aarch64_float_build_agrees_where_conditioning_allows(shipped_cfg, goldens, datas, tmp_path):
    need(targets.AARCH64_TOOLS)
    run = targets.aarch64_run(shipped_cfg, tmp_path, "float", goldens)
    check_run(run, N_GOLDEN, datas)
    checked = []
    for name, a in run.agreement.items():
        if not float_ok(datas[name]):
            continue  # altitude: kappa(H) 2^-24 > 1e-5; mpcgen build --precision float warns
        checked.append(name)
        assert a.worst <= 1e-5, (f"{name}: float build differs by {a.worst:.3g} (explicit "
                                 f"{a.explicit:.3g}, QP u {a.qp_u:.3g}, plan {a.qp_plan:.3g})")
    assert checked and set(checked) == {n for n, d in datas.items() if float_ok(d)}
    diff = targets.platform_difference(run.outputs, targets.host_outputs(run, tmp_path))
    for name, (worst, _identical) in diff.items():
        assert worst <= 1e-6, f"{name}: aarch64 and x86-64 float builds differ by {worst:.3g}"


@pytest.mark.slow
def test_driver_compiles_every_c_file_of_the_generated_directory(shipped_cfg, tmp_path):
    """Extra shared files (a solver core, ...) are picked up by name pattern, not listed."""
    src = targets.generate_quiet(shipped_cfg, tmp_path / "src", "double")
    (src / "zz_extra.c").write_text("int zz_extra_symbol(void) { return 7; }\n")
    exe, diag = targets.build_driver(src, tmp_path / "host", cc="gcc", cflags=("-O2", *targets.WARNINGS))
    nm = subprocess.run(["nm", str(exe)], capture_output=True, text=True, check=True).stdout
    assert "zz_extra_symbol" in nm and diag == ""


# ---- Cortex-M4: compile-only, sizes and stack -----------------------------------------------


@pytest.fixture(scope="module")
def m4_report(shipped_cfg, tmp_path_factory):
    need(targets.CORTEX_M4_TOOLS)
    return targets.cortex_m4_report(shipped_cfg, tmp_path_factory.mktemp("m4"))


@pytest.mark.slow
def test_cortex_m4_build_is_warning_free_and_measures_every_controller(m4_report, shipped_cfg):
    rep = m4_report
    assert rep.diagnostics == "", f"arm-none-eabi-gcc warned:\n{rep.diagnostics}"
    assert sorted(rep.controllers) == sorted(shipped_cfg.controllers)
    for name, c in rep.controllers.items():
        assert c.sizes.text > 0 and c.sizes.rodata > 0, name
        assert c.workspace > 0, name
        for e in ("explicit", "qp", "solve"):
            assert 0 < c.stack[e] <= 4096, f"{name}_{e}: {c.stack[e]} bytes"
        for e, chain in c.chains.items():  # the figure is the sum along the reported chain
            assert chain[0][0] == f"{name}_{e}"
            assert c.stack[e] == sum(b for _, b in chain if b is not None)
        assert c.stack["solve"] >= c.stack["qp"]  # every shipped law is "qp"
        assert set(c.external) <= {"sqrtf", "memset", "memcpy", "memmove"}, c.external


@pytest.mark.slow
def test_build_report_prints_the_table_and_writes_markdown_outside_generated(root, tmp_path, capsys):
    need(targets.CORTEX_M4_TOOLS)
    out, build = tmp_path / "gen", tmp_path / "build"
    rc = cli_main(["build", str(root / "config.toml"), "--no-compile", "--out", str(out),
                   "--build-dir", str(build), "--report"])
    assert rc == 0
    text = capsys.readouterr().out
    md = (build / "cortex-m4" / "report.md").read_text()
    for name in ("altitude", "xy", "attitude"):
        row = re.search(rf"^{name}\s+(\d+)\s+(\d+)", text, flags=re.M)
        assert row and int(row.group(1)) > 0, f"no row with nonzero text for {name}:\n{text}"
        assert re.search(rf"^\| {name} \| [1-9]\d* \|", md, flags=re.M), md
    assert "stack qp" in md and "report.md" not in " ".join(p.name for p in out.iterdir())


def test_worst_stack_is_the_deepest_chain_and_rejects_recursion():
    frames = {"e": 10, "a": 100, "b": 5, "c": 50}
    calls = {"e": {"a", "b"}, "b": {"c", "lib"}, "a": {"lib"}}
    assert targets.worst_stack("e", frames, calls) == (110, ["e", "a", "lib"])
    with pytest.raises(targets.TargetError, match="recursion"):
        targets.worst_stack("e", frames, {"e": {"b"}, "b": {"e"}})


# ---- the firmware-shaped example ------------------------------------------------------------

FIRMWARE = "templates/firmware_main.c"
SUMMARY = re.compile(
    r"t (\S+) s pos (\S+) (\S+) (\S+) rmse (\S+) worst (\S+) mode (\d+) holds (\d+) "
    r"latency (\d+) misses (\d+) (\d+) (\d+) bad (\d+)")


@pytest.mark.parametrize("precision", ["double", "float"])
@pytest.mark.slow
def test_firmware_main_flies_the_helix_on_the_host(root, shipped_cfg, tmp_path, precision):
    """The example firmware (the board shim around NAME_flight.c) flies the helix on its host
    stand-in: tracking error after the first 2 s measured against the helix's own formula."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PrecisionWarning)
        generate(shipped_cfg, tmp_path / "gen", precision=precision)
    exe = tmp_path / "firmware"
    flags = [*STRICT_CFLAGS, "-O2", "-Wshadow", "-Wconversion", "-Wdouble-promotion"]
    r = subprocess.run(["gcc", *flags, "-I", str(tmp_path / "gen"), str(root / FIRMWARE),
                        *map(str, targets.c_sources(tmp_path / "gen")), "-lm", "-o", str(exe)],
                       capture_output=True, text=True)
    assert r.returncode == 0 and r.stderr == "", r.stderr
    run = subprocess.run([str(exe)], capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stdout + run.stderr
    m = SUMMARY.search(run.stdout)
    assert m, run.stdout
    vals = [float(v) for v in m.groups()]
    t, pos, rmse, worst = vals[0], np.array(vals[1:4]), vals[4], vals[5]
    assert t == 20.0
    ref = np.array([np.sin(0.5 * t), np.cos(0.5 * t), 1.0 + 0.5 * np.sin(0.05 * t)])
    assert np.abs(pos - ref).max() < 0.03, f"off the helix at {t} s: {pos} vs {ref}"
    assert rmse < 0.02 and worst < 0.05, (rmse, worst)
    assert vals[6] == 0 and vals[7] == 0  # tracking, never held
    assert vals[9:13] == [0, 0, 0, 0]  # no deadline miss, no rejected input


@pytest.mark.slow
def test_firmware_main_compiles_for_cortex_m4(root, shipped_cfg, tmp_path):
    need(("arm-none-eabi-gcc",))
    src = targets.generate_quiet(shipped_cfg, tmp_path / "gen", "float")
    flags = [f for f in targets.CORTEX_M4_CFLAGS if not f.startswith(("-fstack", "-fcall"))]
    r = subprocess.run(["arm-none-eabi-gcc", *flags, "-I", str(src), "-c", str(root / FIRMWARE),
                        "-o", str(tmp_path / "firmware_main.o")], capture_output=True, text=True)
    assert r.returncode == 0 and r.stderr == "", r.stderr


def test_tools_are_reported_missing_with_their_debian_package(monkeypatch):
    monkeypatch.setattr(shutil, "which", lambda _t: None)
    miss = targets.missing_tools(targets.AARCH64_TOOLS)
    assert miss == ["aarch64-linux-gnu-gcc (Debian package gcc-aarch64-linux-gnu)",
                    "qemu-aarch64 (Debian package qemu-user)"]


def test_a_driver_record_holds_the_numbers_rounded_to_the_build():
    """Given an instance, when written as a driver record for a float build, then its fields
    are the driver's (name, op, cap, warm, init, expect) and its numbers read back as the
    float32 roundings of the values (numpy's, an independent rounding)."""
    x, w, ud, ref = np.array([0.1, -1e-30, 3.0]), np.array([2.5]), np.array([1 / 3]), np.array([1e39])
    fields = targets.golden.record("xy", "Q", "ok", x, w, ud, ref, cap=1, warm=0, init=1, real=np.float32).split()
    assert fields[:6] == ["xy", "Q", "1", "0", "1", "ok"]
    with np.errstate(over="ignore"):
        expected = np.concatenate([x, w, ud, ref]).astype(np.float32).astype(np.float64)
    assert np.array_equal(np.array([float(v) for v in fields[6:]]), expected)  # 1e39 saturates to inf
