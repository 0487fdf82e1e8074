"""Like for like: mpcgen's QP against DAQP given the same problem, over several sequences.

mpcgen splits a controller's QP into independent blocks (the x-y QP into 2 blocks of 10
variables, the attitude QP into 3 of 15: the split is exact, H has exact zeros between them),
so DAQP is run on the same blocks (``daqp_blocks``: one DAQP problem per block, each warm
started from its own previous working set, instructions summed per instance) and, beside it,
on the whole QP (``daqp``). Every solver builds its linear term from the instance's
parameters inside the counted region, and every driver is compiled with the same flags.

HPIPM's dense QP solver (``hpipm_blocks``) and qpOASES (``qpoases_blocks``) are given the
same blocks the same way (:mod:`.acados_peers`).

The comparison runs on generated closed-loop sequences at several fractions of instances
with a bound active (by default about 40 % and 80 %) and several seeds, and on the further
distributions of :data:`DISTRIBUTIONS` (set-point steps, random initial states, the closed
loop at about 100 % active), first seed; per sequence and solver it reports the
instructions per solve (callgrind: mean, median, p99, max, and the mean over the instances
with a bound active), the wall time per solve (median, p99), the first-move error against
the high-accuracy reference, and the ratios of mpcgen's QP (both storage routes) to each
peer and to the best peer on the same blocks.
"""

from __future__ import annotations

import concurrent.futures as cf
import dataclasses
from pathlib import Path

import numpy as np

from mpcgen.bench.drivers import Driver
from mpcgen.bench.measure import profile, run_callgrind, run_timing
from mpcgen.bench.reference import accuracy, gradients, reference_plans
from mpcgen.bench.sequences import sequences_for
from mpcgen.bench.toolchain import BenchError, log
from mpcgen.config.types import Config
from mpcgen.laws import LawData

# The solvers of the comparison, and the pairs whose instruction ratios are reported.
COMPARED = ("mpcgen_qp", "mpcgen_qp_size", "daqp_blocks", "daqp", "hpipm_blocks",
            "qpoases_blocks")
BLOCK_PEERS = ("daqp_blocks", "hpipm_blocks", "qpoases_blocks")  # peers on the same blocks
RATIOS = (("mpcgen_qp", "daqp_blocks"), ("mpcgen_qp_size", "daqp_blocks"),
          ("mpcgen_qp", "daqp"), ("mpcgen_qp_size", "daqp"), ("mpcgen_qp", "hpipm_blocks"),
          ("mpcgen_qp", "qpoases_blocks"), ("mpcgen_qp", "best_blocks"))
LABELS = {"mpcgen_qp": "mpcgen QP", "mpcgen_qp_size": "QP, size route",
          "daqp_blocks": "DAQP, same blocks", "daqp": "DAQP, whole QP",
          "hpipm_blocks": "HPIPM dense, blocks", "qpoases_blocks": "qpOASES, blocks"}

# The distributions beyond the closed-loop fractions: (label, kind, target active fraction
# or None for the region as it is), run on the first seed of the comparison
DISTRIBUTIONS = (("set-point steps", "setpoint", 0.6),
                 ("random initial states", "random_initial", None),
                 ("closed loop, ~100 % active", "closed_loop", 0.99))


def _instr_stats(ir: np.ndarray, active: np.ndarray) -> dict:
    """Mean, median, p99, max of per-solve instructions, and the mean over the instances
    with a bound active and over those without."""
    return {"mean": float(ir.mean()), "median": float(np.median(ir)),
            "p99": float(np.percentile(ir, 99)), "max": float(ir.max()),
            "mean_active": float(ir[active].mean()) if active.any() else None,
            "mean_inactive": float(ir[~active].mean()) if (~active).any() else None}


