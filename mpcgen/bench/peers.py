"""The peer solvers, each given the controller's QP: DAQP (its C compiled from the ``daqp``
source distribution, fetched with pip into the cache directory) and OSQP's generated C
(osqp's own code generator, default tolerances 1e-3, warm started)."""

from __future__ import annotations

import hashlib
import os
import shutil
import sys
import tarfile
from pathlib import Path

import numpy as np

from mpcgen.bench.drivers import C_DIR, DRIVER_CFLAGS, Driver
from mpcgen.bench.toolchain import BenchError, cc, compile_many, log, run
from mpcgen.laws import LawData
from mpcgen.precision import PRECISION

# The DAQP release the figures were taken with; its C API (setup_daqp, daqp_update_ldp,
# daqp_solve) is used as of 0.11.
DAQP_SPEC = "daqp==0.11.0"


def fetch_daqp(cache: Path, spec: str | None = None) -> Path:
    """The daqp source distribution, downloaded with pip into ``cache`` (once) and unpacked;
    returns the directory that holds ``csrc``.

    ``--no-binary daqp`` (not ``:all:``, which would also build daqp's build requirement
    Cython from source, several minutes) makes pip take the sdist. ``spec`` defaults to
    $MPCGEN_DAQP_SPEC or :data:`DAQP_SPEC`."""
    spec = spec or os.environ.get("MPCGEN_DAQP_SPEC") or DAQP_SPEC
    cache.mkdir(parents=True, exist_ok=True)
    version = spec.split("==", 1)[1] if "==" in spec else None
    pattern = f"daqp-{version}.tar.gz" if version else "daqp-*.tar.gz"
    found = sorted(cache.glob(pattern))
    if not found:
        log(f"downloading the {spec} source distribution (pip download)")
        run([sys.executable, "-m", "pip", "download", "--quiet", "--no-deps",
              "--no-binary", "daqp", "--disable-pip-version-check", spec, "-d", cache],
             timeout=900)
        found = sorted(cache.glob(pattern))
        if not found:
            raise BenchError(f"pip download {spec} gave no daqp-*.tar.gz in {cache}")
    sdist = found[-1]
    root = cache / sdist.name[: -len(".tar.gz")]
    if not (root / "csrc" / "src").is_dir():
        with tarfile.open(sdist) as tf:
            try:
                tf.extractall(cache, filter="data")
            except TypeError:  # Python without extraction filters
                tf.extractall(cache)  # a PyPI sdist into our own build dir
    if not (root / "csrc" / "src").is_dir():
        raise BenchError(f"{sdist.name} has no csrc/src (DAQP layout changed?)")
    return root


def build_daqp_lib(root: Path, dest: Path, flags=("-O2", "-std=c99")) -> Path:
    """Compile DAQP's C sources (csrc/src/*.c) into ``dest/libdaqp.a``."""
    lib = dest / "libdaqp.a"
    if lib.exists():
        return lib
    dest.mkdir(parents=True, exist_ok=True)
    cc_ = cc()
    srcs = sorted((root / "csrc" / "src").glob("*.c"))
    objs = [dest / (s.stem + ".o") for s in srcs]
    compile_many([[cc_, *flags, "-D_POSIX_C_SOURCE=199309L", f"-I{root / 'csrc' / 'include'}",
                    "-c", s, "-o", o] for s, o in zip(srcs, objs)])
    tmp = dest / "libdaqp.a.tmp"
    run(["ar", "rcs", tmp, *objs])
    os.replace(tmp, lib)
    return lib


