"""Cross builds of the generated C: an aarch64 run under emulation, a Cortex-M4 size report.

aarch64 (Jetson-class flight computer)
    The generated C of a config and a small test driver are cross-compiled with Debian's
    ``aarch64-linux-gnu-gcc`` (``-static -O2``) and run under ``qemu-aarch64``. The driver
    reads golden instances made by the Python reference (:func:`golden_vectors`) from a text
    file, calls ``NAME_explicit`` and ``NAME_qp`` (a warm-started sequence, as in flight) and
    prints every output; :func:`agreement` compares them with the reference.

Cortex-M4 (microcontroller with a single-precision FPU)
    Compile-only with ``arm-none-eabi-gcc -mcpu=cortex-m4 -mthumb -mfpu=fpv4-sp-d16
    -mfloat-abi=hard -Os -fstack-usage`` of the float build. :func:`cortex_m4_report` gives
    per controller the text, read-only data, data and bss of its object, the size of its
    workspace (caller-owned RAM), and the worst stack use of each entry point: the frames of
    the ``.su`` files summed along the deepest call chain of the call graph that the compiler
    emits with ``-fcallgraph-info=su`` (the solver has no recursion; a cycle is an error).
    Calls into the C library (``sqrtf``, and ``memset``/``memcpy`` that GCC emits for struct
    and array copies) have no ``.su`` entry: they are listed, not counted.

Every ``*.c`` of the generated directory is compiled (the file set is whatever
:func:`mpcgen.codegen.generate` wrote); headers are included by controller name.
``mpcgen build CONFIG --report`` prints the Cortex-M4 table and writes it as markdown under
the build directory (never into ``generated/``, which must regenerate byte for byte).
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import subprocess
import sys
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .build import controllers_in
from .codegen import generate
from .config import Config, load
from .laws import OUT_OF_BOUNDS, SOLVED, BoxQP, all_law_data, explicit_move

# Tool -> Debian package (the Makefile's system-deps installs the same).
DEBIAN_PACKAGES = {
    "aarch64-linux-gnu-gcc": "gcc-aarch64-linux-gnu",
    "qemu-aarch64": "qemu-user",
    "arm-none-eabi-gcc": "gcc-arm-none-eabi",
    "arm-none-eabi-size": "binutils-arm-none-eabi",
    "arm-none-eabi-nm": "binutils-arm-none-eabi",
}
AARCH64_TOOLS = ("aarch64-linux-gnu-gcc", "qemu-aarch64")
CORTEX_M4_TOOLS = ("arm-none-eabi-gcc", "arm-none-eabi-size", "arm-none-eabi-nm")

WARNINGS = ("-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Wvla", "-Wshadow", "-Wconversion")
AARCH64_CFLAGS = ("-O2", "-static", *WARNINGS)
CORTEX_M4_CFLAGS = (
    "-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard", "-Os",
    "-fstack-usage", "-fcallgraph-info=su", *WARNINGS, "-Wdouble-promotion",
)
ENTRY_POINTS = ("init", "explicit", "qp", "solve")


class TargetError(RuntimeError):
    """A cross build or run failed; the message carries the tool's output."""


def missing_tools(tools) -> list[str]:
    """The tools of ``tools`` not on PATH, each with the Debian package that provides it."""
    return [f"{t} (Debian package {DEBIAN_PACKAGES.get(t, '?')})" for t in tools
            if shutil.which(t) is None]


def c_sources(src_dir: Path) -> list[Path]:
    """Every C file of a generated directory, in a stable order."""
    return sorted(Path(src_dir).glob("*.c"))


def _run(cmd, **kw) -> subprocess.CompletedProcess:
    r = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, **kw)
    if r.returncode != 0:
        raise TargetError(f"{' '.join(map(str, cmd))} failed ({r.returncode}):\n{r.stdout}{r.stderr}")
    return r


