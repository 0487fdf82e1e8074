"""Models: the nonlinear quadrotor in CasADi, its linear subsystems, and the user's models.

The three MPC models are not retyped from the paper's (35)-(38): they are obtained by
linearising the nonlinear model (17)-(24) at hover with CasADi's Jacobian, under the paper's
assumptions (26) (no drag, no rotor gyroscopics), and then split into the altitude, x-y and
attitude subsystems.

A ``[controllers.NAME.model]`` table is read here (:func:`model_from_table`): either matrices
(continuous or, with ``discrete = true``, discrete time, optional ``D``), or a CasADi function
``(x, u) -> xdot[, y]`` -- from a file saved with ``Function.save`` (``casadi = "PATH"``) or
returned by a Python function (``python = "module:function"``), both loaded by
:mod:`mpcgen.user_code` (code runs only with the config's opt-in) -- linearised by CasADi's
Jacobians at the operating point ``x_op``, ``u_op`` (the trim input, found with IPOPT, when
``u_op`` is left out). Either way the result is a :class:`~mpcgen.config.MatrixModel`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from mpcgen.config.readers import ConfigError, check_keys, matrix, vector
from mpcgen.config.types import C_IDENT, NAMED_MODELS, ControllerSpec, MatrixModel, ObserverSpec, Vehicle
from mpcgen.exact import mul
from mpcgen.user_code import load_function

# Order of the 12 states of (24) and of the inputs U of (23).
STATES = ("x", "y", "z", "xdot", "ydot", "zdot", "phi", "theta", "psi", "p", "q", "r")
INPUTS = ("U1", "U2", "U3", "U4")


@dataclass(frozen=True)
class LinearModel:
    """``xdot = A x + B u + c``, ``y = C x + D u + e`` (continuous time; D and e default to 0)."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    c: np.ndarray
    D: np.ndarray | None = None
    e: np.ndarray | None = None


def quadrotor_dynamics(
    vehicle: Vehicle, *, inertia=None, drag: bool = True, gyro: bool = True
) -> ca.Function:
    """The nonlinear rigid-body quadrotor ``f(X, U, omega_gamma, F_ext) -> Xdot``.

    Paper (17)-(22) with the Euler-angle kinematics (10) inverted, so the state carries
    body rates p, q, r. ``omega_gamma`` is the residual rotor speed (14) (rad/s) feeding the
    gyroscopic moment; ``F_ext`` an external force in the inertial frame (wind).

    Parameters
    ----------
    vehicle : Vehicle
        Physical parameters.
    inertia : sequence of 3 floats, optional
        Principal inertia; defaults to ``vehicle.inertia`` (the plant's).
    drag, gyro : bool
        Include the drag terms k_d^L, k_d^R and the rotor gyroscopic term.
    """
    J = np.asarray(inertia if inertia is not None else vehicle.inertia, dtype=float)
    m, g = vehicle.mass, vehicle.g
    X = ca.SX.sym("X", 12)
    U = ca.SX.sym("U", 4)
    wg = ca.SX.sym("omega_gamma")
    Fe = ca.SX.sym("F_ext", 3)
    vel = X[3:6]
    phi, th, psi = X[6], X[7], X[8]
    p, q, r = X[9], X[10], X[11]
    cph, sph, cth, sth, cps, sps = ca.cos(phi), ca.sin(phi), ca.cos(th), ca.sin(th), ca.cos(psi), ca.sin(psi)
    kdl = np.asarray(vehicle.drag_linear) if drag else np.zeros(3)
    kdr = np.asarray(vehicle.drag_angular) if drag else np.zeros(3)
    IR = vehicle.rotor_inertia if gyro else 0.0
    # (17)-(19): thrust along z_b rotated by R_L (7), gravity, linear drag.
    acc = ca.vertcat(
        U[0] / m * (cps * sth * cph + sps * sph),
        U[0] / m * (sps * sth * cph - cps * sph),
        U[0] / m * (cth * cph) - g,
    ) - kdl * vel / m + Fe / m
    # (10) inverted: eta_dot = R_R^-1 gamma.
    eta_dot = ca.vertcat(
        p + sph * sth / cth * q + cph * sth / cth * r,
        cph * q - sph * r,
        sph / cth * q + cph / cth * r,
    )
    # (20)-(22): Euler's equations with gyroscopic moment (15) and rotational drag.
    Jx, Jy, Jz = J
    rates_dot = ca.vertcat(
        U[1] / Jx + (Jy - Jz) / Jx * q * r - IR * wg / Jx * q - kdr[0] / Jx * p,
        U[2] / Jy + (Jz - Jx) / Jy * p * r + IR * wg / Jy * p - kdr[1] / Jy * q,
        U[3] / Jz + (Jx - Jy) / Jz * p * q - kdr[2] / Jz * r,
    )
    Xdot = ca.vertcat(vel, acc, eta_dot, rates_dot)
    return ca.Function("quadrotor", [X, U, wg, Fe], [Xdot], ["X", "U", "omega_gamma", "F_ext"], ["Xdot"])


