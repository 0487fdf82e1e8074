"""aarch64 (Jetson-class flight computer): the generated C and the golden-vector driver
cross-compiled with ``aarch64-linux-gnu-gcc -static -O2``, run under ``qemu-aarch64`` and
compared with the Python reference; the same build on the host, and the difference between
the two platforms."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mpcgen.build import controllers_in
from mpcgen.config.types import Config
from mpcgen.targets.golden import (
    Agreement,
    Golden,
    Outputs,
    agreement,
    build_driver,
    golden_vectors,
    parse_outputs,
    rel_err,
    run_driver,
    write_inputs,
)
from mpcgen.targets.toolchain import AARCH64_TOOLS, WARNINGS, generate_quiet, require_tools


@dataclass
class CrossRun:
    """One build of a config's C run on golden vectors."""

    precision: str
    src: Path  # the generated sources
    inputs: Path  # the golden instances, as the driver reads them
    outputs: dict[str, Outputs]
    agreement: dict[str, Agreement]
    diagnostics: str  # compiler warnings (empty when warning-free)


def aarch64_run(cfg: Config, work_dir: Path, precision: str = "double",
                goldens: dict[str, Golden] | None = None, n: int = 200) -> CrossRun:
    """Generate ``cfg`` in ``precision``, cross-compile every ``*.c`` with the driver
    (``aarch64-linux-gnu-gcc -static -O2``), run it under qemu-aarch64 on golden vectors and
    compare with the reference. Raises :class:`TargetError` when a tool is missing or fails."""
    require_tools(AARCH64_TOOLS)
    work_dir = Path(work_dir)
    src = generate_quiet(cfg, work_dir / f"src_{precision}", precision)
    goldens = goldens if goldens is not None else golden_vectors(cfg, n)
    inputs = write_inputs(work_dir / "golden_inputs.txt", goldens)
    exe, diag = build_driver(src, work_dir / f"aarch64_{precision}")
    outs = parse_outputs(run_driver(exe, inputs), controllers_in(src))
    return CrossRun(precision, src, inputs, outs, agreement(goldens, outs, precision), diag)


def host_outputs(run: CrossRun, work_dir: Path, cc: str = "gcc") -> dict[str, Outputs]:
    """The same sources, driver and inputs as ``run``, built (-O2) and run on the host."""
    exe, _ = build_driver(run.src, Path(work_dir) / f"host_{run.precision}", cc=cc,
                          cflags=("-O2", *WARNINGS))
    return parse_outputs(run_driver(exe, run.inputs, emulator=None), controllers_in(run.src))


def platform_difference(a: dict[str, Outputs], b: dict[str, Outputs]) -> dict[str, tuple[float, bool]]:
    """Per controller: the worst relative difference of all outputs (u of both laws, the
    plan, statuses and iteration counts) between two runs, and whether they are bit-identical."""
    res = {}
    for n in a:
        x = np.hstack([a[n].u_explicit, a[n].z_qp, a[n].st_qp[:, None], a[n].iterations[:, None]])
        y = np.hstack([b[n].u_explicit, b[n].z_qp, b[n].st_qp[:, None], b[n].iterations[:, None]])
        worst = max(rel_err(x[k], y[k]) for k in range(x.shape[0]))
        res[n] = (worst, bool(np.array_equal(x, y) and np.array_equal(a[n].st_explicit, b[n].st_explicit)))
    return res


