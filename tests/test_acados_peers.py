"""The acados peers of ``mpcgen bench`` (HPIPM's dense QP, qpOASES on the same blocks) and the
instance distributions beyond the closed loop (set-point steps, random initial states).

The drivers' tests need the peers' environment (``make bench`` creates it: $MPCGEN_ACADOS_VENV
or .venv-acados) and skip cleanly without it; nothing here touches the network. Each solver's
plans are held against the Python reference's box QP (``BoxQP``, an independent solve)."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from mpcgen import bench
from mpcgen.bench.acados_peers import VENV_PACKAGES, find_install
from mpcgen.bench.toolchain import BenchError
from mpcgen.config import load
from mpcgen.laws import law_data
from mpcgen.reference import BoxQP, kkt_residual

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "config.toml"


@pytest.fixture(scope="module")
def cfg():
    return load(CONFIG)


@pytest.fixture(scope="module")
def module(cfg, tmp_path_factory):
    from mpcgen.runtime import compile_config

    return compile_config(cfg, tmp_path_factory.mktemp("peers-sim"))


@pytest.fixture(scope="module")
def install():
    """The peers' environment, or a skip (before anything is compiled) when it is absent."""
    try:
        return find_install()
    except BenchError as e:
        pytest.skip(f"the acados peers' environment is absent: {e}")


def test_make_bench_installs_the_pinned_peers():
    """Given the Makefile's PEERS_PACKAGES, then they are the pins the bench documents."""
    text = (ROOT / "Makefile").read_text()
    m = re.search(r"^PEERS_PACKAGES\s*=\s*(.+)$", text, re.M)
    assert m is not None
    assert tuple(m.group(1).split()) == VENV_PACKAGES
    assert "$(PEERS_STAMP)" in text.split("\nbench:", 1)[1].splitlines()[0]


def test_missing_environment_says_how_to_create_it(tmp_path):
    with pytest.raises(BenchError, match="pip install comma-deps-acados"):
        find_install(tmp_path / "nothing")
    (tmp_path / "v" / "lib" / "python3.11" / "site-packages").mkdir(parents=True)
    with pytest.raises(BenchError, match="libhpipm"):
        find_install(tmp_path / "v")


@pytest.mark.slow
@pytest.mark.skipif(not shutil.which("gcc") or not shutil.which("g++"), reason="needs gcc, g++")
@pytest.mark.parametrize("name", ["altitude", "attitude"])
def test_hpipm_and_qpoases_solve_the_blocks(install, cfg, module, tmp_path, name):
    """Given a closed-loop sequence at ~80 % active, when HPIPM and qpOASES solve the blocks
    mpcgen solves (each building its linear term in C), then their plans, reassembled in the
    controller's order, are the box QP's optimum: qpOASES (active set, status 0 on every
    instance) to 1e-9 of the range, HPIPM (interior point, tolerance 1e-10) to 1e-7 on the
    instances it reports converged (status 0, at least 95 % of them: at its iteration cap it
    says so), and both satisfy the KKT conditions there."""
    from mpcgen.bench.acados_peers import build_hpipm_drivers, build_qpoases_drivers
    from mpcgen.bench.measure import run_timing
    from mpcgen.runtime import CController

    inst = install
    d = law_data(cfg.controllers[name], cfg.vehicle)
    seq = bench.generate_sequence(d, CController(module, name), n=120, seed=5, target=0.8)
    io = {name: {"p": tmp_path / "p.bin", "problem": tmp_path / "problem.bin"}}
    np.ascontiguousarray(seq.params()).tofile(io[name]["p"])
    io[name]["problem"].write_bytes(b"")
    drivers = {}
    drivers.update(build_hpipm_drivers({name: d}, tmp_path, io, inst)[0])
    drivers.update(build_qpoases_drivers({name: d}, tmp_path, io, inst)[0])
    f = bench.gradients(d, seq)
    qp = BoxQP(d.qp.H, d.lb, d.ub)
    z_ref = np.array([qp.solve(np.asarray(fi, float)) for fi in f])
    span = np.tile(d.spec.u_max - d.spec.u_min, d.spec.N)
    for solver, tol in (("qpoases_blocks", 1e-9), ("hpipm_blocks", 1e-7)):
        got = run_timing(drivers[(solver, name)], seq.n, 1, tmp_path)
        ok = got["status"] == 0
        assert ok.all() if solver == "qpoases_blocks" else ok.mean() >= 0.95, solver
        err = (np.abs(got["solution"][ok] - z_ref[ok]) / span).max()
        assert err < tol, (solver, err)
        kkt = max(kkt_residual(d.qp.H, np.asarray(fi, float), d.lb, d.ub, z)
                  for fi, z in zip(f[ok], got["solution"][ok]))
        assert kkt < 1e3 * tol * np.abs(d.qp.H).max() * span.max(), (solver, kkt)


