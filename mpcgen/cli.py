"""The ``mpcgen`` command line: check, build, sim."""

from __future__ import annotations

import argparse
import importlib
import sys
import warnings
from pathlib import Path

from . import __version__
from .config import ConfigError, load

EXIT_CHECK_FAILED = 1  # mpcgen check --strict: unstable cascade or margins below the config's
EXIT_BAD_CONFIG = 2


def _cmd_check(args) -> int:
    from .analysis import controller_report, format_report
    from .laws import all_law_data

    cfg = load(args.config)
    print(f"config {cfg.name} ({args.config}): {len(cfg.controllers)} controller(s), valid")
    status = 0
    for name, d in all_law_data(cfg).items():
        r = controller_report(d)
        print()
        print(format_report(d, r))
        if not r.stabilizable:
            print(f"  warning: controller {name!r}: the model is not stabilizable; "
                  "the MPC cannot steer its unstable uncontrollable modes", file=sys.stderr)
    for link in cfg.cascade:
        src, dst = cfg.controllers[link.source], cfg.controllers[link.target]
        outs = [dst.labels["outputs"][i] for i in link.into]
        pairs = ", ".join(f"{a} -> {b}" for a, b in zip(src.labels["inputs"], outs))
        print(f"\ncascade {link.source} -> {link.target}: {pairs}"
              f" (rates {1 / src.Ts:g} Hz -> {1 / dst.Ts:g} Hz)")
    if cfg.vehicle is not None and all(isinstance(s.model, str) for s in cfg.controllers.values()):
        from .cascade import analyse, format_report as format_cascade, strict_failures

        rep = analyse(cfg)
        print()
        print(format_cascade(rep))
        failures = strict_failures(cfg, rep)
        for f in failures:
            print(f"  {'FAIL' if args.strict else 'warning'}: {f}")
        if failures and args.strict:
            status = EXIT_CHECK_FAILED
    elif args.strict:
        print("\nno cascade analysis: it needs the quadrotor models (named models and [vehicle])")
    if not args.no_certify:
        import tempfile

        from .certify import format_bounds, qp_work_bounds
        from .runtime import compile_config

        with tempfile.TemporaryDirectory(prefix="mpcgen-check-") as tmp:
            bounds = qp_work_bounds(cfg, compile_config(cfg, Path(tmp)), samples=args.samples)
        print()
        print(format_bounds(bounds))
        for b in bounds.values():
            if args.strict and (b.bound > b.cap or b.target_us > b.budget_us):
                print(f"  FAIL: {b.name}: QP work bound above its cap or time budget")
                status = EXIT_CHECK_FAILED
    return status


def _cmd_build(args) -> int:
    from .codegen import PrecisionWarning, generate

    cfg = load(args.config)
    out = Path(args.out) if args.out else Path("generated") / cfg.name
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", PrecisionWarning)
        files = generate(cfg, out, precision=args.precision)
    for w in caught:
        print(f"mpcgen: warning: {w.message}", file=sys.stderr)
    for f in sorted(files):
        print(f"wrote {out / f}")
    if not args.no_compile:
        from .build import build_extension

        build_dir = Path(args.build_dir) if args.build_dir else Path("build") / cfg.name / args.precision
        so = build_extension(out, build_dir)
        print(f"compiled {so}")
    if args.report:  # Cortex-M4 size and stack table (mpcgen/targets.py), under build/, not out
        from .targets import report_command

        return report_command(cfg, Path(args.build_dir) if args.build_dir else Path("build") / cfg.name)
    return 0


# Subcommands whose own module declares their arguments and does their job:
# (name, module, one-line help, description).
DELEGATED = (
    ("sim", "firmware_sim.run", "fly the controllers in the software-in-the-loop harness",
     "Fly the paper's scenarios against the nonlinear quadrotor with the compiled C (or the "
     "Python reference) and the PIV baselines."),
    ("campaign", "firmware_sim.campaign", "many SIL flights over uncertain plant parameters (Dask)",
     "K SIL flights, each with its own seed and sampled plant parameters (the controllers keep "
     "their nominal model), run as Dask tasks; results are written incrementally and a rerun "
     "resumes."),
    ("bench", "mpcgen.bench", "time and count instructions per solve, beside peer solvers",
     "Side-by-side per-solve timing (median/p99/max µs) and callgrind instruction counts of "
     "mpcgen's explicit and QP laws, DAQP (on the same blocks as mpcgen and on the whole QP), "
     "OSQP's generated C and the Python reference, on the same instances; then mpcgen's QP "
     "against DAQP on sequences at several active fractions and seeds (see docs/bench.md)."),
)


def make_parser() -> argparse.ArgumentParser:
    """The ``mpcgen`` argument parser with one subparser per command."""
    p = argparse.ArgumentParser(
        prog="mpcgen",
        description="Turn linear MPCs described in a TOML config into dependency-free C, "
        "and check, fly and benchmark them.",
        epilog="Typical use: mpcgen check config.toml; mpcgen build config.toml; "
        "mpcgen sim config.toml --scenario all --controller all",
    )
    p.add_argument("--version", action="version", version=f"mpcgen {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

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
                   help="skip the sampled QP work bound (it compiles the C, ~2 s)")
    c.add_argument("--samples", type=int, default=5000,
                   help="instances per controller for the QP work bound (default 5000)")
    c.set_defaults(func=_cmd_check)

    b = sub.add_parser("build", help="generate C sources (and compile the Python extension)",
                       description="Write NAME.h/NAME.c per controller and manifest.json, then "
                       "compile them into a cffi extension (unless --no-compile).")
    b.add_argument("config", help="path of the TOML config")
    b.add_argument("--out", help="output directory (default generated/<config name>)")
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
    return p


def main(argv: list[str] | None = None) -> int:
    """Run ``mpcgen`` with ``argv`` (default: the command line); returns the exit status."""
    args = make_parser().parse_args(argv)
    try:
        return args.func(args)
    except ConfigError as e:
        print(f"mpcgen: error: {e}", file=sys.stderr)
        return EXIT_BAD_CONFIG


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
