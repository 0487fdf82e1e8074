"""``mpcgen bench``: per-solve time, instructions, accuracy and code size, beside peer solvers.

Everything runs on one sequence of closed-loop instances ``(x, w̃, u^d)`` per controller:

- **Instances** come from a closed-loop simulation of the controller's discrete linear model
  (``x⁺ = A x + B (u + d) + c``) driven by the compiled C QP law, with piecewise-constant
  and sinusoidal references previewed over the horizon and small input disturbances ``d``;
  the reference amplitude is calibrated (bisection, same random draws) so that about 40 % of
  the instances have a bound active at the optimum. The generator is seeded and
  deterministic. A recorded sequence (a SIL flight) can be given instead: any ``.npz`` with,
  per controller NAME, arrays ``NAME.x`` (n, nx), ``NAME.w`` (n, N·ny) and ``NAME.ud``
  (n, nu) in the order the solves happened (see :func:`save_sequences`).
- **Solvers**, each on the same instances in the same order: mpcgen's ``NAME_explicit`` and
  ``NAME_qp`` (warm started along the sequence), a plain C loop over the same first-move
  gain (the baseline of the explicit law), DAQP (its C compiled from the ``daqp`` source
  distribution, fetched with pip into the build directory), OSQP's generated C (osqp's own
  code generator, default tolerances 1e-3, warm started) and the Python reference law.
  The C drivers (``bench/driver_*.c``) time each solve with ``clock_gettime``; callgrind
  counts the instructions of each solve (``--toggle-collect`` on the solve function and
  ``--dump-after`` it, one profile dump per solve).
- **Accuracy** of each against a high-accuracy solution: the QP optimum on the best active
  set found, solved again in extended precision and checked against the KKT conditions
  (the explicit law and the plain loop against the unconstrained optimum, which is what
  they compute).
- **Code size**: text and read-only data of every generated object at -Os and -O2, in double
  and float, the workspace bytes, and the same figures for OSQP's generated code.

The JSON goes to ``OUT/bench.json``, the instances to ``OUT/instances.npz``, the profiles of
mpcgen's QP and explicit law over the whole sequence (callgrind_annotate, by function and
source line) to ``OUT/profile_NAME_qp.txt`` and ``OUT/profile_NAME_explicit.txt``; a table
is printed.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import dataclasses
import hashlib
import json
import os
import platform
import re
import shutil
import subprocess
import sys
import tarfile
import tempfile
import time
import warnings
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .config import Config, Law, load
from .laws import LawData, PythonLaw, all_law_data, kkt_residual, solve_refined

BENCH_DIR = Path(__file__).resolve().parent.parent / "bench"
if not BENCH_DIR.is_dir():  # installed as a wheel: the drivers would be package data
    BENCH_DIR = Path(__file__).resolve().parent / "bench_drivers"

# The DAQP release the figures were taken with; its C API (setup_daqp, daqp_update_ldp,
# daqp_solve) is used as of 0.11.
DAQP_SPEC = "daqp==0.11.0"
SOLVERS = ("mpcgen_explicit", "mpcgen_qp", "mpcgen_explicit_size", "mpcgen_qp_size", "daqp",
           "osqp", "python", "plain_loop")
LABELS = {
    "mpcgen_explicit": "mpcgen explicit",
    "mpcgen_qp": "mpcgen QP",
    "mpcgen_explicit_size": "  explicit, size",
    "mpcgen_qp_size": "  QP, size route",
    "daqp": "DAQP (C, warm)",
    "osqp": "OSQP codegen",
    "python": "Python reference",
    "plain_loop": "plain C loop (K)",
}
DRIVER_CFLAGS = ("-O2", "-g", "-std=c99")
GENERATOR_VERSION = 2
TARGET_ACTIVE = 0.4
OFF_TOL = 1e-6  # an instance whose first move is off by more (relative to the range) is "off"


class BenchError(RuntimeError):
    """A step of the benchmark that could not be done (a peer that cannot be built, ...)."""


def _log(msg: str) -> None:
    print(f"[bench {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


# ------------------------------------------------------------------------------------------
# Instance sequences


@dataclass
class Sequence:
    """The instances of one controller, in solve order: ``x`` (n, nx), ``w`` (n, N·ny),
    ``ud`` (n, nu)."""

    x: np.ndarray
    w: np.ndarray
    ud: np.ndarray
    source: str = "generated"
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        self.x = np.atleast_2d(np.asarray(self.x, dtype=float))
        self.w = np.atleast_2d(np.asarray(self.w, dtype=float))
        self.ud = np.atleast_2d(np.asarray(self.ud, dtype=float))
        if not (len(self.x) == len(self.w) == len(self.ud)):
            raise ValueError("x, w and ud must have one row per instance")

    @property
    def n(self) -> int:
        return len(self.x)

    def params(self) -> np.ndarray:
        """(n, n_param): p = [x; w̃; u^d] per instance, as the generated C reads it."""
        return np.hstack([self.x, self.w, self.ud])

    def head(self, n: int) -> Sequence:
        return Sequence(self.x[:n], self.w[:n], self.ud[:n], self.source, dict(self.meta))


def save_sequences(path: Path, seqs: dict[str, Sequence], meta: dict | None = None) -> Path:
    """Write sequences to an ``.npz``: ``NAME.x``, ``NAME.w``, ``NAME.ud`` per controller
    and a JSON ``__meta__`` string. This is also the format of a recorded (SIL) sequence."""
    arrays = {}
    info = {"sources": {}, "meta": meta or {}, "controllers": {}}
    for name, s in seqs.items():
        arrays[f"{name}.x"], arrays[f"{name}.w"], arrays[f"{name}.ud"] = s.x, s.w, s.ud
        info["sources"][name] = s.source
        info["controllers"][name] = s.meta
    arrays["__meta__"] = np.array(json.dumps(info, sort_keys=True))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez(tmp, **arrays)
    os.replace(tmp, path)
    return path


def load_sequences(path: Path) -> dict[str, Sequence]:
    """Read an ``.npz`` written by :func:`save_sequences` (or a recording in that format)."""
    with np.load(path, allow_pickle=False) as z:
        info = json.loads(str(z["__meta__"])) if "__meta__" in z.files else {}
        names = sorted({k.rsplit(".", 1)[0] for k in z.files if k.endswith(".x")})
        out = {}
        for n in names:
            out[n] = Sequence(
                z[f"{n}.x"], z[f"{n}.w"], z[f"{n}.ud"],
                source=info.get("sources", {}).get(n, f"recorded ({Path(path).name})"),
                meta=info.get("controllers", {}).get(n, {}),
            )
    return out


def _reference_signal(rng: np.random.Generator, steps: int, ny: int, Ts: float) -> np.ndarray:
    """(steps, ny) unit-amplitude references: segments of 1-5 s, each output either a step
    to a random level in [-1, 1] or a sinusoid (period 1.5-8 s, amplitude 0.2-1) about half
    such a level. Durations are in seconds, so every controller sees the same manoeuvres."""
    r = np.zeros((steps, ny))
    t = 0
    while t < steps:
        length = max(4, int(round(rng.uniform(1.0, 5.0) / Ts)))
        k = np.arange(min(length, steps - t))
        for j in range(ny):
            level = rng.uniform(-1.0, 1.0)
            if rng.random() < 0.5:
                r[t : t + k.size, j] = level
            else:
                amp, period = rng.uniform(0.2, 1.0), rng.uniform(1.5, 8.0) / Ts
                phase = rng.uniform(0, 2 * np.pi)
                r[t : t + k.size, j] = 0.5 * level + amp * np.sin(2 * np.pi * k / period + phase)
        t += length
    return r


def closed_loop(data: LawData, qp_law, n: int, seed: int, scale: float,
                disturbance: float = 0.02) -> tuple[Sequence, np.ndarray]:
    """Fly ``n`` samples of the controller's discrete linear model with ``qp_law``.

    ``qp_law`` is a :class:`mpcgen.runtime.CController` (its ``init`` and ``qp`` are used).
    References are :func:`_reference_signal` times ``scale`` (previewed over the horizon);
    the input disturbance is white, ``disturbance`` × (u_max - u_min) standard deviation.
    Returns the sequence and the status of each solve."""
    s, m = data.spec, data.model
    rng = np.random.default_rng([seed, zlib.crc32(s.name.encode())])
    r = scale * _reference_signal(rng, n + s.N + 1, s.ny, s.Ts)
    d = rng.standard_normal((n, s.nu)) * disturbance * (s.u_max - s.u_min)
    xs, ws, uds = np.zeros((n, s.nx)), np.zeros((n, s.N * s.ny)), np.tile(s.u_ref, (n, 1))
    status = np.zeros(n, dtype=int)
    x = np.zeros(s.nx)
    qp_law.init()
    for k in range(n):
        w = r[k + 1 : k + 1 + s.N].ravel()
        u, st = qp_law.qp(x, w, s.u_ref)
        xs[k], ws[k], status[k] = x, w, st
        x = m.A @ x + m.B @ (u + d[k]) + m.c
    return Sequence(xs, ws, uds, "generated"), status


def generate_sequence(data: LawData, qp_law, n: int = 1000, seed: int = 0,
                      target: float = TARGET_ACTIVE) -> Sequence:
    """A closed-loop sequence whose fraction of instances with an active bound is close to
    ``target``: the reference scale is found by bisection on its logarithm."""
    def frac(log_s):
        seq, st = closed_loop(data, qp_law, n, seed, 10.0**log_s)
        return seq, float(np.mean(st == 1))

    lo, hi = -4.0, 4.0
    best = None
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        seq, f = frac(mid)
        if best is None or abs(f - target) < abs(best[1] - target):
            best = (seq, f, mid)
        if abs(f - target) <= 0.01:
            break
        lo, hi = (mid, hi) if f < target else (lo, mid)
    seq, f, log_s = best
    seq.meta = {"generator": GENERATOR_VERSION, "seed": seed, "reference_scale": 10.0**log_s,
                "active_fraction_c": f, "n": n}
    return seq


def sequences_for(cfg: Config, n: int = 1000, seed: int = 0, build_dir: Path | None = None,
                  mod=None) -> dict[str, Sequence]:
    """The generated sequences of every controller of ``cfg``, cached in ``build_dir`` by
    config hash, count, seed and generator version."""
    from .runtime import CController, compile_config

    build_dir = Path(build_dir) if build_dir else Path("build") / "bench" / cfg.name
    key = hashlib.sha256(f"{cfg.sha256}/{n}/{seed}/{GENERATOR_VERSION}".encode()).hexdigest()[:16]
    cache = build_dir / f"sequences-{key}.npz"
    if cache.exists():
        seqs = load_sequences(cache)
        if set(seqs) == set(cfg.controllers):
            return seqs
    if mod is None:
        mod = compile_config(cfg, build_dir / "sim")
    datas = all_law_data(cfg)
    seqs = {name: generate_sequence(datas[name], CController(mod, name), n, seed)
            for name in cfg.controllers}
    save_sequences(cache, seqs, {"config": cfg.name, "config_sha256": cfg.sha256})
    return seqs


# ------------------------------------------------------------------------------------------
# Reference solutions and accuracy


def gradients(data: LawData, seq: Sequence) -> np.ndarray:
    """(n, nz) ``F1 x + F2 w̃ + F3 u^d + F4`` per instance, in extended precision."""
    q, ld = data.qp, np.longdouble
    return (seq.x.astype(ld) @ q.F1.T.astype(ld) + seq.w.astype(ld) @ q.F2.T.astype(ld)
            + seq.ud.astype(ld) @ q.F3.T.astype(ld) + q.F4.astype(ld))


def _on_active_set(data: LawData, f_ext: np.ndarray, z: np.ndarray):
    """The optimum with the bounds ``z`` shows active held fixed, in extended precision."""
    H, lb, ub = data.qp.H, data.lb, data.ub
    tol = 1e-7 * (1 + (ub - lb))
    lo = z <= lb + tol
    hi = (z >= ub - tol) & ~lo
    fr = ~(lo | hi)
    out = np.where(lo, lb, np.where(hi, ub, 0.0)).astype(np.longdouble)
    if fr.any():
        rhs = -(f_ext[fr] + H[np.ix_(fr, ~fr)].astype(np.longdouble) @ out[~fr])
        try:
            out[fr] = solve_refined(H[np.ix_(fr, fr)], rhs).astype(np.longdouble)
        except (np.linalg.LinAlgError, ValueError):
            return None
    zz = np.asarray(out, dtype=float)
    if np.any(zz < lb - 1e-12 * (1 + abs(lb))) or np.any(zz > ub + 1e-12 * (1 + abs(ub))):
        return None
    return zz


def reference_plans(data: LawData, f_ext: np.ndarray, candidates: list[np.ndarray]):
    """Per instance, the KKT-best of the candidate plans re-solved on their active sets.
    Returns the plans (n, nz) and their KKT residuals (n,)."""
    n = f_ext.shape[0]
    H, lb, ub = data.qp.H, data.lb, data.ub
    plans, res = np.zeros((n, data.nz)), np.full(n, np.inf)
    for i in range(n):
        f = np.asarray(f_ext[i], dtype=float)
        seen = []
        for c in candidates:
            if c is None:
                continue
            z = _on_active_set(data, f_ext[i], c[i])
            if z is None or any(np.array_equal(z, s) for s in seen):
                continue
            seen.append(z)
            r = kkt_residual(H, f, lb, ub, z)
            if r < res[i]:
                plans[i], res[i] = z, r
    return plans, res


def accuracy(u: np.ndarray, u_ref: np.ndarray, span: np.ndarray) -> dict:
    """Errors of first moves ``u`` (n, nu) against ``u_ref``: absolute (input units) and
    relative to the input range."""
    err = np.abs(np.asarray(u, float) - u_ref)
    rel = (err / span).max(axis=1)
    return {
        "max_abs": float(err.max()), "max_rel": float(rel.max()),
        "p99_rel": float(np.percentile(rel, 99)), "mean_rel": float(rel.mean()),
        "frac_off": float(np.mean(rel > OFF_TOL)), "off_tol_rel": OFF_TOL,
        "max_abs_per_input": [float(e) for e in err.max(axis=0)],
    }


# ------------------------------------------------------------------------------------------
# Building


def _run(cmd: list, cwd: Path | None = None, env: dict | None = None, timeout: float = 900):
    try:
        p = subprocess.run([str(c) for c in cmd], cwd=cwd, env=env, capture_output=True,
                           text=True, timeout=timeout)
    except (OSError, subprocess.TimeoutExpired) as e:
        raise BenchError(f"{Path(str(cmd[0])).name}: {e}") from e
    if p.returncode != 0:
        lines = [ln for ln in (p.stderr or p.stdout).strip().splitlines()
                 if ln.strip() and not ln.startswith("WARNING")]
        errors = [ln for ln in lines if "error" in ln.lower()]
        tail = (errors or lines)[-4:]
        raise BenchError(f"`{' '.join(map(str, cmd[:3]))} ...` failed ({p.returncode}): "
                         + " | ".join(tail))
    return p


def _cc() -> str:
    cc = os.environ.get("CC") or shutil.which("gcc") or shutil.which("cc")
    if not cc:
        raise BenchError("no C compiler (gcc) on PATH")
    return cc


def _compile_many(jobs: list[list], workers: int = 2) -> None:
    """Run compiler command lines in parallel; the first failure is raised."""
    with cf.ThreadPoolExecutor(max_workers=workers) as ex:
        for fut in [ex.submit(_run, j) for j in jobs]:
            fut.result()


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
    """Generated C of ``cfg`` in ``dest``; returns (controller .c files, shared .c files)."""
    from .codegen import generate

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        files = generate(cfg, dest, precision=precision)
    csrc = sorted(f for f in files if f.endswith(".c"))
    own = [f for f in csrc if f[:-2] in cfg.controllers]
    return own, [f for f in csrc if f not in own]


def render_plain_loop(data: LawData) -> str:
    """The baseline of the explicit law: u = K [x; w; ud] + k0 with K, k0 the first NU rows
    of the same G, g0 as the generated code, as one plain loop per input."""
    from .codegen import PRECISION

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
    cc, out, jobs = _cc(), {}, []
    for name, d in datas.items():
        s = d.spec
        for law, qp in (("explicit", 0), ("qp", 1)):
            exe = bindir / f"{name}_mpcgen_{law}{suffix}"
            jobs.append([cc, *DRIVER_CFLAGS, f"-I{src}", f"-I{BENCH_DIR}",
                         f'-DBENCH_HEADER="{name}.h"', f"-DBENCH_CTL={name}",
                         f"-DBENCH_CTLU={name.upper()}", f"-DBENCH_LAW_QP={qp}",
                         BENCH_DIR / "driver_mpcgen.c", src / f"{name}.c",
                         *[src / f for f in shared], "-lm", "-o", exe])
            out[(f"mpcgen_{law}{suffix}", name)] = Driver(
                f"mpcgen_{law}{suffix}", name, exe, io[name]["problem"], io[name]["p"],
                d.nz if qp else s.nu, f"{name}_{law}")
        if not plain:
            continue
        plain_c = bindir / f"plain_{name}.c"
        plain_c.write_text(render_plain_loop(d))
        exe = bindir / f"{name}_plain"
        jobs.append([cc, *DRIVER_CFLAGS, f"-I{BENCH_DIR}", f"-DB_NX={s.nx}",
                     f"-DB_NW={s.N * s.ny}", f"-DB_NU={s.nu}", BENCH_DIR / "driver_plain.c",
                     plain_c, "-lm", "-o", exe])
        out[("plain_loop", name)] = Driver("plain_loop", name, exe, io[name]["problem"],
                                           io[name]["p"], s.nu, "plain_explicit")
    _compile_many(jobs)
    return out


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
        _log(f"downloading the {spec} source distribution (pip download)")
        _run([sys.executable, "-m", "pip", "download", "--quiet", "--no-deps",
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
                tf.extractall(cache)  # noqa: S202 - a PyPI sdist into our own build dir
    if not (root / "csrc" / "src").is_dir():
        raise BenchError(f"{sdist.name} has no csrc/src (DAQP layout changed?)")
    return root


def build_daqp_lib(root: Path, dest: Path, flags=("-O2", "-std=c99")) -> Path:
    """Compile DAQP's C sources (csrc/src/*.c) into ``dest/libdaqp.a``."""
    lib = dest / "libdaqp.a"
    if lib.exists():
        return lib
    dest.mkdir(parents=True, exist_ok=True)
    cc = _cc()
    srcs = sorted((root / "csrc" / "src").glob("*.c"))
    objs = [dest / (s.stem + ".o") for s in srcs]
    _compile_many([[cc, *flags, "-D_POSIX_C_SOURCE=199309L", f"-I{root / 'csrc' / 'include'}",
                    "-c", s, "-o", o] for s, o in zip(srcs, objs)])
    tmp = dest / "libdaqp.a.tmp"
    _run(["ar", "rcs", tmp, *objs])
    os.replace(tmp, lib)
    return lib


