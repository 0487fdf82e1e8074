"""QPs that never lie: a status >= 0 from the generated general-inequality solver
only when every hard row holds within its tolerance and the plan is the optimum, checked
against an independent interior-point solver (Clarabel) on planted QPs with extreme weights,
soft rows at the edges of their accepted range, and degenerate (repeated) rows; soft weights
outside the range, contradictory hard tables and setters given an empty set are refused.
"""

from __future__ import annotations

import copy

import clarabel
import numpy as np
import pytest
import scipy.sparse as sp

from mpcgen.api import compile as compile_controllers
from mpcgen.cli import main
from mpcgen.config import ConfigError, parse
from mpcgen.laws import SOFT_KAPPA_MAX, gradient_extended, law_data, python_laws
from mpcgen.runtime import c_laws

TOL = 1e-9  # the double solver's row tolerance, relative to 1 + |side| (CTL_TOL)


def review_config(soft: float | None, hard_Au: float | None = None) -> dict:
    """The review's 15-line config: a double integrator, N = 10, du bounds +-0.3, a soft row on
    the velocity (weight ``soft``)."""
    c = {"model": {"A": [[0.0, 1.0], [0.0, 0.0]], "B": [[0.0], [1.0]], "C": [[1.0, 0.0]]},
         "Ts": 0.1, "N": 10, "Q": [1.0], "R": [0.1], "u_min": [-1.0], "u_max": [1.0],
         "du_min": [-0.3], "du_max": [0.3], "constraint": []}
    if soft is not None:
        c["constraint"].append({"Ax": [[0.0, 1.0]], "lb": [-0.5], "ub": [0.5], "soft": soft})
    if hard_Au is not None:
        c["constraint"].append({"Au": [[hard_Au]], "ub": [hard_Au * 0.5]})
    return {"name": "rv", "controllers": {"c": c}}


def independent_plan(d, x, w, ud, u_prev):
    """The optimum over [moves; slacks] by Clarabel (interior point) and its status."""
    rows = d.rows
    H = d.H_full
    f = np.concatenate([np.asarray(gradient_extended(d, x, w, ud, u_prev), float),
                        np.zeros(H.shape[0] - d.nz)])
    lo, hi = rows.bounds(x, u_prev)
    up, dn = np.isfinite(hi), np.isfinite(lo)
    A = sp.csc_matrix(np.vstack([rows.G[up], -rows.G[dn]]))
    b = np.concatenate([hi[up], -lo[dn]])
    st = clarabel.DefaultSettings()
    st.verbose = False
    st.tol_gap_abs = st.tol_gap_rel = st.tol_feas = 1e-12
    st.max_iter = 500
    sol = clarabel.DefaultSolver(sp.csc_matrix(np.triu(H)), f, A, b, [clarabel.NonnegativeConeT(len(b))],
                                 st).solve()
    ok = str(sol.status) in ("Solved", "AlmostSolved")
    return (np.array(sol.x) if ok else None), str(sol.status)


def hard_rows_hold(d, z, x, u_prev, scale: float = 0.0) -> float:
    """The worst violation of a hard row by the moves z, relative to 1 + |side| + ``scale``
    (the solver's stated tolerance is TOL (1 + |side| + max |z|), slacks included; <= TOL:
    held)."""
    rows = d.rows
    lo, hi = rows.bounds(x, u_prev)
    hard = ~np.any(rows.G[:, d.nz:] != 0, axis=1)
    v = rows.G[hard, : d.nz] @ z
    lo, hi = lo[hard], hi[hard]
    with np.errstate(invalid="ignore"):
        over = np.where(np.isfinite(hi), (v - hi) / (1 + np.abs(hi) + scale), -np.inf)
        under = np.where(np.isfinite(lo), (lo - v) / (1 + np.abs(lo) + scale), -np.inf)
    return float(max(over.max(initial=-np.inf), under.max(initial=-np.inf)))


def cost(d, moves, x, w, ud, u_prev) -> float:
    """The QP's objective at ``moves`` with each slack at its least feasible value (a soft
    row's violation by the moves: the optimal slack for those moves)."""
    rows, nz = d.rows, d.nz
    lo, hi = rows.bounds(x, u_prev)
    s = np.zeros(rows.G.shape[1] - nz)
    v = rows.G[:, :nz] @ moves
    for r in np.flatnonzero(np.any(rows.G[:, nz:] != 0, axis=1)):
        j = int(np.flatnonzero(rows.G[r, nz:])[0])
        need = v[r] - hi[r] if np.isfinite(hi[r]) else lo[r] - v[r]
        s[j] = max(s[j], need, 0.0)
    z = np.concatenate([moves, s])
    f = np.concatenate([np.asarray(gradient_extended(d, x, w, ud, u_prev), float), np.zeros(s.size)])
    return float(0.5 * z @ d.H_full @ z + f @ z)


