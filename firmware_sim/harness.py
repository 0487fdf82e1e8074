"""The SIL harness: plant, sensors, wind and logging around a flight controller's ``step``.

The flight controller (:class:`~firmware_sim.flight.stack.FlightStack`, a PIV, the SE(3)) schedules its
own loops and deadline policy (:mod:`firmware_sim.flight.stepping`); the harness calls its
``step(t, measurements)`` at every event and drives the plant with the PWM of the command
(:func:`firmware_sim.flight.mixer.pwm`), as any other simulator would.

Time base: one tick = ``sim.physics_dt`` (1/600 s). Everything happens on ticks:

- the plant is integrated from event tick to event tick with one call (:meth:`~firmware_sim.world.plant.Plant.run`:
  the compiled RK4, or CasADi's ``mapaccum``);
- motion capture every ``600/120 = 5`` ticks (sample of the state ``latency`` ticks earlier);
- each control loop every ``Ts/dt`` ticks (MPC: attitude 15, x-y 30, altitude 150; the PIV
  baselines run commander and stabilizer together every ``1/(sim.piv_rate dt)`` = 3 ticks,
  200 Hz); the IMU and the battery voltage are sampled when a loop runs;
- logging every 5 ms (3 ticks): state, reference, U1..U4, PWM, battery voltage, statuses.

Order inside a tick (the controller's ``step``): pending late commands that fall due are
applied, then the due loops run (outer to inner: altitude, x-y, attitude, so the attitude loop
sees a fresh x-y command); then U1..U4 go through T_m and the battery compensation to PWM,
which holds until the next event.

Timing (in the controller's ``step``): each ``law.solve`` is timed with
``time.perf_counter_ns``; its target time is ``host time * cfg.target.scale``; the budget of a
loop is ``cfg.target.budget_us[name]`` or ``cfg.target.default_budget_fraction * Ts``. A solve
over budget is a deadline miss, counted, and with ``sim.deadline_policy``:

- ``"late"`` (default): its command takes effect ``ceil(target time / dt)`` ticks after the
  loop's tick (the previous command holds meanwhile); if that is a full period or more, the
  command is dropped and the previous one holds for the whole period;
- ``"hold"``: the command is dropped; the previous command holds for the period;
- ``"count"``: only counted, the command is applied on time (for exactly reproducible runs).

Ground: the plant cannot go below z = 0. The first physics step that ends below the ground is
a crash (:meth:`~firmware_sim.world.plant.Plant.ground_contact`): the flight stops there, the motors
are cut (U and PWM logged as 0 from then on) and the drone rests where it touched, at z = 0,
at rest, for the remaining samples, so the log keeps the scenario's length and its RMSE counts
the wreck's distance to the reference. The contact time (interpolated between the two steps)
and the speed at impact are in ``FlightLog.crashed_t`` / ``impact_speed`` and in summary.json
(``"crashed"``, ``"crash_t"``, ``"impact_speed"``). None of the scenarios asks the drone to
touch the ground (take-off altitude 1 m, lowest reference 0.5 m), so any contact is a crash.

Seams: :func:`fly` takes the world it flies in (:class:`World`: how its plant and its sensors
are built, and the PWM clip) and the controller by its protocol (:class:`FlightController`,
which every :class:`~firmware_sim.flight.stepping.Stepper` follows). The fault campaign flies faulty
plants and sensors (:mod:`firmware_sim.faults`) by passing them in; nothing of this module
is swapped at run time, so flights in different threads do not interfere.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable, Protocol

import numpy as np

from firmware_sim.flight.mixer import PWM_MAX, actuator_chain, pwm as pwm_of
from firmware_sim.flight.stepping import POLICIES, Loop, Measurements, ticks
from firmware_sim.scenarios import LOG_DT, Scenario
from firmware_sim.world.disturbances import gust_force, gust_interval
from firmware_sim.world.plant import Plant, battery_expr
from firmware_sim.world.sensors import Sensors
from mpcgen.config.types import Config
from mpcgen.flight_design import budget_us

__all__ = ["POLICIES", "PWM_MAX", "WORLD", "FlightController", "FlightLog", "Loop", "World",
           "actuator_chain", "budget_us", "fly"]


class FlightController(Protocol):
    """What :func:`fly` flies: a :class:`~firmware_sim.flight.stepping.Stepper` (the
    :class:`~firmware_sim.flight.stack.FlightStack`, a PIV, the SE(3)) or anything with its methods.
    ``instances`` (the recorded solves, or None) goes into the log."""

    name: str
    kind: str  # "mpc" or a baseline's kind: which gust interval of sim.gust_intervals it flies
    loops: list[Loop]
    instances: list | None

    def set_timing(self, policy: str, scale: float) -> None:
        """The deadline policy and target time scale of this flight."""

    def reset(self, meas: Measurements) -> None:
        """Start from the measurements at t = 0."""

    def due(self, t: float) -> bool:
        """Whether a step at ``t`` runs a loop (the IMU and battery are sampled then)."""

    def step(self, t: float, meas: Measurements) -> np.ndarray:
        """The command ``U`` in force after the loops due at ``t`` ran."""

    def next_event(self) -> float:
        """The time of the next loop release or late command."""


@dataclass(frozen=True)
class World:
    """The world a flight flies in: ``plant(cfg)`` builds its plant (a
    :class:`~firmware_sim.world.plant.Plant`), ``sensors(sim, rng, noise=...)`` its sensors (a
    :class:`~firmware_sim.world.sensors.Sensors`), and the motors' PWM is clipped to
    [0, ``pwm_max``] (``inf``: no clip, for analyses that model no saturation)."""

    plant: Callable[[Config], Plant] = Plant.from_config
    sensors: Callable[..., Sensors] = Sensors
    pwm_max: float = PWM_MAX


WORLD = World()  # the nominal world: the config's plant, its sensors, full duty cycle


@dataclass
class FlightLog:
    """5 ms samples of one flight (arrays of equal length) and run statistics."""

    scenario: str
    controller: str
    columns: dict  # name -> ndarray
    loops: dict  # name -> dict of statistics
    wall_s: float
    sim_s: float
    instances: list | None = None  # the MPC's recorded solves (FlightStack(record=True))
    crashed_t: float | None = None  # time of ground contact (a crash: see the module doc)
    impact_speed: float | None = None  # m/s, speed at the ground contact
    pwm_max: float = PWM_MAX  # the PWM clip the flight flew with (World.pwm_max)
    cpu_s: float | None = None  # CPU time of the flight loop (this thread's), beside wall_s

    @property
    def crashed(self) -> bool:
        return self.crashed_t is not None

    @property
    def samples(self) -> int:
        return len(self.columns["t"])


def fly(cfg: Config, scenario: Scenario, controller: FlightController, *, world: World = WORLD,
        seed: int | None = None, noise: bool = True,
        progress: Callable[[float], None] | None = None, start_offset=None) -> FlightLog:
    """Fly ``controller`` (a :class:`FlightController`: the
    :class:`~firmware_sim.flight.stack.FlightStack`, a PIV, the SE(3)) on ``scenario``, in ``world``
    (default: the config's plant and sensors, PWM clipped at full duty cycle).

    The drone starts at rest, hovering at the reference's initial position plus
    ``start_offset`` (m, default none), rotors at m g / 4.
    """
    sim = cfg.sim
    if sim.deadline_policy not in POLICIES:
        raise ValueError(f"sim.deadline_policy: got {sim.deadline_policy!r}, expected one of {POLICIES}")
    dt = sim.physics_dt
    log_every = ticks(LOG_DT, dt, "the 5 ms log period", "sim.physics_dt", dt)
    n_ticks = int(round(scenario.duration / dt))
    n_ticks -= n_ticks % log_every
    seed = sim.seed if seed is None else seed
    ss = np.random.SeedSequence(seed)
    rng_sensors, rng_wind = (np.random.default_rng(s) for s in ss.spawn(2))

    plant = world.plant(cfg)
    P = plant.params
    p0 = scenario.position(0.0)
    if start_offset is not None:
        p0 = p0 + np.asarray(start_offset, float)
    plant.x = plant.hover_state(p0, soc=sim.battery_soc0)
    sensors = world.sensors(sim, rng_sensors, noise=noise)
    sensors.reset(plant.x, plant.battery()[1])
    controller.set_timing(sim.deadline_policy, cfg.target.scale)  # this flight's target
    controller.reset(sensors.measurements())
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
    lat = sensors.latency_ticks
    pwm = np.zeros(4)
    U = np.zeros(4)
    report_every = max(1, n_ticks // 100)
    next_report = 0

    crashed_t: float | None = None
    impact_speed: float | None = None
    t_wall, t_cpu = time.perf_counter(), time.thread_time()
    tick = 0
    while tick < n_ticks:
        # 1. the flight software's step: late commands due, then the loops due (the IMU and
        # the battery voltage are sampled for the loops that run)
        t = tick * dt
        if controller.due(t):
            force, volt = plant.sense(X[tick], fext_all[min(tick, n_ticks - 1)])
            sensors.imu(X[tick], force)
            sensors.battery(volt, tick)
        U = controller.step(t, sensors.measurements())
        own = getattr(controller, "pwm_out", None)  # the flight C's own PWM chain
        if own is not None and world.pwm_max == PWM_MAX:
            pwm = own
        else:
            pwm = pwm_of(U, cfg.vehicle, sim, sensors.voltage, world.pwm_max)
        # 2. next event: next loop release or late command
        nxt = min(int(round(controller.next_event() / dt)), n_ticks)
        U_hist[tick:nxt] = U
        PWM_hist[tick:nxt] = pwm
        ST_hist[tick:nxt] = [lp.last_status for lp in loops]
        # 3. integrate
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
        if not np.isfinite(plant.x).all():
            X[nxt + 1:] = np.nan
            U_hist[nxt:] = np.nan
            PWM_hist[nxt:] = np.nan
            tick = nxt
            break
        # 4. motion capture samples in (tick, nxt]
        for k in sensors.mocap_ticks(tick, nxt):
            sensors.mocap(X[max(k - lat, 0)], k)
        tick = nxt
        if progress is not None and tick >= next_report:
            progress(tick / n_ticks)
            next_report = tick + report_every
    wall, cpu = time.perf_counter() - t_wall, time.thread_time() - t_cpu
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
    _, vbat = battery_expr(P, Xs[:, 12:16], Xs[:, 16])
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
            "solve_ns": np.asarray(lp.solve_ns, dtype=np.int64),
            "target_us": np.asarray(lp.target_us, dtype=float), "deadline_misses": lp.misses,
            "dropped": lp.dropped, "statuses": dict(sorted(lp.statuses.items())), "kind": lp.kind,
        }
        for lp in loops
    }
    # sim_s: the simulated time actually integrated (up to a crash or a non-finite state)
    return FlightLog(scenario.name, controller.name, cols, stats, wall, tick * dt,
                     instances=controller.instances, crashed_t=crashed_t,
                     impact_speed=impact_speed, pwm_max=float(world.pwm_max), cpu_s=cpu)
