"""The CasADi functions a model table names, loaded from the user's files in a child process.

A ``[controllers.NAME.model]`` table may name Python code (``python = "module:function"``) or
a file saved with ``casadi.Function.save`` (``casadi = "PATH"``). Running the first, and
loading a ``.casadi`` file that loads native code (one saved from ``casadi.external``, which
names a shared library to ``dlopen``), runs code the user did not write here, so both need an
explicit opt-in (:func:`code_allowed`): ``allow_code = true`` at the top of the config,
``--allow-code`` on the command line, ``allow_code=True`` to :func:`mpcgen.load`, or the
environment variable ``MPCGEN_ALLOW_CODE=1`` (what ``--allow-code`` sets, so that worker
processes inherit it). A ``.casadi`` file of plain SX/MX expressions is data and needs none.

Both are loaded in a child process (:func:`load_function`), with a time limit and, for a
``.casadi`` file, an address-space limit: a model function that raises, exits, aborts or
crashes, or a damaged file whose sizes ask for gigabytes, is one :class:`ConfigError`; the
parent receives the function serialised and deserialises it. A module is loaded by its file
path (``MODULE.py`` or ``MODULE/__init__.py`` under the config's folder; dots are folders)
under a unique name, so two configs whose modules share a name each get their own.
"""

from __future__ import annotations

import contextvars
import hashlib
import os
import signal
import subprocess
import sys
from pathlib import Path

import casadi as ca

from mpcgen.config.readers import ConfigError

ENV_ALLOW = "MPCGEN_ALLOW_CODE"
TIME_LIMIT_S = 120.0  # a model function or a .casadi file that takes longer is refused
CASADI_MEMORY_LIMIT = 512 << 20  # bytes of address space a .casadi load may add to the child's
MAX_CASADI_BYTES = 4_000_000  # a saved model function of thousands of nodes is ~100 KB
# class names in a .casadi file whose loading runs native code (decoded serialisation)
NATIVE_MARKERS = (b"External", b"DllLibrary", b"Importer")

_OPT_IN = ('add allow_code = true to the config or pass --allow-code, if you trust the code '
           '(see docs/reliability.md)')
_CACHE: dict[str, str] = {}  # sha256 of a .casadi file -> its function, checked, serialised


# the opt-in of the config being parsed (set by mpcgen.config.parse for its duration)
ALLOWED: contextvars.ContextVar[bool] = contextvars.ContextVar("mpcgen_allow_code", default=False)


def code_allowed(flag: bool | None) -> bool:
    """Whether code in configs may run: ``flag`` when given, else ``MPCGEN_ALLOW_CODE=1``."""
    return bool(flag) if flag is not None else os.environ.get(ENV_ALLOW, "") == "1"


def decoded(text: bytes) -> bytes:
    """The bytes a ``.casadi`` file encodes (CasADi writes each byte as two letters a-p, low
    nibble first)."""
    t = text.strip()
    return bytes(((t[i + 1] - 97) << 4 | (t[i] - 97)) & 0xFF for i in range(0, len(t) - 1, 2))


def loads_native_code(text: bytes) -> bool:
    """Whether loading the ``.casadi`` text would load native code (an External function)."""
    b = decoded(text)
    return any(m in b for m in NATIVE_MARKERS)


_CHILD = r"""
import resource, sys
kind, arg, fn, base, limit = sys.argv[1:6]
limit = int(limit)
if limit > 0:
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    used = 0
    try:
        with open("/proc/self/statm") as f:
            used = int(f.read().split()[0]) * resource.getpagesize()
    except OSError:
        pass
    resource.setrlimit(resource.RLIMIT_AS, (min(used + limit, hard if hard > 0 else used + limit), hard))
def fail(msg):
    sys.stderr.write("MPCGEN-CHILD: " + " ".join(str(msg).split())[:200] + "\n")
    sys.exit(3)
try:
    if kind == "casadi":
        import casadi as ca
        f = ca.Function.load(arg)
    else:
        import importlib.util, os, sys as _s
        _s.path.insert(0, base)
        name = "_mpcgen_model_" + str(abs(hash(arg)))  # unique: never a module already imported
        spec = importlib.util.spec_from_file_location(name, arg)
        mod = importlib.util.module_from_spec(spec)
        _s.modules[name] = mod
        spec.loader.exec_module(mod)
        if not hasattr(mod, fn):
            fail(f"the module has no function {fn!r}")
        f = getattr(mod, fn)()
        import casadi as ca
        if not isinstance(f, ca.Function):
            fail(f"it returned {type(f).__name__}, not a casadi.Function")
    s = f.serialize()
except SystemExit as e:
    if isinstance(e.code, int) and e.code == 3:
        raise
    fail(f"it called exit({e.code!r})")
except MemoryError:
    fail("it needed more than the memory limit")
except BaseException as e:
    fail(f"{type(e).__name__}: {e}")
sys.stdout.write(s)
"""


