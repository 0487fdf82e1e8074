"""Software-in-the-loop harness: the nonlinear quadrotor plant (CasADi), sensors, wind,
the paper's scenarios, the cascaded MPC stack and the PIV baselines, a multi-rate scheduler with
timing budgets, metrics and plots. Entry points: :func:`firmware_sim.run.run_flight` (library),
:func:`firmware_sim.run.main` (``mpcgen sim``), and for flying the cascade from another
simulator :class:`FlightStack` with ``reset(meas)`` / ``step(t, meas)``, :class:`Measurements`
and the mixer :func:`mix` (:mod:`firmware_sim.flight.stepping`)."""

from firmware_sim.flight.mixer import mix, pwm
from firmware_sim.flight.stack import FlightStack
from firmware_sim.flight.stepping import Measurements, Stepper
from firmware_sim.harness import FlightLog, fly

__all__ = ["FlightLog", "FlightStack", "Measurements", "Stepper", "fly", "mix", "pwm"]
