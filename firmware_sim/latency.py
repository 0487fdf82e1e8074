"""Alias of :mod:`firmware_sim.flight.latency` (the flight software lives in firmware_sim/flight/)."""

from .flight.latency import *  # noqa: F403