def _one_sequence(datas: dict[str, LawData], drivers: dict[tuple, Driver], seqs: dict,
                  work: Path, ex: cf.Executor, reps: int = 3) -> dict:
    """Solutions, counts and accuracy of the compared solvers on one set of sequences."""
    work.mkdir(parents=True, exist_ok=True)
    jobs = {}
    for name, seq in seqs.items():
        inp = work / f"{name}.p.bin"
        np.ascontiguousarray(seq.params(), dtype=np.float64).tofile(inp)
        for solver in COMPARED:
            if (solver, name) not in drivers:
                continue
            drv = dataclasses.replace(drivers[(solver, name)], input=inp)
            jobs[(solver, name)] = (ex.submit(run_timing, drv, seq.n, 1, work),
                                    ex.submit(run_callgrind, drv, seq.n, work))
    out = {}
    for name, seq in seqs.items():
        d, s = datas[name], datas[name].spec
        got = {}
        for solver in COMPARED:
            if (solver, name) not in jobs:
                continue
            try:
                got[solver] = (jobs[(solver, name)][0].result(), jobs[(solver, name)][1].result())
            except BenchError as e:
                got[solver] = e
        ok = {k: v for k, v in got.items() if not isinstance(v, BenchError)}
        exact = [k for k in ok if k != "hpipm_blocks"] or list(ok)  # active-set solvers first
        ref, res = reference_plans(d, gradients(d, seq), [ok[k][0]["solution"] for k in exact])
        tol = 1e-9 * (1 + np.maximum(np.abs(d.lb), np.abs(d.ub)))
        active = np.any((ref <= d.lb + tol) | (ref >= d.ub - tol), axis=1)
        entry = {"active_fraction": float(active.mean()), "instances": seq.n,
                 "reference_kkt_max": float(res.max()), "solvers": {}, "ratios": {}}
        for solver, v in got.items():
            if isinstance(v, BenchError):
                entry["solvers"][solver] = {"available": False, "reason": str(v)}
                continue
            timing, ir = v
            acc = accuracy(timing["solution"][:, : s.nu], ref[:, : s.nu], s.u_max - s.u_min)
            us = timing["ns"] / 1e3
            entry["solvers"][solver] = {"available": True, "instructions": _instr_stats(ir, active),
                                        "time_us": {"median": float(np.median(us)),
                                                    "p99": float(np.percentile(us, 99))},
                                        "max_err_rel": acc["max_rel"],
                                        "iterations_mean": float(timing["iterations"].mean()),
                                        "status_max": int(timing["status"].max())}
        sv = entry["solvers"]
        peers = [sv[b] for b in BLOCK_PEERS if sv.get(b, {}).get("available")]
        if peers:  # the best peer on the same blocks, statistic by statistic
            sv["best_blocks"] = {"available": True, "derived": True, "instructions": {
                k: min(p["instructions"][k] for p in peers) if all(
                    p["instructions"][k] for p in peers) else None
                for k in ("mean", "p99", "max", "mean_active")}}
        for a, b in RATIOS:
            if sv.get(a, {}).get("available") and sv.get(b, {}).get("available"):
                ia, ib = sv[a]["instructions"], sv[b]["instructions"]
                entry["ratios"][f"{a}/{b}"] = {k: ia[k] / ib[k] for k in ("mean", "p99")
                                               if ia[k] and ib[k]}
                if ia["mean_active"] and ib["mean_active"]:
                    entry["ratios"][f"{a}/{b}"]["mean_active"] = ia["mean_active"] / ib["mean_active"]
        out[name] = entry
    return out


