"""Output, rate and general constraints, the rate weight and run-time bounds.

The generated C against independent computations:
- random controllers with every kind of constraint (output and rate bounds, Rd, a hard and
  a soft [[constraint]] table) flown in closed loop, with bounds changed at run time and
  the applied input overridden: the plan equals the reference QP (OSQP at tight tolerance,
  polished on its active set and KKT-checked: mpcgen.reference.GeneralQP) to 1e-9, the statuses
  agree, the constraints are active on a good share of the steps;
- planted QPs with general rows whose optimum is known by construction;
- hard constraints that no plan can meet: the new status, the safe output, the warm start,
  plan and previous input untouched; soft ones: solved for every state;
- the setters' guards; the box-only path's run-time input bounds against the box reference.
"""

from __future__ import annotations

import shutil
import subprocess
import warnings

import numpy as np
import pytest

from helpers import random_controller_toml
from mpcgen.build import STRICT_CFLAGS
from mpcgen.codegen import generate
from mpcgen.codegen.general import rollout_pays
from mpcgen.config import ConfigError, parse
from mpcgen.laws import INFEASIBLE, law_data, python_laws
from mpcgen.reference import BoxQP, GeneralQP, kkt_residual_general
from mpcgen.runtime import CController, c_controllers, compile_config

TOL = 1e-9


def rel_err(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.abs(a - b).max() / (1.0 + np.abs(b).max()))


def _mat(M) -> list:
    return np.atleast_2d(M).tolist()


