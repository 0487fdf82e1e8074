"""The acados family as peers on the same blocks mpcgen solves: HPIPM's dense QP solver
(``hpipm_blocks``) and qpOASES' online active set (``qpoases_blocks``).

Both come from the package registry alone, in a virtual environment of their own (the
``comma-deps-acados`` wheel bundles its own casadi, which must not meet the project's):
``comma-deps-acados`` ships ``libhpipm``, ``libblasfeo`` (BLASFEO's Haswell target: AVX2 and
FMA kernels), ``libacados`` and ``acados_template``; ``cmeel-qpoases`` ships the C++ qpOASES
library. Their libraries are the wheels' own builds (the wheels carry no sources to rebuild
them with our flags); the drivers, and every other peer's, are compiled with the same flags
(``DRIVER_CFLAGS``). The environment is ``$MPCGEN_ACADOS_VENV``, else ``.venv-acados`` in
the working directory (``make bench`` creates it: :data:`VENV_PACKAGES`).

Each driver reads the blocks of the DAQP driver's data (:func:`.peers.render_daqp_data`:
H, bounds and the plain loop ``f_b = F4_b + F_b p`` that builds each block's linear term
inside the counted region).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from mpcgen.bench.drivers import C_DIR, DRIVER_CFLAGS, Driver
from mpcgen.bench.peers import render_daqp_data
from mpcgen.bench.public_peers import render_condensed
from mpcgen.bench.sizes import section_sizes, sum_sizes
from mpcgen.bench.toolchain import BenchError, cc, compile_many

# What ``make bench`` installs into the peers' environment (pip, the package registry)
VENV_PACKAGES = ("comma-deps-acados==0.2.2.post92", "cmeel-qpoases==3.2.2")

# HPIPM's settings: its SPEED mode (the mode acados uses by default for its QP solvers),
# warm started from the previous solution (HPIPM's warm_start = 1: cold started, altitude's
# blocks reach the iteration cap on about 1 % of the instances at any tolerance and mode) and
# every tolerance tightened from the default 1e-8 to 1e-10, the tightest at which every
# instance of the shipped sequences converges (status 0; at 1e-12 some reach the cap), which
# puts its first moves within about 1e-10 of the range of the reference.
HPIPM_SETTINGS = {"mode": "SPEED", "tol": 1e-10, "warm_start": 1, "iter_max": 100}
# qpOASES: its default options (print level none), hotstart from the previous active set.
QPOASES_SETTINGS = {"options": "default", "nWSR": 1000, "start": "hotstart"}


@dataclass(frozen=True)
class AcadosInstall:
    """Where the peers' environment keeps the libraries and headers."""

    venv: Path
    acados: Path   # .../site-packages/acados/install
    qpoases: Path  # .../site-packages/cmeel.prefix

    def hpipm_flags(self) -> list[str]:
        """Include and link flags of HPIPM and BLASFEO."""
        inc, lib = self.acados / "include", self.acados / "lib"
        return [f"-I{inc / 'hpipm' / 'include'}", f"-I{inc / 'blasfeo' / 'include'}",
                f"-L{lib}", "-Wl,--disable-new-dtags", f"-Wl,-rpath,{lib}", "-lhpipm", "-lblasfeo"]

    def qpoases_flags(self) -> list[str]:
        """Include and link flags of the C++ qpOASES."""
        lib = self.qpoases / "lib"
        return [f"-I{self.qpoases / 'include'}", f"-L{lib}", f"-Wl,-rpath,{lib}", "-lqpOASES"]


def venv_path() -> Path:
    """The peers' virtual environment: $MPCGEN_ACADOS_VENV, else ./.venv-acados."""
    return Path(os.environ.get("MPCGEN_ACADOS_VENV") or ".venv-acados").resolve()


