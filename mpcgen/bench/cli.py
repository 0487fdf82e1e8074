"""``mpcgen bench``: its arguments, the run of every step, and ``bench.json``.

The JSON goes to ``OUT/bench.json``, the instances to ``OUT/instances.npz``, the profiles of
mpcgen's QP and explicit law over the whole sequence (callgrind_annotate, by function and
source line) to ``OUT/profile_NAME_qp.txt`` and ``OUT/profile_NAME_explicit.txt``, those of
the QP on the most constrained sequences of the comparison to
``OUT/profile_NAME_mpcgen_qp[_size]_activeNN.txt``; the tables are printed.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import json
import os
import platform
import shutil
import time
from pathlib import Path

import numpy as np

from mpcgen.args import UsageError, count_arg, out_dir, seed_arg
from mpcgen.bench.acados_ocp import build_acados_drivers
from mpcgen.bench.acados_peers import build_hpipm_drivers, build_qpoases_drivers
from mpcgen.bench.compare import compare_targets, run_compare
from mpcgen.bench.drivers import DRIVER_CFLAGS, Driver, build_mpcgen_drivers, generate_sources, size_route
from mpcgen.bench.flight import flight_bench, format_flight
from mpcgen.bench.measure import profile, run_callgrind, run_timing, time_python
from mpcgen.bench.observers import format_observer_table, observer_counts
from mpcgen.bench.peers import build_daqp_drivers, build_osqp_drivers
from mpcgen.bench.public import format_public, run_public
from mpcgen.bench.public_problem import HORIZONS, bench_config
from mpcgen.bench.reference import gradients, reference_plans
from mpcgen.bench.report import evaluate_targets, format_tables, summarize
from mpcgen.bench.sequences import load_sequences, save_sequences, sequences_for
from mpcgen.bench.sizes import code_sizes
from mpcgen.bench.toolchain import BenchError, bar_over, cc_version, log
from mpcgen.build import probe_compiler
from mpcgen.codegen.flight import has_flight
from mpcgen.config.loader import load
from mpcgen.config.readers import ConfigError
from mpcgen.config.types import Config
from mpcgen.laws import all_law_data
from mpcgen.reference import solve_refined
from mpcgen.targets.toolchain import AARCH64_TOOLS, missing_tools

# The solver entries of each peer
PEER_SOLVERS = {"daqp": ("daqp_blocks", "daqp"), "osqp": ("osqp",), "hpipm": ("hpipm_blocks",),
                "qpoases": ("qpoases_blocks",), "acados": ("acados_pc", "acados_fc")}


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The arguments of ``mpcgen bench``."""
    p.add_argument("config", help="path of the TOML config")
    p.add_argument("--out", help="output directory for bench.json (default out/bench)")
    p.add_argument("--build-dir", help="where everything is built (default build/bench/<name>)")
    p.add_argument("--quick", action="store_true",
                   help="every peer in minutes, not hours: 200 instances per sequence, 3 "
                   "repetitions, the comparison on seed 0 only, no flight C (options given "
                   "explicitly win)")
    p.add_argument("--instances", type=count_arg, default=None,
                   help="instances per controller (default 1000; --quick 200)")
    p.add_argument("--seed", type=seed_arg, default=0, help="seed of the instance generator")
    p.add_argument("--sequence", metavar="NPZ",
                   help="use a recorded sequence (NAME.x, NAME.w, NAME.ud arrays) instead of "
                   "generating one; its first --instances instances are used")
    p.add_argument("--reps", type=count_arg, default=None,
                   help="repetitions of the timed sequence; per instance the least time is kept "
                   "(default 10; --quick 3)")
    p.add_argument("--no-callgrind", action="store_true", help="skip instruction counts")
    p.add_argument("--no-sizes", action="store_true", help="skip the code-size builds")
    p.add_argument("--no-flight", action="store_true",
                   help="skip the flight C on aarch64 (qemu lockstep, instructions per tick)")
    p.add_argument("--peers", default=None,
                   help="comma-separated peers to run: daqp, osqp, hpipm, qpoases, acados "
                   "(default all; 'none'; hpipm, qpoases and acados come from the peers' environment, "
                   "$MPCGEN_ACADOS_VENV or .venv-acados); with --public daqp, osqp, tinympc, "
                   "cvxpygen, hpipm, qpoases (default all six)")
    p.add_argument("--public", action="store_true",
                   help="the public constrained benchmark instead (the config's one controller, "
                   "e.g. configs/cartpole.toml, at each of --horizons; writes OUT/public.json)")
    p.add_argument("--horizons", type=_horizons, default=None, metavar="N,N",
                   help="with --public: the horizons (default 50,75,100,125; --quick 50)")
    p.add_argument("--active", type=_fractions, default=(0.4, 0.8), metavar="F,F",
                   help="like-for-like comparison with DAQP: fractions of instances with a "
                   "bound active of its generated sequences (default 0.4,0.8)")
    p.add_argument("--seeds", type=_seeds, default=None, metavar="S,S",
                   help="like-for-like comparison: seeds of its sequences (default 0,1; "
                   "--quick 0)")
    p.add_argument("--no-compare", action="store_true",
                   help="skip the like-for-like comparison (only the main sequence)")


