"""Software-in-the-loop harness, in three rooms:

- :mod:`firmware_sim.flight`: the flight software (the cascaded MPC stack, the reference of
  the generated flight C; the PIV, PX4 and SE(3) baselines; stepping, the mixer);
- :mod:`firmware_sim.world`: the simulated world (the nonlinear plant, sensors, wind);
- the experiments, at this level: :mod:`.harness` (one flight: a world, a controller, a
  multi-rate scheduler with timing budgets), :mod:`.scenarios`, :mod:`.run` (``mpcgen sim``),
  :mod:`.metrics`, :mod:`.plots`, :mod:`.generic` (any other config's controllers), and the
  packages :mod:`.campaign` (robustness campaigns) and :mod:`.faults` (the fault campaign).

Entry points: :func:`firmware_sim.run.run_flight` (library), :func:`firmware_sim.run.main`
(``mpcgen sim``), and for flying the cascade from another simulator :class:`FlightStack`
with ``reset(meas)`` / ``step(t, meas)``, :class:`Measurements` and the mixer :func:`mix`
(:mod:`firmware_sim.flight.stepping`)."""

from firmware_sim.flight.mixer import mix, pwm
from firmware_sim.flight.stack import FlightStack
from firmware_sim.flight.stepping import Measurements, Stepper
from firmware_sim.harness import FlightLog, fly

__all__ = ["FlightLog", "FlightStack", "Measurements", "Stepper", "fly", "mix", "pwm"]