def random_general_controller(rng, name: str) -> dict:
    """A random stable continuous-time LTI controller with every kind of constraint, as a
    config table, its bounds placed where unit references meet them."""
    nx, nu, ny = int(rng.integers(2, 6)), int(rng.integers(1, 3)), int(rng.integers(1, 3))
    N = int(rng.integers(4, 16))
    A = rng.normal(size=(nx, nx))
    A -= (np.real(np.linalg.eigvals(A)).max() + rng.uniform(0.3, 1.0)) * np.eye(nx)
    B, C = rng.normal(size=(nx, nu)), rng.normal(size=(ny, nx))
    Gss = -C @ np.linalg.solve(A, B)  # steady-state gain
    u_need = np.abs(np.linalg.pinv(Gss) @ np.ones(ny)) + 0.2
    t = {
        "Ts": 0.1, "N": N, "Q": (rng.random(ny) * 10 + 1).tolist(),
        "R": (rng.random(nu) * 0.5 + 0.05).tolist(),
        "u_min": (-1.5 * u_need).tolist(), "u_max": (1.2 * u_need).tolist(),
        "du_min": (-0.2 * u_need).tolist(), "du_max": (0.25 * u_need).tolist(),
        "Rd": (rng.random(nu) * 0.5).tolist(),
        "y_min": (-0.9 * np.ones(ny)).tolist(), "y_max": (0.8 * np.ones(ny)).tolist(),
        "model": {"A": _mat(A), "B": _mat(B), "C": _mat(C)},
    }
    if rng.integers(0, 2):
        t["model"]["affine"] = (rng.normal(size=nx) * 0.05).tolist()
    # a hard mixed state-input row on some steps, and two soft state rows on every step
    ax, au = rng.normal(size=nx), rng.normal(size=nu)
    steps = sorted(set(rng.integers(0, N, size=max(1, N // 2)).tolist()))
    xs = np.abs(np.linalg.solve(A, B @ u_need)) + 0.1  # rough state scale at steady state
    mix = float(np.abs(ax) @ xs + np.abs(au) @ u_need)
    t["constraint"] = [
        {"Ax": _mat(ax), "Au": _mat(au), "lb": [-0.8 * mix], "ub": [0.8 * mix], "steps": steps},
        {"Ax": _mat(np.eye(nx)[:2] if nx >= 2 else np.eye(nx)), "lb": (-0.7 * xs[:2]).tolist(),
         "ub": (0.6 * xs[:2]).tolist(), "soft": float(10.0 ** rng.uniform(0, 3))},
    ]
    return t


def general_config(rng, names) -> dict:
    return {"name": "gen", "controllers": {n: random_general_controller(rng, n) for n in names}}


def fly(ctl, law, rng, steps: int):
    """Closed loop: the C law drives the model; the reference law solves the same instants.
    Bounds change at run time at a third of the flight; from two thirds on, the applied input
    is sometimes not the returned one (both told through set_u_prev)."""
    d, s = law.data, law.spec
    x = np.zeros(s.nx)
    worst, active, infeasible, mismatched = 0.0, 0, 0, []
    for k in range(steps):
        level = 1.0 if (k // 25) % 2 == 0 else -1.0
        w = np.full(s.N * s.ny, level) + 0.3 * np.sin(0.2 * k + np.arange(s.N * s.ny))
        if k == steps // 3:
            new = {"u": (s.u_min * 0.8, s.u_max * 0.9), "du": (s.du_min * 0.7, s.du_max * 0.8),
                   "y": (s.y_min * 1.1, s.y_max * 0.9)}
            for kind, (lo, hi) in new.items():
                assert getattr(ctl, f"set_{kind}_bounds")(lo, hi) == 0
                law.set_bounds(kind, lo, hi)
        uc, stc = ctl.solve(x, w, s.u_ref)
        ur, str_ = law.solve(x, w, s.u_ref)
        if stc != str_:
            mismatched.append((k, stc, str_))
        if str_ == INFEASIBLE:  # both follow their last plan (or give u_ref clipped)
            infeasible += 1
            assert rel_err(uc, ur) <= TOL
        else:
            worst = max(worst, rel_err(ctl.plan, law.plan))
            active += stc == 1
        u_applied = uc
        if k > 2 * steps // 3 and k % 7 == 0:
            u_applied = np.clip(uc + 0.1 * rng.normal(size=s.nu), law.u_min, law.u_max)
            assert ctl.set_u_prev(u_applied) == 0
            law.set_u_prev(u_applied)
        x = d.model.A @ x + d.model.B @ u_applied + d.model.c + 0.02 * rng.normal(size=s.nx)
    return worst, active / steps, infeasible, mismatched


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.slow
def test_random_general_controllers_agree_with_reference(seed, tmp_path):
    rng = np.random.default_rng(seed)
    cfg = parse(general_config(rng, [f"g{seed}_{k}" for k in range(2)]))
    _agree(cfg, rng, tmp_path)


@pytest.mark.parametrize("seed", [4])
@pytest.mark.slow
def test_long_horizon_controllers_scan_rows_by_rollout_and_agree(seed, tmp_path):
    """At N = 60 the solver's scan evaluates the state rows from the predicted states (the
    rollout pays there), and the plans still equal the reference's."""
    rng = np.random.default_rng(seed)
    raw = general_config(rng, [f"l{seed}_{k}" for k in range(2)])
    for t in raw["controllers"].values():
        t["N"] = 60
    cfg = parse(raw)
    assert all(rollout_pays(law_data(s, None)) for s in cfg.controllers.values())
    _agree(cfg, rng, tmp_path, steps=60)


def _agree(cfg, rng, tmp_path, steps: int = 150):
    mod = compile_config(cfg, tmp_path)
    laws = python_laws(cfg)
    for name, ctl in c_controllers(mod, cfg).items():
        worst, share, infeasible, mismatched = fly(ctl, laws[name], rng, steps)
        s = cfg.controllers[name]
        what = f"{name} (nx {s.nx}, nu {s.nu}, ny {s.ny}, N {s.N}, rows {laws[name].data.rows.m})"
        assert worst <= TOL, f"{what}: plan differs by {worst:.3g}"
        assert not mismatched, f"{what}: statuses (step, C, reference) differ: {mismatched[:5]}"
        assert share >= 0.3, f"{what}: constraints active in only {share:.0%} of the steps"
        print(f"{what}: max rel err {worst:.2g}, active {share:.0%}, infeasible {infeasible}")


@pytest.mark.slow
def test_each_kind_of_constraint_is_active_and_met(servo_module):
    """The double integrator with input, rate, output and velocity bounds, flown to
    references beyond its output bound: every kind of row is active at some step, the C
    plan meets every row to the solver's tolerance and equals the reference."""
    cfg, mod = servo_module
    law, ctl = python_laws(cfg)["hard"], CController(mod, "hard")
    d, s, rows = law.data, law.spec, law.data.rows
    x = np.zeros(s.nx)
    kinds_active, worst = set(), 0.0
    for k in range(120):
        w = np.full(s.N * s.ny, 0.8 if (k // 30) % 2 == 0 else -0.8)
        u_prev = ctl.u_prev
        u, st = ctl.solve(x, w, s.u_ref)
        ur, sr = law.solve(x, w, s.u_ref)
        assert st == sr and st in (0, 1), f"step {k}: status {st}, reference {sr}"
        worst = max(worst, rel_err(ctl.plan, law.plan))
        lo, hi = rows.bounds(x, u_prev)
        g = rows.G @ ctl.plan.ravel()
        tol = 1e-8 * (1 + np.abs(g))
        assert np.all(g >= lo - tol) and np.all(g <= hi + tol)
        kinds_active |= set(rows.kind[(g >= hi - tol) | (g <= lo + tol)].tolist())
        x = d.model.A @ x + d.model.B @ u + d.model.c
    assert kinds_active == {0, 1, 2, 3}, f"kinds of rows seen active: {sorted(kinds_active)}"
    assert worst <= TOL, worst


# ------------------------------------------------------------------------------------------
# Planted general QPs: optimum known by construction


def planted_general_config(rng, n: int, r: int, kappa: float):
    """N = 1 and one dummy state, so the QP is min ½zᵀHz + fᵀz, lo <= Ac z <= hi (rows of
    one [[constraint]] table on step 0) and the input box, with f = -H u^d posed at run time
    by u^d (see tests/test_planted_qp.py)."""
    q, _ = np.linalg.qr(rng.normal(size=(n, n)))
    sig = np.concatenate([[1.0, kappa], 10.0 ** rng.uniform(0, np.log10(kappa), max(n - 2, 0))])[:n]
    H = (q * sig) @ q.T
    H = 0.5 * (H + H.T)
    Ac = rng.normal(size=(r, n))
    Ac /= np.linalg.norm(Ac, axis=1, keepdims=True)
    lb, ub = -rng.uniform(0.5, 1.5, r), rng.uniform(0.5, 1.5, r)
    t = {"Ts": 0.1, "N": 1, "Q": [0.0], "R": (H / 2).tolist(), "u_min": [-5.0] * n,
         "u_max": [5.0] * n, "input_guard": 1e12,
         "model": {"A": [[0.0]], "B": [[0.0] * n], "C": [[1.0]]},
         "constraint": [{"Au": Ac.tolist(), "lb": lb.tolist(), "ub": ub.tolist()}]}
    return t, H, Ac, lb, ub


def plant_general(rng, H, Ac, lb, ub, umin, umax):
    """A z* with a random independent set of rows (table rows and input bounds) active at a
    side, multipliers of the right sign (some zero: weakly active) and every other row
    strictly met; returns (u^d, z*) or None when the draw leaves a row violated."""
    n, r = H.shape[0], Ac.shape[0]
    rows = np.vstack([Ac, np.eye(n)])
    lo, hi = np.concatenate([lb, umin]), np.concatenate([ub, umax])
    k = int(rng.integers(0, n + 1))
    act = rng.choice(r + n, size=k, replace=False)
    if k and np.linalg.matrix_rank(rows[act]) < k:
        return None
    up = rng.uniform(size=k) < 0.5
    b = np.where(up, hi[act], lo[act])
    z0 = rng.normal(size=n) * 0.3 / np.sqrt(n)
    z = z0 if k == 0 else z0 + rows[act].T @ np.linalg.solve(rows[act] @ rows[act].T, b - rows[act] @ z0)
    g = rows @ z
    inact = np.setdiff1d(np.arange(r + n), act)
    margin = 1e-6 * (1 + np.abs(g))
    if np.any(g[inact] <= lo[inact] + margin[inact]) or np.any(g[inact] >= hi[inact] - margin[inact]):
        return None
    lam = 10.0 ** rng.uniform(-3, 0, k) * (rng.uniform(size=k) > 0.1)
    lam = np.where(up, lam, -lam)  # Hz + f + rowsᵀλ = 0, λ >= 0 at hi, <= 0 at lo
    f = -H @ z - rows[act].T @ lam
    ud = np.linalg.solve(H, -f)
    assert kkt_residual_general(H, f, rows, lo, hi, z, np.zeros(r + n) if k == 0 else
                                np.bincount(act, weights=lam, minlength=r + n)) < 1e-9
    return ud, z


@pytest.mark.slow
def test_planted_general_qps(tmp_path):
    rng = np.random.default_rng(20261215)
    specs = [(n, r, kappa) for n, r, kappa in
             ((1, 2, 1.0), (2, 3, 10.0), (3, 6, 1e2), (5, 8, 1e3), (8, 12, 1e4), (12, 20, 1e5), (20, 30, 1e6))]
    ctl_tabs, planted = {}, {}
    for i, (n, r, kappa) in enumerate(specs):
        t, H, Ac, lb, ub = planted_general_config(rng, n, r, kappa)
        ctl_tabs[f"p{i}"] = t
        planted[f"p{i}"] = (H, Ac, lb, ub)
    cfg = parse({"name": "pg", "controllers": ctl_tabs})
    mod = compile_config(cfg, tmp_path)
    total, worst = 0, 0.0
    for name, (H, Ac, lb, ub) in planted.items():
        assert np.allclose(law_data(cfg.controllers[name], None).qp.H, H, rtol=0, atol=1e-14)
        ctl = CController(mod, name)
        n = H.shape[0]
        for k in range(600):
            umin, umax = -rng.uniform(0.8, 2.0, n), rng.uniform(0.8, 2.0, n)
            p = plant_general(rng, H, Ac, lb, ub, umin, umax)
            if p is None:
                continue
            ud, z_star = p
            assert ctl.set_u_bounds(umin, umax) == 0
            if k % 5 == 0:
                ctl.ws.warm_start = 0
            else:
                ctl.ws.warm_start = 1
            u, st = ctl.qp([0.0], [0.0], ud)
            assert st in (0, 1), f"{name}: status {st}"
            err = rel_err(ctl.plan.ravel(), z_star)
            worst = max(worst, err)
            total += 1
            assert err <= 1e-8, f"{name} (n {n}, rows {Ac.shape[0]}): plan off by {err:.3g}"
    print(f"planted general QPs: {total}, worst relative error {worst:.3g}")
    assert total >= 1000


# ------------------------------------------------------------------------------------------
# Infeasible hard constraints, soft constraints, setters


def _servo(extra: dict) -> dict:
    """A double integrator (position, velocity) with input bounds, plus ``extra`` keys."""
    t = {"Ts": 0.1, "N": 10, "Q": [10.0], "R": [0.1], "u_min": [-1.0], "u_max": [1.0],
         "model": {"A": [[0.0, 1.0], [0.0, 0.0]], "B": [[0.0], [1.0]], "C": [[1.0, 0.0]]}}
    t.update(extra)
    return t


@pytest.fixture(scope="module")
def servo_module(tmp_path_factory):
    cfg = parse({"name": "srv", "controllers": {
        "hard": _servo({"du_min": [-0.2], "du_max": [0.2], "y_min": [-0.5], "y_max": [0.5],
                        "constraint": [{"Ax": [[0.0, 1.0]], "lb": [-0.4], "ub": [0.4]}]}),
        "soft": _servo({"du_min": [-0.2], "du_max": [0.2],
                        "constraint": [{"Ax": [[1.0, 0.0], [0.0, 1.0]], "lb": [-0.5, -0.4],
                                        "ub": [0.5, 0.4], "soft": 100.0}]}),
        "box": _servo({}),
    }})
    return cfg, compile_config(cfg, tmp_path_factory.mktemp("servo"))


def _state(ctl) -> dict:
    ws = ctl.ws
    return {f: bytes(ctl.ffi.buffer(getattr(ws, f))) for f in
            ("active", "z", "u_prev", "u_min", "u_max", "u_safe", "lo0", "hi0")}


def test_infeasible_hard_constraints_give_status_and_the_shifted_plan(servo_module):
    cfg, mod = servo_module
    ctl, law = CController(mod, "hard"), python_laws(cfg)["hard"]
    w = np.full(10, 0.3)
    u, st = ctl.solve([0.2, 0.1], w, [0.0])  # feasible: a plan worth following
    law.solve([0.2, 0.1], w, [0.0])
    assert st in (0, 1)
    plan, active, iters = ctl.plan.copy(), bytes(ctl.ffi.buffer(ctl.ws.active)), ctl.iterations
    # 3 m away, |u| <= 1 cannot bring y_1 within 0.5; a velocity of 2 where |v| <= 0.4 is
    # required from step 1 on: each infeasible solve applies the next move of that plan
    for k, x in enumerate(([3.0, 0.0], [0.0, 2.0])):
        u, st = ctl.solve(x, w, [0.0])
        assert st == -3, f"x = {x}: status {st}"
        np.testing.assert_array_equal(u, plan[k + 1])
        np.testing.assert_array_equal(ctl.u_prev, u)
        np.testing.assert_array_equal(ctl.plan[: 10 - k - 1], plan[k + 1:])
        assert bytes(ctl.ffi.buffer(ctl.ws.active)) == active and ctl.iterations == iters
        ur, sr = law.solve(x, w, [0.0])
        assert sr == INFEASIBLE and rel_err(ur, u) <= TOL  # the reference's plan, shifted
    # a plan whose next move leaves the input bounds in force is not followed: u_ref clipped
    assert ctl.set_u_bounds([0.9], [1.0]) == 0 and law.set_bounds("u", [0.9], [1.0]) == 0
    u, st = ctl.solve([3.0, 0.0], w, [0.0])
    ur, sr = law.solve([3.0, 0.0], w, [0.0])
    assert st == sr == -3 and np.array_equal(u, [0.9]) and np.array_equal(ur, u)
    assert ctl.set_u_bounds([-1.0], [1.0]) == 0
    # no solved plan (after init): u_ref clipped. Rates against the input bounds: u_prev far
    # outside [-1, 1] with |du| <= 0.2
    ctl.init()
    assert ctl.set_u_prev([2.0]) == 0
    u, st = ctl.solve([0.0, 0.0], w, [0.0])
    assert st == -3 and np.array_equal(u, [0.0])
    u, st = ctl.solve([0.2, 0.1], w, [0.0])  # and the next feasible instant solves
    assert st in (0, 1) and np.all(np.isfinite(u))


@pytest.mark.slow
def test_soft_constraints_are_feasible_for_every_state(servo_module):
    cfg, mod = servo_module
    ctl, law = CController(mod, "soft"), python_laws(cfg)["soft"]
    rng = np.random.default_rng(3)
    worst = 0.0
    for k in range(300):
        x = rng.normal(size=2) * 10.0 ** rng.uniform(-1, 2)
        w = rng.normal(size=10)
        if k % 10 == 0:
            up = rng.uniform(-1, 1, 1)
            ctl.set_u_prev(up)
            law.set_u_prev(up)
        u, st = ctl.solve(x, w, [0.0])
        ur, sr = law.solve(x, w, [0.0])
        assert st in (0, 1) and sr in (0, 1), f"x = {x}: status {st} / {sr}"
        worst = max(worst, rel_err(ctl.plan, law.plan))
    assert worst <= TOL, worst


@pytest.mark.parametrize("setter, n", [("u_bounds", 1), ("du_bounds", 1), ("y_bounds", 1)])
@pytest.mark.parametrize("bad", ["nan_lo", "nan_hi", "crossed"])
def test_setters_are_guarded(servo_module, setter, n, bad):
    cfg, mod = servo_module
    ctl = CController(mod, "hard")
    ctl.solve([0.1, 0.0], np.full(10, 0.3), [0.0])
    before = _state(ctl)
    lo, hi = np.full(n, -0.3), np.full(n, 0.3)
    if bad == "nan_lo":
        lo[0] = np.nan
    elif bad == "nan_hi":
        hi[0] = np.nan
    else:
        lo[0], hi[0] = 0.4, 0.3
    assert getattr(ctl, f"set_{setter}")(lo, hi) == -1
    assert _state(ctl) == before
    assert ctl.set_u_prev([np.nan]) == -1 and ctl.set_u_prev([np.inf]) == -1
    assert _state(ctl) == before
    assert ctl.set_u_bounds([-np.inf], [1.0]) == -1  # input bounds must be finite
    assert _state(ctl) == before


def test_runtime_bounds_take_effect_on_the_next_solve(servo_module):
    cfg, mod = servo_module
    for name in ("hard", "box"):
        ctl, law = CController(mod, name), python_laws(cfg)[name]
        x, w = np.array([0.0, 0.0]), np.full(10, 0.45)
        u0, _ = ctl.solve(x, w, [0.0])
        assert ctl.set_u_bounds([-0.05], [0.05]) == 0
        law.set_bounds("u", [-0.05], [0.05])
        u1, st = ctl.solve(x, w, [0.0])
        assert st == 1 and abs(u1[0]) <= 0.05 and u1[0] != u0[0]
        assert np.all(np.abs(ctl.plan) <= 0.05 + 1e-15)
        if name == "hard":
            ur, sr = law.solve(x, w, [0.0])
            assert sr == 1 and rel_err(ctl.plan, law.plan) <= TOL
        u, st = ctl.solve([np.nan, 0.0], w, [0.0])
        assert st == -1 and u[0] == 0.0  # u_ref clipped to the new bounds
        assert ctl.set_u_bounds([0.2], [0.6]) == 0  # a box that excludes u_ref = 0
        u, st = ctl.solve([np.nan, 0.0], w, [0.0])
        assert st == -1 and u[0] == 0.2


@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.slow
def test_box_path_runtime_input_bounds_agree_with_box_reference(seed, tmp_path):
    """The box-only path (blocks, widened bounds in the workspace) with bounds set at run time:
    plans equal the box QP of the new bounds to 1e-9."""
    rng = np.random.default_rng(50 + seed)
    path = tmp_path / "r.toml"
    path.write_text(random_controller_toml(rng, f"b{seed}"))
    from mpcgen.config import load
    cfg = load(path)
    ctl = c_controllers(compile_config(cfg, tmp_path / "b"), cfg)[f"b{seed}"]
    d = law_data(cfg.controllers[f"b{seed}"], None)
    s = d.spec
    worst, active = 0.0, 0
    for k in range(300):
        if k % 50 == 0:
            lo = s.u_min * rng.uniform(0.3, 1.5, s.nu)
            hi = s.u_max * rng.uniform(0.3, 1.5, s.nu)
            assert ctl.set_u_bounds(lo, hi) == 0
            ref = BoxQP(d.qp.H, np.tile(lo, s.N), np.tile(hi, s.N))
        x, w = rng.normal(size=s.nx), rng.normal(size=s.N * s.ny)
        u, st = ctl.qp(x, w, s.u_ref)
        assert st in (0, 1)
        z = ref.solve(np.asarray(d.qp.gradient(x, w, s.u_ref)))
        worst = max(worst, rel_err(ctl.plan.ravel(), z))
        active += st == 1
        assert np.all(u >= lo) and np.all(u <= hi)
    assert worst <= TOL, worst
    assert active >= 30


# ------------------------------------------------------------------------------------------
# Config keys and generated code


@pytest.mark.parametrize("extra, key", [
    ({"y_min": [1.0], "y_max": [0.0]}, "y_min[0]"),
    ({"du_min": [0.1]}, "du_max"),  # absent side is +inf: fine; this one must pass
    ({"Rd": [-1.0]}, "Rd"),
    ({"constraint": [{"Ax": [[1.0]], "ub": [1.0]}]}, "constraint[0].Ax"),
    ({"constraint": [{"Ax": [[1.0, 0.0]]}]}, "constraint[0].ub"),
    ({"constraint": [{"Au": [[1.0]], "ub": [1.0], "steps": [10]}]}, "constraint[0].steps[0]"),
    ({"constraint": [{"Ax": [[1.0, 0.0]], "ub": [1.0], "steps": [0]}]}, "constraint[0].steps[0]"),
    ({"constraint": [{"Ax": [[1.0, 0.0]], "ub": [1.0], "soft": 0.0}]}, "constraint[0].soft"),
    ({"y_max": [1.0], "law": "explicit"}, "law"),
])
def test_bad_constraint_keys_name_the_key(extra, key):
    t = _servo(extra)
    if key == "du_max":
        assert parse({"controllers": {"c": t}}).controllers["c"].du_max[0] == np.inf
        return
    with pytest.raises(ConfigError) as e:
        parse({"controllers": {"c": t}})
    assert e.value.key == f"controllers.c.{key}", e.value.key


@pytest.mark.parametrize("compiler", ["gcc", "clang"])
@pytest.mark.parametrize("precision", ["double", "float"])
@pytest.mark.slow
def test_general_controllers_compile_warning_free(servo_module, tmp_path, compiler, precision):
    if shutil.which(compiler) is None:
        pytest.skip(f"{compiler} is not installed")
    cfg, _ = servo_module
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        generate(cfg, tmp_path, precision=precision)
    flags = list(STRICT_CFLAGS) + ["-O2", "-Wshadow", "-Wconversion"]
    if compiler == "gcc":
        flags.append("-Wstack-usage=4096")
    if precision == "float":
        flags.append("-Wdouble-promotion")
    for src in sorted(tmp_path.glob("*.c")):
        r = subprocess.run([compiler, *flags, "-c", str(src), "-o", str(src.with_suffix(".o"))],
                           capture_output=True, text=True)
        assert r.returncode == 0 and r.stderr == "", r.stderr


def test_reference_qp_meets_kkt_on_general_rows():
    """The reference itself: on random feasible general QPs, its solution meets the KKT
    conditions (with the multipliers of an exact solve on the active set it reports)."""
    rng = np.random.default_rng(11)
    for _ in range(30):
        n, m = int(rng.integers(2, 12)), int(rng.integers(1, 20))
        L = rng.normal(size=(n, n))
        H = L @ L.T + 0.1 * np.eye(n)
        G = rng.normal(size=(m, n))
        lo, hi = -rng.uniform(0.1, 1, m), rng.uniform(0.1, 1, m)
        f = rng.normal(size=n) * 5
        qp = GeneralQP(H, G)
        z = qp.solve(f, lo, hi)
        assert z is not None and qp.residual < 1e-9


@pytest.mark.slow
def test_python_api_setters_on_both_backends(servo_module, tmp_path):
    """mpcgen.compile's controllers take the bounds and u_prev at run time, the compiled and
    the reference backend alike, with the same guards."""
    import mpcgen

    cfg, _ = servo_module
    c = mpcgen.compile(cfg, build_dir=tmp_path)["hard"]
    p = mpcgen.compile(cfg, backend="python")["hard"]
    for ctl in (c, p):
        assert ctl.set_bounds("u", [-0.1], [0.1]) == 0
        assert ctl.set_bounds("du", [-0.05], [0.05]) == 0
        assert ctl.set_bounds("y", [-0.3], [np.inf]) == 0
        assert ctl.set_bounds("y", [0.3], [-0.3]) == -1
        assert ctl.set_u_prev([np.nan]) == -1 and ctl.set_u_prev([0.02]) == 0
    for k in range(20):
        x = [0.1 * np.sin(k), 0.0]
        (uc, sc), (ur, sp) = c.solve(x, [0.45]), p.solve(x, [0.45])
        assert sc == sp and rel_err(c.plan, p.plan) <= TOL
        assert abs(uc[0]) <= 0.1 and rel_err(uc, ur) <= TOL


@pytest.mark.parametrize("precision", ["double", "float"])
def test_cppcheck_reports_nothing_on_general_controllers(servo_module, tmp_path, precision):
    """cppcheck (as tests/test_sanitizers.py runs it, same false-positive suppressions) on
    a config with a general, a soft and a box-only controller."""
    if shutil.which("cppcheck") is None:
        pytest.skip("cppcheck is not installed")
    from test_sanitizers import run_cppcheck

    cfg, _ = servo_module
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        generate(cfg, tmp_path, precision=precision)
    r = run_cppcheck(tmp_path)
    lines = [ln for ln in (r.stderr + r.stdout).splitlines() if ln.strip()]
    assert r.returncode == 0 and not lines, lines


def test_bench_refuses_general_controllers_in_one_line(tmp_path, capsys):
    from mpcgen.cli import main

    path = tmp_path / "g.toml"
    path.write_text('name = "g"\n[controllers.c]\nTs = 0.1\nN = 5\nQ = [1.0]\nR = [1.0]\n'
                    "u_min = [-1.0]\nu_max = [1.0]\ny_max = [0.5]\n[controllers.c.model]\n"
                    "A = [[-1.0]]\nB = [[1.0]]\nC = [[1.0]]\n")
    assert main(["bench", str(path), "--peers", "none", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("mpcgen: error: controllers.c:"), err


def test_float_build_of_general_controllers_agrees_with_reference(servo_module, tmp_path):
    """The float build in closed loop (double integrator: the soft controller to references
    beyond its soft bound, the hard one to references within its output bounds, rate and
    velocity rows active): statuses equal but at the margin of feasibility (feasible with the
    rows widened by 1e-5, not with them narrowed), plans within 1e-4 of the double reference
    (the float tolerance of the solver is 1e-6 relative; kappa(H) here is about 1e3). Riding
    the hard velocity bound with rate bounds, the float loop leaves the feasible set by a hair
    on about a fifth of the steps (then NAME_INFEASIBLE): hard state constraints are best
    made soft in float."""
    cfg, _ = servo_module
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        mod = compile_config(cfg, tmp_path, precision="float")
    for name, level in (("hard", 0.45), ("soft", 0.8)):
        law, ctl = python_laws(cfg)[name], CController(mod, name)
        assert ctl.real == "float"
        d, s = law.data, law.spec
        x, worst, active, marginal = np.zeros(s.nx), 0.0, 0, 0
        for k in range(120):
            w = np.full(s.N * s.ny, level if (k // 30) % 2 == 0 else -level)
            law.set_u_prev(ctl.u_prev)  # the same QP: u_prev as the float controller holds it
            lo, hi = d.rows.bounds(x, ctl.u_prev)
            u, st = ctl.solve(x, w, s.u_ref)
            ur, sr = law.solve(x, w, s.u_ref)
            if st != sr or st == INFEASIBLE:  # only at the margin: feasible or not by less
                tol = 1e-5 * (1 + np.abs(np.where(np.isfinite(lo), lo, 0)))  # than float's tol
                loose = law._gqp.feasible(lo - tol, hi + tol)
                tight = law._gqp.feasible(lo + tol, hi - tol)
                assert loose and not tight, f"{name} step {k}: status {st}, reference {sr}"
                marginal += 1
                continue
            worst = max(worst, rel_err(ctl.plan, law.plan))
            active += st == 1
            x = d.model.A @ x + d.model.B @ u + d.model.c
        assert worst <= 1e-4, f"{name}: float plan off by {worst:.3g}"
        assert active >= 30, f"{name}: {active} steps active ({marginal} at the margin)"


def test_zero_input_weight_needs_a_definite_rate_weight():
    """R = 0 with Rd > 0: the Hessian is positive definite through the move differences
    (its smallest eigenvalue checked); with Rd = 0 as well, R names the problem."""
    spec = parse({"controllers": {"c": _servo({"R": [0.0], "Rd": [1.0]})}}).controllers["c"]
    assert np.linalg.eigvalsh(law_data(spec, None).qp.H).min() > 0
    for extra in ({"R": [0.0], "Rd": [0.0]}, {"R": [0.0]}):
        with pytest.raises(ConfigError) as e:
            parse({"controllers": {"c": _servo(extra)}})
        assert e.value.key == "controllers.c.R"
