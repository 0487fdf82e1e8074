"""Compile generated C sources into a cffi extension module and load it.

The extension is built from exactly the files ``mpcgen.codegen`` wrote, in a build
directory of the caller's choosing (never the working directory), and is loaded by file
path, without touching ``sys.path``.

The build directory is a cache that survives interruptions and concurrent builds: each
build compiles in a private temporary directory and moves the finished shared object into
place with one ``os.replace``, then writes a stamp (the object's sha256) beside it; a cached
object is reused only when its stamp matches. Builds of one module into one directory are
serialised by an advisory file lock (``fcntl.flock``).
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import importlib.machinery
import importlib.util
import json
import os
import re
import shlex
import shutil
import subprocess
import sys
import sysconfig
import tempfile
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType

import cffi
from cffi import VerificationError

# The extension also compiles cffi's own glue, which is not -Wpedantic clean; the strict
# flags of STRICT_CFLAGS are checked on the generated sources alone (tests/test_c_quality.py).
DEFAULT_CFLAGS = ("-O2", "-std=c99")
STRICT_CFLAGS = ("-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Werror", "-Wvla")

_PROTOS = """
void {p}_init({p}_workspace *ws);
int {p}_explicit(const mpcgen_real *x, const mpcgen_real *w, const mpcgen_real *ud, mpcgen_real *u);
int {p}_qp({p}_workspace *ws, const mpcgen_real *x, const mpcgen_real *w, const mpcgen_real *ud, mpcgen_real *u);
int {p}_solve({p}_workspace *ws, const mpcgen_real *x, const mpcgen_real *w, const mpcgen_real *ud, mpcgen_real *u);
"""

_SETTER = "int {p}_set_{what}({p}_workspace *ws, const mpcgen_real *lo, const mpcgen_real *hi);\n"
_SET_U_PREV = "int {p}_set_u_prev({p}_workspace *ws, const mpcgen_real *u_prev);\n"

_FIELDS = """typedef struct {{
    signed char active[{nact}];
    mpcgen_real z[{nz}];
    int iterations;
    int max_iter;
    int warm_start;
    mpcgen_real u_min[{nu}];
    mpcgen_real u_max[{nu}];
    mpcgen_real u_safe[{nu}];{general}
    ...;
}} {p}_workspace;
"""
_GENERAL_FIELDS = """
    mpcgen_real u_prev[{nu}];
    mpcgen_real lo0[{nact}];
    mpcgen_real hi0[{nact}];"""


_OBS = """typedef struct {{
    mpcgen_real x[{ns}];
    mpcgen_real xd[{ns}];
    mpcgen_real P[{ns2}];
    mpcgen_real ystd[{ny}];
    int gated;
    int steady;
    int lost;
    ...;
}} {p}_observer;
int {p}_observer_init({p}_observer *o, const mpcgen_real *x0);
int {p}_observer_update({p}_observer *o, const mpcgen_real *y, int fresh, const mpcgen_real *u);
void {p}_observer_mpc_input(const {p}_observer *o, const mpcgen_real *u_ref, mpcgen_real *x, mpcgen_real *ud);
int {p}_observer_healthy(const {p}_observer *o);
int {p}_observer_set_delay({p}_observer *o, int steps);
"""


_FLIGHT = """typedef struct {{
    mpcgen_real position[3]; mpcgen_real yaw; long frame; mpcgen_real velocity[3];
    mpcgen_real attitude[2]; mpcgen_real rates[3]; mpcgen_real specific_force[3];
    mpcgen_real voltage;
}} {p}_flight_measurements;
typedef struct {{
    mpcgen_real position_now[3]; mpcgen_real altitude_z[{n_alt}];
    mpcgen_real xy_position[{n_xy2}]; mpcgen_real altitude_ahead[9]; mpcgen_real xy_ahead[9];
    int derivatives;
}} {p}_flight_reference;
typedef struct {{
    mpcgen_real U[4]; mpcgen_real thrust[4]; mpcgen_real pwm[4]; int status[6]; int ran;
    int mode; int healthy; int latency;
}} {p}_flight_output;
typedef struct {{
    {alt}_workspace alt; {pos}_workspace pos; {att}_workspace att;
    long release[6]; int misses[6]; int dropped[6]; int holds; int lat_lag; mpcgen_real U1;
    int skip[3]; int policy;
    {p}_flight_output out;
    ...;
}} {p}_flight_workspace;
void {p}_flight_reset({p}_flight_workspace *ws, const {p}_flight_measurements *m, long first_tick);
int {p}_flight_due(const {p}_flight_workspace *ws, long tick);
long {p}_flight_next_tick(const {p}_flight_workspace *ws);
int {p}_flight_step({p}_flight_workspace *ws, long tick, const {p}_flight_measurements *m,
                    const {p}_flight_reference *ref, {p}_flight_output *out);
