"""The ``mpcgen`` command line: check, build, sim."""

from __future__ import annotations

import argparse
import errno
import importlib
import os
import sys
import time
import warnings
from pathlib import Path

from firmware_sim.generic import scenarios
from firmware_sim.run import is_quadrotor
from mpcgen.analysis.cascade import not_analysable
from mpcgen.analysis.cascade_check import analyse, format_report as format_cascade, strict_failures
from mpcgen.analysis.costs import CERTIFY_BUDGET_S, build_data_report, certify_plan, samples_within
from mpcgen.analysis.report import contradictory_rows, controller_report, format_report
from mpcgen.analysis.work_bound import certified_bounds, format_bounds, format_certified, qp_work_bounds
from mpcgen.args import MAX_CERTIFY, MAX_SAMPLES, UsageError, bounded_count, out_dir
from mpcgen.build import ToolchainError, build_extension, probe_compiler
from mpcgen.codegen import generate
from mpcgen.config.loader import load
from mpcgen.config.readers import ConfigError
from mpcgen.laws import law_data
from mpcgen.outputs import OutputError
from mpcgen.precision import PrecisionWarning
from mpcgen.progress import bar
from mpcgen.runtime import compile_config
from mpcgen.targets import CORTEX_M4_TOOLS, TargetError, one_line, report_command, require_tools
from mpcgen.user_code import ENV_ALLOW
from mpcgen.version import __version__

