"""Closed loop through the compiled C against the Python reference law.

The same flight (same seed, noise on, ``sim.deadline_policy = "count"`` so that host timing
cannot change what is applied) is flown with ``--law python`` (OSQP + active-set polish) and
``--law c`` (the generated dual active-set solver, double build). Per solve both agree to about
1e-13 here, so the trajectories must agree to 1e-6 m over the whole flight: any larger gap is a
disagreement of the laws, not of rounding.
"""

import dataclasses

import numpy as np
import pytest

from firmware_sim import run as simrun
from mpcgen.config import load
from mpcgen.laws import SOLVED_ACTIVE

CONFIG = __file__.rsplit("/tests/", 1)[0] + "/config.toml"
TOL_M = 1e-6
AXES = ("x", "y", "z", "vx", "vy", "vz", "phi", "theta", "psi")


def _count(cfg):
    return dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, deadline_policy="count"))


def tight_bounds(cfg):
    """The shipped config with input bounds narrow enough that every loop's QP has active
    bounds when the flight starts off the reference (the helix alone never reaches them)."""
    R, c = dataclasses.replace, dict(cfg.controllers)
    c["altitude"] = R(c["altitude"], u_min=np.array([12.0]), u_max=np.array([17.5]))
    c["xy"] = R(c["xy"], u_min=np.full(2, -0.12), u_max=np.full(2, 0.12))
    c["attitude"] = R(c["attitude"], u_min=np.array([-0.15, -0.15, -0.02]),
                      u_max=np.array([0.15, 0.15, 0.02]))
    return R(cfg, name=cfg.name + "_tight", controllers=c)


def _fly_both(cfg, build_dir, **kw):
    py = simrun.run_flight(cfg, "helix", "mpc", law="python", **kw)
    c = simrun.run_flight(cfg, "helix", "mpc", law="c", build_dir=build_dir, **kw)
    return py, c


def _assert_same_flight(py, c):
    assert py.samples == c.samples
    for k in AXES:
        assert np.all(np.isfinite(py.columns[k])), k
        gap = np.abs(py.columns[k] - c.columns[k]).max()
        assert gap <= TOL_M, (k, gap)
    for k in ("U1", "U2", "U3", "U4"):  # commands: 1e-6 of their own unit (N, N m)
        assert np.abs(py.columns[k] - c.columns[k]).max() <= TOL_M, k
    for name in py.loops:
        assert py.loops[name]["statuses"] == c.loops[name]["statuses"], name
    assert py.crashed_t == c.crashed_t


@pytest.mark.slow
def test_c_and_python_laws_fly_the_same_helix(tmp_path):
    # Given the shipped config and a 10 s helix with sensor noise (seed 4)
    cfg = _count(load(CONFIG))
    # When it is flown with the Python reference law and with the compiled C
    py, c = _fly_both(cfg, tmp_path / "build", duration=10.0, seed=4)
    # Then the trajectories, commands and solve statuses are the same
    _assert_same_flight(py, c)
    assert not py.crashed


@pytest.mark.slow
def test_c_and_python_agree_in_closed_loop_with_active_bounds(tmp_path):
    # Given narrow input bounds and a start 0.5 m off the helix in x, y and 0.3 m in z
    cfg = _count(tight_bounds(load(CONFIG)))
    py, c = _fly_both(cfg, tmp_path / "build", duration=10.0, seed=5,
                      start_offset=(0.5, -0.5, 0.3))
    # Then every loop ran with active bounds (the QP path, not only the unconstrained one) ...
    for name, lp in py.loops.items():
        if lp.get("kind") == "control":  # the MPCs (an observer's status 1 is "predicted")
            assert lp["statuses"].get(SOLVED_ACTIVE, 0) > 0, name
    # ... and the two laws still flew the same flight
    _assert_same_flight(py, c)
    assert not py.crashed


def test_start_offset_moves_the_initial_state():
    cfg = _count(load(CONFIG))
    log = simrun.run_flight(cfg, "helix", "mpc", duration=0.01, seed=0, noise=False,
                            start_offset=(0.1, -0.2, 0.3))
    C = log.columns
    assert (C["x"][0] - C["x_ref"][0], C["y"][0] - C["y_ref"][0], C["z"][0] - C["z_ref"][0]) \
        == pytest.approx((0.1, -0.2, 0.3))
