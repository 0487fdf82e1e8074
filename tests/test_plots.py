"""The figures of ``mpcgen sim``: every PNG is written and drawn, a crashed flight is drawn
only up to its crash and gets no RMSE bar, and ``mpcgen sim`` ends by saying what it wrote."""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np
import pytest
from matplotlib.image import imread

from firmware_sim import plots, run as simrun
from firmware_sim.metrics import summarize
from firmware_sim.scenarios import scenario
from mpcgen.config import load

CONFIG = __file__.rsplit("/tests/", 1)[0] + "/config.toml"


@pytest.fixture(scope="module")
def flights():
    cfg = load(CONFIG)
    logs = {c: simrun.run_flight(cfg, "lemniscate", c, law="python", duration=3.0, seed=1)
            for c in ("mpc", "piv_stock")}
    # the same flight as if it had crashed at 1.5 s
    logs["crashed"] = dataclasses.replace(logs["piv_stock"], crashed_t=1.5)
    return cfg, logs


def test_every_figure_is_written_and_drawn(flights, tmp_path):
    cfg, logs = flights
    paths = plots.plot_all("lemniscate", logs, cfg, tmp_path, scenario("lemniscate", cfg.sim))
    assert [p.name for p in paths] == ["lemniscate.png", "lemniscate_pwm.png",
                                       "lemniscate_inputs.png", "lemniscate_solve.png"]
    for p in paths:
        img = imread(p)
        assert img.shape[0] >= 600 and img.shape[1] >= 1000, (p.name, img.shape)
        assert img[..., :3].std() > 0.05, f"{p.name} is blank"


def test_solve_figure_needs_a_timed_loop(flights, tmp_path):
    cfg, logs = flights
    assert plots.plot_solve("s", {"piv_stock": logs["piv_stock"]}, cfg, tmp_path) is None
    assert plots.plot_solve("s", {"mpc": logs["mpc"]}, cfg, tmp_path).is_file()


def test_a_crashed_flight_is_drawn_to_its_crash_and_has_no_rmse_bar(flights):
    cfg, logs = flights
    t = logs["crashed"].columns["t"]
    m = plots._flown(logs["crashed"])
    assert m.sum() == np.sum(t <= 1.5) and m[0] and not m[-1]
    assert plots._flown(logs["mpc"]).all()
    summary = {"lemniscate": {c: summarize(log) for c, log in logs.items()}}
    bars = plots.rmse_bars(summary)["lemniscate"]
    assert bars["crashed"] is None
    r = summary["lemniscate"]["mpc"]["rmse"]
    assert bars["mpc"] == [r["x"], r["y"], r["z"], r["xyz"]]


def test_limits_follow_the_flights_that_stay_near_the_reference():
    ref = np.array([0.0, 1.0])
    near, far = np.array([-0.2, 1.3]), np.array([0.0, 50.0])
    lo, hi = plots._limits([near, far], ref)
    assert lo < -0.2 and 1.3 < hi < 3  # the far one leaves the axes
    assert plots._limits([near, far], ref, keep_all=True)[1] > 50


def test_sim_says_what_it_wrote(tmp_path, monkeypatch, capsys):
    p = argparse.ArgumentParser()
    simrun.add_arguments(p)
    args = p.parse_args([CONFIG, "--scenario", "wind", "--controller", "piv_stock",
                         "--out", str(tmp_path), "--law", "python", "--quiet"])
    monkeypatch.setattr(simrun, "make_scenario", lambda n, s, d=None: scenario(n, s, 1.0))
    assert simrun.main(args) == 0
    last = capsys.readouterr().out.strip().splitlines()[-1]
    assert last == (f"wrote 1 CSV (wind_piv_stock.csv), 3 JSON (summary.json, sim_settings.json, timing.json), "
                    f"4 PNG to {tmp_path}/")  # no solve-time figure without an MPC
    assert sorted(f.name for f in tmp_path.iterdir() if f.suffix == ".png") == [
        "rmse.png", "wind.png", "wind_inputs.png", "wind_pwm.png"]
