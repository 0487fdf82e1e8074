"""A fault realised for one seed (:class:`Injection`): its onset, its motor, its tilt axis, its
bias signs, ... from the fault's own random numbers (:func:`fault_rng`), and the config the
flight flies (latency, IMU noise, deadline policy)."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from firmware_sim.faults.catalogue import Fault
from firmware_sim.world.plant import PlantParams, soc_for_voltage
from mpcgen.config.types import Config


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
        # the state of charge whose voltage at hover (sim.hover_current) is the fault's
        inj.soc_sag = soc_for_voltage(PlantParams.from_config(cfg.vehicle, sim), v, sim.hover_current)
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
