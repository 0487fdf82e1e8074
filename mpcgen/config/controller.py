"""The ``[controllers.NAME]`` table: one controller's model, horizon, weights, bounds, law and
options, read into a :class:`~mpcgen.config.ControllerSpec` (its observer table by
:mod:`mpcgen.config.observer`, its constraint keys by :mod:`mpcgen.config.constraints`)."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np

from mpcgen.config import limits
from mpcgen.config.constraints import constraint_keys
from mpcgen.config.limits import MAX_DIM
from mpcgen.config.observer import observer_spec
from mpcgen.config.readers import ConfigError, check_keys, integer, positive, vector, weight
from mpcgen.config.region import region_table
from mpcgen.config.types import C_IDENT, C_KEYWORDS, NAMED_MODELS, ControllerSpec, Law, MatrixModel
from mpcgen.models import model_from_table

_CONTROLLER_KEYS = {
    "model", "Ts", "N", "Q", "R", "u_min", "u_max", "u_ref", "law", "qp_max_iter", "input_guard",
    "optimize", "terminal", "y_min", "y_max", "du_min", "du_max", "Rd", "constraint", "observer", "region",
    "Nc", "move_blocks", "y_soft", "soft_weight", "soft_l1",
}
def _model(key: str, v: Any, base: Path) -> tuple[str | MatrixModel, int, int, int]:
    if isinstance(v, str):
        if v not in NAMED_MODELS:
            raise ConfigError(key, v, f"one of {sorted(NAMED_MODELS)} or a [{key}] table")
        lab = NAMED_MODELS[v]
        return v, len(lab["states"]), len(lab["inputs"]), len(lab["outputs"])
    m = model_from_table(key, v, base)
    for mat, dim, what in (("A", m.A.shape[0], "states"), ("B", m.B.shape[1], "inputs"),
                           ("C", m.C.shape[0], "outputs")):
        if dim > MAX_DIM:
            raise ConfigError(f"{key}.{mat}", f"{dim} {what}", f"at most {MAX_DIM} {what}")
    return m, m.A.shape[0], m.B.shape[1], m.C.shape[0]


def _terminal(key: str, v: Any, nx: int) -> str | np.ndarray:
    if v == "dare":
        return "dare"
    if isinstance(v, str) or not isinstance(v, list):
        raise ConfigError(key, v, f'"dare" or a {nx}x{nx} positive semi-definite matrix (a list: its diagonal)')
    return weight(key, v, nx, definite=False)


def controller_spec(name: str, t: Any, has_vehicle: bool, base: Path) -> ControllerSpec:
    """The controller ``name`` of table ``t`` (``has_vehicle``: the config has [vehicle];
    ``base``: the folder model files are found in)."""
    key = f"controllers.{name}"
    if not C_IDENT.fullmatch(name) or name in C_KEYWORDS:
        raise ConfigError(key, name, "a controller name that is a C identifier")
    check_keys(key, t, _CONTROLLER_KEYS, {"Ts", "N", "Q", "R", "u_min", "u_max", "model"})
    model, nx, nu, ny = _model(f"{key}.model", t["model"], base)
    if isinstance(model, str) and not has_vehicle:
        raise ConfigError(f"{key}.model", model, "a [vehicle] table, which a named model needs")
    Ts = positive(f"{key}.Ts", t["Ts"])
    N = integer(f"{key}.N", t["N"], 1, limits.MAX_HORIZON)
    Q = weight(f"{key}.Q", t["Q"], ny, definite=False)
    # R may be only semi-definite when a positive definite rate weight Rd is given (the
    # Hessian is then positive definite through the move differences)
    R = weight(f"{key}.R", t["R"], nu, definite="Rd" not in t)
    u_min = limits.bounds(f"{key}.u_min", vector(f"{key}.u_min", t["u_min"], nu))
    u_max = limits.bounds(f"{key}.u_max", vector(f"{key}.u_max", t["u_max"], nu))
    for i in range(nu):
        if u_min[i] > u_max[i]:
            raise ConfigError(f"{key}.u_min[{i}]", float(u_min[i]), f"<= u_max[{i}] = {u_max[i]}")
    if "u_ref" in t:
        u_ref = vector(f"{key}.u_ref", t["u_ref"], nu)
    elif isinstance(model, MatrixModel) and model.u_op is not None:
        u_ref = model.u_op.copy()  # a CasADi model's operating (trim) input
    else:
        u_ref = np.zeros(nu)
    for i in range(nu):
        if not u_min[i] <= u_ref[i] <= u_max[i]:
            raise ConfigError(
                f"{key}.u_ref[{i}]", float(u_ref[i]), f"within [{u_min[i]}, {u_max[i]}]"
            )
    law_v = t.get("law", "qp")
    try:
        law = Law(law_v)
    except ValueError:
        raise ConfigError(f"{key}.law", law_v, '"explicit", "qp" or "pwa"') from None
    nz = N * nu
    limits.sizes(key, N, nx, nu, ny)
    qp_max_iter = integer(f"{key}.qp_max_iter", t.get("qp_max_iter", default_max_iter(nz)), 1,
                           limits.MAX_ITER_CAP)
    guard = positive(f"{key}.input_guard", t.get("input_guard", 1e6))
    optimize = t.get("optimize", "speed")
    if optimize not in ("speed", "size"):
        raise ConfigError(f"{key}.optimize", optimize, '"speed" or "size"')
    terminal = _terminal(f"{key}.terminal", t["terminal"], nx) if "terminal" in t else None
    extra = constraint_keys(key, t, nx, nu, ny, N)
    blocks = move_blocks(key, t, N)
    if blocks is not None:
        extra["move_blocks"] = blocks
    if "Rd" in t and np.linalg.eigvalsh(R).min() <= 1e-12 * max(1.0, float(np.abs(R).max())):
        if np.linalg.eigvalsh(extra["Rd"]).min() <= 1e-12 * max(1.0, float(np.abs(extra["Rd"]).max())):
            raise ConfigError(f"{key}.R", t["R"], "a positive definite matrix (or a positive definite Rd)")
    if extra and law is not Law.QP:
        raise ConfigError(f"{key}.law", law.value,
                          '"qp" (output, rate and general constraints, Rd and move blocking need the QP law)')
    if law is Law.PWA and optimize == "size":
        raise ConfigError(f"{key}.optimize", optimize, '"speed" (law "pwa" reads the speed route\'s gains)')
    if extra and optimize == "size":
        raise ConfigError(f"{key}.optimize", optimize,
                          '"speed" (output, rate and general constraints, Rd and move blocking use the dense form)')
    if extra and "qp_max_iter" not in t:
        m = sum(2 * c.Ax.shape[0] * len(c.steps) for c in extra.get("constraints", ()))
        if extra.get("y_soft") is not None:  # a soft output's two rows and its slack's sign
            m += 6 * N * int(np.sum(extra["y_soft"]))
        qp_max_iter = 4 * nu * (len(blocks) if blocks else N) + 2 * m + 10
    obs = None
    if "observer" in t:
        obs = observer_spec(f"{key}.observer", t["observer"], nx, nu, ny)
    if obs is not None and isinstance(model, MatrixModel) and model.discrete:
        raise ConfigError(f"{key}.observer", t["observer"], "a continuous-time model (not discrete = true)")
    if obs is not None and obs.nd:  # the MPC's state is [x; d]: the rows and P read x only
        pad = np.zeros((1, obs.nd))
        extra["constraints"] = tuple(dataclasses.replace(c, Ax=np.hstack([c.Ax, np.repeat(pad, len(c.Ax), 0)]))
                                     for c in extra.get("constraints", ()))
        if not extra["constraints"]:
            del extra["constraints"]
        if isinstance(terminal, np.ndarray):
            terminal = np.pad(terminal, ((0, obs.nd), (0, obs.nd)))
    return ControllerSpec(
        name=name, Ts=Ts, N=N, Q=Q, R=R, u_min=u_min, u_max=u_max, u_ref=u_ref, law=law,
        model=model, nx=nx + (obs.nd if obs else 0), nu=nu, ny=ny, qp_max_iter=qp_max_iter,
        input_guard=guard, optimize=optimize, terminal=terminal, observer=obs, **extra,
        region=_region(f"{key}.region", t, nx + (obs.nd if obs else 0), nu, ny),
    )


def _region(key: str, t: dict, nx: int, nu: int, ny: int) -> dict | None:
    """The keys of ``[controllers.NAME.region]`` (:mod:`mpcgen.config.region`), or None."""
    return region_table(key, t["region"], nx, nu, ny) if "region" in t else None


def move_blocks(key: str, t: dict, N: int) -> tuple[int, ...] | None:
    """The move blocking of ``Nc`` or ``move_blocks`` (None: neither given)."""
    if "Nc" in t and "move_blocks" in t:
        raise ConfigError(f"{key}.Nc", t["Nc"], "either Nc or move_blocks, not both")
    if "Nc" in t:
        Nc = integer(f"{key}.Nc", t["Nc"], 1, N)
        return (1,) * (Nc - 1) + (N - Nc + 1,)
    if "move_blocks" not in t:
        return None
    v = t["move_blocks"]
    if not isinstance(v, list) or not v:
        raise ConfigError(f"{key}.move_blocks", v, f"a non-empty list of block lengths summing to N = {N}")
    for j, e in enumerate(v):
        integer(f"{key}.move_blocks[{j}]", e, 1, N)
    if sum(v) != N:
        raise ConfigError(f"{key}.move_blocks", v, f"block lengths summing to N = {N} (they sum to {sum(v)})")
    return tuple(v)


def default_max_iter(nz: int) -> int:
    """The default ``qp_max_iter`` of a QP of nz variables: 6 nz + 10, a margin of 30 % or
    more over the cold-start iterations seen on ill-conditioned problems (4 nz + 10 fell
    short there: docs/reliability.md)."""
    return 6 * nz + 10
