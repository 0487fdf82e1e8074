"""The compiled controllers from Python: numpy in, numpy out.

:class:`CController` wraps one controller of a loaded cffi module (its workspace and the
four entry points); :class:`CLaw` gives it the interface of the Python reference law
(``solve``/``plan``) so that the SIL harness can fly either one.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from mpcgen.build import DEFAULT_CFLAGS, build_extension, load_extension
from mpcgen.codegen import generate
from mpcgen.config.types import Config, ControllerSpec


class CController:
    """One generated controller ``name`` in the compiled module ``mod``."""

    def __init__(self, mod, name: str):
        self.mod, self.name = mod, name
        self.ffi, self.lib = mod.ffi, mod.lib
        P = name.upper()
        self.nx, self.nu, self.ny, self.N, self.nz, self.np, self.default_max_iter = (
            getattr(self.lib, f"{P}_{m}") for m in ("NX", "NU", "NY", "N", "NZ", "NP", "MAX_ITER")
        )
        self.real = self.ffi.typeof("mpcgen_real").cname
        self.dtype = np.float64 if self.real == "double" else np.float32
        self.ws = self.ffi.new(f"{name}_workspace *")
        self._init = getattr(self.lib, f"{name}_init")
        self._explicit = getattr(self.lib, f"{name}_explicit")
        self._qp = getattr(self.lib, f"{name}_qp")
        self._solve = getattr(self.lib, f"{name}_solve")
        self._u = np.zeros(self.nu, dtype=self.dtype)
        self._u_ptr = self.ffi.from_buffer(f"{self.real}[]", self._u)
        self.init()

    def init(self) -> None:
        """``NAME_init``: cold warm start, default iteration cap."""
        self._init(self.ws)

    def _args(self, x, w, ud):
        arrs = [np.ascontiguousarray(np.ravel(a), dtype=self.dtype) for a in (x, w, ud)]
        for a, n, what in zip(arrs, (self.nx, self.N * self.ny, self.nu), ("x", "w", "ud")):
            if a.size != n:
                raise ValueError(f"{self.name}: {what} has {a.size} entries, expected {n}")
        return [self.ffi.from_buffer(f"{self.real}[]", a) for a in arrs]

    def explicit(self, x, w, ud) -> tuple[np.ndarray, int]:
        """``NAME_explicit``: the unconstrained first move (unclipped) and its status."""
        st = self._explicit(*self._args(x, w, ud), self._u_ptr)
        return self._u.astype(np.float64), st

    def qp(self, x, w, ud) -> tuple[np.ndarray, int]:
        """``NAME_qp``: the first move of the box-constrained optimum and its status."""
        st = self._qp(self.ws, *self._args(x, w, ud), self._u_ptr)
        return self._u.astype(np.float64), st

    def solve(self, x, w, ud) -> tuple[np.ndarray, int]:
        """``NAME_solve``: the first move of the configured law and its status."""
        st = self._solve(self.ws, *self._args(x, w, ud), self._u_ptr)
        return self._u.astype(np.float64), st

    def _vec(self, v, n: int, what: str):
        a = np.ascontiguousarray(np.ravel(v), dtype=self.dtype)
        if a.size != n:
            raise ValueError(f"{self.name}: {what} has {a.size} entries, expected {n}")
        return a, self.ffi.from_buffer(f"{self.real}[]", a)

    def _set(self, what: str, lo, hi, n: int) -> int:
        fn = getattr(self.lib, f"{self.name}_set_{what}", None)
        if fn is None:
            raise AttributeError(f"{self.name}: no {what} setter (the config has no such bounds)")
        (_, plo), (_, phi) = self._vec(lo, n, "lower"), self._vec(hi, n, "upper")
        return int(fn(self.ws, plo, phi))

    def set_u_bounds(self, u_min, u_max) -> int:
        """``NAME_set_u_bounds``: input bounds from the next solve on; returns the status."""
        return self._set("u_bounds", u_min, u_max, self.nu)

    def set_du_bounds(self, du_min, du_max) -> int:
        """``NAME_set_du_bounds`` (controllers with rate bounds)."""
        return self._set("du_bounds", du_min, du_max, self.nu)

    def set_y_bounds(self, y_min, y_max) -> int:
        """``NAME_set_y_bounds`` (controllers with output bounds)."""
        return self._set("y_bounds", y_min, y_max, self.ny)

    def set_u_prev(self, u) -> int:
        """``NAME_set_u_prev`` (controllers with rate terms or general constraints)."""
        fn = getattr(self.lib, f"{self.name}_set_u_prev", None)
        if fn is None:
            raise AttributeError(f"{self.name}: no previous input (no rate terms or constraints)")
        _, pu = self._vec(u, self.nu, "u_prev")
        return int(fn(self.ws, pu))

    @property
    def u_prev(self) -> np.ndarray:
        """The previous input kept by a controller with rate terms or constraints."""
        return np.frombuffer(self.ffi.buffer(self.ws.u_prev), dtype=self.dtype).astype(float)

    @property
    def plan(self) -> np.ndarray:
        """The last plan, (N, nu)."""
        return np.frombuffer(self.ffi.buffer(self.ws.z), dtype=self.dtype).astype(float).reshape(self.N, self.nu)

    @property
    def active(self) -> np.ndarray:
        """The active set of the last solve (+1 upper, -1 lower, 0 free), by block."""
        return np.frombuffer(self.ffi.buffer(self.ws.active), dtype=np.int8).copy()

    @property
    def iterations(self) -> int:
        """QP iterations of the last call, all blocks."""
        return self.ws.iterations

    @property
    def max_iter(self) -> int:
        """The iteration cap of the workspace (``ws->max_iter``)."""
        return self.ws.max_iter

    @max_iter.setter
    def max_iter(self, value: int) -> None:
        self.ws.max_iter = int(value)


class CObserver:
    """A controller's generated observer (``NAME_observer_*``), with the interface of
    :class:`mpcgen.observer.PythonObserver`."""

    def __init__(self, mod, name: str, x0=None):
        self.ffi, self.lib, self.name = mod.ffi, mod.lib, name
        self.real = self.ffi.typeof("mpcgen_real").cname
        self.dtype = np.float64 if self.real == "double" else np.float32
        self.o = self.ffi.new(f"{name}_observer *")
        self._update = getattr(self.lib, f"{name}_observer_update")
        self._mpc_input = getattr(self.lib, f"{name}_observer_mpc_input")
        self._healthy = getattr(self.lib, f"{name}_observer_healthy")
        self.ns = len(self.o.x)
        self.reset(x0)

    def _buf(self, a):
        a = np.ascontiguousarray(np.ravel(a), dtype=self.dtype)
        return a, self.ffi.from_buffer(f"{self.real}[]", a)

    def reset(self, x0=None) -> int:
        """Estimate ``[x0; 0; 0]``, P at its start (``NAME_observer_init``); returns its status
        (BAD_INPUT for a non-finite or absurd x0: the observer is then lost)."""
        if x0 is None:
            return int(getattr(self.lib, f"{self.name}_observer_init")(self.o, self.ffi.NULL))
        keep, p = self._buf(x0)
        return int(getattr(self.lib, f"{self.name}_observer_init")(self.o, p))

    @property
    def lost(self) -> bool:
        """Whether init refused x0 or an update failed, with no correction since."""
        return bool(self.o.lost)

    def set_delay(self, steps: int) -> int:
        """``NAME_observer_set_delay``: the measurement delay in observer steps."""
        return int(getattr(self.lib, f"{self.name}_observer_set_delay")(self.o, int(steps)))

    def update(self, y, fresh: bool, u) -> int:
        """``NAME_observer_update``: one step with measurement ``y`` (read when ``fresh``) and
        the input ``u`` applied over the step that just ended; returns the status."""
        ya, yp = self._buf(y)
        ua, up = self._buf(u)
        return int(self._update(self.o, yp, 1 if fresh else 0, up))

    def _arr(self, field) -> np.ndarray:
        return np.frombuffer(self.ffi.buffer(field), dtype=self.dtype).astype(float)

    @property
    def x(self) -> np.ndarray:
        """The current estimate [x; d; b]."""
        return self._arr(self.o.x)

    @property
    def xd(self) -> np.ndarray:
        """The estimate at the measurement time."""
        return self._arr(self.o.xd)

    @property
    def P(self) -> np.ndarray:
        """The covariance of ``xd``."""
        return self._arr(self.o.P).reshape(self.ns, self.ns)

    @property
    def ystd(self) -> np.ndarray:
        """The std of each model output."""
        return self._arr(self.o.ystd)

    @property
    def healthy(self) -> bool:
        """Not lost, the estimate finite, every output's std within the configured max_std."""
        return bool(self._healthy(self.o))

    def mpc_input(self, u_ref, nx: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The MPC's state ``[x; d]`` and input target from the estimate."""
        ua, up = self._buf(u_ref)
        nx = nx if nx is not None else self._nx
        xa, xp = self._buf(np.zeros(nx))
        da, dp = self._buf(np.zeros(ua.size))
        self._mpc_input(self.o, up, xp, dp)
        return xa.astype(float), da.astype(float)


class CLaw:
    """A compiled controller with the interface of :class:`mpcgen.laws.PythonLaw`;
    ``observer`` is its compiled observer (:class:`CObserver`) or None."""

    def __init__(self, ctl: CController, spec: ControllerSpec, observer: CObserver | None = None):
        self.ctl, self.spec, self.observer = ctl, spec, observer
        if observer is not None:
            observer._nx = spec.nx

    def solve(self, x, w, ud) -> tuple[np.ndarray, int]:
        """The first move and status of the configured law (``NAME_solve``)."""
        return self.ctl.solve(x, w, ud)

    @property
    def plan(self) -> np.ndarray:
        """The last plan, (N, nu)."""
        return self.ctl.plan


def compile_config(
    cfg: Config, build_dir: Path | None = None, precision: str = "double",
    cflags: tuple[str, ...] = DEFAULT_CFLAGS,
):
    """Generate and compile every controller of ``cfg``; returns the loaded module."""
    build_dir = Path(build_dir) if build_dir else Path(tempfile.mkdtemp(prefix="mpcgen-"))
    src = build_dir / f"src_{precision}"
    generate(cfg, src, precision=precision, warn=False)
    return load_extension(build_extension(src, build_dir / "ext", cflags=cflags))


def c_controllers(mod, cfg: Config) -> dict[str, CController]:
    """Every controller of ``cfg`` in the compiled module ``mod``, by name."""
    return {n: CController(mod, n) for n in cfg.controllers}


def c_laws(cfg: Config, build_dir: Path | None = None, precision: str = "double") -> dict[str, CLaw]:
    """The compiled laws of every controller of ``cfg`` (same interface as ``python_laws``)."""
    return laws_of_module(compile_config(cfg, build_dir, precision), cfg)


def laws_of_module(mod, cfg: Config) -> dict[str, CLaw]:
    """The laws of every controller of ``cfg`` in a loaded module, each with its observer."""
    return {n: CLaw(CController(mod, n), s, CObserver(mod, n) if s.observer is not None else None)
            for n, s in cfg.controllers.items()}