def linearise_at_hover(vehicle: Vehicle) -> LinearModel:
    """Jacobians of the controller model at hover, in affine form with absolute inputs.

    Uses the controller's inertia (``vehicle.model_inertia``) and the paper's assumptions
    (26), except that with ``vehicle.model_drag`` the linear drag terms are kept. Returns
    ``A = df/dX``, ``B = df/dU`` and ``c = f0 - A X0 - B U0`` with X0 = 0 and
    U0 = (m g, 0, 0, 0), so that ``Xdot ≈ A X + B U + c`` with U the absolute thrust.
    """
    f = quadrotor_dynamics(vehicle, inertia=vehicle.model_inertia, drag=vehicle.model_drag, gyro=False)
    X = ca.SX.sym("X", 12)
    U = ca.SX.sym("U", 4)
    xdot = f(X, U, 0, ca.DM.zeros(3))
    jac = ca.Function("hover_jacobian", [X, U], [ca.jacobian(xdot, X), ca.jacobian(xdot, U), xdot])
    X0 = np.zeros(12)
    U0 = np.array([vehicle.mass * vehicle.g, 0.0, 0.0, 0.0])
    A, B, f0 = (np.array(v, dtype=float) for v in jac(X0, U0))
    c = f0.ravel() - mul(A, X0) - mul(B, U0)
    return LinearModel(A, B, np.eye(12), c)


def _pick(lin: LinearModel, states, inputs, outputs) -> LinearModel:
    """Subsystem of the 12-state linearisation. An input that is a state of the full model
    (theta, phi for the x-y loop) is taken from the columns of A."""
    si = [STATES.index(s) for s in states]
    full_BU = np.hstack([lin.A, lin.B])  # derivative w.r.t. [X, U]
    names = STATES + INPUTS
    ui = [names.index(u) for u in inputs]
    A = lin.A[np.ix_(si, si)]
    B = full_BU[np.ix_(si, ui)]
    C = np.zeros((len(outputs), len(states)))
    for k, o in enumerate(outputs):
        C[k, list(states).index(o)] = 1.0
    # The affine term of a subsystem: with the other states and inputs at their hover
    # values, c_sub = c[si] + (coupling to inputs at hover) -- only thrust has a nonzero
    # hover value, and it enters the altitude subsystem as its own input.
    return LinearModel(A, B, C, lin.c[si].copy())


# Mapping from the subsystem labels in NAMED_MODELS to the full model's names.
_FULL_NAMES = {"p": "p", "q": "q", "r": "r", "theta_d": "theta", "phi_d": "phi"}