def _fractions(text: str) -> tuple[float, ...]:
    """A comma-separated list of fractions in (0, 1)."""
    try:
        vals = tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        vals = ()
    if not vals or not all(0.0 < v < 1.0 for v in vals):
        raise argparse.ArgumentTypeError(f"expected fractions in (0, 1) like 0.4,0.8, got {text!r}")
    return vals


def _horizons(text: str) -> tuple[int, ...]:
    """A comma-separated list of horizons (integers >= 2)."""
    try:
        vals = tuple(int(v) for v in text.split(",") if v.strip())
    except ValueError:
        vals = ()
    if not vals or min(vals) < 2:
        raise argparse.ArgumentTypeError(f"expected horizons >= 2 like 50,75, got {text!r}")
    return vals


def _seeds(text: str) -> tuple[int, ...]:
    """A comma-separated list of non-negative integer seeds."""
    try:
        vals = tuple(int(v) for v in text.split(",") if v.strip())
    except ValueError:
        vals = ()
    if not vals or min(vals) < 0:
        raise argparse.ArgumentTypeError(f"expected non-negative integers like 0,1, got {text!r}")
    return vals


def _available(reason: str) -> dict:
    """The entry of a solver that could not be run."""
    return {"available": False, "reason": reason}


def run_bench(cfg: Config, out: Path, build: Path, n: int = 1000, seed: int = 0,
              sequence: Path | None = None, reps: int = 10, callgrind: bool = True,
              sizes: bool = True, peers: tuple[str, ...] = ("daqp", "osqp", "hpipm", "qpoases", "acados"),
              cache: Path | None = None, fractions: tuple[float, ...] = (0.4, 0.8),
              seeds: tuple[int, ...] = (0, 1), compare: bool = True) -> dict:
    """Everything of ``mpcgen bench``; writes ``out/bench.json`` and returns the report.
    ``build`` holds the generated code, drivers and objects; ``cache`` (default
    ``build/cache``) the downloaded DAQP source distribution and its library."""
    t_start = time.monotonic()
    out, build = Path(out).resolve(), Path(build).resolve()
    cache = Path(cache).resolve() if cache else build / "cache"
    out.mkdir(parents=True, exist_ok=True)
    build.mkdir(parents=True, exist_ok=True)
    datas = all_law_data(cfg)

    # 1. the instance sequence
    if sequence:
        rec = load_sequences(Path(sequence))
        missing = [c for c in cfg.controllers if c not in rec]
        if missing:
            raise BenchError(f"{sequence}: no sequence for controller(s) {missing}")
        seqs = {c: rec[c].head(n) for c in cfg.controllers}
        log(f"using the recorded sequence {sequence}")
    else:
        log("compiling the controllers (cffi) and generating closed-loop instances")
        seqs = sequences_for(cfg, n, seed, build)
    save_sequences(out / "instances.npz", seqs, {"config": cfg.name, "config_sha256": cfg.sha256})

    # 2. inputs of the drivers
    io_dir = build / "io"
    io_dir.mkdir(exist_ok=True)
    io, f_ext = {}, {}
    for name, d in datas.items():
        seq = seqs[name]
        for arr, what in ((seq.x, d.spec.nx), (seq.w, d.spec.N * d.spec.ny), (seq.ud, d.spec.nu)):
            if arr.shape[1] != what:
                raise BenchError(f"{name}: sequence has {arr.shape[1]} columns, expected {what}")
        f_ext[name] = gradients(d, seq)
        io[name] = {"p": io_dir / f"{name}.p.bin", "f": io_dir / f"{name}.f.bin",
                    "problem": io_dir / f"{name}.problem.bin"}
        np.ascontiguousarray(seq.params(), dtype=np.float64).tofile(io[name]["p"])
        np.ascontiguousarray(f_ext[name].astype(float)).tofile(io[name]["f"])
        np.concatenate([np.ascontiguousarray(d.qp.H).ravel(), d.lb, d.ub]).astype(
            np.float64).tofile(io[name]["problem"])

    # 3. drivers
    bindir = build / "bin"
    bindir.mkdir(exist_ok=True)
    log("building the drivers (mpcgen, plain loop)")
    src = build / "src_double"
    own, shared = generate_sources(cfg, src, "double")
    drivers: dict[tuple, Driver] = {}
    unavailable: dict[str, dict] = {}
    peer_info: dict[str, dict] = {}
    try:
        drivers.update(build_mpcgen_drivers(cfg, datas, src, shared, bindir, io))
    except BenchError as e:
        for s in ("mpcgen_explicit", "mpcgen_qp", "plain_loop"):
            unavailable[s] = _available(str(e))
    cfg_size = size_route(cfg)
    if cfg_size is not None:  # the same controllers on the size route, side by side
        src_s = build / "src_double_size"
        _, shared_s = generate_sources(cfg_size, src_s, "double")
        try:
            drivers.update(build_mpcgen_drivers(cfg_size, datas, src_s, shared_s, bindir, io,
                                                suffix="_size", plain=False))
        except BenchError as e:
            for s in ("mpcgen_explicit_size", "mpcgen_qp_size"):
                unavailable[s] = _available(str(e))
    for peer in peers:
        log(f"building {peer}")
        try:
            if peer == "daqp":
                dr, info = build_daqp_drivers(datas, cache / "daqp", bindir, io)
            elif peer == "osqp":
                dr, info = build_osqp_drivers(datas, build / "osqp", bindir, io)
            elif peer == "hpipm":
                dr, info = build_hpipm_drivers(datas, bindir, io)
            elif peer == "qpoases":
                dr, info = build_qpoases_drivers(datas, bindir, io)
            elif peer == "acados":
                dr, info = build_acados_drivers(datas, build / "acados", bindir, io)
            else:
                raise BenchError(f"unknown peer {peer!r} (known: {', '.join(PEER_SOLVERS)})")
            drivers.update(dr)
            peer_info[peer] = {"available": True, "info": info}
        except Exception as e:  # a peer that cannot be built is reported
            reason = f"{type(e).__name__}: {e}" if not isinstance(e, BenchError) else str(e)
            for solver in PEER_SOLVERS.get(peer, (peer,)):
                unavailable[solver] = _available(reason)
            peer_info[peer] = _available(reason)
            log(f"{peer} unavailable: {reason}")

    # 4. timing, one driver at a time (nothing else running), then the Python reference
    log(f"timing ({reps} repetitions of {n} solves per solver and controller)")
    runs: dict[str, dict[str, dict]] = {c: {} for c in cfg.controllers}
    for (solver, name), drv in bar_over(drivers.items(), "timing", "driver"):
        try:
            runs[name][solver] = run_timing(drv, seqs[name].n, reps, io_dir)
        except BenchError as e:
            runs[name][solver] = _available(str(e))
    log("timing the Python reference")
    for name, d in datas.items():
        runs[name]["python"] = time_python(d, seqs[name])
    for name in cfg.controllers:
        for solver, u in unavailable.items():
            runs[name].setdefault(solver, u)

    # 5. instructions
    instr: dict[str, dict] = {c: {} for c in cfg.controllers}
    profiles = {}
    if callgrind and not shutil.which("valgrind"):
        callgrind_reason = "valgrind not found"
    elif not callgrind:
        callgrind_reason = "--no-callgrind"
    else:
        callgrind_reason = None
        log("counting instructions (callgrind)")
        todo = [(k, d) for k, d in drivers.items() if runs[k[1]][k[0]].get("available", True)]
        with cf.ThreadPoolExecutor(max_workers=2) as ex:
            futs = {ex.submit(run_callgrind, d, seqs[k[1]].n, io_dir): k for k, d in todo}
            for name in cfg.controllers:
                for law in ("qp", "explicit"):
                    k = (f"mpcgen_{law}", name)
                    if k in drivers and shutil.which("callgrind_annotate"):
                        p = out / f"profile_{name}_{law}.txt"
                        futs[ex.submit(profile, drivers[k], seqs[name].n, p)] = ("profile", name)
                        profiles[f"{name}_{law}"] = str(p)
            for fut in bar_over(cf.as_completed(futs), "callgrind", "run", total=len(futs)):
                solver, name = futs[fut]
                try:
                    res = fut.result()
                except BenchError as e:
                    res = {"unavailable": str(e)}
                if solver != "profile":
                    instr[name][solver] = res
    if callgrind_reason:
        for name in cfg.controllers:
            for solver in runs[name]:
                instr[name][solver] = {"unavailable": callgrind_reason}
    for name in cfg.controllers:
        instr[name].setdefault("python", {"unavailable": "not counted (Python)"})

    # 6. references and summaries
    log("high-accuracy references")
    results = {}
    for name, d in datas.items():
        r = runs[name]
        cands = [r[s]["solution"] for s in ("python", "mpcgen_qp", "daqp_blocks", "daqp",
                                             "qpoases_blocks", "hpipm_blocks", "osqp")
                 if s in r and "solution" in r[s]]
        ref, res = reference_plans(d, f_ext[name], cands)
        unc = -solve_refined(d.qp.H, f_ext[name].T).T[:, : d.spec.nu]
        results[name] = summarize(name, d, seqs[name], r, instr[name], ref, unc, res)

    # 7. code size
    size_report = {}
    if sizes:
        log("code size (-Os/-O2, double/float)")
        try:
            size_report = code_sizes(cfg, datas, build, peer_info, "osqp" in peers)
        except BenchError as e:
            size_report = {"available": False, "reason": str(e)}
        if cfg_size is not None and size_report.get("mpcgen"):
            try:
                size_report["mpcgen_size_route"] = code_sizes(
                    cfg_size, datas, build / "size_route", peer_info, False)["mpcgen"]
            except BenchError as e:
                log(f"size-route build failed: {e}")

    # 8. like for like with DAQP over several sequences
    cmp = None
    if compare and callgrind_reason is None:
        cmp = run_compare(cfg, datas, drivers, build, n, fractions, seeds, profile_dir=out)
        profiles.update(cmp["profiles"])

    # 9. the observers' updates
    obs = {}
    if callgrind_reason is None:
        log("observer updates (callgrind)")
        obs = observer_counts(cfg, src, shared, bindir, n=n, seed=seed)

    report = {
        "config": cfg.name, "config_sha256": cfg.sha256,
        "machine": {"platform": platform.platform(), "processor": platform.processor(),
                    "cpus": os.cpu_count(), "cc": cc_version()},
        "settings": {"instances": n, "seed": seed, "reps": reps, "driver_cflags": DRIVER_CFLAGS,
                     "callgrind": callgrind_reason or "per-solve dumps (--toggle-collect, "
                     "--dump-after)", "timing": "clock_gettime(CLOCK_MONOTONIC) per solve, "
                     "least over the repetitions per instance, clock-pair overhead subtracted; "
                     "mean: of the per-solve times; mean_seq: whole sequence without per-solve "
                     "clock reads"},
        "peers": peer_info, "controllers": results, "sizes": size_report,
        "profiles": profiles, "compare": cmp, "observers": obs, "elapsed_s": None,
    }
    report["targets"] = evaluate_targets(results, size_report) + (
        compare_targets(cmp) if cmp else [])
    report["elapsed_s"] = round(time.monotonic() - t_start, 1)
    (out / "bench.json").write_text(json.dumps(report, indent=2, default=_json_default) + "\n")
    return report


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(type(o).__name__)

