"""The generated C agrees with the Python reference: the explicit law to 1e-12, the QP
path with an independent high-accuracy QP solution (OSQP, polished) to 1e-9."""

from __future__ import annotations

import numpy as np
import pytest

from helpers import random_controller_toml, sample_instance
from mpcgen.config import load
from mpcgen.laws import OUT_OF_BOUNDS, all_law_data, explicit_move
from mpcgen.reference import BoxQP
from mpcgen.runtime import c_controllers, compile_config

N_INSTANCES = 1000


def rel_err(a, b):
    return float(np.abs(np.asarray(a) - np.asarray(b)).max() / (1.0 + np.abs(b).max()))


def check_agreement(mod, cfg, n_instances, scale, rng):
    """Run every controller over ``n_instances`` sequential (warm-started) random instances."""
    datas = all_law_data(cfg)
    results = {}
    for name, ctl in c_controllers(mod, cfg).items():
        d = datas[name]
        ref = BoxQP(d.qp.H, d.lb, d.ub)
        worst_e = worst_q = 0.0
        active = 0
        for _ in range(n_instances):
            x, w, ud = sample_instance(rng, d.spec, scale)
            u_e, st_e = ctl.explicit(x, w, ud)
            outside = np.any(u_e < d.spec.u_min) or np.any(u_e > d.spec.u_max)
            assert st_e == (OUT_OF_BOUNDS if outside else 0)
            worst_e = max(worst_e, rel_err(u_e, explicit_move(d, x, w, ud)))
            u_q, st_q = ctl.qp(x, w, ud)
            z_ref = ref.solve(np.asarray(d.qp.gradient(x, w, ud)))
            assert st_q in (0, 1)
            worst_q = max(worst_q, rel_err(ctl.plan.ravel(), z_ref))
            assert np.all(ctl.plan.ravel() >= d.lb) and np.all(ctl.plan.ravel() <= d.ub)
            active += st_q == 1
            if st_q == 0:  # no bound active: exactly the explicit law
                assert np.array_equal(u_q, u_e)
        results[name] = (worst_e, worst_q, active / n_instances)
    return results


def assert_shipped_agreement(res):
    for name, (e, q, share) in res.items():
        assert e <= 1e-12, f"{name}: explicit differs by {e:.3g}"
        assert q <= 1e-9, f"{name}: QP differs by {q:.3g}"
        assert share >= 0.2, f"{name}: only {share:.0%} of instances had bounds active"


@pytest.mark.slow
def test_shipped_config_c_agrees_with_python(shipped_cfg, shipped_module):
    rng = np.random.default_rng(2026)
    res = check_agreement(shipped_module, shipped_cfg, N_INSTANCES, 0.5, rng)
    assert_shipped_agreement(res)


# seeds 0-5 on the default speed route; 100-102 on the size route (several inputs and
# outputs per block: the size route's general loops)
@pytest.mark.parametrize("route, seed", [("speed", s) for s in range(6)]
                         + [("size", 100 + s) for s in range(3)])
