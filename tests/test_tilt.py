"""Tilt compensation of the MPC stack's thrust (``sim.tilt_compensation``), against the force
balance of a vehicle leaning into a steady wind: the altitude model's U1 is a vertical force,
so without the compensation its load estimate must make up ``m g (1 / cos(tilt) - 1)``."""

import dataclasses

import numpy as np
import pytest

from firmware_sim.harness import fly
from firmware_sim.run import make_controller, make_laws
from firmware_sim.scenarios import scenario
from mpcgen.config import load


def _gust_load(compensate: bool):
    cfg = load("config.toml")
    cfg = dataclasses.replace(cfg, sim=dataclasses.replace(
        cfg.sim, deadline_policy="count", tilt_compensation=compensate, gust_noise=0.0))
    sc = scenario("wind", cfg.sim, 18.0)
    stack = make_controller(cfg, "mpc", sc, make_laws(cfg, "python"))
    loads = []
    step = stack.step

    def recording_step(t, meas):
        out = step(t, meas)
        if 13.0 <= t <= 18.0:  # the gust is steady (ramped in from 7 s)
            att = stack.observers["altitude"]
            loads.append((float(att.x[2]), float(np.cos(meas.attitude[0]) * np.cos(meas.attitude[1]))))
        return out

    stack.step = recording_step
    log = fly(cfg, sc, stack, seed=0)
    assert not log.crashed
    d, c = np.array(loads).T
    return cfg, float(d.mean()), float(c.mean())


@pytest.mark.parametrize("compensate", [False, True])
def test_the_load_estimate_is_the_lost_lift_only_without_compensation(compensate):
    cfg, d, cos_tilt = _gust_load(compensate)
    lost = cfg.vehicle.mass * cfg.vehicle.g * (1.0 / cos_tilt - 1.0)
    assert lost > 0.1  # the gust tilts the vehicle by ~10 deg: a lift loss worth measuring
    if compensate:
        assert abs(d) < 0.2 * lost
    else:
        assert abs(abs(d) - lost) < 0.25 * lost
