"""An observer that knows when it is lost: ``healthy()`` implies a finite estimate
and a finite, positive-definite covariance, in the generated C and in the Python reference.

The review's cases re-run (an unstable plant after a 25 s gap, an extreme ``initial_std``, a
non-finite x0), then a fuzz over unstable plants x noise levels x gaps x initial states. The
independent checks: the covariance's eigenvalues (numpy's symmetric eigensolver, not the
Cholesky factorisations the observers use), and ``np.isfinite`` of the estimate.
"""

from __future__ import annotations

import copy
import tomllib
from pathlib import Path

import numpy as np
import pytest

from mpcgen.config import ConfigError, parse
from mpcgen.laws import python_laws
from mpcgen.observer import BAD_INPUT, CORRECTED, NUMERICAL_ERROR, observer_designs
from mpcgen.runtime import c_laws

ROOT = Path(__file__).resolve().parent.parent
BAD_X0 = (float("nan"), float("inf"), -float("inf"), 1.7976931348623157e308, 1e300, 2e6)


def assert_truthful(ob, where) -> None:
    """healthy => the estimate is finite and P finite and positive definite."""
    if not ob.healthy:
        return
    assert np.all(np.isfinite(ob.x)) and np.all(np.isfinite(ob.xd)), where
    P = ob.P
    assert np.all(np.isfinite(P)) and np.all(np.diag(P) > 0), where
    s = 1.0 / np.sqrt(np.diag(P))  # the correlation matrix: its eigenvalues are accurate to eps
    lam = np.linalg.eigvalsh(s[:, None] * (0.5 * (P + P.T)) * s[None, :])
    assert lam.min() > 0, (where, lam.min())


def step(ob, y, fresh, u) -> int:
    """One observer period as the flight stacks run it: a rejected or failed update is
    predicted through."""
    status = ob.update(y, fresh, u)
    if status < 0:
        ob.update(y, False, u)
    return status


def controller(A, B, C, disturbance="output", process=None, measurement=None, rate=50.0,
               optimize="speed") -> dict:
    A, B, C = (np.atleast_2d(np.asarray(M, float)) for M in (A, B, C))
    obs = {"disturbance": disturbance, "rate": rate, "delay": 0.0}
    if process is not None:
        obs["process_noise"] = list(process)
    if measurement is not None:
        obs["measurement_noise"] = list(measurement)
    nu, ny = B.shape[1], C.shape[0]
    return {"model": {"A": A.tolist(), "B": B.tolist(), "C": C.tolist()}, "Ts": 0.1, "N": 10,
            "Q": [1.0] * ny, "R": [0.1] * nu, "u_min": [-10.0] * nu, "u_max": [10.0] * nu,
            "optimize": optimize, "observer": obs}


def both(cfg, tmp_path):
    """(name, Python observer, C observer) of every controller of ``cfg``."""
    py, cc = python_laws(cfg), c_laws(cfg, tmp_path)
    return [(n, py[n].observer, cc[n].observer) for n in cfg.controllers]


# ------------------------------------------------------------------------------------------
# The review's cases


def test_an_unstable_plant_after_a_25_s_gap_is_reported_lost_not_corrected(tmp_path):
    # review: A = [[0, 1], [2, 0]], output disturbance, size route: after a 25 s gap the first
    # fresh frame returned CORRECTED with P[1][1] = -2.07e18; then healthy() = 1 while every
    # update returned 2 and then -2
    cfg = parse({"name": "u", "controllers": {"u": controller(
        [[0.0, 1.0], [2.0, 0.0]], [[0.0], [1.0]], [[1.0, 0.0]], optimize="size")}})
    for _, *obs in both(cfg, tmp_path):
        for ob in obs:
            ob.reset([0.01, 0.0])
            for k in range(50):
                step(ob, [0.0], True, [0.0])
            assert ob.healthy
            statuses = []
            for k in range(50 * 25):  # 25 s without a frame
                statuses.append(step(ob, [0.0], False, [0.0]))
                assert_truthful(ob, ("gap", k))
            for k in range(200):
                statuses.append(step(ob, [0.0], True, [0.0]))
                assert_truthful(ob, ("after", k))
            assert NUMERICAL_ERROR in statuses  # the estimate left the guard: it said so
            # and it recovers: the measurements (0) bring the estimate back
            assert ob.healthy and np.abs(ob.x[:2]).max() < 1e-3


def test_an_initial_std_the_first_correction_cannot_survive_is_refused():
    # review: initial_std = [0, 0, 1e15, 0] on the altitude observer was accepted; every update
    # returned -2, the estimate stayed at x0, healthy() = 1, the wind flight's z RMSE 0.149 m
    raw = tomllib.loads((ROOT / "config.toml").read_text())
    raw["controllers"]["altitude"]["observer"]["initial_std"] = [0.0, 0.0, 1e15, 0.0]
    with pytest.raises(ConfigError, match="controllers.altitude.observer.initial_std"):
        observer_designs(parse(raw))
    raw["controllers"]["altitude"]["observer"]["initial_std"] = [1e200] * 4  # review: bare inf in the C
    with pytest.raises(ConfigError, match="initial_std"):
        observer_designs(parse(raw))
    raw["controllers"]["altitude"]["observer"]["initial_std"] = [0.0, 0.0, 2.0, 0.0]  # a sound one
    assert observer_designs(parse(raw))["altitude"].init_transient


