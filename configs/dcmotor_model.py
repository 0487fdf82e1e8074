"""A DC motor position servo with Coulomb friction (a small laboratory servo, QUBE-class).

States x = (theta, omega, i): shaft angle (rad), speed (rad/s), armature current (A);
input u: the armature voltage (V); output y = theta. The friction torque Tc tanh(omega /
omega_s) is smooth, so CasADi's Jacobian at rest gives the viscous slope Tc / omega_s; the
SIL flies the full nonlinear model.
"""

import casadi as ca

J = 4.0e-5  # kg m^2, rotor and load disc
b = 1.0e-6  # N m s, viscous friction
Tc = 5.0e-4  # N m, Coulomb friction
omega_s = 20.0  # rad/s, the speed over which the friction torque builds up
K = 0.042  # N m/A = V s/rad, torque and back-EMF constant
Ra = 8.4  # Ohm
La = 1.16e-3  # H


def dynamics() -> ca.Function:
    """``(x, u) -> (xdot, y)`` of the servo."""
    x, u = ca.SX.sym("x", 3), ca.SX.sym("u", 1)
    th, om, i = x[0], x[1], x[2]
    omdot = (K * i - b * om - Tc * ca.tanh(om / omega_s)) / J
    idot = (u[0] - Ra * i - K * om) / La
    return ca.Function("dcmotor", [x, u], [ca.vertcat(om, omdot, idot), th], ["x", "u"], ["xdot", "y"])
