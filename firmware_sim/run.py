"""``mpcgen sim``: fly the scenarios with the MPC stack and the PIV baselines, write logs,
plots and ``summary.json``.

Library entry point: :func:`run_flight`. CLI: :func:`add_arguments` and :func:`main`.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

import numpy as np

from firmware_sim.flight.c_stack import CFlightStack
from firmware_sim.flight.piv import PIV
from firmware_sim.flight.px4 import PX4
from firmware_sim.flight.se3 import KI_SE3I, SE3
from firmware_sim.flight.stack import FlightStack
from firmware_sim.generic import main as generic_main
from firmware_sim.harness import WORLD, FlightLog, World, fly
from firmware_sim.metrics import host_timing, summarize
from firmware_sim.scenarios import AGGRESSIVE, ALL as SCENARIOS, NAMES as PAPER, scenario as make_scenario
from mpcgen.args import out_dir, seed_arg
from mpcgen.build import probe_compiler
from mpcgen.config.loader import load
from mpcgen.config.readers import ConfigError
from mpcgen.config.types import Config
from mpcgen.laws import python_laws
from mpcgen.progress import Fraction, bar, wrote
from mpcgen.runtime import c_laws, compile_config

CONTROLLERS = ("mpc", "piv", "piv_stock", "se3", "se3i", "px4")
PAPER_XYZ = {"helix": {"mpc": 0.17, "piv": 0.495}, "lemniscate": {"mpc": 0.095, "piv": 0.315}}


def is_quadrotor(cfg: Config) -> bool:
    """Whether ``cfg`` is the quadrotor cascade (a [vehicle] table and named models only), which
    the harness flies; any other config is flown by :mod:`firmware_sim.generic`."""
    return cfg.vehicle is not None and all(isinstance(s.model, str) for s in cfg.controllers.values())


def make_laws(cfg: Config, law: str = "python", build_dir: str | Path | None = None) -> dict:
    """Control laws by controller name: ``"python"`` (mpcgen.laws) or ``"c"`` (mpcgen.runtime)."""
    if law == "python":
        return python_laws(cfg)
    if law == "c":
        bd = Path(build_dir) if build_dir is not None else Path("build") / cfg.name
        return c_laws(cfg, bd)
    raise ValueError(f'law: got {law!r}, expected "c" or "python"')


STACKS = ("c", "python")


def flight_module(cfg: Config, build_dir=None):
    """The compiled module of ``cfg`` with its flight C (generated and built once per content:
    :func:`mpcgen.runtime.compile_config`, cached in ``build_dir``, default build/<name>)."""
    return compile_config(cfg, Path(build_dir) if build_dir is not None else Path("build") / cfg.name)


def make_controller(cfg: Config, name: str, sc, laws=None, law: str = "python",
                    build_dir=None, record: bool = False, stack: str = "python", module=None):
    """The flight controller ``name`` (mpc, piv, piv_stock, se3, se3i: SE(3) with integral
    action, px4: :mod:`firmware_sim.flight.px4`) for scenario ``sc``; ``record`` keeps the MPC's solve
    instances (:class:`~firmware_sim.flight.stack.FlightStack`).

    ``stack``: the MPC cascade as the Python :class:`~firmware_sim.flight.stack.FlightStack`
    around ``law`` (``"python"``) or as the generated flight C (``"c"``,
    :class:`~firmware_sim.flight.c_stack.CFlightStack` of ``module``, default
    :func:`flight_module`: ``law`` and ``laws`` unused)."""
    if stack not in STACKS:
        raise ValueError(f"stack: got {stack!r}, expected one of {STACKS}")
    if name == "mpc" and stack == "c":
        return CFlightStack(cfg, module if module is not None else flight_module(cfg, build_dir), sc)
    if name == "mpc":
        return FlightStack(cfg, laws if laws is not None else make_laws(cfg, law, build_dir), sc,
                        record=record)
    if name == "piv":
        return PIV(cfg, sc, "paper")
    if name == "piv_stock":
        return PIV(cfg, sc, "stock")
    if name == "se3":
        return SE3(cfg, sc)
    if name == "se3i":
        return SE3(cfg, sc, integral=KI_SE3I, name="se3i")
    if name == "px4":
        return PX4(cfg, sc)
    raise ValueError(f"unknown controller {name!r}, expected one of {CONTROLLERS}")


def run_flight(cfg: Config, scenario: str, controller: str, *, law: str = "python",
               laws: dict | None = None, seed: int | None = None, duration: float | None = None,
               noise: bool = True, build_dir=None, progress=None, record: bool = False,
               start_offset=None, world: World = WORLD, stack: str = "python",
               module=None) -> FlightLog:
    """Fly one scenario with one controller; returns the :class:`FlightLog`.

    ``law`` is "python" (the reference law, no compiler needed) unless given, where
    ``mpcgen sim`` and ``mpcgen campaign`` fly "c" (the compiled C) by default.

    ``record``: keep the MPC's solve instances in ``log.instances``; ``start_offset``: start
    hovering that far (m, (3,)) from the reference's initial position; ``world``: the plant,
    sensors and PWM clip it flies with (:class:`~firmware_sim.harness.World`); ``stack``: the
    MPC cascade as the Python stack (``"python"``) or the generated flight C (``"c"``)."""
    sc = make_scenario(scenario, cfg.sim, duration)
    ctl = make_controller(cfg, controller, sc, laws, law, build_dir, record, stack, module)
    return fly(cfg, sc, ctl, world=world, seed=seed, noise=noise, progress=progress,
               start_offset=start_offset)


def write_csv(log: FlightLog, path: Path) -> None:
    cols = log.columns
    names = list(cols)
    data = np.column_stack([np.asarray(cols[n], float) for n in names])
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(names)
        for row in data:
            w.writerow([f"{v:.9g}" for v in row])


def table(summary: dict, timing: dict | None = None) -> str:
    """The terminal table: our 3-D RMSE beside the paper's; the target's solve p99 (the
    timing model's) and, from ``timing``, the host's real-time factor."""
    timing = timing or {}
    lines = [f"{'scenario':<11} {'controller':<10} {'x':>7} {'y':>7} {'z':>7} {'3-D':>7} "
             f"{'paper 3-D':>9} {'misses':>6} {'target p99 us':>13} {'x realtime':>10}  crash"]
    for s, d in summary.items():
        for c, r in d.items():
            paper = PAPER_XYZ.get(s, {}).get(c)
            pv = f"{paper:9.3f}" if paper is not None else f"{'-':>9}"
            e = r["rmse"]
            lines.append(
                f"{s:<11} {c:<10} {e['x']:7.3f} {e['y']:7.3f} {e['z']:7.3f} {e['xyz']:7.3f} "
                f"{pv} {r['deadline_misses']:6d} {r['target_solve_us']['p99']:13.1f} "
                f"{timing.get(s, {}).get(c, {}).get('realtime_factor', float('nan')):10.1f}"
                + (f"  at {r['crash_t']:.2f} s" if r.get("crashed") else "  -"))
    return "\n".join(lines)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Declare the arguments of ``mpcgen sim``."""
    parser.add_argument("config", help="configuration file (config.toml)")
    parser.add_argument("--scenario", default="all",
                        help=f"scenario name, all (the paper's {', '.join(PAPER)}) or aggressive "
                        f"({', '.join(AGGRESSIVE)}) for the quadrotor; for "
                        "any other config the names of its [[sim.scenario]] tables")
    parser.add_argument("--controller", default="all",
                        help=f"the quadrotor's {', '.join(CONTROLLERS)}, or for any other config one "
                        "of its controllers, or all")
    parser.add_argument("--seed", type=seed_arg, default=None, help="noise seed (default: sim.seed)")
    parser.add_argument("--out", default="out/sim", help="output directory (default out/sim)")
    parser.add_argument("--stack", default="c", choices=STACKS,
                        help="the MPC cascade as the generated flight C (default: NAME_flight.c, "
                        "the code that flies) or as the Python reference stack around --law")
    parser.add_argument("--law", default="c", choices=("c", "python"),
                        help="with --stack python: the MPC law, the compiled C (default) or the "
                        "Python reference")
    parser.add_argument("--build-dir", dest="build_dir", default=None,
                        help="cffi build directory for --law c (default build/<config name>)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def main(args: argparse.Namespace) -> int:
    """Run ``mpcgen sim``; returns the exit status."""
    cfg = load(args.config)  # a ConfigError is one line from mpcgen.cli.main
    out = out_dir(args.out, "--out")
    if getattr(args, "build_dir", None):
        out_dir(args.build_dir, "--build-dir")
    if getattr(args, "law", "c") == "c":  # a missing or broken compiler: one line, before flying
        probe_compiler()
    if not is_quadrotor(cfg):  # any other config: each controller against its own model
        return generic_main(cfg, args)
    for key, v, known in (("--scenario", args.scenario, (*SCENARIOS, "aggressive")),
                          ("--controller", args.controller, CONTROLLERS)):
        if v != "all" and v not in known:
            raise ConfigError(key, v, f"one of {list(known)} or all (the quadrotor's)")
    scen = {"all": PAPER, "aggressive": AGGRESSIVE}.get(args.scenario, (args.scenario,))
    ctls = CONTROLLERS if args.controller == "all" else (args.controller,)
    quiet = bool(getattr(args, "quiet", False))
    law = getattr(args, "law", "c")
    stack = getattr(args, "stack", "c")
    module = (flight_module(cfg, getattr(args, "build_dir", None))
              if stack == "c" and "mpc" in ctls else None)
    from firmware_sim.plots import plot_all, plot_rmse  # optional: matplotlib, imported only where figures are drawn

    scenarios = {s: make_scenario(s, cfg.sim) for s in scen}
    summary: dict = {}
    timing: dict = {}  # host timing: timing.json (summary.json depends on the config and seed alone)
    written: list[Path] = []
    total = sum(sc.duration for sc in scenarios.values()) * len(ctls)
    with bar(total, "mpcgen sim", unit="s", quiet=quiet,
             bar_format="{l_bar}{bar}| {n:.0f}/{total:.0f} s flown [{elapsed}<{remaining}]{postfix}") as pb:
        for s, sc in scenarios.items():
            logs = {}
            for c in ctls:
                pb.set_postfix_str(f"{s}/{c}")
                laws = (make_laws(cfg, law, getattr(args, "build_dir", None))
                        if c == "mpc" and stack == "python" else None)
                log = run_flight(cfg, s, c, laws=laws, seed=args.seed, stack=stack, module=module,
                                 progress=Fraction(pb, sc.duration))
                write_csv(log, out / f"{s}_{c}.csv")
                written.append(out / f"{s}_{c}.csv")
                entry = summarize(log, cfg.target.scale)
                timing.setdefault(s, {})[c] = host_timing(log, cfg.target.scale)
                if log.cpu_s:  # the loop's CPU time: its speed on a busy host, where wall lies
                    timing[s][c]["cpu_s"] = log.cpu_s
                    timing[s][c]["realtime_factor_cpu"] = log.sim_s / log.cpu_s
                if c == "mpc":
                    entry["stack"] = stack
                    entry["law"] = "c" if stack == "c" else law
                summary.setdefault(s, {})[c] = entry
                logs[c] = log
            written += plot_all(s, logs, cfg, out, sc)
    written.append(plot_rmse(summary, out))
    meta = {"config": str(cfg.path), "config_sha256": cfg.sha256,
            "preview": cfg.sim.preview, "attitude_reference": cfg.sim.attitude_reference,
            "deadline_policy": cfg.sim.deadline_policy, "gust_intervals": cfg.sim.gust_intervals}
    with open(out / "summary.json", "w") as f:
        json.dump(summary, f, indent=2, allow_nan=True)
    with open(out / "sim_settings.json", "w") as f:
        json.dump(meta, f, indent=2)
    with open(out / "timing.json", "w") as f:
        json.dump(timing, f, indent=2, allow_nan=True)
    written += [out / "summary.json", out / "sim_settings.json", out / "timing.json"]
    print(table(summary, timing))
    print(wrote(out, written))
    return 0


if __name__ == "__main__":  # pragma: no cover
    p = argparse.ArgumentParser(prog="mpcgen sim")
    add_arguments(p)
    sys.exit(main(p.parse_args()))
