"""The Python API: a config from a file or a dict, its controllers compiled, solved from numpy.

    >>> import mpcgen                                               # doctest: +SKIP
    >>> cfg = mpcgen.load("configs/cartpole.toml")                  # doctest: +SKIP
    >>> ctl = mpcgen.compile(cfg)["cartpole"]                       # doctest: +SKIP
    >>> u, status = ctl.solve(x=[0, 0, 0.1, 0], w=[0.0, 0.0])       # doctest: +SKIP
    >>> ctl.plan.shape                                              # doctest: +SKIP
    (50, 1)

:func:`parse` takes the same tables as the TOML file as a dict, numpy arrays and scalars
included (and, for ``model.casadi``, a ``casadi.Function`` itself). :func:`compile` generates
the C of every controller, compiles it with cffi and returns one :class:`Controller` per
controller; ``backend="python"`` gives the Python reference laws behind the same interface
(no compiler needed).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from mpcgen import config as _config
from mpcgen.config.types import Config, ControllerSpec
from mpcgen.laws import PythonLaw, python_laws
from mpcgen.runtime import CLaw, compile_config, laws_of_module


def load(path: str | Path, allow_code: bool | None = None) -> Config:
    """Read and validate a TOML configuration file (see :func:`mpcgen.config.load`).

    A model given as Python code or as a ``.casadi`` file that loads native code runs only
    with ``allow_code=True`` (or the config's ``allow_code = true``, or
    ``MPCGEN_ALLOW_CODE=1``): see :mod:`mpcgen.user_code`.

    Raises
    ------
    mpcgen.config.ConfigError
        On an unreadable file, invalid TOML or any invalid value.
    """
    return _config.load(path, allow_code=allow_code)


def _plain(v: Any) -> Any:
    """TOML-like plain values: numpy arrays to (nested) lists, numpy scalars to Python ones."""
    if isinstance(v, np.ndarray):
        return _plain(v.tolist())
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, dict):
        return {k: _plain(e) for k, e in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain(e) for e in v]
    return v


def parse(data: dict, name: str = "config", base: str | Path | None = None,
          allow_code: bool | None = None) -> Config:
    """Validate a configuration given as a dict of the TOML file's tables.

    Parameters
    ----------
    data : dict
        ``{"controllers": {"NAME": {...}}, ...}``; numpy arrays and scalars are accepted
        wherever the file has numbers or lists of numbers.
    name : str
        The config's name when ``data`` has no ``name`` key (it prefixes the C symbols).
    base : path, optional
        The folder that model files (``casadi = "PATH"``, ``python = "module:function"``)
        are found in; the working directory by default.
    allow_code : bool, optional
        Whether a model's Python code (or native code of a ``.casadi`` file) may run, as
        for :func:`load`.

    Raises
    ------
    mpcgen.config.ConfigError
        On any invalid value.
    """
    plain = _plain(data)
    raw = json.dumps(plain, sort_keys=True, default=repr).encode()
    return _config.parse(plain, name=name, raw=raw, base=base, allow_code=allow_code)


class Controller:
    """One controller, compiled (or the Python reference), solved from numpy.

    Attributes
    ----------
    name : str
        The controller's name in the config.
    spec : mpcgen.config.ControllerSpec
        Its validated settings (``nx``, ``nu``, ``ny``, ``N``, ``Ts``, weights, bounds).
    states, inputs, outputs : tuple of str
        The names of the model's states, inputs and outputs.
    status : int or None
        The status of the last solve: 0 solved, 1 solved with some bound active, 2 the
        iteration cap was reached, negative a rejected input (the safe output, u_ref
        clipped to the bounds, was returned). The generated header lists every code.
    """

    def __init__(self, spec: ControllerSpec, law, reset):
        self.spec, self.name = spec, spec.name
        self._law, self._reset = law, reset
        lab = spec.labels
        self.states, self.inputs, self.outputs = lab["states"], lab["inputs"], lab["outputs"]
        self.status: int | None = None

    def __repr__(self) -> str:
        s = self.spec
        return (f"<mpcgen.Controller {self.name}: states ({', '.join(self.states)}), "
                f"inputs ({', '.join(self.inputs)}), outputs ({', '.join(self.outputs)}), "
                f"N {s.N}, Ts {s.Ts:g} s>")

    def references(self, w) -> np.ndarray:
        """The stacked references w(k+1..k+N), (N·ny,), from ``w`` given as one output
        vector (ny,) held over the horizon, an (N, ny) array, or already stacked."""
        s = self.spec
        w = np.asarray(w, dtype=float)
        if w.size == s.ny and s.N > 1:
            return np.tile(w.ravel(), s.N)
        if w.size != s.N * s.ny:
            raise ValueError(f"{self.name}: w has {w.size} entries, expected {s.ny} "
                             f"(held over the horizon) or N * ny = {s.N * s.ny}")
        return w.ravel()

    def solve(self, x, w, ud=None) -> tuple[np.ndarray, int]:
        """The control input for state ``x`` and references ``w``.

        Parameters
        ----------
        x : array_like, (nx,)
            The current state.
        w : array_like
            The output references over the horizon: (ny,) held, (N, ny) or (N·ny,).
        ud : array_like, (nu,), optional
            The desired input of the input cost term; ``u_ref`` of the config by default.

        Returns
        -------
        u : ndarray, (nu,)
            The first move of the plan (see :attr:`plan`).
        status : int
            See :attr:`status`.
        """
        s = self.spec
        x = np.asarray(x, dtype=float).ravel()
        if x.size != s.nx:
            raise ValueError(f"{self.name}: x has {x.size} entries, expected {s.nx}")
        ud = s.u_ref if ud is None else np.asarray(ud, dtype=float).ravel()
        if ud.size != s.nu:
            raise ValueError(f"{self.name}: ud has {ud.size} entries, expected {s.nu}")
        u, status = self._law.solve(x, self.references(w), ud)
        self.status = int(status)
        return np.asarray(u, dtype=float).copy(), self.status

    def set_bounds(self, kind: str, lo, hi) -> int:
        """Input (``kind = "u"``), rate (``"du"``, with du_min/du_max in the config) or output
        (``"y"``, with y_min/y_max) bounds from the next solve on, as ``NAME_set_KIND_bounds``
        in C; returns 0, or -1 (nothing changed) for a NaN, a minimum above its maximum or a
        side at the wrong infinity (as +inf, +inf). Raises ValueError, in both backends, for
        another kind, a kind the controller has no bounds of, or a wrong length."""
        s = self.spec
        has = {"u": True, "du": s.du_min is not None, "y": s.y_min is not None}
        if kind not in has:
            raise ValueError(f'{self.name}: set_bounds kind {kind!r}, expected "u", "du" or "y"')
        if not has[kind]:
            raise ValueError(f"{self.name}: no {kind} bounds to set (the config gives no "
                             f"{kind}_min/{kind}_max)")
        n = s.ny if kind == "y" else s.nu
        for what, v in (("lo", lo), ("hi", hi)):
            if np.size(v) != n:
                raise ValueError(f"{self.name}: set_bounds {what} has {np.size(v)} entries, expected {n}")
        ctl = getattr(self._law, "ctl", None)
        if ctl is not None:
            return getattr(ctl, f"set_{kind}_bounds")(lo, hi)
        return self._law.set_bounds(kind, lo, hi)

    def set_u_prev(self, u) -> int:
        """The previous input of the rate terms (controllers with du bounds, Rd or
        constraints), when the input applied differs from the last one returned. Raises
        ValueError, in both backends, for a controller without them or a wrong length."""
        if not self.spec.general:
            raise ValueError(f"{self.name}: no previous input to set (no rate terms or constraints)")
        if np.size(u) != self.spec.nu:
            raise ValueError(f"{self.name}: u_prev has {np.size(u)} entries, expected {self.spec.nu}")
        ctl = getattr(self._law, "ctl", None)
        return ctl.set_u_prev(u) if ctl is not None else self._law.set_u_prev(u)

    def reset(self) -> None:
        """Forget the warm start and the last plan, as after ``NAME_init`` in C (which also
        restores the config's bounds and u_prev)."""
        self._law = self._reset(self._law)
        self.status = None

    @property
    def observer(self):
        """The controller's observer (``[controllers.NAME.observer]``; the generated
        ``NAME_observer`` or its Python reference), or None: ``update(y, fresh, u)`` at the
        sensor rate, then ``mpc_input(u_ref)`` gives the MPC's state and input target."""
        return getattr(self._law, "observer", None)

    @property
    def plan(self) -> np.ndarray:
        """The plan of the last solve, (N, nu): its first row is the returned input."""
        return np.asarray(self._law.plan, dtype=float).reshape(self.spec.N, self.spec.nu).copy()

    @property
    def iterations(self) -> int | None:
        """Active-set iterations of the last solve of the compiled QP (None for the Python
        reference)."""
        ctl = getattr(self._law, "ctl", None)
        return None if ctl is None else int(ctl.iterations)


def compile(config: Config | str | Path | dict, *, backend: str = "c",
            build_dir: str | Path | None = None, precision: str = "double") -> dict[str, Controller]:
    """The controllers of ``config``, by name, ready to :meth:`~Controller.solve`.

    Parameters
    ----------
    config : Config, path or dict
        A validated config, or what :func:`load` or :func:`parse` take.
    backend : {"c", "python"}
        ``"c"``: generate the C and compile it with cffi (a C compiler is needed);
        ``"python"``: the Python reference laws (box-constrained QP by OSQP, polished).
    build_dir : path, optional
        Where the C is generated and compiled (a new temporary folder by default).
    precision : {"double", "float"}
        The C's real type.

    Raises
    ------
    ValueError
        For a backend or precision not listed above (``mpcgen.config.ConfigError``, a
        ValueError, for an invalid config).
    TypeError
        For a ``config`` that is none of the above.
    """
    if precision not in ("double", "float"):
        raise ValueError(f'precision: got {precision!r}, expected "double" or "float"')
    if not isinstance(config, (Config, str, Path, dict)):
        raise TypeError(f"config: got {type(config).__name__}, expected a Config, a path or a dict")
    if isinstance(config, (str, Path)):
        config = load(config)
    elif isinstance(config, dict):
        config = parse(config)
    if backend == "python":
        laws = python_laws(config)  # each with its observer
        return {n: Controller(s, laws[n], lambda law: PythonLaw(law.data, law.observer))
                for n, s in config.controllers.items()}
    if backend != "c":
        raise ValueError(f'backend: got {backend!r}, expected "c" or "python"')
    mod = compile_config(config, Path(build_dir) if build_dir is not None else None, precision)

    def reset(law: CLaw) -> CLaw:
        law.ctl.init()
        return law

    laws = laws_of_module(mod, config)  # each with its observer
    return {n: Controller(s, laws[n], reset) for n, s in config.controllers.items()}
