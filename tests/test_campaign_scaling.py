"""tools/campaign_scaling.py, the campaign's host forensics: every way of flying the same
flights gives the same rows, the speed-ups are the ratios of the wall times it recorded."""

from __future__ import annotations

import json

import pytest

from firmware_sim import campaign as cp
from helpers import tool

CONFIG = __file__.rsplit("/tests/", 1)[0] + "/config.toml"
VARY = "mass=±20%,inertia=±30%,wind=0..4N,latency=0..0.1s"
SEED = 7


def _strip(rows):
    """Rows without host timing (deadline misses, wall time), keyed by (flight, controller)."""
    return {(r["flight"], r["controller"]): {c: v for c, v in r.items()
                                            if c not in cp.TIMING_COLUMNS} for r in rows}


@pytest.mark.slow
def test_scaling_measures_the_same_flights_every_way(tmp_path):
    """tools/campaign_scaling.py: each run flies the same rows (compared here with flights flown in this
    process), the speed-ups are the ratios of the recorded wall times."""
    pytest.importorskip("distributed")
    scaling = tool("campaign_scaling")
    spec = cp.make_spec(CONFIG, vary=VARY, duration=1.0, seed=SEED)
    lines = []
    res = scaling.measure_scaling(spec, tmp_path / "sc", 3, ("piv_stock",), workers=2, repeat=1,
                             spin=10_000, log=lines.append, patience=0)
    assert json.loads((tmp_path / "sc" / "scaling.json").read_text()) == res
    run = res["runs"][0]
    assert run["rows_identical"]
    for k in ("spin", "plain", "campaign"):
        r = run[k]
        assert r["t1"] > 0 and r["tw"] > 0
        assert r["speedup"] == pytest.approx((2 if k == "spin" else 1) * r["t1"] / r["tw"])
        assert res["summary"][k]["median"] == r["speedup"]
    here = _strip(cp.run_campaign(spec, tmp_path / "here", 3, ("piv_stock",), workers=0))
    rep = tmp_path / "sc" / "rep0"
    assert _strip(cp.read_rows(rep / "dask-2" / cp.RESULTS)) == here
    split = {**_strip(cp.read_rows(rep / "plain-2-0" / cp.RESULTS)),
             **_strip(cp.read_rows(rep / "plain-2-1" / cp.RESULTS))}
    assert split == here and sorted(k[0] for k in split) == [0, 1, 2]
    assert {k[0] for k in _strip(cp.read_rows(rep / "plain-2-1" / cp.RESULTS))} == {1}
    assert "rows identical in every run: yes" in lines[-1]
    with pytest.raises(cp.CampaignError, match="holds a campaign"):  # never over a campaign
        scaling.measure_scaling(spec, tmp_path / "here", 1, ("piv_stock",), patience=0)


def test_the_tool_rejects_one_worker(capsys):
    scaling = tool("campaign_scaling")
    assert scaling.main([CONFIG, "--flights", "2", "--workers", "1"]) == 2
    err = capsys.readouterr().err
    assert "--workers" in err and len(err.strip().splitlines()) == 1