def generate_quiet(cfg: Config, outdir: Path, precision: str) -> Path:
    """``generate`` without the float build's PrecisionWarning (callers check float_ok)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        generate(cfg, Path(outdir), precision=precision)
    return Path(outdir)


# ---- golden vectors and the aarch64 driver --------------------------------------------------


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


def write_inputs(path: Path, goldens: dict[str, Golden]) -> Path:
    """The driver's input: one line per instance, ``name x... w... ud...`` (%.17g),
    the controllers interleaved in order (each keeps its own warm start)."""
    lines = []
    n = max(g.n for g in goldens.values())
    for k in range(n):
        for g in goldens.values():
            if k < g.n:
                vals = np.concatenate([g.x[k], g.w[k], g.ud[k]])
                lines.append(g.name + " " + " ".join(f"{v:.17g}" for v in vals))
    Path(path).write_text("\n".join(lines) + "\n")
    return Path(path)


_DRIVER_HEAD = r"""/* mpcgen cross-target test driver: reads instances, prints the controllers' outputs. */
#include <stdio.h>
#include <string.h>
%(includes)s

static int read_reals(FILE *in, mpcgen_real *v, int n)
{
    int i;
    for (i = 0; i < n; ++i) {
        double d;
        if (fscanf(in, "%%lf", &d) != 1) {
            return -1;
        }
        v[i] = (mpcgen_real)d;
    }
    return 0;
}

static void print_reals(const mpcgen_real *v, int n)
{
    int i;
    for (i = 0; i < n; ++i) {
        printf(" %%.17g", (double)v[i]);
    }
}
"""

_DRIVER_CTL = r"""
static %(p)s_workspace %(p)s_ws;

/* "name x w ud" -> "name st_explicit u... st_qp iterations z..." */
static int run_%(p)s(FILE *in)
{
    mpcgen_real x[%(P)s_NX], w[%(P)s_N * %(P)s_NY], ud[%(P)s_NU], ue[%(P)s_NU], uq[%(P)s_NU];
    int se, sq;
    if (read_reals(in, x, %(P)s_NX) || read_reals(in, w, %(P)s_N * %(P)s_NY)
        || read_reals(in, ud, %(P)s_NU)) {
        return -1;
    }
    se = %(p)s_explicit(x, w, ud, ue);
    sq = %(p)s_qp(&%(p)s_ws, x, w, ud, uq);
    printf("%(p)s %%d", se);
    print_reals(ue, %(P)s_NU);
    printf(" %%d %%d", sq, %(p)s_ws.iterations);
    print_reals(uq, %(P)s_NU);
    print_reals(%(p)s_ws.z, %(P)s_NZ);
    printf("\n");
    return 0;
}
"""

_DRIVER_MAIN = r"""
int main(int argc, char **argv)
{
    char name[64];
    FILE *in = argc > 1 ? fopen(argv[1], "r") : stdin;
    if (in == NULL) {
        fprintf(stderr, "cannot open %%s\n", argv[1]);
        return 2;
    }
%(inits)s
    while (fscanf(in, "%%63s", name) == 1) {
        int rc = -1;
%(dispatch)s
        if (rc != 0) {
            fprintf(stderr, "bad record for controller %%s\n", name);
            return 3;
        }
    }
    return 0;
}
"""


def driver_source(names) -> str:
    """The test driver's C for the controllers ``names`` (headers included by name)."""
    names = list(names)
    parts = [_DRIVER_HEAD % {"includes": "\n".join(f'#include "{n}.h"' for n in names)}]
    for n in names:
        parts.append(_DRIVER_CTL % {"p": n, "P": n.upper()})
    inits = "\n".join(f"    {n}_init(&{n}_ws);" for n in names)
    dispatch = "\n".join(
        f'        {"if" if i == 0 else "else if"} (strcmp(name, "{n}") == 0) {{\n'
        f"            rc = run_{n}(in);\n        }}" for i, n in enumerate(names))
    parts.append(_DRIVER_MAIN % {"inits": inits, "dispatch": dispatch})
    return "".join(parts)


