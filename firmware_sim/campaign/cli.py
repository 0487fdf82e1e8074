"""The command line of ``mpcgen campaign``: its arguments, the campaign (fly, report, print the
summary) and ``--only`` (replay flights in this process, with their time series and plots)."""

from __future__ import annotations

import argparse
import csv
import os
import sys
import time
from pathlib import Path

from firmware_sim.campaign.executors import scheduler_address
from firmware_sim.campaign.flight import fly_flight
from firmware_sim.campaign.params import PARAMS, CampaignError
from firmware_sim.campaign.report import campaign_command, fmt, stats, summary_table, write_report
from firmware_sim.campaign.runner import run_campaign
from firmware_sim.campaign.spec import CampaignSpec, make_spec
from firmware_sim.campaign.table import RESULTS, cell
from firmware_sim.harness import POLICIES
from firmware_sim.run import write_csv
from firmware_sim.scenarios import NAMES as SCENARIOS, scenario as make_scenario
from firmware_sim.world.disturbances import gust_interval
from mpcgen.args import MAX_FLIGHTS, count_arg, max_workers, out_dir, seed_arg
from mpcgen.build import ToolchainError, probe_compiler
from mpcgen.config.readers import ConfigError

CONTROLLER_CHOICES = {
    "mpc": ("mpc",), "piv": ("piv",), "piv_stock": ("piv_stock",), "se3": ("se3",),
    "se3i": ("se3i",), "px4": ("px4",),
    "both": ("mpc", "piv_stock"),  # the MPC and the PIV baseline that flies (piv_stock)
    "all": ("mpc", "piv", "piv_stock", "se3", "se3i", "px4"),
}


def _controllers(text: str) -> tuple[str, ...]:
    out: list[str] = []
    for part in (p.strip() for p in text.split(",")):
        if part not in CONTROLLER_CHOICES:
            raise argparse.ArgumentTypeError(
                f"{part!r}: expected one of {', '.join(CONTROLLER_CHOICES)} (or a comma list)")
        out += [c for c in CONTROLLER_CHOICES[part] if c not in out]
    return tuple(out)


