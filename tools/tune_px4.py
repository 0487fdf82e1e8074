"""Tune the PX4-style baseline (:mod:`firmware_sim.flight.px4`), and the SE(3) integral gain of
``se3i``, by a documented sweep.

Start: PX4's default parameters (:data:`firmware_sim.flight.px4.PX4_DEFAULTS`). Stages, each at the
best of the previous ones:

1. inner loops: the rate PID scaled as a whole (P, I, D of roll and pitch) together with the
   attitude P of roll and pitch (:data:`INNER`, one diagonal: the inner loops stiffened
   together, the attitude loop staying about 6x slower than the rate loop);
2. position and velocity P (``MPC_XY_P``, ``MPC_XY_VEL_P_ACC``: :data:`XY_GAINS`, a
   diagonal from the defaults past the tops of PX4's parameter ranges);
3. velocity I (``MPC_XY_VEL_I_ACC``; D stays PX4's 0.2);
4. the vertical gains (``MPC_Z_P``, ``MPC_Z_VEL_P_ACC``) together;
5. (``se3i``) the SE(3) integral gain ``Ki`` at the SE(3) defaults.

Every set flies a mix of the gentle and the aggressive scenarios (:data:`MIX`: the first 10 s
of the helix, whose start at rest behind a moving reference is the hardest part, 6 s of the
lemniscate, the wind hover into the gust (16 s: 9 s of gust), the first 10 s of the fast
figure-eight (its ramp and the fastest half lap), the whole step-climb and minimum-snap path;
seed 0 by default) and two robustness corners of ``tools/tune_se3.py`` (plant mass x0.8 with
inertia x1.3, mass x1.2 with inertia x0.7: the extreme ratios of inertia to mass; the
controller nominal, the first 4 s of the helix). The durations and grids are cut so that a
sweep runs in about 20 minutes on two free cores; the results fly the full scenarios.
Criterion (that of ``tune_se3.py``): a set that crashes in a corner is out; a set's score is
its worst ratio, over the scenarios, of its 3-D RMSE to the best surviving set's of the stage;
lowest wins. ``--check-seeds`` re-ranks the
best sets of the last PX4 stage on more seeds.

    PYTHONPATH=. python tools/tune_px4.py config.toml [--workers 2] [--out out/tune_px4]

writes ``tune_px4.md`` and ``tune_px4.json`` to ``--out``; ``--ablate`` adds flights of the
chosen set with the state prediction and without the acceleration feed-forward (no corners);
the best of those variants is what ``px4`` flies (stages 1-4 fly with the prediction on, the
structure the sweep started from; the variants then show it costs on five scenarios and ties
on the wind). The SE(3) integral stage flies no corners either.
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

from firmware_sim.flight.px4 import PX4, PX4_DEFAULTS, Params
from firmware_sim.flight.se3 import SE3
from firmware_sim.harness import fly
from firmware_sim.metrics import rmse_xyz
from firmware_sim.scenarios import scenario as make_scenario
from mpcgen.config import ConfigError, load

MIX = {"helix": 10.0, "lemniscate": 6.0, "wind": 16.0, "figure8_fast": 10.0,
       "step_climb": None, "minsnap_gates": None}  # scenario: duration (None: all of it)
CORNERS = ((0.8, 1.3), (1.2, 0.7))  # (mass, inertia) factors: the two extreme ratios
CORNER_S = 4.0
INNER = ((1.0, 6.5), (1.5, 9.0), (2.0, 12.0))  # (rate PID scale, attitude P): one diagonal
# (MPC_XY_P, MPC_XY_VEL_P_ACC): PX4's defaults, up to its parameter ranges' tops (2, 5) and
# beyond, towards the stiffness of the tuned SE(3) (Kx 36 = 3.6 x 10, Kv 10)
XY_GAINS = ((0.95, 1.8), (1.5, 3.0), (2.0, 5.0), (2.5, 6.0), (3.0, 7.0), (3.5, 8.5), (4.0, 10.0))
XY_VEL_I = (0.4, 1.5, 4.0)
Z_GAINS = ((1.0, 4.0), (2.0, 6.0))  # (MPC_Z_P, MPC_Z_VEL_P_ACC)
SE3_KI = (0.0, 10.0, 30.0)  # Ki 0: se3 itself

_CFG: dict = {}


def _init(path: str) -> None:
    _CFG["cfg"] = load(path)


def with_rate_scale(P: Params, k: float) -> Params:
    """``P`` with the roll and pitch rate PID (P, I, D) scaled by ``k``."""
    def sc(v):
        return (v[0] * k, v[1] * k, v[2])
    return dataclasses.replace(P, rate_p=sc(P.rate_p), rate_i=sc(P.rate_i), rate_d=sc(P.rate_d))


def controller(cfg, sc, kind: str, spec: dict):
    """The flight controller of a job: ``("px4", {"params": Params, **options})`` or
    ``("se3i", {"Ki": ...})``."""
    if kind == "px4":
        spec = dict(spec)
        return PX4(cfg, sc, spec.pop("params"), **spec)
    return SE3(cfg, sc, integral=spec["Ki"], name="se3i")


def fly_one(job) -> dict:
    """Fly one (label, kind, spec, scenario, seed, corner) job: its 3-D RMSE (inf: crashed)."""
    label, kind, spec, scen, seed, corner = job
    cfg = pcfg = _CFG["cfg"]
    sc = make_scenario(scen, cfg.sim, CORNER_S if corner else MIX[scen])
    if corner:  # the plant off nominal, the controller nominal
        v = cfg.vehicle
        pcfg = dataclasses.replace(cfg, vehicle=dataclasses.replace(
            v, mass=v.mass * corner[0], inertia=tuple(np.array(v.inertia) * corner[1])))
    log = fly(pcfg, sc, controller(cfg, sc, kind, spec), seed=seed)
    C = log.columns
    e = rmse_xyz(np.column_stack([C["x_ref"], C["y_ref"], C["z_ref"]]),
                 np.column_stack([C["x"], C["y"], C["z"]]))
    xyz = e["xyz"] if log.crashed_t is None and math.isfinite(e["xyz"]) else math.inf
    sys.stderr.write(f"{label} {scen} seed {seed} {corner or ''} {xyz:.4f}\n")
    return {"label": label, "scenario": scen, "seed": seed, "corner": corner, "xyz": xyz}


_CACHE: dict = {}  # job key -> result, from and to --out/flights.jsonl (a rerun resumes)


def _key(job) -> str:
    label, kind, spec, scen, seed, corner = job
    return repr((kind, sorted((k, repr(v)) for k, v in spec.items()), scen, MIX.get(scen),
                 seed, corner, CORNER_S if corner else None))


def stage(pool, sets: dict, seeds, corners: bool = True) -> dict:
    """``{label: {scenario: seed-mean 3-D RMSE, "corners": worst (inf if any crashed)}}`` of
    ``sets`` (``{label: (kind, spec)}``)."""
    jobs = [(lb, *ks, s, k, None) for lb, ks in sets.items() for s in MIX for k in seeds]
    if corners:
        jobs += [(lb, *ks, "helix", seeds[0], c) for lb, ks in sets.items() for c in CORNERS]
    out: dict = {lb: {s: [] for s in (*MIX, "corners")} for lb in sets}
    todo = [j for j in jobs if _key(j) not in _CACHE]
    flown = pool.imap(fly_one, todo) if pool is not None else map(fly_one, todo)
    for j, r in zip(todo, flown):
        _CACHE[_key(j)] = r
        if _CACHE.get("_file"):
            with open(_CACHE["_file"], "a") as f:
                f.write(json.dumps({"key": _key(j), "xyz": r["xyz"]}) + "\n")
    for j in jobs:
        out[j[0]]["corners" if j[5] else j[3]].append(_CACHE[_key(j)]["xyz"])
    return {lb: {s: (max(v) if s == "corners" else float(np.mean(v))) for s, v in d.items() if v}
            for lb, d in out.items()}


def score(table: dict) -> dict:
    """``{label: worst ratio to the best over the scenarios}``; a set that crashed in a
    corner or a scenario scores infinity and does not set the best."""
    ok = {g: r for g, r in table.items()
          if all(math.isfinite(v) for v in r.values())}
    best = {s: min((r[s] for r in ok.values()), default=math.inf) for s in MIX}
    return {g: (max(r[s] / best[s] for s in MIX) if g in ok else math.inf)
            for g, r in table.items()}


def markdown(title: str, table: dict, sc: dict | None = None) -> str:
    sc = sc if sc is not None else score(table)
    corners = any("corners" in r for r in table.values())
    head = "| set | " + " | ".join(f"{s} m" for s in MIX) + (" | corners worst m" if corners else "")
    rows = [f"### {title}", "", head + " | worst ratio |",
            "|---|" + "---:|" * (len(MIX) + corners + 1)]

    def f(v):
        return f"{v:.4f}" if math.isfinite(v) else "crash"
    for g in sorted(table, key=lambda g: sc[g]):
        r = table[g]
        cells = [f(r[s]) for s in MIX] + ([f(r["corners"])] if corners else [])
        rows.append(f"| {g} | " + " | ".join(cells) + f" | {sc[g]:.3f} |")
    return "\n".join(rows) + "\n"


def best_of(table: dict) -> str:
    sc = score(table)
    g = min(sc, key=sc.get)
    if not math.isfinite(sc[g]):
        raise SystemExit("mpcgen: error: no set of a stage survives the corners")
    return g


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="tools/tune_px4.py", description=__doc__.split("\n")[0])
    p.add_argument("config")
    p.add_argument("--seed", type=int, default=0, help="seed of the sweep (default 0)")
    p.add_argument("--check-seeds", dest="check_seeds", default="",
                   help="seeds for re-ranking the best sets (default none)")
    p.add_argument("--check-top", dest="check_top", type=int, default=2)
    p.add_argument("--ablate", action="store_true",
                   help="fly the chosen set without prediction / feed-forward")
    p.add_argument("--no-se3i", dest="se3i", action="store_false",
                   help="skip the SE(3) integral-gain stage")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--out", default="out/tune_px4")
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
    md, record, params = [], {}, {}
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    cache = out / "flights.jsonl"
    if cache.exists():
        for line in cache.read_text().splitlines():
            d = json.loads(line)
            _CACHE[d["key"]] = {"xyz": d["xyz"], "scenario": None, "corner": None}
    _CACHE["_file"] = str(cache)

    def px4_sets(items):
        out = {}
        for lb, P in items:
            params[lb] = P
            out[lb] = ("px4", {"params": P, "predict": True})  # stages: prediction on
        return out

    def run(title, sets):
        t = stage(pool, sets, seeds)
        md.append(markdown(title, t))
        record[title] = t
        return best_of(t), t

    P0 = PX4_DEFAULTS
    b1, _ = run("Stage 1: rate PID scale with attitude P (roll, pitch), PX4 defaults elsewhere",
                px4_sets((f"rate x{k:g}, att P {ap:g}", dataclasses.replace(
                    with_rate_scale(P0, k), att_p=(ap, ap, P0.att_p[2]))) for k, ap in INNER))
    P1 = params[b1]
    b2, _ = run(f"Stage 2: MPC_XY_P, MPC_XY_VEL_P_ACC at {b1}",
                px4_sets((f"xy P {kp:g}, vel P {kv:g}", dataclasses.replace(
                    P1, xy_p=kp, xy_vel_p=kv)) for kp, kv in XY_GAINS))
    P2 = params[b2]
    b3, _ = run(f"Stage 3: MPC_XY_VEL_I_ACC at {b2}",
                px4_sets((f"vel I {ki:g}", dataclasses.replace(P2, xy_vel_i=ki))
                         for ki in XY_VEL_I))
    P3 = params[b3]
    b4, t4 = run(f"Stage 4: MPC_Z_P, MPC_Z_VEL_P_ACC at {b3}",
                 px4_sets((f"z P {zp:g}, z vel P {zv:g}", dataclasses.replace(
                     P3, z_p=zp, z_vel_p=zv)) for zp, zv in Z_GAINS))
    chosen = b4
    check = [int(s) for s in a.check_seeds.split(",") if s.strip()]
    if check:  # the best of stages 3 and 4 on more seeds
        pool_t = {**record[f"Stage 3: MPC_XY_VEL_I_ACC at {b2}"], **t4}
        sc = score(pool_t)
        top = [g for g in sorted(pool_t, key=lambda g: sc[g])[: a.check_top]
               if math.isfinite(sc[g])]
        tc = stage(pool, {g: ("px4", {"params": params[g], "predict": True}) for g in top},
                   seeds + check,
                   corners=False)
        chosen = min(score(tc), key=score(tc).get)
        md.append(markdown(f"Check: the best {len(top)} of stages 3-4, mean over seeds "
                           f"{seeds + check}", tc))
        record["check"] = tc
    Pc = params[chosen]
    md.append(f"**Chosen:** {chosen}: ``{Pc}``\n")
    if a.ablate:
        variants = {"chosen": {"predict": True}, "no prediction": {"predict": False},
                    "no acceleration feed-forward": {"ff_acc": False, "predict": True}}
        t = stage(pool, {lb: ("px4", {"params": Pc, **o}) for lb, o in variants.items()}, seeds,
                  corners=False)
        md.append(markdown(f"Variants of the chosen set (seed {a.seed})", t))
        record["variants"] = t
        md.append(f"**Flown (the best variant):** {best_of(t)}\n")
    if a.se3i:
        t = stage(pool, {f"Ki {k:g}": ("se3i", {"Ki": k}) for k in SE3_KI}, seeds,
                  corners=False)
        md.append(markdown("Stage 5: the SE(3) integral gain Ki (s^-3) at the SE(3) defaults", t))
        record["se3i"] = t
    if pool is not None:
        pool.close()
        pool.join()
    text = "# PX4-style gain sweep\n\n" + "\n".join(md)
    (out / "tune_px4.md").write_text(text)
    with open(out / "tune_px4.json", "w") as f:
        json.dump(record, f, indent=1)
    print(text)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