"""


_STEP = """int {p}_step({p}_workspace *ws, {p}_observer *obs, const mpcgen_real *y, int fresh,
    const mpcgen_real *u_applied, const mpcgen_real *w, const mpcgen_real *u_ref, mpcgen_real *u,
    int *observer_status);
"""


class ToolchainError(RuntimeError):
    """The C compiler is missing or fails: one line naming it and how to get one (exit 2)."""


def run_tool(cmd, *, error: type[Exception] = ToolchainError, cwd: Path | None = None,
             env: dict | None = None, timeout: float | None = None,
             tail: int | None = None) -> subprocess.CompletedProcess:
    """Run an external tool (its arguments as text) and return the finished process.

    A missing program, a timeout or a non-zero exit status raises ``error`` quoting the
    command and its output: all of it, or with ``tail`` its last ``tail`` error lines (the
    lines naming an error, else the last lines) joined on one line."""
    try:
        p = subprocess.run([str(c) for c in cmd], cwd=cwd, env=env, capture_output=True, text=True,
                           timeout=timeout)
    except (OSError, subprocess.TimeoutExpired) as e:
        raise error(f"{Path(str(cmd[0])).name}: {e}") from e
    if p.returncode == 0:
        return p
    if tail is None:
        raise error(f"{' '.join(map(str, cmd))} failed ({p.returncode}):\n{p.stdout}{p.stderr}")
    lines = [ln for ln in (p.stderr or p.stdout).strip().splitlines()
             if ln.strip() and not ln.startswith("WARNING")]
    errors = [ln for ln in lines if "error" in ln.lower()]
    raise error(f"`{' '.join(map(str, cmd[:3]))} ...` failed ({p.returncode}): "
                + " | ".join((errors or lines)[-tail:]))


@dataclass
class ObjectSizes:
    """Bytes of an object's sections, grouped as ``size`` (Berkeley format) groups them:
    ``.text*``; ``.rodata*``; ``.data*`` with ``.data.rel.ro*`` (constant tables of pointers
    in a position-independent build: the loader writes them, so they take RAM, and Berkeley
    ``size`` counts them as data); ``.bss*`` with ``COMMON``."""

    text: int = 0
    rodata: int = 0
    data: int = 0
    bss: int = 0


def section_sizes(obj: Path, size_tool: str = "size", error: type[Exception] = ToolchainError) -> ObjectSizes:
    """The section sizes of an object file, from ``size -A`` (SysV format) of ``size_tool``."""
    s = ObjectSizes()
    for line in run_tool([size_tool, "-A", "-d", obj], error=error).stdout.splitlines():
        m = re.match(r"^(\.\S+|COMMON)\s+(\d+)\s+\d+\s*$", line)
        if not m:
            continue
        sec, n = m.group(1), int(m.group(2))
        group = "bss" if sec == "COMMON" else next(
            (g for g in ("text", "rodata", "data", "bss") if sec == f".{g}" or sec.startswith(f".{g}.")), None)
        if group:
            setattr(s, group, getattr(s, group) + n)
    return s


GET_COMPILER = "install gcc (Debian: apt-get install gcc) or set CC to a working C compiler"


def c_compiler() -> list[str]:
    """The compiler command the extension is built with: ``$CC``, else Python's own (sysconfig)."""
    cmd = shlex.split(os.environ.get("CC") or sysconfig.get_config_var("CC") or "cc")
    return cmd or ["cc"]