def test_setpoint_references_are_steps(cfg, module):
    """Given the set-point distribution, then every output's reference is piecewise constant
    over segments of at least 4 samples (no sinusoids), previewed over the horizon."""
    from mpcgen.runtime import CController

    d = law_data(cfg.controllers["xy"], cfg.vehicle)
    s = d.spec
    seq = bench.generate_sequence(d, CController(module, "xy"), n=200, seed=1, target=0.6,
                                  kind="setpoint")
    assert abs(seq.meta["active_fraction_c"] - 0.6) <= 0.05 and seq.meta["kind"] == "setpoint"
    r = seq.w[:, : s.ny]  # the first previewed sample of each instance: the signal
    np.testing.assert_array_equal(seq.w[1:, : (s.N - 1) * s.ny], seq.w[:-1, s.ny :])
    for j in range(s.ny):
        jumps = np.flatnonzero(np.diff(r[:, j]) != 0)
        assert jumps.size >= 2 and np.diff(jumps).min() >= 4


def test_random_initial_states_start_in_the_region(cfg, module):
    """Given the random-initial-state distribution over a region, then each episode of N
    samples starts inside the box, spreads over it, regulates to the origin (w = 0) and then
    follows the controller's model x+ = A x + B u + c."""
    from mpcgen.runtime import CController

    d = law_data(cfg.controllers["altitude"], cfg.vehicle)
    s, m = d.spec, d.model
    region = np.ones(s.nx)
    seq = bench.generate_sequence(d, CController(module, "altitude"), n=10 * s.N, seed=2,
                                  target=None, kind="random_initial", region=region)
    starts = seq.x[:: s.N]
    assert np.all(np.abs(starts) <= region) and np.all(starts.std(axis=0) > 0.2)
    assert not seq.w.any() and np.array_equal(seq.ud, np.tile(s.u_ref, (seq.n, 1)))
    qp = BoxQP(d.qp.H, d.lb, d.ub)
    for k in range(3):  # within an episode, the next state is the model's step
        u = qp.solve(np.asarray(bench.gradients(d, seq.head(k + 1))[k], float))[: s.nu]
        np.testing.assert_allclose(seq.x[k + 1], m.A @ seq.x[k] + m.B @ u + m.c, atol=1e-8)


def test_best_peer_target_flags_the_worst_distribution():
    from mpcgen.bench.compare import compare_targets

    def run(dist, frac, best, err):
        return {"distribution": dist, "seed": 0, "controllers": {"xy": {
            "active_fraction": frac, "solvers": {"mpcgen_qp": {"available": True,
                                                               "max_err_rel": err},
                                                 "hpipm_blocks": {"available": True,
                                                                  "max_err_rel": 3e-11}},
            "ratios": {"mpcgen_qp/daqp_blocks": {"mean": 0.3, "p99": 0.4},
                       "mpcgen_qp_size/daqp_blocks": {"mean": 0.9, "p99": 0.9},
                       "mpcgen_qp/best_blocks": {"mean": best[0], "p99": best[1]}}}}}

    t = compare_targets({"runs": [run("closed loop", 0.4, (0.3, 0.4), 1e-15),
                                  run("set-point steps", 0.6, (0.45, 0.7), 2e-13)]})
    best = [x for x in t if "best of DAQP" in x["target"]][0]
    assert best["met"] is False and "0.70x (set-point steps, 60 % active" in best["detail"]
    acc = [x for x in t if "first-move" in x["target"]][0]
    assert acc["met"] is True and "HPIPM dense, blocks 3.0e-11" in acc["detail"]


