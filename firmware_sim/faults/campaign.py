"""The fault campaign: every fault of :mod:`firmware_sim.faults` flown with many seeds by the
campaign's executor (:mod:`firmware_sim.campaign.executors`: in this process with
``--workers 1``, else as Dask tasks on ``--workers`` local processes), the per-fault
summaries, the markdown table, and the CLI (``mpcgen faults CONFIG [--seeds 20] [--out DIR]``,
``python -m firmware_sim.faults.campaign``, or ``python -m firmware_sim.faults``), which writes
``DIR/faults.md`` and ``DIR/faults.json``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from firmware_sim.campaign.executors import run_dask, run_serial
from firmware_sim.campaign.laws import compiled, flight_laws
from firmware_sim.faults import EXTRA, FAULTS, RECOVERY_HOLD, RECOVERY_TOL, SCENARIOS, run_one
from firmware_sim.harness import WORLD
from firmware_sim.run import CONTROLLERS
from mpcgen.args import MAX_SEEDS, max_workers
from mpcgen.build import probe_compiler
from mpcgen.config.loader import load
from mpcgen.config.readers import ConfigError
from mpcgen.config.types import Config
from mpcgen.progress import bar


def summarize(records: list[dict]) -> dict:
    """Per-fault aggregates over seeds."""
    ok = [r for r in records if r["exception"] is None]
    worst = [r["worst_dev_m"] for r in ok]
    rec_t = [r["recovery_s"] for r in ok if r["recovered"]]
    solves = sum(r["solves"] for r in ok)
    return {
        "runs": len(records),
        "exceptions": len(records) - len(ok),
        "nan": sum(r["nan"] for r in ok),
        "crashed": sum(r["crashed"] for r in ok),
        "worst_dev_m": float(np.max(worst)) if worst else float("nan"),
        "median_worst_dev_m": float(np.median(worst)) if worst else float("nan"),
        "recovered": sum(r["recovered"] for r in ok),
        "recovery_s_max": float(max(rec_t)) if rec_t else None,
        "final_err_m_max": float(max(r["final_err_m"] for r in ok)) if ok else float("nan"),
        "max_tilt_deg": float(max(r["max_tilt_deg"] for r in ok)) if ok else float("nan"),
        "min_z_m": float(min(r["min_z_m"] for r in ok)) if ok else float("nan"),
        "pwm_max": float(max(r["pwm_max"] for r in ok)) if ok else float("nan"),
        "pwm_saturated_frac": float(np.mean([r["pwm_saturated_frac"] for r in ok])) if ok else 0.0,
        "solves": int(solves),
        "status_active_frac": (sum(r["status_active"] for r in ok) / solves) if solves else 0.0,
        "status_max_iter": sum(r["status_max_iter"] for r in ok),
        "status_rejected": sum(r["status_rejected"] for r in ok),
        "status_skipped": sum(r["status_skipped"] for r in ok),
        "deadline_misses": sum(r["deadline_misses"] for r in ok),
    }


# ---------------------------------------------------------------------------------------------
# The campaign: the faults x seeds, flown by the campaign's executor
@dataclass(frozen=True)
class FaultJob:
    """The fault catalogue for the executors (:mod:`firmware_sim.campaign.executors`): an item
    is a ``(fault, seed)`` pair, its result the flight's record (:func:`run_one`)."""

    cfg: Config
    law: str = "c"
    c_module: str | None = None  # the C laws as built by the parent process
    flight: tuple = ()  # run_one's settings, as (name, value) pairs

    def fly(self, item) -> dict:
        """The record of one (fault, seed), flown on cold-started laws of this process."""
        fault, seed = item
        kw = dict(self.flight)
        mpc_laws = kw["controller"] == "mpc" and kw.get("stack", "python") == "python"
        laws = flight_laws(self.cfg, self.law, self.c_module) if mpc_laws else {}
        return run_one(self.cfg, fault, laws, seed, **kw)

    def error_row(self, item, e: BaseException) -> dict:
        """The record of a (fault, seed) whose task failed (its worker died)."""
        fault, seed = item
        return {"fault": fault.name, "seed": int(seed), "exception": f"{type(e).__name__}: {e}",
                "traceback": "", "nan": False, "crashed": False, "recovered": False,
                "worst_dev_m": float("nan")}

    def task_name(self, item) -> str:
        """A readable name of the item's task."""
        return f"fault-{item[0].name}-{item[1]}"

    def prepared(self, items) -> FaultJob:
        """Itself: :func:`run_campaign` builds the C laws before it flies."""
        return self