def _indices(text: str) -> list[int]:
    try:
        out = [int(p) for p in text.split(",") if p.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected flight indices, e.g. 17 or 3,17") from None
    if not out or min(out) < 0:
        raise argparse.ArgumentTypeError(f"{text!r}: expected flight indices >= 0")
    return out


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Declare the arguments of ``mpcgen campaign``."""
    parser.add_argument("config", help="configuration file (config.toml)")
    parser.add_argument("--flights", type=count_arg, help="number of flights K (flight indices 0..K-1)")
    parser.add_argument("--only", type=_indices, metavar="I[,J...]",
                        help="fly only these flights, in this process, and write their rows "
                        "(replay.csv), time series and plot to --out (replays a campaign's flight)")
    parser.add_argument("--scenario", default="helix", choices=SCENARIOS)
    parser.add_argument("--controller", type=_controllers, default=CONTROLLER_CHOICES["both"],
                        metavar="|".join(CONTROLLER_CHOICES),
                        help="controllers flying every flight (default both = mpc,piv_stock)")
    parser.add_argument("--vary", action="append", metavar="NAME=RANGE,...",
                        help="varied plant parameters, e.g. mass=±20%%,inertia=±30%%,wind=0..4N,"
                        f"latency=0..0.1s; names: {', '.join(PARAMS)}")
    parser.add_argument("--seed", type=seed_arg, default=None, help="campaign seed (default sim.seed)")
    parser.add_argument("--duration", type=float, default=None,
                        help="flight length, s (default: the whole scenario)")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1,
                        help="local Dask worker processes, 1 thread each (default: cores); "
                        "0 flies in this process without Dask")
    parser.add_argument("--scheduler", default=None, metavar="ADDRESS", type=scheduler_address,
                        help="an existing Dask scheduler, e.g. tcp://scheduler-host:8786")
    parser.add_argument("--out", default="out/campaign", help="output directory (default out/campaign)")
    parser.add_argument("--stack", default="c", choices=("c", "python"),
                        help="the MPC cascade as the generated flight C (default) or the Python "
                        "stack around --law")
    parser.add_argument("--law", default="c", choices=("c", "python"),
                        help="with --stack python: the MPC law, the compiled C (default) or the "
                        "Python reference")
    parser.add_argument("--deadline-policy", dest="deadline_policy", default=None,
                        choices=POLICIES, help="harness deadline policy (default count: "
                        "misses counted, commands on time, rows exactly reproducible)")
    parser.add_argument("--diverge-m", dest="diverge_m", type=float, default=1.0,
                        help="a flight straying further than this from the reference (m) has "
                        "diverged (default 1)")
    parser.add_argument("--batch", type=int, default=1,
                        help="(flight, controller) pairs per Dask task (default 1); a batch "
                        "whose worker died is flown again one flight per task")
    parser.add_argument("--retries", type=int, default=3,
                        help="times a flight whose worker process died is retried (local cluster; "
                        "default 3)")
    parser.add_argument("--retry-errors", dest="retry_errors", action="store_true",
                        help="on resume, fly the flights whose row is an error again")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def _replay(spec: CampaignSpec, args, controllers) -> int:
    from firmware_sim.plots import plot_scenario  # optional: matplotlib, imported only where figures are drawn

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for i in args.only:
        logs = {}
        for c in controllers:
            row, log = fly_flight(spec, i, c)
            rows.append(row)
            if log is not None:
                write_csv(log, out / f"flight_{i}_{c}.csv")
                logs[c] = log
        if logs:
            plot_scenario(f"flight_{i}", logs, out)
    with open(out / "replay.csv", "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(spec.columns)
        for r in rows:
            w.writerow([cell(r.get(c)) for c in spec.columns])
    for r in rows:
        params = " ".join(f"{v.name}={r[v.name]:.6g}" for v in spec.vary)
        print(f"flight {r['flight']} {r['controller']:<9} {r['status']:<9} "
              f"rmse xyz {fmt(r['rmse_xyz'])} m  worst dev {fmt(r['max_dev_m'])} m  {params}")
    print(f"wrote {out / 'replay.csv'} and the flights' time series and plots in {out}")
    return 0


def spec_of(args: argparse.Namespace) -> CampaignSpec:
    """The validated spec of parsed ``mpcgen campaign`` arguments (a :class:`CampaignError`
    or :class:`ConfigError` names the bad option); notes a deadline policy other than sim's."""
    if not 0 <= args.workers <= max_workers():
        raise CampaignError(f"--workers: a number in [0, {max_workers()}] (twice the cores of this host)")
    if args.flights is not None and args.flights > MAX_FLIGHTS:
        raise CampaignError(f"--flights: at most {MAX_FLIGHTS} flights per campaign")
    if args.batch < 1:
        raise CampaignError("--batch: a number of flights per task >= 1")
    if not 0 <= args.retries <= 100:
        raise CampaignError("--retries: a number of retries per task in [0, 100]")
    spec = make_spec(args.config, scenario=args.scenario, vary=args.vary, seed=args.seed,
                     duration=args.duration, law=args.law, stack=args.stack,
                     deadline_policy=args.deadline_policy or "count", diverge_m=args.diverge_m)
    if args.deadline_policy is None and spec.config().sim.deadline_policy != "count":
        print(f"note: deadline policy count (misses counted, commands on time: rows "
              f"reproducible), where mpcgen sim flies sim.deadline_policy = "
              f"{spec.config().sim.deadline_policy}; --deadline-policy to choose",
              file=sys.stderr)
    return spec


def main(args: argparse.Namespace) -> int:
    """Run ``mpcgen campaign``; returns the exit status."""
    controllers = args.controller
    try:
        if args.only is None and (args.flights is None or args.flights < 1):
            raise CampaignError("--flights: give the number of flights K >= 1 (or --only I)")
        spec = spec_of(args)
    except (CampaignError, ConfigError) as e:
        print(f"mpcgen: error: {e}", file=sys.stderr)
        return 2
    if any(v.name == "wind" for v in spec.vary):
        dur = spec.duration if spec.duration is not None else \
            make_scenario(spec.scenario, spec.config().sim).duration
        start = min(gust_interval(spec.config().sim, k)[0] for k in ("mpc", "piv"))
        if dur <= start:
            print(f"warning: the gust blows from {start:g} s on: flights of {dur:g} s see no wind",
                  file=sys.stderr)
    out_dir(args.out, "--out")  # a file, or a path under one, is one line from mpcgen.cli
    if spec.law == "c":  # the workers compile the C: a compiler that cannot is one line here
        try:
            probe_compiler()
        except ToolchainError as e:
            print(f"mpcgen: error: {e}", file=sys.stderr)
            return 2
    if args.only is not None:
        return _replay(spec, args, controllers)
    t0 = time.monotonic()
    out = Path(args.out)
    try:
        rows = run_campaign(spec, out, args.flights, controllers, workers=args.workers,
                            scheduler=args.scheduler, retries=args.retries,
                            retry_errors=args.retry_errors, quiet=args.quiet, batch=args.batch)
    except CampaignError as e:
        print(f"mpcgen: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"\ninterrupted: the finished flights are in {out / RESULTS}; "
              "rerun the same command to resume", file=sys.stderr)
        return 130
    elapsed = time.monotonic() - t0
    cmd = campaign_command(spec, controllers, args.flights, out, args.workers, args.scheduler)
    report = write_report(spec, rows, controllers, out, cmd, elapsed)
    print(summary_table(stats(rows, controllers)))
    print(f"\n{len(rows)} rows in {out / RESULTS}; report {report} ({elapsed:.1f} s)")
    return 0


