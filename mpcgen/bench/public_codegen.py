"""The public benchmark's code-generating peers, each at its documented settings and at
tightened tolerances: TinyMPC (its Python package ``tinympc`` generates C++ with Eigen) on
the MPC in its own sparse form, and cvxpygen (generated C around OSQP, its default solver
for a QP) on the condensed QP, its parameters the instance's ``p``.

TinyMPC's form: states ``[x; u_prev]``, input the move ``u_k - u_{k-1}`` weighted by the
rate weight Rd, state weight ``diag(CᵀQC, R)`` (TinyMPC takes diagonal weights only), box
bounds on the constrained states and on ``u_prev`` of knots 1..N (the input bounds), N + 1
knots, references the states whose outputs are the references. Its terminal cost is its
own: the infinite-horizon LQR's cost-to-go of that augmented system, computed with ρ added
to the weights (TinyMPC's cache), where the condensed QP has the config's terminal weight;
so its first moves differ from the reference by more than its tolerances.
"""

from __future__ import annotations

import importlib.resources
import shutil
from pathlib import Path

import numpy as np

from mpcgen.bench.drivers import C_DIR, DRIVER_CFLAGS, Driver
from mpcgen.bench.public_peers import heap_bytes, lib_sizes, object_sizes, vec
from mpcgen.bench.public_problem import tuned
from mpcgen.bench.toolchain import BenchError, compile_many, run
from mpcgen.discretise import discrete_model

TINY_DEFAULT = {"rho": 1.0, "abs_pri_tol": 1e-3, "abs_dua_tol": 1e-3, "max_iter": 1000}
TINY_TUNED = {"rho": 1.0, "abs_pri_tol": 1e-7, "abs_dua_tol": 1e-7, "max_iter": 10000}
CVXPYGEN_TUNED_EPS = (1e-6, 1e-8)


def _cxx() -> str:
    c = shutil.which("g++") or shutil.which("c++")
    if not c:
        raise BenchError("no C++ compiler (g++) on PATH: TinyMPC's generated code is C++")
    return c


def _tiny_form(prob):
    """(A, B, Q, R, x_min, x_max, ref, ref0) of TinyMPC's form of the MPC."""
    spec = prob.data.spec
    if spec.nu != 1:
        raise BenchError("the TinyMPC form here is written for one input")
    dm = discrete_model(spec, prob.cfg.vehicle)
    nx = spec.nx
    if np.any(np.abs(dm.c) > 0):
        raise BenchError("the model has an affine term (TinyMPC's form here has none)")
    A = np.block([[dm.A, dm.B], [np.zeros((1, nx)), np.eye(1)]])
    B = np.vstack([dm.B, np.eye(1)])
    Qx = dm.C.T @ spec.Q @ dm.C
    if np.any(np.abs(Qx - np.diag(np.diag(Qx))) > 0):
        raise BenchError("C'QC is not diagonal: TinyMPC takes diagonal weights only")
    Q = np.diag(np.concatenate([np.diag(Qx), np.diag(spec.R)]))
    R = np.atleast_2d(spec.Rd)
    lo, hi = np.full(nx + 1, -1e17), np.full(nx + 1, 1e17)
    for c in spec.constraints:
        for r in range(c.Ax.shape[0]):
            nzr = np.flatnonzero(c.Ax[r])
            if nzr.size != 1 or np.any(c.Au[r] != 0):
                raise BenchError("a constraint row is not a bound on one state (TinyMPC: boxes)")
            j, a = nzr[0], c.Ax[r, nzr[0]]
            lo_j, hi_j = sorted((c.lb[r] / a, c.ub[r] / a))
            lo[j], hi[j] = max(lo[j], lo_j), min(hi[j], hi_j)
    lo[nx], hi[nx] = spec.u_min[0], spec.u_max[0]
    K = spec.N + 1
    x_min, x_max = np.tile(lo[:, None], (1, K)), np.tile(hi[:, None], (1, K))
    x_min[:, 0], x_max[:, 0] = -1e17, 1e17  # knot 0 is the measured state
    ref = np.zeros((nx + 1, spec.ny))
    ref[:nx] = np.linalg.pinv(dm.C)  # the states whose outputs are w (C selects states here)
    if not np.allclose(dm.C @ ref[:nx], np.eye(spec.ny)):
        raise BenchError("C does not select states: no state reference for TinyMPC")
    ref0 = np.concatenate([np.zeros(nx), spec.u_ref])
    return A, B, Q, R, x_min, x_max, ref, ref0


