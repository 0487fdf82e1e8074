"""The cost of each generated observer's update (``NAME_observer_update``), counted by
callgrind over a sequence drawn from its own Python reference: measurements around its
steady state with 5 % of frames missed and 1 % glitched (gated), inputs at u_ref plus noise.
Reported beside the MPCs' per-solve counts."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mpcgen.bench.drivers import C_DIR, DRIVER_CFLAGS, Driver
from mpcgen.bench.measure import run_callgrind
from mpcgen.bench.toolchain import cc, compile_many
from mpcgen.config.types import Config
from mpcgen.observer import observer_designs


def observer_sequence(d, n: int, seed: int) -> np.ndarray:
    """``n`` observer steps ``[fresh; y; u]`` (doubles), reproducible from ``seed``."""
    rng = np.random.default_rng([seed, 0x0B5])
    s = d.spec
    rows = np.zeros((n, 1 + d.nm + s.nu))
    for k in range(n):
        fresh = rng.random() > 0.05
        y = np.sqrt(np.diag(d.V)) * rng.normal(size=d.nm)
        if rng.random() < 0.01:
            y[0] += 1.0
        rows[k] = np.concatenate([[1.0 if fresh else 0.0], y, s.u_ref + 0.01 * rng.normal(size=s.nu)])
    return rows


def observer_counts(cfg: Config, src: Path, shared: list[str], bindir: Path, n: int = 1000,
                    seed: int = 0) -> dict[str, dict]:
    """Instructions per ``NAME_observer_update`` (mean, p99, max) for every observer of
    ``cfg``, whose generated sources are in ``src``."""
    designs = observer_designs(cfg)
    if not designs:
        return {}
    jobs, drivers = [], {}
    for name, d in designs.items():
        inp = bindir / f"{name}_observer.in.bin"
        observer_sequence(d, n, seed).astype(np.float64).tofile(inp)
        exe = bindir / f"{name}_observer_update"
        jobs.append([cc(), *DRIVER_CFLAGS, f"-I{src}", f"-I{C_DIR}",
                     f'-DBENCH_HEADER="{name}_observer.h"', f"-DBENCH_CTL={name}",
                     f"-DBENCH_CTLU={name.upper()}", C_DIR / "driver_observer.c",
                     src / f"{name}_observer.c", "-lm", "-o", exe])
        drivers[name] = (Driver("observer", name, exe, inp, inp, d.ns, f"{name}_observer_update"), d)
    compile_many(jobs)
    out = {}
    for name, (drv, d) in drivers.items():
        c = run_callgrind(drv, n, bindir)
        out[name] = {"ns": d.ns, "nm": d.nm, "delay_steps": d.delay_steps, "rate_hz": 1.0 / d.h,
                     "mean": float(c.mean()), "p99": float(np.percentile(c, 99)),
                     "max": float(c.max()), "instances": n}
    return out


def format_observer_table(obs: dict[str, dict]) -> str:
    """The observers' instruction counts as a markdown table."""
    if not obs:
        return ""
    lines = ["", "Observer update (NAME_observer_update, callgrind, gcc -O2, double):", "",
             "| observer | states / measured | rate | instructions mean / p99 / max | per second of flight |",
             "|---|---|---|---|---|"]
    for name, o in obs.items():
        lines.append(f"| {name} | {o['ns']} / {o['nm']} | {o['rate_hz']:g} Hz | "
                     f"{o['mean']:.0f} / {o['p99']:.0f} / {o['max']:.0f} | "
                     f"{o['mean'] * o['rate_hz'] / 1e6:.2f} M |")
    return "\n".join(lines)
