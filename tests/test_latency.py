"""The online latency estimate (firmware_sim/latency.py) against signals whose latency is known:
analytic motion, its exact acceleration for the accelerometer, the position delayed by a set
number of frames for the motion capture, both with the SIL's noise levels."""

import numpy as np
import pytest

from firmware_sim.flight.latency import LatencyEstimator

H = 1.0 / 120.0


def motion(t):
    """Position (x, y) and its exact second derivative: a few sinusoids of 0.3-2 Hz (times 3 in
    run: 6, 3 and 1.5 cm, a vehicle moving about; small lag errors in a near hover the estimate
    leaves alone)."""
    comps = [(0.02, 2 * np.pi * 0.3, 0.0), (0.01, 2 * np.pi * 0.9, 1.0), (0.005, 2 * np.pi * 2.0, 2.0)]
    p = np.zeros((t.size, 2))
    a = np.zeros((t.size, 2))
    for j, (amp, w, ph) in enumerate(comps):
        for ax in range(2):
            arg = w * t + ph + 1.3 * ax
            p[:, ax] += amp * np.sin(arg)
            a[:, ax] -= amp * w * w * np.sin(arg)
    return p, a


def run(lag_frames: int, seconds: float = 15.0, scale: float = 3.0, seed: int = 0, drop=None):
    rng = np.random.default_rng(seed)
    n = int(seconds / H)
    t = np.arange(n) * H
    p, a = motion(t)
    p, a = scale * p, scale * a
    est = LatencyEstimator(H, 1, 30)
    out = []
    for k in range(n):
        acc = a[k] + rng.normal(0, 0.05, 2)
        j = max(k - lag_frames, 0)
        frame = p[j] + rng.normal(0, 0.0005, 2)
        fresh = drop is None or not drop(k)
        out.append(est.step(np.r_[acc, 0.0], np.r_[frame, 1.0], fresh))
    return est, out


@pytest.mark.parametrize("lag", [0, 5, 12, 20])
@pytest.mark.slow
def test_finds_the_latency_of_the_frames(lag):
    est, out = run(lag)
    assert abs(est.fit - lag) < 0.5  # the fit, to half a frame
    if lag >= 12:  # a large error: taken within 8 s (window 10 s, accept 0.5)
        assert est.lag == lag
        assert out[int(8.0 / H)] == lag
    else:  # a small one (or none) at this much motion: the estimate in use stays (start: 1)
        assert est.lag == 1


def test_keeps_its_latency_when_there_is_only_noise():
    est, out = run(12, scale=0.0)
    assert set(out) == {1}


@pytest.mark.slow
def test_a_gap_in_the_frames_does_not_move_it():
    est, out = run(12, seconds=25.0, drop=lambda k: 1200 <= k < 1440)  # 2 s without frames
    assert est.lag == 12
    assert set(out[int(8.0 / H):]) == {12}


def test_bad_samples_are_ignored():
    est = LatencyEstimator(H, 3, 30)
    assert est.step(np.array([np.nan, 0.0, 0.0]), np.array([np.nan, 0.0, 0.0]), True) == 3
    assert np.all(np.isfinite(est.S))


@pytest.mark.slow
def test_the_stack_learns_an_unknown_latency_in_flight():
    """The shipped stack (nominal 5 ms) flown on a plant whose motion capture is 105 ms late:
    the observers' delay becomes the plant's latency, in frames."""
    import dataclasses

    from firmware_sim.harness import fly
    from firmware_sim.run import make_controller, make_laws
    from firmware_sim.scenarios import scenario
    from mpcgen.config import load

    cfg = load("config.toml")
    cfg = dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, deadline_policy="count"))
    assert cfg.sim.estimate_latency
    late = dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, mocap_latency=0.105))
    sc = scenario("helix", cfg.sim, 6.0)
    stack = make_controller(cfg, "mpc", sc, make_laws(cfg, "python"))
    log = fly(late, sc, stack, seed=0)
    assert not log.crashed
    truth = 0.105 * cfg.sim.mocap_rate
    assert abs(stack.latency.fit - truth) < 0.5
    assert stack.latency.lag == round(truth)
    assert stack.observers["xy"].delay == stack.observers["altitude"].delay == round(truth)
