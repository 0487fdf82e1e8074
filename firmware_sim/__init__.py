"""Software-in-the-loop harness: the nonlinear quadrotor plant (CasADi), sensors, wind,
the paper's scenarios, the cascaded MPC stack and the PIV baselines, a multi-rate scheduler with
timing budgets, metrics and plots. Entry points: :func:`firmware_sim.run.run_flight` (library)
and :func:`firmware_sim.run.main` (``mpcgen sim``)."""

from .harness import FlightLog, fly

__all__ = ["FlightLog", "fly"]