def continuous_model(spec: ControllerSpec, vehicle: Vehicle | None) -> LinearModel:
    """The continuous-time linear model of one controller."""
    if isinstance(spec.model, MatrixModel):
        m = spec.model
        if m.discrete:
            raise ValueError(f"controller {spec.name!r}: its model is given in discrete time")
        return LinearModel(m.A.copy(), m.B.copy(), m.C.copy(), m.affine.copy(),
                           None if m.D is None else m.D.copy(),
                           None if m.y_offset is None else m.y_offset.copy())
    if vehicle is None:  # config validation already rejects this
        raise ValueError(f"controller {spec.name!r}: a named model needs a [vehicle] table")
    if spec.model == "quadrotor.attitude_lag":
        return _with_motor_lag(_named_model("quadrotor.attitude", vehicle), vehicle.motor_tau)
    return _named_model(spec.model, vehicle)


def _with_motor_lag(lin: LinearModel, tau: float) -> LinearModel:
    """``lin`` driven through a first-order lag of time constant ``tau`` on each input: states
    ``[x; u_act]``, ``u_act' = (u - u_act) / tau``."""
    n, m = lin.B.shape
    A = np.zeros((n + m, n + m))
    A[:n, :n], A[:n, n:] = lin.A, lin.B
    A[n:, n:] = -np.eye(m) / tau
    B = np.vstack([np.zeros((n, m)), np.eye(m) / tau])
    C = np.hstack([lin.C, np.zeros((lin.C.shape[0], m))])
    return LinearModel(A, B, C, np.concatenate([lin.c, np.zeros(m)]))


def _named_model(name: str, vehicle: Vehicle) -> LinearModel:
    lab = NAMED_MODELS[name]
    full = {"zdot": "zdot", "xdot": "xdot", "ydot": "ydot"}
    rename = lambda s: _FULL_NAMES.get(s, full.get(s, s))
    lin = linearise_at_hover(vehicle)
    return _pick(
        lin,
        [rename(s) for s in lab["states"]],
        [rename(u) for u in lab["inputs"]],
        [rename(o) for o in lab["outputs"]],
    )


# ------------------------------------------------------------------------------------------
# The [controllers.NAME.model] table


_MATRIX_KEYS = {"A", "B", "C", "D", "affine", "discrete", "states", "inputs", "outputs"}
_FUNCTION_KEYS = {"casadi", "python", "x_op", "u_op", "C", "D", "states", "inputs", "outputs"}


def model_from_table(key: str, t: Any, base: Path) -> MatrixModel:
    """Read a model table: matrices, or a CasADi function linearised at its operating point.

    ``key`` is the table's key path (for errors), ``base`` the folder that relative paths
    and Python modules are found in.

    Raises
    ------
    ConfigError
        On any invalid entry, a function that cannot be loaded or has the wrong signature,
        and an operating point with no trim input.
    """
    if isinstance(t, dict) and ("casadi" in t or "python" in t):
        return _function_model(key, t, base)
    check_keys(key, t, _MATRIX_KEYS, {"A", "B", "C"})
    A, B, C = (matrix(f"{key}.{m}", t[m]) for m in "ABC")
    n = A.shape[0]
    if A.shape != (n, n):
        raise ConfigError(f"{key}.A", t["A"], f"a square matrix (got {A.shape[0]}x{A.shape[1]})")
    if B.shape[0] != n:
        raise ConfigError(f"{key}.B", t["B"], f"{n} rows, as A has {n} states")
    if C.shape[1] != n:
        raise ConfigError(f"{key}.C", t["C"], f"{n} columns, as A has {n} states")
    c = vector(f"{key}.affine", t["affine"], n) if "affine" in t else np.zeros(n)
    D = _feedthrough(key, t, C.shape[0], B.shape[1])
    discrete = t.get("discrete", False)
    if not isinstance(discrete, bool):
        raise ConfigError(f"{key}.discrete", discrete, "true or false")
    return MatrixModel(A, B, C, c, D=D, discrete=discrete,
                       names=_names(key, t, n, B.shape[1], C.shape[0]))


def _feedthrough(key: str, t: dict, ny: int, nu: int) -> np.ndarray | None:
    if "D" not in t:
        return None
    D = matrix(f"{key}.D", t["D"])
    if D.shape != (ny, nu):
        raise ConfigError(f"{key}.D", t["D"], f"a {ny}x{nu} matrix (outputs x inputs)")
    return D


