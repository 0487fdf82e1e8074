"""Fault injection for the SIL harness: does the cascade survive real faults?

Each fault is a :class:`Fault` (a scenario option) flown on a short segment of a scenario
(default: the first 12 s of the helix) with many seeds. The faults of the campaign
(:data:`FAULTS`):

- ``mocap_loss_0.5`` / ``mocap_loss_2``: the motion-capture link fails for 0.5 s / 2 s
  mid-flight (the paper had a link error at 35 s). Mode ``"stale"`` (default): the stack keeps
  receiving the last sample (position and yaw frozen; the filtered-difference velocity sees
  zero differences and decays to 0); mode ``"drop"``: no samples arrive at all (position, yaw
  and velocity estimate all hold). Either way the first sample after the link returns is
  differenced against the last one before the loss over one mocap period, as the stack's
  estimator does; ``estimator="gap-aware"`` is a prototype fix that differences it over the
  true gap instead (a frame counter would tell the stack how many frames it missed).
- ``delay_20`` ... ``delay_150``: extra motion-capture latency (20 to 150 ms on top of
  ``sim.mocap_latency``) for the whole flight: position, yaw and the velocity estimate are late.
- ``skip_1`` / ``skip_3`` / ``skip_10``: 1, 3 or 10 consecutive solves of every loop are skipped
  mid-flight (all three loops from the same instant). A skipped solve applies the next move of
  the loop's previous plan (``law.plan``): the j-th skipped solve applies move j (the last
  move once past the horizon), and for the x-y loop the plan the attitude loop follows is the
  previous plan shifted by j moves. The status of a skipped solve is :data:`SKIPPED`.
- ``motor_70``: from mid-flight one motor (chosen by the seed) gives 70 % of its thrust at
  every PWM, including full PWM (a damaged propeller or a weak ESC).
- ``battery_14.4``: from mid-flight the battery sags over ``ramp`` (1 s) until its terminal
  voltage at hover is 14.4 V (3.6 V per cell; the charge is pulled down to match).
- ``tilt_30``: the flight starts tilted by 30 deg about a horizontal axis whose direction the
  seed chooses, at rest, rotors at hover thrust.
- ``imu_noise_5`` / ``imu_noise_10``: 5x / 10x the IMU's angle and rate noise, whole flight.
- ``imu_bias``: constant IMU biases for the whole flight: 1 deg on roll and on pitch and
  0.02 rad/s on each body rate, signs chosen by the seed.
- ``none``: the unfaulted flight, the baseline for the others.

:data:`EXTRA` holds variants that locate the limits (delay 75/90 ms, motor 80/90 %, tilt
20/25 deg) and separate causes (mocap loss with ``drop`` and with the gap-aware estimator).

Mid-flight faults start at ``at`` (4 s) plus a seeded offset in ``[-jitter, +jitter]`` (0.5 s),
so the seeds also spread the helix phase the fault hits. Everything random about a fault
(onset, motor, tilt axis, bias signs) comes from :func:`fault_rng`, apart from the harness's
sensor and wind noise: same seed, same flight.

How they are injected, without changing the harness, the plant, the sensors or the stack:
the control laws are wrapped (:class:`SkippingLaw`); settings go through a copy of the config
(latency, IMU noise, ``sim.deadline_policy``); the plant and the sensors are subclasses
(:class:`FaultyPlant`, :class:`FaultySensors`) built for one flight by the world the harness
flies it in (:func:`fault_world`, a :class:`~firmware_sim.harness.World`), so a flight here is
the harness's own ``fly()`` and nothing global changes (flights in threads do not interfere).
The faulty sensors are written in the sensors' public API (measure, deliver, repeat, miss).
The plant's faults act from the first ``run()`` call that starts at or after the onset (the
harness integrates one event, at most 25 ms, per call). With ``pwm_max`` (CLI ``--pwm-max``)
the world clips the PWM there instead: ``inf`` flies without the PWM clip, a diagnosis.

Metrics of a flight (:func:`flight_metrics`), with the error ``e(t)`` the 3-D distance between
the position and the reference: the worst ``e`` from the fault's onset (from the start for
faults present from t = 0; the helix starts at rest behind a moving reference, ~0.12 m); NaN
anywhere in the log; a ground contact (the harness ends the flight there: a crash); and
*recovery*: the flight is recovered when it is finite, did not crash, and from some time on
``e <= RECOVERY_TOL`` (0.1 m) until the end, that time being at least ``RECOVERY_HOLD`` (2 s)
before the end. The recovery time is that time minus the end of the fault (0 if ``e`` never
left the band after it).

CLI (:mod:`firmware_sim.fault_campaign`): ``mpcgen faults CONFIG [--seeds 20] [--out DIR]``
(or ``python -m firmware_sim.faults``) flies the campaign
with the compiled C laws (built once into a temporary directory), on ``--workers`` processes
(default 2), prints the markdown table and writes ``DIR/faults.md`` and ``DIR/faults.json``
(every run's numbers and the per-fault summaries). By default the flights use
``sim.deadline_policy = "count"`` (solve-time overruns are counted, not applied) so that a run
is reproducible and host load does not mix into the faults.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import sys
import traceback
from dataclasses import dataclass, field

import numpy as np

from mpcgen.config import Config

from .harness import WORLD, World, fly
from .metrics import at_clip, deadline_misses, deviation, pwm as pwm_of
from .plant import Plant
from .run import make_controller
from .scenarios import flight_scenario
from .sensors import Sensors
from .stack import FlightStack

SKIPPED = 99  # status of a skipped solve (fault injection, not a solver status)
RECOVERY_TOL = 0.1  # m
RECOVERY_HOLD = 2.0  # s, the drone must stay within RECOVERY_TOL at least this long at the end
KINDS = ("none", "mocap_loss", "mocap_delay", "skip", "motor", "battery", "tilt", "imu_noise",
         "imu_bias", "mocap_glitch", "mocap_nan", "accel_bias")
FROM_START = ("none", "mocap_delay", "tilt", "imu_noise", "imu_bias", "mocap_glitch", "mocap_nan",
              "accel_bias")  # present from t = 0
SCENARIOS = ("helix", "hover", "lemniscate")


@dataclass(frozen=True)
class Fault:
    """One fault scenario option.

    ``value`` by kind: mocap_loss: duration (s); mocap_delay: extra latency (s); skip: solves
    skipped in a row; motor: thrust fraction of the faulty motor; battery: terminal voltage at
    hover after the sag (V); tilt: initial tilt (deg); imu_noise: noise multiplier; imu_bias:
    roll and pitch bias (deg), with ``rate_bias`` (rad/s) on each body rate.
    """

    name: str
    kind: str
    value: float = 0.0
    at: float = 4.0  # s, onset of a mid-flight fault
    jitter: float = 0.5  # s, seeded onset offset in [-jitter, jitter]
    mode: str = "stale"  # mocap_loss: "stale" (last sample repeats) or "drop" (no samples)
    estimator: str = "stack"  # mocap_loss: "stack" (as is) or "gap-aware" (see FaultySensors)
    ramp: float = 1.0  # s, battery: duration of the sag
    rate_bias: float = 0.0  # rad/s, imu_bias

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"fault {self.name!r}: kind {self.kind!r}, expected one of {KINDS}")
        if self.kind == "mocap_loss" and self.mode not in ("stale", "drop"):
            raise ValueError(f"fault {self.name!r}: mode {self.mode!r}, expected stale or drop")
        if self.estimator not in ("stack", "gap-aware"):
            raise ValueError(f"fault {self.name!r}: estimator {self.estimator!r}, expected "
                             "stack or gap-aware")
        if self.kind == "skip" and (self.value < 1 or self.value != int(self.value)):
            raise ValueError(f"fault {self.name!r}: skip count must be a positive integer")

    @property
    def from_start(self) -> bool:
        return self.kind in FROM_START

    def describe(self) -> str:
        k, v = self.kind, self.value
        when = "" if self.from_start else f" at {self.at:g}±{self.jitter:g} s"
        text = {
            "none": "no fault",
            "mocap_loss": f"mocap lost for {v:g} s ({self.mode}"
                          f"{', gap-aware estimator' if self.estimator != 'stack' else ''}){when}",
            "mocap_delay": f"+{v * 1e3:g} ms mocap latency",
            "skip": f"{int(v)} solve(s) in a row skipped by every loop{when}",
            "motor": f"one motor at {v * 100:g} % thrust{when}",
            "battery": f"battery sags to {v:g} V at hover over {self.ramp:g} s{when}",
            "tilt": f"initial tilt {v:g} deg (seeded axis)",
            "imu_noise": f"{v:g}x IMU noise",
            "imu_bias": f"IMU bias {v:g} deg roll/pitch, {self.rate_bias:g} rad/s rates",
            "mocap_glitch": f"1 m mocap jumps in {v * 100:g} % of frames",
            "mocap_nan": f"NaN mocap frames, {v * 100:g} % of frames",
            "accel_bias": f"accelerometer bias {v:g} m/s^2 on each axis",
        }[k]
        return text


FAULTS: dict[str, Fault] = {f.name: f for f in (
    Fault("none", "none"),
    Fault("mocap_loss_0.5", "mocap_loss", 0.5),
    Fault("mocap_loss_2", "mocap_loss", 2.0),
    Fault("delay_20", "mocap_delay", 0.020),
    Fault("delay_50", "mocap_delay", 0.050),
    Fault("delay_100", "mocap_delay", 0.100),
    Fault("delay_150", "mocap_delay", 0.150),
    Fault("skip_1", "skip", 1),
    Fault("skip_3", "skip", 3),
    Fault("skip_10", "skip", 10),
    Fault("motor_70", "motor", 0.70),
    Fault("battery_14.4", "battery", 14.4),
    Fault("tilt_30", "tilt", 30.0),
    Fault("imu_noise_5", "imu_noise", 5.0),
    Fault("imu_noise_10", "imu_noise", 10.0),
    Fault("imu_bias", "imu_bias", 1.0, rate_bias=0.02),
    Fault("mocap_glitch", "mocap_glitch", 0.01),
    Fault("mocap_nan", "mocap_nan", 0.01),
    Fault("accel_bias", "accel_bias", 0.3),
)}

# Variants that locate the limits and separate causes (``--faults extra``).
EXTRA: dict[str, Fault] = {f.name: f for f in (
    Fault("mocap_loss_0.5_drop", "mocap_loss", 0.5, mode="drop"),
    Fault("mocap_loss_0.5_gapaware", "mocap_loss", 0.5, estimator="gap-aware"),
    Fault("mocap_loss_2_drop", "mocap_loss", 2.0, mode="drop"),
    Fault("mocap_loss_2_gapaware", "mocap_loss", 2.0, estimator="gap-aware"),
    Fault("delay_75", "mocap_delay", 0.075),
    Fault("delay_90", "mocap_delay", 0.090),
    Fault("motor_80", "motor", 0.80),
    Fault("motor_90", "motor", 0.90),
    Fault("tilt_20", "tilt", 20.0),
    Fault("tilt_25", "tilt", 25.0),
)}


# ---------------------------------------------------------------------------------------------
# One fault, realised for one seed
@dataclass
class Injection:
    """A fault realised for one seed: what the wrappers apply and when."""

    fault: Fault
    onset: float  # s
    end: float  # s, the fault is over (persistent faults: their onset; from-start faults: 0)
    dt: float
    loss: tuple[float, float] | None = None  # mocap loss window [t0, t1)
    motor: int | None = None
    motor_gain: float = 1.0
    soc0: float = 1.0
    soc_sag: float | None = None  # battery: the charge at which hover gives fault.value volts
    tilt: np.ndarray | None = None  # (phi, theta, psi) at t = 0
    att_bias: np.ndarray | None = None
    rate_bias: np.ndarray | None = None
    skip_first: dict = field(default_factory=dict)  # loop name -> index of the first skipped solve
    frame_p: float = 0.0  # mocap_glitch / mocap_nan: probability of a bad frame
    frame_rng: np.random.Generator | None = None  # which frames are bad (and the jump's direction)
    accel_bias: np.ndarray | None = None
    lost: int = 0  # mocap samples lost, stale or bad during the flight (FaultySensors counts)

    def soc_limit(self, t: float) -> float | None:
        if self.soc_sag is None or t < self.onset:
            return None
        frac = min(1.0, (t - self.onset) / max(self.fault.ramp, 1e-9))
        return self.soc0 + (self.soc_sag - self.soc0) * frac


def fault_rng(seed: int) -> np.random.Generator:
    """The fault's own random numbers (onset, motor, axis, signs), apart from the harness's."""
    return np.random.default_rng([int(seed), 0x5F417])


def realize(cfg: Config, fault: Fault, seed: int, deadline_policy: str | None = "count"
            ) -> tuple[Config, Injection]:
    """The config to fly and the :class:`Injection` of ``fault`` for ``seed``."""
    rng = fault_rng(seed)
    sim = cfg.sim
    if deadline_policy is not None:
        sim = dataclasses.replace(sim, deadline_policy=deadline_policy)
    dt = sim.physics_dt
    u_jit = rng.uniform(-1.0, 1.0)
    onset = 0.0 if fault.from_start else max(dt, fault.at + fault.jitter * u_jit)
    inj = Injection(fault, onset, onset, dt, soc0=sim.battery_soc0)
    k, v = fault.kind, fault.value
    if k == "mocap_loss":
        inj.loss = (onset, onset + v)
        inj.end = onset + v
    elif k == "mocap_delay":
        sim = dataclasses.replace(sim, mocap_latency=sim.mocap_latency + v)
    elif k == "skip":
        n = int(v)
        for spec in cfg.controllers.values():
            first = math.ceil(onset / spec.Ts - 1e-9)
            inj.skip_first[spec.name] = first
            inj.end = max(inj.end, (first + n) * spec.Ts)
    elif k == "motor":
        inj.motor = int(rng.integers(0, 4))
        inj.motor_gain = float(v)
    elif k == "battery":
        veh = cfg.vehicle
        # terminal voltage V = V_cut + (V_full - V_cut) soc - R I; at hover I = sim.hover_current
        inj.soc_sag = (v + veh.battery_r_internal * sim.hover_current - veh.battery_v_cutoff) / (
            veh.battery_v_full - veh.battery_v_cutoff)
        inj.end = onset + fault.ramp
    elif k == "tilt":
        from scipy.spatial.transform import Rotation
        a = rng.uniform(0.0, 2 * math.pi)
        rot = Rotation.from_rotvec(math.radians(v) * np.array([math.cos(a), math.sin(a), 0.0]))
        psi, theta, phi = rot.as_euler("ZYX")  # the plant's R_L = Rz(psi) Ry(theta) Rx(phi)
        inj.tilt = np.array([phi, theta, psi])
    elif k == "imu_noise":
        sim = dataclasses.replace(sim, imu_angle_noise=sim.imu_angle_noise * v,
                                  imu_rate_noise=sim.imu_rate_noise * v)
    elif k == "imu_bias":
        inj.att_bias = math.radians(v) * rng.choice([-1.0, 1.0], 2)
        inj.rate_bias = fault.rate_bias * rng.choice([-1.0, 1.0], 3)
    elif k in ("mocap_glitch", "mocap_nan"):
        inj.frame_p = float(v)
        inj.frame_rng = np.random.default_rng([int(seed), 0x6C17])
    elif k == "accel_bias":
        inj.accel_bias = float(v) * rng.choice([-1.0, 1.0], 3)
    return dataclasses.replace(cfg, sim=sim), inj


# ---------------------------------------------------------------------------------------------
# The wrappers
class FaultyPlant(Plant):
    """The harness's plant with the motor, battery and initial-tilt faults of ``injection``."""

    def __init__(self, vehicle, sim, injection: Injection):
        super().__init__(vehicle, sim)
        self.injection = injection
        self._tick = 0

    @classmethod
    def from_config(cls, cfg: Config, injection: Injection) -> FaultyPlant:
        """The faulty plant of ``cfg``'s vehicle and sim settings."""
        return cls(cfg.vehicle, cfg.sim, injection)

    def hover_state(self, *args, **kwargs) -> np.ndarray:
        """The hover state, tilted by the injection's initial tilt."""
        x = super().hover_state(*args, **kwargs)
        inj = self.injection
        if inj.tilt is not None:
            x[6:9] = inj.tilt + np.array([0.0, 0.0, x[8]])
        return x

    def _fault(self, pwm, n: int) -> np.ndarray:
        inj = self.injection
        t = self._tick * self.dt
        self._tick += n
        pwm = np.array(pwm, float)
        if inj.motor is not None and t >= inj.onset:
            pwm[inj.motor] *= inj.motor_gain
        lim = inj.soc_limit(t)
        if lim is not None and self.x[16] > lim:
            self.x = self.x.copy()
            self.x[16] = lim
        return pwm

    def run(self, pwm, fext):
        """The plant's run with the faulty motor and the sagging battery."""
        n = np.asarray(fext).reshape(-1, 3).shape[0]
        return super().run(self._fault(pwm, n), fext)


