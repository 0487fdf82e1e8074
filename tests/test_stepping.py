"""The stepping entry point: the cascade flown from a simulator loop that is not the harness's.

- the SIL's own plant and sensors, stepped one physics tick at a time by the test, calling
  ``FlightStack.step`` at every tick (the stack picks the loops that are due), fly the
  harness's flight to 1e-9;
- the example of docs/stepping.md (a rigid body of its own at 1 kHz, Euler) runs as shown and
  tracks the helix;
- the schedule at a step that is not the base tick, the named measurements, the mixer against
  the plant's thrust law.
"""

import dataclasses
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

import mpcgen
from firmware_sim import FlightStack, Measurements, mix, pwm
from firmware_sim.flight.stepping import Loop, Stepper
from firmware_sim.harness import fly
from firmware_sim.run import make_laws
from firmware_sim.scenarios import LOG_DT, scenario
from firmware_sim.world.plant import Plant
from firmware_sim.world.sensors import Sensors
from mpcgen.config import load

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / "config.toml"
AXES = ("x", "y", "z", "vx", "vy", "vz", "phi", "theta", "psi", "p", "q", "r")


def _cfg():
    """The shipped config, commands on time, no battery compensation (so that the voltage,
    which the test's loop samples at every tick and the harness only when a loop runs, does
    not reach the PWM)."""
    cfg = load(CONFIG)
    sim = dataclasses.replace(cfg.sim, deadline_policy="count", battery_compensation=False)
    return dataclasses.replace(cfg, sim=sim)


def own_loop(cfg, sc, stack):
    """Fly ``stack`` on the SIL's plant and sensors (noise off) from a loop of this test:
    one physics tick per iteration, the IMU sampled at every tick, ``step`` called at every
    tick, a mocap frame every ``1/mocap_rate`` of the state ``mocap_latency`` earlier."""
    sim = cfg.sim
    dt = sim.physics_dt
    n = int(round(sc.duration / dt))
    plant = Plant.from_config(cfg)
    plant.x = plant.hover_state(sc.position(0.0), soc=sim.battery_soc0)
    sensors = Sensors(sim, np.random.default_rng(0), noise=False)
    sensors.reset(plant.x, plant.battery()[1])
    stack.reset(sensors.measurements())
    every, lat = int(round(1 / (sim.mocap_rate * dt))), int(round(sim.mocap_latency / dt))
    X, U = [plant.x.copy()], []
    for k in range(n):
        sensors.imu(plant.x, plant.specific_force(plant.x))
        sensors.battery(plant.battery()[1], k)
        u = stack.step(k * dt, sensors.measurements())
        U.append(u)
        X.append(plant.run(pwm(u, cfg.vehicle, sim, sensors.voltage), np.zeros((1, 3)))[0])
        if (k + 1) % every == 0:
            sensors.mocap(X[max(k + 1 - lat, 0)])
    return np.array(X), np.array(U + [U[-1]])


@pytest.mark.slow
def test_a_loop_of_its_own_flies_the_harness_flight():
    # Given the cascade (Python reference laws, observers on) on 2 s of the helix
    cfg = _cfg()
    sc = scenario("helix", cfg.sim, duration=2.0)
    log = fly(cfg, sc, FlightStack(cfg, make_laws(cfg, "python"), sc), noise=False)
    # When a loop that is not the harness's flies it through step() at every physics tick,
    # on the laws of the public API
    X, U = own_loop(cfg, sc, FlightStack(cfg, mpcgen.compile(cfg, backend="python"), sc))
    # Then states and commands are the harness's, sample for sample
    idx = np.arange(0, len(X), int(round(LOG_DT / cfg.sim.physics_dt)))
    assert len(idx) == log.samples
    for i, a in enumerate(AXES):
        assert np.abs(X[idx, i] - log.columns[a]).max() <= 1e-9, a
    for i in range(4):
        assert np.abs(U[idx, i] - log.columns[f"U{i + 1}"]).max() <= 1e-9, i
    # and the flight is a flight: the drone left its start and follows the helix
    assert np.ptp(log.columns["x"]) > 0.5
    assert np.abs(X[-1, 0:3] - sc.position(sc.duration)).max() < 0.1


@pytest.mark.slow
def test_the_documented_example_runs_and_tracks(tmp_path, monkeypatch, capsys):
    # Given the example of docs/stepping.md, run as shown (the compiled C laws) next to a copy
    # of the shipped config
    code = re.search(r"```python\n(.*?)```", (ROOT / "docs" / "stepping.md").read_text(), re.S)
    shutil.copy(CONFIG, tmp_path / "config.toml")
    monkeypatch.chdir(tmp_path)
    exec(compile(code.group(1), "docs/stepping.md", "exec"), {"__name__": "example"})
    # Then its simulator, not the harness's, tracks the helix within a few centimetres
    out = capsys.readouterr().out
    rmse = float(re.search(r"3-D RMSE ([0-9.]+) m", out).group(1))
    assert 0.0 < rmse < 0.06, out


