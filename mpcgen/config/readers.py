"""The typed readers of :mod:`mpcgen.config` and its error: each reader takes the dotted key
path of the value it reads, so that a :class:`ConfigError` names it."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np


class ConfigError(ValueError):
    """An invalid configuration value.

    Parameters
    ----------
    key : str
        Dotted key path, e.g. ``controllers.xy.R``.
    value : object
        The value seen (shortened when long).
    expected : str
        What was expected instead.
    """

    def __init__(self, key: str, value: Any, expected: str):
        key = "".join(ch if ch.isprintable() else repr(ch)[1:-1] for ch in key)
        self.key, self.value, self.expected = key, value, expected
        shown = "no value" if value is None else repr(value)  # None: a missing key
        if len(shown) > 80:
            shown = shown[:77] + "..."
        super().__init__(f"{key}: got {shown}, expected {expected}")


# ------------------------------------------------------------------------------------------
# Small typed readers. Each takes the key path so that errors can name it.


def finite_number(key: str, v: Any) -> float:
    """``v`` as a finite float (a bool, a string or an inf is an error naming ``key``)."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ConfigError(key, v, "a number")
    try:
        x = float(v)
    except OverflowError:  # an integer literal beyond the float range
        raise ConfigError(key, v, "a finite number") from None
    if not math.isfinite(x):
        raise ConfigError(key, v, "a finite number")
    return x


def positive(key: str, v: Any) -> float:
    """``v`` as a finite float > 0."""
    x = finite_number(key, v)
    if x <= 0:
        raise ConfigError(key, v, "a number > 0")
    return x


def integer(key: str, v: Any, minimum: int, maximum: int | None = None) -> int:
    """``v`` as an int in [``minimum``, ``maximum``] (a bool or a float is an error)."""
    if isinstance(v, bool) or not isinstance(v, int):
        raise ConfigError(key, v, f"an integer >= {minimum}")
    if v < minimum:
        raise ConfigError(key, v, f"an integer >= {minimum}")
    if maximum is not None and v > maximum:
        raise ConfigError(key, v, f"an integer <= {maximum}")
    return v


def vector(key: str, v: Any, length: int | None = None) -> np.ndarray:
    """``v`` as a non-empty 1-D array of finite numbers, of ``length`` entries if given."""
    if not isinstance(v, list) or not v:
        raise ConfigError(key, v, "a non-empty list of numbers")
    out = np.array([finite_number(f"{key}[{i}]", e) for i, e in enumerate(v)])
    if length is not None and out.size != length:
        raise ConfigError(key, v, f"a list of {length} numbers")
    return out


def matrix(key: str, v: Any) -> np.ndarray:
    """``v`` (a list of rows of equal length) as a 2-D array of finite numbers."""
    if not isinstance(v, list) or not v or not all(isinstance(r, list) for r in v):
        raise ConfigError(key, v, "a non-empty list of lists of numbers (a matrix)")
    rows = [vector(f"{key}[{i}]", r) for i, r in enumerate(v)]
    if len({r.size for r in rows}) != 1:
        raise ConfigError(key, v, "rows of equal length")
    return np.vstack(rows)


def weight(key: str, v: Any, size: int, definite: bool) -> np.ndarray:
    """A weight: a list is a diagonal, a list of lists a full matrix."""
    if isinstance(v, list) and v and all(isinstance(r, list) for r in v):
        W = matrix(key, v)
        if W.shape != (size, size):
            raise ConfigError(key, v, f"a {size}x{size} matrix")
        if not np.allclose(W, W.T, rtol=1e-12, atol=1e-12 * max(1.0, np.abs(W).max())):
            raise ConfigError(key, v, "a symmetric matrix")
    else:
        W = np.diag(vector(key, v, size))
    eig = np.linalg.eigvalsh(W)
    tol = 1e-12 * max(1.0, float(np.abs(eig).max()))
    if definite and eig.min() <= tol:
        raise ConfigError(key, v, "a positive definite matrix")
    if not definite and eig.min() < -tol:
        raise ConfigError(key, v, "a positive semi-definite matrix")
    return W


def check_keys(key: str, table: Any, allowed: set[str], required: set[str] = frozenset()):
    """Refuse a ``table`` that is not a table, has a key outside ``allowed`` or lacks one of
    ``required`` (the error names the dotted key)."""
    if not isinstance(table, dict):
        raise ConfigError(key, table, "a table")
    for k in table:
        if k not in allowed:
            path = f"{key}.{k}" if key else k
            raise ConfigError(path, table[k], f"one of the known keys {sorted(allowed)}")
    for k in sorted(required):
        if k not in table:
            path = f"{key}.{k}" if key else k
            raise ConfigError(path, None, "a value (this key is required)")


def dataclass_table(key: str, table: Any, cls: type):
    """Fill dataclass ``cls`` from a TOML table, typed by its defaults."""
    fields = {f.name: f for f in dataclasses.fields(cls)}
    check_keys(key, table, set(fields))
    kwargs = {}
    for name, value in table.items():
        path = f"{key}.{name}"
        f = fields[name]
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        if isinstance(default, bool):
            if not isinstance(value, bool):
                raise ConfigError(path, value, "true or false")
            kwargs[name] = value
        elif isinstance(default, int):
            kwargs[name] = integer(path, value, 0)
        elif isinstance(default, float):
            kwargs[name] = finite_number(path, value)
        elif isinstance(default, str):
            if not isinstance(value, str):
                raise ConfigError(path, value, "a string")
            kwargs[name] = value
        elif isinstance(default, dict):
            check_keys(path, value, set(value) if isinstance(value, dict) else set())
            kwargs[name] = {k: positive(f"{path}.{k}", v) for k, v in value.items()}
        elif isinstance(default, tuple) and default and isinstance(default[0], tuple):
            M = matrix(path, value)
            if M.shape != (len(default), len(default[0])):
                raise ConfigError(path, value, f"a {len(default)}x{len(default[0])} matrix")
            kwargs[name] = tuple(tuple(float(e) for e in r) for r in M)
        elif isinstance(default, tuple):
            kwargs[name] = tuple(float(e) for e in vector(path, value, len(default)))
        else:  # pragma: no cover - a field type this reader does not know
            raise TypeError(f"unsupported field type for {cls.__name__}.{name}")
    return cls(**kwargs)