class FaultySensors(Sensors):
    """The harness's sensors with the mocap-loss, bad-frame and IMU-bias faults of
    ``injection``, in the sensors' public API: a lost frame is missed (``"drop"``) or the
    last one repeated (``"stale"``); the gap-aware estimator delivers the first frame after a
    loss with its true interval (a frame counter tells the stack how many frames it missed)."""

    def __init__(self, sim, rng, noise: bool = True, *, injection: Injection):
        super().__init__(sim, rng, noise=noise)
        self.injection = injection
        self._fresh_k = 0  # tick of the last sample that reached the estimator

    def reset(self, x0, voltage) -> None:
        """Reset, with the injection's accelerometer bias."""
        super().reset(x0, voltage)
        if self.injection.accel_bias is not None:
            self.accel_bias = self.injection.accel_bias.copy()

    def _bad_frame(self, state_then: np.ndarray) -> np.ndarray:
        """A 1 m jump in a seeded direction, or NaN, on a seeded fraction of frames."""
        inj = self.injection
        if inj.frame_rng is None:
            return state_then
        r = inj.frame_rng
        bad = r.random() < inj.frame_p
        direction = r.normal(size=3)
        if not bad:
            return state_then
        state = np.array(state_then, float)
        if inj.fault.kind == "mocap_nan":
            state[0:3] = np.nan
            state[8] = np.nan
        else:
            state[0:3] += direction / np.linalg.norm(direction)
        inj.lost += 1
        return state

    def mocap(self, state_then: np.ndarray, tick: int | None = None) -> None:
        """A mocap sample at physics tick ``tick``, through the faulty link."""
        inj = self.injection
        if inj.loss is None:
            return super().mocap(self._bad_frame(state_then), tick)
        if tick is None:
            raise ValueError("faults: a mocap loss is timed by the sample's tick; the harness "
                             "passes it to Sensors.mocap")
        if inj.loss[0] <= tick * self.sim.physics_dt < inj.loss[1]:
            inj.lost += 1
            return self.repeat() if inj.fault.mode == "stale" else self.miss()
        gap = tick - self._fresh_k
        self._fresh_k = tick
        if inj.fault.estimator == "gap-aware" and gap > self.mocap_every:
            # the prototype fix: difference over the true time since the last fresh sample
            return self.deliver(*self.measure(state_then), interval=gap * self.sim.physics_dt)
        return super().mocap(state_then, tick)

    def imu(self, state_now: np.ndarray, specific_force=None) -> None:
        """The IMU sample, with the injection's attitude and rate biases."""
        super().imu(state_now, specific_force)
        inj = self.injection
        if inj.att_bias is not None:
            self.att = self.att + inj.att_bias
            self.rates = self.rates + inj.rate_bias