def run_campaign(cfg: Config, faults, seeds, *, scenario: str = "helix", duration: float = 12.0,
                 workers: int = 2, law: str = "c", build_dir: str | Path | None = None,
                 deadline_policy: str | None = "count", pwm_max: float | None = None,
                 progress=None, controller: str = "mpc", stack: str = "c") -> dict:
    """Fly every fault with every seed, in this process (``workers <= 1``) or as Dask tasks on
    ``workers`` local processes. ``stack``: the MPC cascade as the generated flight C of each
    fault's config (``"c"``, compiled into ``build_dir``, default build/NAME/faults) or the
    Python stack around ``law``. Returns ``{"settings", "faults": {name: {"fault",
    "summary", "runs"}}}``."""
    faults = list(faults)
    seeds = [int(s) for s in seeds]
    if controller != "mpc" or stack == "c":
        law = "python"  # no MPC law to compile: a baseline, or the flight C (built per fault)
    c_module = None
    if law == "c":  # built once, here; workers on this host load it
        c_module = str(Path(compiled(cfg, "c", build_dir=build_dir).__file__).resolve())
    kw = {"scenario": scenario, "duration": duration, "deadline_policy": deadline_policy,
          "pwm_max": pwm_max, "controller": controller, "stack": stack}
    if stack == "c" and controller == "mpc":
        kw["build_dir"] = str(Path(build_dir) if build_dir else Path("build") / cfg.name / "faults")
    job = FaultJob(cfg, law, c_module, tuple(kw.items()))
    todo = [(f, s) for f in faults for s in seeds]
    records: list[dict] = []

    def on_row(r: dict) -> None:
        records.append(r)
        if progress is not None:
            progress(len(records), len(todo), r)

    t0 = time.perf_counter()
    if workers <= 1:
        run_serial(job, todo, on_row)
    else:
        run_dask(job, todo, on_row, workers, hint="fly in this process with --workers 1")
    wall = time.perf_counter() - t0
    out = {}
    for f in faults:
        rs = sorted((r for r in records if r["fault"] == f.name), key=lambda r: r["seed"])
        out[f.name] = {"fault": dataclasses.asdict(f), "description": f.describe(),
                       "summary": summarize(rs), "runs": rs}
    settings = {"config": str(cfg.path) if cfg.path else None,
                "scenario": scenario, "duration_s": duration, "seeds": seeds,
                "stack": stack if controller == "mpc" else None,
                "law": "c" if stack == "c" else law,
                "controller": controller,
                "deadline_policy": deadline_policy or cfg.sim.deadline_policy,
                "attitude_reference": cfg.sim.attitude_reference,
                "recovery_tol_m": RECOVERY_TOL, "recovery_hold_s": RECOVERY_HOLD,
                "pwm_max": WORLD.pwm_max if pwm_max is None else float(pwm_max),
                "workers": workers, "wall_s": wall,
                "sim_s": duration * len(todo)}
    return {"settings": settings, "faults": out}


def _fmt(v, spec=".3f", none="-"):
    if v is None:
        return none
    if isinstance(v, float) and not math.isfinite(v):
        return "inf" if v > 0 else "nan"
    return format(v, spec)


