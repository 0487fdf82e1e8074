"""The offset-free observers: design, the generated C against the Python reference, and the
properties that make them worth flying (offset-free tracking, delay compensation, gating).

Independent references: the steady-state covariance by brute-force iteration of the Riccati
recursion; closed loops simulated here step by step on the exact discrete model; the true
state of a simulated plant for the delay compensation.
"""

from __future__ import annotations

import copy
import tomllib
from pathlib import Path

import numpy as np
import pytest

from mpcgen.config import ConfigError, parse
from mpcgen.laws import python_laws
from mpcgen.observer import BAD_INPUT, CORRECTED, GATED, PREDICTED, observer_designs, steady_state_by_iteration
from mpcgen.runtime import c_laws

ROOT = Path(__file__).resolve().parent.parent


def _shipped() -> dict:
    return tomllib.loads((ROOT / "config.toml").read_text())


def _double_integrator(disturbance="input", delay=0.0, derivative=False, rate=50.0) -> dict:
    """A continuous double integrator (position measured), MPC at 10 Hz, observer at ``rate``."""
    obs = {"disturbance": disturbance, "rate": rate, "delay": delay,
           "process_noise": [1e-8, 1e-4, 1e-4] + ([1e-4] if derivative else []),
           "measurement_noise": [1e-6] + ([1e-3] if derivative else [])}
    if derivative:
        obs["derivative_of"] = [1]
    return {"name": "di", "controllers": {"di": {
        "model": {"A": [[0.0, 1.0], [0.0, 0.0]], "B": [[0.0], [1.0]], "C": [[1.0, 0.0]]},
        "Ts": 0.1, "N": 20, "Q": [10.0], "R": [0.1], "u_min": [-100.0], "u_max": [100.0],
        "law": "qp", "observer": obs}}}


@pytest.fixture(scope="module")
def shipped_laws(tmp_path_factory):
    cfg = parse(_shipped(), name="config")
    return cfg, python_laws(cfg), c_laws(cfg, tmp_path_factory.mktemp("obs_c"))


def _doubling(d, iters: int = 80) -> np.ndarray:
    """The filter Riccati equation's solution by the structure-preserving doubling algorithm
    (quadratic convergence; no Schur decomposition, unlike scipy's solver)."""
    A = d.Ao.T.copy()
    G = d.Cm.T @ np.linalg.solve(d.V, d.Cm)
    H = d.W.copy()
    n = A.shape[0]
    for _ in range(iters):
        Wi = np.linalg.inv(np.eye(n) + G @ H)
        A, G, H = A @ Wi @ A, G + A @ Wi @ G @ A.T, H + A.T @ H @ Wi @ A
    return 0.5 * (H + H.T)


def test_gain_matches_independent_riccati_solutions():
    """Given the shipped observers, the DARE's prior covariance equals the doubling
    algorithm's (relative 1e-9), and for the altitude observer the plain Riccati recursion
    iterated from P = W (brute force) too."""
    cfg = parse(_shipped(), name="config")
    for name, d in observer_designs(cfg).items():
        P = _doubling(d)
        if name == "altitude":  # its slowest mode (the bias) converges within 1e5 steps
            Pb = steady_state_by_iteration(d, steps=100000, tol=0.0)
            assert np.abs(Pb - d.P_prior).max() <= 1e-9 * np.abs(d.P_prior).max(), name
        assert np.abs(P - d.P_prior).max() <= 1e-9 * np.abs(d.P_prior).max(), name
        # and the gain is the Kalman gain of that covariance
        S = d.Cm @ P @ d.Cm.T + d.V
        L = np.linalg.solve(S, d.Cm @ P).T
        assert np.abs(L - d.L).max() <= 1e-7 * np.abs(d.L).max(), name


@pytest.mark.slow
def test_c_observer_equals_python_per_step(shipped_laws):
    """Given random measurement sequences with missed frames, 1 m glitches and NaN frames,
    when the C and the Python observer take the same sequence, then their statuses agree and
    their estimates and covariances agree to 1e-12 (relative) at every step."""
    cfg, pl, cl = shipped_laws
    rng = np.random.default_rng(7)
    for name in ("altitude", "xy", "attitude"):
        spec = cfg.controllers[name]
        po, co = pl[name].observer, cl[name].observer
        x0 = rng.normal(size=spec.nx_model)
        po.reset(x0)
        co.reset(x0)
        if name == "xy":  # a run-time delay, as the stack sets from the known latency
            assert po.set_delay(13) == co.set_delay(13) == CORRECTED
            assert co.set_delay(10**6) == BAD_INPUT
        seen = set()
        for k in range(3000):
            y = 0.01 * rng.normal(size=po.d.nm)
            if rng.random() < 0.01:
                y[0] += 1.0
            if rng.random() < 0.005:
                y[-1] = np.nan
            fresh = rng.random() > 0.1
            u = spec.u_ref + 0.05 * rng.normal(size=spec.nu)
            s_p, s_c = po.update(y, fresh, u), co.update(y, fresh, u)
            assert s_p == s_c, (name, k)
            seen.add(s_p)
            assert np.abs(co.x - po.x).max() <= 1e-12 * (1 + np.abs(po.x).max()), (name, k)
            assert np.abs(co.P - po.P).max() <= 1e-12 * np.abs(po.P).max(), (name, k)
            assert np.allclose(co.ystd, po.ystd, rtol=1e-12, atol=0)
        assert {CORRECTED, PREDICTED, GATED, BAD_INPUT} <= seen, (name, seen)
        xc, udc = co.mpc_input(spec.u_ref)
        xp, udp = po.mpc_input(spec.u_ref)
        assert np.allclose(xc, xp, rtol=1e-12, atol=1e-15) and np.allclose(udc, udp, rtol=1e-12)