class SkippingLaw:
    """A law whose solves ``first .. first+count-1`` (0-based call index) are skipped: the j-th
    skipped solve returns move j of the last real plan (held past the horizon), status
    :data:`SKIPPED`; ``plan`` is then that plan shifted by j moves."""

    def __init__(self, law, N: int, nu: int, first: int, count: int):
        self.law, self.N, self.nu = law, N, nu
        self.first, self.count = int(first), int(count)
        self.calls = 0
        self.skipped = 0
        self._j = 0  # moves since the last real solve (0: the last call solved)
        self._plan: np.ndarray | None = None

    def __getattr__(self, name):  # ctl, spec, ... of the wrapped law
        if name == "law":
            raise AttributeError(name)
        return getattr(self.law, name)

    def solve(self, x, w, ud):
        i = self.calls
        self.calls += 1
        if self._plan is not None and self.first <= i < self.first + self.count:
            self._j += 1
            self.skipped += 1
            return self._plan[min(self._j, self.N - 1)].copy(), SKIPPED
        u, status = self.law.solve(x, w, ud)
        self._j = 0
        self._plan = np.asarray(self.law.plan, float).reshape(self.N, self.nu).copy()
        return u, status

    @property
    def plan(self) -> np.ndarray:
        """The plan the last call followed, (N, nu)."""
        if self._j == 0 or self._plan is None:
            return self.law.plan
        idx = np.minimum(np.arange(self.N) + self._j, self.N - 1)
        return self._plan[idx].copy()