@pytest.mark.slow
def test_random_lti_controllers_agree(route, seed, tmp_path):
    from mpcgen.bench import size_route

    rng = np.random.default_rng(seed)
    prefix = "c" if route == "speed" else "s"
    text = "".join(random_controller_toml(rng, f"{prefix}{seed % 100}_{k}") for k in range(2))
    path = tmp_path / "random.toml"
    path.write_text(text)
    cfg = load(path) if route == "speed" else size_route(load(path))
    mod = compile_config(cfg, tmp_path / "build")
    res = check_agreement(mod, cfg, N_INSTANCES // 2, 1.0, rng)
    for name, (e, q, share) in res.items():
        s = cfg.controllers[name]
        what = f"{name} (nx {s.nx}, nu {s.nu}, ny {s.ny}, N {s.N})"
        assert e <= 1e-12, f"{what}: explicit differs by {e:.3g}"
        assert q <= 1e-9, f"{what}: QP differs by {q:.3g}"
        assert share > 0.05, f"{what}: bounds were active in only {share:.0%} of instances"


# feedthrough D and a terminal cost (DARE or a given P), on both routes: the size route's
# gradient then has the feedthrough band and the last reference's own gain (WN) besides T
@pytest.mark.parametrize("route, seed", [(r, s) for r in ("speed", "size") for s in range(200, 204)])
@pytest.mark.slow
def test_feedthrough_and_terminal_controllers_agree(route, seed, tmp_path):
    from mpcgen.bench import size_route

    rng = np.random.default_rng(seed)
    kinds = [(True, None), (False, "dare"), (True, "dare"), (True, "matrix")]
    text = "".join(random_controller_toml(rng, f"t{route[1]}{seed % 100}_{k}", feedthrough=D,
                                          terminal=P) for k, (D, P) in enumerate(kinds))
    path = tmp_path / "random.toml"
    path.write_text(text)
    cfg = load(path) if route == "speed" else size_route(load(path))
    datas = all_law_data(cfg)
    for name, (D, P) in zip(cfg.controllers, kinds):  # the configs carry what they claim
        assert (datas[name].model.D is not None) == D and (datas[name].qp.P is not None) == (P is not None)
    mod = compile_config(cfg, tmp_path / "build")
    res = check_agreement(mod, cfg, N_INSTANCES // 4, 1.0, rng)
    for name, (e, q, share) in res.items():
        s = cfg.controllers[name]
        what = f"{name} (nx {s.nx}, nu {s.nu}, ny {s.ny}, N {s.N}, {s.optimize})"
        assert e <= 1e-12, f"{what}: explicit differs by {e:.3g}"
        assert q <= 1e-9, f"{what}: QP differs by {q:.3g}"
        assert share > 0.05, f"{what}: bounds were active in only {share:.0%} of instances"


@pytest.mark.slow
def test_float_build_agrees_where_conditioning_allows(shipped_cfg, tmp_path):
    mod = compile_config(shipped_cfg, tmp_path, precision="float")
    datas = all_law_data(shipped_cfg)
    rng = np.random.default_rng(5)
    for name, ctl in c_controllers(mod, shipped_cfg).items():
        d = datas[name]
        if d.cond_H * 2.0**-24 > 1e-5:
            continue  # altitude: mpcgen build --precision float warns about it (test_codegen)
        ref = BoxQP(d.qp.H, d.lb, d.ub)
        worst = 0.0
        for _ in range(300):
            x, w, ud = sample_instance(rng, d.spec, 0.5)
            ctl.qp(x, w, ud)
            worst = max(worst, rel_err(ctl.plan.ravel(), ref.solve(np.asarray(d.qp.gradient(x, w, ud)))))
            u_e, _ = ctl.explicit(x, w, ud)
            worst = max(worst, rel_err(u_e, explicit_move(d, x, w, ud)))
        assert worst <= 1e-4, f"{name}: float build differs by {worst:.3g}"


@pytest.mark.slow
def test_size_route_build_agrees_with_python(shipped_cfg, tmp_path):
    """Every shipped controller on optimize = "size" (a size-only build: packed inverse
    Hessians, Toeplitz gradients, the solver's speed-route code compiled out) against the
    same independent references."""
    from mpcgen.bench import size_route

    cfg = size_route(shipped_cfg)
    mod = compile_config(cfg, tmp_path / "build")
    solver_h = (tmp_path / "build" / "src_double" / f"{cfg.name}_solver.h").read_text()
    assert "#define CFG_SPEED_ROUTE 0" in solver_h  # a size-only build
    res = check_agreement(mod, cfg, N_INSTANCES // 2, 0.5, np.random.default_rng(7))
    assert_shipped_agreement(res)


def test_nearly_saturated_plans_agree(shipped_cfg, shipped_module):
    """Warm-started sequences where most moves sit at a bound (the solver then works in its
    complement form, from the Hessian and the few free moves, without the factor of the active
    set, and leaves it when more moves come free): every plan within 1e-9 of the independent
    solution, and the sequences do visit sets with 1 to 4 free moves."""
    rng = np.random.default_rng(7)
    datas = all_law_data(shipped_cfg)
    for name, ctl in c_controllers(shipped_module, shipped_cfg).items():
        d = datas[name]
        ref = BoxQP(d.qp.H, d.lb, d.ub)
        x0, w0, ud = sample_instance(rng, d.spec, 2.0)
        seen, worst = np.zeros(d.nz + 1, dtype=int), 0.0
        for i in range(400):  # a random walk around a far-off start: consecutive instances alike
            x = x0 + 0.1 * i ** 0.5 * rng.normal(size=x0.size) * np.abs(x0).mean()
            w = w0 + 0.1 * i ** 0.5 * rng.normal(size=w0.size) * np.abs(w0).mean()
            _, st = ctl.qp(x, w, ud)
            z_ref = ref.solve(np.asarray(d.qp.gradient(x, w, ud)))
            assert st in (0, 1)
            worst = max(worst, rel_err(ctl.plan.ravel(), z_ref))
            tol = 1e-9 * (1 + np.maximum(np.abs(d.lb), np.abs(d.ub)))
            seen[np.sum((z_ref > d.lb + tol) & (z_ref < d.ub - tol))] += 1
        assert worst <= 1e-9, f"{name}: QP differs by {worst:.3g}"
        assert seen[1:5].sum() >= 50 and seen[5:].sum() >= 20, f"{name}: free moves {seen}"
