"""``mpcgen bench CONFIG --public``: the public constrained benchmark (the inverted pendulum
on a cart with input and state constraints, :mod:`.public_problem`) at several horizons.

Per horizon N, on the same closed-loop instances in the same order, each solver warm started
along them: mpcgen's generated controller, DAQP on the same condensed QP, OSQP's generated C
(at its documented tolerances and at the loosest tightened ones whose first moves are within
1e-6 of the reference), and the code-generating peers of :mod:`.public_codegen`. Reported per
solver: time per solve (median, p99, max; least over the repetitions per instance),
instructions per solve (callgrind, median, p99, max), the first move's error against the
reference (max, p99; input units), and memory (text + rodata + data + bss of the solver's
objects at -O2, plus the workspace: the heap DAQP takes, the controller's workspace struct for
mpcgen; OSQP's, TinyMPC's and cvxpygen's workspaces are static data, already counted).
Results go to ``OUT/public.json``; :func:`format_public` prints the tables.
"""

from __future__ import annotations

import json
import platform
import shutil
import time
from pathlib import Path

import numpy as np

from mpcgen.bench import public_codegen
from mpcgen.bench.acados_peers import build_hpipm_public, build_qpoases_public, shared_lib_sizes
from mpcgen.bench.measure import run_callgrind, run_timing
from mpcgen.bench.public_peers import (
    DAQP_TUNED_LADDER,
    OSQP_DEFAULT,
    OSQP_TUNED_LADDER,
    build_daqp,
    build_mpcgen,
    build_osqp,
    heap_bytes,
    lib_sizes,
    object_sizes,
    sizeof_workspace,
)
from mpcgen.bench.public_problem import (
    ACCURACY,
    HORIZONS,
    Instances,
    accuracy,
    improve_references,
    instances,
    problem,
    tuned,
)
from mpcgen.bench.toolchain import BenchError, cc_version, log
from mpcgen.config.types import Config

CALLGRIND_BUDGET_S = 3.0  # solvers slower than this per sequence are timed, not counted
SLOW_SEQUENCE_S = 5.0  # ... and timed over one repetition only


def _stats(v: np.ndarray) -> dict:
    v = np.asarray(v, float)
    return {"median": float(np.median(v)), "p99": float(np.percentile(v, 99)),
            "max": float(v.max()), "mean": float(v.mean())}


def _cached_instances(prob, path: Path) -> Instances:
    """The instances of ``prob``, from ``path`` when it was made from the same problem."""
    key = f"{prob.cfg.sha256}/{prob.N}/v1"
    if path.exists():
        z = np.load(path, allow_pickle=False)
        if str(z["key"]) == key:
            return Instances(z["p"], z["plans"], z["residual"], list(z["scenario"]), z["active"])
    ins = instances(prob)
    np.savez(path, key=key, p=ins.p, plans=ins.plans, residual=ins.residual,
             scenario=np.array(ins.scenario), active=ins.active)
    return ins


def _measure(drv, ins: Instances, reps: int, io_dir: Path, callgrind: bool, nu: int,
             timed: dict | None = None) -> dict:
    """Times (or those of ``timed``, a run already made), accuracy, instructions."""
    if timed is None:  # one repetition first; the others only when they are quick
        timed = run_timing(drv, ins.n, 1, io_dir)
        if reps > 1 and timed["ns"].sum() < SLOW_SEQUENCE_S * 1e9:
            timed = run_timing(drv, ins.n, reps, io_dir)
    r = timed
    out = {"available": True, "time_ns": _stats(r["ns"]), "iterations": _stats(r["iterations"]),
           "status": sorted({int(s) for s in r["status"]}),
           "accuracy": accuracy(r["solution"], ins, nu)}
    if callgrind and r["ns"].sum() > CALLGRIND_BUDGET_S * 1e9:
        out["instructions_skipped"] = (f"the sequence takes {r['ns'].sum() / 1e9:.1f} s natively "
                                       "(callgrind would take ~50x that)")
    elif callgrind:
        out["instructions"] = _stats(run_callgrind(drv, ins.n, io_dir))
    return out


