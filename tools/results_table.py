"""Fly scenarios x controllers x seeds in the SIL and tabulate them: the README's results.

Per flight (:func:`firmware_sim.metrics.limit_summary`): 3-D RMSE, worst 3-D deviation, the
fraction of the flight with a tilt or thrust limit active in the controller (the MPC's
altitude or x-y QP with a bound active, the PX4 position loop's or SE(3)'s tilt / thrust
limit), the fraction with a motor's PWM at its clip, the vehicle's largest tilt, a crash, and
for the MPC whether every solve kept its bounds (statuses 0-2 only). The table gives the mean
over seeds (and the worst seed) of each.

Flights use ``sim.deadline_policy = "count"`` (solve times counted, commands applied on time),
so they do not depend on how busy the host is, and the MPC flies ``--law`` (default the
Python reference law, the same law as the C: ``tests/test_c_agreement.py``).

    PYTHONPATH=. python tools/results_table.py config.toml --scenarios aggressive \\
        --controllers mpc,se3,se3i,px4 --seeds 0-9 [--figures 0] [--workers 2] [--out out/results]

writes ``results.md``, ``results.json`` and, with ``--figures SEED``, ``SCENARIO.png`` (the
paper-style figure of :func:`firmware_sim.plots.plot_scenario`) per scenario of that seed.
Each flight is cached in ``flights.jsonl`` under ``--out``: a rerun resumes.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from multiprocessing import Pool
from pathlib import Path

import numpy as np

from firmware_sim.metrics import limit_summary
from firmware_sim.run import run_flight
from firmware_sim.scenarios import AGGRESSIVE, ALL, NAMES, scenario as make_scenario
from mpcgen.config import ConfigError, load

_CFG: dict = {}


def _init(path: str, law: str) -> None:
    cfg = load(path)
    _CFG["cfg"] = dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, deadline_policy="count"))
    _CFG["law"] = law


def fly_one(job, keep_log: bool = False):
    scen, ctl, seed = job
    log = run_flight(_CFG["cfg"], scen, ctl, law=_CFG["law"], seed=seed)
    r = {"scenario": scen, "controller": ctl, "seed": seed, **limit_summary(log)}
    sys.stderr.write(f"{scen} {ctl} seed {seed}: {r['rmse']:.4f} m\n")
    return (r, log) if keep_log else r


def seeds_of(text: str) -> list[int]:
    out: list[int] = []
    for part in text.split(","):
        a, _, b = part.partition("-")
        out += list(range(int(a), int(b) + 1)) if b else [int(a)]
    return out


def table(rows: list[dict], scenarios, controllers) -> str:
    """The markdown table: per scenario and controller, means over seeds (worst seed)."""
    head = ("| scenario | controller | seeds | 3-D RMSE m, mean (worst) | worst deviation m | "
            "at tilt/thrust limit % | PWM at clip % | max tilt deg | crashes | MPC bounds held |")
    out = [head, "|---|---|---:|---:|---:|---:|---:|---:|---:|---|"]
    for s in scenarios:
        for c in controllers:
            rs = [r for r in rows if r["scenario"] == s and r["controller"] == c]
            if not rs:
                continue
            e = [r["rmse"] for r in rs]
            held = "-" if c != "mpc" else ("yes" if all(r["bounds_held"] for r in rs) else "no")
            out.append(
                f"| {s} | {c} | {len(rs)} | {np.mean(e):.4f} ({max(e):.4f}) | "
                f"{max(r['worst_m'] for r in rs):.3f} | "
                f"{100 * np.mean([r['at_limits'] for r in rs]):.1f} | "
                f"{100 * np.mean([r['pwm_clip'] for r in rs]):.1f} | "
                f"{max(r['max_tilt_deg'] for r in rs):.1f} | {sum(r['crashed'] for r in rs)} | "
                f"{held} |")
    return "\n".join(out) + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="tools/results_table.py", description=__doc__.split("\n")[0])
    p.add_argument("config")
    p.add_argument("--scenarios", default="aggressive",
                   help="comma list of scenarios, 'paper' or 'aggressive' (default)")
    p.add_argument("--controllers", default="mpc,se3,se3i,px4")
    p.add_argument("--seeds", default="0-9", help="e.g. 0-9 or 0,3,5")
    p.add_argument("--law", default="python", choices=("python", "c"))
    p.add_argument("--figures", type=int, default=None, help="seed whose figures are drawn")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--out", default="out/results")
    a = p.parse_args(argv)
    try:
        load(a.config)
    except (ConfigError, OSError) as e:
        print(f"mpcgen: error: {e}", file=sys.stderr)
        return 2
    scen = {"paper": NAMES, "aggressive": AGGRESSIVE}.get(a.scenarios) or tuple(
        s.strip() for s in a.scenarios.split(","))
    ctls = tuple(c.strip() for c in a.controllers.split(","))
    for s in scen:
        if s not in ALL:
            print(f"mpcgen: error: --scenarios: {s!r}, expected one of {ALL}", file=sys.stderr)
            return 2
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    cache_path = out / "flights.jsonl"
    cache = {}
    if cache_path.exists():
        for line in cache_path.read_text().splitlines():
            r = json.loads(line)
            cache[(r["scenario"], r["controller"], r["seed"])] = r
    jobs = [(s, c, k) for k in seeds_of(a.seeds) for s in scen for c in ctls]
    todo = [j for j in jobs if j not in cache]
    if a.figures is not None:  # the figure seed's flights are flown here, with their logs
        todo = [j for j in todo if j[2] != a.figures]
    _init(a.config, a.law)
    logs: dict = {}
    if a.figures is not None:
        for s in scen:
            for c in ctls:
                r, log = fly_one((s, c, a.figures), keep_log=True)
                logs.setdefault(s, {})[c] = log
                if (s, c, a.figures) not in cache:
                    cache[(s, c, a.figures)] = r
                    with open(cache_path, "a") as f:
                        f.write(json.dumps(r) + "\n")
    pool = Pool(a.workers, _init, (a.config, a.law)) if a.workers > 1 and todo else None
    flown = pool.imap_unordered(fly_one, todo) if pool is not None else map(fly_one, todo)
    for r in flown:
        cache[(r["scenario"], r["controller"], r["seed"])] = r
        with open(cache_path, "a") as f:
            f.write(json.dumps(r) + "\n")
    if pool is not None:
        pool.close()
        pool.join()
    rows = [cache[j] for j in jobs]
    written = []
    if logs:
        from firmware_sim.plots import plot_scenario  # optional: matplotlib, imported only where figures are drawn

        for s, lg in logs.items():
            written.append(plot_scenario(s, lg, out, make_scenario(s, _CFG["cfg"].sim)))
    text = (f"Seeds {a.seeds}, law {a.law}, deadline policy count.\n\n"
            + table(rows, scen, ctls))
    (out / "results.md").write_text(text)
    with open(out / "results.json", "w") as f:
        json.dump(rows, f, indent=1, allow_nan=True)
    print(text)
    print("wrote", ", ".join(str(w) for w in [out / "results.md", out / "results.json", *written]))
    return 0 if all(math.isfinite(r["rmse"]) for r in rows) else 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