def fault_world(inj: Injection, pwm_max: float | None = None) -> World:
    """The world a flight with ``inj`` flies in: its faulty plant and sensors, and the PWM
    clipped at ``pwm_max`` (default: the harness's full duty cycle)."""
    return World(plant=functools.partial(FaultyPlant.from_config, injection=inj),
                 sensors=functools.partial(FaultySensors, injection=inj),
                 pwm_max=WORLD.pwm_max if pwm_max is None else float(pwm_max))


def reset_laws(laws: dict) -> None:
    """Cold-start every law (fresh C workspace), so each flight is independent."""
    for law in laws.values():
        ctl = getattr(law, "ctl", None)
        if ctl is not None and hasattr(ctl, "init"):
            ctl.init()


# ---------------------------------------------------------------------------------------------
# Flying and measuring
def fly_fault(cfg: Config, fault: Fault, laws: dict, *, seed: int, scenario: str = "helix",
              duration: float = 12.0, deadline_policy: str | None = "count",
              pwm_max: float | None = None, controller: str = "mpc"):
    """Fly ``fault`` once with the MPC stack on ``laws`` (cold-started first), or with the
    baseline ``controller`` (``laws`` unused), in the fault's world (:func:`fault_world`);
    returns ``(log, injection, stack)``. A baseline's skipped solve holds its previous command
    (it has no plan)."""
    cfg2, inj = realize(cfg, fault, seed, deadline_policy)
    sc = flight_scenario(scenario, cfg2.sim, duration)
    if controller != "mpc":
        stack = make_controller(cfg2, controller, sc)
        if fault.kind == "skip":
            inj.end = inj.onset
            for lp in stack.loops:
                Ts = lp.period * cfg2.sim.physics_dt
                first = math.ceil(inj.onset / Ts - 1e-9)
                _skip_holding(lp, first, int(fault.value))
                inj.end = max(inj.end, (first + int(fault.value)) * Ts)
    else:
        reset_laws(laws)
        use = dict(laws)
        if fault.kind == "skip":
            for name, first in inj.skip_first.items():
                spec = cfg2.controllers[name]
                use[name] = SkippingLaw(laws[name], spec.N, spec.nu, first, int(fault.value))
        stack = FlightStack(cfg2, use, sc)
    log = fly(cfg2, sc, stack, world=fault_world(inj, pwm_max), seed=seed)
    return log, inj, stack


