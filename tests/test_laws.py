"""The Python reference laws: explicit and QP agree when no bound is active, and the QP
result satisfies the KKT conditions."""

import numpy as np
import pytest

from mpcgen.laws import all_law_data, explicit_move
from mpcgen.reference import BoxQP, kkt_residual


@pytest.fixture(scope="module")
def datas(shipped_cfg):
    return all_law_data(shipped_cfg)


def sample(rng, s, scale):
    x = rng.normal(size=s.nx) * scale
    w = rng.normal(size=s.N * s.ny) * scale
    return x, w, s.u_ref


@pytest.mark.parametrize("name", ["altitude", "xy", "attitude"])
def test_qp_equals_explicit_when_no_bound_is_active(datas, name):
    d = datas[name]
    s = d.spec
    qp = BoxQP(d.qp.H, d.lb, d.ub)
    rng = np.random.default_rng(1)
    checked = 0
    for _ in range(50):
        x, w, ud = sample(rng, s, 0.01)
        if name == "altitude":  # hover: small errors around 1 m
            x = x + np.r_[1.0, np.zeros(s.nx - 1)]
            w = w + 1.0
        z = qp.solve(np.asarray(d.qp.gradient(x, w, ud)))
        if np.all((z > d.lb + 1e-6) & (z < d.ub - 1e-6)):
            np.testing.assert_allclose(z[: s.nu], explicit_move(d, x, w, ud), rtol=1e-8, atol=1e-9)
            checked += 1
    assert checked >= 40


@pytest.mark.parametrize("name", ["altitude", "xy", "attitude"])
def test_qp_satisfies_kkt_with_bounds_active(datas, name):
    d = datas[name]
    s = d.spec
    qp = BoxQP(d.qp.H, d.lb, d.ub)
    rng = np.random.default_rng(2)
    active = 0
    for _ in range(50):
        x, w, ud = sample(rng, s, 1.0)
        f = np.asarray(d.qp.gradient(x, w, ud))
        z = qp.solve(f)
        assert kkt_residual(d.qp.H, f, d.lb, d.ub, z) < 1e-8
        active += np.any((z <= d.lb + 1e-9) | (z >= d.ub - 1e-9))
    assert active >= 10


def test_kkt_residual_detects_a_wrong_point():
    H = np.array([[2.0, 0.0], [0.0, 2.0]])
    f = np.array([-4.0, 0.0])  # unconstrained optimum (2, 0); with ub = 1: optimum (1, 0)
    lb, ub = np.array([-1.0, -1.0]), np.array([1.0, 1.0])
    assert kkt_residual(H, f, lb, ub, np.array([1.0, 0.0])) < 1e-15
    assert kkt_residual(H, f, lb, ub, np.array([0.5, 0.0])) > 0.1
    assert kkt_residual(H, f, lb, ub, np.array([-1.0, 0.0])) > 0.1
