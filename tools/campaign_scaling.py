"""Host forensics for ``mpcgen campaign``: how the campaign scales from 1 to N workers on this
host (the measurement behind docs/campaigns.md, "Scaling").

    python tools/campaign_scaling.py config.toml --flights 40 --duration 15 --controller both \
        --vary 'mass=±20%,inertia=±30%,wind=0..4N,latency=0..0.1s' --workers 2 \
        --repeat 3 --out out/scaling

Instead of a campaign, the wall time of the same work on 1 and on ``--workers`` cores,
``--repeat`` times: a pure-Python loop, the flights in plain processes without Dask, and the
campaign through Dask (:func:`measure_scaling`); prints the speed-ups and writes
``DIR/scaling.json``. Takes the options of ``mpcgen campaign`` (``--only`` aside).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import time
from pathlib import Path
from typing import Callable, Iterable, Sequence

import numpy as np

from firmware_sim.campaign import META, RESULTS, TIMING_COLUMNS, CampaignError, CampaignSpec, read_rows, run_campaign
from firmware_sim.campaign.cli import add_arguments, spec_of
from mpcgen.config import ConfigError


def _host_busy_s() -> float | None:
    """CPU seconds this host's cores have been busy since boot (Linux ``/proc/stat``)."""
    try:
        with open("/proc/stat") as f:
            v = [int(x) for x in f.readline().split()[1:9]]
        return (sum(v) - v[3] - v[4]) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return None


def _children_cpu_s() -> float:
    import resource

    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _spin(n: int) -> None:
    """A CPU-bound pure-Python loop sharing nothing (the machine's own scaling)."""
    s = 0
    for i in range(n):
        s += i * i % 7


def _campaign_process(spec: CampaignSpec, out: str, flights: list, controllers, workers: int):
    run_campaign(spec, out, flights, controllers, workers=workers, quiet=True)


def _wait_idle(limit: float = 0.1, window: float = 3.0, patience: float = 300.0) -> None:
    """Wait (up to ``patience`` s) for a ``window`` in which this host's cores are busy less
    than ``limit`` of the time: someone else's job would slow a measurement down."""
    t_end = time.monotonic() + patience
    while time.monotonic() < t_end:
        b0 = _host_busy_s()
        if b0 is None:
            return
        time.sleep(window)
        if (_host_busy_s() - b0) / (window * (os.cpu_count() or 1)) < limit:
            return


def _timed(jobs: Sequence[tuple], patience: float = 300.0) -> tuple[float, float | None]:
    """Run ``(fn, *args)`` jobs in fresh processes at once, once the host is idle (waiting up
    to ``patience`` s); (wall s, CPU s of other processes on this host meanwhile, or None
    where the host does not say)."""
    import multiprocessing as mp

    _wait_idle(patience=patience)

    ctx = mp.get_context("spawn")
    procs = [ctx.Process(target=fn, args=args) for fn, *args in jobs]
    b0, c0, t0 = _host_busy_s(), _children_cpu_s(), time.perf_counter()
    for p in procs:
        p.start()
    for p in procs:
        p.join()
    wall = time.perf_counter() - t0
    b1, c1 = _host_busy_s(), _children_cpu_s()
    bad = [p.exitcode for p in procs if p.exitcode != 0]
    if bad:
        raise RuntimeError(f"a measured process failed (exit status {bad[0]})")
    foreign = None if b0 is None or b1 is None else max(0.0, (b1 - b0) - (c1 - c0))
    return wall, foreign


def _is_scaling_run(d: Path) -> bool:
    """``d`` is one run of a --scaling measurement: a directory plain-*/dask-* holding at most
    the files :func:`run_campaign` writes."""
    return (d.is_dir() and not d.is_symlink() and d.name.startswith(("plain-", "dask-"))
            and all(f.is_file() and not f.is_symlink() and f.name in (RESULTS, META, ".lock")
                    for f in d.iterdir()))


def _remove_scaling_runs(out: Path, repeat: int) -> None:
    """Remove the ``rep0..rep{repeat-1}`` directories of an earlier measurement in ``out``,
    and nothing else: a ``repK`` holding anything but an earlier measurement's run
    directories is refused, never removed."""
    for r in range(repeat):
        d = out / f"rep{r}"
        if not d.exists() and not d.is_symlink():
            continue
        entries = list(d.iterdir()) if d.is_dir() and not d.is_symlink() else None
        ours = entries is not None and all(_is_scaling_run(e) for e in entries)
        if not ours:
            raise CampaignError(f"{d} is not an earlier scaling run: move it or give "
                                "the measurement another --out")
    for r in range(repeat):
        shutil.rmtree(out / f"rep{r}", ignore_errors=True)


