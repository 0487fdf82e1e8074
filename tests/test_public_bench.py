"""The public constrained benchmark (``mpcgen bench --public``): its problem, references,
drivers and targets, at a short horizon (the benchmark itself runs under ``make bench``)."""

from __future__ import annotations

import contextlib
import io
from pathlib import Path

import numpy as np
import pytest

from mpcgen.bench.public import targets
from mpcgen.bench.public_problem import Reference, instances, problem
from mpcgen.config import load
from mpcgen.laws import gradient_extended
from mpcgen.reference import GeneralQP

ROOT = Path(__file__).resolve().parent.parent
CARTPOLE = ROOT / "configs" / "cartpole.toml"
N = 15


@pytest.fixture(scope="module")
def prob():
    return problem(load(CARTPOLE), N)


@pytest.fixture(scope="module")
def ins(prob):
    return instances(prob, max_per_scenario=25)


def test_problem_is_the_hard_cartpole_qp(prob):
    """Hard state rows on every step, input rows first, and f, lo, hi as the law's own
    gradient and the rows' sides (computed here from the condensed matrices)."""
    d = prob.data
    assert prob.nz == N and prob.n_input_rows == N
    assert prob.m == N + 2 * N  # p and theta bounded on steps 1..N
    assert d.rows.slack_weight.size == 0
    rng = np.random.default_rng(3)
    s = d.spec
    x, w, ud, up = rng.normal(size=s.nx) * 0.1, rng.normal(size=N * s.ny), np.zeros(1), [0.3]
    p = np.concatenate([x, w, ud, up])
    f, lo, hi = prob.qp(p)
    np.testing.assert_allclose(f, gradient_extended(d, x, w, ud, np.array(up)), rtol=1e-12, atol=1e-9)
    # row N + 2(i-1) + j: output j (p, theta) at step i, from the prediction x_i = Phi_i x + Psi_i z
    q = d.qp
    Phi3 = q.Phi[2 * s.nx:3 * s.nx]  # step 3
    shift = Phi3 @ x
    assert lo[N + 4] == pytest.approx(-0.1 - shift[0], abs=1e-12)
    assert hi[N + 5] == pytest.approx(0.2 - shift[2], abs=1e-12)
    np.testing.assert_allclose(prob.G[N + 4], q.Psi[2 * s.nx], atol=1e-12)


def test_reference_agrees_with_an_independent_solver(prob, ins):
    """The references (Clarabel, polished) against OSQP at 1e-12 with its own polishing
    (reference.GeneralQP), on instances with rows active."""
    other = GeneralQP(prob.H, prob.G)
    idx = np.flatnonzero(ins.active)[:6]
    assert idx.size >= 3, "the scenarios should activate the constraints"
    for i in idx:
        f, lo, hi = prob.qp(ins.p[i])
        z = other.solve(f, lo, hi)
        assert abs(z[0] - ins.plans[i, 0]) <= 1e-8
    assert ins.residual.max() <= 1e-9


def test_reference_is_optimal_on_a_planted_qp(prob):
    """A QP whose optimum is known: z* chosen, the rows active at z* put exactly there with
    positive multipliers, f from stationarity."""
    rng = np.random.default_rng(0)
    ref = Reference(prob)
    z_star = rng.uniform(-1, 1, prob.nz)
    act = np.zeros(prob.m, bool)
    act[[0, N + 3, N + 8]] = True
    lam = np.where(act, rng.uniform(0.5, 2.0, prob.m), 0.0)
    g = prob.G @ z_star
    hi = np.where(act, g, g + rng.uniform(0.1, 1.0, prob.m))
    lo = g - rng.uniform(0.1, 1.0, prob.m)
    f = -prob.H @ z_star - prob.G.T @ lam

    class Planted:
        def qp(self, p):
            return f, lo, hi

    ref.prob = type("P", (), {"qp": Planted().qp, "H": prob.H, "G": prob.G, "m": prob.m})()
    z, res = ref.solve(None)
    np.testing.assert_allclose(z, z_star, atol=1e-9)
    assert res <= 1e-10


def _closed_loop_inputs(ins, tmp_path):
    (tmp_path / "bin").mkdir()
    io_ = {"p": tmp_path / "p.bin", "problem": tmp_path / "problem.bin"}
    ins.p.astype(np.float64).tofile(io_["p"])
    np.zeros(1).tofile(io_["problem"])
    return io_


