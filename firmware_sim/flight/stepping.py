"""The stepping entry point of a flight controller: measurements in, a command out, the
multi-rate loops scheduled inside.

A flight controller here (the MPC cascade :class:`~firmware_sim.flight.stack.FlightStack`, the PIV
and SE(3) baselines) is a :class:`Stepper`: a set of periodic :class:`Loop` s on a base tick
``dt = sim.physics_dt``. Any simulator flies it the same way, the SIL harness included::

    ctl.reset(meas0)                  # once, with the measurements at the start
    U = ctl.step(t, meas)             # as often as the simulator likes, t increasing
    thrusts = mix(U, cfg.vehicle)     # rotor thrusts (N), or pwm(...) for duty cycles

``step(t, meas)`` (``meas`` a :class:`Measurements`) first applies the late commands that
fall due at ``t``, then runs every loop whose release time has come (outer to inner, in the
order of ``loops``), and returns the command in force, ``U = [U1, tau_phi, tau_theta,
tau_psi]`` (N, N m). A loop of period ``P`` ticks is released at ticks 0, P, 2P, ...; a call
between releases runs nothing (the command holds); a release that falls between two calls
runs at the first call after it (once, however many releases were passed). The time ``t``
is in seconds from the start of the flight; the loops see it as they were called.

Solve time on the target (``[target].timing``): with ``"work"`` (the default) a loop's
solve costs ``solve_base_us + iteration_us * iterations`` on the target, the iterations its
law reports (:attr:`Loop.work`), so that a flight depends on the config and the seed alone;
with ``"host"`` it is the solve's time on this host (``compute``'s ``solve_ns``) times
``target.scale``. Over the loop's budget it is a deadline miss, counted, and with
``sim.deadline_policy`` ``"late"`` its command takes effect that many ticks later (dropped if
a full period or more), ``"hold"`` dropped, ``"count"`` applied on time.

:meth:`Stepper.due` says whether a call at ``t`` would run a loop (the SIL samples its IMU
and battery only then); :meth:`Stepper.next_event` is the time of the next release or late
command (the SIL integrates its plant up to it in one go).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from mpcgen.config.readers import ConfigError
from mpcgen.config.types import Config

POLICIES = ("late", "hold", "count")


@dataclass(frozen=True)
class Measurements:
    """What a flight controller reads at a step (SI units; world frame z up, ZYX Euler angles).

    Attributes
    ----------
    position : (3,) array
        The latest motion-capture position (m).
    yaw : float
        The latest motion-capture yaw psi (rad); NaN for a frame without one.
    frame : int
        The motion-capture frame counter: it advances when a new frame arrives (by the
        number of frames since the last one delivered), so that a controller can tell a new
        frame from a repeated or a missing one.
    velocity : (3,) array
        The velocity estimate (m/s) the position loops use when they have no observer (the
        SIL gives the low-pass filtered difference of mocap positions).
    attitude : (2,) array
        Roll phi and pitch theta from the IMU (rad).
    rates : (3,) array
        Body rates p, q, r from the gyro (rad/s).
    specific_force : (3,) array
        The accelerometer: non-gravitational force per unit mass in the body frame (m/s^2;
        ``[0, 0, g]`` at hover). Read by the observers only.
    voltage : float
        The battery voltage (V; NaN: unknown), for the PWM chain's battery compensation.
    """

    position: np.ndarray
    yaw: float
    frame: int
    velocity: np.ndarray
    attitude: np.ndarray
    rates: np.ndarray
    specific_force: np.ndarray = field(default_factory=lambda: np.zeros(3))
    voltage: float = math.nan

    def __post_init__(self):
        for name, n in (("position", 3), ("velocity", 3), ("attitude", 2), ("rates", 3),
                        ("specific_force", 3)):
            v = np.array(getattr(self, name), dtype=float).ravel()
            if v.size != n:
                raise ValueError(f"Measurements.{name}: {v.size} entries, expected {n}")
            object.__setattr__(self, name, v)
        object.__setattr__(self, "yaw", float(self.yaw))
        object.__setattr__(self, "frame", int(self.frame))
        object.__setattr__(self, "voltage", float(self.voltage))


@dataclass
class Loop:
    """One periodic loop of a flight controller.

    ``compute(tick, t)`` returns ``(output, status, solve_ns)``; ``apply(output)`` makes the
    output the loop's command. ``solve_ns`` is None for loops that are not timed. ``work()``,
    when given, is the QP iterations of the solve ``compute`` just made (the counted work
    that ``[target].timing = "work"`` turns into target time).
    """

    name: str
    period: int  # ticks
    compute: Callable[[int, float], tuple[Any, int, int | None]]
    apply: Callable[[Any], None]
    budget_us: float | None = None
    kind: str = "control"  # "control" (a solve: its status is a solver status) or "observer"
    work: Callable[[], int] | None = None
    # statistics
    solve_ns: list = field(default_factory=list)  # host time of each timed solve
    target_us: list = field(default_factory=list)  # its time on the target ([target].timing)
    statuses: dict = field(default_factory=dict)
    misses: int = 0
    dropped: int = 0
    last_status: int = 0
    release: int = 0  # tick of the next release


def ticks(period: float, dt: float, what: str, key: str | None = None, value=None) -> int:
    """``period`` in physics steps of ``dt``; a period that is not a whole number of them is
    a :class:`ConfigError` of ``key`` (its config value ``value``) when given."""
    n = period / dt
    k = int(round(n))
    if k < 1 or abs(n - k) > 1e-6 * max(1.0, n):
        why = (f"a value that makes {what} = {period:g} s a whole number of physics steps "
               f"(sim.physics_dt = {dt:g} s)")
        if key is not None:
            raise ConfigError(key, value, why)
        raise ValueError(f"{what} = {period} s is not a whole number of physics steps of {dt} s")
    return k


class Stepper:
    """The scheduler behind ``step``: subclasses set ``self.loops`` (outer to inner), call
    :meth:`_start` from their ``reset`` and define ``command()`` (the command in force)."""

    loops: list[Loop]
    meas: Measurements | None = None
    instances: list | None = None  # the recorded solves (FlightStack(record=True))

    def _schedule(self, cfg: Config) -> None:
        """Take the base tick, the deadline policy and the target's timing from ``cfg``."""
        self.base_dt = cfg.sim.physics_dt
        self.timing = cfg.target.timing
        self.work_us = (cfg.target.solve_base_us, cfg.target.iteration_us)
        self.set_timing(cfg.sim.deadline_policy, cfg.target.scale)

    def target_us(self, lp: Loop, ns: int | None) -> float | None:
        """The target time (µs) of the solve ``lp`` just made: its counted work, or the host
        time ``ns`` times the scale (``[target].timing``); None for an untimed loop."""
        if ns is None:
            return None
        if getattr(self, "timing", "host") == "work" and lp.work is not None:
            base, per_iteration = self.work_us
            return base + per_iteration * lp.work()
        return ns * 1e-3 * self.scale

    def set_timing(self, policy: str, scale: float) -> None:
        """The deadline policy (``"late"``, ``"hold"`` or ``"count"``) and the target's time
        scale (target time = host time x ``scale``) that solve times are held to. The SIL
        sets its own (a flight's simulated target may differ from the stack's config)."""
        if policy not in POLICIES:
            raise ValueError(f"sim.deadline_policy: got {policy!r}, expected one of {POLICIES}")
        self.policy, self.scale = policy, float(scale)

    def _start(self, meas: Measurements) -> None:
        """Every loop released at the first step; no late command; ``meas`` the latest."""
        self.meas = meas
        self._last_tick = 0
        self._pending: list[tuple[int, int, Loop, Any]] = []  # (apply tick, order, loop, out)
        for lp in self.loops:
            lp.release = 0

    def tick(self, t: float) -> int:
        """The base tick a time ``t`` (s) falls in."""
        return int(math.floor(t / self.base_dt + 1e-6))

    def due(self, t: float) -> bool:
        """Whether :meth:`step` at ``t`` would run a loop."""
        k = self.tick(t)
        return any(k >= lp.release for lp in self.loops)

    def next_event(self) -> float:
        """The time (s) of the next loop release or late command."""
        k = min(lp.release for lp in self.loops)
        if self._pending:
            k = min(k, min(p[0] for p in self._pending))
        return k * self.base_dt

    def step(self, t: float, meas: Measurements) -> np.ndarray:
        """One call of the flight software at time ``t`` (s) with the measurements ``meas``:
        the late commands due, then the loops due; returns ``command()``. A ``t`` that is not
        finite, or before the last call's, is a ValueError naming it (nothing runs); a jump
        forward runs each loop due once (the releases passed are skipped), as the flight C
        does."""
        if not math.isfinite(t):
            raise ValueError(f"step: t = {t!r} s is not a finite time")
        k = self.tick(t)
        if k < getattr(self, "_last_tick", 0):
            raise ValueError(f"step: t = {t!r} s is before the last step's "
                             f"({self._last_tick * self.base_dt!r} s)")
        self._last_tick = k
        due = [p for p in self._pending if p[0] <= k]
        if due:
            self._pending = [p for p in self._pending if p[0] > k]
            for _, _, lp, out in sorted(due, key=lambda p: (p[0], p[1])):
                lp.apply(out)
        running = [lp for lp in self.loops if k >= lp.release]
        if running:
            self.meas = meas
        for order, lp in enumerate(running):
            lp.release = (k // lp.period + 1) * lp.period
            out, status, ns = lp.compute(k, t)
            lp.last_status = status
            lp.statuses[status] = lp.statuses.get(status, 0) + 1
            delay = 0
            target_us = self.target_us(lp, ns)
            if target_us is not None:
                lp.solve_ns.append(ns)
                lp.target_us.append(target_us)
                if lp.budget_us is not None and target_us > lp.budget_us:
                    lp.misses += 1
                    if self.policy == "late":
                        delay = max(1, math.ceil(target_us * 1e-6 / self.base_dt - 1e-9))
                        if delay >= lp.period:
                            delay = -1
                    elif self.policy == "hold":
                        delay = -1
            if delay == 0:
                lp.apply(out)
            elif delay > 0:
                self._pending.append((k + delay, order, lp, out))
            else:
                lp.dropped += 1
        return self.command()

    def command(self) -> np.ndarray:  # pragma: no cover - every controller defines it
        """The command in force, ``[U1, tau_phi, tau_theta, tau_psi]``."""
        raise NotImplementedError