def build_driver(src_dir: Path, work_dir: Path, cc: str = "aarch64-linux-gnu-gcc",
                 cflags=AARCH64_CFLAGS, exe_name: str = "driver") -> tuple[Path, str]:
    """Compile every ``*.c`` of ``src_dir`` and the driver into ``work_dir/exe_name``.

    Returns the executable and the compiler's diagnostics (empty when warning-free)."""
    src_dir, work_dir = Path(src_dir).resolve(), Path(work_dir).resolve()
    work_dir.mkdir(parents=True, exist_ok=True)
    drv = work_dir / f"{exe_name}_main.c"
    drv.write_text(driver_source(controllers_in(src_dir)))
    exe = work_dir / exe_name
    r = _run([cc, *cflags, "-I", src_dir, drv, *c_sources(src_dir), "-lm", "-o", exe])
    return exe, r.stderr


@dataclass
class Outputs:
    st_explicit: np.ndarray
    u_explicit: np.ndarray
    st_qp: np.ndarray
    iterations: np.ndarray
    u_qp: np.ndarray
    z_qp: np.ndarray


def parse_outputs(text: str, sizes: dict[str, dict]) -> dict[str, Outputs]:
    """The golden-vector driver's output lines, split per controller."""
    rows: dict[str, list] = {n: [] for n in sizes}
    for line in text.splitlines():
        tok = line.split()
        if tok:
            rows[tok[0]].append(tok[1:])
    out = {}
    for n, rs in rows.items():
        nu, nz = sizes[n]["nu"], sizes[n]["nz"]
        a = np.array(rs, dtype=float).reshape(len(rs), 1 + nu + 2 + nu + nz)
        out[n] = Outputs(a[:, 0].astype(int), a[:, 1:1 + nu], a[:, 1 + nu].astype(int),
                         a[:, 2 + nu].astype(int), a[:, 3 + nu:3 + 2 * nu], a[:, 3 + 2 * nu:])
    return out


def run_driver(exe: Path, inputs: Path, emulator: str | None = "qemu-aarch64",
               timeout: float = 120) -> str:
    """Run the golden-vector driver ``exe`` on ``inputs`` (under ``emulator`` when given);
    returns its standard output."""
    cmd = ([emulator] if emulator else []) + [exe, inputs]
    return _run(cmd, timeout=timeout).stdout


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
    miss = missing_tools(AARCH64_TOOLS)
    if miss:
        raise TargetError("missing " + ", ".join(miss))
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


# ---- Cortex-M4: sizes and stack -------------------------------------------------------------


@dataclass
class ObjectSizes:
    text: int = 0
    rodata: int = 0
    data: int = 0
    bss: int = 0


@dataclass
class ControllerSize:
    name: str
    sizes: ObjectSizes
    workspace: int  # sizeof(NAME_workspace), bytes
    stack: dict[str, int]  # entry point -> worst stack bytes along the deepest call chain
    chains: dict[str, list[tuple[str, int | None]]]  # entry -> [(function, frame)], None: library
    external: list[str]  # library functions called (not counted in the stack)


@dataclass
class CortexM4Report:
    config: str
    compiler: str
    flags: tuple[str, ...]
    controllers: dict[str, ControllerSize]
    other_objects: dict[str, ObjectSizes] = field(default_factory=dict)  # shared files
    diagnostics: str = ""  # compiler warnings (empty when warning-free)


def section_sizes(obj: Path, size_tool: str = "arm-none-eabi-size") -> ObjectSizes:
    """Sizes of an object's sections, grouped: .text*, .rodata*, .data*, .bss* (SysV format)."""
    s = ObjectSizes()
    for line in _run([size_tool, "-A", obj]).stdout.splitlines():
        m = re.match(r"^(\.\S+)\s+(\d+)\s+\d+\s*$", line)
        if not m:
            continue
        sec, n = m.group(1), int(m.group(2))
        for attr in ("text", "rodata", "data", "bss"):
            if sec == f".{attr}" or sec.startswith(f".{attr}."):
                setattr(s, attr, getattr(s, attr) + n)
    return s


def parse_su(text: str) -> dict[str, tuple[int, str]]:
    """``file:line:col:function  bytes  qualifier`` lines of a .su file ->
    {"file:line:col:function": (bytes, qualifier)} (clones of one function share a location)."""
    out = {}
    for line in text.splitlines():
        m = re.match(r"^(.*):(\d+):(\d+):(\S+)\s+(\d+)\s+(\S+)", line)
        if m:
            out[f"{m.group(1)}:{m.group(2)}:{m.group(3)}:{m.group(4)}"] = (int(m.group(5)), m.group(6))
    return out