@pytest.mark.slow
def test_mpcgen_driver_matches_the_reference(prob, ins, tmp_path):
    """mpcgen's generated controller solves the instances in closed-loop order to within
    1e-6 of the reference."""
    from mpcgen.bench.measure import run_timing
    from mpcgen.bench.public_peers import build_mpcgen
    from mpcgen.bench.public_problem import accuracy

    io_ = _closed_loop_inputs(ins, tmp_path)
    drv, _ = build_mpcgen(prob, tmp_path, io_)
    r = run_timing(drv, ins.n, 1, tmp_path)
    assert accuracy(r["solution"], ins, 1)["max"] <= 1e-6


@pytest.mark.slow
def test_daqp_driver_matches_the_reference(prob, ins, tmp_path):
    """DAQP on the same condensed QP, to within 1e-6 of the reference. Its C comes from the
    source distribution ``make bench`` leaves in build/bench/cache/daqp (a test fetches
    nothing): copied into tmp_path, unpacked and built there; skipped without it."""
    import shutil

    from mpcgen.bench.measure import run_timing
    from mpcgen.bench.peers import DAQP_SPEC, fetch_daqp
    from mpcgen.bench.public_peers import build_daqp
    from mpcgen.bench.public_problem import accuracy

    version = DAQP_SPEC.split("==", 1)[1] if "==" in DAQP_SPEC else "*"
    sdists = sorted((ROOT / "build" / "bench" / "cache" / "daqp").glob(f"daqp-{version}.tar.gz"))
    if not sdists:
        pytest.skip(f"no {DAQP_SPEC} source distribution in build/bench/cache/daqp (make bench fetches it)")
    cache = tmp_path / "daqp"
    cache.mkdir()
    shutil.copy(sdists[-1], cache)
    io_ = _closed_loop_inputs(ins, tmp_path)
    fetch_daqp(cache, DAQP_SPEC)  # finds the copy: no download
    drv, _ = build_daqp(prob, tmp_path, cache, io_, 1e-12, "daqp_tuned")
    r = run_timing(drv, ins.n, 1, tmp_path)
    assert accuracy(r["solution"], ins, 1)["max"] <= 1e-6


def _solver(v):
    return {"available": True, "instructions": {"median": v, "p99": 2 * v}, "memory": {"total": v}}


def _h(N, me, dq):
    return {"N": N, "solvers": {"mpcgen": _solver(me), "daqp": _solver(dq)}}


def test_targets_say_who_beats_mpcgen():
    t = targets({"horizons": [_h(50, 100, 200), _h(100, 500, 300)]})
    by = {x["target"]: x for x in t}
    assert by["N=50: mpcgen fastest (instructions median)"]["met"]
    assert not by["N=100: mpcgen fastest (instructions median)"]["met"]
    assert by["N=100: mpcgen smallest (memory)"]["beaten_by"] == ["daqp"]
    growth = [x for x in t if "grow" in x["target"]][0]
    assert not growth["met"] and growth["mpcgen_growth"] == 5.0 and growth["daqp_growth"] == 1.5


@pytest.mark.parametrize("argv, words", [
    (["bench", str(CARTPOLE), "--horizons", "50"], ["--horizons", "--public"]),
    (["bench", str(CARTPOLE), "--public", "--horizons", "1"], ["--horizons"]),
    (["bench", str(CARTPOLE), "--public", "--peers", "acados"], ["--peers", "acados"]),
    (["bench", str(ROOT / "config.toml"), "--public"], ["controllers"]),
])
def test_bad_public_invocation_is_one_line(argv, words):
    from mpcgen.cli import main

    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        try:
            rc = main(argv)
        except SystemExit as e:
            rc = e.code
    assert rc == 2
    lines = [ln for ln in err.getvalue().splitlines() if ln.strip()]
    assert len(lines) == 1 and "error:" in lines[0], lines
    assert all(w in lines[0] for w in words), lines


def test_references_taken_from_an_exact_active_set_only_when_theirs_is_not(prob, ins):
    """A reference that is not the optimum (here: the unconstrained plan, which violates the
    rows the optimum holds) is replaced by the exact solution on a solver's active set; an
    exact reference is kept against a solver that is off."""
    from mpcgen.bench.public_problem import Instances, improve_references
    from mpcgen.reference import solve_refined

    i = int(np.flatnonzero(ins.active)[0])
    true = ins.plans.copy()
    f, _, _ = prob.qp(ins.p[i])
    bad = ins.plans.copy()
    bad[i] = -solve_refined(prob.H, f)
    wrong = Instances(ins.p, bad, ins.residual, ins.scenario, ins.active)
    assert improve_references(prob, wrong, [true]) == [i]
    np.testing.assert_allclose(wrong.plans[i], true[i], atol=1e-9)
    off = true.copy()
    off[i, 0] += 1e-3
    kept = Instances(ins.p, true.copy(), ins.residual, ins.scenario, ins.active)
    assert improve_references(prob, kept, [off]) == []
    np.testing.assert_array_equal(kept.plans, true)