def run_compare(cfg: Config, datas: dict[str, LawData], drivers: dict[tuple, Driver],
                build: Path, n: int, fractions: tuple[float, ...], seeds: tuple[int, ...],
                profile_dir: Path | None = None,
                distributions: tuple = DISTRIBUTIONS) -> dict:
    """The comparison over every (active fraction, seed) of the closed loop, then every
    distribution of ``distributions`` on the first seed: a list of entries, each with its
    distribution, fraction target, seed and per-controller results (see
    :func:`_one_sequence`). With ``profile_dir``, the profiles of mpcgen's QP (both routes)
    on the closed-loop sequences of the largest fraction and the first seed go there as
    ``profile_NAME_SOLVER_active80.txt``."""
    runs, profiles = [], {}
    todo = [("closed loop", "closed_loop", frac, seed) for frac in fractions for seed in seeds]
    todo += [(label, kind, target, seeds[0]) for label, kind, target in distributions]
    with cf.ThreadPoolExecutor(max_workers=2) as ex:
        for label, kind, frac, seed in todo:
            what = f"{100 * frac:.0f} % active" if frac is not None else "region as it is"
            log(f"like for like: {label}, {what}, seed {seed}")
            got = sequences_for(cfg, n, seed, build, target=frac, kind=kind)
            seqs = {name: got[name] for name in cfg.controllers}
            work = build / "compare" / f"{kind}-a{frac}-s{seed}"
            res = _one_sequence(datas, drivers, seqs, work, ex)
            runs.append({"distribution": label, "kind": kind, "target_active": frac,
                         "seed": seed, "controllers": res})
            if (profile_dir is None or kind != "closed_loop" or frac != max(fractions)
                    or seed != seeds[0]):
                continue
            for name in seqs:
                for solver in ("mpcgen_qp", "mpcgen_qp_size"):
                    if (solver, name) not in drivers:
                        continue
                    drv = dataclasses.replace(drivers[(solver, name)],
                                              input=work / f"{name}.p.bin")
                    path = Path(profile_dir) / f"profile_{name}_{solver}_active{100 * frac:.0f}.txt"
                    try:
                        profile(drv, seqs[name].n, path)
                        profiles[f"{name}_{solver}_active{100 * frac:.0f}"] = str(path)
                    except BenchError as e:
                        log(f"profile of {solver} ({name}) failed: {e}")
    return {"solvers": list(COMPARED), "instances": n, "runs": runs, "profiles": profiles,
            "counted": "callgrind instructions of one solve, linear term built from p included",
            "timed": "wall time per solve (least over 3 repetitions), median and p99"}


def _k(v) -> str:
    """Instructions, in thousands above 10000."""
    if v is None:
        return "-"
    return f"{v / 1000:.1f}k" if v >= 10000 else f"{v:.0f}"


KIND_SHORT = {"closed_loop": "loop", "setpoint": "steps", "random_initial": "x0"}


def _row_head(run: dict, name: str, e: dict) -> str:
    """The first columns of a row: controller, distribution, active fraction, seed."""
    return (f"{name:<9} {KIND_SHORT.get(run.get('kind', 'closed_loop'), '?'):<5} "
            f"{100 * e['active_fraction']:>5.1f}% {run['seed']:>4} ")


def format_compare(cmp: dict) -> list[str]:
    """The tables of the comparison: instructions and wall time per solve, then the ratios."""
    shown = [s for s in COMPARED if any(run["controllers"][n]["solvers"].get(s, {}).get("available")
                                        for run in cmp["runs"] for n in run["controllers"])]
    head0 = f"{'controller':<9} {'dist':<5} {'active':>6} {'seed':>4} "
    lines = ["", "== like for like: instructions per solve (callgrind), every solver building its "
                 "linear term from p; mean / p99 (dist: loop = closed loop, steps = set-point "
                 "steps, x0 = random initial states) =="]
    lines.append(head0 + "".join(f"{LABELS[s]:>20}" for s in shown) + f"{'max err':>9}")
    for run in cmp["runs"]:
        for name, e in run["controllers"].items():
            row, errs = _row_head(run, name, e), []
            for s in shown:
                v = e["solvers"].get(s)
                if not v or not v.get("available"):
                    row += f"{'-':>20}"
                    continue
                i = v["instructions"]
                row += f"{_k(i['mean']) + ' / ' + _k(i['p99']):>20}"
                errs.append(v["max_err_rel"])
            row += f"{max(errs):>9.1e}" if errs else f"{'-':>9}"
            lines.append(row)
    lines += ["", "== like for like: wall time per solve on this host, µs, median / p99; first-move "
                  "error (of the range) against the reference =="]
    lines.append(head0 + "".join(f"{LABELS[s]:>26}" for s in shown))
    for run in cmp["runs"]:
        for name, e in run["controllers"].items():
            row = _row_head(run, name, e)
            for s in shown:
                v = e["solvers"].get(s)
                if not v or not v.get("available") or "time_us" not in v:
                    row += f"{'-':>26}"
                    continue
                tu = v["time_us"]
                row += f"{tu['median']:.2f} / {tu['p99']:.2f} ({v['max_err_rel']:.0e})".rjust(26)
            lines.append(row)
    lines += ["", "== like for like: instruction ratios, mean / p99 (mean over the instances with "
                  "a bound active) =="]
    short = {"mpcgen_qp": "QP", "mpcgen_qp_size": "QP size", "daqp_blocks": "DAQP",
             "daqp": "DAQP whole", "hpipm_blocks": "HPIPM", "qpoases_blocks": "qpOASES",
             "best_blocks": "best peer"}
    pairs = [(a, b) for a, b in RATIOS if b != "daqp"]
    lines.append(head0 + "".join(f"{short[a] + ' / ' + short[b]:>24}" for a, b in pairs))
    for run in cmp["runs"]:
        for name, e in run["controllers"].items():
            row = _row_head(run, name, e)
            for a, b in pairs:
                r = e["ratios"].get(f"{a}/{b}")
                cell = (f"{r['mean']:.2f} / {r['p99']:.2f} ({r.get('mean_active', 0):.2f})"
                        if r and "mean" in r and "p99" in r else "-")
                row += f"{cell:>24}"
            lines.append(row)
    lines.append("  (ratio < 1: mpcgen uses fewer instructions; every peer on the same blocks, DAQP "
                 "and qpOASES warm started per block from their previous working set, HPIPM from "
                 "its previous solution; best peer: the least of the three, statistic by "
                 "statistic)")
    return lines