def build_daqp_drivers(datas, cache: Path, bindir: Path, io) -> tuple[dict, dict]:
    root = fetch_daqp(cache)
    lib = build_daqp_lib(root, cache / f"{root.name}-O2")
    cc, out, jobs = _cc(), {}, []
    for name, d in datas.items():
        exe = bindir / f"{name}_daqp"
        jobs.append([cc, *DRIVER_CFLAGS, f"-I{root / 'csrc' / 'include'}", f"-I{BENCH_DIR}",
                     f"-DBENCH_NZ={d.nz}", BENCH_DIR / "driver_daqp.c", lib, "-lm", "-o", exe])
        out[("daqp", name)] = Driver("daqp", name, exe, io[name]["problem"], io[name]["f"],
                                     d.nz, "bench_solve")
    _compile_many(jobs)
    return out, {"version": root.name.split("-", 1)[1], "root": str(root), "lib": str(lib)}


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


def _osqp_sources(folder: Path, name: str) -> list[Path]:
    return sorted((folder / "src").glob("*.c")) + [folder / f"{name}_workspace.c"]


def _osqp_includes(folder: Path) -> list[str]:
    return [f"-I{folder / 'inc' / 'public'}", f"-I{folder / 'inc' / 'private'}", f"-I{folder}"]


