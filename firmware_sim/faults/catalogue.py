"""The fault catalogue: what a fault is (:class:`Fault`, one scenario option), the campaign's
faults (:data:`FAULTS`) and the variants that locate the limits (:data:`EXTRA`); see
:mod:`firmware_sim.faults`."""

from __future__ import annotations

from dataclasses import dataclass

SKIPPED = 99  # status of a skipped solve (fault injection, not a solver status)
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