def run_horizon(cfg: Config, N: int, build: Path, cache: Path, peers: tuple[str, ...],
                reps: int, callgrind: bool) -> dict:
    """Every solver at horizon ``N``."""
    build.mkdir(parents=True, exist_ok=True)
    (build / "bin").mkdir(exist_ok=True)
    io_dir = build / "io"
    io_dir.mkdir(exist_ok=True)
    prob = problem(cfg, N)
    log(f"N = {N}: {prob.nz} variables, {prob.m} rows; closed-loop instances and references")
    ins = _cached_instances(prob, build / "instances.npz")
    io = {"p": io_dir / "p.bin", "problem": io_dir / "problem.bin"}
    np.ascontiguousarray(ins.p, dtype=np.float64).tofile(io["p"])
    np.zeros(1).tofile(io["problem"])
    nu = prob.data.spec.nu
    builders = {
        "mpcgen": lambda: build_mpcgen(prob, build, io),
        "daqp": lambda: build_daqp(prob, build, cache / "daqp", io),
        "osqp": lambda: build_osqp(prob, build, io, OSQP_DEFAULT["eps_abs"],
                                   OSQP_DEFAULT["max_iter"], "osqp"),
        "daqp_tuned": lambda: tuned(lambda t: build_daqp(prob, build, cache / "daqp", io, t,
                                                          "daqp_tuned"), DAQP_TUNED_LADDER,
                                    ins, io_dir, nu),
        "osqp_tuned": lambda: tuned(lambda t: build_osqp(prob, build, io, t, 50000, "osqp_tuned"),
                                    OSQP_TUNED_LADDER, ins, io_dir, nu),
        **public_codegen.builders(prob, build, io, ins, io_dir),
        "hpipm": lambda: build_hpipm_public(prob, build, io),
        "qpoases": lambda: build_qpoases_public(prob, build, io),
    }
    wanted = ["mpcgen"] + [s for s in builders if s != "mpcgen" and s.split("_")[0] in peers]
    solvers = {}
    for s in wanted:
        log(f"N = {N}: {s}")
        try:
            drv, info = builders[s]()
            res = _measure(drv, ins, reps, io_dir, callgrind, nu, info.pop("timing", None))
            res["info"] = info
            res["memory"] = _memory(s, drv, info, build, ins.n)
        except Exception as e:  # a solver that cannot be built or run is reported, with why
            reason = str(e) if isinstance(e, BenchError) else f"{type(e).__name__}: {e}"
            log(f"N = {N}: {s} unavailable: {reason}")
            res = {"available": False, "reason": reason}
        solvers[s] = res
        if s == "daqp":  # before the tolerance ladders: references from the exact solvers
            improve_references(prob, ins, list(_solutions(solvers, io_dir, prob.data.spec.name,
                                                           ins.n, prob.nz, EXACT).values()))
    h = {"N": N, "nz": prob.nz, "rows": prob.m, "instances": ins.n,
         "active_fraction": float(ins.active.mean()),
         "reference_kkt_max": float(ins.residual.max()), "solvers": solvers}
    return rescore(h, prob, ins, io_dir)


EXACT = ("mpcgen", "daqp", "daqp_tuned")  # active-set solvers: their sets give exact references


def _solutions(solvers: dict, io_dir: Path, name: str, n: int, nz: int, which=None) -> dict:
    """The plans of the last timing run of each available solver (``io_dir`` keeps them)."""
    out = {}
    for s, v in solvers.items():
        f = io_dir / f"{name}_{s}.time.bin"
        if v.get("available") and (which is None or s in which) and f.exists():
            out[s] = np.fromfile(f, dtype=np.float64)[: n * nz].reshape(n, nz)
    return out


