"""The public benchmark's solvers, each built as a driver of the same instances: mpcgen's
generated controller, DAQP and OSQP's generated C on the same condensed QP (their drivers
build the QP's linear term and sides from the parameters with the same plain loops,
``render_condensed``), and the peers of :mod:`.public_codegen` (TinyMPC, cvxpygen).

Every driver reads the parameters ``p = [x; w; ud; u_prev]`` of each instance and writes the
plan (the moves), so that its first move is compared with the reference's."""

from __future__ import annotations

import hashlib
import os
import shutil
from pathlib import Path

import numpy as np

from mpcgen.bench.drivers import C_DIR, DRIVER_CFLAGS, Driver, generate_sources
from mpcgen.bench.peers import build_daqp_lib, fetch_daqp, osqp_includes, osqp_sources
from mpcgen.bench.public_problem import Problem
from mpcgen.bench.sizes import section_sizes, sum_sizes
from mpcgen.bench.toolchain import cc, compile_many, run

# OSQP's documented defaults, and the tightened tolerances tried, loosest first, for a
# first move within 1e-6 of the reference
OSQP_DEFAULT = {"eps_abs": 1e-3, "eps_rel": 1e-3, "max_iter": 4000}
OSQP_TUNED_LADDER = (1e-6, 1e-8)
DAQP_TUNED_LADDER = (1e-8, 1e-10, 1e-12)  # DAQP's primal tolerance (default 1e-6)


def vec(v, fmt=None) -> str:
    """A C initialiser ``{a, b, ...}`` of ``v`` (flattened), each entry by ``fmt`` (round-trip repr)."""
    fmt = fmt or (lambda x: repr(float(x)))
    return "{" + ", ".join(fmt(x) for x in np.ravel(v)) + "}"


def render_condensed(prob: Problem) -> str:
    """``cp_*`` data of the condensed QP and ``cp_build(p, f, lo, hi)``: f = Fp p + f0, the
    sides lo0 + E q and hi0 + E q (q = [x; u_prev] gathered from p), compile-time sizes."""
    s = prob.data.spec
    ms = prob.n_input_rows
    qmap = list(range(s.nx)) + [prob.n_param - s.nu + a for a in range(s.nu)]
    return "\n".join([
        f"/* condensed QP of the public benchmark, N = {prob.N} */",
        f"#define CP_NZ {prob.nz}", f"#define CP_M {prob.m}", f"#define CP_MS {ms}",
        f"#define CP_NP {prob.n_param}", f"#define CP_NQ {len(qmap)}",
        f"static double cp_H[{prob.nz * prob.nz}] = {vec(prob.H)};",
        f"static double cp_A[{max(1, (prob.m - ms) * prob.nz)}] = "
        f"{vec(prob.G[ms:] if prob.m > ms else [0.0])};",
        f"static const double cp_Fp[CP_NZ][CP_NP] = {vec(prob.Fp)};",
        f"static const double cp_f0[CP_NZ] = {vec(prob.f0)};",
        f"static const double cp_lo0[CP_M] = {vec(prob.lo0)};",
        f"static const double cp_hi0[CP_M] = {vec(prob.hi0)};",
        f"static const double cp_E[CP_M][CP_NQ] = {vec(prob.E)};",
        f"static const int cp_qmap[CP_NQ] = {vec(qmap, str)};",
        "static void cp_build(const double *p, double *f, double *lo, double *hi)",
        "{",
        "    double q[CP_NQ];",
        "    int i, j;",
        "    for (i = 0; i < CP_NZ; ++i) {",
        "        double acc = cp_f0[i];",
        "        for (j = 0; j < CP_NP; ++j) acc += cp_Fp[i][j] * p[j];",
        "        f[i] = acc;",
        "    }",
        "    for (j = 0; j < CP_NQ; ++j) q[j] = p[cp_qmap[j]];",
        "    for (i = 0; i < CP_M; ++i) {",
        "        double e = 0.0;",
        "        for (j = 0; j < CP_NQ; ++j) e += cp_E[i][j] * q[j];",
        "        lo[i] = cp_lo0[i] + e;",
        "        hi[i] = cp_hi0[i] + e;",
        "    }",
        "}", ""])


def build_mpcgen(prob: Problem, build: Path, io: dict) -> tuple[Driver, dict]:
    """mpcgen's generated controller (double) and its driver; the driver and the sources
    (for the sizes)."""
    cfg = prob.cfg
    name = prob.data.spec.name
    src = build / "mpcgen_src"
    own, shared = generate_sources(cfg, src, "double")
    exe = build / "bin" / "mpcgen"
    run([cc(), *DRIVER_CFLAGS, f"-I{src}", f"-I{C_DIR}", f'-DBENCH_HEADER="{name}.h"',
         f"-DBENCH_CTL={name}", f"-DBENCH_CTLU={name.upper()}", C_DIR / "driver_general.c",
         *[src / f for f in own + shared], "-lm", "-o", exe])
    drv = Driver("mpcgen", name, exe, io["problem"], io["p"], prob.nz, f"{name}_qp")
    return drv, {"sources": [str(src / f) for f in own + shared], "include": [str(src)],
                 "workspace": f"{name}_workspace", "header": f"{name}.h"}