def _names(key: str, t: dict, nx: int, nu: int, ny: int) -> dict[str, tuple[str, ...]]:
    out = {}
    for k, n in (("states", nx), ("inputs", nu), ("outputs", ny)):
        if k not in t:
            continue
        v = t[k]
        if (not isinstance(v, list) or len(v) != n
                or not all(isinstance(e, str) and C_IDENT.fullmatch(e) for e in v)):
            raise ConfigError(f"{key}.{k}", v, f"a list of {n} names made of letters, digits and _")
        if len(set(v)) != n:
            raise ConfigError(f"{key}.{k}", v, "distinct names")
        out[k] = tuple(v)
    return out


def _signature(key: str, f: ca.Function) -> tuple[int, int, int | None]:
    """nx, nu and ny (None without a second output) of ``f: (x, u) -> xdot[, y]``."""
    ok = f.n_in() == 2 and f.n_out() in (1, 2) and all(
        f.size2_in(i) == 1 for i in range(2)) and all(f.size2_out(i) == 1 for i in range(f.n_out()))
    nx, nu = (f.size1_in(0), f.size1_in(1)) if ok else (0, 0)
    if not ok or f.size1_out(0) != nx or nx == 0 or nu == 0:
        sig = f"({', '.join(f'{f.name_in(i)}[{f.size1_in(i)}x{f.size2_in(i)}]' for i in range(f.n_in()))})"
        raise ConfigError(key, f"{f.name()}{sig} -> {f.n_out()} output(s)",
                          "a casadi.Function (x, u) -> xdot[, y] of column vectors, xdot as long as x")
    return nx, nu, (f.size1_out(1) if f.n_out() == 2 else None)


def trim_input(f: ca.Function, x_op: np.ndarray, nu: int) -> tuple[np.ndarray, float]:
    """The input that makes ``x_op`` an equilibrium: the least-squares
    solution of ``f(x_op, u) = 0`` found by IPOPT, refined by Gauss-Newton steps with
    CasADi's Jacobian. Returns ``(u, max |f(x_op, u)|)``; a residual that does not vanish
    means there is no trim input."""
    u = ca.MX.sym("u", nu)
    r = f(ca.DM(x_op), u)
    if isinstance(r, (list, tuple)):
        r = r[0]
    solver = ca.nlpsol("trim", "ipopt", {"x": u, "f": 0.5 * ca.sumsqr(r)},
                       {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                        "ipopt.tol": 1e-14, "ipopt.max_iter": 500})
    with np.errstate(all="ignore"):
        z = np.array(solver(x0=np.zeros(nu))["x"], dtype=float).ravel()
    res_jac = ca.Function("trim_res", [u], [r, ca.jacobian(r, u)])
    for _ in range(5):  # Gauss-Newton polish to double precision
        res, J = (np.array(v, dtype=float) for v in res_jac(z))
        step = np.linalg.lstsq(J, -res.ravel(), rcond=None)[0]
        if not np.all(np.isfinite(step)):
            break
        z = z + step
    res = np.array(res_jac(z)[0], dtype=float).ravel()
    return z, float(np.abs(res).max()) if np.all(np.isfinite(res)) else float("inf")