# ------------------------------------------------------------------------------------------
# The review's cases


@pytest.mark.parametrize("soft", [1e300, 1e12, 1e-300])
def test_a_soft_weight_that_swamps_the_hard_rows_is_refused(soft):
    # review: rho = 1e300 reported -3 on 43 of 100 feasible states; 1e12 gave status 1 with
    # a hard rate row violated by 1e-5
    with pytest.raises(ConfigError, match=r"controllers\.c\.constraint\[0\]\.soft"):
        law_data(parse(review_config(soft)).controllers["c"], None)


def test_the_reviews_config_with_an_accepted_soft_weight_never_lies(tmp_path):
    cfg = parse(review_config(1e3))
    d = law_data(cfg.controllers["c"], None)
    assert d.cond_H_slack <= SOFT_KAPPA_MAX
    ctl = c_laws(cfg, tmp_path)["c"].ctl
    rng = np.random.default_rng(0)
    for k in range(100):
        x, w = rng.uniform(-1, 1, 2), rng.uniform(-2, 2, 10)
        ctl.init()
        u_prev = ctl.u_prev.copy()
        u, st = ctl.solve(x, w, [0.0])
        assert st >= 0, (k, st)  # feasible: the soft row takes up any velocity excess
        z = ctl.plan.ravel()
        zr, why = independent_plan(d, x, w, np.zeros(1), u_prev)
        assert zr is not None, why
        assert hard_rows_hold(d, z, x, u_prev, np.abs(zr).max()) <= TOL
        zr = zr[: d.nz]
        assert np.abs(z - zr).max() <= 1e-6 * (1 + np.abs(zr).max()), k


def test_contradictory_hard_tables_are_reported_by_check(tmp_path, capsys):
    # review: two contradictory hard tables passed check with "worst 0 iterations"
    from config_variants import write

    raw = review_config(None)
    raw["controllers"]["c"]["constraint"] = [{"Ax": [[1.0, 0.0]], "lb": [0.5]},
                                             {"Ax": [[1.0, 0.0]], "ub": [-0.5]}]
    p = write(tmp_path, raw)
    assert main(["check", "--no-certify", str(p)]) == 0
    assert "hard rows are contradictory" in capsys.readouterr().out
    assert main(["check", "--no-certify", "--strict", str(p)]) == 1
    capsys.readouterr()
    raw["controllers"]["c"]["constraint"][1]["ub"] = [2.0]  # now compatible
    assert main(["check", "--no-certify", str(write(tmp_path, raw))]) == 0
    assert "hard rows are contradictory" not in capsys.readouterr().out


@pytest.fixture(scope="module")
def setter_controllers(tmp_path_factory):
    raw = review_config(1e3)
    raw["controllers"]["c"].update(y_min=[-5.0], y_max=[5.0])
    raw["controllers"]["box"] = {k: v for k, v in raw["controllers"]["c"].items()
                                 if k not in ("du_min", "du_max", "y_min", "y_max", "constraint")}
    cfg = parse(raw)
    return {b: compile_controllers(cfg, backend=b, build_dir=tmp_path_factory.mktemp(b) if b == "c" else None)
            for b in ("c", "python")}


@pytest.mark.parametrize("backend", ["c", "python"])
@pytest.mark.parametrize("kind", ["y", "du"])
def test_setters_refuse_an_empty_set_given_as_infinite_bounds(setter_controllers, backend, kind):
    # review: set_y_bounds / set_du_bounds took (+inf, +inf); the next solve returned 0 unconstrained
    ctl = setter_controllers[backend]["c"]
    inf = float("inf")
    for lo, hi in ((inf, inf), (-inf, -inf), (inf, 1.0), (1.0, -inf)):
        assert ctl.set_bounds(kind, [lo], [hi]) == -1
    assert ctl.set_bounds(kind, [-inf], [inf]) == 0  # no bound: fine


@pytest.mark.parametrize("backend", ["c", "python"])
def test_both_backends_refuse_setters_the_controller_has_not(setter_controllers, backend):
    # review: the Python and C backends disagreed on set_bounds("z") and set_u_prev without
    # rate terms
    ctls = setter_controllers[backend]
    with pytest.raises(ValueError, match="kind 'z'"):
        ctls["c"].set_bounds("z", [0.0], [1.0])
    with pytest.raises(ValueError, match="no du bounds"):
        ctls["box"].set_bounds("du", [-1.0], [1.0])
    with pytest.raises(ValueError, match="no previous input"):
        ctls["box"].set_u_prev([0.0])
    with pytest.raises(ValueError, match="entries"):
        ctls["c"].set_bounds("u", [0.0, 1.0], [1.0, 2.0])