def table(result: dict) -> str:
    """The markdown fault table."""
    hdr = ("| fault | what | runs | exceptions | NaN | ground crash | worst dev m (max / median) "
           "| recovered | recovery s (max) | final err m (max) | max tilt deg | PWM max "
           "| PWM sat % | bound-active % | max-iter | rejected | skipped |")
    sep = "|" + "|".join(["---"] * (hdr.count("|") - 1)) + "|"
    lines = [hdr, sep]
    for name, d in result["faults"].items():
        s = d["summary"]
        lines.append(
            f"| {name} | {d['description']} | {s['runs']} | {s['exceptions']} | {s['nan']} "
            f"| {s['crashed']} | {_fmt(s['worst_dev_m'])} / {_fmt(s['median_worst_dev_m'])} "
            f"| {s['recovered']}/{s['runs']} | {_fmt(s['recovery_s_max'], '.2f')} "
            f"| {_fmt(s['final_err_m_max'])} | {_fmt(s['max_tilt_deg'], '.1f')} "
            f"| {_fmt(s['pwm_max'], '.3f')} | {_fmt(100 * s['pwm_saturated_frac'], '.1f')} "
            f"| {_fmt(100 * s['status_active_frac'], '.1f')} | {s['status_max_iter']} "
            f"| {s['status_rejected']} | {s['status_skipped']} |")
    st = result["settings"]
    foot = (f"\n{st['scenario']} segment of {st['duration_s']:g} s, seeds {st['seeds'][0]}.."
            f"{st['seeds'][-1]} ({len(st['seeds'])}), controller {st.get('controller', 'mpc')}, "
            f"{st['law']} laws, deadline policy "
            f"{st['deadline_policy']}, attitude reference {st['attitude_reference']}, PWM clipped "
            f"at {st['pwm_max']:g}; recovered = "
            f"within {st['recovery_tol_m']:g} m of the reference from some time on, at least "
            f"{st['recovery_hold_s']:g} s before the end; worst dev from the fault's onset; "
            f"{st['sim_s']:.0f} s simulated in {st['wall_s']:.0f} s on {st['workers']} "
            f"process(es).")
    return "\n".join(lines) + "\n" + foot


