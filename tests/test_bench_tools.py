"""Quick checks of the benchmark's own machinery (these run in ``make test``): the instance
sequences (deterministic, ~40 % active, saved and loaded losslessly), the high-accuracy
reference and the plain-loop baseline."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from mpcgen import bench
from mpcgen.config import load
from mpcgen.laws import BoxQP, law_data

CONFIG = Path(__file__).resolve().parents[1] / "config.toml"


@pytest.fixture(scope="module")
def cfg():
    return load(CONFIG)


@pytest.fixture(scope="module")
def module(cfg, tmp_path_factory):
    from mpcgen.runtime import compile_config

    return compile_config(cfg, tmp_path_factory.mktemp("bench-sim"))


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
