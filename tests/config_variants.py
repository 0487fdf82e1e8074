"""Configs derived from the shipped one, written back as TOML files for the command line.

:func:`toml_text` writes the subset of TOML that configs use (tables, arrays of tables,
strings, booleans, integers, floats, arrays); :func:`variant` applies changes given as
dotted key paths to a copy of the shipped config. Used by the command-line error table
(tests/test_cli_errors.py) and the config fuzzing (tests/test_fuzz.py).
"""

from __future__ import annotations

import copy
import json
import math
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SHIPPED = tomllib.loads((ROOT / "config.toml").read_text())
DELETE = object()  # a change that removes the key


def _value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)  # a TOML basic string is a JSON string
    if isinstance(v, list):
        return "[" + ", ".join(_value(e) for e in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_key(k)} = {_value(e)}" for k, e in v.items()) + "}"
    raise TypeError(f"no TOML for {type(v).__name__}")


def _key(k: str) -> str:
    bare = k and all(ch.isalnum() and ch.isascii() or ch in "_-" for ch in k)
    return k if bare else json.dumps(k)


def toml_text(data: dict, prefix: str = "") -> str:
    """TOML for ``data``: its scalars and arrays, then its tables and arrays of tables."""
    scalars, tables = [], []
    for k, v in data.items():
        name = prefix + _key(k)
        if isinstance(v, dict):
            tables.append(f"\n[{name}]\n" + toml_text(v, name + "."))
        elif isinstance(v, list) and v and all(isinstance(e, dict) for e in v):
            tables += [f"\n[[{name}]]\n" + toml_text(e, name + ".") for e in v]
        else:
            scalars.append(f"{_key(k)} = {_value(v)}\n")
    return "".join(scalars) + "".join(tables)


def variant(changes: dict | None = None, base: dict | None = None) -> dict:
    """A deep copy of ``base`` (the shipped config) with ``changes`` applied: keys are dotted
    paths (``controllers.xy.Ts``), values the new values, or :data:`DELETE`."""
    data = copy.deepcopy(SHIPPED if base is None else base)
    for path, v in (changes or {}).items():
        *head, last = path.split(".")
        t = data
        for k in head:
            t = t.setdefault(k, {})
        if v is DELETE:
            t.pop(last, None)
        else:
            t[last] = copy.deepcopy(v)
    return data


def write(tmp: Path, data: dict, name: str = "cfg") -> Path:
    """Write ``data`` as ``tmp/<name>.toml`` and check that it reads back unchanged."""
    p = Path(tmp) / f"{name}.toml"
    text = toml_text(data)
    p.write_text(text)
    back = tomllib.loads(text)
    assert _same(back, data), text
    return p


def _same(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    return type(a) is type(b) and a == b