def parse_callgraph(text: str) -> tuple[dict[str, dict], list[tuple[str, str]]]:
    """Nodes and edges of a ``-fcallgraph-info`` (.ci, VCG) file. A node is
    {"name", "loc" (file:line:col or None), "bytes" (or None for an external)}."""
    nodes, edges = {}, []
    for m in re.finditer(r'node:\s*\{\s*title:\s*"([^"]*)"\s*label:\s*"([^"]*)"', text):
        label = m.group(2).split("\\n")
        loc = label[1] if len(label) > 1 and re.match(r".*:\d+:\d+$", label[1]) else None
        b = re.match(r"(\d+) bytes", label[2]) if len(label) > 2 else None
        nodes[m.group(1)] = {"name": label[0], "loc": loc, "bytes": int(b.group(1)) if b else None}
    for m in re.finditer(r'edge:\s*\{\s*sourcename:\s*"([^"]*)"\s*targetname:\s*"([^"]*)"', text):
        edges.append((m.group(1), m.group(2)))
    return nodes, edges


def worst_stack(entry: str, frames: dict[str, int], calls: dict[str, set]) -> tuple[int, list[str]]:
    """Frames summed along the deepest call chain from ``entry``; nodes without a frame
    (library functions) count 0. Raises on recursion."""
    memo: dict[str, tuple[int, list[str]]] = {}

    def visit(f: str, path: tuple) -> tuple[int, list[str]]:
        if f in path:
            raise TargetError(f"recursion through {f}: {' -> '.join(path + (f,))}")
        if f not in memo:
            best = (0, [])
            for c in sorted(calls.get(f, ())):
                r = visit(c, path + (f,))
                if r[0] > best[0] or not best[1]:
                    best = r
            memo[f] = (frames.get(f, 0) + best[0], [f] + best[1])
        return memo[f]

    return visit(entry, ())


def _workspace_sizes(src_dir: Path, work: Path, names, cc: str, nm: str, flags) -> dict[str, int]:
    probe = work / "workspace_sizes.c"
    probe.write_text("".join(f'#include "{n}.h"\n' for n in names)
                     + "".join(f"char {n}_workspace_bytes[sizeof({n}_workspace)];\n" for n in names))
    obj = work / "workspace_sizes.o"
    base = [f for f in flags if not f.startswith(("-fstack-usage", "-fcallgraph-info"))]
    _run([cc, *base, "-I", src_dir, "-c", probe, "-o", obj])
    sizes = {}
    for line in _run([nm, "-S", obj]).stdout.splitlines():
        tok = line.split()
        if len(tok) == 4 and tok[3].endswith("_workspace_bytes"):
            sizes[tok[3][: -len("_workspace_bytes")]] = int(tok[1], 16)
    return sizes