class Recorder(Stepper):
    """Two loops (periods 15 and 40 base ticks) that record the times they ran at."""

    def __init__(self, cfg):
        self.ran = {"fast": [], "slow": []}
        self.loops = [Loop(n, p, lambda k, t, n=n: (self.ran[n].append(t), 0, None),
                           lambda out: None) for n, p in (("slow", 40), ("fast", 15))]
        self._schedule(cfg)

    def reset(self, meas):
        self._start(meas)

    def command(self):
        return np.zeros(4)


def test_loops_run_at_the_first_step_after_each_release():
    cfg = _cfg()
    rec = Recorder(cfg)
    meas = Measurements(position=[0, 0, 1], yaw=0.0, frame=0, velocity=[0, 0, 0],
                        attitude=[0, 0], rates=[0, 0, 0])
    rec.reset(meas)
    h, dt = 1e-3, cfg.sim.physics_dt
    steps = [k * h for k in range(1000)]
    for t in steps:
        rec.step(t, meas)
    for name, period in (("slow", 40), ("fast", 15)):
        releases = [r * period * dt for r in range(int(1.0 / (period * dt)) + 1)]
        expected = sorted({min(t for t in steps if t >= r - 1e-12) for r in releases if r <= steps[-1]})
        assert rec.ran[name] == pytest.approx(expected, abs=1e-15), name


def test_measurements_are_named_and_checked():
    m = Measurements(position=(1, 2, 3), yaw=0.5, frame=7, velocity=np.zeros(3),
                     attitude=[0.1, -0.1], rates=[0, 0, 1], specific_force=[0, 0, 9.81])
    assert m.position.dtype == float and m.frame == 7 and m.specific_force[2] == 9.81
    with pytest.raises(ValueError, match="attitude"):
        Measurements(position=(1, 2, 3), yaw=0.0, frame=0, velocity=np.zeros(3),
                     attitude=[0.0, 0.0, 0.0], rates=[0, 0, 0])


def test_the_mixer_gives_the_thrusts_the_plant_makes_of_its_pwm():
    cfg = load(CONFIG)
    v = cfg.vehicle
    plant = Plant.from_config(cfg)
    # hover: each rotor carries a quarter of the weight
    assert mix([v.mass * v.g, 0, 0, 0], v) == pytest.approx(np.full(4, v.mass * v.g / 4), rel=1e-12)
    # any command inside the limits: the plant's steady-state thrusts at the PWM map's voltage
    rng = np.random.default_rng(1)
    for _ in range(20):
        U = np.array([rng.uniform(10, 16), *rng.uniform(-0.1, 0.1, 2), rng.uniform(-0.005, 0.005)])
        duty = pwm(U, v, cfg.sim, v.pwm_map_voltage)
        assert np.all((duty > 0) & (duty < 1))
        assert mix(U, v) == pytest.approx(plant.thrust_command(duty, v.pwm_map_voltage), rel=1e-12)
        # and the body's thrust and torques come back through the plant's own mixer matrix
        assert plant.params.mixer @ mix(U, v) == pytest.approx(U, rel=1e-9, abs=1e-12)


def test_step_refuses_a_time_that_is_not_finite_or_goes_back():
    """NaN, inf and backwards times are refused by name and nothing runs; a later time still
    steps."""
    import math

    from firmware_sim.flight.stack import FlightStack
    from firmware_sim.flight.stepping import Measurements
    from firmware_sim.scenarios import scenario
    from mpcgen.config import load
    from mpcgen.laws import python_laws

    cfg = load("config.toml")
    stack = FlightStack(cfg, python_laws(cfg), scenario("helix", cfg.sim, 2.0))
    m = Measurements(position=[0, 1, 1], yaw=0.0, frame=0, velocity=[0, 0, 0], attitude=[0, 0],
                     rates=[0, 0, 0], specific_force=[0, 0, 9.81])
    stack.reset(m)
    U = stack.step(0.1, m)
    solves = sum(sum(lp.statuses.values()) for lp in stack.loops)
    for bad in (math.nan, math.inf, 0.05):
        with pytest.raises(ValueError, match="t = "):
            stack.step(bad, m)
    assert sum(sum(lp.statuses.values()) for lp in stack.loops) == solves
    assert np.array_equal(stack.command(), U)
    stack.step(0.2, m)
