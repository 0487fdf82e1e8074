"""Running the drivers: per-solve times (``time`` mode), per-solve instruction counts
(callgrind, one profile dump per solve), whole-sequence profiles (callgrind_annotate), and
the Python reference law timed in-process."""

from __future__ import annotations

import dataclasses
import os
import re
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from mpcgen.bench.drivers import Driver
from mpcgen.bench.sequences import Sequence
from mpcgen.bench.toolchain import BenchError, run
from mpcgen.config.types import Law
from mpcgen.laws import LawData, PythonLaw


def run_timing(drv: Driver, n: int, reps: int, workdir: Path) -> dict:
    """Run a driver in "time" mode; returns solutions, statuses, iterations and times."""
    outf = workdir / f"{drv.controller}_{drv.solver}.time.bin"
    run([drv.exe, "time", drv.problem, drv.input, n, reps, outf])
    a = np.fromfile(outf, dtype=np.float64)
    k = n * drv.nout
    return {
        "solution": a[:k].reshape(n, drv.nout), "status": a[k : k + n].astype(int),
        "iterations": a[k + n : k + 2 * n].astype(int), "ns": a[k + 2 * n : k + 3 * n],
        "seq_mean_ns": float(a[k + 3 * n]), "clock_overhead_ns": float(a[k + 3 * n + 1]),
    }


def run_callgrind(drv: Driver, n: int, workdir: Path) -> np.ndarray:
    """Instructions of each of the ``n`` solves (callgrind, one dump per call)."""
    d = workdir / f"cg_{drv.controller}_{drv.solver}"
    shutil.rmtree(d, ignore_errors=True)
    d.mkdir(parents=True)
    env = dict(os.environ, LD_BIND_NOW="1")  # no lazy symbol binding inside the first solve
    run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={d / 'cg.out'}",
          f"--toggle-collect={drv.count_fn}", f"--dump-after={drv.count_fn}",
          "--dump-instr=no", "--dump-line=no", "--compress-strings=no",
          drv.exe, "count", drv.problem, drv.input, n], env=env, timeout=1800)
    counts = {}
    for f in d.glob("cg.out.*"):
        m = re.fullmatch(r"cg\.out\.(\d+)", f.name)
        if not m:
            continue
        text = f.read_text(errors="replace")
        t = re.search(r"^(?:totals|summary):\s*(\d+)", text, re.M)
        counts[int(m.group(1))] = int(t.group(1)) if t else 0
    shutil.rmtree(d, ignore_errors=True)
    if len(counts) < n:
        raise BenchError(f"callgrind gave {len(counts)} dumps for {n} calls of {drv.count_fn}")
    return np.array([counts[i] for i in sorted(counts)[:n]], dtype=float)


def profile(drv: Driver, n: int, path: Path) -> None:
    """callgrind_annotate of all solves together, by function and by source line."""
    with tempfile.TemporaryDirectory(dir=path.parent) as tmp:
        cg = Path(tmp) / "cg.out"
        run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={cg}",
              f"--toggle-collect={drv.count_fn}", drv.exe, "count", drv.problem, drv.input, n],
             env=dict(os.environ, LD_BIND_NOW="1"), timeout=1800)
        p = run(["callgrind_annotate", "--auto=yes", "--threshold=99", str(cg)])
        path.write_text(p.stdout)


def time_python(data: LawData, seq: Sequence) -> dict:
    """The Python reference law (box QP by OSQP at 1e-11 plus active-set polish), timed per
    solve with perf_counter_ns."""
    spec = dataclasses.replace(data.spec, law=Law.QP)
    law = PythonLaw(dataclasses.replace(data, spec=spec))
    n = seq.n
    ns, plans, status = np.zeros(n), np.zeros((n, data.nz)), np.zeros(n, dtype=int)
    for i in range(n):
        t0 = time.perf_counter_ns()
        _, st = law.solve(seq.x[i], seq.w[i], seq.ud[i])
        ns[i] = time.perf_counter_ns() - t0
        plans[i], status[i] = law.plan.ravel(), st
    return {"solution": plans, "status": status, "iterations": np.zeros(n, dtype=int), "ns": ns,
            "seq_mean_ns": float(ns.mean()), "clock_overhead_ns": 0.0}

