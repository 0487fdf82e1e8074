"""The benchmark drivers of mpcgen's own code: a C executable per controller and law around
the generated sources (``c/driver_mpcgen.c``), and the plain-loop baseline of the explicit
law (``c/driver_plain.c``). Each driver reads its instances from a file, solves them in order
and either times each solve or runs once for callgrind (``c/bench_common.h``)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

from mpcgen.bench.toolchain import cc, compile_many
from mpcgen.codegen import generate
from mpcgen.config.types import Config
from mpcgen.laws import LawData
from mpcgen.precision import PRECISION

C_DIR = Path(__file__).resolve().parent / "c"
DRIVER_CFLAGS = ("-O2", "-g", "-std=c99")


@dataclass
class Driver:
    """A compiled benchmark executable: ``exe time|count PROBLEM INPUT N ...``."""

    solver: str
    controller: str
    exe: Path
    problem: Path
    input: Path
    nout: int
    count_fn: str  # the function callgrind counts


def generate_sources(cfg: Config, dest: Path, precision: str) -> tuple[list[str], list[str]]:
    """Generated C of ``cfg`` in ``dest``; returns (controller .c files, shared .c files:
    the solver and the observers). The flight software (``CONFIG_flight.c``) and the
    observed controllers' steps (``NAME_step.c``) call the controllers' entry points, so a
    driver of one controller cannot link them; :mod:`.flight` measures the flight C."""
    files = generate(cfg, dest, precision=precision, warn=False)
    csrc = sorted(f for f in files if f.endswith(".c")
                  and f != f"{cfg.name}_flight.c" and not f.endswith("_step.c"))
    own = [f for f in csrc if f[:-2] in cfg.controllers]
    return own, [f for f in csrc if f not in own]


def render_plain_loop(data: LawData) -> str:
    """The baseline of the explicit law: u = K [x; w; ud] + k0 with K, k0 the first NU rows
    of the same G, g0 as the generated code, as one plain loop per input."""
    s, lit = data.spec, PRECISION["double"].literal
    K, k0 = data.G[: s.nu], data.g0[: s.nu]
    nw = s.N * s.ny
    rows = ",\n".join("    {" + ", ".join(lit(v) for v in r) + "}" for r in K)
    return f"""/* Baseline for mpcgen bench: plain loop over the first-move gain of "{s.name}". */
static const double K[{s.nu}][{data.n_param}] = {{
{rows}
}};
static const double k0[{s.nu}] = {{{", ".join(lit(v) for v in k0)}}};

void plain_explicit(const double *x, const double *w, const double *ud, double *u)
{{
    int i, j;
    for (i = 0; i < {s.nu}; ++i) {{
        double acc = k0[i];
        for (j = 0; j < {s.nx}; ++j) acc += K[i][j] * x[j];
        for (j = 0; j < {nw}; ++j) acc += K[i][{s.nx} + j] * w[j];
        for (j = 0; j < {s.nu}; ++j) acc += K[i][{s.nx + nw} + j] * ud[j];
        u[i] = acc;
    }}
}}
"""


def size_route(cfg: Config) -> Config | None:
    """The config with every controller on ``optimize = "size"``, or None when it is already."""
    if all(c.optimize == "size" for c in cfg.controllers.values()):
        return None
    ctl = {n: dataclasses.replace(c, optimize="size") for n, c in cfg.controllers.items()}
    return dataclasses.replace(cfg, controllers=ctl)


def build_mpcgen_drivers(cfg: Config, datas: dict[str, LawData], src: Path, shared: list[str],
                         bindir: Path, io: dict[str, dict], suffix: str = "",
                         plain: bool = True) -> dict[tuple, Driver]:
    """Compile the drivers of ``NAME_explicit`` and ``NAME_qp`` (solver names suffixed with
    ``suffix``) and, with ``plain``, the plain-loop baseline, for every controller; keyed by
    (solver, controller)."""
    cc_, out, jobs = cc(), {}, []
    for name, d in datas.items():
        s = d.spec
        for law, qp in (("explicit", 0), ("qp", 1)):
            exe = bindir / f"{name}_mpcgen_{law}{suffix}"
            jobs.append([cc_, *DRIVER_CFLAGS, f"-I{src}", f"-I{C_DIR}",
                         f'-DBENCH_HEADER="{name}.h"', f"-DBENCH_CTL={name}",
                         f"-DBENCH_CTLU={name.upper()}", f"-DBENCH_LAW_QP={qp}",
                         C_DIR / "driver_mpcgen.c", src / f"{name}.c",
                         *[src / f for f in shared], "-lm", "-o", exe])
            out[(f"mpcgen_{law}{suffix}", name)] = Driver(
                f"mpcgen_{law}{suffix}", name, exe, io[name]["problem"], io[name]["p"],
                d.nz if qp else s.nu, f"{name}_{law}")
        if not plain:
            continue
        plain_c = bindir / f"plain_{name}.c"
        plain_c.write_text(render_plain_loop(d))
        exe = bindir / f"{name}_plain"
        jobs.append([cc_, *DRIVER_CFLAGS, f"-I{C_DIR}", f"-DB_NX={s.nx}",
                     f"-DB_NW={s.N * s.ny}", f"-DB_NU={s.nu}", C_DIR / "driver_plain.c",
                     plain_c, "-lm", "-o", exe])
        out[("plain_loop", name)] = Driver("plain_loop", name, exe, io[name]["problem"],
                                           io[name]["p"], s.nu, "plain_explicit")
    compile_many(jobs)
    return out