def require_compiler() -> str:
    """The compiler's program, found on PATH; else a :class:`ToolchainError`."""
    cmd = c_compiler()
    if shutil.which(cmd[0]) is None:
        how = f"CC={os.environ['CC']}" if os.environ.get("CC") else f"{cmd[0]} (Python's default compiler)"
        raise ToolchainError(f"no C compiler: {how} is not on PATH; {GET_COMPILER}")
    return cmd[0]


def probe_compiler() -> None:
    """Compile a one-line C file with the extension's compiler: a missing or broken compiler
    (or a full temporary disk) is a :class:`ToolchainError` before any work is dispatched."""
    cc = require_compiler()
    with tempfile.TemporaryDirectory(prefix="mpcgen-cc-") as tmp:
        src = Path(tmp) / "probe.c"
        try:
            src.write_text("int mpcgen_probe(void) { return 0; }\n")
            r = subprocess.run([*c_compiler(), "-c", str(src), "-o", str(Path(tmp) / "probe.o")],
                               capture_output=True, text=True, timeout=120)
        except (OSError, subprocess.TimeoutExpired) as e:
            raise _compile_failure(cc, "", e, "a one-line C file") from None
        if r.returncode != 0:
            raise _compile_failure(cc, r.stdout + r.stderr, RuntimeError(f"exit status {r.returncode}"),
                                   "a one-line C file")


@contextlib.contextmanager
def _compiler_output():
    """Send what the compiler writes to file descriptors 1 and 2 (distutils lets it through)
    to a temporary file; yields a function that returns that text."""
    saved = [os.dup(1), os.dup(2)]
    with tempfile.TemporaryFile(mode="w+b") as f:
        text = []
        try:
            for fd in (1, 2):
                os.dup2(f.fileno(), fd)
            yield lambda: "".join(text)
        finally:
            for fd, s in zip((1, 2), saved):
                os.dup2(s, fd)
                os.close(s)
            f.seek(0)
            text.append(f.read().decode(errors="replace"))


def _compile_failure(cc: str, output: str, e: Exception, what: str = "the generated sources") -> ToolchainError:
    """One line for a compiler that ran and failed: its first error line, else the exception."""
    lines = [ln.strip() for ln in output.splitlines() if ln.strip()]
    errors = [ln for ln in lines if "error" in ln.lower() or "no space" in ln.lower()]
    why = (errors or lines or [str(e)])[0][:300]
    if "no space left" in (output + str(e)).lower():
        return ToolchainError(f"the C compiler {cc} could not write its output: no space left on "
                              f"the device ({why}); free some space or give another --build-dir")
    return ToolchainError(f"the C compiler {cc} failed on {what}: {why}; {GET_COMPILER}")


def controllers_in(src_dir: Path) -> dict[str, dict]:
    """Controller sizes recorded in ``src_dir/manifest.json``."""
    return json.loads((src_dir / "manifest.json").read_text())["controllers"]


