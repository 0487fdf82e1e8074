"""The multi-rate scheduler of the SIL harness: plant, sensors, loops, timing budgets, logging.

Time base: one tick = ``sim.physics_dt`` (1/600 s). Everything happens on ticks:

- the plant is integrated from event tick to event tick with one CasADi ``mapaccum`` call;
- motion capture every ``600/120 = 5`` ticks (sample of the state ``latency`` ticks earlier);
- each control loop every ``Ts/dt`` ticks (MPC: attitude 15, x-y 30, altitude 150; the PIV
  baselines run commander and stabilizer together every ``1/(sim.piv_rate dt)`` = 3 ticks,
  200 Hz); the IMU and the battery voltage are sampled when a loop runs;
- logging every 5 ms (3 ticks): state, reference, U1..U4, PWM, battery voltage, statuses.

Order inside a tick: pending late commands that fall due are applied, then the due loops run
(outer to inner: altitude, x-y, attitude, so the attitude loop sees a fresh x-y command), then
U1..U4 go through T_m and the battery compensation to PWM, which holds until the next event.

Timing: each ``law.solve`` is timed with ``time.perf_counter_ns``; its target time is
``host time * cfg.target.scale``; the budget of a loop is ``cfg.target.budget_us[name]`` or
``cfg.target.default_budget_fraction * Ts``. A solve over budget is a deadline miss, counted,
and with ``sim.deadline_policy``:

- ``"late"`` (default): its command takes effect ``ceil(target time / dt)`` ticks after the
  loop's tick (the previous command holds meanwhile); if that is a full period or more, the
  command is dropped and the previous one holds for the whole period;
- ``"hold"``: the command is dropped; the previous command holds for the period;
- ``"count"``: only counted, the command is applied on time (for exactly reproducible runs).

Ground: the plant cannot go below z = 0. The first physics step that ends below the ground is
a crash (:meth:`~firmware_sim.plant.Plant.ground_contact`): the flight stops there, the motors
are cut (U and PWM logged as 0 from then on) and the drone rests where it touched, at z = 0,
at rest, for the remaining samples, so the log keeps the scenario's length and its RMSE counts
the wreck's distance to the reference. The contact time (interpolated between the two steps)
and the speed at impact are in ``FlightLog.crashed_t`` / ``impact_speed`` and in summary.json
(``"crashed"``, ``"crash_t"``, ``"impact_speed"``). None of the scenarios asks the drone to
touch the ground (take-off altitude 1 m, lowest reference 0.5 m), so any contact is a crash.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from mpcgen.config import Config

from .disturbances import gust_force, gust_interval
from .plant import Plant
from .scenarios import LOG_DT, Scenario
from .sensors import Sensors, _ticks

POLICIES = ("late", "hold", "count")
PWM_MAX = 1.0  # full duty cycle


@dataclass
class Loop:
    """One periodic loop of a flight controller.

    ``compute(tick, t)`` returns ``(output, status, solve_ns)``; ``apply(output)`` makes the
    output the loop's command. ``solve_ns`` is None for loops that are not timed.
    """

    name: str
    period: int  # ticks
    compute: Callable[[int, float], tuple[Any, int, int | None]]
    apply: Callable[[Any], None]
    budget_us: float | None = None
    kind: str = "control"  # "control" (a solve: its status is a solver status) or "observer"
    # statistics
    solve_ns: list = field(default_factory=list)
    statuses: dict = field(default_factory=dict)
    misses: int = 0
    dropped: int = 0
    last_status: int = 0


@dataclass
class FlightLog:
    """5 ms samples of one flight (arrays of equal length) and run statistics."""

    scenario: str
    controller: str
    columns: dict  # name -> ndarray
    loops: dict  # name -> dict of statistics
    wall_s: float
    sim_s: float
    instances: list | None = None  # the MPC's recorded solves (MPCStack(record=True))
    crashed_t: float | None = None  # time of ground contact (a crash: see the module doc)
    impact_speed: float | None = None  # m/s, speed at the ground contact

    @property
    def crashed(self) -> bool:
        return self.crashed_t is not None

    @property
    def samples(self) -> int:
        return len(self.columns["t"])


def actuator_chain(T_m: np.ndarray, U: np.ndarray, voltage: float, v_nom: float,
                   exponent: float, compensate: bool) -> np.ndarray:
    """PWM = T_m U (55), scaled by the battery compensation (paper step 5), clipped to [0, 1].

    The compensation inverts the plant's voltage law: ``PWM * (v_nom / V_measured)^exponent``.
    A motor's PWM is a duty cycle: each one is clipped to [0, 1] on its own (no desaturation
    mixing), so a saturated command loses torque and thrust as a real ESC would.

    Headroom: the plant is calibrated (:mod:`.plant`) so that PWM 1.0 gives ``F1 = 1 / (4
    T_m[0,0])`` = 5.11 N per rotor at ``v_nom = vehicle.pwm_map_voltage`` = 12.9 V, i.e.
    ``thrust_max`` (8.5 N) at full charge: hover takes PWM ~0.45, and Quanser's stock torque
    limits [1.09, 0.90, 0.098] N m, each exactly +-0.50 PWM through T_m (1.09 x 0.4581,
    0.90 x 0.5566, 0.098 x 5.1335), fit in [0, 1] around it. (Calibrated at 16.6 V instead,
    hover would take PWM 0.77 and leave a thrust-to-weight of only ~1.3.)
    """
    pwm = T_m @ U
    if compensate and voltage > 0:
        pwm = pwm * (v_nom / voltage) ** exponent
    return np.clip(pwm, 0.0, PWM_MAX)


def budget_us(cfg: Config, name: str, Ts: float) -> float:
    """The time budget of a loop on the target, µs."""
    if name in cfg.target.budget_us:
        return float(cfg.target.budget_us[name])
    return cfg.target.default_budget_fraction * Ts * 1e6


def fly(cfg: Config, scenario: Scenario, controller, *, seed: int | None = None,
        noise: bool = True, progress: Callable[[float], None] | None = None,
        start_offset=None) -> FlightLog:
    """Fly ``controller`` (an :class:`~firmware_sim.stack.MPCStack` or a PIV) on ``scenario``.

    The drone starts at rest, hovering at the reference's initial position plus
    ``start_offset`` (m, default none), rotors at m g / 4.
    """
    sim = cfg.sim
    if sim.deadline_policy not in POLICIES:
        raise ValueError(f"sim.deadline_policy: got {sim.deadline_policy!r}, expected one of {POLICIES}")
    dt = sim.physics_dt
    log_every = _ticks(LOG_DT, dt, "the 5 ms log period", "sim.physics_dt", dt)
    n_ticks = int(round(scenario.duration / dt))
    n_ticks -= n_ticks % log_every
    seed = sim.seed if seed is None else seed
    ss = np.random.SeedSequence(seed)
    rng_sensors, rng_wind = (np.random.default_rng(s) for s in ss.spawn(2))

    plant = Plant.from_config(cfg)
    P = plant.params
    p0 = scenario.position(0.0)
    if start_offset is not None:
        p0 = p0 + np.asarray(start_offset, float)
    plant.x = plant.hover_state(p0, soc=sim.battery_soc0)
    sensors = Sensors(sim, rng_sensors, noise=noise)
    sensors.reset(plant.x, plant.battery()[1])
    controller.reset(sensors, plant.x)
    loops: list[Loop] = controller.loops

    if scenario.wind:
        fext_all = gust_force(sim, n_ticks, gust_interval(sim, controller.kind), rng_wind)
    else:
        fext_all = np.zeros((n_ticks, 3))

    X = np.empty((n_ticks + 1, plant.x.size))
    X[0] = plant.x
    U_hist = np.empty((n_ticks + 1, 4))
    PWM_hist = np.empty((n_ticks + 1, 4))
    ST_hist = np.zeros((n_ticks + 1, len(loops)), dtype=np.int32)
    pending: list[tuple[int, int, Loop, Any]] = []  # (apply tick, order, loop, output)
    lat = sensors.latency_ticks
    pwm = np.zeros(4)
    U = np.zeros(4)
    report_every = max(1, n_ticks // 100)
    next_report = 0

    crashed_t: float | None = None
    impact_speed: float | None = None
    t_wall = time.perf_counter()
    tick = 0
    while tick < n_ticks:
        changed = False
        # 1. late commands that fall due now
        if pending:
            due = [p for p in pending if p[0] <= tick]
            if due:
                pending = [p for p in pending if p[0] > tick]
                for _, _, lp, out in sorted(due, key=lambda p: (p[0], p[1])):
                    lp.apply(out)
                changed = True
        # 2. loops due now
        running = [lp for lp in loops if tick % lp.period == 0]
        if running:
            changed = True
            sensors.imu(X[tick], plant.specific_force(X[tick], fext_all[min(tick, n_ticks - 1)]))
            sensors.battery(plant.battery(X[tick])[1], tick)
            for order, lp in enumerate(running):
                out, status, ns = lp.compute(tick, tick * dt)
                lp.last_status = status
                lp.statuses[status] = lp.statuses.get(status, 0) + 1
                delay = 0
                if ns is not None:
                    lp.solve_ns.append(ns)
                    target_us = ns * 1e-3 * cfg.target.scale
                    if lp.budget_us is not None and target_us > lp.budget_us:
                        lp.misses += 1
                        if sim.deadline_policy == "late":
                            delay = max(1, math.ceil(target_us * 1e-6 / dt - 1e-9))
                            if delay >= lp.period:
                                delay = -1
                        elif sim.deadline_policy == "hold":
                            delay = -1
                if delay == 0:
                    lp.apply(out)
                elif delay > 0:
                    pending.append((tick + delay, order, lp, out))
                else:
                    lp.dropped += 1
        if changed:
            U = controller.command()
            pwm = actuator_chain(P.T_m, U, sensors.voltage, P.v_nom, P.thrust_exponent,
                                 sim.battery_compensation)
        # 3. next event: next loop tick or next pending command
        nxt = min(((tick // lp.period) + 1) * lp.period for lp in loops)
        if pending:
            nxt = min(nxt, min(p[0] for p in pending))
        nxt = min(nxt, n_ticks)
        U_hist[tick:nxt] = U
        PWM_hist[tick:nxt] = pwm
        ST_hist[tick:nxt] = [lp.last_status for lp in loops]
        # 4. integrate
        X[tick + 1: nxt + 1] = plant.run(pwm, fext_all[tick:nxt])
        contact = plant.ground_contact(X[tick: nxt + 1])
        if contact is not None:  # crash: freeze the wreck on the ground, motors off
            k = tick + contact.step
            crashed_t, impact_speed = (tick + contact.fraction) * dt, contact.speed
            X[k:] = plant.at_rest_on_ground(X[k])
            U_hist[k:] = 0.0
            PWM_hist[k:] = 0.0
            ST_hist[k:] = ST_hist[tick]
            U, pwm = np.zeros(4), np.zeros(4)
            tick = k
            break
        if not np.all(np.isfinite(plant.x)):
            X[nxt + 1:] = np.nan
            U_hist[nxt:] = np.nan
            PWM_hist[nxt:] = np.nan
            tick = nxt
            break
        # 5. motion capture samples in (tick, nxt]
        for k in sensors.mocap_ticks(tick, nxt):
            sensors.mocap(X[max(k - lat, 0)])
        tick = nxt
        if progress is not None and tick >= next_report:
            progress(tick / n_ticks)
            next_report = tick + report_every
    wall = time.perf_counter() - t_wall
    if crashed_t is None and tick >= n_ticks:
        U_hist[n_ticks] = U
        PWM_hist[n_ticks] = pwm
        ST_hist[n_ticks] = [lp.last_status for lp in loops]
    if progress is not None:
        progress(1.0)

    idx = np.arange(0, n_ticks + 1, log_every)
    t = idx * dt
    Xs = X[idx]
    ref = scenario.position(t)
    fpos = np.maximum(Xs[:, 12:16], 0.0)
    current = P.current_coeff * np.sum(fpos * np.sqrt(fpos + 1e-9), axis=1)
    vbat = P.v_cutoff + (P.v_full - P.v_cutoff) * Xs[:, 16] - P.r_internal * current
    cols = {"t": t}
    for i, a in enumerate("xyz"):
        cols[f"{a}_ref"] = ref[:, i]
    for i, a in enumerate("xyz"):
        cols[a] = Xs[:, i]
    for i, a in enumerate(("vx", "vy", "vz", "phi", "theta", "psi", "p", "q", "r")):
        cols[a] = Xs[:, 3 + i]
    for i in range(4):
        cols[f"U{i + 1}"] = U_hist[idx, i]
    for i in range(4):
        cols[f"pwm{i + 1}"] = PWM_hist[idx, i]
    for i in range(4):
        cols[f"f{i + 1}"] = Xs[:, 12 + i]
    cols["vbat"] = vbat
    cols["soc"] = Xs[:, 16]
    F = np.vstack([fext_all, fext_all[-1:] if n_ticks else np.zeros((1, 3))])[idx]
    cols["wind_fx"], cols["wind_fy"] = F[:, 0], F[:, 1]
    for j, lp in enumerate(loops):
        cols[f"status_{lp.name}"] = ST_hist[idx, j]
    stats = {
        lp.name: {
            # solves: every computation of the loop (as its statuses count them); timed: those
            # with a measured solve time (a compiled law's)
            "period_s": lp.period * dt, "budget_us": lp.budget_us,
            "solves": sum(lp.statuses.values()), "timed": len(lp.solve_ns),
            "solve_ns": np.asarray(lp.solve_ns, dtype=np.int64), "deadline_misses": lp.misses,
            "dropped": lp.dropped, "statuses": dict(sorted(lp.statuses.items())), "kind": lp.kind,
        }
        for lp in loops
    }
    # sim_s: the simulated time actually integrated (up to a crash or a non-finite state)
    return FlightLog(scenario.name, controller.name, cols, stats, wall, tick * dt,
                     instances=getattr(controller, "instances", None), crashed_t=crashed_t,
                     impact_speed=impact_speed)
