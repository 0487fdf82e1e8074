"""Sensor models: motion capture, IMU, battery voltage, and the stack's velocity estimate.

- Motion capture (``sim.mocap_rate``, 120 Hz): position and yaw of the plant ``sim.mocap_latency``
  seconds ago (rounded to physics ticks), plus Gaussian noise ``sim.mocap_noise`` (m; yaw gets
  the same number in rad).
- Velocity: the flight stack does not see the plant's velocity. It differentiates successive
  mocap positions and low-pass filters the result (first order, cut-off ``sim.velocity_filter_hz``).
- IMU: roll, pitch and body rates p, q, r of the plant now, plus Gaussian noise
  (``sim.imu_angle_noise``, ``sim.imu_rate_noise``), and an accelerometer: the specific force
  in the body frame (:meth:`~firmware_sim.world.plant.Plant.specific_force`) plus Gaussian noise
  ``sim.accel_noise`` and a constant bias ``accel_bias`` (zero unless a fault sets it).
- Frame counter: ``frame`` counts the motion-capture frames delivered, so that the stack can
  tell a new frame from a missing or repeated one. A link delivers frames (:meth:`Sensors.deliver`,
  what :meth:`Sensors.mocap` does with each measured frame), repeats the last one
  (:meth:`Sensors.repeat`) or misses one (:meth:`Sensors.miss`): the public API a faulty link
  (:mod:`firmware_sim.faults`) is written in.
- Battery: terminal voltage through a first-order filter (time constant ``VOLTAGE_TAU``), no noise.

All noise comes from one seeded ``numpy.random.Generator``: same seed, same flight.
``noise=False`` gives exact (but still delayed and filtered) measurements.
"""

from __future__ import annotations

import math

import numpy as np

from firmware_sim.flight.stepping import Measurements, ticks as _ticks
from mpcgen.config.types import SimSettings

VOLTAGE_TAU = 0.5  # s


class Sensors:
    """The measurements the flight stack sees.

    Attributes (the latest values): ``pos`` (3,), ``yaw``, ``vel`` (3,), ``att`` (phi, theta),
    ``rates`` (p, q, r), ``accel`` (3,), ``voltage``, ``frame`` (frames delivered).
    """

    def __init__(self, sim: SimSettings, rng: np.random.Generator, noise: bool = True):
        self.sim = sim
        self.rng = rng
        # the accelerometer's noise has a stream of its own, so that adding it leaves the
        # other sensors' noise (and every flight without an accelerometer user) unchanged
        seq = getattr(rng.bit_generator, "seed_seq", None)
        self.rng_accel = np.random.default_rng(seq.spawn(1)[0] if seq is not None else 0)
        self.noise = noise
        dt = sim.physics_dt
        self.mocap_every = _ticks(1.0 / sim.mocap_rate, dt, "1/sim.mocap_rate", "sim.mocap_rate",
                                  sim.mocap_rate)
        self.latency_ticks = int(round(sim.mocap_latency / dt))
        self.mocap_dt = self.mocap_every * dt
        wc = 2 * math.pi * sim.velocity_filter_hz
        self.vel_alpha = self.mocap_dt * wc / (1.0 + self.mocap_dt * wc)
        self.pos = np.zeros(3)
        self.yaw = 0.0
        self.vel = np.zeros(3)
        self.att = np.zeros(2)
        self.rates = np.zeros(3)
        self.accel = np.zeros(3)
        self.accel_bias = np.zeros(3)
        self.frame = 0
        self.missed = 0  # frames that did not arrive (miss)
        self.voltage = 0.0
        self._last_pos = None
        self._v_tick = None

    def reset(self, x0: np.ndarray, voltage: float) -> None:
        """Start from a plant state (at rest, e.g. hovering)."""
        self.pos = x0[0:3].copy()
        self.yaw = float(x0[8])
        self.vel = np.zeros(3)
        self._last_pos = self.pos.copy()
        self.att = x0[6:8].copy()
        self.rates = x0[9:12].copy()
        self.voltage = voltage
        self.frame = 0
        self.missed = 0
        self._v_tick = 0

    def _n(self, sigma: float, size=None):
        if not self.noise or sigma == 0.0:
            return np.zeros(size) if size is not None else 0.0
        return self.rng.normal(0.0, sigma, size)

    def mocap_ticks(self, k0: int, k1: int) -> range:
        """Mocap sample ticks in the half-open interval (k0, k1]."""
        first = (k0 // self.mocap_every + 1) * self.mocap_every
        return range(first, k1 + 1, self.mocap_every)

    def mocap(self, state_then: np.ndarray, tick: int | None = None) -> None:
        """One mocap sample of the (delayed) plant state ``state_then``, taken at physics tick
        ``tick`` (the harness says which; a faulty link times its faults by it): measured
        (:meth:`measure`), then delivered (:meth:`deliver`)."""
        self.deliver(*self.measure(state_then))

    def measure(self, state_then: np.ndarray) -> tuple[np.ndarray, float]:
        """The position and yaw a mocap frame of ``state_then`` measures (with noise)."""
        pos = state_then[0:3] + self._n(self.sim.mocap_noise, 3)
        yaw = float(state_then[8]) + self._n(self.sim.mocap_noise)
        return pos, yaw

    def deliver(self, pos, yaw: float, gap: int = 1, interval: float | None = None) -> None:
        """A frame reaches the stack: position, yaw, the frame counter advanced by ``gap``
        (frames since the last delivered one), and the filtered-difference velocity: the
        difference to the last delivered position over ``interval`` seconds (default one mocap
        period, as a stack without a frame counter computes it)."""
        pos = np.asarray(pos, float)
        raw = (pos - self._last_pos) / (self.mocap_dt if interval is None else interval)
        self.vel = self.vel + self.vel_alpha * (raw - self.vel)
        self._last_pos = pos
        self.pos, self.yaw = pos, float(yaw)
        self.frame += gap

    def repeat(self) -> None:
        """The link repeats its last frame (the counter does not advance; the differenced
        velocity sees a zero difference)."""
        self.deliver(self._last_pos.copy(), self.yaw, gap=0)

    def miss(self) -> None:
        """A frame that does not arrive: nothing reaches the stack (position, yaw, velocity
        estimate and frame counter hold); counted in ``missed``."""
        self.missed += 1

    def imu(self, state_now: np.ndarray, specific_force=None) -> None:
        """Sample the IMU at the current plant state (and the accelerometer, given the
        plant's specific force there)."""
        self.att = state_now[6:8] + self._n(self.sim.imu_angle_noise, 2)
        self.rates = state_now[9:12] + self._n(self.sim.imu_rate_noise, 3)
        if specific_force is not None:
            noise = (self.rng_accel.normal(0.0, self.sim.accel_noise, 3)
                     if self.noise and self.sim.accel_noise > 0 else 0.0)
            self.accel = np.asarray(specific_force, float) + self.accel_bias + noise

    def measurements(self) -> Measurements:
        """The latest values as the flight software's :class:`~firmware_sim.flight.stepping.Measurements`."""
        return Measurements(position=self.pos, yaw=self.yaw, frame=self.frame, velocity=self.vel,
                            attitude=self.att, rates=self.rates, specific_force=self.accel,
                            voltage=self.voltage)

    def battery(self, voltage: float, tick: int) -> None:
        """Filter the battery voltage (exact discretisation over the ticks since the last call)."""
        elapsed = (tick - self._v_tick) * self.sim.physics_dt
        self._v_tick = tick
        a = 1.0 - math.exp(-elapsed / VOLTAGE_TAU)
        self.voltage += a * (voltage - self.voltage)