def build_tinympc(prob, build: Path, io: dict, settings: dict, solver: str):
    """TinyMPC's generated code at ``settings`` and its driver."""
    import tinympc

    A, B, Q, R, x_min, x_max, ref, ref0 = _tiny_form(prob)
    spec = prob.data.spec
    folder = build / solver
    shutil.rmtree(folder, ignore_errors=True)
    folder.mkdir(parents=True)
    s = tinympc.TinyMPC()
    s.setup(A, B, Q, R, spec.N + 1, rho=settings["rho"], x_min=x_min, x_max=x_max,
            u_min=np.full((1, spec.N), -1e17), u_max=np.full((1, spec.N), 1e17),
            abs_pri_tol=settings["abs_pri_tol"], abs_dua_tol=settings["abs_dua_tol"],
            max_iter=settings["max_iter"])
    if s._solver.codegen(str(folder) + "/", False) != 0:  # the data, without the Python module
        raise BenchError("tinympc codegen failed")
    src = Path(str(importlib.resources.files("tinympc.codegen").joinpath("codegen_src")))
    shutil.copytree(src, folder, dirs_exist_ok=True)
    data_h = folder / "bench_data.h"
    data_h.write_text("\n".join([
        f"#define TM_NX {spec.nx}", f"#define TM_NY {spec.ny}", f"#define TM_N {spec.N}",
        f"#define TM_NP {prob.n_param}",
        f"static const double tm_ref[{spec.nx + 1}][{spec.ny}] = {vec(ref)};",
        f"static const double tm_ref0[{spec.nx + 1}] = {vec(ref0)};", ""]))
    include = [str(folder), str(folder / "include"), str(folder / "include" / "Eigen"),
               str(folder / "tinympc")]
    objects = _tiny_objects(folder, include, build.parent / "cache" / f"tinympc-{_version('tinympc')}")
    data_o = folder / "tiny_data.o"
    run([_cxx(), "-O2", "-g", *[f"-I{d}" for d in include], "-c", folder / "src" / "tiny_data.cpp",
         "-o", data_o], timeout=1800)
    exe = build / "bin" / solver
    run([_cxx(), "-O2", "-g", *[f"-I{d}" for d in include], f"-I{C_DIR}",
         f'-DBENCH_DATA="{data_h}"', C_DIR / "driver_tinympc.cpp", *objects, data_o,
         "-Wl,--wrap=malloc", "-lm", "-o", exe], timeout=1800)
    drv = Driver(solver, spec.name, exe, io["problem"], io["p"], spec.N, "bench_solve")
    return drv, {"version": _version("tinympc"), **settings,
                 "objects": [str(o) for o in objects + [data_o]],
                 "form": "states [x; u_prev], input the move, N + 1 knots, its own terminal cost"}


TINY_SOURCES = ("admm.cpp", "tiny_api.cpp", "rho_benchmark.cpp", "codegen.cpp")


def _tiny_objects(folder: Path, include: list[str], cache: Path) -> list[Path]:
    """TinyMPC's solver sources (the same for every problem) compiled once (-O2 -g), without
    the line its solve prints to stdout on every converged solve (``std::cout << "Solver
    converged in "``): a print in the timed region would measure the terminal, not the
    solver."""
    admm = folder / "tinympc" / "admm.cpp"
    text = admm.read_text()
    quiet = "\n".join(ln for ln in text.split("\n") if '"Solver converged in "' not in ln)
    if quiet == text:
        raise BenchError("TinyMPC's admm.cpp changed: its convergence print was not found")
    admm.write_text(quiet)
    cache = cache.with_name(cache.name + "-quiet")
    cache.mkdir(parents=True, exist_ok=True)
    objs = [cache / (Path(f).stem + ".o") for f in TINY_SOURCES]
    jobs = [[_cxx(), "-O2", "-g", *[f"-I{d}" for d in include], "-c", folder / "tinympc" / f, "-o", o]
            for f, o in zip(TINY_SOURCES, objs) if not o.exists()]
    compile_many(jobs)
    return objs