# ------------------------------------------------------------------------------------------
# The planted-QP fuzz


def fuzz_controller(rng) -> dict:
    """A random general controller: weights spanning decades, rate and output bounds, a hard
    table with a repeated row (degenerate), a soft table near an edge of its accepted range."""
    n, nu = int(rng.integers(2, 4)), int(rng.integers(1, 3))
    A = rng.normal(size=(n, n))
    A -= (np.linalg.eigvals(A).real.max() + rng.uniform(0.1, 1.0)) * np.eye(n)
    B, C = rng.normal(size=(n, nu)), np.eye(n)[:1]
    row = rng.normal(size=(1, n))
    c = {"model": {"A": A.tolist(), "B": B.tolist(), "C": C.tolist()}, "Ts": 0.1,
         "N": int(rng.integers(4, 12)), "Q": [float(10.0 ** rng.uniform(-2, 3))],
         "R": [float(10.0 ** rng.uniform(-3, 1)) for _ in range(nu)],
         "u_min": [-1.0] * nu, "u_max": [1.0] * nu, "du_min": [-0.5] * nu, "du_max": [0.5] * nu,
         "y_min": [-3.0], "y_max": [3.0],
         "constraint": [{"Ax": np.vstack([row, row]).tolist(), "lb": [-2.0, -2.0], "ub": [2.0, 2.0]},
                        {"Ax": rng.normal(size=(1, n)).tolist(), "lb": [-0.2], "ub": [0.2], "soft": 1.0}]}
    lam = np.linalg.eigvalsh(law_data(parse({"name": "f", "controllers": {"f": copy.deepcopy(c)}})
                                      .controllers["f"], None).qp.H)
    lo, hi = lam.max() / SOFT_KAPPA_MAX / 2, lam.min() * SOFT_KAPPA_MAX / 2
    c["constraint"][1]["soft"] = float(rng.choice([lo * 1.01, hi * 0.99, np.sqrt(lo * hi)]))
    return c


@pytest.mark.slow
def test_status_ok_means_feasible_and_optimal_against_an_independent_solver(tmp_path):
    """8 random general controllers x 60 states: every status >= 0 has its hard rows within the
    solver's tolerance and a cost within 1e-8 (relative) of Clarabel's optimum."""
    rng = np.random.default_rng(30)
    raw = {"name": "pq", "controllers": {f"q{i}": fuzz_controller(rng) for i in range(8)}}
    cfg = parse(raw)
    laws = c_laws(cfg, tmp_path)
    refs = python_laws(cfg)
    counts = {"ok": 0, "refused": 0, "worst_violation": -np.inf, "worst_plan": 0.0}
    for name, law in laws.items():
        d, s, ctl = refs[name].data, cfg.controllers[name], law.ctl
        for k in range(60):
            x = rng.uniform(-1, 1, s.nx) * 10.0 ** rng.uniform(-1, 0.5)
            w = rng.uniform(-3, 3, s.N * s.ny)
            if k % 10 == 0:
                ctl.init()
            u_prev = ctl.u_prev.copy()
            u, st = ctl.solve(x, w, s.u_ref)
            if st < 0:
                counts["refused"] += 1
                zr, why = independent_plan(d, x, w, s.u_ref, u_prev)
                key = f"status {st}, Clarabel {'solved' if zr is not None else why}"
                counts[key] = counts.get(key, 0) + 1
                continue
            counts["ok"] += 1
            z = ctl.plan.ravel()
            zr, why = independent_plan(d, x, w, s.u_ref, u_prev)
            assert zr is not None, (name, k, why)
            viol = hard_rows_hold(d, z, x, u_prev, np.abs(zr).max())
            counts["worst_violation"] = max(counts["worst_violation"], viol)
            assert viol <= TOL, (name, k, st, viol)
            zr = zr[: d.nz]
            Jc, Jr = cost(d, z, x, w, s.u_ref, u_prev), cost(d, zr, x, w, s.u_ref, u_prev)
            gap = (Jc - Jr) / (1 + abs(Jr))
            counts["worst_gap"] = max(counts.get("worst_gap", -np.inf), gap)
            counts["worst_plan"] = max(counts["worst_plan"], np.abs(z - zr).max() / (1 + np.abs(zr).max()))
            assert gap <= 1e-8, (name, k, st, gap)  # optimal: no better point than the C's
    print(counts)
    assert counts["ok"] >= 0.6 * 8 * 60, counts