def _worst(cmp: dict, name: str, key: str, limit: float, target: str) -> dict:
    """The target that ratio ``key`` of controller ``name`` is <= ``limit`` in mean and p99
    on every run; the worst figures and where in the detail."""
    rs = [(run, run["controllers"][name]["ratios"].get(key)) for run in cmp["runs"]]
    if any(r is None or "mean" not in r or "p99" not in r for _, r in rs):
        return {"target": target, "controller": name, "met": None,
                "detail": "a solver or instruction count unavailable"}
    wm = max(rs, key=lambda t: t[1]["mean"])
    wp = max(rs, key=lambda t: t[1]["p99"])

    def where(run):
        return (f"{run.get('distribution', 'closed loop')}, "
                f"{100 * run['controllers'][name]['active_fraction']:.0f} % active, "
                f"seed {run['seed']}")
    return {"target": target, "controller": name,
            "met": bool(wm[1]["mean"] <= limit and wp[1]["p99"] <= limit),
            "detail": f"worst mean {wm[1]['mean']:.2f}x ({where(wm[0])}), worst p99 "
                      f"{wp[1]['p99']:.2f}x ({where(wp[0])})"}


def compare_targets(cmp: dict) -> list[dict]:
    """Per controller: mpcgen's QP <= 0.5x DAQP on the same blocks and the size route's QP
    <= 1.0x, mean and p99, on every sequence of the comparison; mpcgen's QP <= 0.5x the best
    of DAQP, HPIPM and qpOASES on the same blocks; the first-move errors of every solver
    (mpcgen's within 1e-12 of the range). Worst ratios in the detail."""
    out = []
    names = list(cmp["runs"][0]["controllers"]) if cmp.get("runs") else []
    for name in names:
        for a, limit, what in (("mpcgen_qp", 0.5, "mpcgen QP (speed route)"),
                               ("mpcgen_qp_size", 1.0, "mpcgen QP (size route)")):
            out.append(_worst(cmp, name, f"{a}/daqp_blocks", limit,
                              f"{what} <= {limit}x DAQP on the same blocks (mean and p99, "
                              "every sequence)"))
        out.append(_worst(cmp, name, "mpcgen_qp/best_blocks", 0.5,
                          "mpcgen QP (speed route) <= 0.5x the best of DAQP, HPIPM, qpOASES on "
                          "the same blocks (mean and p99, every distribution)"))
        errs: dict[str, float] = {}
        for run in cmp["runs"]:
            for s, v in run["controllers"][name]["solvers"].items():
                if v.get("available") and "max_err_rel" in v:
                    errs[s] = max(errs.get(s, 0.0), v["max_err_rel"])
        own = [v for s, v in errs.items() if s.startswith("mpcgen")]
        if own:
            out.append({"target": "mpcgen QP first-move error <= 1e-12 of the range (both routes, "
                                  "every sequence); every peer's reported", "controller": name,
                        "met": bool(max(own) <= 1e-12),
                        "detail": ", ".join(f"{LABELS.get(s, s)} {v:.1e}" for s, v in errs.items())})
    return out