def build_daqp(prob: Problem, build: Path, cache: Path, io: dict, primal_tol: float | None = None,
               solver: str = "daqp") -> tuple[Driver, dict]:
    """DAQP on the condensed QP, default settings or its primal tolerance at ``primal_tol``."""
    root = fetch_daqp(cache)
    lib = build_daqp_lib(root, cache / f"{root.name}-O2")
    data_h = build / "bin" / "daqp_data.h"
    data_h.write_text(render_condensed(prob))
    exe = build / "bin" / solver
    tol = [] if primal_tol is None else [f"-DDQ_PRIMAL_TOL={primal_tol!r}"]
    run([cc(), *DRIVER_CFLAGS, f"-I{root / 'csrc' / 'include'}", f"-I{C_DIR}", *tol,
         f'-DBENCH_DATA="{data_h}"', C_DIR / "driver_daqp_general.c", lib,
         "-Wl,--wrap=malloc,--wrap=calloc", "-lm", "-o", exe])
    drv = Driver(solver, prob.data.spec.name, exe, io["problem"], io["p"], prob.nz, "bench_solve")
    return drv, {"version": root.name.split("-", 1)[1],
                 "settings": "defaults" if primal_tol is None else {"primal_tol": primal_tol},
                 "lib_dir": str(lib.parent), "warm_start": "working set kept between solves"}


def osqp_codegen_general(prob: Problem, folder: Path, eps: float, max_iter: int) -> Path:
    """OSQP's generated C of the condensed QP (P = H, A = G), tolerances ``eps`` (absolute
    and relative), warm starting, vector updates (q, l, u)."""
    import osqp
    import scipy.sparse as sp

    h = hashlib.sha256()
    for a in (prob.H, prob.G, prob.lo0, prob.hi0):
        h.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
    h.update(f"{osqp.__version__}/{eps}/{max_iter}".encode())
    stamp = folder / "mpcgen-bench.key"
    if stamp.exists() and stamp.read_text() == h.hexdigest():
        return folder
    solver = osqp.OSQP()
    solver.setup(P=sp.csc_matrix(np.triu(prob.H)), q=np.zeros(prob.nz), A=sp.csc_matrix(prob.G),
                 l=prob.lo0, u=prob.hi0, eps_abs=eps, eps_rel=eps, max_iter=max_iter,
                 warm_starting=True, verbose=False)
    tmp = folder.with_name(folder.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    solver.codegen(str(tmp), parameters="vectors", prefix="cp_", extension_name=None,
                   force_rewrite=True)
    (tmp / stamp.name).write_text(h.hexdigest())
    shutil.rmtree(folder, ignore_errors=True)
    os.replace(tmp, folder)
    return folder


def build_osqp(prob: Problem, build: Path, io: dict, eps: float, max_iter: int,
               solver: str) -> tuple[Driver, dict]:
    """OSQP's generated C at tolerances ``eps`` and its driver, named ``solver``."""
    import osqp

    folder = osqp_codegen_general(prob, build / solver, eps, max_iter)
    data_h = build / "bin" / "osqp_data.h"
    data_h.write_text(render_condensed(prob))
    exe = build / "bin" / solver
    run([cc(), *DRIVER_CFLAGS, *osqp_includes(folder), f"-I{C_DIR}", f'-DBENCH_DATA="{data_h}"',
         C_DIR / "driver_osqp_general.c", *osqp_sources(folder, "cp"), "-lm", "-o", exe])
    drv = Driver(solver, prob.data.spec.name, exe, io["problem"], io["p"], prob.nz, "bench_solve")
    return drv, {"version": osqp.__version__, "eps_abs": eps, "eps_rel": eps,
                 "max_iter": max_iter, "warm_starting": True, "embedded_mode": "vectors",
                 "sources": [str(s) for s in osqp_sources(folder, "cp")],
                 "include": [i[2:] for i in osqp_includes(folder)]}


def object_sizes(sources: list[str], include: list[str], dest: Path, opt: str = "-O2",
                 extra: tuple[str, ...] = (), compiler: str | None = None) -> dict:
    """text / rodata / data / bss summed over the objects of ``sources``."""
    dest.mkdir(parents=True, exist_ok=True)
    objs, jobs = [], []
    for i, s in enumerate(sources):
        o = dest / f"{i:03d}_{Path(s).stem}.o"
        objs.append(o)
        jobs.append([compiler or cc(), opt, *extra, *[f"-I{d}" for d in include], "-c", s, "-o", o])
    compile_many(jobs)
    return sum_sizes(section_sizes(o) for o in objs)


def lib_sizes(lib_dir: Path) -> dict:
    """text / rodata / data / bss of the objects of a built library directory."""
    return sum_sizes(section_sizes(o) for o in sorted(Path(lib_dir).glob("*.o")))


def heap_bytes(drv: Driver, n: int) -> int:
    """Heap bytes a driver's solver takes (``heap`` mode; 0 for drivers that do not count)."""
    out = run([drv.exe, "heap", drv.problem, drv.input, n]).stdout.split()
    return int(out[-1])  # the last line (a solver may print before it)


def sizeof_workspace(info: dict, build: Path) -> int:
    """sizeof the generated controller's workspace."""
    prog = build / "sizeof_ws.c"
    prog.write_text(f'#include <stdio.h>\n#include "{info["header"]}"\nint main(void)\n{{\n'
                    f'    printf("%u\\n", (unsigned)sizeof({info["workspace"]}));\n    return 0;\n}}\n')
    exe = prog.with_suffix("")
    run([cc(), "-std=c99", *[f"-I{d}" for d in info["include"]], prog, "-o", exe])
    return int(run([exe]).stdout.split()[0])
