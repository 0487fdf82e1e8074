"""Closed-loop flights of the SIL harness (short durations)."""

import dataclasses
import json

import numpy as np
import pytest

from firmware_sim import run as simrun
from firmware_sim.flight.piv import PIV, routh_x_paper
from firmware_sim.harness import fly
from firmware_sim.scenarios import SAMPLES, scenario
from mpcgen.config import load

CONFIG = __file__.rsplit("/tests/", 1)[0] + "/config.toml"


@pytest.fixture(scope="module")
def cfg():
    return load(CONFIG)


def _err(log):
    C = log.columns
    return np.column_stack([C["x_ref"] - C["x"], C["y_ref"] - C["y"], C["z_ref"] - C["z"]])


def test_scenario_lengths_match_the_paper(cfg):
    assert scenario("helix", cfg.sim).samples == SAMPLES["helix"] == 10039
    assert scenario("lemniscate", cfg.sim).samples == 9026
    s = scenario("helix", cfg.sim)
    p, v, a = s.reference(np.array([0.0, 1.0]))
    assert np.allclose(p[0], [0, 1, cfg.sim.takeoff_altitude])
    h = 1e-6  # derivatives are consistent with the positions
    assert np.allclose((s.position(1 + h) - s.position(1 - h)) / (2 * h), v[1], atol=1e-6)


@pytest.mark.parametrize("form,noise", [("stock", True), ("paper", False)])
@pytest.mark.slow
def test_piv_hovers(cfg, form, noise):
    # the paper's form only holds the exact equilibrium: its x axis is unstable (test below)
    sc = dataclasses.replace(scenario("wind", cfg.sim, duration=4.0), wind=False)
    log = fly(cfg, sc, PIV(cfg, sc, form), seed=1, noise=noise)
    e = _err(log)
    assert np.all(np.isfinite(e))
    assert np.abs(e).max() < 0.02  # holds the hover point within 2 cm with sensor noise


def test_paper_piv_x_axis_unstable_as_printed():
    c = routh_x_paper(0.0134, 9.81, "paper")
    assert np.max(np.roots(c).real) > 0  # Routh: 12.6 * 137.9 < 2125
    assert np.max(np.roots(routh_x_paper(0.0134, 9.81, "stock")).real) < 0


@pytest.mark.slow
def test_paper_piv_on_an_ideal_plant_rides_a_limit_cycle(cfg):
    # Without motor lag and rotor limits (firmware_sim.flight.piv_ideal) the unstable x axis of the
    # paper's PIV is held by its own saturations: no crash, but pitch swings past the +-45 deg
    # reference limit (in the SIL it crashes: test_sim_ground)
    from firmware_sim.flight.piv_ideal import fly_ideal
    r = fly_ideal(cfg, "helix", duration=6.0)
    assert r["finite"] and r["xyz"] < 1.0
    assert r["max_pitch_deg"] > 50.0
    stock = fly_ideal(cfg, "helix", form="stock", duration=6.0)
    assert stock["max_pitch_deg"] < 15.0


@pytest.mark.slow
def test_piv_stock_tracks_helix_start(cfg):
    log = simrun.run_flight(cfg, "helix", "piv_stock", duration=8.0, seed=0)
    e = _err(log)
    assert np.all(np.isfinite(e))
    assert np.sqrt(np.mean(np.sum(e[400:] ** 2, 1))) < 0.4


@pytest.fixture(scope="module")
def laws_available():
    return pytest.importorskip("mpcgen.laws")


@pytest.mark.parametrize("name", ["helix", "lemniscate", "wind"])
@pytest.mark.slow
def test_each_scenario_flies_without_nan(cfg, laws_available, name):
    duration = 10.0 if name == "wind" else 3.0
    if name == "wind":  # gust from 7.005 s: start it early so it is in the test
        cfg = dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, deadline_policy="count"))
    for ctl in ("mpc", "piv_stock"):
        log = simrun.run_flight(cfg, name, ctl, duration=duration, seed=2)
        for k, v in log.columns.items():
            assert np.all(np.isfinite(v)), (ctl, k)
        assert np.abs(_err(log)).max() < 0.5, ctl
        if name == "wind":
            assert np.abs(log.columns["wind_fx"]).max() > 1.0