def build_extension(
    src_dir: Path, build_dir: Path, cflags: tuple[str, ...] = DEFAULT_CFLAGS,
    extra_sources: tuple[Path, ...] = (), quiet: bool = True,
) -> Path:
    """Compile the controllers in ``src_dir`` (as listed by its manifest) into one cffi
    module under ``build_dir``; returns the path of the shared object. The module name
    carries a hash of the sources and flags, so a rebuild with other content gets a new
    name and both can be loaded in one process."""
    src_dir, build_dir = Path(src_dir).resolve(), Path(build_dir).resolve()
    manifest = json.loads((src_dir / "manifest.json").read_text())
    ctl = manifest["controllers"]
    real = "double" if manifest["precision"] == "double" else "float"
    sources = [src_dir / f for f in sorted(manifest["files"]) if f.endswith(".c")]
    sources += [Path(p).resolve() for p in extra_sources]
    h = hashlib.sha256()
    for f in sources + [src_dir / f for f in sorted(manifest["files"]) if f.endswith(".h")]:
        h.update(f.name.encode() + f.read_bytes())
    h.update(" ".join(cflags).encode())
    modname = f"_mpcgen_{manifest['config']}_{h.hexdigest()[:12]}"
    build_dir.mkdir(parents=True, exist_ok=True)
    with _locked(build_dir / f"{modname}.lock"):
        cached = _cached(build_dir, modname)
        if cached is not None:
            return cached
        ffi = cffi.FFI()
        cdef = [f"typedef {real} mpcgen_real;"]
        for n, s in ctl.items():
            nact = s.get("nact", s["nz"])
            general = _GENERAL_FIELDS.format(nu=s["nu"], nact=nact) \
                if "u_prev" in s.get("setters", ()) else ""
            cdef.append(_FIELDS.format(p=n, nz=s["nz"], nact=nact, nu=s["nu"], general=general))
            cdef.append(_PROTOS.format(p=n))
            for what in s.get("setters", ()):
                cdef.append(_SET_U_PREV.format(p=n) if what == "u_prev"
                            else _SETTER.format(p=n, what=what))
            for m in ("NX", "NU", "NY", "N", "NZ", "NP", "MAX_ITER"):
                cdef.append(f"#define {n.upper()}_{m} ...")
            if "observer" in s:
                o = s["observer"]
                cdef.append(_OBS.format(p=n, ns=o["ns"], ns2=o["ns"] ** 2, ny=s["ny"]))
            if s.get("step"):
                cdef.append(_STEP.format(p=n))
        fl = manifest.get("flight")
        if fl is not None:
            cdef.append(_FLIGHT.format(p=manifest["config"], n_alt=ctl[fl["alt"]]["N"],
                                       n_xy2=2 * ctl[fl["pos"]]["N"], alt=fl["alt"],
                                       pos=fl["pos"], att=fl["att"]))
        ffi.cdef("\n".join(cdef))
        includes = [f"{n}.h" for n in ctl] + [f"{n}_observer.h" for n, s in ctl.items() if "observer" in s]
        includes += [f"{n}_step.h" for n, s in ctl.items() if s.get("step")]
        if fl is not None:
            includes.append(f"{manifest['config']}_flight.h")
        ffi.set_source(
            modname, "\n".join(f'#include "{h}"' for h in includes),
            sources=[str(s) for s in sources], include_dirs=[str(src_dir)],
            extra_compile_args=list(cflags), libraries=["m"],
        )
        cc = require_compiler()
        tmp = Path(tempfile.mkdtemp(prefix=f".{modname}-", dir=build_dir))
        try:
            with _compiler_output() as output:
                try:
                    built = Path(ffi.compile(tmpdir=str(tmp), verbose=not quiet))
                except (VerificationError, OSError) as e:
                    failure = e
                else:
                    failure = None
            if failure is not None:
                if not quiet:
                    print(output(), file=sys.stderr)
                raise _compile_failure(cc, output(), failure) from None
            so = build_dir / built.name
            os.replace(built, so)
            _write_atomic(build_dir / f"{modname}.stamp", _sha256(so))
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
        return so


@contextlib.contextmanager
def _locked(path: Path):
    """Hold an exclusive advisory lock on ``path`` (created if missing)."""
    with open(path, "a+b") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _write_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def _cached(build_dir: Path, modname: str) -> Path | None:
    """The cached shared object of ``modname``, if one is complete: its stamp (written only
    after the object was moved into place) matches its content. Anything else (an object
    left by an interrupted or older build, a truncated file) is removed."""
    stamp = build_dir / f"{modname}.stamp"
    want = stamp.read_text().strip() if stamp.is_file() else None
    found = None
    for so in sorted(build_dir.glob(f"{modname}.*so")):
        if found is None and want is not None and so.stat().st_size > 0 and _sha256(so) == want:
            found = so
        else:
            so.unlink(missing_ok=True)
    return found


def load_extension(so_path: Path) -> ModuleType:
    """Import a compiled cffi module from its file path."""
    so_path = Path(so_path)
    name = re.sub(r"\..*$", "", so_path.name)
    loader = importlib.machinery.ExtensionFileLoader(name, str(so_path))
    spec = importlib.util.spec_from_file_location(name, str(so_path), loader=loader)
    mod = importlib.util.module_from_spec(spec)
    loader.exec_module(mod)
    return mod
