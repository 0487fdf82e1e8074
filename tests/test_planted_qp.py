"""Planted-solution box QPs: the generated QP solver against optima known
by construction, not against another solver.

A controller given as matrices with N = 1 and one dummy state (A = [[0]], B = 0, C = [[1]],
Q = [0]) and R = H/2 has the condensed problem

    min_z ½ zᵀHz + fᵀz,   lb <= z <= ub,   f = F3·u^d = -2R·u^d = -H·u^d,

so the run-time input u^d = -H⁻¹f poses any linear term f. We choose the solution z* and
its active set (z*_i at lb_i or ub_i with a multiplier of the right sign, or strictly
inside), set f = -H z* + g with g the signed multipliers (so the KKT conditions hold at z*
by construction) and pass u^d = z* - H⁻¹g. H is positive definite, so z* is the unique
optimum, including where a multiplier is zero (weakly active bounds, degenerate for an
active-set method).

Hessians H = s·U diag(σ) Uᵀ with σ spanning [1, κ] exactly (κ from 1 to 1e6), some of them
permuted block diagonal (so that solvers which split a QP into independent blocks are
exercised too), sizes 1 to 60, boxes centred, offset far from 0, narrow, and with fixed
inputs (lb = ub). Several controllers share one compiled config; successive QPs on one
controller are warm-started from the previous (unrelated) QP's active set, cold-started
after init, or solved with the warm start off.

Checks (double): zero bound violations, max|z - z*| <= 1e-8·(1 + max|z*|) for the whole
plan, status 1 when a bound is strictly active, 0 when none is active. Float builds
(κ <= 1e4): the same with 1e-3.
"""

from __future__ import annotations

import subprocess
import sys
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg

from mpcgen.build import build_extension, load_extension
from mpcgen.codegen import generate
from mpcgen.config import parse
from mpcgen.runtime import CController

# Sizes of the controllers of one double config, 1 to 60. Compiling costs about 0.5 s per
# controller (its data and its share of the cffi glue), so each Hessian gets many QPs.
SIZES = (1, 2, 3, 5, 8, 12, 16, 20, 25, 30, 36, 42, 50, 60)
N_DOUBLE_CONFIGS = 2
QPS_PER_CONTROLLER = 360  # 2 configs x 14 controllers x 360 = 10,080 QPs in double
FLOAT_SIZES = (1, 2, 4, 8, 16, 30, 45, 60)
FLOAT_QPS_PER_CONTROLLER = 150
FLOAT_KAPPA_MAX = 1e4

DOUBLE_TOL = 1e-8
FLOAT_TOL = 1e-3


@dataclass
class Planted:
    """One planted controller: its Hessian, box and what is known about it."""

    name: str
    H: np.ndarray
    lb: np.ndarray
    ub: np.ndarray
    kappa: float
    blocks: int
    scale: float  # smallest eigenvalue of H

    def __post_init__(self):
        self._chol = scipy.linalg.cho_factor(self.H)
        self._H_ld = self.H.astype(np.longdouble)

    def solve(self, g: np.ndarray) -> np.ndarray:
        """H⁻¹g, refined twice with residuals in extended precision (as
        mpcgen.reference.solve_refined, with the factor kept)."""
        x = scipy.linalg.cho_solve(self._chol, g)
        for _ in range(2):
            r = np.asarray(g.astype(np.longdouble) - self._H_ld @ x.astype(np.longdouble), float)
            x = np.asarray(x.astype(np.longdouble) + scipy.linalg.cho_solve(self._chol, r), float)
        return x


def _orthogonal(rng, n):
    q, r = np.linalg.qr(rng.normal(size=(n, n)))
    return q * np.sign(np.diag(r))


def planted_hessian(rng, n: int, kappa: float, blocks: int, scale: float) -> np.ndarray:
    """s·P blkdiag(U_b diag(σ_b) U_bᵀ) Pᵀ with the σ spanning exactly [1, κ]; exactly
    symmetric, exact zeros between blocks."""
    if n == 1:
        sig = np.array([1.0])
    else:
        sig = np.concatenate([[1.0, kappa], 10.0 ** rng.uniform(0.0, np.log10(kappa), n - 2)])
        rng.shuffle(sig)
    cuts = np.sort(rng.choice(np.arange(1, n), size=min(blocks, n) - 1, replace=False)) if n > 1 else []
    H = np.zeros((n, n))
    start = 0
    for stop in list(cuts) + [n]:
        m = stop - start
        U = _orthogonal(rng, m)
        H[start:stop, start:stop] = (U * sig[start:stop]) @ U.T
        start = stop
    perm = rng.permutation(n)
    H = H[np.ix_(perm, perm)] * scale
    return 0.5 * (H + H.T)


