"""Software-in-the-loop harness: the nonlinear quadrotor plant (CasADi), sensors, wind,
the paper's scenarios, the cascaded MPC stack and the PIV baselines, a multi-rate scheduler with
timing budgets, metrics and plots. Entry point of ``mpcgen sim``: :mod:`firmware_sim.run`."""

from .harness import FlightLog, fly
from .run import run_flight

__all__ = ["FlightLog", "fly", "run_flight"]
