"""Summaries of the benchmark's measurements: statistics per solver (times, instructions,
accuracy, statuses), ratios to mpcgen's QP, the targets, and the printed tables."""

from __future__ import annotations

import numpy as np

from mpcgen.bench.compare import format_compare
from mpcgen.bench.reference import accuracy
from mpcgen.bench.sizes import OPTS

SOLVERS = ("mpcgen_explicit", "mpcgen_qp", "mpcgen_explicit_size", "mpcgen_qp_size",
           "daqp_blocks", "daqp", "hpipm_blocks", "qpoases_blocks", "acados_pc", "acados_fc",
           "osqp", "python", "plain_loop")
LABELS = {
    "mpcgen_explicit": "mpcgen explicit",
    "mpcgen_qp": "mpcgen QP",
    "mpcgen_explicit_size": "  explicit, size",
    "mpcgen_qp_size": "  QP, size route",
    "daqp_blocks": "DAQP, same blocks",
    "daqp": "DAQP, whole QP",
    "hpipm_blocks": "HPIPM dense, blocks",
    "qpoases_blocks": "qpOASES, blocks",
    "acados_pc": "acados OCP, part.",
    "acados_fc": "acados OCP, full",
    "osqp": "OSQP codegen",
    "python": "Python reference",
    "plain_loop": "plain C loop (K)",
}


def _stats_us(ns: np.ndarray, seq_mean_ns: float) -> dict:
    us = np.asarray(ns, float) / 1e3
    return {"median": float(np.median(us)), "p99": float(np.percentile(us, 99)),
            "max": float(us.max()), "mean_seq": seq_mean_ns / 1e3, "mean": float(us.mean())}


def _stats_instr(ir: np.ndarray) -> dict:
    return {"mean": float(ir.mean()), "p99": float(np.percentile(ir, 99)),
            "max": float(ir.max()), "min": float(ir.min()), "median": float(np.median(ir))}


def _first_moves(result: dict, nu: int) -> np.ndarray:
    return result["solution"][:, :nu]


def summarize(name, data, seq, runs, instr, ref, ref_unc, ref_res) -> dict:
    """The report entry of one controller: per solver its time statistics, statuses,
    accuracy against the reference plans and instruction counts."""
    s = data.spec
    span = s.u_max - s.u_min
    out = {}
    for solver, r in runs.items():
        if r.get("available") is False:
            out[solver] = r
            continue
        entry = {"available": True, "time_us": _stats_us(r["ns"], r["seq_mean_ns"]),
                 "clock_overhead_ns": r["clock_overhead_ns"]}
        unconstrained = solver in ("mpcgen_explicit", "mpcgen_explicit_size", "plain_loop")
        u_ref = ref_unc if unconstrained else ref[:, : s.nu]
        entry["accuracy"] = accuracy(_first_moves(r, s.nu), u_ref, span)
        entry["accuracy"]["against"] = "unconstrained optimum" if unconstrained else "QP optimum"
        if not unconstrained:
            z = r["solution"]
            entry["accuracy"]["plan_max_rel"] = float((np.abs(z - ref) / np.tile(span, s.N)).max())
        it = r["iterations"]
        entry["iterations"] = {"mean": float(it.mean()), "max": int(it.max())}
        vals, cnt = np.unique(r["status"], return_counts=True)
        entry["status_counts"] = {str(int(v)): int(c) for v, c in zip(vals, cnt)}
        if solver in instr:
            ir = instr[solver]
            entry["instructions"] = _stats_instr(ir) if isinstance(ir, np.ndarray) else ir
        out[solver] = entry
    qp = out.get("mpcgen_qp", {})
    ratios = {}
    for solver, e in out.items():
        if not e.get("available") or not qp.get("available"):
            continue
        r = {}
        for k in ("median", "p99", "max", "mean_seq"):
            if qp["time_us"][k] > 0:
                r[f"time_{k}"] = e["time_us"][k] / qp["time_us"][k]
        qi, ei = qp.get("instructions"), e.get("instructions")
        if isinstance(qi, dict) and isinstance(ei, dict) and "mean" in qi and "mean" in ei:
            r["instr_mean"] = ei["mean"] / qi["mean"]
            r["instr_p99"] = ei["p99"] / qi["p99"]
        ratios[solver] = r
    tol = 1e-9 * (1 + np.maximum(np.abs(data.lb), np.abs(data.ub)))
    active = np.any((ref <= data.lb + tol) | (ref >= data.ub - tol), axis=1)
    return {
        "dims": {"nx": s.nx, "nu": s.nu, "ny": s.ny, "N": s.N, "nz": data.nz,
                 "np": data.n_param, "cond_H": float(data.cond_H)},
        "instances": seq.n, "source": seq.source, "sequence_meta": seq.meta,
        "active_fraction": float(active.mean()),
        "reference": {"kkt_residual_max": float(ref_res.max()),
                      "method": "best active set of the solvers' plans, re-solved in extended "
                                "precision (iterative refinement), KKT-checked"},
        "solvers": out, "ratios_vs_mpcgen_qp": ratios,
    }


