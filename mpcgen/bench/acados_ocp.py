"""Each controller posed as an acados OCP, its generated C solver timed per solve in the
closed loop (``acados_pc``: HPIPM with partial condensing, acados' default; ``acados_fc``:
with full condensing).

The OCP is the problem mpcgen condenses (the same discrete model, cost, input bounds and
horizon; SQP-RTI with one iteration, exact for a linear model), written by
``acados/ocp_codegen.py`` in the peers' environment (:mod:`.acados_peers`), whose
acados_template and casadi generate the solver's C; mpcgen bench compiles that C and the
driver ``c/driver_acados.c`` with the same flags as every other driver and links the wheel's
libacados, libhpipm and libblasfeo. The driver sets x_0 and every stage's reference inside
the counted region (the counterpart of building the linear term).
"""

from __future__ import annotations

import hashlib
import os
import shutil
from pathlib import Path

import numpy as np

from mpcgen.bench.acados_peers import AcadosInstall, blasfeo_target, dist_version, find_install
from mpcgen.bench.drivers import C_DIR, DRIVER_CFLAGS, Driver
from mpcgen.bench.toolchain import BenchError, cc, compile_many, run
from mpcgen.laws import LawData

SCRIPT = Path(__file__).resolve().parent / "acados" / "ocp_codegen.py"
# solver name -> acados' QP solver
QP_SOLVERS = {"acados_pc": "PARTIAL_CONDENSING_HPIPM", "acados_fc": "FULL_CONDENSING_HPIPM"}
SETTINGS = {"nlp_solver": "SQP_RTI (one iteration per solve)", "hessian": "GAUSS_NEWTON",
            "hpipm_mode": "SPEED", "qp_tol": 1e-10, "qp_iter_max": 100, "qp_warm_start": 1,
            "integrator": "DISCRETE"}


def ocp_problem(data: LawData) -> dict:
    """The arrays ``ocp_codegen.py`` poses the OCP from; a :class:`BenchError` for what it does
    not pose (feedthrough D, a terminal weight)."""
    m, s = data.model, data.spec
    if m.D is not None and np.any(m.D):
        raise BenchError(f"{s.name}: a model with feedthrough D is not posed as an acados OCP")
    if data.qp.P is not None:
        raise BenchError(f"{s.name}: a terminal weight is not posed as an acados OCP")
    if m.e is not None and np.any(m.e):
        raise BenchError(f"{s.name}: an output offset e is not posed as an acados OCP")
    return {"A": m.A, "B": m.B, "C": m.C, "c": m.c, "Q": s.Q, "R": s.R, "u_min": s.u_min,
            "u_max": s.u_max, "ud": s.u_ref, "N": s.N, "Ts": s.Ts, "name": s.name}


def generate_ocp(data: LawData, solver: str, root: Path, inst: AcadosInstall) -> Path:
    """acados' generated solver of ``data`` with QP solver ``QP_SOLVERS[solver]`` in
    ``root/NAME_solver/c_generated_code`` (regenerated when the problem, the script or the
    environment changed); returns that directory."""
    prob = ocp_problem(data)
    folder = root / f"{data.spec.name}_{solver}"
    h = hashlib.sha256(SCRIPT.read_bytes())
    for k in sorted(prob):
        h.update(k.encode() + np.ascontiguousarray(prob[k]).tobytes()
                 if not isinstance(prob[k], str) else prob[k].encode())
    h.update(f"{QP_SOLVERS[solver]}/{inst.venv}".encode())
    stamp = folder / "mpcgen-bench.key"
    code = folder / "c_generated_code"
    if stamp.exists() and stamp.read_text() == h.hexdigest() and code.is_dir():
        return code
    shutil.rmtree(folder, ignore_errors=True)
    folder.mkdir(parents=True)
    npz = folder / "problem.npz"
    np.savez(npz, **{k: np.asarray(v) for k, v in prob.items()})
    py = inst.venv / "bin" / "python"
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    run([py, SCRIPT, npz, folder, QP_SOLVERS[solver]], cwd=folder, env=env, timeout=600)
    stamp.write_text(h.hexdigest())
    return code


def build_acados_drivers(datas: dict[str, LawData], root: Path, bindir: Path, io,
                         install: AcadosInstall | None = None,
                         solvers=tuple(QP_SOLVERS)) -> tuple[dict, dict]:
    """The acados OCP drivers of every controller (each of ``solvers``); returns the drivers
    and what was built."""
    inst = install or find_install()
    inc, lib = inst.acados / "include", inst.acados / "lib"
    flags = [f"-I{inc}", f"-I{inc / 'acados'}", f"-I{inc / 'blasfeo' / 'include'}",
             f"-I{inc / 'hpipm' / 'include'}"]
    libs = [f"-L{lib}", "-Wl,--disable-new-dtags", f"-Wl,-rpath,{lib}", "-lacados", "-lhpipm",
            "-lblasfeo", "-lm"]
    cc_, out, jobs = cc(), {}, []
    for name, d in datas.items():
        s = d.spec
        for solver in solvers:
            code = generate_ocp(d, solver, root, inst)
            prefix = f"{name}_{'pc' if solver == 'acados_pc' else 'fc'}"
            srcs = [code / f"acados_solver_{prefix}.c", *sorted((code / f"{prefix}_model").glob("*.c"))]
            exe = bindir / f"{name}_{solver}"
            jobs.append([cc_, *DRIVER_CFLAGS, *flags, f"-I{code}", f"-I{C_DIR}",
                         f"-DAC_NAME={prefix}", f'-DAC_HEADER="acados_solver_{prefix}.h"',
                         f"-DAC_NX={s.nx}", f"-DAC_NU={s.nu}", f"-DAC_NY={s.ny}", f"-DAC_N={s.N}",
                         C_DIR / "driver_acados.c", *srcs, *libs, "-o", exe])
            out[(solver, name)] = Driver(solver, name, exe, io[name]["problem"], io[name]["p"],
                                         d.nz, "bench_solve")
    compile_many(jobs)
    return out, {"version": dist_version(inst, "comma_deps_acados"),
                 "blasfeo_target": blasfeo_target(inst), **SETTINGS,
                 "qp_solvers": {k: QP_SOLVERS[k] for k in solvers},
                 "per_solve": "x_0 and every stage's reference set, one SQP-RTI iteration"}
