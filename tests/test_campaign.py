"""Robustness campaigns (firmware_sim.campaign): same seeds, same rows, whatever the scheduling.

Short flights (5 s) of the shipped config with both controllers; the serial run is the
reference the Dask, resumed and replayed runs are compared with.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import os
import shlex
from pathlib import Path

import pytest

from firmware_sim import campaign as cp
from firmware_sim.campaign import laws as campaign_laws
from firmware_sim.campaign.runner import exclusive
from firmware_sim.run import make_controller
from mpcgen.cli import make_parser

CONFIG = __file__.rsplit("/tests/", 1)[0] + "/config.toml"
VARY = "mass=±20%,inertia=±30%,wind=0..4N,latency=0..0.1s"
BOTH = ("mpc", "piv_stock")
K = 4
DURATION = 5.0
SEED = 7


def _spec(**kw):
    return cp.make_spec(CONFIG, vary=VARY, duration=DURATION, seed=SEED, **kw)


@dataclasses.dataclass(frozen=True)
class FaultyJob(cp.CampaignJob):
    """The campaign's job with test faults: ``faults`` maps a flight index to ``"raise"``,
    ``"exit"`` or ``"exit-once"`` (optionally ``":CONTROLLER"``, that controller only): the
    flight raises, or kills its worker process (always, or on its first attempt only, marked
    by a file in ``fault_dir``)."""

    faults: tuple = ()
    fault_dir: str = ""

    def fly(self, item):
        index, controller = item
        mode, _, only = dict(self.faults).get(index, "").partition(":")
        if not mode or (only and only != controller):
            return super().fly(item)

        def failing(cfg, name, scenario, laws):  # fails inside the flight, as a controller would
            if mode == "raise":
                raise RuntimeError(f"injected fault in flight {index}")
            if mode == "exit":
                os._exit(70)
            marker = Path(self.fault_dir) / f"exit-once-{index}-{name}"
            if not marker.exists():
                marker.touch()
                os._exit(70)
            return make_controller(cfg, name, scenario, laws)

        return cp.fly_one(self.spec, index, controller, failing)


def faulty(faults: dict, fault_dir="") -> functools.partial:
    """A ``run_campaign(job=...)`` that flies ``faults`` (see :class:`FaultyJob`)."""
    return functools.partial(FaultyJob, faults=tuple(sorted(faults.items())),
                             fault_dir=str(fault_dir))


def _strip(rows):
    """Rows without host timing (deadline misses, wall time), keyed by (flight, controller)."""
    return {(r["flight"], r["controller"]): {c: v for c, v in r.items()
                                            if c not in cp.TIMING_COLUMNS} for r in rows}


@pytest.fixture(scope="module")
def serial(tmp_path_factory):
    """K flights plus one that raises (flight K), flown in this process."""
    out = tmp_path_factory.mktemp("serial")
    rows = cp.run_campaign(_spec(), out, K + 1, BOTH, workers=0, job=faulty({K: "raise"}))
    return out, rows


# -- parameters ----------------------------------------------------------------------------
def test_parse_vary_forms_and_canonical_text():
    v = cp.parse_vary("mass=±20%, inertia=+-30%,wind=0..4N,latency=0..0.1s,battery=0.5,"
                      "drag=50%..150%")
    assert [x.name for x in v] == ["mass", "inertia", "wind", "latency", "battery", "drag"]
    assert (v[0].lo, v[0].hi, v[0].relative) == (0.8, 1.2, True)
    assert (v[2].lo, v[2].hi, v[2].relative) == (0.0, 4.0, False)
    assert (v[4].lo, v[4].hi) == (0.5, 0.5)
    assert (v[5].lo, v[5].hi, v[5].relative) == (0.5, 1.5, True)
    assert cp.parse_vary(cp.vary_text(v)) == v  # the canonical text reads back
    assert cp.vary_text(v[:4]) == "mass=±20%,inertia=±30%,wind=0..4N,latency=0..0.1s"
    for bad, msg in [("mass", "NAME=RANGE"), ("weight=±5%", "unknown parameter"),
                     ("wind=0..4s", "unit"), ("mass=±5%,mass=±6%", "twice"),
                     ("wind=4..0", "low end"), ("latency=0..banana", "expected")]:
        with pytest.raises(cp.CampaignError, match=msg):
            cp.parse_vary(bad)
    with pytest.raises(cp.CampaignError, match="would be"):
        cp.make_spec(CONFIG, vary="mass=±150%")
    with pytest.raises(cp.CampaignError, match="0 nominally"):
        cp.make_spec(CONFIG, vary="wind=±10%")


def test_sampling_depends_on_seed_flight_and_name_only():
    s = _spec()
    cfg = s.config()
    a = [cp.sample(s, i) for i in range(50)]
    assert a == [cp.sample(s, i) for i in range(50)]
    assert len({round(p["mass"], 12) for p in a}) == 50  # every flight its own draw
    m0 = cfg.vehicle.mass
    for p in a:
        assert 0.8 * m0 <= p["mass"] <= 1.2 * m0 and 0.7 <= p["inertia"] <= 1.3
        assert 0 <= p["wind"] <= 4 and 0 <= p["latency"] <= 0.1
    # another parameter order, or one more parameter, leaves the others' draws alone
    s2 = cp.make_spec(CONFIG, vary="noise=±50%,latency=0..0.1s,wind=0..4N,inertia=±30%,mass=±20%",
                      duration=DURATION, seed=SEED)
    assert all({k: v for k, v in cp.sample(s2, i).items() if k != "noise"} == a[i]
               for i in range(50))
    assert cp.sample(cp.make_spec(CONFIG, vary=VARY, seed=SEED + 1), 0) != a[0]
    assert cp.flight_seed(SEED, 3) == cp.flight_seed(SEED, 3) != cp.flight_seed(SEED, 4)
    # the plant gets the sample, the controller config stays nominal
    pc = cp.plant_config(s, cfg, a[0])
    assert pc.vehicle.mass == a[0]["mass"] and cfg.vehicle.mass == m0
    assert pc.sim.mocap_latency == a[0]["latency"] and pc.sim.gust_force == a[0]["wind"]
    assert pc.vehicle.inertia[2] == pytest.approx(cfg.vehicle.inertia[2] * a[0]["inertia"])
    assert pc.sim.deadline_policy == "count"
    assert cp.flight_scenario(s, cfg, a[0]).wind  # wind > 0 turns the gust on


# -- runs ----------------------------------------------------------------------------------
@pytest.mark.slow
def test_serial_rows_and_a_crashing_flight_is_a_row(serial):
    out, rows = serial
    assert [(r["flight"], r["controller"]) for r in rows] == [
        (i, c) for i in range(K + 1) for c in BOTH]
    good = [r for r in rows if r["flight"] < K]
    assert all(r["status"] in ("ok", "diverged") for r in good)
    assert any(r["status"] == "ok" for r in good)
    for r in good:
        assert r["seed"] == cp.flight_seed(SEED, r["flight"])
        assert math.isfinite(r["rmse_xyz"]) and r["max_dev_m"] >= r["rmse_xyz"] * 0.999
        if r["status"] == "ok":
            assert r["max_dev_m"] <= 1.0 and r["crash_t"] is None
    crashed = [r for r in rows if r["flight"] == K]
    assert all(r["status"].startswith("error: RuntimeError: injected fault") for r in crashed)
    assert all(r["rmse_xyz"] is None for r in crashed)
    assert crashed[0]["mass"] == cp.sample(_spec(), K)["mass"]  # parameters kept in the row
    # the rows read back from the table are the rows
    assert _strip(cp.read_rows(out / cp.RESULTS)) == _strip(rows)
    meta = json.loads((out / cp.META).read_text())
    assert meta["identity"]["vary"] == "mass=±20%,inertia=±30%,wind=0..4N,latency=0..0.1s"


@pytest.mark.slow
def test_local_cluster_of_two_workers_gives_the_same_rows(serial, tmp_path):
    pytest.importorskip("distributed")
    _, ref = serial
    # piv_stock's flight K kills its worker process every time: after one retry it is an
    # error row; its flight K+1 kills it on the first attempt only: the retry flies it
    job = faulty({K: "exit:piv_stock", K + 1: "exit-once:piv_stock"}, tmp_path)
    rows = cp.run_campaign(_spec(), tmp_path / "out", K + 2, BOTH, workers=2, retries=1, job=job)
    got = _strip(rows)
    want = _strip(r for r in ref if r["flight"] < K)
    assert {k: got[k] for k in want} == want
    assert got[(K, "piv_stock")]["status"].startswith("error: KilledWorker")
    assert got[(K, "mpc")]["status"] in ("ok", "diverged")
    assert all(got[(K + 1, c)]["status"] in ("ok", "diverged") for c in BOTH)
    # flights K and K+1 were not flown serially: their rows match serial flights of them
    alone = _strip(cp.run_campaign(_spec(), tmp_path / "alone", [K, K + 1], BOTH, workers=0))
    del alone[(K, "piv_stock")]
    assert {k: got[k] for k in alone} == alone


def test_batches_partition_the_flights_in_order():
    todo = [(i, c) for i in range(5) for c in BOTH]
    for size in (1, 3, 4, 10, 11):
        got = cp.batches(todo, size)
        assert [x for b in got for x in b] == todo  # every pair once, in order
        assert len(got) == -(-len(todo) // size)  # ceil
        assert all(len(b) == size for b in got[:-1]) and 1 <= len(got[-1]) <= size
    with pytest.raises(cp.CampaignError, match="--batch"):
        cp.batches(todo, 0)


@pytest.mark.slow
def test_batched_tasks_give_the_same_rows_and_a_killed_batch_is_split(serial, tmp_path):
    pytest.importorskip("distributed")
    _, ref = serial
    # batches of 5 pairs: the second one, (2, piv_stock) .. (K, piv_stock), ends with a flight
    # that kills its worker every time; split into single flights, it loses only that one
    assert cp.batches([(i, c) for i in range(K + 1) for c in BOTH], 5)[1][-1] == (K, "piv_stock")
    rows = cp.run_campaign(_spec(), tmp_path / "out", K + 1, BOTH, workers=2, retries=0, batch=5,
                           job=faulty({K: "exit:piv_stock"}, tmp_path))
    got = _strip(rows)
    want = _strip(ref)
    del want[(K, "mpc")], want[(K, "piv_stock")]
    assert {k: got[k] for k in want} == want
    assert got[(K, "piv_stock")]["status"].startswith("error: KilledWorker")
    assert got[(K, "mpc")]["status"] in ("ok", "diverged")
    alone = _strip(cp.run_campaign(_spec(), tmp_path / "alone", [K], ("mpc",), workers=0))
    assert got[(K, "mpc")] == alone[(K, "mpc")]
    lines = (tmp_path / "out" / cp.RESULTS).read_text().splitlines()
    assert len(lines) == 1 + (K + 1) * len(BOTH)  # one row each, nothing written twice


def _load_laws_in_a_fresh_process(spec, q):
    laws = campaign_laws.flight_laws(spec.config(), spec.law, spec.c_module)
    q.put((bool(campaign_laws._BUILD_ROOT), {n: type(law).__name__ for n, law in laws.items()},
           getattr(next(iter(laws.values())).ctl.mod, "__file__", None)))


@pytest.mark.slow
def test_workers_load_the_laws_the_parent_built(tmp_path):
    """A local worker loads the parent's C module (spec.c_module) instead of building its own;
    without it (a remote worker) it builds them into its own directory."""
    import multiprocessing as mp

    spec = _spec()
    mod = campaign_laws.compiled(spec.config())
    ctx = mp.get_context("spawn")
    results = []
    for s in (dataclasses.replace(spec, c_module=mod.__file__),
              dataclasses.replace(spec, c_module=str(tmp_path / "not-here.so"))):
        q = ctx.Queue()
        p = ctx.Process(target=_load_laws_in_a_fresh_process, args=(s, q))
        p.start()
        results.append(q.get(timeout=120))
        p.join()
    (built0, laws0, file0), (built1, laws1, file1) = results
    assert not built0 and file0 == mod.__file__
    assert built1 and file1 != mod.__file__ and file1.startswith(tempfile_root())
    assert laws0 == laws1 == {n: "CLaw" for n in spec.config().controllers}
    assert spec.identity() == dataclasses.replace(spec, c_module="x").identity()


def tempfile_root():
    import tempfile

    return tempfile.gettempdir()


@pytest.mark.slow
def test_resume_after_an_interruption(serial, tmp_path):
    _, ref = serial
    spec = _spec()
    first = cp.run_campaign(spec, tmp_path, K // 2, BOTH, workers=0)
    assert len(first) == K // 2 * len(BOTH)
    with open(tmp_path / cp.RESULTS, "a") as f:  # killed in the middle of writing a row
        f.write("2,mpc,123,1.5,0.9")
    rows = cp.run_campaign(spec, tmp_path, K, BOTH, workers=0)
    assert _strip(rows) == _strip(r for r in ref if r["flight"] < K)
    lines = (tmp_path / cp.RESULTS).read_text().splitlines()
    assert len(lines) == 1 + K * len(BOTH)  # the torn line is gone, nothing flown twice
    cp.run_campaign(spec, tmp_path, K, BOTH, workers=0)  # all done: nothing to fly
    assert (tmp_path / cp.RESULTS).read_text().splitlines() == lines
    with pytest.raises(cp.CampaignError, match="other settings"):
        cp.run_campaign(_spec(deadline_policy="late"), tmp_path, K, BOTH, workers=0)
    with exclusive(tmp_path):  # another campaign is flying into this directory
        with pytest.raises(cp.CampaignError, match="another campaign is running"):
            cp.run_campaign(spec, tmp_path, K, BOTH, workers=0)


@pytest.mark.slow
def test_cli_report_and_replay_of_one_flight(serial, tmp_path, capsys):
    out, ref = serial
    base = [CONFIG, "--vary", VARY, "--duration", str(DURATION), "--seed", str(SEED),
            "--controller", "both", "--workers", "0", "--quiet"]
    args = make_parser().parse_args(["campaign", *base, "--flights", str(K + 1), "--out", str(out)])
    assert args.func(args) == 0  # everything is there: resumes with nothing to fly, reports
    text = (out / "report.md").read_text()
    assert "| success rate |" in text and "`mpc`" in text and "`piv_stock`" in text
    assert "error: RuntimeError" in text  # the crashed flight is among the worst
    for f in ("hist.png", "rmse_vs_params.png", "summary.json"):
        assert (out / f).is_file()
    st = json.loads((out / "summary.json").read_text())["stats"]
    assert st["mpc"]["flights"] == K + 1 and st["mpc"]["error"] == 1

    # the report's replay command flies the flight alone and gives its row again
    spec = _spec()
    cmd = cp.replay_command(spec, 2, "mpc", tmp_path)
    assert "--only 2" in cmd and "--controller mpc" in cmd
    args = make_parser().parse_args(shlex.split(cmd)[1:])
    assert args.func(args) == 0
    replay = tmp_path / "replay-2"
    got = _strip(cp.read_rows(replay / "replay.csv"))
    assert got == {k: v for k, v in _strip(ref).items() if k == (2, "mpc")}
    assert (replay / "flight_2_mpc.csv").is_file() and (replay / "flight_2.png").is_file()
    assert "flight 2 mpc" in capsys.readouterr().out


def test_cli_rejects_bad_arguments(tmp_path, capsys):
    for argv, msg in [([CONFIG, "--out", str(tmp_path)], "--flights"),
                      ([CONFIG, "--flights", "2", "--vary", "mass=lots"], "--vary"),
                      ([CONFIG, "--flights", "2", "--duration", "-1"], "--duration"),
                      ([CONFIG, "--flights", "2", "--batch", "0"], "--batch")]:
        args = make_parser().parse_args(["campaign", *argv])
        assert args.func(args) == 2
        assert msg in capsys.readouterr().err