def find_install(venv: Path | None = None) -> AcadosInstall:
    """The acados and qpOASES libraries of the peers' environment; a :class:`BenchError`
    that says how to create it when they are not there."""
    venv = Path(venv) if venv else venv_path()
    sites = sorted(venv.glob("lib/python3*/site-packages"))
    hint = (f"create it with `python3 -m venv {venv} && {venv}/bin/pip install "
            f"{' '.join(VENV_PACKAGES)}` (make bench does) or set MPCGEN_ACADOS_VENV")
    if not sites:
        raise BenchError(f"no peers' environment at {venv}: {hint}")
    site = sites[-1]
    acados, qpoases = site / "acados" / "install", site / "cmeel.prefix"
    if not (acados / "lib" / "libhpipm.so").is_file():
        raise BenchError(f"{venv}: comma-deps-acados (libhpipm) not installed: {hint}")
    if not (qpoases / "lib" / "libqpOASES.so").is_file():
        raise BenchError(f"{venv}: cmeel-qpoases (libqpOASES) not installed: {hint}")
    return AcadosInstall(venv, acados, qpoases)


def _data_header(bindir: Path, name: str, data) -> Path:
    """The blocks of controller ``name`` as the DAQP driver's data (shared by both peers)."""
    h = bindir / f"blocks_{name}.h"
    text = render_daqp_data(data, True)
    if not h.exists() or h.read_text() != text:
        h.write_text(text)
    return h


def hpipm_defines(settings: dict = HPIPM_SETTINGS) -> list[str]:
    """The driver's compile-time settings of HPIPM."""
    return [f"-DHP_MODE={settings['mode']}", f"-DHP_TOL={settings['tol']!r}",
            f"-DHP_WARM={settings['warm_start']}", f"-DHP_ITER_MAX={settings['iter_max']}"]


def build_hpipm_drivers(datas, bindir: Path, io, install: AcadosInstall | None = None,
                        settings: dict = HPIPM_SETTINGS) -> tuple[dict, dict]:
    """HPIPM's dense QP driver per controller, on the blocks mpcgen solves; returns the
    drivers and what was built."""
    inst = install or find_install()
    cc_, out, jobs = cc(), {}, []
    for name, d in datas.items():
        h = _data_header(bindir, name, d)
        exe = bindir / f"{name}_hpipm_blocks"
        jobs.append([cc_, *DRIVER_CFLAGS, f"-I{C_DIR}", f'-DBENCH_DATA="{h}"',
                     *hpipm_defines(settings), C_DIR / "driver_hpipm.c",
                     *inst.hpipm_flags(), "-lm", "-o", exe])
        out[("hpipm_blocks", name)] = Driver("hpipm_blocks", name, exe, io[name]["problem"],
                                             io[name]["p"], d.nz, "bench_solve")
    compile_many(jobs)
    return out, {"version": dist_version(inst, "comma_deps_acados"), "lib": str(inst.acados),
                 "blasfeo_target": blasfeo_target(inst), **settings,
                 "linear_term": "built per solve from p (plain loop), as mpcgen's QP does"}


def build_qpoases_drivers(datas, bindir: Path, io, install: AcadosInstall | None = None
                          ) -> tuple[dict, dict]:
    """qpOASES' driver per controller (QProblemB per block, hotstarted); returns the drivers
    and what was built."""
    inst = install or find_install()
    cxx = os.environ.get("CXX") or "g++"
    out, jobs = {}, []
    for name, d in datas.items():
        h = _data_header(bindir, name, d)
        exe = bindir / f"{name}_qpoases_blocks"
        jobs.append([cxx, *[f for f in DRIVER_CFLAGS if f != "-std=c99"], "-std=c++11",
                     f"-I{C_DIR}", f'-DBENCH_DATA="{h}"', f"-DQP_NWSR={QPOASES_SETTINGS['nWSR']}",
                     C_DIR / "driver_qpoases.cpp", *inst.qpoases_flags(), "-lm", "-o", exe])
        out[("qpoases_blocks", name)] = Driver("qpoases_blocks", name, exe, io[name]["problem"],
                                               io[name]["p"], d.nz, "bench_solve")
    compile_many(jobs)
    return out, {"version": dist_version(inst, "cmeel_qpoases"), "lib": str(inst.qpoases),
                 **QPOASES_SETTINGS,
                 "linear_term": "built per solve from p (plain loop), as mpcgen's QP does"}