def planted_box(rng, n: int, kind: str, n_fixed: int, as_float: bool):
    if kind == "centred":
        lb, ub = -rng.uniform(0.5, 2.0, n), rng.uniform(0.5, 2.0, n)
    elif kind == "offset":  # a box far from 0 (|z| up to ~60)
        lb = rng.uniform(-50.0, 50.0, n)
        ub = lb + 10.0 ** rng.uniform(-1.0, 1.0, n)
    else:  # narrow
        lb = rng.uniform(-1.0, 1.0, n)
        ub = lb + 10.0 ** rng.uniform(-4.0, -2.0, n)
    if n_fixed:
        fix = rng.choice(n, size=min(n_fixed, n), replace=False)
        ub[fix] = lb[fix]
    if as_float:  # bounds the float build represents exactly (see test_reliability for the rest)
        lb, ub = lb.astype(np.float32).astype(float), ub.astype(np.float32).astype(float)
    return lb, ub


def planted_config(rng, name: str, sizes, kappa_max: float, as_float: bool):
    """A config of len(sizes) planted controllers, with κ spread log-evenly over [1, κ_max]
    (both ends included) in a random order over the sizes."""
    m = len(sizes)
    kappas = 10.0 ** (np.log10(kappa_max) * np.arange(m) / (m - 1))
    rng.shuffle(kappas)
    controllers, planted = {}, []
    kinds = ("centred", "offset", "narrow")
    for i, n in enumerate(sizes):
        kappa = 1.0 if n == 1 else float(kappas[i])
        blocks = int(rng.choice([1, 1, 2, 3])) if n >= 4 else 1
        scale = float(10.0 ** rng.uniform(-2.0, 2.0))
        H = planted_hessian(rng, n, kappa, blocks, scale)
        kind = kinds[i % 3]
        n_fixed = int(rng.integers(1, 3)) if (n >= 3 and i % 5 == 0) else 0
        lb, ub = planted_box(rng, n, kind, n_fixed, as_float)
        cname = f"p{i}"
        controllers[cname] = {
            "Ts": 0.1, "N": 1, "Q": [0.0], "R": (H / 2).tolist(), "u_min": lb.tolist(),
            "u_max": ub.tolist(), "u_ref": ((lb + ub) / 2).tolist(), "input_guard": 1e12,
            "law": "qp", "model": {"A": [[0.0]], "B": [[0.0] * n], "C": [[1.0]]},
        }
        planted.append(Planted(cname, H, lb, ub, kappa, blocks, scale))
    # "edge": H = [[2]], box [-1, 1], for optima placed exactly at the solver's tolerance
    controllers["edge"] = {
        "Ts": 0.1, "N": 1, "Q": [0.0], "R": [1.0], "u_min": [-1.0], "u_max": [1.0],
        "law": "qp", "model": {"A": [[0.0]], "B": [[0.0]], "C": [[1.0]]},
    }
    cfg = parse({"name": name, "controllers": controllers}, name=name)
    for p in planted:  # the condensed H is exactly 2R = H (no other term with B = 0, Q = 0)
        assert np.array_equal(2 * cfg.controllers[p.name].R, p.H)
    return cfg, planted


_CHILD = "import sys; from mpcgen.build import build_extension; build_extension(sys.argv[1], sys.argv[2])"


