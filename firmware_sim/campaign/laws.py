"""The MPC laws a campaign's flights fly, kept per process: the config's C module is built (or
loaded) once per process and config, each thread gets its own workspaces, and every flight
starts them cold (:func:`flight_laws`), so that no flight warm-starts from another and a row
does not depend on the flights flown before it in that process.

A process given ``c_module`` (the extension the parent process built, for workers on its host)
loads it; without it (a remote worker) it compiles the config once into its own temporary
directory (removed at exit). ``law="python"`` flies the Python reference laws with their
observers (:func:`mpcgen.laws.python_laws`), fresh for every flight.
"""

from __future__ import annotations

import atexit
import os
import shutil
import tempfile
import threading
from pathlib import Path

from mpcgen.build import load_extension
from mpcgen.config.types import Config
from mpcgen.laws import PythonLaw, all_law_data
from mpcgen.observer import PythonObserver, observer_designs
from mpcgen.runtime import compile_config, laws_of_module

_COMPILED: dict[tuple[str, str], object] = {}  # (config sha, law) -> cffi module / law data
_LOCK = threading.Lock()
_LOCAL = threading.local()  # per thread: the laws (C workspaces are not shared by threads)
_BUILD_ROOT: list[Path] = []


def build_root() -> Path:
    """This process's temporary build directory (removed at exit)."""
    if not _BUILD_ROOT:
        d = Path(tempfile.mkdtemp(prefix=f"mpcgen-campaign-{os.getpid()}-"))
        atexit.register(shutil.rmtree, d, True)
        _BUILD_ROOT.append(d)
    return _BUILD_ROOT[0]


def compiled(cfg: Config, law: str = "c", c_module: str | None = None,
             build_dir: str | Path | None = None):
    """The config's compiled C module (``law="c"``) or its Python law data and observer designs
    (``"python"``), made once per process: loaded from ``c_module`` when that file exists,
    else compiled into ``build_dir`` (default: :func:`build_root`)."""
    key = (cfg.sha256, law)
    with _LOCK:
        got = _COMPILED.get(key)
        if got is None:
            if law == "c" and c_module and os.path.exists(c_module):
                got = load_extension(Path(c_module))  # built by the parent
            elif law == "c":
                bd = Path(build_dir) if build_dir is not None else build_root() / cfg.sha256[:16]
                got = compile_config(cfg, bd)
            elif law == "python":
                got = (all_law_data(cfg), observer_designs(cfg))
            else:
                raise ValueError(f'law: {law!r}, expected "c" or "python"')
            _COMPILED[key] = got
    return got


def flight_laws(cfg: Config, law: str = "c", c_module: str | None = None) -> dict:
    """The MPC laws of one flight, by controller name: this thread's C laws re-initialised
    (no warm start from the previous flight), or fresh Python laws."""
    got = compiled(cfg, law, c_module)
    if law == "python":
        data, observers = got
        return {n: PythonLaw(d, PythonObserver(observers[n]) if n in observers else None)
                for n, d in data.items()}
    cache = _LOCAL.__dict__.setdefault("laws", {})
    laws = cache.get(cfg.sha256)
    if laws is None:
        laws = cache[cfg.sha256] = laws_of_module(got, cfg)
    for one in laws.values():
        one.ctl.init()
    return laws