def cortex_m4_build(src_dir: Path, work_dir: Path, flags=CORTEX_M4_CFLAGS,
                    cc: str = "arm-none-eabi-gcc") -> CortexM4Report:
    """Compile every ``*.c`` of ``src_dir`` for the Cortex-M4 (objects, .su and .ci files in
    ``work_dir``) and measure it. Raises :class:`TargetError` when a tool is missing."""
    miss = missing_tools(CORTEX_M4_TOOLS if cc == "arm-none-eabi-gcc" else (cc,))
    if miss:
        raise TargetError("missing " + ", ".join(miss))
    src_dir, work = Path(src_dir).resolve(), Path(work_dir).resolve()
    work.mkdir(parents=True, exist_ok=True)
    for stale in list(work.glob("*.o")) + list(work.glob("*.su")) + list(work.glob("*.ci")):
        stale.unlink()
    manifest = json.loads((src_dir / "manifest.json").read_text())
    names = list(manifest["controllers"])
    size_tool, nm = cc.replace("gcc", "size"), cc.replace("gcc", "nm")
    diag = []
    objs = {}
    for c in c_sources(src_dir):
        obj = work / f"{c.stem}.o"
        r = _run([cc, *flags, "-I", src_dir, "-c", c, "-o", obj], cwd=work)
        if r.stderr.strip():
            diag.append(r.stderr)
        objs[c.stem] = obj
    frames: dict[str, int] = {}
    calls: dict[str, set] = {}
    external: dict[str, str] = {}
    dynamic = []
    for stem, obj in objs.items():
        su = parse_su(obj.with_suffix(".su").read_text())
        nodes, edges = parse_callgraph(obj.with_suffix(".ci").read_text())
        for title, nd in nodes.items():
            key = f"{nd['loc']}:{nd['name']}"
            if nd["loc"] is not None and key in su:
                frames[title], qual = su[key]
                if qual != "static":
                    dynamic.append(f"{nd['name']} ({qual})")
            elif nd["bytes"] is not None:  # defined here, but no .su line: the graph's figure
                frames[title] = nd["bytes"]
            elif title not in frames:
                external[title] = nd["name"]
        for a, b in edges:
            calls.setdefault(a, set()).add(b)
    for t in list(external):  # defined in another object after all
        if t in frames:
            del external[t]
    ws = _workspace_sizes(src_dir, work, names, cc, nm, flags)
    report = CortexM4Report(manifest["config"], _run([cc, "--version"]).stdout.splitlines()[0],
                            tuple(flags), {}, diagnostics="".join(diag))
    if dynamic:
        report.diagnostics += "frames not statically bounded: " + ", ".join(dynamic) + "\n"
    for n in names:
        stack, chains, ext = {}, {}, set()
        for e in ENTRY_POINTS:
            fn = f"{n}_{e}"
            if fn not in frames:
                raise TargetError(f"entry point {fn} not found in the .su files")
            stack[e], chain = worst_stack(fn, frames, calls)
            chains[e] = [(external.get(f, f.rsplit(":", 1)[-1]).replace("__builtin_", ""),
                          frames.get(f)) for f in chain]
            seen, todo = set(), [fn]
            while todo:
                f = todo.pop()
                if f in seen:
                    continue
                seen.add(f)
                if f in external:
                    ext.add(external[f].replace("__builtin_", ""))
                todo.extend(calls.get(f, ()))
        sizes = section_sizes(objs[n], size_tool) if n in objs else ObjectSizes()
        report.controllers[n] = ControllerSize(n, sizes, ws.get(n, 0), stack, chains, sorted(ext))
    for stem, obj in objs.items():
        if stem not in names:
            report.other_objects[f"{stem}.c"] = section_sizes(obj, size_tool)
    return report


def cortex_m4_report(cfg: Config, work_dir: Path) -> CortexM4Report:
    """Generate the float build of ``cfg`` under ``work_dir/src`` and measure it."""
    src = generate_quiet(cfg, Path(work_dir) / "src", "float")
    return cortex_m4_build(src, Path(work_dir) / "obj")


