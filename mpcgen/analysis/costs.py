"""What a config costs: the bytes of its generated data, and the share of ``mpcgen check``'s
minute its parts may take.

The size bounds of :mod:`mpcgen.config.limits` accept QPs of up to 1000 moves. Their controllers
cost what their data costs: the dense route stores about ``nz (np + nz)`` reals (a QP of
1000 moves: some 24 MB of double, a 70 MB C file that takes minutes to compile). So
``mpcgen build`` reports the data's bytes and warns past :data:`DATA_WARN_BYTES`, and
``mpcgen check`` keeps its minute by planning its expensive part, the sampled QP work bound
(it compiles the C and runs it on thousands of instances): skipped when compiling would
take most of the minute, and with fewer instances when the solves would.
"""

from __future__ import annotations

import re
import time

import numpy as np

from mpcgen.laws import LawData
from mpcgen.runtime import CController

# Constant data above this warns at build time: the flash of a typical microcontroller (a
# Cortex-M4 of 1 MB holds the code and the data).
DATA_WARN_BYTES = 1_000_000

CHECK_BUDGET_S = 60.0  # mpcgen check of any accepted config, on 2 cores
# The work bound's share: what is left after the condensing and the report (a few seconds
# at 1000 moves), with margin for a slower host.
CERTIFY_BUDGET_S = 25.0
# Generating and compiling the C: about 23 bytes of source per real, written at ~2 MB/s and
# compiled by gcc -O2 at ~0.45 MB/s (measured on a QP of 1000 moves: 70 MB, 40 s + 155 s).
SECONDS_PER_REAL = 23.0 / 2e6 + 23.0 / 0.45e6

_ARRAY = re.compile(r"^(?:static )?const (mpcgen_real|int|unsigned char|signed char) \w+\[(\d+)\]",
                    re.M)


def data_bytes(text: str, real_size: int) -> int:
    """Bytes of the constant arrays defined in the C source ``text`` (sized by a number)."""
    size = {"mpcgen_real": real_size, "int": 4, "unsigned char": 1, "signed char": 1}
    return sum(size[t] * int(n) for t, n in _ARRAY.findall(text))


def build_data_report(files: dict[str, str], precision: str) -> tuple[str, str | None]:
    """The line ``mpcgen build`` prints about the generated data, and its warning or None."""
    real = 8 if precision == "double" else 4
    per = {f[:-2]: data_bytes(t, real) for f, t in sorted(files.items()) if f.endswith(".c")}
    total = sum(per.values())
    parts = ", ".join(f"{n} {_human(b)}" for n, b in per.items() if b)
    line = f"data: {_human(total)} of constant tables ({parts})"
    warn = None
    if total > DATA_WARN_BYTES:
        warn = (f"the generated data takes {_human(total)}, more than the {_human(DATA_WARN_BYTES)} "
                "flash of a typical microcontroller (shorten the horizon, block the moves with Nc "
                "or move_blocks, or use optimize = \"size\" where it applies)")
    return line, warn


def _human(b: int) -> str:
    return f"{b / 1e6:.1f} MB" if b >= 1e6 else (f"{b / 1e3:.1f} kB" if b >= 1e3 else f"{b} B")


def data_reals(d: LawData) -> int:
    """An estimate of the reals of one controller's generated data (the dense route's gain
    and inverse Hessian, and for a general controller its rows G and W)."""
    s = d.spec
    reals = d.nz * (d.n_param + s.nu) + d.nz * d.nz
    if s.general:
        reals += 2 * d.rows.m * d.nz
    return int(reals)


def compile_seconds(datas: dict[str, LawData]) -> float:
    """An estimate of the seconds to generate and compile the config's C."""
    return SECONDS_PER_REAL * sum(data_reals(d) for d in datas.values())


def certify_plan(datas: dict[str, LawData]) -> str | None:
    """None when the work bound fits ``mpcgen check``'s minute, else the one line saying why
    it is skipped."""
    t = compile_seconds(datas)
    if t <= CERTIFY_BUDGET_S / 2:
        return None
    return (f"QP work bound: skipped (compiling the generated C would take ~{t:.0f} s, beyond "
            f"check's {CHECK_BUDGET_S:.0f} s; mpcgen build the config and run mpcgen check "
            "--samples N to sample it anyway)")


def samples_within(module, cfg, requested: int, budget_s: float) -> tuple[int, str | None]:
    """The instances per controller that the sampled work bound can afford in ``budget_s``
    (a few solves of each controller timed), and the one line saying so when fewer than
    ``requested``."""
    rng = np.random.default_rng(1)
    per_instance = 0.0
    for name, spec in cfg.controllers.items():
        ctl = CController(module, name)
        ctl.qp(np.zeros(spec.nx), np.zeros(spec.N * spec.ny), spec.u_ref)  # warm the caches
        t0 = time.perf_counter()
        for _ in range(5):
            ctl.init()
            ctl.qp(rng.uniform(-1, 1, spec.nx), rng.uniform(-1, 1, spec.N * spec.ny), spec.u_ref)
        solve = (time.perf_counter() - t0) / 5
        per_instance += 3 * solve  # a cold solve, then a warm pair (and the timing's reruns)
    n = max(50, int(budget_s / max(per_instance, 1e-9)))
    if n >= requested:
        return requested, None
    return n, (f"QP work bound: {n} of {requested} instances sampled (a solve takes "
               f"~{1e3 * per_instance / 3:.1f} ms here; check keeps to {CHECK_BUDGET_S:.0f} s; "
               "--samples N samples N)")