def test_mpc_flight_reproducible_and_logs(cfg, laws_available):
    cfg = dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, deadline_policy="count"))
    a = simrun.run_flight(cfg, "helix", "mpc", duration=1.0, seed=3)
    b = simrun.run_flight(cfg, "helix", "mpc", duration=1.0, seed=3)
    assert np.array_equal(a.columns["x"], b.columns["x"])
    assert a.samples == 201
    assert a.loops["attitude"]["solves"] == 40 and a.loops["xy"]["solves"] == 20
    assert a.loops["altitude"]["solves"] == round(1.0 / cfg.controllers["altitude"].Ts)


@pytest.mark.slow
def test_deadline_miss_is_counted_and_simulated(cfg, laws_available, monkeypatch):
    import firmware_sim.flight.stack as stack
    t = {"now": 0}

    def fake_ns():  # each solve "takes" 5 ms on the host -> 25 ms on the target (scale 5)
        t["now"] += 5_000_000
        return t["now"]

    assert cfg.target.scale == 5.0
    monkeypatch.setattr(stack, "clock", fake_ns)
    out = {}
    host = dataclasses.replace(cfg.target, timing="host")  # solve times from the (fake) clock
    for policy in ("count", "late", "hold"):
        c = dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, deadline_policy=policy),
                                target=host)
        out[policy] = simrun.run_flight(c, "helix", "mpc", duration=1.0, seed=0, noise=False)
    assert cfg.controllers["altitude"].Ts == 0.1
    for p in out.values():  # budgets: 20 % of Ts = 5 ms, 10 ms, 20 ms: all missed
        assert p.loops["attitude"]["deadline_misses"] == 40
        assert p.loops["xy"]["deadline_misses"] == 20
        assert p.loops["altitude"]["deadline_misses"] == 10
    late, hold = out["late"].loops, out["hold"].loops
    assert late["altitude"]["dropped"] == 0 and hold["altitude"]["dropped"] == 10
    assert late["attitude"]["dropped"] == 40  # 25 ms late >= its 25 ms period: dropped
    assert late["xy"]["dropped"] == 0  # 25 ms late < 50 ms period: applied late
    assert hold["xy"]["dropped"] == 20
    assert np.all(out["hold"].columns["U2"] == 0.0)  # never applied
    assert np.any(out["count"].columns["U3"] != 0.0)
    # late: the x-y command changes 15 ticks (25 ms = 5 log samples) after each x-y tick
    C = out["late"].columns
    assert np.any(C["U3"] == 0.0) and np.all(C["U2"] == 0.0)


@pytest.mark.slow
def test_cli_main_writes_summary(cfg, laws_available, tmp_path, monkeypatch):
    import argparse
    p = argparse.ArgumentParser()
    simrun.add_arguments(p)
    args = p.parse_args([CONFIG, "--scenario", "helix", "--controller", "piv_stock",
                         "--out", str(tmp_path), "--law", "python", "--quiet"])
    monkeypatch.setattr(simrun, "make_scenario",
                        lambda n, s, d=None: scenario(n, s, 2.0))
    assert simrun.main(args) == 0
    s = json.loads((tmp_path / "summary.json").read_text())
    r = s["helix"]["piv_stock"]
    assert set(r["rmse"]) == {"x", "y", "z", "xyz"} and r["samples"] == 401
    assert set(r["target_solve_us"]) == {"median", "p99", "max"} and r["deadline_misses"] == 0
    assert "realtime_factor" not in r  # host timing lives in timing.json
    t = json.loads((tmp_path / "timing.json").read_text())["helix"]["piv_stock"]
    assert set(t["solve_us"]) == {"median", "p99", "max"} and t["realtime_factor"] > 0
    assert (tmp_path / "helix_piv_stock.csv").exists() and (tmp_path / "helix.png").exists()
    assert (tmp_path / "rmse.png").exists()