def main(args) -> int:
    """``mpcgen bench`` with parsed ``args``: run, print the tables, say where it wrote."""
    quick = getattr(args, "quick", False)
    if args.instances is None:
        args.instances = 200 if quick else 1000
    if args.reps is None:
        args.reps = 3 if quick else 10
    if args.seeds is None:
        args.seeds = (0,) if quick else (0, 1)
    if quick:
        args.no_flight = True
    cfg = load(args.config)
    probe_compiler()  # a missing or broken compiler: one line (mpcgen.cli), before any work
    if args.public:
        return _main_public(cfg, args)
    if args.horizons is not None:
        raise UsageError("--horizons: only with --public")
    for n, c in cfg.controllers.items():
        if c.general:  # its drivers, peers and references are the box-constrained QP's
            raise ConfigError(f"controllers.{n}", "output, rate or general constraints or Rd",
                              "a controller with input bounds only (mpcgen bench measures the "
                              "box-constrained QP)")
    peers = tuple(p.strip() for p in (args.peers or ",".join(PEER_SOLVERS)).split(",")
                  if p.strip() and p.strip() != "none")
    unknown = [p for p in peers if p not in PEER_SOLVERS]
    if unknown:
        raise UsageError(f"--peers: {', '.join(unknown)}: expected {', '.join(PEER_SOLVERS)} or none")
    if args.sequence and not Path(args.sequence).is_file():
        raise UsageError(f"--sequence {args.sequence}: no such file")
    out = out_dir(args.out or Path("out") / "bench", "--out")
    build = out_dir(Path(args.build_dir) if args.build_dir else Path("build") / "bench" / cfg.name,
                    "--build-dir")
    cache = Path(args.build_dir) / "cache" if args.build_dir else Path("build") / "bench" / "cache"
    report = run_bench(cfg, out, build, n=args.instances, seed=args.seed,
                       sequence=args.sequence, reps=args.reps, callgrind=not args.no_callgrind,
                       sizes=not args.no_sizes, peers=peers, cache=cache,
                       fractions=args.active, seeds=args.seeds, compare=not args.no_compare)
    print(format_tables(report))
    print(format_observer_table(report.get("observers") or {}))
    print(f"\nwrote {out / 'bench.json'} ({report['elapsed_s']} s)")
    if not args.no_flight:
        _flight_table(cfg, out, build)
    return 0