def test_bad_measurement_leaves_the_c_workspace_untouched(shipped_laws):
    """Given a running C observer, when a frame with NaN, Inf or an absurd value arrives (or
    a NaN input), then the status is BAD_INPUT and the estimate and covariance are unchanged."""
    cfg, _, cl = shipped_laws
    co = cl["xy"].observer
    co.reset(np.zeros(4))
    for _ in range(5):
        co.update(np.zeros(4), True, np.zeros(2))
    x, P = co.x.copy(), co.P.copy()
    for y, u in ((np.array([np.nan, 0, 0, 0]), np.zeros(2)), (np.array([0, np.inf, 0, 0]), np.zeros(2)),
                 (np.array([0, 0, 1e9, 0]), np.zeros(2)), (np.zeros(4), np.array([np.nan, 0]))):
        assert co.update(y, True, u) == BAD_INPUT
        assert np.array_equal(co.x, x) and np.array_equal(co.P, P)


def test_glitch_is_gated_and_gap_widens_the_gate(shipped_laws):
    """Given a converged x-y observer at hover, a single 1 m jump of x is rejected (GATED),
    while after 2 s of missed frames the covariance has grown enough to take a frame 5 cm off."""
    cfg, pl, _ = shipped_laws
    po = pl["xy"].observer
    po.reset(np.zeros(4))
    for _ in range(240):
        po.update(np.zeros(4), True, np.zeros(2))
    assert po.update(np.array([1.0, 0, 0, 0]), True, np.zeros(2)) == GATED
    assert po.healthy
    for _ in range(240):
        assert po.update(np.zeros(4), False, np.zeros(2)) == PREDICTED
    assert not po.healthy  # 2 s without position: the std has passed max_std
    assert po.update(np.array([0.05, 0, 0, 0]), True, np.zeros(2)) == CORRECTED


def _first_order() -> dict:
    """A stable first-order lag (an output bias is detectable on it, unlike on an integrator)."""
    raw = _double_integrator("output")
    c = raw["controllers"]["di"]
    c["model"] = {"A": [[-1.0]], "B": [[1.0]], "C": [[1.0]]}
    c["observer"]["process_noise"] = [1e-4, 1e-4]
    return raw


@pytest.mark.parametrize("disturbance", ["input", "output"])
@pytest.mark.slow
def test_constant_disturbance_leaves_no_steady_state_error(disturbance):
    """Given a double integrator with a constant input load (input model), or a first-order
    lag with a constant output bias (output model), MPC at 10 Hz and the observer at 50 Hz on
    exact measurements, when the closed loop settles on a constant reference, then the true
    output equals the reference to 1e-9. (On the stable lag the reference is its operating
    point: away from it, u_ref itself must be the reference's steady-state input.)"""
    raw = _double_integrator("input") if disturbance == "input" else _first_order()
    cfg = parse(raw, name="di")
    spec = cfg.controllers["di"]
    law = python_laws(cfg)["di"]
    ob = law.observer
    d = ob.d
    steps = round(spec.Ts / d.h)
    # the true plant at the observer's rate: the model's states only
    n = spec.nx_model
    A, B, c = d.Ao[:n, :n], d.Bo[:n], d.co[:n]
    x = np.array([0.3, 0.0])[:n]
    load, bias = (0.7, 0.0) if disturbance == "input" else (0.0, 0.25)
    w = np.full(spec.N, 1.0 if disturbance == "input" else 0.0)
    ob.reset(np.zeros(n))
    u = np.zeros(1)
    for _ in range(1500):
        xm, ud = ob.mpc_input(spec.u_ref)
        u, st = law.solve(xm, w, ud)
        assert st >= 0
        for _ in range(steps):
            x = A @ x + B @ (u + load) + c
            ob.update(np.array([x[0] + bias]), True, u)
    y = x[0] + bias  # the output the bias model describes
    assert abs(y - w[0]) <= 1e-9, x
    assert abs(ob.x[n] - (load if disturbance == "input" else bias)) <= 1e-8