def build_osqp_drivers(datas, root: Path, bindir: Path, io) -> tuple[dict, dict]:
    import osqp

    cc, out, jobs = _cc(), {}, []
    for name, d in datas.items():
        folder = osqp_codegen(d, root / f"{name}_double")
        exe = bindir / f"{name}_osqp"
        jobs.append([cc, *DRIVER_CFLAGS, *_osqp_includes(folder), f"-I{BENCH_DIR}",
                     f"-DBENCH_NZ={d.nz}", f"-DBENCH_SOLVER={name}_solver",
                     f'-DBENCH_WORKSPACE_H="{name}_workspace.h"', BENCH_DIR / "driver_osqp.c",
                     *_osqp_sources(folder, name), "-lm", "-o", exe])
        out[("osqp", name)] = Driver("osqp", name, exe, io[name]["problem"], io[name]["f"],
                                     d.nz, "bench_solve")
    _compile_many(jobs)
    return out, {"version": osqp.__version__, "eps_abs": 1e-3, "eps_rel": 1e-3,
                 "warm_starting": True, "embedded_mode": "vectors"}


# ------------------------------------------------------------------------------------------
# Running


def run_timing(drv: Driver, n: int, reps: int, workdir: Path) -> dict:
    """Run a driver in "time" mode; returns solutions, statuses, iterations and times."""
    outf = workdir / f"{drv.controller}_{drv.solver}.time.bin"
    _run([drv.exe, "time", drv.problem, drv.input, n, reps, outf])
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
    _run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={d / 'cg.out'}",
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
        _run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={cg}",
              f"--toggle-collect={drv.count_fn}", drv.exe, "count", drv.problem, drv.input, n],
             env=dict(os.environ, LD_BIND_NOW="1"), timeout=1800)
        p = _run(["callgrind_annotate", "--auto=yes", "--threshold=99", str(cg)])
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
        plans[i], status[i] = law.plan().ravel(), st
    return {"solution": plans, "status": status, "iterations": np.zeros(n, dtype=int), "ns": ns,
            "seq_mean_ns": float(ns.mean()), "clock_overhead_ns": 0.0}


