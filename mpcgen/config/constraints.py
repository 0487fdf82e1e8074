"""The constraint keys of a controller table: ``y_min``/``y_max``, ``du_min``/``du_max``,
``Rd`` and the ``[[controllers.NAME.constraint]]`` tables (read by :mod:`mpcgen.config`)."""

from __future__ import annotations

from typing import Any

import numpy as np

from mpcgen.config.readers import ConfigError, check_keys, integer, matrix, positive, vector, weight
from mpcgen.config.types import Constraint


def _finite_nonneg(key: str, v) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) or v < 0:
        raise ConfigError(key, v, "a finite number >= 0")
    return float(v)


def _bound_pair(key: str, t: dict, lo: str, hi: str, n: int):
    """Optional lower/upper bound vectors of length n: (None, None) when both are absent,
    else arrays with an absent side at -inf / +inf."""
    if lo not in t and hi not in t:
        return None, None
    a = vector(f"{key}.{lo}", t[lo], n) if lo in t else np.full(n, -np.inf)
    b = vector(f"{key}.{hi}", t[hi], n) if hi in t else np.full(n, np.inf)
    for i in range(n):
        if a[i] > b[i]:
            raise ConfigError(f"{key}.{lo}[{i}]", float(a[i]), f"<= {hi}[{i}] = {b[i]}")
    return a, b


def constraint_keys(key: str, t: dict, nx: int, nu: int, ny: int, N: int) -> dict:
    """The optional constraint keys of a controller (y_min/y_max, du_min/du_max, Rd and the
    [[constraint]] tables), as ControllerSpec keyword arguments (only those given)."""
    out: dict[str, Any] = {}
    y_min, y_max = _bound_pair(key, t, "y_min", "y_max", ny)
    du_min, du_max = _bound_pair(key, t, "du_min", "du_max", nu)
    if y_min is not None:
        out.update(y_min=y_min, y_max=y_max)
    if du_min is not None:
        out.update(du_min=du_min, du_max=du_max)
    if "y_soft" in t:
        v = t["y_soft"]
        if y_min is None:
            raise ConfigError(f"{key}.y_soft", v, "y_min or y_max beside it (the bounds made soft)")
        if not isinstance(v, list) or len(v) != ny or not all(isinstance(e, bool) for e in v):
            raise ConfigError(f"{key}.y_soft", v, f"a list of {ny} booleans (one per output)")
        l1 = _finite_nonneg(f"{key}.soft_l1", t.get("soft_l1", 0.0))
        rho = t.get("soft_weight", None)
        if rho is None and l1 == 0:
            raise ConfigError(f"{key}.soft_weight", None, "soft_weight or soft_l1 (or both) beside y_soft")
        # the QP's Hessian needs a positive slack weight: an exact L1 penalty alone gets a
        # quadratic one of 1e-6 of it
        rho = positive(f"{key}.soft_weight", rho) if rho is not None else 1e-6 * l1
        out.update(y_soft=np.array(v, bool), soft_weight=float(rho), soft_l1=float(l1))
    else:
        for k in ("soft_weight", "soft_l1"):
            if k in t:
                raise ConfigError(f"{key}.{k}", t[k], "y_soft beside it (which outputs are soft)")
    if "Rd" in t:
        out["Rd"] = weight(f"{key}.Rd", t["Rd"], nu, definite=False)
    tabs = t.get("constraint", [])
    if not isinstance(tabs, list):
        raise ConfigError(f"{key}.constraint", tabs, "an array of tables [[constraint]]")
    cons = []
    for i, c in enumerate(tabs):
        ck = f"{key}.constraint[{i}]"
        check_keys(ck, c, {"Ax", "Au", "lb", "ub", "steps", "soft"})
        if "Ax" not in c and "Au" not in c:
            raise ConfigError(f"{ck}.Ax", None, "Ax or Au (or both)")
        Ax = matrix(f"{ck}.Ax", c["Ax"]) if "Ax" in c else None
        Au = matrix(f"{ck}.Au", c["Au"]) if "Au" in c else None
        r = (Ax if Ax is not None else Au).shape[0]
        Ax = np.zeros((r, nx)) if Ax is None else Ax
        Au = np.zeros((r, nu)) if Au is None else Au
        if Ax.shape != (r, nx):
            raise ConfigError(f"{ck}.Ax", c["Ax"], f"a {r}x{nx} matrix ({nx} states)")
        if Au.shape != (r, nu):
            raise ConfigError(f"{ck}.Au", c["Au"], f"a {r}x{nu} matrix ({nu} inputs)")
        if "lb" not in c and "ub" not in c:
            raise ConfigError(f"{ck}.ub", None, "lb or ub (or both)")
        lb, ub = _bound_pair(ck, c, "lb", "ub", r)
        _row_scale(ck, c, Ax, Au, lb, ub)
        has_u = bool(np.any(Au != 0))
        first, last = (0, N - 1) if has_u else (1, N)
        what = "steps in 0..N-1 (Au is nonzero; u(k+N) is no move)" if has_u else \
            "steps in 1..N (Au is zero, and x(k) is not decided by the moves)"
        if "steps" in c:
            st = c["steps"]
            if not isinstance(st, list) or not st:
                raise ConfigError(f"{ck}.steps", st, "a non-empty list of " + what)
            for j, e in enumerate(st):
                integer(f"{ck}.steps[{j}]", e, first, last)
            steps = tuple(sorted(set(st)))
        else:
            steps = tuple(range(first, last + 1))
        if any(not first <= e <= last for e in steps):
            raise ConfigError(f"{ck}.steps", list(steps), what)
        soft = positive(f"{ck}.soft", c["soft"]) if "soft" in c else None
        cons.append(Constraint(Ax, Au, lb, ub, steps, soft))
    rows = sum(len(c.lb) * len(c.steps) for c in cons) + N * (
        (ny if y_min is not None else 0) + (nu if du_min is not None else 0))
    if rows > MAX_ROWS:
        raise ConfigError(f"{key}.constraint", f"{rows} inequality rows over the horizon",
                          f"at most {MAX_ROWS} (the rows of the tables times their steps, plus N * ny "
                          "for y bounds and N * nu for du bounds): check and build grow with them")
    if cons:
        out["constraints"] = tuple(cons)
    return out


