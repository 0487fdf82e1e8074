"""Alias of :mod:`firmware_sim.flight.stack` (the flight software lives in firmware_sim/flight/)."""

from .flight.stack import *  # noqa: F403
