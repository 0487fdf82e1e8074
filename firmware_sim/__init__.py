"""Software-in-the-loop harness: the nonlinear quadrotor plant (CasADi), sensors, wind,
the paper's scenarios, the cascaded MPC stack and the PIV baselines, a multi-rate scheduler with
timing budgets, metrics and plots. Entry points: :func:`firmware_sim.run.run_flight` (library),
:func:`firmware_sim.run.main` (``mpcgen sim``), and for flying the cascade from another
simulator :class:`FlightStack` with ``reset(meas)`` / ``step(t, meas)``, :class:`Measurements`
and the mixer :func:`mix` (:mod:`firmware_sim.stepping`)."""

from .harness import FlightLog, fly
from .mixer import mix, pwm
from .stack import FlightStack
from .stepping import Measurements, Stepper

__all__ = ["FlightLog", "FlightStack", "Measurements", "Stepper", "fly", "mix", "pwm"]
