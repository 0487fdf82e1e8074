"""The flight software on the target's ISA (``mpcgen bench``'s flight table).

The helix flown in the SIL with the generated flight C cross-compiled for aarch64 and run
under qemu-aarch64 in lockstep (:class:`firmware_sim.flight.c_stack.PilFlightStack`), beside
the same C built for the host (cffi): the commands must be equal. The recorded command stream
is then replayed under qemu's execution trace to count, per step, the aarch64 instructions of
each part (each MPC with its share of the shared solver, the observers, the rest of the stack
and the C library functions it calls: :func:`mpcgen.targets.pil.count_instructions`), reported
against each loop's ``[target]`` budget at ``[target].clock_mhz`` and ``[target].ipc``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from firmware_sim.flight.c_stack import PilFlightStack
from firmware_sim.harness import fly
from firmware_sim.run import flight_module, make_controller
from firmware_sim.scenarios import scenario
from mpcgen.config.types import Config
from mpcgen.flight_design import flight_design
from mpcgen.targets.pil import build_pil, count_instructions


def flight_bench(cfg: Config, work_dir: Path, seconds: float = 2.0, seed: int = 0) -> dict:
    """Lockstep agreement and instruction counts of the flight C over ``seconds`` of helix."""
    work_dir = Path(work_dir)
    exe = build_pil(cfg, work_dir)
    sc = scenario("helix", cfg.sim, seconds)
    pil = PilFlightStack(cfg, exe, sc)
    try:
        a = fly(cfg, sc, pil, seed=seed)
    finally:
        pil.process.close()
    host = make_controller(cfg, "mpc", sc, stack="c", module=flight_module(cfg, work_dir / "host"))
    b = fly(cfg, sc, host, seed=seed)
    cols = ("U1", "U2", "U3", "U4", "pwm1", "pwm2", "pwm3", "pwm4")
    diff = max(float(np.max(np.abs(a.columns[c] - b.columns[c]) / (1.0 + np.abs(b.columns[c]))))
               for c in cols)
    counts = count_instructions(exe, pil.process.sent, cfg, work_dir / "trace.log")
    (work_dir / "trace.log").unlink(missing_ok=True)
    d = flight_design(cfg)
    parts = sorted({k for c in counts for k in c.parts})
    per = {p: np.array([c.parts.get(p, 0) for c in counts]) for p in parts}
    total = np.array([c.total for c in counts])
    us_per_insn = 1.0 / (cfg.target.clock_mhz * cfg.target.ipc)
    budgets = dict(zip((d.alt.name, d.xy.name, d.att.name), d.budgets_us))
    calibration = {}
    for j, spec in enumerate((d.alt, d.xy, d.att)):  # instructions = a + b * iterations
        rows = [(it[j], c.parts.get(spec.name, 0)) for (ran, it), c in zip(pil.trace, counts)
                if ran & (1 << (3 + j))]
        if len(rows) < 2:
            continue
        its, ins = (np.array(v, float) for v in zip(*rows))
        b = float(np.polyfit(its, ins, 1)[0]) if np.ptp(its) > 0 else 0.0
        b = max(b, 0.0)
        a = float(np.max(ins - b * its))  # the upper envelope: no solve above a + b * iterations
        calibration[spec.name] = {"solves": len(rows), "max_iterations": int(its.max()),
                                  "base_us": a * us_per_insn, "iteration_us": b * us_per_insn}
    return {
        "seconds": seconds, "steps": len(counts), "max_rel_difference": diff,
        "calibration": calibration,
        "configured": {"solve_base_us": cfg.target.solve_base_us,
                       "iteration_us": cfg.target.iteration_us},
        "clock_mhz": cfg.target.clock_mhz, "ipc": cfg.target.ipc,
        "parts": {p: {"worst": int(v.max()), "mean": float(v.mean()),
                      "worst_us": float(v.max() * us_per_insn),
                      **({"budget_us": budgets[p], "worst_of_budget": float(v.max() * us_per_insn
                                                                           / budgets[p])}
                         if p in budgets else {})} for p, v in per.items()},
        "tick": {"worst": int(total.max()), "mean": float(total.mean()),
                 "worst_us": float(total.max() * us_per_insn),
                 "worst_of_attitude_budget": float(total.max() * us_per_insn / budgets[d.att.name])},
    }


def format_flight(r: dict) -> str:
    """The flight table as markdown."""
    lines = [f"Flight C on aarch64 (qemu-aarch64, {r['steps']} steps of {r['seconds']:g} s of helix): "
             f"commands equal to the x86-64 build within {r['max_rel_difference']:.1e} relative; "
             f"instructions at {r['clock_mhz']:g} MHz and {r['ipc']:g} instructions per cycle.", "",
             "| part | worst instr | mean instr | worst us | budget us | worst / budget |",
             "|---|---:|---:|---:|---:|---:|"]
    for p, v in r["parts"].items():
        b = f"{v['budget_us']:g} | {v['worst_of_budget']:.2%}" if "budget_us" in v else "- | -"
        lines.append(f"| {p} | {v['worst']} | {v['mean']:.0f} | {v['worst_us']:.1f} | {b} |")
    t = r["tick"]
    lines.append(f"| whole tick | {t['worst']} | {t['mean']:.0f} | {t['worst_us']:.1f} | "
                 f"(attitude) | {t['worst_of_attitude_budget']:.2%} |")
    conf = r["configured"]
    lines += ["", f"The timing model's calibration (a solve's instructions <= base + iteration x "
                  f"its QP iterations, upper envelope; configured: solve_base_us = "
                  f"{conf['solve_base_us']:g}, iteration_us = {conf['iteration_us']:g}):", "",
              "| MPC | solves | most iterations | base us | per iteration us |",
              "|---|---:|---:|---:|---:|"]
    for n, c in r["calibration"].items():
        lines.append(f"| {n} | {c['solves']} | {c['max_iterations']} | {c['base_us']:.2f} | "
                     f"{c['iteration_us']:.3f} |")
    return "\n".join(lines)
