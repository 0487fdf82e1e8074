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


# ---- mutations for the config fuzzing (tests/test_fuzz.py) -----------------------------------

ODD_NUMBERS = (0, -1, 1, 2, 3, 2**31, 2**63 - 1, -(2**63), 0.0, -0.0, 1e-300, -1e-300, 1e300,
               -1e300, 1.7976931348623157e308, 5e-324, 0.5, 1e-6, 1e6, 1e-12, 1e12,
               float("nan"), float("inf"), float("-inf"), 0.0505, 0.997, 0.004, 1e-4)
ODD_NAMES = ("qdrone2_solver", "qdrone2_block", "qdrone2_blocks", "cfg", "CFG", "cfg_x", "ctl_x",
             "CTL_y", "ctl", "Ctl_z", "x" * 64, "x" * 65, "int", "a b", "é", "", "_", "_1", "xy",
             "attitude", "ALTITUDE", "qdrone2", "q_max", "main", "solve", "x_explicit")
ODD_STRINGS = ("", "qp", "explicit", "speed", "size", "late", "hold", "count", "held",
               "planned", "table5", "common", "quadrotor.xy", "quadrotor.altitude", "dare", "x")


def leaf_paths(data, prefix=()) -> list[tuple]:
    """Every key path to a value of ``data`` (list elements by index)."""
    out = []
    items = data.items() if isinstance(data, dict) else enumerate(data) if isinstance(data, list) else ()
    for k, v in items:
        out.append(prefix + (k,))
        if isinstance(v, (dict, list)):
            out += leaf_paths(v, prefix + (k,))
    return out


def _get(data, path):
    for k in path:
        data = data[k]
    return data


def mutations(st):
    """A hypothesis strategy of a list of mutations of the shipped config: each a (kind,
    path, value) applied by :func:`mutate`."""
    paths = leaf_paths(SHIPPED)
    number = st.one_of(st.sampled_from(ODD_NUMBERS), st.floats(allow_nan=True, allow_infinity=True),
                       st.integers(-10**6, 10**6))
    value = st.one_of(number, st.sampled_from(ODD_STRINGS), st.booleans(),
                      st.lists(number, max_size=5), st.just({}), st.just([[1.0], [2.0, 3.0]]))
    scale = st.sampled_from((0.0, -1.0, 1e-9, 1e-3, 0.1, 0.5, 1.01, 2.0, 10.0, 1e3, 1e9, 1e200))
    mild = st.sampled_from((0.2, 0.5, 0.9, 1.1, 1.5, 2.0, 4.0))
    tuning = [p for p in paths if p[0] == "controllers" and len(p) >= 3
              and p[2] in ("Q", "R", "Ts", "u_min", "u_max", "u_ref", "N")]
    one = st.one_of(  # mild changes of the tuning first: most of them are accepted and built
        st.tuples(st.just("scale"), st.sampled_from(tuning), mild),
        st.tuples(st.just("horizon"), st.sampled_from(tuple(SHIPPED["controllers"])),
                  st.integers(1, 130)),
        st.tuples(st.just("set"), st.sampled_from(paths), value),
        st.tuples(st.just("scale"), st.sampled_from(paths), scale),
        st.tuples(st.just("delete"), st.sampled_from(paths), st.none()),
        st.tuples(st.just("rename"), st.sampled_from(tuple(SHIPPED["controllers"])),
                  st.sampled_from(ODD_NAMES)),
        st.tuples(st.just("resize"), st.sampled_from([p for p in paths
                                                      if isinstance(_get(SHIPPED, p), list)]),
                  st.integers(0, 7)),
    )
    return st.lists(one, min_size=1, max_size=3)


def _scaled(v, f):
    if isinstance(v, bool) or isinstance(v, str):
        return v
    if isinstance(v, (int, float)):
        return v * f  # an integer scaled becomes a float: a change of type too
    if isinstance(v, list):
        return [_scaled(e, f) for e in v]
    if isinstance(v, dict):
        return {k: _scaled(e, f) for k, e in v.items()}
    return v


def mutate(changes) -> dict:
    """The shipped config with the mutations ``changes`` applied (a path that an earlier
    mutation removed is skipped)."""
    data = copy.deepcopy(SHIPPED)
    for kind, path, v in changes:
        if kind == "rename":  # everywhere the config names the controller
            ctl = data.get("controllers", {})
            if path in ctl and v not in ctl:
                ctl[v] = ctl.pop(path)
                for link in data.get("cascade", []):
                    for end in ("from", "to"):
                        if link.get(end) == path:
                            link[end] = v
                for table in (data.get("analysis", {}).get("delay", {}),
                              data.get("target", {}).get("budget_us", {})):
                    if path in table:
                        table[v] = table.pop(path)
            continue
        if kind == "horizon":
            ctl = data.get("controllers", {})
            if path in ctl:
                ctl[path]["N"] = v
            continue
        try:
            parent = _get(data, path[:-1])
            old = parent[path[-1]]
        except (KeyError, IndexError, TypeError):
            continue
        if kind == "set":
            parent[path[-1]] = copy.deepcopy(v)
        elif kind == "scale":
            parent[path[-1]] = _scaled(old, v)
        elif kind == "delete":
            del parent[path[-1]]
        elif kind == "resize" and isinstance(old, list):
            parent[path[-1]] = (old * (v // max(len(old), 1) + 1))[:v] if old else [0.0] * v
    return data