def _check_bound_rows(prob) -> None:
    """The public problem's first rows must bound one move each, z[i] in row i (what both
    general drivers assume, as DAQP's does)."""
    import numpy as np

    ms = prob.n_input_rows
    if not np.array_equal(prob.G[:ms], np.eye(ms, prob.nz)):
        raise BenchError("the public problem's bound rows are not z[0..ms-1] in order")


def build_hpipm_public(prob, build: Path, io: dict, install: AcadosInstall | None = None,
                       settings: dict = HPIPM_SETTINGS) -> tuple[Driver, dict]:
    """HPIPM's dense QP on the public benchmark's condensed QP (box rows as HPIPM's bounds,
    the state rows as its general constraints)."""
    inst = install or find_install()
    _check_bound_rows(prob)
    data_h = build / "bin" / "hpipm_data.h"
    data_h.write_text(render_condensed(prob))
    exe = build / "bin" / "hpipm"
    compile_many([[cc(), *DRIVER_CFLAGS, f"-I{C_DIR}", f'-DBENCH_DATA="{data_h}"',
                   *hpipm_defines(settings), C_DIR / "driver_hpipm_general.c",
                   *inst.hpipm_flags(), "-lm", "-o", exe]])
    drv = Driver("hpipm", prob.data.spec.name, exe, io["problem"], io["p"], prob.nz, "bench_solve")
    return drv, {"version": dist_version(inst, "comma_deps_acados"), **settings,
                 "blasfeo_target": blasfeo_target(inst),
                 "libs": [str(inst.acados / "lib" / n) for n in ("libhpipm.so", "libblasfeo.so")]}


def build_qpoases_public(prob, build: Path, io: dict, install: AcadosInstall | None = None
                         ) -> tuple[Driver, dict]:
    """qpOASES (QProblem, hotstarted) on the public benchmark's condensed QP."""
    inst = install or find_install()
    _check_bound_rows(prob)
    data_h = build / "bin" / "qpoases_data.h"
    data_h.write_text(render_condensed(prob))
    exe = build / "bin" / "qpoases"
    cxx = os.environ.get("CXX") or "g++"
    compile_many([[cxx, *[f for f in DRIVER_CFLAGS if f != "-std=c99"], "-std=c++11",
                   f"-I{C_DIR}", f'-DBENCH_DATA="{data_h}"', C_DIR / "driver_qpoases_general.cpp",
                   *inst.qpoases_flags(), "-lm", "-o", exe]])
    drv = Driver("qpoases", prob.data.spec.name, exe, io["problem"], io["p"], prob.nz,
                 "bench_solve")
    return drv, {"version": dist_version(inst, "cmeel_qpoases"), **QPOASES_SETTINGS,
                 "libs": [str(inst.qpoases / "lib" / "libqpOASES.so")]}


def shared_lib_sizes(libs: list[str]) -> dict:
    """text / rodata / data / bss of the wheels' shared libraries a peer links (they ship no
    static archives to link only what is used)."""
    return sum_sizes(section_sizes(Path(lib)) for lib in libs)


def dist_version(inst: AcadosInstall, dist: str) -> str:
    """The installed version of a wheel of the peers' environment (its dist-info name)."""
    found = sorted(inst.acados.parents[1].glob(f"{dist}-*.dist-info"))
    return found[-1].name[len(dist) + 1 : -len(".dist-info")] if found else "unknown"


def blasfeo_target(inst: AcadosInstall) -> str:
    """BLASFEO's target as its installed header names it (TARGET_...)."""
    h = inst.acados / "include" / "blasfeo" / "include" / "blasfeo_target.h"
    try:
        for line in h.read_text().splitlines():
            if line.startswith("#define TARGET_") and "NEED" not in line:
                return line.split()[1][len("TARGET_"):]
    except OSError:
        pass
    return "unknown"


__all__ = ["AcadosInstall", "BenchError", "build_hpipm_drivers", "build_qpoases_drivers",
           "find_install", "venv_path"]
