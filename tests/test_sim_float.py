"""The float build in the loop.

The full 50 s helix (noise on, seed 0, ``deadline_policy = "count"``) is flown with the double
and with the float build of the shipped config; the float flight's 3-D RMSE must stay within
1 mm of the double's. Then the double flight's recorded instance sequence (every solve's
x, w, u^d, in flight order) is replayed through fresh double and float builds: the double
replay must reproduce the flight's commands exactly (so the sequence, warm starts included,
is complete), and the float replay gives the per-solve agreement.

Tolerance of the per-solve check: ``mpcgen build --precision float`` bounds the float error by
about kappa(H) 2^-24 relative; the worst controller of the shipped config (altitude,
kappa 1.7e3) gives 1e-4, so each move must be within 1e-4 of its input range
(measured: about 3e-7).
"""

import dataclasses
import warnings

import numpy as np
import pytest

from firmware_sim import run as simrun
from firmware_sim.metrics import rmse_xyz
from mpcgen.config import load
from mpcgen.runtime import c_laws
from test_sim_agreement import tight_bounds

pytestmark = pytest.mark.slow  # helix flights in float and double

CONFIG = __file__.rsplit("/tests/", 1)[0] + "/config.toml"


def _rmse(log):
    C = log.columns
    return rmse_xyz(np.column_stack([C[f"{a}_ref"] for a in "xyz"]),
                    np.column_stack([C[a] for a in "xyz"]))["xyz"]


def _laws(cfg, build_dir, precision):
    with warnings.catch_warnings():  # the build's kappa warning for float is the point here
        warnings.simplefilter("ignore")
        return c_laws(cfg, build_dir, precision=precision)


@pytest.fixture(scope="module")
def flights(tmp_path_factory):
    cfg = load(CONFIG)
    cfg = dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, deadline_policy="count"))
    bd = tmp_path_factory.mktemp("float_sil")
    out = {}
    for prec in ("double", "float"):
        laws = _laws(cfg, bd, prec)
        assert next(iter(laws.values())).ctl.real == prec
        out[prec] = simrun.run_flight(cfg, "helix", "mpc", laws=laws, seed=0, record=True)
    return cfg, bd, out


def test_float_build_flies_the_helix_within_1mm_of_double(flights):
    _, _, logs = flights
    d, f = logs["double"], logs["float"]
    assert d.samples == f.samples == 10039 and not d.crashed and not f.crashed
    assert abs(_rmse(f) - _rmse(d)) <= 1e-3


def _replay(laws, instances):
    """Solve the recorded instances in order; returns {controller: (n, nu) moves}."""
    out = {}
    for name, x, w, ud, _, _ in instances:
        out.setdefault(name, []).append(laws[name].solve(x, w, ud)[0])
    return {k: np.array(v) for k, v in out.items()}


def per_solve_deviation(cfg, recorded, replayed) -> dict:
    """Worst deviation of u per controller: relative to |u_double|_inf (``rel``, over solves
    with |u| above 1e-3 of the input range) and relative to the input range (``of_range``)."""
    ref = {}
    for name, *_, u, _ in recorded:
        ref.setdefault(name, []).append(u)
    out = {}
    for name, U in ref.items():
        U = np.array(U)
        span = cfg.controllers[name].u_max - cfg.controllers[name].u_min
        dev = np.abs(replayed[name] - U)
        mag = np.abs(U).max(axis=1)
        big = mag >= 1e-3 * span.max()
        out[name] = {"rel": float((dev.max(axis=1)[big] / mag[big]).max()),
                     "of_range": float((dev / span).max()), "solves": len(U)}
    return out


def test_float_build_agrees_per_solve_with_double(flights):
    cfg, bd, logs = flights
    inst = logs["double"].instances
    # altitude, x-y, attitude solves of a 50.19 s flight (10, 20 and 40 Hz)
    assert len(inst) == 502 + 1004 + 2008
    exact = per_solve_deviation(cfg, inst, _replay(_laws(cfg, bd, "double"), inst))
    assert all(v["of_range"] == 0.0 for v in exact.values()), exact
    dev = per_solve_deviation(cfg, inst, _replay(_laws(cfg, bd, "float"), inst))
    print("float vs double per solve:", dev)
    for name, v in dev.items():
        assert v["of_range"] <= 1e-4, (name, v)
        assert v["rel"] <= 1e-3, (name, v)


def test_float_build_agrees_per_solve_with_active_bounds(tmp_path):
    # Given the narrow-bounds config of the C-vs-Python test, flown 0.5 m off the helix, where
    # every loop's QP has active bounds
    cfg = tight_bounds(load(CONFIG))
    cfg = dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, deadline_policy="count"))
    log = simrun.run_flight(cfg, "helix", "mpc", laws=_laws(cfg, tmp_path, "double"), seed=5,
                            duration=10.0, start_offset=(0.5, -0.5, 0.3), record=True)
    assert all(lp["statuses"].get(1, 0) > 0 for lp in log.loops.values() if lp.get("kind") == "control")
    # When its instances are replayed through the float build
    dev = per_solve_deviation(cfg, log.instances, _replay(_laws(cfg, tmp_path, "float"), log.instances))
    # Then the moves agree as on the unconstrained helix
    for name, v in dev.items():
        assert v["of_range"] <= 1e-4, (name, v)
        assert v["rel"] <= 1e-3, (name, v)