def format_table(rep: CortexM4Report, markdown: bool = True) -> str:
    """The size and stack table (bytes)."""
    head = ["controller", "text", "rodata", "data", "bss", "workspace"] + \
        [f"stack {e}" for e in ENTRY_POINTS]
    rows = []
    for c in rep.controllers.values():
        s = c.sizes
        rows.append([c.name, s.text, s.rodata, s.data, s.bss, c.workspace]
                    + [c.stack[e] for e in ENTRY_POINTS])
    for f, s in rep.other_objects.items():
        rows.append([f"({f}, shared)", s.text, s.rodata, s.data, s.bss, "", "", "", "", ""])
    objs = [c.sizes for c in rep.controllers.values()] + list(rep.other_objects.values())
    rows.append(["total", *(sum(getattr(s, a) for s in objs) for a in ("text", "rodata", "data", "bss")),
                 sum(c.workspace for c in rep.controllers.values()), "", "", "", ""])
    rows = [[str(v) for v in r] for r in rows]
    ext = sorted({e for c in rep.controllers.values() for e in c.external})
    notes = [
        f"Cortex-M4 float build of config \"{rep.config}\", compile-only: {rep.compiler}, "
        f"`{' '.join(f for f in rep.flags if not f.startswith('-W') and f != '-std=c99')}`.",
        "Bytes. text, rodata, data, bss: sections of the controller's object; workspace: "
        "sizeof(NAME_workspace), RAM the caller provides; stack: the .su frames summed along "
        "the deepest call chain of each entry point NAME_init/_explicit/_qp/_solve "
        "(no recursion).",
    ]
    if ext:
        notes.append("Not counted in the stack: the library functions called, "
                     + ", ".join(f"`{e}`" for e in ext) + ".")
    notes.append("Deepest chains (frame bytes):")
    for c in rep.controllers.values():
        for e in ("explicit", "qp"):
            chain = " -> ".join(f"{f} ({b})" if b is not None else f"{f} (library)"
                                for f, b in c.chains[e])
            notes.append(f"{'- ' if markdown else '  '}{c.name}_{e}: {chain}")
    if markdown:
        lines = ["| " + " | ".join(head) + " |",
                 "|" + "|".join(["---"] + ["---:"] * (len(head) - 1)) + "|"]
        lines += ["| " + " | ".join(r) + " |" for r in rows]
        return "\n".join(lines) + "\n\n" + "\n".join(notes) + "\n"
    w = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(head)]
    fmt = lambda r: "  ".join(v.ljust(w[0]) if i == 0 else v.rjust(w[i]) for i, v in enumerate(r))
    return "\n".join([fmt(head)] + [fmt(r) for r in rows]) + "\n\n" + "\n".join(notes) + "\n"


def report_command(cfg: Config, build_dir: Path) -> int:
    """``mpcgen build --report``: print the Cortex-M4 table and write it as markdown to
    ``build_dir/cortex-m4/report.md``. Returns an exit status."""
    work = Path(build_dir) / "cortex-m4"
    try:
        rep = cortex_m4_report(cfg, work)
    except TargetError as e:
        print(f"mpcgen: error: Cortex-M4 report: {e}", file=sys.stderr)
        return 1
    if rep.diagnostics:
        print(f"mpcgen: warning: arm-none-eabi-gcc:\n{rep.diagnostics}", file=sys.stderr)
    print()
    print(format_table(rep, markdown=False), end="")
    md = work / "report.md"
    md.write_text(format_table(rep, markdown=True))
    print(f"wrote {md}")
    return 0


README_BEGIN = "<!-- mpcgen-cortex-m4-report:begin (python -m mpcgen.targets --readme docs/targets.md) -->"
README_END = "<!-- mpcgen-cortex-m4-report:end -->"


def update_readme(readme: Path, table_md: str) -> bool:
    """Replace the text between README_BEGIN and README_END (both kept) with ``table_md``.
    Returns False when the markers are missing."""
    text = Path(readme).read_text()
    i, j = text.find(README_BEGIN), text.find(README_END)
    if i < 0 or j < i:
        return False
    Path(readme).write_text(text[: i + len(README_BEGIN)] + "\n" + table_md + text[j:])
    return True


def main(argv=None) -> int:
    """``python -m mpcgen.targets``: print (or write into a Markdown page) the Cortex-M4 table."""
    p = argparse.ArgumentParser(prog="python -m mpcgen.targets",
                                description="Cortex-M4 size/stack table of a config; with "
                                "--readme PAGE, write it between the page's report markers (docs/targets.md).")
    p.add_argument("config", nargs="?", default="config.toml")
    p.add_argument("--build-dir", default=None, help="default build/<config name>")
    p.add_argument("--readme", help="Markdown page to update between its markers (docs/targets.md)")
    a = p.parse_args(argv)
    cfg = load(a.config)
    build = Path(a.build_dir) if a.build_dir else Path("build") / cfg.name
    rc = report_command(cfg, build)
    if rc == 0 and a.readme:
        table = (build / "cortex-m4" / "report.md").read_text()
        if not update_readme(Path(a.readme), table):
            print(f"mpcgen: error: {a.readme} has no line {README_BEGIN!r} ... {README_END!r}",
                  file=sys.stderr)
            return 1
        print(f"updated {a.readme}")
    return rc


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