# ------------------------------------------------------------------------------------------
# Code size


_SIZE_KEYS = ("text", "rodata", "data", "bss")


def section_sizes(obj: Path) -> dict[str, int]:
    """text / rodata / data / bss bytes of an object (``size -A``); .data.rel.ro (constant
    tables of pointers in a position-independent build) counts as rodata."""
    p = _run(["size", "-A", "-d", obj])
    out = dict.fromkeys(_SIZE_KEYS, 0)
    for line in p.stdout.splitlines():
        parts = line.split()
        if len(parts) < 2 or not parts[1].isdigit():
            continue
        sec, n = parts[0], int(parts[1])
        if sec.startswith(".text"):
            out["text"] += n
        elif sec.startswith(".rodata") or sec.startswith(".data.rel.ro"):
            out["rodata"] += n
        elif sec.startswith(".data"):
            out["data"] += n
        elif sec.startswith(".bss") or sec == "COMMON":
            out["bss"] += n
    return out


def _sum_sizes(items) -> dict[str, int]:
    tot = dict.fromkeys(_SIZE_KEYS, 0)
    for s in items:
        for k in _SIZE_KEYS:
            tot[k] += s[k]
    tot["text_rodata"] = tot["text"] + tot["rodata"]
    return tot


OPTS = ("-Os", "-O2")