def evaluate_targets(results: dict, sizes: dict) -> list[dict]:
    """The targets on the main sequence (accuracy, OSQP, explicit law, code size), each
    met / missed / unknown, with the figures; those against DAQP are in :mod:`.compare`."""
    t = []
    for name, r in results.items():
        sv = r["solvers"]
        qp, dq, oq = sv.get("mpcgen_qp", {}), sv.get("daqp_blocks", {}), sv.get("osqp", {})
        ex, pl = sv.get("mpcgen_explicit", {}), sv.get("plain_loop", {})

        def instr(e, k):
            i = e.get("instructions") if e.get("available") else None
            return i.get(k) if isinstance(i, dict) else None

        qm = instr(qp, "mean")
        if qp.get("available") and dq.get("available"):
            acc_q = qp["accuracy"]["max_rel"]
            acc_d = dq["accuracy"]["max_rel"]
            t.append({"target": "mpcgen QP first-move error <= max(DAQP's, 1e-9) (rel. to range)",
                      "controller": name, "met": bool(acc_q <= max(acc_d, 1e-9)),
                      "detail": f"max rel error {acc_q:.2g} vs DAQP (same blocks) {acc_d:.2g}"})
        if qp.get("available") and oq.get("available"):
            rt = oq["time_us"]["median"] / max(qp["time_us"]["median"], 1e-12)
            ri = (instr(oq, "mean") / qm) if (qm and instr(oq, "mean")) else None
            met = ri >= 10 if ri is not None else rt >= 10  # instructions when counted
            t.append({"target": "mpcgen QP >= 10x faster than OSQP generated C", "controller": name,
                      "met": bool(met),
                      "detail": f"median time ratio {rt:.1f}x"
                                + (f", mean instructions ratio {ri:.1f}x" if ri else "")})
        else:
            t.append({"target": "mpcgen QP >= 10x faster than OSQP generated C", "controller": name,
                      "met": None, "detail": "OSQP unavailable"})
        for ac in ("acados_pc", "acados_fc"):
            a = sv.get(ac, {})
            target = f"mpcgen QP <= 0.2x {LABELS[ac].strip()} per solve (mean and p99 instructions)"
            am, ap, qp99 = instr(a, "mean"), instr(a, "p99"), instr(qp, "p99")
            if not (qm and am and ap and qp99):
                t.append({"target": target, "controller": name, "met": None,
                          "detail": a.get("reason", "instruction counts unavailable")})
                continue
            t.append({"target": target, "controller": name,
                      "met": bool(qm / am <= 0.2 and qp99 / ap <= 0.2),
                      "detail": f"mean {qm / am:.3f}x, p99 {qp99 / ap:.3f}x; acados first-move "
                                f"error {a['accuracy']['max_rel']:.1e}"})
        em, pm = instr(ex, "mean"), instr(pl, "mean")
        if em is None or pm is None:
            t.append({"target": "explicit <= plain C loop over the gain (instructions)",
                      "controller": name, "met": None, "detail": "instruction counts unavailable"})
        else:
            t.append({"target": "explicit <= plain C loop over the gain (instructions)",
                      "controller": name, "met": bool(em <= pm),
                      "detail": f"mean {em:.0f} vs plain loop {pm:.0f} ({em / pm:.2f}x)"})
    t += _size_targets(sizes)
    return t


