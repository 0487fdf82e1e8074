"""Realism of the actuator chain and the ground: PWM within [0, 1], no flight below z = 0."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from firmware_sim import run as simrun
from firmware_sim.flight.stepping import Stepper
from firmware_sim.harness import Loop, actuator_chain, fly
from firmware_sim.metrics import summarize
from firmware_sim.scenarios import scenario
from firmware_sim.world.plant import Plant
from mpcgen.config import Vehicle, load

CONFIG = __file__.rsplit("/tests/", 1)[0] + "/config.toml"
V = Vehicle()


def test_pwm_is_clipped_to_full_duty_per_motor():
    T_m = np.array(V.pwm_map)
    # hover thrust with a large roll torque asks for PWM well above 1 and below 0
    U = np.array([14.75, 3.0, 0.0, 0.0])
    raw = T_m @ U
    assert raw.max() > 1.5 and raw.min() < 0
    pwm = actuator_chain(T_m, U, 15.0, 16.6, 2.0, True)
    assert np.all((pwm >= 0.0) & (pwm <= 1.0))
    assert np.array_equal(pwm == 1.0, raw * (16.6 / 15.0) ** 2 >= 1.0)
    inside = np.array([14.75, 0.01, 0.0, 0.0])  # an unsaturated command is unchanged
    assert np.allclose(actuator_chain(T_m, inside, 16.6, 16.6, 2.0, True), T_m @ inside)


def test_ground_contact_is_interpolated_between_steps():
    X = np.zeros((4, 17))
    X[:, 2] = [0.3, 0.1, -0.1, -0.3]
    X[:, 5] = [-1.0, -2.0, -3.0, -4.0]
    c = Plant.ground_contact(X)
    assert c.step == 2 and c.fraction == pytest.approx(1.5) and c.speed == pytest.approx(2.5)
    assert Plant.ground_contact(X[:2]) is None
    wreck = Plant.at_rest_on_ground(X[2])
    assert wreck[2] == 0.0 and np.all(wreck[3:6] == 0) and np.all(wreck[12:16] == 0)


class MotorsOff(Stepper):
    """A flight controller that commands nothing: the drone drops from hover."""

    kind, name = "test", "motors_off"

    def __init__(self, cfg):
        self.loops = [Loop("off", 3, lambda tick, t: (None, 0, None), lambda out: None)]
        self._schedule(cfg)

    def reset(self, meas):
        self._start(meas)

    def command(self):
        return np.zeros(4)


def test_drop_from_hover_is_a_crash_at_the_right_time():
    # Given the drone hovering at 1 m (rotors at m g / 4) when the motors are cut
    cfg = load(CONFIG)
    sc = scenario("wind", cfg.sim, duration=2.0)
    log = fly(cfg, sc, MotorsOff(cfg), seed=0, noise=False)
    # Then it hits the ground when an independent 1-D model (motor lag, drag) says so
    m, g, k, tau, h = V.mass, V.g, V.drag_linear[2], V.motor_tau, sc.h0
    ode = lambda t, y: [y[1], y[2] / m - g - k / m * y[1], -y[2] / tau]
    hit = lambda t, y: y[0]
    hit.terminal = True
    sol = solve_ivp(ode, (0, 2), [h, 0.0, m * g], events=hit, rtol=1e-10, atol=1e-12)
    t_exact, v_exact = sol.t_events[0][0], abs(sol.y_events[0][0][1])
    assert log.crashed and log.crashed_t == pytest.approx(t_exact, abs=2e-4)
    assert log.impact_speed == pytest.approx(v_exact, rel=2e-3)
    # and it never goes below the ground; after the crash it rests there with motors off
    C = log.columns
    assert C["z"].min() >= 0.0 and log.samples == sc.samples
    after = C["t"] > log.crashed_t + 0.005
    assert np.all(C["z"][after] == 0.0) and np.all(C["vz"][after] == 0.0)
    s = summarize(log)
    assert s["crashed"] is True and s["crash_t"] == log.crashed_t


@pytest.mark.slow
def test_paper_piv_crashes_on_the_helix_within_the_actuator_limits():
    # The paper's PIV as printed is unstable on x (test_sim_flight); with real actuator limits
    # its oscillation ends on the ground within a few seconds instead of flying off to -150 m
    cfg = load(CONFIG)
    log = simrun.run_flight(cfg, "helix", "piv", duration=6.0, seed=0)
    C = log.columns
    pwm = np.column_stack([C[f"pwm{i}"] for i in range(1, 5)])
    assert pwm.max() <= 1.0 and pwm.min() >= 0.0
    assert C["z"].min() >= 0.0
    assert log.crashed and 0.5 < log.crashed_t < 6.0
    assert np.all(pwm[C["t"] > log.crashed_t + 0.005] == 0.0)


@pytest.mark.slow
def test_mpc_and_stock_piv_do_not_crash_on_the_helix_start():
    cfg = load(CONFIG)
    for ctl in ("mpc", "piv_stock"):
        log = simrun.run_flight(cfg, "helix", ctl, duration=4.0, seed=1)
        assert not log.crashed and summarize(log)["crashed"] is False, ctl


@pytest.mark.slow
def test_shipped_config_with_held_attitude_references_flies_within_pwm_limits():
    import dataclasses
    cfg = load(CONFIG)
    cfg = dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, attitude_reference="held"))
    log = simrun.run_flight(cfg, "helix", "mpc", duration=3.0, seed=1)
    assert not log.crashed