@pytest.mark.slow
@pytest.mark.skipif(not shutil.which("gcc"), reason="needs gcc")
def test_acados_ocp_is_the_same_problem(install, cfg, module, tmp_path):
    """Given the altitude controller posed as an acados OCP (generated solver, SQP-RTI, HPIPM
    with partial and with full condensing), when it solves a closed-loop sequence, then its
    plan is the condensed box QP's optimum (BoxQP) to the interior point's accuracy: the
    problem (dynamics, stage weights scaled as acados scales them, references) is the same."""
    from mpcgen.bench.acados_ocp import build_acados_drivers
    from mpcgen.bench.measure import run_timing
    from mpcgen.runtime import CController

    d = law_data(cfg.controllers["altitude"], cfg.vehicle)
    seq = bench.generate_sequence(d, CController(module, "altitude"), n=60, seed=7, target=0.6)
    io = {"altitude": {"p": tmp_path / "p.bin", "problem": tmp_path / "problem.bin"}}
    np.ascontiguousarray(seq.params()).tofile(io["altitude"]["p"])
    drivers, info = build_acados_drivers({"altitude": d}, tmp_path / "gen", tmp_path, io, install)
    assert info["nlp_solver"].startswith("SQP_RTI")
    f = bench.gradients(d, seq)
    qp = BoxQP(d.qp.H, d.lb, d.ub)
    z_ref = np.array([qp.solve(np.asarray(fi, float)) for fi in f])
    span = d.spec.u_max - d.spec.u_min
    for solver in ("acados_pc", "acados_fc"):
        got = run_timing(drivers[(solver, "altitude")], seq.n, 1, tmp_path)
        assert np.all(got["status"] == 0), solver
        err = np.abs(got["solution"] - z_ref).max() / span.max()
        assert err < 1e-2, (solver, err)  # a different problem is off by the whole range
        assert np.median(np.abs(got["solution"][:, 0] - z_ref[:, 0])) / span[0] < 1e-8, solver


def test_ocp_problem_refuses_what_it_does_not_pose(cfg):
    import dataclasses

    from mpcgen.bench.acados_ocp import ocp_problem

    d = law_data(cfg.controllers["xy"], cfg.vehicle)
    p = ocp_problem(d)
    assert p["N"] == d.spec.N and np.array_equal(p["A"], d.model.A)
    m = dataclasses.replace(d.model, D=np.ones((d.model.C.shape[0], d.spec.nu)))
    with pytest.raises(BenchError, match="feedthrough"):
        ocp_problem(dataclasses.replace(d, model=m))


@pytest.mark.skipif(not shutil.which("gcc") or not shutil.which("g++"), reason="needs gcc, g++")
def test_public_benchmark_peers_match_the_reference(install, tmp_path):
    """Given the cart-pole's condensed QP (input bounds and state rows), when HPIPM's dense QP
    and qpOASES' QProblem solve its closed-loop instances, then their first moves are the
    independent reference's (GeneralQP on the exact active set) to 1e-6."""
    from mpcgen.bench.acados_peers import build_hpipm_public, build_qpoases_public
    from mpcgen.bench.measure import run_timing
    from mpcgen.bench.public_problem import accuracy, instances, problem

    prob = problem(load(ROOT / "configs" / "cartpole.toml"), 15)
    ins = instances(prob, max_per_scenario=25)
    (tmp_path / "bin").mkdir()
    io_ = {"p": tmp_path / "p.bin", "problem": tmp_path / "problem.bin"}
    ins.p.astype(np.float64).tofile(io_["p"])
    np.zeros(1).tofile(io_["problem"])
    for build in (build_hpipm_public, build_qpoases_public):
        drv, _ = build(prob, tmp_path, io_, install)
        r = run_timing(drv, ins.n, 1, tmp_path)
        assert accuracy(r["solution"], ins, 1)["max"] <= 1e-6, drv.solver