def render_daqp_data(data: LawData, split: bool) -> str:
    """The data of ``c/driver_daqp.c`` for one controller: its QP as the blocks mpcgen
    solves (``split``) or as one block, with each block's linear term
    ``f_b = F4_b + F_b p[pmap_b]`` (``F = [F1 F2 F3]``, pmap the parameters whose columns of
    F are nonzero) as a plain loop with compile-time sizes."""
    lit = PRECISION["double"].literal
    q = data.qp
    F = np.hstack([q.F1, q.F2, q.F3])
    rows = [b.rows for b in data.blocks] if split else [np.arange(data.nz)]
    nz = [int(r.size) for r in rows]
    zoff = np.cumsum([0] + nz[:-1]).tolist()
    hoff = np.cumsum([0] + [n * n for n in nz[:-1]]).tolist()

    def vec(v, fmt=lit):
        return "{" + ", ".join(fmt(x) for x in np.ravel(v)) + "}"

    H = np.concatenate([q.H[np.ix_(r, r)].ravel() for r in rows])
    out = [f"/* DAQP bench data of \"{data.spec.name}\": {len(rows)} block(s). */",
           f"#define DQ_NB {len(rows)}", f"#define DQ_NZ {data.nz}", f"#define DQ_NP {data.n_param}",
           f"static const int dq_nz[DQ_NB] = {vec(nz, str)};",
           f"static const int dq_zoff[DQ_NB] = {vec(zoff, str)};",
           f"static const int dq_hoff[DQ_NB] = {vec(hoff, str)};",
           f"static const int dq_rows[DQ_NZ] = {vec(np.concatenate(rows), str)};",
           f"static double dq_H[{H.size}] = {vec(H)};",
           f"static double dq_lb[DQ_NZ] = {vec(np.concatenate([data.lb[r] for r in rows]))};",
           f"static double dq_ub[DQ_NZ] = {vec(np.concatenate([data.ub[r] for r in rows]))};", ""]
    for k, r in enumerate(rows):
        Fb = F[r]
        pm = np.flatnonzero(np.abs(Fb).max(axis=0) > 0)
        pm = pm if pm.size else np.array([0])
        body = ",\n".join("        " + vec(row) for row in Fb[:, pm])
        gather = not np.array_equal(pm, np.arange(pm.size))
        out += [f"static void dq_linear_{k}(const double *p, double *f)", "{",
                f"    static const double F[{r.size}][{pm.size}] = {{", body, "    };",
                f"    static const double F4[{r.size}] = {vec(q.F4[r])};"]
        if gather:  # the parameters the block reads, gathered once
            out += [f"    static const int pm[{pm.size}] = {vec(pm, str)};",
                    f"    double q[{pm.size}];"]
        out += ["    int i, j;"]
        if gather:
            out += [f"    for (j = 0; j < {pm.size}; ++j) q[j] = p[pm[j]];"]
        else:
            out += ["    const double *q = p;"]
        out += [f"    for (i = 0; i < {r.size}; ++i) {{",
                "        double acc = F4[i];",
                f"        for (j = 0; j < {pm.size}; ++j) acc += F[i][j] * q[j];",
                "        f[i] = acc;", "    }", "}", ""]
    out += ["static void dq_linear(int b, const double *p, double *f)", "{", "    switch (b) {"]
    out += [f"    case {k}: dq_linear_{k}(p, f); break;" for k in range(len(rows))]
    out += ["    default: break;", "    }", "}", ""]
    return "\n".join(out)