def _skip_holding(loop, first: int, count: int) -> None:
    """Make calls ``first .. first+count-1`` of ``loop`` skipped: its previous output holds."""
    compute, calls, last = loop.compute, [0], [None]

    def skipping(tick, t):
        i = calls[0]
        calls[0] += 1
        if first <= i < first + count and last[0] is not None:
            return last[0], SKIPPED, None
        out = compute(tick, t)
        last[0] = out[0]
        return out

    loop.compute = skipping


def flight_metrics(log, inj: Injection) -> dict:
    """The per-flight numbers of the fault table (see the module doc)."""
    C = log.columns
    t = np.asarray(C["t"])
    e = deviation(log)
    nan = not all(np.all(np.isfinite(np.asarray(v, float))) for v in C.values())
    crash_t = log.crashed_t
    after = t >= inj.onset - 1e-9
    ea = np.where(np.isfinite(e[after]), e[after], np.inf)
    worst = float(np.max(ea)) if ea.size else float("nan")
    out = np.flatnonzero(ea > RECOVERY_TOL)
    t_a = t[after]
    t_last_out = float(t_a[out[-1]]) if out.size else None
    T = float(t[-1])
    recovered = (not nan and crash_t is None
                 and (t_last_out is None or t_last_out <= T - RECOVERY_HOLD))
    rec_time = None
    if recovered:
        rec_time = 0.0 if t_last_out is None else max(0.0, t_last_out - inj.end)
    phi, theta = np.asarray(C["phi"]), np.asarray(C["theta"])
    tilt = np.degrees(np.arccos(np.clip(np.cos(phi) * np.cos(theta), -1, 1)))
    pwm = pwm_of(log)
    fin = np.all(np.isfinite(pwm), axis=1)
    clip = log.pwm_max
    flying = (t >= inj.onset - 1e-9) & (t <= (T if crash_t is None else crash_t))
    sat_by_motor = [float(np.mean(at_clip(pwm[flying & fin, i], clip))) if np.any(flying & fin)
                    else 0.0 for i in range(4)]
    statuses = {name: {int(k): int(v) for k, v in lp["statuses"].items()}
                for name, lp in log.loops.items() if lp.get("kind", "control") == "control"}
    observed = {name: {int(k): int(v) for k, v in lp["statuses"].items()}
                for name, lp in log.loops.items() if lp.get("kind") == "observer"}
    solves = sum(sum(s.values()) for s in statuses.values())
    count = lambda pred: sum(v for s in statuses.values() for k, v in s.items() if pred(k))
    tail = t >= T - 1.0
    return {
        "onset_s": round(inj.onset, 4), "end_s": round(inj.end, 4),
        "motor": inj.motor,
        "nan": bool(nan), "crashed": crash_t is not None,
        "crash_t": None if crash_t is None else float(crash_t),
        "worst_dev_m": worst,
        "final_err_m": float(np.mean(e[tail])) if np.all(np.isfinite(e[tail])) else float("inf"),
        "recovered": bool(recovered), "recovery_s": rec_time,
        "max_tilt_deg": float(np.nanmax(tilt)) if np.any(np.isfinite(tilt)) else float("nan"),
        "min_z_m": float(np.nanmin(C["z"])),
        "pwm_max": float(np.max(pwm[fin])) if fin.any() else float("nan"),
        "pwm_saturated_frac": float(np.mean(np.any(at_clip(pwm[fin], clip), axis=1)))
        if fin.any() else float("nan"),
        "pwm_saturated_by_motor": sat_by_motor,  # from the onset to the end (or the crash)
        "solves": int(solves),
        "status_active": int(count(lambda k: k == 1)),
        "status_max_iter": int(count(lambda k: k == 2)),
        "status_rejected": int(count(lambda k: k < 0)),
        "status_skipped": int(count(lambda k: k == SKIPPED)),
        "statuses": statuses,
        "observer_statuses": observed,  # 0 corrected, 1 predicted, 2 gated, -1 bad frame
        "frames_gated": int(sum(v for s in observed.values() for k, v in s.items() if k == 2)),
        "frames_rejected": int(sum(v for s in observed.values() for k, v in s.items() if k < 0)),
        "deadline_misses": deadline_misses(log),
        "mocap_lost": int(inj.lost),
        "wall_s": float(log.wall_s),
    }


def run_one(cfg: Config, fault: Fault, laws: dict, seed: int, **kw) -> dict:
    """Fly one (fault, seed); exceptions are caught and reported, never raised."""
    rec = {"fault": fault.name, "seed": int(seed), "exception": None}
    try:
        log, inj, _ = fly_fault(cfg, fault, laws, seed=seed, **kw)
        rec.update(flight_metrics(log, inj))
    except Exception as e:  # a crash of the software is a result
        rec["exception"] = f"{type(e).__name__}: {e}"
        rec["traceback"] = traceback.format_exc()
        rec.update(nan=False, crashed=False, recovered=False, worst_dev_m=float("nan"))
    return rec


if __name__ == "__main__":  # pragma: no cover: the CLI lives in fault_campaign
    sys.exit(__import__("firmware_sim.fault_campaign", fromlist=["main"]).main(sys.argv[1:]))