def measure_scaling(spec: CampaignSpec, out: str | Path, flights: int,
                    controllers: Sequence[str], workers: int = 2, repeat: int = 3,
                    spin: int = 20_000_000, log: Callable[[str], None] = print,
                    patience: float = 300.0) -> dict:
    """Wall time of the same work on 1 and on ``workers`` cores, ``repeat`` times over:

    - ``spin``: a pure-Python loop, in 1 process, then in ``workers`` processes at once
      (``workers`` times the work: the speed-up is ``workers * T1 / Tw``): the machine itself;
    - ``plain``: the campaign's flights in one process without Dask (``workers=0``), then
      split over ``workers`` such processes (flight i in process i mod ``workers``) at once:
      what the flights themselves allow;
    - ``campaign``: :func:`run_campaign` with ``workers=1``, then ``workers``, through Dask.

    Every measurement is a fresh process (start-up, imports and the C build included), into
    a fresh directory under ``out``, started once the host has been idle for a few seconds
    (waiting up to ``patience`` s). ``foreign_cpu_s`` is the CPU time other processes of the
    host took meanwhile (a busy host makes a measurement worthless). The rows of every run
    are compared (host timing aside): they must be identical. Returns what it printed."""
    out = Path(out)
    if (out / RESULTS).exists() or (out / META).exists():
        raise CampaignError(f"{out} holds a campaign: give the measurement another --out")
    out.mkdir(parents=True, exist_ok=True)
    _remove_scaling_runs(out, repeat)
    flight_list = list(range(flights))
    reps = []
    log(f"scaling: 1 vs {workers} on a host of {os.cpu_count()} cores; {flights} flights x "
        f"{len(controllers)} controller(s); wall time 1/{workers} = speed-up (CPU s of other "
        f"processes meanwhile, 1/{workers})")
    for r in range(repeat):
        d = out / f"rep{r}"
        rec: dict = {}
        def pair(kind: str, alone: list, together: list, work: int = 1) -> None:
            one, many = _timed(alone, patience), _timed(together, patience)
            rec[kind] = {"t1": one[0], "tw": many[0], "speedup": work * one[0] / many[0],
                         "foreign_cpu_s": [one[1], many[1]]}

        def camp(name: str, fl: list, w: int) -> tuple:
            return (_campaign_process, spec, str(d / name), fl, controllers, w)

        pair("spin", [(_spin, spin)], [(_spin, spin)] * workers, work=workers)
        pair("plain", [camp("plain-1", flight_list, 0)],
             [camp(f"plain-{workers}-{k}", flight_list[k::workers], 0) for k in range(workers)])
        pair("campaign", [camp("dask-1", flight_list, 1)],
             [camp(f"dask-{workers}", flight_list, workers)])
        runs = [d / "plain-1", d / "dask-1", d / f"dask-{workers}"]
        ref = _strip_timing(read_rows(runs[0] / RESULTS))
        split: dict = {}
        for k in range(workers):
            split.update(_strip_timing(read_rows(d / f"plain-{workers}-{k}" / RESULTS)))
        rec["rows_identical"] = len(ref) == flights * len(controllers) and split == ref and all(
            _strip_timing(read_rows(p / RESULTS)) == ref for p in runs[1:])
        reps.append(rec)
        def fmt(k):
            x = rec[k]
            fr = "/".join("?" if f is None else f"{f:.1f}" for f in x["foreign_cpu_s"])
            return f"{k} {x['t1']:.1f}/{x['tw']:.1f} s = {x['speedup']:.2f}x ({fr})"

        log(f"  run {r + 1}: " + "  ".join(fmt(k) for k in ("spin", "plain", "campaign"))
            + ("" if rec["rows_identical"] else "  ROWS DIFFER"))
    summary = {k: {"median": float(np.median([x[k]["speedup"] for x in reps])),
                   "min": min(x[k]["speedup"] for x in reps),
                   "max": max(x[k]["speedup"] for x in reps)}
               for k in ("spin", "plain", "campaign")}
    log("speed-up, median (min-max): " + ", ".join(
        f"{k} {v['median']:.2f}x ({v['min']:.2f}-{v['max']:.2f})" for k, v in summary.items())
        + "; rows identical in every run: "
        + ("yes" if all(x["rows_identical"] for x in reps) else "NO"))
    result = {"workers": workers, "cores": os.cpu_count(), "flights": flights,
              "controllers": list(controllers), "identity": spec.identity(), "runs": reps,
              "summary": summary}
    (out / "scaling.json").write_text(json.dumps(result, indent=2) + "\n")
    return result


def _strip_timing(rows: Iterable[dict]) -> dict:
    return {(r["flight"], r["controller"]): {c: v for c, v in r.items() if c not in TIMING_COLUMNS}
            for r in rows}


def main(argv: Sequence[str] | None = None) -> int:
    """Run the measurement; returns the exit status."""
    p = argparse.ArgumentParser(prog="python tools/campaign_scaling.py",
                                description=__doc__.split("\n\n")[0])
    add_arguments(p)
    p.add_argument("--repeat", type=int, default=3, help="repetitions (default 3)")
    args = p.parse_args(argv)
    try:
        if args.flights is None or args.flights < 1:
            raise CampaignError("--flights: give the number of flights K >= 1")
        if args.workers < 2 or args.scheduler or args.repeat < 1:
            raise CampaignError("--workers: the measurement compares 1 with --workers >= 2 local "
                                "workers, --repeat >= 1 times")
        spec = spec_of(args)
        measure_scaling(spec, args.out, args.flights, args.controller, args.workers, args.repeat)
    except (CampaignError, ConfigError) as e:
        print(f"campaign_scaling: error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