def _run_child(key: str, value: str, kind: str, arg: Path, fn: str, base: Path, limit: int) -> str:
    """The serialised function of the child run; a ConfigError naming ``key`` otherwise."""
    env = dict(os.environ, PYTHONDONTWRITEBYTECODE="1")
    try:
        r = subprocess.run([sys.executable, "-c", _CHILD, kind, str(arg), fn, str(base), str(limit)],
                           capture_output=True, timeout=TIME_LIMIT_S, env=env, stdin=subprocess.DEVNULL)
    except subprocess.TimeoutExpired:
        raise ConfigError(key, value, f"a model that loads within {TIME_LIMIT_S:g} s") from None
    if r.returncode == 0 and r.stdout:
        return r.stdout.decode()
    err = r.stderr.decode(errors="replace")
    lines = [ln for ln in err.splitlines() if ln.startswith("MPCGEN-CHILD: ")]
    if lines:
        why = lines[-1][len("MPCGEN-CHILD: "):]
    elif r.returncode < 0:
        try:
            why = f"the process was killed by {signal.Signals(-r.returncode).name}"
        except ValueError:
            why = f"the process was killed by signal {-r.returncode}"
    else:
        why = f"the process exited with status {r.returncode}"
    what = ("a file saved with casadi.Function.save" if kind == "casadi"
            else "an importable function returning a casadi.Function")
    raise ConfigError(key, value, f"{what} ({why})")


def module_path(key: str, value: str, module: str, base: Path) -> Path:
    """The file of ``module`` under the config's folder ``base`` (dots are folders)."""
    parts = module.split(".")
    if not all(p.isidentifier() for p in parts):
        raise ConfigError(key, value, '"module:function" with a module name made of identifiers')
    stem = base.joinpath(*parts)
    for p in (stem.with_suffix(".py"), stem / "__init__.py"):
        if p.is_file():
            return p
    raise ConfigError(key, value, f"a module file beside the config ({stem}.py or {stem}/__init__.py)")


def load_function(key: str, t: dict, base: Path) -> tuple[ca.Function, str]:
    """The CasADi function a model table names, and a short description of where from (the
    opt-in is :data:`ALLOWED`'s)."""
    allow = ALLOWED.get()
    if "casadi" in t and "python" in t:
        raise ConfigError(f"{key}.python", t["python"], 'either "casadi" or "python", not both')
    if "casadi" in t:
        v = t["casadi"]
        if isinstance(v, ca.Function):  # given from Python (mpcgen.parse)
            return v, f"casadi function {v.name()}"
        if not isinstance(v, str) or not v:
            raise ConfigError(f"{key}.casadi", v, "the path of a file saved with casadi.Function.save")
        path = Path(v) if Path(v).is_absolute() else base / v
        if not path.is_file():
            raise ConfigError(f"{key}.casadi", v, f"an existing file (looked for {path})")
        with open(path, "rb") as fh:
            raw = fh.read(MAX_CASADI_BYTES + 1)
        if len(raw) > MAX_CASADI_BYTES:
            raise ConfigError(f"{key}.casadi", v, f"a saved function of at most {MAX_CASADI_BYTES} bytes")
        if loads_native_code(raw) and not allow:
            raise ConfigError(f"{key}.casadi", v, f"a function without native code: this file loads a "
                              f"shared library (casadi.external); {_OPT_IN}")
        digest = hashlib.sha256(raw).hexdigest()
        if digest not in _CACHE:
            _CACHE[digest] = _run_child(f"{key}.casadi", v, "casadi", path, "", base, CASADI_MEMORY_LIMIT)
        return ca.Function.deserialize(_CACHE[digest]), f"casadi {v}"
    v = t["python"]
    if not isinstance(v, str) or v.count(":") != 1 or not all(v.split(":")):
        raise ConfigError(f"{key}.python", v, '"module:function", a function returning a casadi.Function')
    if not allow:
        raise ConfigError(f"{key}.python", v, f"no Python code: running it needs the opt-in; {_OPT_IN}")
    mod_name, fn_name = v.split(":")
    if not fn_name.isidentifier():
        raise ConfigError(f"{key}.python", v, '"module:function" with a function name that is an identifier')
    path = module_path(f"{key}.python", v, mod_name, base)
    s = _run_child(f"{key}.python", v, "python", path, fn_name, base, 0)
    try:
        return ca.Function.deserialize(s), f"python {v}"
    except RuntimeError:
        raise ConfigError(f"{key}.python", v, "a function returning a casadi.Function that can be "
                          "serialised") from None
