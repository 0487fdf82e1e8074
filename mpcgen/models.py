"""Continuous-time models: the nonlinear quadrotor in CasADi and its linear subsystems.

The three MPC models are not retyped from the paper's (35)-(38): they are obtained by
linearising the nonlinear model (17)-(24) at hover with CasADi's Jacobian, under the paper's
assumptions (26) (no drag, no rotor gyroscopics), and then split into the altitude, x-y and
attitude subsystems. A model given as matrices in the config passes through unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from .config import NAMED_MODELS, ControllerSpec, MatrixModel, Vehicle

# Order of the 12 states of (24) and of the inputs U of (23).
STATES = ("x", "y", "z", "xdot", "ydot", "zdot", "phi", "theta", "psi", "p", "q", "r")
INPUTS = ("U1", "U2", "U3", "U4")


@dataclass(frozen=True)
class LinearModel:
    """``xdot = A x + B u + c``, ``y = C x`` (continuous time)."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    c: np.ndarray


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
    (26). Returns ``A = df/dX``, ``B = df/dU`` and ``c = f0 - A X0 - B U0`` with X0 = 0 and
    U0 = (m g, 0, 0, 0), so that ``Xdot ≈ A X + B U + c`` with U the absolute thrust.
    """
    f = quadrotor_dynamics(vehicle, inertia=vehicle.model_inertia, drag=False, gyro=False)
    X = ca.SX.sym("X", 12)
    U = ca.SX.sym("U", 4)
    xdot = f(X, U, 0, ca.DM.zeros(3))
    jac = ca.Function("hover_jacobian", [X, U], [ca.jacobian(xdot, X), ca.jacobian(xdot, U), xdot])
    X0 = np.zeros(12)
    U0 = np.array([vehicle.mass * vehicle.g, 0.0, 0.0, 0.0])
    A, B, f0 = (np.array(v, dtype=float) for v in jac(X0, U0))
    c = f0.ravel() - A @ X0 - B @ U0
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
        return LinearModel(m.A.copy(), m.B.copy(), m.C.copy(), m.affine.copy())
    if vehicle is None:  # config validation already rejects this
        raise ValueError(f"controller {spec.name!r}: a named model needs a [vehicle] table")
    lab = NAMED_MODELS[spec.model]
    full = {"zdot": "zdot", "xdot": "xdot", "ydot": "ydot"}
    rename = lambda s: _FULL_NAMES.get(s, full.get(s, s))  # noqa: E731
    lin = linearise_at_hover(vehicle)
    return _pick(
        lin,
        [rename(s) for s in lab["states"]],
        [rename(u) for u in lab["inputs"]],
        [rename(o) for o in lab["outputs"]],
    )
