"""The SIL plant compiled: CasADi's own C of the plant's RK4 step, called through cffi.

:func:`firmware_sim.world.plant.parametric` builds the plant's RK4 step ``quad_rk4(x, u, p)`` and its
sensed quantities ``quad_sense(x, fext, p)`` (specific force, battery current and voltage) as
CasADi ``Function`` objects, the plant's numbers and step in the parameter vector ``p``
(:func:`~firmware_sim.world.plant.param_vector`), so one compiled module serves every vehicle.
:func:`compiled_plant` hands both to CasADi's code generator (``CodeGenerator``) and wraps them
in two C entry points:

- ``plant_run(x0, pwm, fext, n, p, X)``: ``n`` RK4 steps from ``x0`` with the PWM held and the
  external force ``fext[k]`` (n, 3) of each step; ``X`` (n, NX) receives the state after each;
- ``plant_sense(x, fext, p, out)``: ``out = [specific force (3); current; voltage]`` at ``x``.

The C evaluates the same instruction sequence as CasADi's virtual machine (it is generated from
it), compiled with ``-ffp-contract=off`` so that no multiply-add is fused: its states equal the
CasADi function's to rounding (bit for bit on x86-64 with glibc; ``tests/test_plant_c.py``
compares them, and with the plant whose numbers are folded in as constants, ``rk4_step``).

Cache: the module is named by a SHA-256 of its C source and compiler flags and kept in
``build_dir`` (default ``$MPCGEN_PLANT_DIR``, else ``<tempdir>/mpcgen-plant-<uid>``); builds
take an exclusive lock on the name and move a complete object into place, so concurrent
processes (pytest-xdist workers) share one build. Within a process the loaded module is reused
(:func:`compiled_plant` is cheap after the first call).
"""

from __future__ import annotations

import functools
import hashlib
import os
import shutil
import tempfile
import threading
from pathlib import Path

import casadi as ca
import cffi
import numpy as np
from cffi import VerificationError

from mpcgen import build as mb

CFLAGS = ("-O2", "-std=c99", "-ffp-contract=off")

_CDEF = """
int plant_run(const double *x0, const double *pwm, const double *fext, int n, const double *p,
              double *X);
int plant_sense(const double *x, const double *fext, const double *p, double *out);
"""

_WRAPPER = """
/* The SIL plant's entry points around CasADi's generated quad_rk4 and quad_sense. */
#define PLANT_NX {nx}
#define PLANT_NU {nu}
#define PLANT_SZ_W {sz_w}

/* n RK4 steps from x0: pwm (4) held, fext (n, 3) per step, the plant's numbers p;
   X (n, NX) the state after each. */
int plant_run(const double *x0, const double *pwm, const double *fext, int n, const double *p,
              double *X)
{{
    casadi_real w[PLANT_SZ_W];
    casadi_real u[PLANT_NU];
    const casadi_real *arg[3];
    casadi_real *res[1];
    casadi_int iw[1];
    const double *x = x0;
    int i, k;
    for (i = 0; i < 4; ++i) u[i] = pwm[i];
    for (k = 0; k < n; ++k) {{
        for (i = 0; i < 3; ++i) u[4 + i] = fext[3 * k + i];
        arg[0] = x;
        arg[1] = u;
        arg[2] = p;
        res[0] = X + PLANT_NX * k;
        if (quad_rk4(arg, res, iw, w, 0) != 0) return -1;
        x = X + PLANT_NX * k;
    }}
    return 0;
}}

/* out = [specific force (3, body frame); battery current; terminal voltage] at x. */
int plant_sense(const double *x, const double *fext, const double *p, double *out)
{{
    casadi_real w[PLANT_SZ_W];
    const casadi_real *arg[3];
    casadi_real *res[1];
    casadi_int iw[1];
    arg[0] = x;
    arg[1] = fext;
    arg[2] = p;
    res[0] = out;
    return quad_sense(arg, res, iw, w, 0);
}}
"""

_LOADED: dict[str, object] = {}  # C source -> loaded module
_LOCK = threading.Lock()


def default_build_dir() -> Path:
    """Where compiled plants are cached: ``$MPCGEN_PLANT_DIR``, else a per-user directory
    under the system's temporary directory."""
    env = os.environ.get("MPCGEN_PLANT_DIR")
    if env:
        return Path(env)
    return Path(tempfile.gettempdir()) / f"mpcgen-plant-{os.getuid()}"


@functools.lru_cache(maxsize=8)
def c_source(step: ca.Function, sense: ca.Function) -> str:
    """The C of the compiled plant: CasADi's code of ``step`` and ``sense`` and the wrapper."""
    cg = ca.CodeGenerator("sil_plant.c", {"with_header": False, "with_export": False,
                                          "casadi_real": "double", "prefix": "sil_plant_"})
    cg.add(step)
    cg.add(sense)
    sz_w = max(step.sz_w(), sense.sz_w(), 1)
    return cg.dump() + _WRAPPER.format(nx=step.size1_in(0), nu=step.size1_in(1), sz_w=sz_w)


