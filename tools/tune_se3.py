"""Tune the SE(3) baseline (:mod:`firmware_sim.flight.se3`) by a documented sweep.

Stage 1 sweeps the position gains (Kx, Kv per unit mass) with the attitude gains at their
starting point; stage 2 sweeps the attitude gains (KR, KW per unit inertia) at stage 1's best
position gains; stage 3 sweeps the position gains again at stage 2's best attitude gains. Every
gain set flies the full helix, lemniscate and wind scenarios (seed 0 by default).

Criterion: a set must survive the robustness corners (:data:`CORNERS`: the plant's mass
+-20 % and inertia +-30 %, the robustness campaign's extremes, with the controller keeping the
nominal numbers, on the first 6 s of the helix, whose start at rest behind a moving reference
is the hardest manoeuvre of the three scenarios); a set that crashes in any corner is out. For
each scenario, the ratio of a set's 3-D RMSE to the best surviving set's of that stage; a
set's score is its worst ratio over the scenarios (a crash scores infinity); the lowest score
wins. ``--check-seeds`` then flies the best ``--check-top`` sets of stage 3 on more seeds and
ranks them again by the same criterion on the seed-averaged RMSE.

    PYTHONPATH=. python tools/tune_se3.py config.toml [--workers 2] [--out out/tune_se3]

writes ``tune_se3.md`` (the tables) and ``tune_se3.json`` (every flight) to ``--out``.
``--rates 100,200,600`` and ``--ablate`` add flights of the chosen gains at other loop rates
and without the drag / angular feed-forward terms and the measurement-time alignment.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import math
import sys
from multiprocessing import Pool
from pathlib import Path

import numpy as np

from firmware_sim.flight.se3 import SE3, Gains
from firmware_sim.harness import fly
from firmware_sim.metrics import rmse_xyz
from firmware_sim.scenarios import NAMES as SCENARIOS, scenario as make_scenario
from mpcgen.config import ConfigError, load

START = Gains(25.0, 8.0, 300.0, 40.0)
POSITION_GRID = {"Kx": (16.0, 25.0, 30.0, 36.0, 49.0), "Kv": (6.0, 8.0, 10.0, 12.0)}
ATTITUDE_GRID = {"KR": (250.0, 300.0, 375.0, 450.0), "KW": (35.0, 40.0, 45.0, 50.0)}

CORNERS = tuple((m, j) for m in (0.8, 1.2) for j in (0.7, 1.3))  # (mass, inertia) factors
CORNER_S = 6.0

_CFG: dict = {}


def _init(path: str) -> None:
    _CFG["cfg"] = load(path)


def fly_one(job) -> dict:
    """Fly one (gains, scenario, seed, options) job; returns its 3-D RMSE and crash time."""
    gains, scen, seed, opts = job
    cfg = pcfg = _CFG["cfg"]
    opts = dict(opts)
    corner = opts.pop("corner", None)
    sc = make_scenario(scen, cfg.sim, CORNER_S if corner else None)
    if corner:  # the plant off nominal, the controller nominal
        v = cfg.vehicle
        pcfg = dataclasses.replace(cfg, vehicle=dataclasses.replace(
            v, mass=v.mass * corner[0], inertia=tuple(np.array(v.inertia) * corner[1])))
    ctl = SE3(cfg, sc, Gains(*gains), **opts)
    log = fly(pcfg, sc, ctl, seed=seed)
    C = log.columns
    e = rmse_xyz(np.column_stack([C["x_ref"], C["y_ref"], C["z_ref"]]),
                 np.column_stack([C["x"], C["y"], C["z"]]))
    xyz = e["xyz"] if log.crashed_t is None and math.isfinite(e["xyz"]) else math.inf
    sys.stderr.write(f"{gains} {scen} seed {seed} {corner or ''} {xyz:.4f}\n")
    return {"gains": list(gains), "scenario": scen, "seed": seed, "opts": opts, "xyz": xyz,
            "corner": corner, "crash_t": log.crashed_t}


def run_jobs(pool, jobs) -> list[dict]:
    """Fly ``jobs`` (on ``pool`` when given)."""
    return list(pool.imap(fly_one, jobs)) if pool is not None else [fly_one(j) for j in jobs]


def score(table: dict) -> dict:
    """``{gains: worst ratio to the best over the scenarios}`` for ``{gains: {scen: rmse}}``;
    a set that crashed in a robustness corner (``"corners"`` infinite) scores infinity and
    does not set the best."""
    ok = {g: r for g, r in table.items() if math.isfinite(r.get("corners", 0.0))}
    best = {s: min((r[s] for r in ok.values()), default=math.inf) for s in SCENARIOS}
    return {g: (max(r[s] / best[s] for s in SCENARIOS) if g in ok else math.inf)
            for g, r in table.items()}


def stage(pool, sets, seeds, opts=None, corners: bool = False) -> dict:
    """``{gains: {scenario: seed-mean 3-D RMSE}}`` of every gain set in ``sets``; with
    ``corners``, also ``"corners"``: the worst 3-D RMSE over the robustness corners (first
    seed), infinite if any crashed."""
    opts = opts or {}
    jobs = [(g, s, k, opts) for g in sets for s in SCENARIOS for k in seeds]
    if corners:
        jobs += [(g, "helix", seeds[0], {**opts, "corner": c}) for g in sets for c in CORNERS]
    out: dict = {g: {s: [] for s in (*SCENARIOS, "corners")} for g in sets}
    for r in run_jobs(pool, jobs):
        out[tuple(r["gains"])]["corners" if r["corner"] else r["scenario"]].append(r["xyz"])
    return {g: {s: (max(v) if s == "corners" else float(np.mean(v))) for s, v in d.items() if v}
            for g, d in out.items()}


def markdown(title: str, table: dict, sc: dict | None = None) -> str:
    """A markdown table of ``{gains: {scenario: rmse}}``, sorted by score."""
    sc = sc if sc is not None else score(table)
    corners = any("corners" in r for r in table.values())
    rows = [f"### {title}", "",
            "| Kx | Kv | KR | KW | helix m | lemniscate m | wind m |"
            + (" corners worst m |" if corners else "") + " worst ratio |",
            "|---:|---:|---:|---:|---:|---:|---:|" + ("---:|" if corners else "") + "---:|"]
    for g in sorted(table, key=lambda g: sc[g]):
        r = table[g]
        c = ""
        if corners:
            c = f" {r['corners']:.4f} |" if math.isfinite(r["corners"]) else " crash |"
        rows.append(f"| {g[0]:g} | {g[1]:g} | {g[2]:g} | {g[3]:g} | {r['helix']:.4f} "
                    f"| {r['lemniscate']:.4f} | {r['wind']:.4f} |{c} {sc[g]:.3f} |")
    return "\n".join(rows) + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="tools/tune_se3.py", description=__doc__.split("\n")[0])
    p.add_argument("config")
    p.add_argument("--seed", type=int, default=0, help="seed of the sweep (default 0)")
    p.add_argument("--check-seeds", dest="check_seeds", default="1,2",
                   help="seeds for re-ranking the best sets (default 1,2; '' to skip)")
    p.add_argument("--check-top", dest="check_top", type=int, default=4,
                   help="sets of stage 3 re-ranked on more seeds (default 4)")
    p.add_argument("--rates", default="", help="loop rates (Hz) to fly the chosen gains at")
    p.add_argument("--ablate", action="store_true",
                   help="fly the chosen gains without drag / angular feed-forward / alignment")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--out", default="out/tune_se3")
    a = p.parse_args(argv)
    try:
        load(a.config)
    except (ConfigError, OSError) as e:
        print(f"mpcgen: error: {e}", file=sys.stderr)
        return 2
    pool = Pool(a.workers, _init, (a.config,)) if a.workers > 1 else None
    if pool is None:
        _init(a.config)
    seeds = [a.seed]
    md, record = [], {}

    def pos_sets(KR, KW):
        return [(kx, kv, KR, KW) for kx, kv in itertools.product(*POSITION_GRID.values())]

    def best_of(table):
        sc = score(table)
        g = min(sc, key=sc.get)
        if not math.isfinite(sc[g]):
            raise SystemExit("mpcgen: error: no gain set of a stage survives the corners")
        return g, sc

    t1 = stage(pool, pos_sets(START.KR, START.KW), seeds, corners=True)
    b1, _ = best_of(t1)
    md.append(markdown(f"Stage 1: position gains at KR {START.KR:g}, KW {START.KW:g} "
                       f"(seed {a.seed})", t1))
    t2 = stage(pool, [(b1[0], b1[1], kr, kw)
                      for kr, kw in itertools.product(*ATTITUDE_GRID.values())], seeds,
               corners=True)
    b2, _ = best_of(t2)
    md.append(markdown(f"Stage 2: attitude gains at Kx {b1[0]:g}, Kv {b1[1]:g} (seed {a.seed})", t2))
    t3 = stage(pool, pos_sets(b2[2], b2[3]), seeds, corners=True)
    chosen, s3 = best_of(t3)
    md.append(markdown(f"Stage 3: position gains at KR {b2[2]:g}, KW {b2[3]:g} (seed {a.seed})", t3))
    record.update(stage1=t1, stage2=t2, stage3=t3)
    check = [int(s) for s in a.check_seeds.split(",") if s.strip()]
    if check:
        top = [g for g in sorted(t3, key=lambda g: s3[g])[: a.check_top]
               if math.isfinite(s3[g])]
        tc = stage(pool, top, [a.seed] + check)
        sc = score(tc)
        chosen = min(sc, key=sc.get)
        md.append(markdown(f"Check: the best {len(top)} of stage 3, mean over seeds "
                           f"{[a.seed] + check}", tc, sc))
        record["check"] = tc
    md.append(f"**Chosen:** Kx {chosen[0]:g}, Kv {chosen[1]:g}, KR {chosen[2]:g}, "
              f"KW {chosen[3]:g}\n")
    extra = {}
    for r in (float(x) for x in a.rates.split(",") if x.strip()):
        extra[f"rate {r:g} Hz"] = {"rate": r}
    if a.ablate:
        extra["no drag feed-forward"] = {"drag_ff": False}
        extra["no angular feed-forward"] = {"angular_ff": False}
        extra["no measurement-time alignment"] = {"align": False}
        extra["no rate limit"] = {"rate_max": math.inf}
        extra["none of these four (Lee et al. as printed)"] = {
            "drag_ff": False, "angular_ff": False, "align": False, "rate_max": math.inf}
    if extra:
        rows = ["### Variants of the chosen gains (seed %d)" % a.seed, "",
                "| variant | helix m | lemniscate m | wind m |", "|---|---:|---:|---:|"]
        for label, opts in extra.items():
            t = stage(pool, [chosen], seeds, opts)[chosen]
            rows.append(f"| {label} | {t['helix']:.4f} | {t['lemniscate']:.4f} | {t['wind']:.4f} |")
            record[label] = t
        md.append("\n".join(rows) + "\n")
    if pool is not None:
        pool.close()
        pool.join()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    text = "# SE(3) gain sweep\n\n" + "\n".join(md)
    (out / "tune_se3.md").write_text(text)
    with open(out / "tune_se3.json", "w") as f:
        json.dump({k: {" ".join(f"{x:g}" for x in g) if isinstance(g, tuple) else g: v
                       for g, v in d.items()} for k, d in record.items()}, f, indent=1)
    print(text)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