def linearise(f: ca.Function, x_op: np.ndarray, u_op: np.ndarray):
    """Jacobians of ``f: (x, u) -> xdot[, y]`` at the operating point, in affine form.

    Returns ``A, B, c, C, D, e`` with ``xdot ≈ A x + B u + c`` and ``y ≈ C x + D u + e`` in
    absolute coordinates (``c = f0 - A x_op - B u_op``, likewise ``e``); ``C, D, e`` are None
    when ``f`` has no second output.
    """
    nx, nu = f.size1_in(0), f.size1_in(1)
    x, u = ca.MX.sym("x", nx), ca.MX.sym("u", nu)
    outs = f(x, u)
    outs = list(outs) if isinstance(outs, (list, tuple)) else [outs]
    exprs = []
    for o in outs:
        exprs += [o, ca.jacobian(o, x), ca.jacobian(o, u)]
    vals = [np.array(v, dtype=float) for v in ca.Function("lin", [x, u], exprs)(x_op, u_op)]
    f0, A, B = vals[0].ravel(), vals[1], vals[2]
    c = f0 - mul(A, x_op) - mul(B, u_op)
    if len(outs) == 1:
        return A, B, c, None, None, None
    y0, C, D = vals[3].ravel(), vals[4], vals[5]
    return A, B, c, C, D, y0 - mul(C, x_op) - mul(D, u_op)


def _function_model(key: str, t: dict, base: Path) -> MatrixModel:
    check_keys(key, t, _FUNCTION_KEYS)
    f, source = load_function(key, t, base)
    nx, nu, ny = _signature(f"{key}.{'casadi' if 'casadi' in t else 'python'}", f)
    x_op = vector(f"{key}.x_op", t["x_op"], nx) if "x_op" in t else np.zeros(nx)
    if "u_op" in t:
        u_op = vector(f"{key}.u_op", t["u_op"], nu)
    else:
        u_op, res = trim_input(f, x_op, nu)
        scale = 1.0 + float(np.abs(np.array(f(x_op, np.zeros(nu))[0] if f.n_out() > 1
                                             else f(x_op, np.zeros(nu)), dtype=float)).max())
        if not res <= 1e-9 * scale:
            raise ConfigError(f"{key}.x_op", x_op.tolist(),
                              f"an equilibrium for some input (no u makes f(x_op, u) = 0: the "
                              f"smallest |xdot| is {res:.3g}, at u = {np.round(u_op, 6).tolist()}); "
                              "give u_op to linearise off equilibrium")
    with np.errstate(all="ignore"):
        A, B, c, C, D, e = linearise(f, x_op, u_op)
    for nm, M in (("A", A), ("B", B), ("c", c)) + ((("C", C), ("D", D)) if C is not None else ()):
        if not np.all(np.isfinite(M)):
            raise ConfigError(key, source, f"a function with finite Jacobians at the operating point ({nm})")
    if ny is None:
        if "C" not in t:
            raise ConfigError(f"{key}.C", None, "a value (the function has no output y, so C is required)")
        C = matrix(f"{key}.C", t["C"])
        if C.shape[1] != nx:
            raise ConfigError(f"{key}.C", t["C"], f"{nx} columns, as the function has {nx} states")
        D = _feedthrough(key, t, C.shape[0], nu)
        e = np.zeros(C.shape[0])
    else:
        for k in ("C", "D"):
            if k in t:
                raise ConfigError(f"{key}.{k}", t[k], "no value: the function's second output y gives it")
    return MatrixModel(A, B, C, c, D=D if D is not None and np.any(D != 0) else None,
                       y_offset=e if np.any(e != 0) else None, names=_names(key, t, nx, nu, C.shape[0]),
                       source=source, function=f, x_op=x_op, u_op=u_op)


def augment(model: LinearModel, obs: ObserverSpec | None) -> LinearModel:
    """The model with the constant disturbance states of its observer (``mpcgen.observer``):
    ``"input"``: ``xdot = A x + B (u + d)``; ``"output"``: ``y = C x + d``."""
    if obs is None or obs.nd == 0:
        return model
    n, m = model.B.shape
    p = model.C.shape[0]
    nd = obs.nd
    A = np.zeros((n + nd, n + nd))
    A[:n, :n] = model.A
    B = np.vstack([model.B, np.zeros((nd, m))])
    C = np.hstack([model.C, np.zeros((p, nd))])
    if obs.disturbance == "input":
        A[:n, n:] = model.B
    else:
        C[:, n:] = np.eye(p)
    return LinearModel(A, B, C, np.concatenate([model.c, np.zeros(nd)]), model.D, model.e)