def test_delay_is_compensated():
    """Given exact measurements (position and acceleration) that arrive 0.2 s late (10
    observer steps), the current estimate equals the true current state of the plant (not the
    delayed one) to 1e-9 once converged, while the plant moves under a varying input."""
    cfg = parse(_double_integrator(delay=0.2, derivative=True), name="di")
    ob = python_laws(cfg)["di"].observer
    d = ob.d
    nd = d.delay_steps
    assert nd == 10
    A, B, c = d.Ao[:2, :2], d.Bo[:2], d.co[:2]
    rng = np.random.default_rng(3)
    X = [np.array([0.2, -0.1])]  # X[k]: true state at step k
    U = []  # U[k]: input applied over [k, k+1]
    ob.reset(np.zeros(2))
    for k in range(1, 3000):
        U.append(np.array([np.sin(0.01 * k) + 0.1 * rng.normal()]))
        X.append(A @ X[-1] + B @ U[-1] + c)
        fresh = k - nd - 1 >= 0
        # position at step k - nd, and the acceleration then (the input of the step before)
        y = np.array([X[k - nd][0], U[k - nd - 1][0]]) if fresh else np.zeros(2)
        ob.update(y, fresh, U[-1])
    assert np.abs(ob.x[:2] - X[-1]).max() <= 1e-9 * (1 + np.abs(X[-1]).max()), (ob.x, X[-1])
    # and the filter state itself is the delayed one
    assert np.abs(ob.xd[:2] - X[-1 - nd]).max() <= 1e-9 * (1 + np.abs(X[-1]).max())


def test_output_bias_on_an_integrator_is_refused():
    """Given an output bias on a double integrator (indistinguishable from a position offset),
    the observer design refuses it in one line naming the controller."""
    cfg = parse(_double_integrator("output"), name="di")
    with pytest.raises(ConfigError, match=r"controllers\.di\.observer.*detectable"):
        observer_designs(cfg)


def test_undetectable_disturbance_model_is_refused():
    """Given two input disturbances on a one-output model (more disturbances than
    measurements), the config check refuses it in one line naming the controller."""
    raw = _double_integrator()
    c = raw["controllers"]["di"]
    c["model"]["B"] = [[0.0, 0.0], [1.0, 1.0]]
    for k in ("u_min", "u_max"):
        c[k] = c[k] * 2
    c["R"] = [0.1, 0.1]
    c["observer"]["process_noise"] = [1e-8, 1e-4, 1e-4, 1e-4]
    cfg = parse(raw, name="di")
    with pytest.raises(ConfigError, match=r"controllers\.di\.observer.*detectable"):
        observer_designs(cfg)


def test_observer_config_errors():
    """Bad observer keys are one-line config errors naming the key."""
    for key, value, pat in (("disturbance", "state", "disturbance"), ("gate", -1.0, "gate"),
                            ("derivative_of", [5], "derivative_of"), ("delay", 2.0, "delay"),
                            ("process_noise", [1.0], "process_noise"), ("bogus", 1, "bogus"),
                            ("initial_std", [1.0], r"initial_std.*3 standard"),
                            ("initial_std", [0.0, -1.0, 0.0], "initial_std"),
                            ("initial_std", [0.0, "a", 0.0], r"initial_std\[1\]")):
        raw = copy.deepcopy(_double_integrator())
        raw["controllers"]["di"]["observer"][key] = value
        with pytest.raises(ConfigError, match=pat):
            parse(raw, name="di")


def test_initial_uncertainty_runs_the_full_filter_from_it():
    """Given observer.initial_std on the load of a double integrator, the observer starts at
    P_post + diag(std^2) off its steady state, and its first corrections equal a Kalman filter
    written out here (predict, gain, Joseph update) from that covariance; it returns to the
    steady-state filter once its covariance is back near P_post."""
    raw = copy.deepcopy(_double_integrator())
    raw["controllers"]["di"]["observer"]["initial_std"] = [0.0, 0.0, 3.0]
    cfg = parse(raw, name="di")
    d = observer_designs(cfg)["di"]
    ob = python_laws(cfg)["di"].observer
    ob.reset(np.zeros(2))
    assert not ob.steady
    P = d.P_post + np.diag([0.0, 0.0, 9.0])
    assert np.allclose(ob.P, P, rtol=1e-15, atol=0)
    s = np.zeros(3)
    rng = np.random.default_rng(3)
    for k in range(5):
        y, u = 1e-3 * rng.normal(size=1), rng.normal(size=1)  # within the gate
        ob.update(y, True, u)
        s = d.Ao @ s + d.Bo @ u + d.co
        P = d.Ao @ P @ d.Ao.T + d.W
        S = d.Cm @ P @ d.Cm.T + d.V
        K = P @ d.Cm.T @ np.linalg.inv(S)
        s = s + K @ (y - d.Cm @ s - d.Dm @ u - d.em)
        IKC = np.eye(3) - K @ d.Cm
        P = IKC @ P @ IKC.T + K @ d.V @ K.T
        assert np.allclose(ob.x, s, rtol=1e-10, atol=1e-12), k
        assert np.allclose(ob.P, P, rtol=1e-10, atol=1e-15), k
    for _ in range(5000):
        ob.update(np.zeros(1), True, np.zeros(1))
    assert ob.steady and np.array_equal(ob.P, d.P_post)
