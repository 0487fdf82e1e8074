"""Alias of :mod:`firmware_sim.flight.stepping` (the flight software lives in firmware_sim/flight/)."""

from .flight.stepping import *  # noqa: F403