@pytest.fixture(scope="module")
def shipped(tmp_path_factory):
    cfg = parse(tomllib.loads((ROOT / "config.toml").read_text()))
    return cfg, both(cfg, tmp_path_factory.mktemp("shipped"))


@pytest.mark.parametrize("bad", BAD_X0)
def test_init_refuses_a_non_finite_or_absurd_x0(shipped, bad):
    # review: NAME_observer_init with NaN/Inf/DBL_MAX in x0: every update returned 0 with a NaN
    # estimate and healthy() = 1
    cfg, obs = shipped
    for name, py, cc in obs:
        nxm = cfg.controllers[name].nx_model
        d = observer_designs(cfg)[name]
        for ob in (py, cc):
            x0 = np.zeros(nxm)
            x0[nxm // 2] = bad
            assert ob.reset(x0) == BAD_INPUT
            assert not ob.healthy and np.all(np.abs(ob.x) < 1e-12)  # the zero estimate (its
            # prediction over the buffered hover inputs cancels to rounding)
            y = np.zeros(d.nm)
            assert ob.update(y, True, cfg.controllers[name].u_ref) == CORRECTED
            assert ob.healthy  # a correction ends it
            assert ob.reset(np.zeros(nxm)) == CORRECTED and ob.healthy


def test_a_healthy_observer_is_bit_identical_between_c_and_python(shipped):
    """The nominal path is untouched: C and Python agree to rounding over frames and a gap."""
    cfg, obs = shipped
    rng = np.random.default_rng(7)
    for name, py, cc in obs:
        d = observer_designs(cfg)[name]
        u0 = cfg.controllers[name].u_ref
        assert py.reset() == cc.reset() == CORRECTED
        for k in range(300):
            fresh = not 100 <= k < 160
            y, u = 1e-3 * rng.normal(size=d.nm), u0 + 1e-3 * rng.normal(size=len(u0))
            assert py.update(y, fresh, u) == cc.update(y, fresh, u)
            np.testing.assert_allclose(cc.x, py.x, rtol=1e-9, atol=1e-12)
            assert py.healthy == cc.healthy


# ------------------------------------------------------------------------------------------
# The fuzz: unstable plants x noise levels x gaps x initial states


def fuzz_config(seed: int, count: int) -> dict:
    """``count`` controllers on random plants with unstable modes (real parts up to 3 /s)."""
    rng = np.random.default_rng(seed)
    ctl = {}
    while len(ctl) < count:
        n = int(rng.integers(2, 4))
        A = rng.normal(size=(n, n))
        A += (rng.uniform(0.0, 3.0) - np.linalg.eigvals(A).real.max()) * np.eye(n)
        B, C = rng.normal(size=(n, 1)), np.eye(n)[:1]
        dist = str(rng.choice(["input", "output", "none"]))
        ns = n + (1 if dist != "none" else 0)
        p, m = 10.0 ** rng.uniform(-8, 0), 10.0 ** rng.uniform(-8, 0)
        c = controller(A, B, C, dist, [p] * ns, [m], rate=float(rng.choice([20.0, 50.0, 100.0])),
                       optimize=str(rng.choice(["speed", "size"])))
        try:
            observer_designs(parse({"name": "f", "controllers": {"f": copy.deepcopy(c)}}))
        except ConfigError:
            continue  # not detectable, or no stabilising Riccati solution: refused, fine
        ctl[f"f{len(ctl)}"] = c
    return {"name": "fuzz", "controllers": ctl}


@pytest.mark.slow
def test_healthy_implies_a_finite_estimate_and_a_positive_definite_covariance(tmp_path):
    """8 random unstable plants, each observer through 12 cases drawn from gaps (0, 2, 25,
    100 s) x measurement noise (0, 1e-3, 1, 1e3) x initial states (none, 0.01, non-finite or
    absurd), in C and in Python, checked at every step."""
    cfg = parse(fuzz_config(30, 8))
    rng = np.random.default_rng(31)
    grid = [(g, n, x) for g in (0.0, 2.0, 25.0, 100.0) for n in (0.0, 1e-3, 1.0, 1e3) for x in range(3)]
    count = {"cases": 0, "steps": 0, "healthy": 0, "lost": 0}
    for name, py, cc in both(cfg, tmp_path):
        d = observer_designs(cfg)[name]
        nxm = cfg.controllers[name].nx_model
        for i in rng.choice(len(grid), 12, replace=False):
            gap_s, noise, which = grid[i]
            x0 = (None, np.full(nxm, 0.01), np.full(nxm, rng.choice(BAD_X0)))[which]
            for ob in (py, cc):
                count["cases"] += 1
                ob.reset(x0)
                assert_truthful(ob, (name, "init"))
                gap = range(20, 20 + int(gap_s / d.h))
                for k in range(gap.stop + 60):
                    y = noise * rng.normal(size=d.nm)
                    step(ob, y, k not in gap, [0.0])
                    assert_truthful(ob, (name, gap_s, noise, k))
                    count["steps"] += 1
                    count["healthy"] += ob.healthy
                    count["lost"] += not ob.healthy
    print(count)
    # both outcomes occur: the fuzz reaches the lost states it is about
    assert count["healthy"] > 0 and count["lost"] > 0, count
