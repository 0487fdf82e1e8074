"""One description of what the cascade's flight software does, read by the generator of the
flight C (:mod:`mpcgen.codegen.flight`) and by its Python reference
(:class:`firmware_sim.flight.stack.FlightStack`).

The lifted analysis of ``mpcgen check`` (:mod:`mpcgen.analysis.observed_cascade`) takes the observers'
periods and delays from the same designs (:func:`mpcgen.observer.observer_designs`) that this
description is built on.

For a config whose controllers play the three roles of the cascade (the named models
``quadrotor.altitude``, ``quadrotor.xy`` and ``quadrotor.attitude[_lag]``): the loops' periods
in base ticks, the observers' periods and delays, the latency estimator's settings, the input
feed-forward's matrices, the cascade's reference map, the motor-lag decay, the actuator chain
and the timing model of the target.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from mpcgen.config.readers import ConfigError
from mpcgen.config.types import Config
from mpcgen.exact import pinv
from mpcgen.models import continuous_model
from mpcgen.observer import observer_designs

ROLES = ("quadrotor.altitude", "quadrotor.xy", "quadrotor.attitude")
POLICIES = ("late", "hold", "count")  # sim.deadline_policy, in the flight C's FC_POLICY order

# The latency estimator's settings (firmware_sim.flight.latency.LatencyEstimator's defaults).
LATENCY = {"corner": 2.0, "window": 10.0, "warm_up": 1.0, "accept": 0.5, "explain": 0.25,
           "clip": 25.0}


def ticks(period: float, dt: float, key: str) -> int:
    """``period`` in base ticks of ``dt``; a period that is not a whole number of them is a
    :class:`ConfigError` of ``key``."""
    n = period / dt
    k = int(round(n))
    if k < 1 or abs(n - k) > 1e-6 * max(1.0, n):
        raise ConfigError(key, period, f"a value that makes {period:g} s a whole number of "
                          f"physics steps (sim.physics_dt = {dt:g} s)")
    return k


@dataclass(frozen=True)
class Feedforward:
    """The input feed-forward (``sim.input_feedforward``) of the altitude or x-y MPC: the input
    that holds the controller's continuous model on the reference at the first predicted step,
    ``u_ff = B^+ (xdot_ref - A x_ref - c)``, from the trajectory's position, velocity and
    acceleration at ``t + Ts``; ``u_ref`` while the governor holds, the blend
    ``u_ref + weight (u_ff - u_ref)`` while it rejoins. ``A``, ``B^+`` (computed once), ``c``
    are the continuous model's; per model state, its axis (0 x, 1 y, 2 z) and whether it is a
    rate (``xdot``) or a position."""

    A: np.ndarray
    Bp: np.ndarray
    c: np.ndarray
    axis: tuple[int, ...]
    rate: tuple[bool, ...]

    @classmethod
    def of(cls, spec, vehicle) -> "Feedforward":
        """The feed-forward of controller ``spec`` (its continuous model at ``vehicle``)."""
        lin = continuous_model(spec, vehicle)
        states = spec.labels["states"][: spec.nx_model]
        return cls(np.asarray(lin.A, float), pinv(np.asarray(lin.B, float)),
                   np.asarray(lin.c, float).ravel(), tuple("xyz".index(s[0]) for s in states),
                   tuple(s.endswith("dot") for s in states))

    def input(self, p, v, a) -> np.ndarray:
        """``B^+ (xdot_ref - A x_ref - c)`` for the reference's position, velocity and
        acceleration ``p, v, a`` (3,) at the first predicted step, summed as the flight C does."""
        n = len(self.axis)
        x_ref = [(v if r else p)[k] for k, r in zip(self.axis, self.rate)]
        xdot_ref = [(a if r else v)[k] for k, r in zip(self.axis, self.rate)]
        e = np.empty(n)
        for i in range(n):
            acc = xdot_ref[i] - self.c[i]
            for j in range(n):
                acc -= self.A[i, j] * x_ref[j]
            e[i] = acc
        u = np.empty(self.Bp.shape[0])
        for i in range(u.size):
            acc = 0.0
            for j in range(n):
                acc += self.Bp[i, j] * e[j]
            u[i] = acc
        return u

    def target(self, u_ref, weight: float, p, v, a) -> np.ndarray:
        """The input target: ``u_ref`` at ``weight`` 0, else ``u_ref + weight (u_ff - u_ref)``."""
        u_ref = np.ravel(u_ref).astype(float)
        if weight == 0.0:
            return u_ref
        return u_ref + weight * (self.input(p, v, a) - u_ref)


@dataclass(frozen=True)
class ObserverFeed:
    """How the stack feeds one controller's observer."""

    period_s: float  # the observer's period h
    period: int  # ticks
    delay: int  # the known measurement delay at reset, observer steps
    max_delay: int  # the largest delay it accepts