def compile_configs(jobs, root: Path):
    """Generate and compile [(cfg, precision)] concurrently (one child process each; the
    compiler is the slow part), then load each module; the parent finds the children's
    cached extensions (same sources and flags, same module name) or compiles them itself,
    raising the real error, if a child failed."""
    dirs = []
    for cfg, prec in jobs:
        src, ext = root / f"{cfg.name}_{prec}" / "src", root / f"{cfg.name}_{prec}" / "ext"
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # PrecisionWarning of the float builds
            generate(cfg, src, precision=prec)
        dirs.append((src, ext))
    procs = [subprocess.Popen([sys.executable, "-c", _CHILD, str(s), str(e)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
             for s, e in dirs]
    for p in procs:
        p.wait()
    return [load_extension(build_extension(s, e)) for s, e in dirs]


@pytest.fixture(scope="module")
def suites(tmp_path_factory):
    rng = np.random.default_rng(20260707)
    jobs, planted = [], []
    for k in range(N_DOUBLE_CONFIGS):
        cfg, pl = planted_config(rng, f"planted{k}", SIZES, 1e6, as_float=False)
        jobs.append((cfg, "double"))
        planted.append(pl)
    cfg, pl = planted_config(rng, "plantedf", FLOAT_SIZES, FLOAT_KAPPA_MAX, as_float=True)
    jobs.append((cfg, "float"))
    planted.append(pl)
    t0 = time.perf_counter()
    mods = compile_configs(jobs, tmp_path_factory.mktemp("planted"))
    print(f"\nplanted QPs: compiled {len(jobs)} configs in {time.perf_counter() - t0:.1f} s")
    return {"double": list(zip(mods[:-1], planted[:-1])), "float": [(mods[-1], planted[-1])]}


def plant(rng, p: Planted):
    """A random optimum z*, its active set and the u^d that poses it.

    Returns (ud, z*, strictly_active, any_active)."""
    n = p.lb.size
    frac = rng.choice([0.0, 1.0, rng.uniform()], p=[0.08, 0.07, 0.85])
    fixed = p.lb == p.ub
    act = (rng.uniform(size=n) < frac) | fixed
    up = rng.uniform(size=n) < 0.5
    z = p.lb + (p.ub - p.lb) * rng.uniform(0.02, 0.98, n)
    z[act] = np.where(up, p.ub, p.lb)[act]
    mu = p.scale * 10.0 ** rng.uniform(-3.0, 0.0, n)
    mu[rng.uniform(size=n) < 0.1] = 0.0  # weakly active (degenerate) bounds
    g = np.where(act, np.where(up, -mu, mu), 0.0)  # gradient H z* + f at the optimum
    ud = z - p.solve(g)
    return ud, z, bool(np.any(act & (mu > 0))), bool(np.any(act))


def run_planted(mod, planted, n_per, rng):
    """Solve n_per planted QPs on each controller; returns per-controller statistics."""
    stats = []
    for p in planted:
        ctl = CController(mod, p.name)
        n = p.lb.size
        assert (ctl.nx, ctl.N, ctl.ny, ctl.nu) == (1, 1, 1, n)
        rel = 1e-12 if ctl.real == "double" else 1e-5
        st_ = {"name": p.name, "n": n, "kappa": p.kappa, "blocks": p.blocks, "qps": n_per,
               "worst": 0.0, "violations": 0, "u_violations": [], "u_vs_plan": [],
               "bad_status": [], "max_iterations": 0}
        for k in range(n_per):
            mode = rng.uniform()
            if mode < 0.15:
                ctl.init()  # cold start
            ctl.ws.warm_start = 0 if 0.15 <= mode < 0.25 else 1
            ud, z_star, strict, any_act = plant(rng, p)
            u, st = ctl.qp([0.0], [0.0], ud)
            plan = ctl.plan.ravel()
            st_["violations"] += int(np.sum((plan < p.lb) | (plan > p.ub)))
            if np.any((u < p.lb) | (u > p.ub)):
                out = float(np.max(np.maximum(p.lb - u, u - p.ub)))
                st_["u_violations"].append((k, st, out))
            if not np.all(np.abs(u - plan) <= rel * (1.0 + np.abs(plan))):
                st_["u_vs_plan"].append((k, st, float(np.abs(u - plan).max())))
            err = float(np.abs(plan - z_star).max() / (1.0 + np.abs(z_star).max()))
            st_["worst"] = max(st_["worst"], err)
            st_["max_iterations"] = max(st_["max_iterations"], ctl.iterations)
            expected = {1} if strict else ({0} if not any_act else {0, 1})
            if st not in expected:
                st_["bad_status"].append((k, st, sorted(expected)))
        stats.append(st_)
    return stats


@pytest.fixture(scope="module")
def results(suites):
    """Every planted QP solved once; the tests below check different properties of them."""
    rng = np.random.default_rng(1)
    out = {"double": [], "float": []}
    t0 = time.perf_counter()
    for mod, planted in suites["double"]:
        out["double"] += run_planted(mod, planted, QPS_PER_CONTROLLER, rng)
    for mod, planted in suites["float"]:
        out["float"] += run_planted(mod, planted, FLOAT_QPS_PER_CONTROLLER, rng)
    print(f"planted QPs: solved in {time.perf_counter() - t0:.1f} s")
    return out


def _report(stats, what):
    total = sum(s["qps"] for s in stats)
    worst = max(stats, key=lambda s: s["worst"])
    viol = sum(s["violations"] for s in stats)
    print(f"\nplanted QPs ({what}): {total} QPs on {len(stats)} Hessians, sizes "
          f"{min(s['n'] for s in stats)}..{max(s['n'] for s in stats)}, kappa "
          f"{min(s['kappa'] for s in stats):.3g}..{max(s['kappa'] for s in stats):.3g}; "
          f"worst error {worst['worst']:.3g} (n {worst['n']}, kappa {worst['kappa']:.3g}); "
          f"{viol} bound violations of the plan, "
          f"{sum(len(s['u_violations']) for s in stats)} QPs whose output u violates a bound; "
          f"most iterations {max(s['max_iterations'] for s in stats)}")
    return total, worst["worst"], viol


def _check(stats, tol):
    assert sum(s["violations"] for s in stats) == 0, \
        [(s["name"], s["violations"]) for s in stats if s["violations"]]
    bad = [(s["name"], s["n"], f"{s['kappa']:.3g}", f"{s['worst']:.3g}") for s in stats
           if s["worst"] > tol]
    assert not bad, f"solution off by more than {tol}·(1+|z*|): {bad}"
    wrong = [(s["name"], s["bad_status"][:3]) for s in stats if s["bad_status"]]
    assert not wrong, f"(QP index, status, expected status): {wrong}"
    apart = [(s["name"], s["u_vs_plan"][:3]) for s in stats if s["u_vs_plan"]]
    assert not apart, f"output u is not the plan's first move: {apart}"


@pytest.mark.slow
def test_planted_qps_double(results, record_property):
    stats = results["double"]
    total, worst, viol = _report(stats, "double")
    record_property("planted_qps_double", total)
    record_property("planted_worst_error_double", worst)
    record_property("planted_violations_double", viol)
    assert total >= 10_000
    assert {1, 60} <= {s["n"] for s in stats}
    assert min(s["kappa"] for s in stats) == 1.0 and max(s["kappa"] for s in stats) >= 0.999e6
    _check(stats, DOUBLE_TOL)


def test_planted_qps_float(results, record_property):
    stats = results["float"]
    total, worst, viol = _report(stats, "float")
    record_property("planted_qps_float", total)
    record_property("planted_worst_error_float", worst)
    assert max(s["kappa"] for s in stats) == pytest.approx(FLOAT_KAPPA_MAX)
    _check(stats, FLOAT_TOL)


FIRST_MOVE_BUG = (
    "BUG (templates/controller.c, ctl_qp): with status 0 (SOLVED) the output is the unclipped "
    "explicit move K p + k0, while the block solver accepts an unconstrained optimum that "
    "exceeds a bound by up to CFG_TOL·(1+|b|) (1e-10 double, 1e-6 float) as 'no bound "
    "active' and clips only the plan: u then lies outside [u_min, u_max]"
)


@pytest.mark.parametrize("precision", ["double", "float"])
def test_planted_output_u_within_bounds(suites, results, precision):
    """u itself (not only the plan) within the bounds, on the random planted QPs and on
    unconstrained optima placed inside the solver's bound tolerance (controller "edge":
    min (z - u^d)², -1 <= z <= 1, so z* = clip(u^d))."""
    ctl = CController(suites[precision][0][0], "edge")
    tol = 1e-10 if precision == "double" else 1e-6  # CFG_TOL of codegen.PRECISION
    outside = []
    for frac in (0.1, 0.5, 0.9):
        for b in (1.0, -1.0):
            ud = b * (1.0 + frac * 2.0 * tol)  # beyond b by frac * tol * (1 + |b|)
            u, st = ctl.qp([0.0], [0.0], [ud])
            if not -1.0 <= u[0] <= 1.0:
                outside.append((f"ud={ud!r}", f"u={u[0]!r}", f"status {st}"))
    random = [(s["name"], s["u_violations"][:2]) for s in results[precision] if s["u_violations"]]
    assert not outside and not random, f"edge: {outside}; random planted (QP, status, amount): {random}"


def test_planted_construction_is_optimal():
    """The oracle itself: the planted z* satisfies the box-QP KKT conditions of the f that
    the passed u^d poses (checked in Python, independently of the C)."""
    from mpcgen.reference import kkt_residual

    rng = np.random.default_rng(3)
    for n, kappa, blocks in ((1, 1.0, 1), (7, 1e3, 2), (40, 1e6, 1), (60, 1e6, 3)):
        H = planted_hessian(rng, n, kappa, blocks, 1.0)
        assert np.linalg.cond(H) == pytest.approx(kappa, rel=1e-6)
        lb, ub = planted_box(rng, n, "centred", 1, False)
        p = Planted("x", H, lb, ub, kappa, blocks, 1.0)
        for _ in range(20):
            ud, z, _, _ = plant(rng, p)
            assert np.all(z >= lb) and np.all(z <= ub)
            assert kkt_residual(H, -H @ ud, lb, ub, z) < 1e-12
