"""Frames of the flight stack: body <-> world rotations at the measured yaw.

The x-y MPC's inputs are world-frame tilts (``x'' = g theta_w``, ``y'' = -g phi_w`` for any
yaw); the attitude MPC and the IMU work in the body frame. These are the scalar formulas the
generated flight C (``NAME_flight.c``) evaluates, in the same order.
"""

from __future__ import annotations

import math

import numpy as np


def rotation(phi: float, theta: float, psi: float) -> np.ndarray:
    """R_L of the paper's (7) (body -> inertial, ZYX Euler angles) as a numpy array."""
    cf, sf = np.cos(phi), np.sin(phi)
    ct, st = np.cos(theta), np.sin(theta)
    cp, sp = np.cos(psi), np.sin(psi)
    return np.array([
        [cp * ct, cp * st * sf - sp * cf, cp * st * cf + sp * sf],
        [sp * ct, sp * st * sf + cp * cf, sp * st * cf - cp * sf],
        [-st, ct * sf, ct * cf],
    ])


def world_acceleration(phi: float, theta: float, psi: float, f, g: float) -> np.ndarray:
    """The accelerometer's specific force ``f`` (body frame) as the world-frame acceleration
    ``R(phi, theta, psi) f - g e3``, row by row as the flight C sums it."""
    R = rotation(phi, theta, psi)
    out = np.empty(3)
    for i in range(3):
        out[i] = R[i, 0] * f[0] + R[i, 1] * f[1] + R[i, 2] * f[2]
    out[2] -= g
    return out


def to_world(theta: float, phi: float, yaw: float) -> tuple[float, float]:
    """Body pitch and roll as the x-y model's world-frame inputs at ``yaw``."""
    c, s = math.cos(yaw), math.sin(yaw)
    return c * theta + s * phi, -s * theta + c * phi


def to_body(theta_w: float, phi_w: float, yaw: float) -> tuple[float, float]:
    """World-frame tilts (the x-y MPC's moves) as body pitch and roll at ``yaw``."""
    c, s = math.cos(yaw), math.sin(yaw)
    return c * theta_w - s * phi_w, s * theta_w + c * phi_w


def tilt_command(theta_w: float, phi_w: float, yaw: float, fz: float,
                 g: float) -> tuple[float, float]:
    """``sim.tilt_inversion``: the x-y MPC's world-frame moves, read as the horizontal
    accelerations ``(g theta_w, -g phi_w)`` its model gives them, as the body pitch and roll
    that point a thrust of vertical component ``fz`` (m/s^2) along them: with ``f`` the
    acceleration in the yaw frame, ``theta = atan2(f_x, fz)``,
    ``phi = atan2(-f_y, sqrt(f_x^2 + fz^2))`` (ZYX Euler angles). Under tilt compensation
    the vehicle then accelerates by ``(g theta_w, -g phi_w)`` exactly at any tilt, which the
    linear model assumes; to first order it is :func:`to_body`."""
    c, s = math.cos(yaw), math.sin(yaw)
    ax, ay = g * theta_w, -g * phi_w
    fx, fy = c * ax + s * ay, -s * ax + c * ay
    return math.atan2(fx, fz), math.atan2(-fy, math.sqrt(fx * fx + fz * fz))


def tilt_measured(theta: float, phi: float, yaw: float, fz: float,
                  g: float) -> tuple[float, float]:
    """The inverse of :func:`tilt_command`: a measured body pitch and roll as the x-y model's
    world-frame inputs (the horizontal acceleration a thrust of vertical component ``fz``
    gives at that attitude, over ``g``); to first order it is :func:`to_world`."""
    c, s = math.cos(yaw), math.sin(yaw)
    fx = fz * math.tan(theta)
    fy = -fz * math.tan(phi) / math.cos(theta)
    ax, ay = c * fx - s * fy, s * fx + c * fy
    return ax / g, -ay / g
