"""Alias of :mod:`firmware_sim.flight.mixer` (the flight software lives in firmware_sim/flight/)."""

from .flight.mixer import *  # noqa: F403