def code_sizes(cfg: Config, datas, build: Path, peers: dict, want_osqp: bool) -> dict:
    """Object sizes of the generated code (and OSQP's), per controller, at -Os and -O2, in
    double and float; workspace bytes."""
    cc = _cc()
    jobs, plan = [], []
    srcs = {}
    for prec in ("double", "float"):
        src = build / f"src_{prec}"
        own, shared = generate_sources(cfg, src, prec)
        srcs[prec] = (src, own, shared)
        for opt in OPTS:
            od = build / "obj" / f"mpcgen_{prec}{opt}"
            od.mkdir(parents=True, exist_ok=True)
            for f in own + shared:
                o = od / (f[:-2] + ".o")
                jobs.append([cc, opt, "-std=c99", f"-I{src}", "-c", src / f, "-o", o])
                plan.append(("mpcgen", prec, opt, f[:-2], o))
    osqp_err = None
    if want_osqp:
        try:
            for name, d in datas.items():
                for prec in ("double", "float"):
                    folder = osqp_codegen(d, build / "osqp" / f"{name}_{prec}",
                                          use_float=prec == "float")
                    for opt in OPTS:
                        od = build / "obj" / f"osqp_{name}_{prec}{opt}"
                        od.mkdir(parents=True, exist_ok=True)
                        for s in _osqp_sources(folder, name):
                            o = od / (s.stem + ".o")
                            jobs.append([cc, opt, "-std=c99", *_osqp_includes(folder), "-c", s,
                                         "-o", o])
                            plan.append(("osqp", prec, opt, name, o,
                                         s.name == f"{name}_workspace.c"))
        except Exception as e:  # noqa: BLE001 - reported, not fatal
            osqp_err = f"{type(e).__name__}: {e}"
            plan = [p for p in plan if p[0] == "mpcgen"]
            jobs = jobs[: len(plan)]
    _compile_many(jobs)
    out = {"mpcgen": {}, "osqp": {}, "flags": "-std=c99 (plus -Os or -O2), gcc"}
    for item in plan:
        kind, prec, opt, who, obj = item[:5]
        sz = section_sizes(obj)
        if kind == "mpcgen":
            d = out["mpcgen"].setdefault(f"{prec}{opt}", {"objects": {}})
            d["objects"][who] = dict(sz, text_rodata=sz["text"] + sz["rodata"])
        else:
            d = out["osqp"].setdefault(who, {}).setdefault(f"{prec}{opt}", {"objects": []})
            d["objects"].append(dict(sz, workspace_file=item[5]))
    for key, d in out["mpcgen"].items():
        objs = d["objects"]
        d["controllers"] = {n: objs[n] for n in cfg.controllers if n in objs}
        d["shared"] = {n: v for n, v in objs.items() if n not in cfg.controllers}
        d["total"] = _sum_sizes(objs.values())
    for name, per in out["osqp"].items():
        for key, d in per.items():
            objs = d.pop("objects")
            d["total"] = _sum_sizes(objs)
            ws = [o for o in objs if o["workspace_file"]]
            d["workspace_data_bss"] = sum(o["data"] + o["bss"] for o in ws)
    if osqp_err:
        out["osqp"] = {"available": False, "reason": osqp_err}
    # workspace bytes: sizeof(NAME_workspace), from a tiny C program per precision
    out["workspace_bytes"] = {}
    for prec, (src, own, shared) in srcs.items():
        prog = build / "obj" / f"sizeof_{prec}.c"
        prog.write_text("#include <stdio.h>\n" + "".join(f'#include "{n}.h"\n' for n in cfg.controllers)
                        + "int main(void)\n{\n"
                        + "".join(f'    printf("{n} %u\\n", (unsigned)sizeof({n}_workspace));\n'
                                  for n in cfg.controllers) + "    return 0;\n}\n")
        exe = prog.with_suffix("")
        _run([cc, "-std=c99", f"-I{src}", prog, "-o", exe])
        for line in _run([exe]).stdout.split("\n"):
            if line.strip():
                n, b = line.split()
                out["workspace_bytes"].setdefault(n, {})[prec] = int(b)
    if "daqp" in peers and peers["daqp"].get("available"):
        try:
            root = Path(peers["daqp"]["info"]["root"])
            daqp = {}
            for opt in OPTS:
                lib = build_daqp_lib(root, Path(peers["daqp"]["info"]["lib"]).parent.parent
                                     / f"{root.name}{opt}", flags=(opt, "-std=c99"))
                objs = sorted(lib.parent.glob("*.o"))
                daqp[f"double{opt}"] = {"total": _sum_sizes(section_sizes(o) for o in objs)}
            out["daqp"] = daqp
        except BenchError as e:
            out["daqp"] = {"available": False, "reason": str(e)}
    return out


# ------------------------------------------------------------------------------------------
# Summaries


def _stats_us(ns: np.ndarray, seq_mean_ns: float) -> dict:
    us = np.asarray(ns, float) / 1e3
    return {"median": float(np.median(us)), "p99": float(np.percentile(us, 99)),
            "max": float(us.max()), "mean_seq": seq_mean_ns / 1e3, "mean": float(us.mean())}


def _stats_instr(ir: np.ndarray) -> dict:
    return {"mean": float(ir.mean()), "p99": float(np.percentile(ir, 99)),
            "max": float(ir.max()), "min": float(ir.min()), "median": float(np.median(ir))}


def _first_moves(result: dict, nu: int) -> np.ndarray:
    return result["solution"][:, :nu]


def summarize(name, data, seq, runs, instr, ref, ref_unc, ref_res) -> dict:
    s = data.spec
    span = s.u_max - s.u_min
    out = {}
    for solver, r in runs.items():
        if r.get("available") is False:
            out[solver] = r
            continue
        entry = {"available": True, "time_us": _stats_us(r["ns"], r["seq_mean_ns"]),
                 "clock_overhead_ns": r["clock_overhead_ns"]}
        unconstrained = solver in ("mpcgen_explicit", "mpcgen_explicit_size", "plain_loop")
        u_ref = ref_unc if unconstrained else ref[:, : s.nu]
        entry["accuracy"] = accuracy(_first_moves(r, s.nu), u_ref, span)
        entry["accuracy"]["against"] = "unconstrained optimum" if unconstrained else "QP optimum"
        if not unconstrained:
            z = r["solution"]
            entry["accuracy"]["plan_max_rel"] = float((np.abs(z - ref) / np.tile(span, s.N)).max())
        it = r["iterations"]
        entry["iterations"] = {"mean": float(it.mean()), "max": int(it.max())}
        vals, cnt = np.unique(r["status"], return_counts=True)
        entry["status_counts"] = {str(int(v)): int(c) for v, c in zip(vals, cnt)}
        if solver in instr:
            ir = instr[solver]
            entry["instructions"] = _stats_instr(ir) if isinstance(ir, np.ndarray) else ir
        out[solver] = entry
    qp = out.get("mpcgen_qp", {})
    ratios = {}
    for solver, e in out.items():
        if not e.get("available") or not qp.get("available"):
            continue
        r = {}
        for k in ("median", "p99", "max", "mean_seq"):
            if qp["time_us"][k] > 0:
                r[f"time_{k}"] = e["time_us"][k] / qp["time_us"][k]
        qi, ei = qp.get("instructions"), e.get("instructions")
        if isinstance(qi, dict) and isinstance(ei, dict) and "mean" in qi and "mean" in ei:
            r["instr_mean"] = ei["mean"] / qi["mean"]
            r["instr_p99"] = ei["p99"] / qi["p99"]
        ratios[solver] = r
    tol = 1e-9 * (1 + np.maximum(np.abs(data.lb), np.abs(data.ub)))
    active = np.any((ref <= data.lb + tol) | (ref >= data.ub - tol), axis=1)
    return {
        "dims": {"nx": s.nx, "nu": s.nu, "ny": s.ny, "N": s.N, "nz": data.nz,
                 "np": data.n_param, "cond_H": float(data.cond_H)},
        "instances": seq.n, "source": seq.source, "sequence_meta": seq.meta,
        "active_fraction": float(active.mean()),
        "reference": {"kkt_residual_max": float(ref_res.max()),
                      "method": "best active set of the solvers' plans, re-solved in extended "
                                "precision (iterative refinement), KKT-checked"},
        "solvers": out, "ratios_vs_mpcgen_qp": ratios,
    }


