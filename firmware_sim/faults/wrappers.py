"""The wrappers a fault flies through: the faulty plant and sensors of a flight's world
(:func:`fault_world`, passed to :func:`firmware_sim.harness.fly`), the MPC law whose solves are
skipped (:class:`SkippingLaw`) and a baseline loop that holds through skipped calls."""

from __future__ import annotations

import functools

import numpy as np

from firmware_sim.faults.catalogue import SKIPPED
from firmware_sim.faults.injection import Injection
from firmware_sim.harness import WORLD, World
from firmware_sim.world.plant import Plant
from firmware_sim.world.sensors import Sensors
from mpcgen.config.types import Config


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


def hold_through_skips(loop, first: int, count: int) -> None:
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
