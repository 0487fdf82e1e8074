"""The inverted pendulum on a cart of the public linear-MPC code-generation benchmark.

States x = (p, v, theta, omega): cart position (m) and velocity, pole angle from upright
(rad) and rate; input u: the scaled force on the cart (100 u N); outputs y = (p, theta).
Parameters: cart mass M = 1, pole mass m = 1, pole length l = 0.5, damping 10, g = 9.81.

``configs/cartpole.casadi`` is :func:`dynamics` saved with ``Function.save``; regenerate it
with ``python configs/cartpole_model.py``.
"""

from pathlib import Path

import casadi as ca

M, m, l, damping, scale, g = 1.0, 1.0, 0.5, 10.0, 100.0, 9.81


def dynamics() -> ca.Function:
    """``(x, u) -> (xdot, y)`` of the cart-pole."""
    x, u = ca.SX.sym("x", 4), ca.SX.sym("u", 1)
    v, th, om = x[1], x[2], x[3]
    f = scale * u[0] - damping * v - m * l * om**2 * ca.sin(th)
    vdot = (f + m * g * ca.sin(th) * ca.cos(th)) / (M + m * ca.sin(th) ** 2)
    omdot = (g * ca.sin(th) + f * ca.cos(th) / (M + m)) / (l - m * l * ca.cos(th) ** 2 / (M + m))
    xdot = ca.vertcat(v, vdot, om, omdot)
    return ca.Function("cartpole", [x, u], [xdot, ca.vertcat(x[0], th)], ["x", "u"], ["xdot", "y"])


if __name__ == "__main__":
    dynamics().save(str(Path(__file__).with_name("cartpole.casadi")))