def rescore(h: dict, prob, ins: Instances, io_dir: Path) -> dict:
    """The first moves' errors of every solver of horizon ``h`` against the references,
    improved first with the exact solvers' active sets (:func:`improve_references`)."""
    sols = _solutions(h["solvers"], io_dir, prob.data.spec.name, ins.n, prob.nz)
    changed = improve_references(prob, ins, [v for k, v in sols.items() if k in EXACT])
    h["references_from_solvers"] = changed
    for s, sol in sols.items():
        h["solvers"][s]["accuracy"] = accuracy(sol, ins, prob.data.spec.nu)
    return h


def _memory(solver: str, drv, info: dict, build: Path, n: int) -> dict:
    """Code and data bytes of the solver's objects (-O2) and its workspace."""
    dest = build / "obj" / solver
    shutil.rmtree(dest, ignore_errors=True)
    if solver == "mpcgen":
        sz = object_sizes(info["sources"], info["include"], dest, extra=("-std=c99",))
        ws = sizeof_workspace(info, build)
    elif solver.startswith("daqp"):
        sz, ws = lib_sizes(Path(info["lib_dir"])), heap_bytes(drv, n)
        sz = _plus(sz, driver_data_sizes(build, "daqp_data.h", ("cp_H", "cp_A"), dest))
    elif solver.startswith("osqp"):
        sz = object_sizes(info["sources"], info["include"], dest, extra=("-std=c99",))
        sz, ws = _plus(sz, driver_data_sizes(build, "osqp_data.h", (), dest)), 0
    elif solver in ("hpipm", "qpoases"):  # the wheels' whole shared libraries, and the data
        sz = _plus(shared_lib_sizes(info["libs"]),
                   driver_data_sizes(build, f"{solver}_data.h", ("cp_H", "cp_A"), dest))
        ws = 0
    else:
        sz, ws = public_codegen.memory(solver, drv, info, dest, n)
    total = sz["text"] + sz["rodata"] + sz["data"] + sz["bss"] + ws
    return dict(sz, workspace=ws, total=total)


def _plus(a: dict, b: dict) -> dict:
    out = {k: a[k] + b.get(k, 0) for k in ("text", "rodata", "data", "bss")}
    out["text_rodata"] = out["text"] + out["rodata"]
    return out


def driver_data_sizes(build: Path, header: str, arrays: tuple[str, ...], dest: Path) -> dict:
    """Sections of what DAQP's and OSQP's drivers add to the solver: the matrices of the
    linear term and the sides and ``cp_build`` (mpcgen's K and E are in its own objects),
    and for DAQP the QP's H and A it is set up with (OSQP's generated code has its own)."""
    src = dest / "driver_data.c"
    dest.mkdir(parents=True, exist_ok=True)
    keep = "".join(f"const double *cp_keep_{a} = {a};\n" for a in arrays)
    src.write_text(f'#include "{build / "bin" / header}"\n{keep}'
                   "void cp_keep(const double *p, double *f, double *lo, double *hi)\n"
                   "{\n    cp_build(p, f, lo, hi);\n}\n")
    return object_sizes([str(src)], [], dest / "dd", extra=("-std=c99",))


def run_public(cfg: Config, out: Path, build: Path, horizons=HORIZONS,
               peers=("daqp", "osqp", "tinympc", "cvxpygen"), reps: int = 10,
               callgrind: bool = True, cache: Path | None = None) -> dict:
    """The public benchmark at every horizon; writes ``out/public.json``."""
    t0 = time.monotonic()
    out, build = Path(out).resolve(), Path(build).resolve()
    cache = Path(cache).resolve() if cache else build / "cache"
    out.mkdir(parents=True, exist_ok=True)
    if callgrind and not shutil.which("valgrind"):
        callgrind = False
    rep = {"config": cfg.name, "config_sha256": cfg.sha256,
           "machine": {"platform": platform.platform(), "cc": cc_version()},
           "settings": {"reps": reps, "callgrind": callgrind, "accuracy_target": ACCURACY,
                        "flags": "-O2 -g -std=c99 (drivers and solvers)"},
           "horizons": [run_horizon(cfg, N, build / f"N{N}", cache, tuple(peers), reps, callgrind)
                        for N in horizons]}
    rep["targets"] = targets(rep)
    rep["elapsed_s"] = round(time.monotonic() - t0, 1)
    (out / "public.json").write_text(json.dumps(rep, indent=2) + "\n")
    return rep