def _version(dist: str) -> str:
    from importlib.metadata import version

    return version(dist)


def cvxpygen_codegen(prob, folder: Path, eps: float | None):
    """cvxpygen's code of the condensed QP with parameter p (OSQP), default settings or
    OSQP's tolerances at ``eps``."""
    import cvxpy as cp
    from cvxpygen import cpg

    z = cp.Variable(prob.nz, name="z")
    p = cp.Parameter(prob.n_param, name="p")
    s = prob.data.spec
    sel = np.zeros((s.nx + s.nu, prob.n_param))
    sel[: s.nx, : s.nx] = np.eye(s.nx)
    sel[s.nx:, prob.n_param - s.nu:] = np.eye(s.nu)
    Eq = prob.E @ sel
    L = np.linalg.cholesky(prob.H + prob.H.T) / np.sqrt(2.0)  # ½ zᵀHz = ½ ||Lᵀz||²
    obj = 0.5 * cp.sum_squares(L.T @ z) + (prob.Fp @ p + prob.f0) @ z
    g = prob.G @ z
    cons = [g <= prob.hi0 + Eq @ p, g >= prob.lo0 + Eq @ p]
    problem = cp.Problem(cp.Minimize(obj), cons)
    shutil.rmtree(folder, ignore_errors=True)
    opts = {} if eps is None else {"eps_abs": eps, "eps_rel": eps, "max_iter": 50000}
    cpg.generate_code(problem, code_dir=str(folder), solver="OSQP", solver_opts=opts,
                      prefix="", wrapper=False)
    return folder


def build_cvxpygen(prob, build: Path, io: dict, eps: float | None, solver: str):
    """cvxpygen's code and its driver."""
    folder = cvxpygen_codegen(prob, build / solver, eps)
    c = folder / "c"
    srcs = [c / "src" / "cpg_solve.c", c / "src" / "cpg_workspace.c"]
    sd = c / "solver_code"
    ssrcs = sorted((sd / "src").glob("*.c")) + [sd / "workspace.c"]
    include = [str(c / "include"), str(sd), str(sd / "inc" / "public"), str(sd / "inc" / "private")]
    exe = build / "bin" / solver
    run(["gcc", *DRIVER_CFLAGS, *[f"-I{d}" for d in include], f"-I{C_DIR}",
         f"-DBENCH_NP={prob.n_param}", f"-DBENCH_NZ={prob.nz}", C_DIR / "driver_cvxpygen.c",
         *srcs, *ssrcs, "-lm", "-o", exe], timeout=1800)
    drv = Driver(solver, prob.data.spec.name, exe, io["problem"], io["p"], prob.nz, "bench_solve")
    return drv, {"version": _version("cvxpygen"), "solver": "OSQP",
                 "settings": "defaults" if eps is None else {"eps_abs": eps, "eps_rel": eps},
                 "sources": [str(f) for f in srcs + ssrcs], "include": include}


def builders(prob, build, io, ins, io_dir) -> dict:
    """name -> () -> (Driver, info) of each peer."""
    def cvx_tuned():
        return tuned(lambda t: build_cvxpygen(prob, build, io, t, "cvxpygen_tuned"),
                     CVXPYGEN_TUNED_EPS, ins, io_dir, prob.data.spec.nu)

    return {
        "tinympc": lambda: build_tinympc(prob, build, io, TINY_DEFAULT, "tinympc"),
        "tinympc_tuned": lambda: build_tinympc(prob, build, io, TINY_TUNED, "tinympc_tuned"),
        "cvxpygen": lambda: build_cvxpygen(prob, build, io, None, "cvxpygen"),
        "cvxpygen_tuned": cvx_tuned,
    }


def memory(solver: str, drv, info: dict, dest: Path, n: int) -> tuple[dict, int]:
    """(object sizes at -O2, workspace bytes beyond them) of a peer: TinyMPC's Eigen
    matrices live on the heap (counted by its driver), cvxpygen's workspace is static."""
    if solver.startswith("tinympc"):
        dest.mkdir(parents=True, exist_ok=True)
        for o in info["objects"]:
            shutil.copy(o, dest / Path(o).name)
        return lib_sizes(dest), heap_bytes(drv, n)
    return object_sizes(info["sources"], info["include"], dest, extra=("-std=c99",)), 0
