"""Golden vectors: random instances of every controller with the Python reference's answers,
the records the C driver (``driver.c``, package data, shared with tests/test_sanitizers.py)
reads, its build and run, its printed outputs, and their agreement with the reference."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mpcgen.build import controllers_in
from mpcgen.config.types import Config
from mpcgen.laws import OUT_OF_BOUNDS, SOLVED, all_law_data, explicit_move
from mpcgen.reference import BoxQP
from mpcgen.targets.toolchain import AARCH64_CFLAGS, TargetError, c_sources, run

DRIVER = Path(__file__).resolve().parent / "driver.c"


@dataclass
class Golden:
    """A sequence of instances of one controller and the Python reference's answers.

    The inputs are rounded to float32, so that a double and a float build read exactly the
    same numbers (and the reference is computed for those numbers)."""

    name: str
    x: np.ndarray  # (n, nx)
    w: np.ndarray  # (n, N*ny)
    ud: np.ndarray  # (n, nu)
    u_explicit: np.ndarray  # (n, nu): mpcgen.laws.explicit_move
    z_qp: np.ndarray  # (n, nz): BoxQP(H, lb, ub).solve(gradient)
    lb: np.ndarray
    ub: np.ndarray

    @property
    def n(self) -> int:
        """Number of instances."""
        return self.x.shape[0]


def golden_vectors(cfg: Config, n: int = 200, seed: int = 8, scale: float = 0.5) -> dict[str, Golden]:
    """``n`` random instances per controller (state and references ~ N(0, scale²) around
    the origin, ud = u_ref) with the reference explicit move and box-QP solution."""
    rng = np.random.default_rng(seed)
    out = {}
    for name, d in all_law_data(cfg).items():
        s = d.spec
        f32 = lambda a: np.asarray(a, dtype=np.float32).astype(np.float64)
        # the altitude loop saturates only metres off its reference: a wider spread of states
        X = f32(rng.normal(size=(n, s.nx)) * scale * (4 if s.model == "quadrotor.altitude" else 1))
        W = f32(rng.normal(size=(n, s.N * s.ny)) * scale)
        UD = f32(np.tile(s.u_ref, (n, 1)))
        ref = BoxQP(d.qp.H, d.lb, d.ub)
        ue = np.array([explicit_move(d, x, w, ud) for x, w, ud in zip(X, W, UD)])
        zq = np.array([ref.solve(np.asarray(d.qp.gradient(x, w, ud), dtype=float))
                       for x, w, ud in zip(X, W, UD)])
        out[name] = Golden(name, X, W, UD, ue, zq, d.lb.copy(), d.ub.copy())
    return out


def driver_numbers(values, real=np.float64) -> str:
    """Numbers the driver reads back exactly: each rounded to the build's real type and
    written as the shortest text of that value."""
    with np.errstate(over="ignore"):
        v = np.asarray(values, dtype=np.float64).ravel().astype(real).astype(np.float64)
    return " ".join(repr(float(e)) for e in v)


def record(name: str, op: str, expect: str, x, w, ud, ref=(), cap: int = -1, warm: int = 1, init: int = 0,
           real=np.float64) -> str:
    """One record of ``driver.c``: ``name op cap warm init expect x... w... ud... [ref...]``
    (op E, Q or S; expect ok, run, bad, cap or num; see the driver's header)."""
    return (f"{name} {op} {cap} {warm} {init} {expect} {driver_numbers(x, real)} {driver_numbers(w, real)} "
            f"{driver_numbers(ud, real)} {driver_numbers(ref, real)}").rstrip()


def write_inputs(path: Path, goldens: dict[str, Golden]) -> Path:
    """The driver's records (:func:`record`): per instance ``NAME_explicit`` then ``NAME_qp``,
    to run without an expected answer, the controllers interleaved in order (each keeps its own
    workspace: the QPs are a warm-started sequence, as in flight)."""
    lines = []
    n = max(g.n for g in goldens.values())
    for k in range(n):
        for g in goldens.values():
            if k < g.n:
                lines += [record(g.name, op, "run", g.x[k], g.w[k], g.ud[k]) for op in "EQ"]
    Path(path).write_text("\n".join(lines) + "\n")
    return Path(path)


def driver_header(names) -> str:
    """The ``driver_controllers.h`` that builds ``driver.c`` for the controllers ``names``."""
    names = list(names)
    return ("".join(f'#include "{n}.h"\n' for n in names) + "#define DRIVER_CONTROLLERS(X) "
            + " ".join(f"X({n}, {n.upper()})" for n in names) + "\n")


def build_driver(src_dir: Path, work_dir: Path, cc: str = "aarch64-linux-gnu-gcc",
                 cflags=AARCH64_CFLAGS, exe_name: str = "driver") -> tuple[Path, str]:
    """Compile every ``*.c`` of ``src_dir`` and the driver into ``work_dir/exe_name``.

    Returns the executable and the compiler's diagnostics (empty when warning-free)."""
    src_dir, work_dir = Path(src_dir).resolve(), Path(work_dir).resolve()
    work_dir.mkdir(parents=True, exist_ok=True)
    (work_dir / "driver_controllers.h").write_text(driver_header(controllers_in(src_dir)))
    exe = work_dir / exe_name
    r = run([cc, *cflags, "-I", work_dir, "-I", src_dir, DRIVER, *c_sources(src_dir), "-lm",
             "-o", exe])
    return exe, r.stderr


@dataclass
class Outputs:
    """The driver's outputs on a sequence of one controller (one row per instance)."""

    st_explicit: np.ndarray
    u_explicit: np.ndarray
    st_qp: np.ndarray
    iterations: np.ndarray
    u_qp: np.ndarray
    z_qp: np.ndarray


def parse_outputs(text: str, sizes: dict[str, dict]) -> dict[str, Outputs]:
    """The driver's printed outputs (``name op status iterations u... [z...]``), split per
    controller: each instance's explicit call, then its QP."""
    rows: dict[str, dict[str, list]] = {n: {"E": [], "Q": []} for n in sizes}
    for line in text.splitlines():
        tok = line.split()
        if tok:
            rows[tok[0]][tok[1]].append(tok[2:])
    out = {}
    for n, r in rows.items():
        nu, nz = sizes[n]["nu"], sizes[n]["nz"]
        e = np.array(r["E"], dtype=float).reshape(len(r["E"]), 2 + nu)
        q = np.array(r["Q"], dtype=float).reshape(len(r["Q"]), 2 + nu + nz)
        out[n] = Outputs(e[:, 0].astype(int), e[:, 2:], q[:, 0].astype(int), q[:, 1].astype(int),
                         q[:, 2:2 + nu], q[:, 2 + nu:])
    return out


def run_driver(exe: Path, inputs: Path, emulator: str | None = "qemu-aarch64",
               timeout: float = 120) -> str:
    """Run the driver ``exe`` on the records ``inputs`` in its print mode (under ``emulator``
    when given); returns its standard output."""
    cmd = ([emulator] if emulator else []) + [exe, inputs, "0", "print"]
    return run(cmd, timeout=timeout).stdout


def rel_err(a, b) -> float:
    """max |a - b| / (1 + max |b|), the measure of tests/test_c_agreement.py."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.abs(a - b).max() / (1.0 + np.abs(b).max()))


@dataclass
class Agreement:
    """Worst per-instance deviation from the reference over a sequence of one controller."""

    name: str
    n: int
    explicit: float  # u of NAME_explicit vs explicit_move
    qp_u: float  # u of NAME_qp vs the first move of the reference QP solution
    qp_plan: float  # ws->z after NAME_qp vs the reference QP solution
    active_share: float  # instances with bounds active (status 1)
    bad_status: int  # instances with another status than expected (explicit: 0, or 3 outside the bounds; qp: 0/1)
    max_iterations: int
    infeasible: int  # plans outside the bounds

    @property
    def worst(self) -> float:
        """The largest of the three deviations."""
        return max(self.explicit, self.qp_u, self.qp_plan)


def agreement(goldens: dict[str, Golden], outs: dict[str, Outputs],
              precision: str = "double") -> dict[str, Agreement]:
    """Compare a driver's outputs with the reference. Feasibility is checked against the
    bounds as the build stores them (rounded to float in a float build)."""
    res = {}
    for n, g in goldens.items():
        o = outs[n]
        lb, ub = g.lb, g.ub
        if precision == "float":
            lb, ub = (np.asarray(b, np.float32).astype(float) for b in (lb, ub))
        if o.u_explicit.shape[0] != g.n:
            raise TargetError(f"{n}: the driver answered {o.u_explicit.shape[0]} of {g.n} instances")
        nu = g.u_explicit.shape[1]
        ex = max(rel_err(o.u_explicit[k], g.u_explicit[k]) for k in range(g.n))
        qu = max(rel_err(o.u_qp[k], g.z_qp[k, :nu]) for k in range(g.n))
        qz = max(rel_err(o.z_qp[k], g.z_qp[k]) for k in range(g.n))
        outside = np.any((o.u_explicit < lb[:nu]) | (o.u_explicit > ub[:nu]), axis=1)
        bad = int(np.sum(o.st_explicit != np.where(outside, OUT_OF_BOUNDS, SOLVED))
                  + np.sum(~np.isin(o.st_qp, (0, 1))))
        infeas = int(np.sum(np.any((o.z_qp < lb) | (o.z_qp > ub), axis=1)))
        res[n] = Agreement(n, g.n, ex, qu, qz, float(np.mean(o.st_qp == 1)), bad,
                           int(o.iterations.max()), infeas)
    return res