# Inequality rows of one controller over its horizon: with 4000 rows `check` took 24 s and
# `build` 20 s on the project's loaded 2-core host (10,000 ran past 300 s).
MAX_ROWS = 4000
# A row's largest |entry| and its finite bounds: beyond them the condensed rows and the
# solver's tolerances (relative to 1 + |bound|) lose their meaning, or overflow into nan.
ROW_SCALE = (1e-9, 1e9)
MAX_ROW_BOUND = 1e12


def _row_scale(ck: str, c: dict, Ax: np.ndarray, Au: np.ndarray, lb: np.ndarray, ub: np.ndarray) -> None:
    """Each row's largest |entry| within ROW_SCALE, its finite bounds within +-MAX_ROW_BOUND."""
    lo, hi = ROW_SCALE
    for i in range(len(lb)):
        m = max(np.abs(Ax[i]).max(initial=0.0), np.abs(Au[i]).max(initial=0.0))
        if not lo <= m <= hi:
            name = "Ax" if "Ax" in c and np.abs(Ax[i]).max(initial=0.0) == m else "Au"
            raise ConfigError(f"{ck}.{name}[{i}]", (Ax[i] if name == "Ax" else Au[i]).tolist(),
                              f"a row whose largest |entry| is in [{lo:g}, {hi:g}] (scale the row and "
                              "its bounds)")
        for side, b in (("lb", lb), ("ub", ub)):
            if np.isfinite(b[i]) and abs(b[i]) > MAX_ROW_BOUND:
                raise ConfigError(f"{ck}.{side}[{i}]", float(b[i]), f"a bound within +-{MAX_ROW_BOUND:g} "
                                  "(or leave the side out)")
