"""Quick checks of the benchmark's own machinery (these run in ``make test``): the instance
sequences (deterministic, ~40 % or ~80 % active, saved and loaded losslessly), the
high-accuracy reference, the plain-loop baseline, the QP handed to DAQP (the same blocks and
linear term as mpcgen's) and the targets of the like-for-like comparison."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from mpcgen import bench
from mpcgen.config import load
from mpcgen.laws import law_data
from mpcgen.reference import BoxQP

CONFIG = Path(__file__).resolve().parents[1] / "config.toml"


@pytest.fixture(scope="module")
def cfg():
    return load(CONFIG)


@pytest.fixture(scope="module")
def module(cfg, tmp_path_factory):
    from mpcgen.runtime import compile_config

    return compile_config(cfg, tmp_path_factory.mktemp("bench-sim"))


@pytest.mark.slow
def test_sequence_deterministic_and_roundtrip(cfg, module, tmp_path):
    from mpcgen.runtime import CController

    d = law_data(cfg.controllers["xy"], cfg.vehicle)
    a = bench.generate_sequence(d, CController(module, "xy"), n=300, seed=3)
    b = bench.generate_sequence(d, CController(module, "xy"), n=300, seed=3)
    assert np.array_equal(a.params(), b.params())
    assert abs(a.meta["active_fraction_c"] - bench.TARGET_ACTIVE) <= 0.05
    p = bench.save_sequences(tmp_path / "seq.npz", {"xy": a})
    back = bench.load_sequences(p)["xy"]
    assert np.array_equal(back.params(), a.params()) and back.meta == a.meta
    assert back.head(10).n == 10


@pytest.mark.slow
def test_reference_is_the_qp_optimum(cfg, module):
    from mpcgen.runtime import CController

    d = law_data(cfg.controllers["altitude"], cfg.vehicle)
    seq = bench.generate_sequence(d, CController(module, "altitude"), n=60, seed=1)
    f = bench.gradients(d, seq)
    qp = BoxQP(d.qp.H, d.lb, d.ub)
    z0 = np.array([qp.solve(np.asarray(fi, float)) for fi in f])
    ref, res = bench.reference_plans(d, f, [z0])
    assert res.max() < 1e-12
    assert np.abs(ref - z0).max() < 1e-6 * (d.ub - d.lb).max()
    acc = bench.accuracy(z0[:, :1], ref[:, :1], d.spec.u_max - d.spec.u_min)
    assert acc["max_rel"] < 1e-7 and acc["frac_off"] == 0.0


@pytest.mark.skipif(not shutil.which("gcc"), reason="needs gcc")
@pytest.mark.slow
def test_plain_loop_baseline_computes_the_first_move(cfg, tmp_path):
    d = law_data(cfg.controllers["xy"], cfg.vehicle)
    s = d.spec
    (tmp_path / "plain.c").write_text(bench.render_plain_loop(d))
    p = np.linspace(-1, 1, d.n_param)
    main = tmp_path / "main.c"
    vals = ", ".join(repr(float(v)) for v in p)
    nw = s.N * s.ny
    main.write_text(
        "#include <stdio.h>\n"
        "void plain_explicit(const double *, const double *, const double *, double *);\n"
        f"int main(void) {{ static const double p[] = {{{vals}}}; double u[{s.nu}]; int i;\n"
        f"  plain_explicit(p, p + {s.nx}, p + {s.nx + nw}, u);\n"
        f"  for (i = 0; i < {s.nu}; ++i) printf(\"%.17g\\n\", u[i]); return 0; }}\n")
    exe = tmp_path / "plain"
    subprocess.run(["gcc", "-O2", "-std=c99", str(main), str(tmp_path / "plain.c"), "-o", str(exe)],
                   check=True)
    u = np.array([float(v) for v in subprocess.run([str(exe)], capture_output=True, text=True,
                                                   check=True).stdout.split()])
    np.testing.assert_allclose(u, d.G[: s.nu] @ p + d.g0[: s.nu], rtol=1e-12, atol=1e-12)


@pytest.mark.slow
def test_sequence_at_a_high_active_fraction(cfg, module):
    from mpcgen.runtime import CController

    d = law_data(cfg.controllers["attitude"], cfg.vehicle)
    a = bench.generate_sequence(d, CController(module, "attitude"), n=300, seed=2, target=0.8)
    assert abs(a.meta["active_fraction_c"] - 0.8) <= 0.05
    # the Python reference law agrees that about 80 % of the instances have a bound active
    f = bench.gradients(d, a)
    qp = BoxQP(d.qp.H, d.lb, d.ub)
    z = np.array([qp.solve(np.asarray(fi, float)) for fi in f])
    tol = 1e-9 * (1 + np.maximum(np.abs(d.lb), np.abs(d.ub)))
    active = np.any((z <= d.lb + tol) | (z >= d.ub - tol), axis=1)
    assert abs(active.mean() - 0.8) <= 0.05


@pytest.mark.skipif(not shutil.which("gcc"), reason="needs gcc")
@pytest.mark.parametrize("name,split", [("altitude", True), ("xy", True), ("attitude", True),
                                        ("attitude", False)])
@pytest.mark.slow
def test_daqp_gets_the_same_qp(cfg, tmp_path, name, split):
    """The data DAQP's driver solves: per block H_b, bounds and the linear term built from p
    in C, reassembled into the controller's order, equal H, the bounds and F1 x + F2 w +
    F3 ud + F4 (Python); with the split, H has exact zeros between the blocks."""
    from mpcgen.bench.peers import render_daqp_data

    d = law_data(cfg.controllers[name], cfg.vehicle)
    s = d.spec
    (tmp_path / "data.h").write_text(render_daqp_data(d, split))
    rng = np.random.default_rng(4)
    p = rng.normal(size=d.n_param)
    vals = ", ".join(repr(float(v)) for v in p)
    (tmp_path / "main.c").write_text(
        '#include <stdio.h>\n#include "data.h"\n'
        f"int main(void) {{ static const double p[] = {{{vals}}}; double f[DQ_NZ]; int b, i;\n"
        "  printf(\"%d\\n\", DQ_NB);\n"
        "  for (b = 0; b < DQ_NB; ++b) { const int o = dq_zoff[b], n = dq_nz[b];\n"
        "    dq_linear(b, p, f + o);\n"
        "    for (i = 0; i < n; ++i) printf(\"%d %.17g %.17g %.17g\\n\", dq_rows[o + i], f[o + i],"
        " dq_lb[o + i], dq_ub[o + i]);\n"
        "    for (i = 0; i < n * n; ++i) printf(\"%.17g\\n\", dq_H[dq_hoff[b] + i]); }\n"
        "  return 0; }\n")
    exe = tmp_path / "main"
    subprocess.run(["gcc", "-O2", "-std=c99", "-Wall", "-Werror", "-Wno-unused-function",
                    str(tmp_path / "main.c"), "-o", str(exe)], check=True, cwd=tmp_path)
    out = subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout.split("\n")
    nb, k = int(out[0]), 1
    f = np.full(d.nz, np.nan)
    lb, ub = np.full(d.nz, np.nan), np.full(d.nz, np.nan)
    H = np.zeros((d.nz, d.nz))
    covered = np.zeros((d.nz, d.nz), bool)
    for _ in range(nb):
        rows = []
        while k < len(out) and len(out[k].split()) == 4:
            r, fv, lo, hi = out[k].split()
            rows.append(int(r))
            f[int(r)], lb[int(r)], ub[int(r)] = float(fv), float(lo), float(hi)
            k += 1
        hb = np.array([float(v) for v in out[k : k + len(rows) ** 2]]).reshape(len(rows), -1)
        k += len(rows) ** 2
        H[np.ix_(rows, rows)] = hb
        covered[np.ix_(rows, rows)] = True
    assert nb == (len(d.blocks) if split else 1)
    x, w, ud = p[: s.nx], p[s.nx : s.nx + s.N * s.ny], p[s.nx + s.N * s.ny :]
    np.testing.assert_allclose(f, np.asarray(d.qp.gradient(x, w, ud), float), rtol=1e-12,
                               atol=1e-12 * np.abs(f).max())
    np.testing.assert_array_equal(H[covered], d.qp.H[covered])
    assert not np.any(d.qp.H[~covered])  # the split is exact
    np.testing.assert_array_equal(lb, d.lb)
    np.testing.assert_array_equal(ub, d.ub)


def test_compare_targets_flag_the_worst_sequence():
    from mpcgen.bench.compare import compare_targets

    def run(frac, seed, qp, size):
        return {"seed": seed, "controllers": {"xy": {
            "active_fraction": frac, "solvers": {"mpcgen_qp": {"available": True,
                                                               "max_err_rel": 1e-15}},
            "ratios": {"mpcgen_qp/daqp_blocks": {"mean": qp[0], "p99": qp[1]},
                       "mpcgen_qp_size/daqp_blocks": {"mean": size[0], "p99": size[1]}}}}}

    t = compare_targets({"runs": [run(0.4, 0, (0.3, 0.45), (0.9, 0.95)),
                                  run(0.8, 1, (0.49, 0.52), (0.8, 1.0))]})
    speed, size, best, acc = t
    assert speed["met"] is False and "0.52x (closed loop, 80 % active, seed 1)" in speed["detail"]
    assert size["met"] is True and acc["met"] is True
    assert best["met"] is None  # no peer beside DAQP measured


def test_size_targets_count_the_observers_apart():
    """The 16 KiB check on the size route: once for the controllers and their solver, once with
    the observers added (the objects NAME_observer)."""
    from mpcgen.bench.report import _size_targets

    def objs(**sizes):
        return {"double-Os": {"objects": {n: {"text_rodata": v} for n, v in sizes.items()}}}
    sizes = {"mpcgen": objs(alt=9000, cfg_solver=5000, alt_observer=4000),
             "mpcgen_size_route": objs(alt=6000, cfg_solver=4000, alt_observer=7000)}
    got = _size_targets(sizes)
    assert [t["met"] for t in got] == [True, False]  # 10000 < 16384 <= 17000
    assert "10000 bytes" in got[0]["detail"] and "17000 bytes" in got[1]["detail"]
    assert "14000 bytes" in got[0]["detail"] and "18000 bytes" in got[1]["detail"]  # as configured