@dataclass(frozen=True)
class FlightDesign:
    """The flight software of a cascade config (see the module doc)."""

    alt: object  # the controllers' specs, by role
    xy: object
    att: object
    dt: float
    periods: tuple[int, int, int]  # MPC loops, ticks
    budgets_us: tuple[float, float, float]
    observers: dict  # controller name -> ObserverFeed
    latency: bool  # the stack learns the mocap latency (sim.estimate_latency)
    max_lag: int  # the latency estimator's largest lag, frames
    into: tuple[int, ...]  # input j of the x-y MPC -> output into[j] of the attitude MPC
    feedforward: dict  # controller name -> Feedforward (empty: no feed-forward)
    lag_decay: float | None  # quadrotor.attitude_lag: the motors' decay over one attitude period
    inversion: bool = False  # sim.tilt_inversion (with world-frame x-y moves: observers)
    load_index: int = -1  # the altitude observer's U1 load in its state (-1: none)
    # sim.estimate_latency: per mocap observer, its (position, velocity) state pairs, which the
    # MPC receives moved by the learnt latency's fraction of a frame
    latency_shift: dict = field(default_factory=dict)
    tilt_lead: float = 0.0  # s: tilt compensation at the attitude this far ahead (vehicle.motor_tau)

    @property
    def history(self) -> int:
        """Observer steps of accelerometer and yaw-rate history the stack keeps."""
        longest = [self.max_lag] + [o.max_delay for o in self.observers.values()]
        return max(longest) + 1


def budget_us(cfg: Config, name: str, Ts: float) -> float:
    """The time budget of a loop on the target, µs."""
    if name in cfg.target.budget_us:
        return float(cfg.target.budget_us[name])
    return cfg.target.default_budget_fraction * Ts * 1e6


def flight_design(cfg: Config) -> FlightDesign:
    """The flight software of ``cfg``; a :class:`ConfigError` when its controllers do not
    form the quadrotor cascade."""
    specs = []
    for m in ROLES:
        spec = cfg.controller_for(m)
        if spec is None:
            raise ConfigError("controllers", sorted(cfg.controllers),
                              f"a controller with model {m!r} (the flight stack's cascade)")
        specs.append(spec)
    alt, xy, att = specs
    into = (1, 0)
    for link in cfg.cascade:
        if link.source == xy.name and link.target == att.name:
            into = tuple(link.into)
    sim, dt = cfg.sim, cfg.sim.physics_dt
    observers = {}
    designs = observer_designs(cfg)  # the observers' periods and delays, as the analysis has them
    for s in specs:
        o = s.observer
        if o is None:
            continue
        if s is att and (tuple(s.labels["outputs"]) != ("phi", "theta", "psi")
                         or o.derivative_of not in ((), (0, 2, 4))):
            raise ConfigError(f"controllers.{s.name}.observer.derivative_of", list(o.derivative_of),
                              "[0, 2, 4] or [] (the attitude observer measures phi, theta, psi "
                              "and the body rates p, q, r)")
        od = designs[s.name]
        key = f"controllers.{s.name}.observer.rate"
        observers[s.name] = ObserverFeed(od.h, ticks(od.h, dt, key), od.delay_steps,
                                         od.max_delay_steps)
    xy_obs = xy.observer
    latency = bool(sim.estimate_latency and xy_obs is not None and xy_obs.delay is None)
    max_lag = int(round(xy_obs.max_delay / observers[xy.name].period_s)) if latency else 0
    ff = {}
    if sim.input_feedforward and sim.preview:
        ff = {s.name: Feedforward.of(s, cfg.vehicle) for s in (alt, xy)}
    lag = math.exp(-att.Ts / cfg.vehicle.motor_tau) if att.nx_model > 6 else None
    inversion = bool(sim.tilt_inversion and observers)
    load = -1
    if alt.name in observers and alt.observer.disturbance == "input":
        load = alt.nx_model  # its first disturbance: the load on U1 (N)
    shift = {}
    if latency:
        for s in (alt, xy):
            if s.name in observers:
                lab = list(s.labels["states"][: s.nx_model])
                shift[s.name] = tuple((lab.index(a), lab.index(a + "dot")) for a in "xyz"
                                      if a in lab and a + "dot" in lab)
    return FlightDesign(
        alt=alt, xy=xy, att=att, dt=dt,
        periods=tuple(ticks(s.Ts, dt, f"controllers.{s.name}.Ts") for s in specs),
        budgets_us=tuple(budget_us(cfg, s.name, s.Ts) for s in specs),
        observers=observers, latency=latency, max_lag=max_lag, into=into, feedforward=ff,
        lag_decay=lag, inversion=inversion, load_index=load,
        latency_shift=shift, tilt_lead=float(cfg.vehicle.motor_tau))