def build_daqp_drivers(datas, cache: Path, bindir: Path, io) -> tuple[dict, dict]:
    """DAQP's drivers per controller, each building its linear term from p like mpcgen's
    QP: ``daqp_blocks`` solves the blocks mpcgen solves, ``daqp`` the whole QP; returns
    the drivers and what was built (version, paths)."""
    root = fetch_daqp(cache)
    lib = build_daqp_lib(root, cache / f"{root.name}-O2")
    cc_, out, jobs = cc(), {}, []
    for name, d in datas.items():
        for solver, split in (("daqp_blocks", True), ("daqp", False)):
            data_h = bindir / f"{solver}_{name}.h"
            data_h.write_text(render_daqp_data(d, split))
            exe = bindir / f"{name}_{solver}"
            jobs.append([cc_, *DRIVER_CFLAGS, f"-I{root / 'csrc' / 'include'}", f"-I{C_DIR}",
                         f'-DBENCH_DATA="{data_h}"', C_DIR / "driver_daqp.c", lib, "-lm",
                         "-o", exe])
            out[(solver, name)] = Driver(solver, name, exe, io[name]["problem"], io[name]["p"],
                                         d.nz, "bench_solve")
    compile_many(jobs)
    return out, {"version": root.name.split("-", 1)[1], "root": str(root), "lib": str(lib),
                 "warm_start": "each block's working set kept between solves",
                 "linear_term": "built per solve from p (plain loop), as mpcgen's QP does"}


def osqp_codegen(data: LawData, folder: Path, use_float: bool = False, f0=None) -> Path:
    """OSQP's generated C for the controller's box QP (A = I), default settings
    (eps_abs = eps_rel = 1e-3), warm starting, vector updates."""
    import osqp
    import scipy.sparse as sp

    nz = data.nz
    q0 = np.zeros(nz) if f0 is None else np.asarray(f0, float)
    h = hashlib.sha256()
    for a in (data.qp.H, data.lb, data.ub, q0):
        h.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
    h.update(f"{osqp.__version__}/{use_float}/{data.spec.name}/eps1e-3/warm".encode())
    key = h.hexdigest()
    stamp = folder / "mpcgen-bench.key"
    if stamp.exists() and stamp.read_text() == key:
        return folder  # generated from the same problem and settings
    solver = osqp.OSQP()
    solver.setup(P=sp.csc_matrix(np.triu(data.qp.H)),
                 q=q0,
                 A=sp.identity(nz, format="csc"), l=data.lb, u=data.ub,
                 eps_abs=1e-3, eps_rel=1e-3, warm_starting=True, verbose=False)
    tmp = folder.with_name(folder.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    solver.codegen(str(tmp), parameters="vectors", prefix=f"{data.spec.name}_",
                   extension_name=None, force_rewrite=True, use_float=use_float)
    (tmp / stamp.name).write_text(key)
    shutil.rmtree(folder, ignore_errors=True)
    os.replace(tmp, folder)
    return folder


def osqp_sources(folder: Path, name: str) -> list[Path]:
    """The C files of OSQP's generated code for controller ``name``."""
    return sorted((folder / "src").glob("*.c")) + [folder / f"{name}_workspace.c"]


def osqp_includes(folder: Path) -> list[str]:
    """Include flags of OSQP's generated code."""
    return [f"-I{folder / 'inc' / 'public'}", f"-I{folder / 'inc' / 'private'}", f"-I{folder}"]


def build_osqp_drivers(datas, root: Path, bindir: Path, io) -> tuple[dict, dict]:
    """OSQP's generated code and its driver per controller; returns the drivers and the
    settings used."""
    import osqp

    cc_, out, jobs = cc(), {}, []
    for name, d in datas.items():
        folder = osqp_codegen(d, root / f"{name}_double")
        exe = bindir / f"{name}_osqp"
        jobs.append([cc_, *DRIVER_CFLAGS, *osqp_includes(folder), f"-I{C_DIR}",
                     f"-DBENCH_NZ={d.nz}", f"-DBENCH_SOLVER={name}_solver",
                     f'-DBENCH_WORKSPACE_H="{name}_workspace.h"', C_DIR / "driver_osqp.c",
                     *osqp_sources(folder, name), "-lm", "-o", exe])
        out[("osqp", name)] = Driver("osqp", name, exe, io[name]["problem"], io[name]["f"],
                                     d.nz, "bench_solve")
    compile_many(jobs)
    return out, {"version": osqp.__version__, "eps_abs": 1e-3, "eps_rel": 1e-3,
                 "warm_starting": True, "embedded_mode": "vectors"}