def _flight_table(cfg, out: Path, build: Path) -> None:
    """The flight C on aarch64 (mpcgen.bench.flight), when the config has one and the cross
    tools are there; flight.json and flight.md beside bench.json."""
    if not has_flight(cfg):
        return
    miss = missing_tools(AARCH64_TOOLS)
    if miss:
        print(f"flight C on aarch64: skipped, missing {', '.join(miss)}")
        return
    r = flight_bench(cfg, build / "flight")
    (out / "flight.json").write_text(json.dumps(r, indent=1) + "\n")
    (out / "flight.md").write_text(format_flight(r) + "\n")
    print(format_flight(r))
    print(f"wrote {out / 'flight.json'} and {out / 'flight.md'}")


PUBLIC_PEERS = ("daqp", "osqp", "tinympc", "cvxpygen", "hpipm", "qpoases")


def _main_public(cfg, args) -> int:
    """``mpcgen bench CONFIG --public``: run, print the tables, say where it wrote."""
    peers = tuple(p.strip() for p in (args.peers or ",".join(PUBLIC_PEERS)).split(",")
                  if p.strip() and p.strip() != "none")
    unknown = [p for p in peers if p not in PUBLIC_PEERS]
    if unknown:
        raise UsageError(f"--peers: {', '.join(unknown)}: expected {', '.join(PUBLIC_PEERS)} or none")
    horizons = args.horizons or ((HORIZONS[0],) if getattr(args, "quick", False) else HORIZONS)
    bench_config(cfg, horizons[0])  # a config the benchmark can take, before any build
    out = out_dir(args.out or Path("out") / "bench", "--out")
    build = out_dir(Path(args.build_dir) if args.build_dir else Path("build") / "bench" / "public",
                    "--build-dir")
    cache = Path(args.build_dir) / "cache" if args.build_dir else Path("build") / "bench" / "cache"
    rep = run_public(cfg, out, build, horizons, peers, reps=args.reps,
                     callgrind=not args.no_callgrind, cache=cache)
    print(format_public(rep))
    print(f"\nwrote {out / 'public.json'} ({rep['elapsed_s']} s)")
    return 0