def _fmt(v, kind="us"):
    if v is None:
        return "-"
    if kind == "us":
        return f"{v:.3f}" if v < 10 else f"{v:.1f}"
    if kind == "instr":
        return f"{v / 1000:.1f}k" if v >= 10000 else f"{v:.0f}"
    if kind == "err":
        return "0" if v == 0 else f"{v:.1e}"
    if kind == "x":
        return f"{v:.2f}x" if v < 100 else f"{v:.0f}x"
    return str(v)


def _size_cell(t: dict | None) -> str:
    """'text+rodata (data+bss)' of one size entry, or '-'."""
    return f"{t['text_rodata']} ({t['data'] + t['bss']})" if t else "-"


def format_tables(report: dict) -> str:
    """The report of ``mpcgen bench`` as text tables (per-solve time, accuracy, sizes, targets)."""
    lines = []
    head = (f"{'solver':<18} {'median':>8} {'p99':>8} {'max':>8} {'mean':>8} "
            f"{'instr':>8} {'instr':>8} {'max err':>8} {'off':>5} {'x QP':>7} {'x QP':>7}")
    head2 = (f"{'':<18} {'µs':>8} {'µs':>8} {'µs':>8} {'µs':>8} {'mean':>8} {'p99':>8} "
             f"{'rel':>8} {'%':>5} {'median':>7} {'instr':>7}")
    for name, r in report["controllers"].items():
        d = r["dims"]
        lines += ["", f"== {name}: nz {d['nz']}, np {d['np']}, {r['instances']} instances "
                      f"({r['source']}), bounds active at the optimum in "
                      f"{100 * r['active_fraction']:.1f} % ==", head, head2]
        for solver in SOLVERS:
            e = r["solvers"].get(solver)
            if e is None:
                continue
            if not e.get("available"):
                reason = str(e.get("reason", "?"))
                reason = reason if len(reason) <= 110 else reason[:107] + "..."
                lines.append(f"{LABELS[solver]:<18} unavailable: {reason}")
                continue
            tu, ins, acc = e["time_us"], e.get("instructions"), e["accuracy"]
            ins = ins if isinstance(ins, dict) and "mean" in ins else {}
            rat = r["ratios_vs_mpcgen_qp"].get(solver, {})
            lines.append(
                f"{LABELS[solver]:<18} {_fmt(tu['median']):>8} {_fmt(tu['p99']):>8} "
                f"{_fmt(tu['max']):>8} {_fmt(tu['mean']):>8} "
                f"{_fmt(ins.get('mean'), 'instr'):>8} {_fmt(ins.get('p99'), 'instr'):>8} "
                f"{_fmt(acc['max_rel'], 'err'):>8} {100 * acc['frac_off']:>5.1f} "
                f"{_fmt(rat.get('time_median'), 'x'):>7} {_fmt(rat.get('instr_mean'), 'x'):>7}")
        lines.append("  (explicit and plain loop: error against the unconstrained optimum; "
                     "others against the QP optimum)")
        lines.append("  (µs: per solve, least over the repetitions, clock-pair cost subtracted; "
                     "wall times on a shared host vary, instructions do not)")
    sz = report.get("sizes", {})
    if sz.get("mpcgen"):
        lines += ["", "== code size: text+rodata bytes (data+bss) per object; workspace bytes =="]
        keys = [f"{p}{o}" for p in ("double", "float") for o in OPTS]
        lines.append(f"{'':<22}" + "".join(f"{k:>16}" for k in keys) + f"{'workspace d/f':>16}")
        names = list(report["controllers"])
        mp = sz["mpcgen"]
        for n in names + sorted(mp[keys[0]]["shared"]):
            row = f"{n:<22}"
            for k in keys:
                o = mp.get(k, {}).get("objects", {}).get(n)
                row += f"{_size_cell(o):>16}"
            wb = sz.get("workspace_bytes", {}).get(n)
            row += f"{(str(wb['double']) + '/' + str(wb['float'])) if wb else '(shared)':>16}"
            lines.append(row)
        totals = (("mpcgen total", mp), ("mpcgen total, size", sz.get("mpcgen_size_route")))
        for label, per in totals:
            if per:
                cells = "".join(f"{_size_cell(per[k]['total']):>16}" for k in keys)
                lines.append(f"{label:<22}{cells}")
        if isinstance(sz.get("osqp"), dict) and sz["osqp"].get("available") is False:
            lines.append(f"{'OSQP codegen':<22} unavailable: {sz['osqp']['reason']}")
        else:
            for n, per in sz.get("osqp", {}).items():
                row = f"{'OSQP ' + n:<22}"
                for k in keys:
                    t = per.get(k, {}).get("total")
                    row += f"{_size_cell(t):>16}"
                wd = per.get("double-O2", {}).get("workspace_data_bss")
                row += f"{str(wd) if wd is not None else '-':>16}"
                lines.append(row)
        if isinstance(sz.get("daqp"), dict) and "double-Os" in sz["daqp"]:
            row = f"{'DAQP library':<22}"
            for k in keys:
                t = sz["daqp"].get(k, {}).get("total")
                row += f"{_size_cell(t):>16}"
            lines.append(row + f"{'(heap)':>16}")
        lines.append("  (OSQP keeps its matrices and factor in mutable data: its (data+bss) is "
                     "its memory; workspace column: bytes of its workspace file's data+bss, -O2)")
    if report.get("compare"):
        lines += format_compare(report["compare"])
    lines += ["", "== targets =="]
    for t in report.get("targets", []):
        mark = {True: "MET   ", False: "MISSED", None: "n/a   "}[t["met"]]
        lines.append(f"{mark} {t['controller']:<9} {t['target']}: {t['detail']}")
    return "\n".join(lines)


