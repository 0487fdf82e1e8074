"""The generated flight software (NAME_flight.c) against its reference, the Python FlightStack.

Both stacks fly the same SIL (plant, sensors, noise seed) around the same compiled MPCs and
observers; everything else that decides a command (schedule, observer feeds, latency
estimator, governor, feed-forward, tilt compensation, PWM chain) is written twice, in C from
templates/flight.c and in Python in firmware_sim/flight/. Per-tick commands must agree to
1e-9 relative and positions to 1e-9 m over whole flights, faults and unknown latencies.
"""

from __future__ import annotations

import dataclasses
import shutil
import subprocess
import warnings

import numpy as np
import pytest

from firmware_sim.campaign.laws import flight_laws
from firmware_sim.campaign.spec import make_spec
from firmware_sim.faults import FAULTS, fly_fault
from firmware_sim.run import flight_module, run_flight
from mpcgen.config import load

COMMANDS = ("U1", "U2", "U3", "U4", "pwm1", "pwm2", "pwm3", "pwm4")


@pytest.fixture(scope="module")
def cfg():
    return load("config.toml")


@pytest.fixture(scope="module")
def module(cfg, tmp_path_factory):
    return flight_module(cfg, tmp_path_factory.mktemp("flight_c"))


def agreement(a, b) -> tuple[float, float]:
    """Worst relative command difference and worst position difference (m) of two logs."""
    du = max(float(np.max(np.abs(a.columns[c] - b.columns[c]) / (1.0 + np.abs(a.columns[c]))))
             for c in COMMANDS)
    dp = max(float(np.max(np.abs(a.columns[c] - b.columns[c]))) for c in "xyz")
    return du, dp


def fly_both(cfg, module, scenario, duration, seed=0):
    laws = {n: law for n, law in flight_laws(cfg, "c").items()}
    a = run_flight(cfg, scenario, "mpc", laws=laws, seed=seed, duration=duration)
    b = run_flight(cfg, scenario, "mpc", seed=seed, duration=duration, stack="c", module=module)
    return a, b


@pytest.mark.parametrize("scenario", ["helix", pytest.param("lemniscate", marks=pytest.mark.slow),
                                      pytest.param("wind", marks=pytest.mark.slow)])
def test_scenario_commands_agree(cfg, module, scenario):
    a, b = fly_both(cfg, module, scenario, 6.0)
    du, dp = agreement(a, b)
    assert du < 1e-9 and dp < 1e-9, (du, dp)
    for name, lp in a.loops.items():  # the same solves, statuses and misses in every loop
        assert b.loops[name]["statuses"] == lp["statuses"], name
        assert b.loops[name]["deadline_misses"] == lp["deadline_misses"], name


def test_a_cascade_without_observers_agrees(tmp_path):
    """configs/paper_table4.toml: Table 4 literally, state feedback from the filtered-difference
    velocity, no observer, no latency estimate: the flight C's other branch."""
    t4 = load("configs/paper_table4.toml")
    assert all(s.observer is None for s in t4.controllers.values())
    a, b = fly_both(t4, flight_module(t4, tmp_path), "helix", 4.0)
    du, dp = agreement(a, b)
    assert du < 1e-9 and dp < 1e-9, (du, dp)


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["helix", "lemniscate", "wind"])
def test_whole_flights_agree(cfg, module, scenario):
    a, b = fly_both(cfg, module, scenario, None, seed=1)
    du, dp = agreement(a, b)
    assert du < 1e-9 and dp < 1e-9, (du, dp)


@pytest.mark.slow
@pytest.mark.parametrize("fault", ["skip_3", "mocap_loss_2", "delay_100", "mocap_nan",
                                   "mocap_glitch", "imu_bias"])
def test_faults_agree(cfg, tmp_path_factory, fault):
    laws = flight_laws(cfg, "c")
    a, inj, _ = fly_fault(cfg, FAULTS[fault], laws, seed=3)
    b, _, stack = fly_fault(cfg, FAULTS[fault], None, seed=3, stack="c",
                            build_dir=tmp_path_factory.mktemp("faults"))
    du, dp = agreement(a, b)
    assert du < 1e-9 and dp < 1e-9, (du, dp)
    assert {k: v["statuses"] for k, v in a.loops.items()} == \
        {k: v["statuses"] for k, v in b.loops.items()}
    if fault == "skip_3":  # the skipped solves happened in the C, as in the reference
        assert sum(v["statuses"].get(99, 0) for v in b.loops.values()) == 9
    if fault == "mocap_loss_2":  # the governor held through the loss
        assert stack.ws.holds >= 1