class CompiledPlant:
    """The two entry points of a compiled plant module, with numpy in and out."""

    def __init__(self, mod, nx: int, n_p: int):
        self.ffi, self.lib, self.nx, self.n_p = mod.ffi, mod.lib, nx, n_p
        self._sense_out = np.empty(5)
        self._p_sense_out = self.ffi.from_buffer("double[]", self._sense_out)

    def _ptr(self, a: np.ndarray):
        return self.ffi.from_buffer("double[]", a)

    def run(self, x0: np.ndarray, pwm: np.ndarray, fext: np.ndarray, p: np.ndarray) -> np.ndarray:
        """``len(fext)`` steps from ``x0`` with ``pwm`` (4) held, ``fext`` (n, 3) and the
        plant's numbers ``p`` (all float64, contiguous): the states after each step, (n, NX)."""
        n = fext.shape[0]
        if (x0.size != self.nx or pwm.size != 4 or fext.ndim != 2 or fext.shape[1] != 3
                or p.size != self.n_p):
            raise ValueError(f"compiled plant: x0 {x0.shape}, pwm {pwm.shape}, fext {fext.shape}, "
                             f"p {p.shape}; expected ({self.nx},), (4,), (n, 3), ({self.n_p},)")
        X = np.empty((n, self.nx))
        if n:
            if self.lib.plant_run(self._ptr(x0), self._ptr(pwm), self._ptr(fext), n,
                                  self._ptr(p), self._ptr(X)) != 0:
                raise RuntimeError("compiled plant: quad_rk4 failed")
        return X

    def sense(self, x: np.ndarray, fext: np.ndarray, p: np.ndarray) -> np.ndarray:
        """``[specific force (3); current; voltage]`` at ``x`` under ``fext`` for the numbers
        ``p`` (a view of a buffer the next call overwrites)."""
        if x.size != self.nx or fext.size != 3 or p.size != self.n_p:
            raise ValueError(f"compiled plant: x {x.shape}, fext {fext.shape}, p {p.shape}; "
                             f"expected ({self.nx},), (3,), ({self.n_p},)")
        if self.lib.plant_sense(self._ptr(x), self._ptr(fext), self._ptr(p), self._p_sense_out):
            raise RuntimeError("compiled plant: quad_sense failed")
        return self._sense_out


def module_name(source: str) -> str:
    """The module's name: a hash of its C source and the compiler flags."""
    return f"_sil_plant_{hashlib.sha256((source + ' '.join(CFLAGS)).encode()).hexdigest()[:16]}"


def build(source: str, build_dir: Path) -> Path:
    """Compile ``source`` into a cffi module in ``build_dir`` (cached by its hash)."""
    modname = module_name(source)
    build_dir = Path(build_dir).resolve()
    build_dir.mkdir(parents=True, exist_ok=True)
    with mb._locked(build_dir / f"{modname}.lock"):
        cached = mb._cached(build_dir, modname)
        if cached is not None:
            return cached
        cc = mb.require_compiler()
        ffi = cffi.FFI()
        ffi.cdef(_CDEF)
        ffi.set_source(modname, source, extra_compile_args=list(CFLAGS), libraries=["m"])
        tmp = Path(tempfile.mkdtemp(prefix=f".{modname}-", dir=build_dir))
        try:
            with mb._compiler_output() as output:
                try:
                    built = Path(ffi.compile(tmpdir=str(tmp)))
                except (VerificationError, OSError) as e:
                    failure = e
                else:
                    failure = None
            if failure is not None:
                raise mb._compile_failure(cc, output(), failure, "the SIL plant") from None
            so = build_dir / built.name
            os.replace(built, so)
            mb._write_atomic(build_dir / f"{modname}.stamp", mb._sha256(so))
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
        return so


def compiled_plant(step: ca.Function, sense: ca.Function,
                   build_dir: Path | None = None) -> CompiledPlant:
    """The compiled plant of the parametric CasADi functions ``step`` ``(x, u, p)`` and
    ``sense`` ``(x, fext, p)`` (loaded once per process; built once per content in
    ``build_dir``). A missing or failing compiler is a :class:`mpcgen.build.ToolchainError`."""
    source = c_source(step, sense)
    with _LOCK:
        mod = _LOADED.get(source)
        if mod is None:
            so = build(source, build_dir or default_build_dir())
            mod = _LOADED[source] = mb.load_extension(so)
    return CompiledPlant(mod, step.size1_in(0), step.size1_in(2))