def _text_rodata(objs: dict, observers: bool) -> int:
    """text + rodata of the objects, with or without the observers' (NAME_observer)."""
    return sum(o["text_rodata"] for n, o in objs.items() if observers or not n.endswith("_observer"))


def _size_targets(sizes: dict) -> list[dict]:
    """Every controller on the size route < 16 KiB text + rodata at -Os in double: counted for
    the controllers and their solver, and again with the observers added."""
    cfg_os = sizes.get("mpcgen", {}).get("double-Os", {}).get("objects")
    size_os = sizes.get("mpcgen_size_route", {}).get("double-Os", {}).get("objects")
    if not cfg_os:
        return []
    out = []
    for observers, what in ((False, "controllers and solver"),
                            (True, "controllers, solver and observers")):
        b = _text_rodata(cfg_os, observers)
        bs = _text_rodata(size_os, observers) if size_os else None
        detail = f"as configured {b} bytes ({b / 1024:.1f} KiB)"
        if bs is not None:
            detail = f"size route (optimize = \"size\") {bs} bytes ({bs / 1024:.1f} KiB); " + detail
        out.append({"target": f"every controller on the size route < 16 KiB text+rodata at -Os, "
                              f"double: {what}", "controller": "all",
                    "met": bool((bs if bs is not None else b) < 16384), "detail": detail})
    return out