@pytest.mark.slow
@pytest.mark.parametrize("policy", ["late", "hold"])
def test_late_commands_alike(cfg, tmp_path, policy):
    """A slow target (5.5 ms a solve and 3 ms per QP iteration against budgets of 5-20 ms):
    the same solves miss
    their deadline in both stacks, and their commands apply late (or are dropped) alike."""
    slow = dataclasses.replace(
        cfg, target=dataclasses.replace(cfg.target, solve_base_us=5500.0, iteration_us=3000.0),
        sim=dataclasses.replace(cfg.sim, deadline_policy=policy))
    a = run_flight(slow, "helix", "mpc", laws=flight_laws(slow, "c"), duration=3.0)
    b = run_flight(slow, "helix", "mpc", duration=3.0, stack="c", build_dir=tmp_path)
    du, dp = agreement(a, b)
    assert du < 1e-9 and dp < 1e-9, (du, dp)
    misses = {n: lp["deadline_misses"] for n, lp in a.loops.items()}
    assert sum(misses.values()) > 10, misses
    assert misses == {n: lp["deadline_misses"] for n, lp in b.loops.items()}
    assert {n: lp["dropped"] for n, lp in a.loops.items()} == \
        {n: lp["dropped"] for n, lp in b.loops.items()}


@pytest.mark.slow
def test_unknown_latency_is_learnt_alike(cfg, module):
    """A campaign flight whose motion capture is 80 ms late, unknown to the stack: both
    stacks learn the same latency and fly the same commands."""
    spec = make_spec("config.toml", vary="latency=0.08..0.08s", duration=12.0)
    pcfg = dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, mocap_latency=0.08))
    from firmware_sim.campaign.spec import flight_scenario
    from firmware_sim.harness import fly
    from firmware_sim.run import make_controller

    sc = flight_scenario(spec, cfg, {"latency": 0.08})
    py = make_controller(cfg, "mpc", sc, flight_laws(cfg, "c"))
    c = make_controller(cfg, "mpc", sc, stack="c", module=module)
    a, b = fly(pcfg, sc, py, seed=5), fly(pcfg, sc, c, seed=5)
    du, dp = agreement(a, b)
    assert du < 1e-9 and dp < 1e-9, (du, dp)
    assert py.latency.lag == c.ws.lat_lag
    assert c.ws.lat_lag >= 5  # 80 ms is 9.6 frames at 120 Hz: the estimate moved


def test_a_step_back_in_time_is_refused(cfg, module):
    from firmware_sim.flight.c_stack import CFlightStack
    from firmware_sim.flight.stepping import Measurements
    from firmware_sim.scenarios import scenario as make_scenario

    stack = CFlightStack(cfg, module, make_scenario("helix", cfg.sim, 2.0))
    m = Measurements(position=[0, 0, 1], yaw=0.0, frame=0, velocity=[0, 0, 0],
                     attitude=[0, 0], rates=[0, 0, 0], specific_force=[0, 0, 9.81], voltage=16.0)
    stack.reset(m)
    U = stack.step(0.05, m)
    with pytest.raises(ValueError, match="before the last step"):
        stack.step(0.01, m)
    assert np.array_equal(stack.command(), U)  # the refused step changed nothing


@pytest.mark.slow
def test_float_build_flies_within_ten_percent(cfg, tmp_path):
    from mpcgen.runtime import compile_config

    mod = compile_config(cfg, tmp_path, precision="float")
    rm = {}
    for prec, m in (("double", None), ("float", mod)):
        kw = {"module": m} if m is not None else {}
        log = run_flight(cfg, "helix", "mpc", duration=8.0, stack="c",
                         build_dir=tmp_path / "double", **kw)
        e = np.column_stack([log.columns[a] - log.columns[f"{a}_ref"] for a in "xyz"])
        rm[prec] = float(np.sqrt(np.mean(np.sum(e * e, axis=1))))
    assert abs(rm["float"] - rm["double"]) <= 0.1 * rm["double"], rm


@pytest.mark.parametrize("cc", ["gcc", "clang", "g++"])
@pytest.mark.parametrize("precision", ["double", "float"])
def test_flight_c_compiles_clean(cfg, tmp_path, cc, precision):
    if shutil.which(cc) is None:
        pytest.skip(f"{cc} not installed")
    from mpcgen.codegen import generate
    from mpcgen.precision import PrecisionWarning

    with warnings.catch_warnings():  # the attitude MPC's kappa(H) warns in float
        warnings.simplefilter("ignore", PrecisionWarning)
        generate(cfg, tmp_path, precision=precision)
    lang = ["-x", "c++", "-std=c++11"] if cc == "g++" else ["-std=c99", "-Wpedantic", "-Wvla"]
    flags = ["-Wall", "-Wextra", "-Wshadow", "-Wconversion", "-Werror", "-O2", "-c"]
    if cc != "g++" and precision == "float":
        flags.append("-Wdouble-promotion")
    r = subprocess.run([cc, *lang, *flags, "qdrone2_flight.c", "-o", "f.o"], cwd=tmp_path,
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[:3000]