def targets(rep: dict) -> list[dict]:
    """mpcgen fastest (median and p99 instructions, else time) and smallest on every N, and
    its cost growing no faster than DAQP's with N."""
    out = []
    hs = rep["horizons"]
    for h in hs:
        sv = {k: v for k, v in h["solvers"].items() if v.get("available")}
        me = sv.get("mpcgen")
        if me is None:
            continue
        key = "instructions" if "instructions" in me else "time_ns"
        for stat in ("median", "p99"):
            beaten = [k for k, v in sv.items() if k != "mpcgen" and key in v
                      and v[key][stat] < me[key][stat]]
            out.append({"target": f"N={h['N']}: mpcgen fastest ({key} {stat})",
                        "met": not beaten, "beaten_by": beaten})
        smaller = [k for k, v in sv.items() if k != "mpcgen" and v["memory"]["total"] < me["memory"]["total"]]
        out.append({"target": f"N={h['N']}: mpcgen smallest (memory)", "met": not smaller,
                    "beaten_by": smaller})
    pts = [(h["N"], h["solvers"]["mpcgen"], h["solvers"].get("daqp", {})) for h in hs
           if h["solvers"].get("mpcgen", {}).get("available") and h["solvers"].get("daqp", {}).get("available")]
    if len(pts) >= 2 and all("instructions" in a and "instructions" in b for _, a, b in pts):
        g_me = pts[-1][1]["instructions"]["median"] / pts[0][1]["instructions"]["median"]
        g_dq = pts[-1][2]["instructions"]["median"] / pts[0][2]["instructions"]["median"]
        out.append({"target": f"mpcgen's median instructions grow no faster than DAQP's from "
                    f"N={pts[0][0]} to N={pts[-1][0]}", "met": g_me <= g_dq,
                    "mpcgen_growth": g_me, "daqp_growth": g_dq})
    return out


def format_public(rep: dict) -> str:
    """The tables of the public benchmark (markdown)."""
    lines = ["Public constrained benchmark (inverted pendulum on a cart), per solve: time "
             "(ns, least of the repetitions), instructions (callgrind), first-move error "
             "(max over the instances, input units), memory (bytes).", "",
             "| N | solver | time median / p99 / max | instructions median / p99 / max | "
             "error max | memory (code+data, workspace) |", "|---|---|---|---|---|---|"]
    for h in rep["horizons"]:
        for s, v in h["solvers"].items():
            if not v.get("available"):
                lines.append(f"| {h['N']} | {s} | unavailable: {v['reason'][:120]} | | | |")
                continue
            t, m = v["time_ns"], v["memory"]
            ins = v.get("instructions")
            ic = (f"{ins['median']:.0f} / {ins['p99']:.0f} / {ins['max']:.0f}" if ins else "-")
            lines.append(f"| {h['N']} | {s} | {t['median']:.0f} / {t['p99']:.0f} / {t['max']:.0f} | "
                         f"{ic} | {v['accuracy']['max']:.1e} | {m['total']} "
                         f"({m['total'] - m['workspace']}, {m['workspace']}) |")
    lines += ["", "Targets:"]
    for t in rep.get("targets", []):
        extra = f" (beaten by {', '.join(t['beaten_by'])})" if t.get("beaten_by") else ""
        if "mpcgen_growth" in t:
            extra = f" (x{t['mpcgen_growth']:.2f} vs DAQP x{t['daqp_growth']:.2f})"
        lines.append(f"- [{'met' if t['met'] else 'NOT met'}] {t['target']}{extra}")
    return "\n".join(lines)