def evaluate_targets(results: dict, sizes: dict) -> list[dict]:
    """The targets of issue 6, each met / missed / unknown, with the figures."""
    t = []
    for name, r in results.items():
        sv = r["solvers"]
        qp, dq, oq = sv.get("mpcgen_qp", {}), sv.get("daqp", {}), sv.get("osqp", {})
        ex, pl = sv.get("mpcgen_explicit", {}), sv.get("plain_loop", {})

        def instr(e, k):
            i = e.get("instructions") if e.get("available") else None
            return i.get(k) if isinstance(i, dict) else None

        qm, qp99, dm, dp99 = instr(qp, "mean"), instr(qp, "p99"), instr(dq, "mean"), instr(dq, "p99")
        if None in (qm, qp99, dm, dp99):
            t.append({"target": "mpcgen QP <= 0.5x DAQP instructions (mean and p99)",
                      "controller": name, "met": None,
                      "detail": "DAQP or instruction counts unavailable"})
        else:
            acc_q = qp["accuracy"]["max_rel"]
            acc_d = dq["accuracy"]["max_rel"]
            met = qm <= 0.5 * dm and qp99 <= 0.5 * dp99
            t.append({"target": "mpcgen QP <= 0.5x DAQP instructions (mean and p99)",
                      "controller": name, "met": bool(met),
                      "detail": f"mean {qm:.0f} vs DAQP {dm:.0f} ({qm / dm:.2f}x), p99 {qp99:.0f} "
                                f"vs {dp99:.0f} ({qp99 / dp99:.2f}x)"})
            t.append({"target": "mpcgen QP first-move error <= max(DAQP's, 1e-9) (rel. to range)",
                      "controller": name, "met": bool(acc_q <= max(acc_d, 1e-9)),
                      "detail": f"max rel error {acc_q:.2g} vs DAQP {acc_d:.2g}"})
        if qp.get("available") and oq.get("available"):
            rt = oq["time_us"]["median"] / max(qp["time_us"]["median"], 1e-12)
            ri = (instr(oq, "mean") / qm) if (qm and instr(oq, "mean")) else None
            met = rt >= 10 and (ri is None or ri >= 10)
            t.append({"target": "mpcgen QP >= 10x faster than OSQP generated C", "controller": name,
                      "met": bool(met),
                      "detail": f"median time ratio {rt:.1f}x"
                                + (f", mean instructions ratio {ri:.1f}x" if ri else "")})
        else:
            t.append({"target": "mpcgen QP >= 10x faster than OSQP generated C", "controller": name,
                      "met": None, "detail": "OSQP unavailable"})
        em, pm = instr(ex, "mean"), instr(pl, "mean")
        if em is None or pm is None:
            t.append({"target": "explicit <= plain C loop over the gain (instructions)",
                      "controller": name, "met": None, "detail": "instruction counts unavailable"})
        else:
            t.append({"target": "explicit <= plain C loop over the gain (instructions)",
                      "controller": name, "met": bool(em <= pm),
                      "detail": f"mean {em:.0f} vs plain loop {pm:.0f} ({em / pm:.2f}x)"})
    tot = sizes.get("mpcgen", {}).get("double-Os", {}).get("total")
    tot_s = sizes.get("mpcgen_size_route", {}).get("double-Os", {}).get("total")
    if tot:
        b, bs = tot["text_rodata"], (tot_s or {}).get("text_rodata")
        detail = f"as configured {b} bytes ({b / 1024:.1f} KiB)"
        if bs is not None:
            detail = (f"size route (optimize = \"size\") {bs} bytes ({bs / 1024:.1f} KiB); "
                      + detail)
        t.append({"target": "all controllers < 16 KiB text+rodata at -Os, double",
                  "controller": "all", "met": bool(min(b, bs if bs is not None else b) < 16384),
                  "detail": detail})
    return t


def _fmt(v, kind="us"):
    if v is None:
        return "-"
    if kind == "us":
        return f"{v:.3f}" if v < 10 else f"{v:.1f}"
    if kind == "instr":
        return f"{v / 1000:.1f}k" if v >= 10000 else f"{v:.0f}"
    if kind == "err":
        return "0" if v == 0 else f"{v:.1e}"
    if kind == "x":
        return f"{v:.2f}x" if v < 100 else f"{v:.0f}x"
    return str(v)


def _size_cell(t: dict | None) -> str:
    """'text+rodata (data+bss)' of one size entry, or '-'."""
    return f"{t['text_rodata']} ({t['data'] + t['bss']})" if t else "-"


def format_tables(report: dict) -> str:
    lines = []
    head = (f"{'solver':<18} {'median':>8} {'p99':>8} {'max':>8} {'mean':>8} "
            f"{'instr':>8} {'instr':>8} {'max err':>8} {'off':>5} {'x QP':>7} {'x QP':>7}")
    head2 = (f"{'':<18} {'µs':>8} {'µs':>8} {'µs':>8} {'µs':>8} {'mean':>8} {'p99':>8} "
             f"{'rel':>8} {'%':>5} {'median':>7} {'instr':>7}")
    for name, r in report["controllers"].items():
        d = r["dims"]
        lines += ["", f"== {name}: nz {d['nz']}, np {d['np']}, {r['instances']} instances "
                      f"({r['source']}), bounds active at the optimum in "
                      f"{100 * r['active_fraction']:.1f} % ==", head, head2]
        for solver in SOLVERS:
            e = r["solvers"].get(solver)
            if e is None:
                continue
            if not e.get("available"):
                reason = str(e.get("reason", "?"))
                reason = reason if len(reason) <= 110 else reason[:107] + "..."
                lines.append(f"{LABELS[solver]:<18} unavailable: {reason}")
                continue
            tu, ins, acc = e["time_us"], e.get("instructions"), e["accuracy"]
            ins = ins if isinstance(ins, dict) and "mean" in ins else {}
            rat = r["ratios_vs_mpcgen_qp"].get(solver, {})
            lines.append(
                f"{LABELS[solver]:<18} {_fmt(tu['median']):>8} {_fmt(tu['p99']):>8} "
                f"{_fmt(tu['max']):>8} {_fmt(tu['mean_seq']):>8} "
                f"{_fmt(ins.get('mean'), 'instr'):>8} {_fmt(ins.get('p99'), 'instr'):>8} "
                f"{_fmt(acc['max_rel'], 'err'):>8} {100 * acc['frac_off']:>5.1f} "
                f"{_fmt(rat.get('time_median'), 'x'):>7} {_fmt(rat.get('instr_mean'), 'x'):>7}")
        lines.append("  (explicit and plain loop: error against the unconstrained optimum; "
                     "others against the QP optimum)")
    sz = report.get("sizes", {})
    if sz.get("mpcgen"):
        lines += ["", "== code size: text+rodata bytes (data+bss) per object; workspace bytes =="]
        keys = [f"{p}{o}" for p in ("double", "float") for o in OPTS]
        lines.append(f"{'':<22}" + "".join(f"{k:>16}" for k in keys) + f"{'workspace d/f':>16}")
        names = list(report["controllers"])
        mp = sz["mpcgen"]
        for n in names + sorted(mp[keys[0]]["shared"]):
            row = f"{n:<22}"
            for k in keys:
                o = mp.get(k, {}).get("objects", {}).get(n)
                row += f"{_size_cell(o):>16}"
            wb = sz.get("workspace_bytes", {}).get(n)
            row += f"{(str(wb['double']) + '/' + str(wb['float'])) if wb else '(shared)':>16}"
            lines.append(row)
        totals = (("mpcgen total", mp), ("mpcgen total, size", sz.get("mpcgen_size_route")))
        for label, per in totals:
            if per:
                cells = "".join(f"{_size_cell(per[k]['total']):>16}" for k in keys)
                lines.append(f"{label:<22}{cells}")
        if isinstance(sz.get("osqp"), dict) and sz["osqp"].get("available") is False:
            lines.append(f"{'OSQP codegen':<22} unavailable: {sz['osqp']['reason']}")
        else:
            for n, per in sz.get("osqp", {}).items():
                row = f"{'OSQP ' + n:<22}"
                for k in keys:
                    t = per.get(k, {}).get("total")
                    row += f"{_size_cell(t):>16}"
                wd = per.get("double-O2", {}).get("workspace_data_bss")
                row += f"{str(wd) if wd is not None else '-':>16}"
                lines.append(row)
        if isinstance(sz.get("daqp"), dict) and "double-Os" in sz["daqp"]:
            row = f"{'DAQP library':<22}"
            for k in keys:
                t = sz["daqp"].get(k, {}).get("total")
                row += f"{_size_cell(t):>16}"
            lines.append(row + f"{'(heap)':>16}")
        lines.append("  (OSQP keeps its matrices and factor in mutable data: its (data+bss) is "
                     "its memory; workspace column: bytes of its workspace file's data+bss, -O2)")
    lines += ["", "== targets of issue 6 =="]
    for t in report.get("targets", []):
        mark = {True: "MET   ", False: "MISSED", None: "n/a   "}[t["met"]]
        lines.append(f"{mark} {t['controller']:<9} {t['target']}: {t['detail']}")
    return "\n".join(lines)