def _json_default(o):
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(type(o))


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Declare the arguments of ``mpcgen faults`` (and ``python -m firmware_sim.faults``)."""
    p.add_argument("config", help="configuration file (config.toml)")
    p.add_argument("--seeds", type=int, default=20, help="seeds per fault (0..n-1; default 20)")
    p.add_argument("--out", default="out/faults", help="output directory (default out/faults)")
    p.add_argument("--workers", type=int, default=2,
                   help="local Dask worker processes (default 2); 1 flies in this process")
    p.add_argument("--duration", type=float, default=12.0, help="flight length, s (default 12)")
    p.add_argument("--scenario", default="helix", choices=SCENARIOS)
    p.add_argument("--faults", default="all",
                   help='comma-separated fault names, "all" (the campaign, default), "extra" '
                        '(the limit-finding variants) or "all,extra"')
    p.add_argument("--stack", default="c", choices=("c", "python"),
                   help="the MPC cascade as the generated flight C (default) or the Python stack")
    p.add_argument("--law", default="c", choices=("c", "python"),
                   help="with --stack python: the MPC law")
    p.add_argument("--controller", default="mpc", choices=CONTROLLERS,
                   help="controller flying the faults (default mpc; the baselines hold their "
                        "previous command through a skipped solve)")
    p.add_argument("--build-dir", dest="build_dir", default=None,
                   help="where to compile the C (default: a temporary directory)")
    p.add_argument("--deadline-policy", dest="deadline_policy", default="count",
                   choices=("count", "late", "hold", "config"),
                   help='sim.deadline_policy for the flights (default "count"; "config": as configured)')
    p.add_argument("--pwm-max", dest="pwm_max", type=float, default=None,
                   help="diagnosis: clip PWM at this value instead of full duty cycle "
                        "(inf: no clip)")
    p.add_argument("--quiet", action="store_true")


def main(a) -> int:
    """Run the fault catalogue: ``a`` is the parsed namespace, or an argv list."""
    if not isinstance(a, argparse.Namespace):
        p = argparse.ArgumentParser(prog="python -m firmware_sim.faults",
                                    description="Fly the SIL fault catalogue.")
        add_arguments(p)
        a = p.parse_args(a)
    try:
        cfg = load(a.config)
    except ConfigError as e:
        print(f"mpcgen: error: {e}", file=sys.stderr)
        return 2
    if cfg.vehicle is None:
        print("mpcgen: error: vehicle: the simulation needs a [vehicle] table", file=sys.stderr)
        return 2
    why = (f"--seeds: a number of seeds in [1, {MAX_SEEDS}]" if not 1 <= a.seeds <= MAX_SEEDS else
           "--duration: a time in (0, 600] s" if not 0 < a.duration <= 600 else
           f"--workers: a number in [1, {max_workers()}] (twice the cores of this host)"
           if not 1 <= a.workers <= max_workers() else
           "--pwm-max: a PWM limit > 0" if a.pwm_max is not None and not a.pwm_max > 0 or
           a.pwm_max is not None and not math.isfinite(a.pwm_max) else None)
    if why:
        print(f"mpcgen: error: faults: {why}", file=sys.stderr)
        return 2
    known = {**FAULTS, **EXTRA}
    faults = []
    for n in (n.strip() for n in a.faults.split(",")):
        if n in ("all", "extra"):
            faults += list((FAULTS if n == "all" else EXTRA).values())
        elif n in known:
            faults.append(known[n])
        elif n:
            print(f"mpcgen: error: faults: --faults: unknown fault {n!r}; known: {list(known)}",
                  file=sys.stderr)
            return 2
    if not faults:  # --faults "" flew nothing and wrote an empty report
        print('mpcgen: error: faults: --faults: at least one fault name, "all" or "extra"', file=sys.stderr)
        return 2
    late = [f for f in faults if not f.from_start and f.at + f.jitter + RECOVERY_HOLD > a.duration]
    if late:  # its onset after the flight (or too late to see it recover) counted as recovered
        f = late[0]
        print(f"mpcgen: error: faults: --duration: {a.duration:g} s ends before fault {f.name!r} can "
              f"be seen to recover (its onset is up to {f.at + f.jitter:g} s, then {RECOVERY_HOLD:g} s "
              "in the band are needed)", file=sys.stderr)
        return 2
    if a.deadline_policy == "count" and cfg.sim.deadline_policy != "count":
        print(f"note: deadline policy count (misses counted, commands on time), where mpcgen sim "
              f"flies sim.deadline_policy = {cfg.sim.deadline_policy}; --deadline-policy config "
              "to fly that", file=sys.stderr)
    pb = bar(len(faults) * a.seeds, "faults", unit="flight", quiet=a.quiet)

    def progress(i, n, r):
        flag = " exception" if r["exception"] else (" NaN" if r["nan"] else "")
        pb.set_postfix_str(f"{r['fault']} seed {r['seed']}{flag}", refresh=False)
        pb.update(i - pb.n)

    if a.law == "c" or getattr(a, "stack", "c") == "c":  # the flights compile: a compiler that cannot is one line
        probe_compiler()
    with pb:
        res = run_campaign(cfg, faults, range(a.seeds), scenario=a.scenario, duration=a.duration,
                           workers=a.workers, law=a.law, build_dir=a.build_dir,
                           deadline_policy=None if a.deadline_policy == "config" else a.deadline_policy,
                           pwm_max=a.pwm_max, progress=progress, controller=a.controller,
                           stack=a.stack)
    md = table(res)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "faults.md").write_text("# SIL fault campaign\n\n" + md + "\n")
    with open(out / "faults.json", "w") as f:
        json.dump(res, f, indent=1, default=_json_default, allow_nan=True)
    print(md)
    print(f"wrote faults.md and faults.json to {out}/")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main(sys.argv[1:]))