EXIT_CHECK_FAILED = 1  # mpcgen check --strict: unstable cascade or margins below the config's
EXIT_BAD_CONFIG = 2


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line ``mpcgen: error: [COMMAND: ]...``."""

    def error(self, message):
        sub = self.prog.split(" ", 1)[1] if " " in self.prog else ""
        self.exit(EXIT_BAD_CONFIG, f"mpcgen: error: {sub + ': ' if sub else ''}{message} "
                                   f"(see {self.prog} --help)\n")


DEFAULT_SAMPLES = 5000  # instances per controller of the QP work bound


def _check_scenarios(cfg) -> str:
    """Validate the ``[[sim.scenario]]`` tables as ``mpcgen sim`` reads them (a ConfigError
    names the first bad key); returns the count for the summary line."""
    if not cfg.sim.scenario:
        return ""
    if is_quadrotor(cfg):
        print("  warning: [[sim.scenario]] tables are not flown for the quadrotor cascade "
              "(mpcgen sim flies its own scenarios)", file=sys.stderr)
        return ""
    return f", {len(scenarios(cfg, flying=False))} sim scenario(s)"


def _cmd_check(args) -> int:
    cfg = load(args.config)
    if not args.no_certify:  # the work bound compiles the C: a compiler that cannot is one line, first
        probe_compiler()
    # progress: each controller's condensing, then the work bound's compile and sampling
    prog = bar(len(cfg.controllers) + (0 if args.no_certify else 2), "check", unit="step")
    datas = {}
    for n, s in cfg.controllers.items():  # part of the validation: a solvable QP
        prog.set_postfix_str(f"condensing {n}")
        datas[n] = law_data(s, cfg.vehicle)
        prog.update()
    flown = _check_scenarios(cfg)
    print(f"config {cfg.name} ({args.config}): {len(cfg.controllers)} controller(s){flown}, valid")
    status = 0
    for name, d in datas.items():
        r = controller_report(d)
        print()
        print(format_report(d, r))
        if not r.stabilizable:
            print(f"  warning: controller {name!r}: the model is not stabilizable; "
                  "the MPC cannot steer its unstable uncontrollable modes", file=sys.stderr)
        why = contradictory_rows(d)
        if why:
            print(f"  {'FAIL' if args.strict else 'warning'}: controller {name!r}: {why}")
            status = EXIT_CHECK_FAILED if args.strict else status
    for link in cfg.cascade:
        src, dst = cfg.controllers[link.source], cfg.controllers[link.target]
        outs = [dst.labels["outputs"][i] for i in link.into]
        pairs = ", ".join(f"{a} -> {b}" for a, b in zip(src.labels["inputs"], outs))
        print(f"\ncascade {link.source} -> {link.target}: {pairs}"
              f" (rates {1 / src.Ts:g} Hz -> {1 / dst.Ts:g} Hz)")
    why_not = not_analysable(cfg, datas)
    if why_not is None:
        rep = analyse(cfg, datas=datas)
        print()
        print(format_cascade(rep))
        failures = strict_failures(cfg, rep)
        for f in failures:
            print(f"  {'FAIL' if args.strict else 'warning'}: {f}")
        if failures and args.strict:
            status = EXIT_CHECK_FAILED
    else:
        print(f"\nno cascade analysis: {why_not}")
    skip = None if args.samples is not None else certify_plan(datas)
    if skip is not None and not args.no_certify:
        prog.close()
        print(f"\n{skip}")
    elif not args.no_certify:
        import tempfile

        with tempfile.TemporaryDirectory(prefix="mpcgen-check-") as tmp:
            t0 = time.perf_counter()
            prog.set_postfix_str("compiling the C")
            module = compile_config(cfg, Path(tmp))
            prog.update()
            prog.set_postfix_str("sampling the QP work bound")
            samples, note = (args.samples, None) if args.samples is not None else samples_within(
                module, cfg, DEFAULT_SAMPLES, CERTIFY_BUDGET_S - (time.perf_counter() - t0))
            bounds = qp_work_bounds(cfg, module, samples=samples)
            prog.update()
        prog.close()
        print()
        if note:
            print(note)
        print(format_bounds(bounds))
        for b in bounds.values():
            if args.strict and (b.bound > b.cap or b.target_us > b.budget_us):
                print(f"  FAIL: {b.name}: QP work bound above its cap or time budget")
                status = EXIT_CHECK_FAILED
    if args.certify:
        status = max(status, _certify(cfg, args))
    return status


def _certify(cfg, args) -> int:
    """``mpcgen check --certify``: the exact worst-case iterations (exit 1 under --strict when
    a bound is not proven, reaches the cap or does not fit the budget)."""
    import tempfile

    pbar = bar(None, "certify", unit="region")

    def progress(name, grp, done, todo):
        pbar.set_description(f"certify {name} blocks {grp}")
        pbar.n = done
        pbar.set_postfix(open=todo, refresh=True)

    with tempfile.TemporaryDirectory(prefix="mpcgen-certify-") as tmp:
        bounds = certified_bounds(cfg, compile_config(cfg, Path(tmp)), warm=args.certify_warm,
                                  max_regions=args.max_regions, progress=progress,
                                  max_seconds=args.certify_seconds)
    pbar.close()
    print()
    print(format_certified(bounds))
    status = 0
    for b in bounds.values():
        bad = b.status == "stopped" or (b.status == "certified" and (
            b.worst > b.cap or b.target_us > b.budget_us))
        if args.strict and bad:
            print(f"  FAIL: {b.name}: certified QP work not proven, at its cap or over its budget")
            status = EXIT_CHECK_FAILED
    return status


def default_out(name: str, precision: str) -> Path:
    """Where ``mpcgen build`` writes without ``--out``: generated/<name>/ for double, its
    float/ subdirectory for float (so neither precision overwrites the other)."""
    base = Path("generated") / name
    return base if precision == "double" else base / precision


def _precision_in(out: Path) -> str | None:
    """The precision of the sources in ``out`` (its manifest's), None without a readable one."""
    import json

    try:
        return json.loads((out / "manifest.json").read_text(encoding="utf-8")).get("precision")
    except (OSError, ValueError, AttributeError):
        return None  # no manifest; one that is not mpcgen's is refused by mpcgen.outputs


def _cmd_build(args) -> int:
    cfg = load(args.config)
    if not args.no_compile:  # a missing or broken compiler is one line, before any writing
        probe_compiler()
    if args.report:
        try:
            require_tools(CORTEX_M4_TOOLS)
        except TargetError as e:
            raise UsageError(f"build --report: Cortex-M4: {one_line(e)}") from None
    out = out_dir(args.out if args.out else default_out(cfg.name, args.precision), "--out")
    other = _precision_in(out)
    if other not in (None, args.precision):
        raise UsageError(f"--out {out}: it holds the {other} sources (its manifest.json); a "
                         f"{args.precision} build does not overwrite them: give another --out "
                         f"(by default a {args.precision} build goes to "
                         f"{default_out(cfg.name, args.precision)})")
    build_dir = out_dir(args.build_dir, "--build-dir") if args.build_dir else None
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", PrecisionWarning)
        files = generate(cfg, out, precision=args.precision)
    for w in caught:
        print(f"mpcgen: warning: {w.message}", file=sys.stderr)
    for f in sorted(files):
        print(f"wrote {out / f}")
    line, warn = build_data_report(files, args.precision)
    print(line)
    if warn:
        print(f"mpcgen: warning: {warn}", file=sys.stderr)
    if not args.no_compile:
        so = build_extension(out, build_dir or Path("build") / cfg.name / args.precision)
        print(f"compiled {so}")
    if args.report:  # Cortex-M4 size and stack table (mpcgen/targets/), under build/, not out
        return report_command(cfg, build_dir or Path("build") / cfg.name)
    return 0


# Subcommands whose own module declares their arguments and does their job:
# (name, module, one-line help, description).
DELEGATED = (
    ("sim", "firmware_sim.run", "fly the controllers in the software-in-the-loop harness",
     "Fly a config's scenarios with the compiled C (or the Python reference): the quadrotor "
     "cascade's (the paper's) against the nonlinear quadrotor, beside the PIV baselines; any "
     "other config's [[sim.scenario]] tables against each controller's own model (its CasADi "
     "function, else the linear model), with per-status counts and failed flights marked."),
    ("campaign", "firmware_sim.campaign", "many SIL flights over uncertain plant parameters (Dask)",
     "K SIL flights, each with its own seed and sampled plant parameters (the controllers keep "
     "their nominal model), run as Dask tasks; results are written incrementally and a rerun "
     "resumes."),
    ("faults", "firmware_sim.faults.campaign", "fly the fault catalogue (sensor loss, delays, motor, ...)",
     "Fly every fault of the catalogue (motion-capture loss, glitches and NaN frames, extra "
     "latency, skipped solves, a weak motor, battery sag, initial tilt, IMU and accelerometer "
     "faults) with many seeds, with the compiled C; writes faults.md and faults.json."),
    ("bench", "mpcgen.bench", "time and count instructions per solve, beside peer solvers",
     "Side-by-side per-solve timing (median/p99/max µs) and callgrind instruction counts of "
     "mpcgen's explicit and QP laws, DAQP (on the same blocks as mpcgen and on the whole QP), "
     "OSQP's generated C and the Python reference, on the same instances; then mpcgen's QP "
     "against DAQP on sequences at several active fractions and seeds (see docs/bench.md)."),
)


def make_parser() -> argparse.ArgumentParser:
    """The ``mpcgen`` argument parser with one subparser per command."""
    p = _Parser(
        prog="mpcgen",
        description="Turn linear MPCs described in a TOML config into dependency-free C, "
        "and check, fly and benchmark them.",
        epilog="Typical use: mpcgen check config.toml; mpcgen build config.toml; "
        "mpcgen sim config.toml --scenario all --controller all",
    )
    p.add_argument("--version", action="version", version=f"mpcgen {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    p.subcommands = sub.choices  # name -> parser, for errors in the subcommand's own words

    c = sub.add_parser("check", help="validate a config and report on each controller",
                       description="Validate CONFIG, then print per controller its dimensions, "
                       "rate, horizon, cond(H), controllability and first-move gains, and for a "
                       "quadrotor cascade the closed-loop analysis of all loops at their rates "
                       "(spectral radius, time-scale separation, delay and gain margins).")
    c.add_argument("config", help="path of the TOML config")
    c.add_argument("--strict", action="store_true",
                   help="exit 1 when the cascade is unstable or a loop's delay or gain margin is "
                   "below [analysis] min_delay_margin / min_gain_margin, or a QP work bound "
                   "exceeds its iteration cap or time budget")
    c.add_argument("--no-certify", action="store_true",
                   help="skip the sampled QP work bound (it compiles the C, ~2 s; skipped anyway, "
                   "saying so, where compiling would take check past a minute)")
    c.add_argument("--samples", type=bounded_count(MAX_SAMPLES), default=None,
                   help=f"instances per controller for the QP work bound (default {DEFAULT_SAMPLES}, "
                   "fewer where the solves would take check past a minute; given: exactly N)")
    c.add_argument("--certify", action="store_true",
                   help="also certify the exact worst-case QP iterations over each controller's "
                   "region ([controllers.NAME.region]), with a witness replayed through the C")
    c.add_argument("--certify-warm", action="store_true",
                   help="with --certify: also the warm start from any final active set of the "
                   "region, as it is and shifted by one move (slower)")
    c.add_argument("--max-regions", type=bounded_count(MAX_CERTIFY), default=20000,
                   help="with --certify: stop (and claim no bound) beyond this many regions per "
                   "group of blocks (default 20000)")
    c.add_argument("--certify-seconds", type=bounded_count(MAX_CERTIFY), default=240,
                   help="with --certify: stop (and claim no bound) a controller's certification "
                   "after this many seconds (default 240)")
    c.set_defaults(func=_cmd_check)

    b = sub.add_parser("build", help="generate C sources (and compile the Python extension)",
                       description="Write NAME.h/NAME.c per controller and manifest.json, then "
                       "compile them into a cffi extension (unless --no-compile).")
    b.add_argument("config", help="path of the TOML config")
    b.add_argument("--out", help="output directory (default generated/<config name>, and its float/ "
                   "for --precision float); a directory holding the other precision's sources is refused")
    b.add_argument("--precision", choices=("double", "float"), default="double",
                   help="type of mpcgen_real (default double)")
    b.add_argument("--no-compile", action="store_true", help="only write the C sources")
    b.add_argument("--build-dir", help="where the extension is compiled (default build/<name>/<precision>)")
    b.add_argument("--report", action="store_true",
                   help="also compile the float build for Cortex-M4 (arm-none-eabi-gcc) and print its "
                   "size and stack table; written as markdown to <build dir>/cortex-m4/report.md")
    b.set_defaults(func=_cmd_build)

    for name, module, help_, description in DELEGATED:
        sp = sub.add_parser(name, help=help_, description=description)
        mod = importlib.import_module(module)
        mod.add_arguments(sp)
        sp.set_defaults(func=lambda args, mod=mod: mod.main(args) or 0)
    for sp in sub.choices.values():
        sp.add_argument("--allow-code", action="store_true",
                        help="let the config's models run code: import a python = \"module:function\" "
                        "model, load a .casadi file that loads a shared library (off by default)")
    return p


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit status (2 for any bad config, argument or path,
    printed as one line ``mpcgen: error: ...``)."""
    parser = make_parser()
    args, extra = parser.parse_known_args(argv)
    if extra:  # in the words of the subcommand that was given them
        parser.subcommands[args.command].error(f"unrecognized arguments: {' '.join(extra)}")
    saved = os.environ.get(ENV_ALLOW)
    if getattr(args, "allow_code", False):  # the environment carries it to worker processes
        os.environ[ENV_ALLOW] = "1"
    try:
        return args.func(args)
    except (ConfigError, UsageError, OutputError, ToolchainError) as e:
        print(f"mpcgen: error: {e}", file=sys.stderr)
        return EXIT_BAD_CONFIG
    except OSError as e:  # a path of the command line that cannot be read or written
        where = f"{e.filename}: " if e.filename else ""
        hint = "; free some space, or write elsewhere (--out, --build-dir)" if e.errno == errno.ENOSPC else ""
        print(f"mpcgen: error: {where}{e.strerror or e}{hint}", file=sys.stderr)
        return EXIT_BAD_CONFIG
    finally:
        if saved is None:
            os.environ.pop(ENV_ALLOW, None)
        else:
            os.environ[ENV_ALLOW] = saved


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