# ------------------------------------------------------------------------------------------
# Command line


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("config", help="path of the TOML config")
    p.add_argument("--out", help="output directory for bench.json (default out/bench)")
    p.add_argument("--build-dir", help="where everything is built (default build/bench/<name>)")
    p.add_argument("--instances", type=int, default=1000,
                   help="instances per controller (default 1000)")
    p.add_argument("--seed", type=int, default=0, help="seed of the instance generator")
    p.add_argument("--sequence", metavar="NPZ",
                   help="use a recorded sequence (NAME.x, NAME.w, NAME.ud arrays) instead of "
                   "generating one; its first --instances instances are used")
    p.add_argument("--reps", type=int, default=10,
                   help="repetitions of the timed sequence; per instance the least time is kept")
    p.add_argument("--no-callgrind", action="store_true", help="skip instruction counts")
    p.add_argument("--no-sizes", action="store_true", help="skip the code-size builds")
    p.add_argument("--peers", default="daqp,osqp",
                   help="comma-separated peers to run: daqp, osqp (default both; 'none')")


def _available(reason: str) -> dict:
    return {"available": False, "reason": reason}


def run_bench(cfg: Config, out: Path, build: Path, n: int = 1000, seed: int = 0,
              sequence: Path | None = None, reps: int = 10, callgrind: bool = True,
              sizes: bool = True, peers: tuple[str, ...] = ("daqp", "osqp"),
              cache: Path | None = None) -> dict:
    """Everything of ``mpcgen bench``; writes ``out/bench.json`` and returns the report.
    ``build`` holds the generated code, drivers and objects; ``cache`` (default
    ``build/cache``) the downloaded DAQP source distribution and its library."""
    t_start = time.monotonic()
    out, build = Path(out).resolve(), Path(build).resolve()
    cache = Path(cache).resolve() if cache else build / "cache"
    out.mkdir(parents=True, exist_ok=True)
    build.mkdir(parents=True, exist_ok=True)
    datas = all_law_data(cfg)

    # 1. the instance sequence
    if sequence:
        rec = load_sequences(Path(sequence))
        missing = [c for c in cfg.controllers if c not in rec]
        if missing:
            raise BenchError(f"{sequence}: no sequence for controller(s) {missing}")
        seqs = {c: rec[c].head(n) for c in cfg.controllers}
        _log(f"using the recorded sequence {sequence}")
    else:
        _log("compiling the controllers (cffi) and generating closed-loop instances")
        seqs = sequences_for(cfg, n, seed, build)
    save_sequences(out / "instances.npz", seqs, {"config": cfg.name, "config_sha256": cfg.sha256})

    # 2. inputs of the drivers
    io_dir = build / "io"
    io_dir.mkdir(exist_ok=True)
    io, f_ext = {}, {}
    for name, d in datas.items():
        seq = seqs[name]
        for arr, what in ((seq.x, d.spec.nx), (seq.w, d.spec.N * d.spec.ny), (seq.ud, d.spec.nu)):
            if arr.shape[1] != what:
                raise BenchError(f"{name}: sequence has {arr.shape[1]} columns, expected {what}")
        f_ext[name] = gradients(d, seq)
        io[name] = {"p": io_dir / f"{name}.p.bin", "f": io_dir / f"{name}.f.bin",
                    "problem": io_dir / f"{name}.problem.bin"}
        np.ascontiguousarray(seq.params(), dtype=np.float64).tofile(io[name]["p"])
        np.ascontiguousarray(f_ext[name].astype(float)).tofile(io[name]["f"])
        np.concatenate([np.ascontiguousarray(d.qp.H).ravel(), d.lb, d.ub]).astype(
            np.float64).tofile(io[name]["problem"])

    # 3. drivers
    bindir = build / "bin"
    bindir.mkdir(exist_ok=True)
    _log("building the drivers (mpcgen, plain loop)")
    src = build / "src_double"
    own, shared = generate_sources(cfg, src, "double")
    drivers: dict[tuple, Driver] = {}
    unavailable: dict[str, dict] = {}
    peer_info: dict[str, dict] = {}
    try:
        drivers.update(build_mpcgen_drivers(cfg, datas, src, shared, bindir, io))
    except BenchError as e:
        for s in ("mpcgen_explicit", "mpcgen_qp", "plain_loop"):
            unavailable[s] = _available(str(e))
    cfg_size = size_route(cfg)
    if cfg_size is not None:  # the same controllers on the size route, side by side
        src_s = build / "src_double_size"
        _, shared_s = generate_sources(cfg_size, src_s, "double")
        try:
            drivers.update(build_mpcgen_drivers(cfg_size, datas, src_s, shared_s, bindir, io,
                                                suffix="_size", plain=False))
        except BenchError as e:
            for s in ("mpcgen_explicit_size", "mpcgen_qp_size"):
                unavailable[s] = _available(str(e))
    for peer in peers:
        _log(f"building {peer}")
        try:
            if peer == "daqp":
                dr, info = build_daqp_drivers(datas, cache / "daqp", bindir, io)
            elif peer == "osqp":
                dr, info = build_osqp_drivers(datas, build / "osqp", bindir, io)
            else:
                raise BenchError(f"unknown peer {peer!r} (known: daqp, osqp)")
            drivers.update(dr)
            peer_info[peer] = {"available": True, "info": info}
        except Exception as e:  # noqa: BLE001 - a peer that cannot be built is reported
            reason = f"{type(e).__name__}: {e}" if not isinstance(e, BenchError) else str(e)
            unavailable[peer] = _available(reason)
            peer_info[peer] = _available(reason)
            _log(f"{peer} unavailable: {reason}")

    # 4. timing, one driver at a time (nothing else running), then the Python reference
    _log(f"timing ({reps} repetitions of {n} solves per solver and controller)")
    runs: dict[str, dict[str, dict]] = {c: {} for c in cfg.controllers}
    for (solver, name), drv in drivers.items():
        try:
            runs[name][solver] = run_timing(drv, seqs[name].n, reps, io_dir)
        except BenchError as e:
            runs[name][solver] = _available(str(e))
    _log("timing the Python reference")
    for name, d in datas.items():
        runs[name]["python"] = time_python(d, seqs[name])
    for name in cfg.controllers:
        for solver, u in unavailable.items():
            runs[name].setdefault(solver, u)

    # 5. instructions
    instr: dict[str, dict] = {c: {} for c in cfg.controllers}
    profiles = {}
    if callgrind and not shutil.which("valgrind"):
        callgrind_reason = "valgrind not found"
    elif not callgrind:
        callgrind_reason = "--no-callgrind"
    else:
        callgrind_reason = None
        _log("counting instructions (callgrind)")
        todo = [(k, d) for k, d in drivers.items() if runs[k[1]][k[0]].get("available", True)]
        with cf.ThreadPoolExecutor(max_workers=2) as ex:
            futs = {ex.submit(run_callgrind, d, seqs[k[1]].n, io_dir): k for k, d in todo}
            for name in cfg.controllers:
                for law in ("qp", "explicit"):
                    k = (f"mpcgen_{law}", name)
                    if k in drivers and shutil.which("callgrind_annotate"):
                        p = out / f"profile_{name}_{law}.txt"
                        futs[ex.submit(profile, drivers[k], seqs[name].n, p)] = ("profile", name)
                        profiles[f"{name}_{law}"] = str(p)
            for fut in cf.as_completed(futs):
                solver, name = futs[fut]
                try:
                    res = fut.result()
                except BenchError as e:
                    res = {"unavailable": str(e)}
                if solver != "profile":
                    instr[name][solver] = res
    if callgrind_reason:
        for name in cfg.controllers:
            for solver in runs[name]:
                instr[name][solver] = {"unavailable": callgrind_reason}
    for name in cfg.controllers:
        instr[name].setdefault("python", {"unavailable": "not counted (Python)"})

    # 6. references and summaries
    _log("high-accuracy references")
    results = {}
    for name, d in datas.items():
        r = runs[name]
        cands = [r[s]["solution"] for s in ("python", "mpcgen_qp", "daqp", "osqp")
                 if s in r and "solution" in r[s]]
        ref, res = reference_plans(d, f_ext[name], cands)
        unc = -solve_refined(d.qp.H, f_ext[name].T).T[:, : d.spec.nu]
        results[name] = summarize(name, d, seqs[name], r, instr[name], ref, unc, res)

    # 7. code size
    size_report = {}
    if sizes:
        _log("code size (-Os/-O2, double/float)")
        try:
            size_report = code_sizes(cfg, datas, build, peer_info, "osqp" in peers)
        except BenchError as e:
            size_report = {"available": False, "reason": str(e)}
        if cfg_size is not None and size_report.get("mpcgen"):
            try:
                size_report["mpcgen_size_route"] = code_sizes(
                    cfg_size, datas, build / "size_route", peer_info, False)["mpcgen"]
            except BenchError as e:
                _log(f"size-route build failed: {e}")

    report = {
        "config": cfg.name, "config_sha256": cfg.sha256,
        "machine": {"platform": platform.platform(), "processor": platform.processor(),
                    "cpus": os.cpu_count(), "cc": _cc_version()},
        "settings": {"instances": n, "seed": seed, "reps": reps, "driver_cflags": DRIVER_CFLAGS,
                     "callgrind": callgrind_reason or "per-solve dumps (--toggle-collect, "
                     "--dump-after)", "timing": "clock_gettime(CLOCK_MONOTONIC) per solve, "
                     "least over the repetitions per instance, clock-pair overhead subtracted; "
                     "mean = whole sequence without per-solve clock reads"},
        "peers": peer_info, "controllers": results, "sizes": size_report,
        "profiles": profiles, "elapsed_s": None,
    }
    report["targets"] = evaluate_targets(results, size_report)
    report["elapsed_s"] = round(time.monotonic() - t_start, 1)
    (out / "bench.json").write_text(json.dumps(report, indent=2, default=_json_default) + "\n")
    return report


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(type(o).__name__)


def _cc_version() -> str:
    try:
        return _run([_cc(), "--version"]).stdout.splitlines()[0]
    except BenchError as e:
        return str(e)


def main(args) -> int:
    cfg = load(args.config)
    out = Path(args.out) if args.out else Path("out") / "bench"
    build = Path(args.build_dir) if args.build_dir else Path("build") / "bench" / cfg.name
    cache = Path(args.build_dir) / "cache" if args.build_dir else Path("build") / "bench" / "cache"
    peers = tuple(p.strip() for p in (args.peers or "").split(",")
                  if p.strip() and p.strip() != "none")
    report = run_bench(cfg, out, build, n=args.instances, seed=args.seed,
                       sequence=args.sequence, reps=args.reps, callgrind=not args.no_callgrind,
                       sizes=not args.no_sizes, peers=peers, cache=cache)
    print(format_tables(report))
    print(f"\nwrote {out / 'bench.json'} ({report['elapsed_s']} s)")
    return 0
