"""The typed specification a config is read into: :class:`Config` and its parts.

Everything downstream of :mod:`mpcgen.config.loader` receives a :class:`Config`; nothing
downstream re-reads TOML.
"""

from __future__ import annotations

import enum
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np


class Law(enum.Enum):
    """Which control law ``NAME_solve`` applies."""

    EXPLICIT = "explicit"  # unconstrained first move, then clipping (the paper)
    QP = "qp"  # first move of the exact box-constrained optimum
    PWA = "pwa"  # the QP's first move as explicit MPC (NAME_pwa, mpcgen/pwa.py); NAME_solve runs it, QP fallback


# Named symbolic models: labels of states, inputs and outputs, in the order the generated C
# expects them. ``mpcgen.models`` builds them from the nonlinear quadrotor.
NAMED_MODELS: dict[str, dict[str, tuple[str, ...]]] = {
    "quadrotor.altitude": {"states": ("z", "zdot"), "inputs": ("U1",), "outputs": ("z",)},
    "quadrotor.xy": {
        "states": ("x", "xdot", "y", "ydot"),
        "inputs": ("theta_d", "phi_d"),
        "outputs": ("x", "y"),
    },
    "quadrotor.attitude": {
        "states": ("phi", "p", "theta", "q", "psi", "r"),
        "inputs": ("U2", "U3", "U4"),
        "outputs": ("phi", "theta", "psi"),
    },
    # the attitude model with the motors' first-order lag (vehicle.motor_tau): U2_act..U4_act
    # are the torques the rotors deliver, lagging the commanded U2..U4
    "quadrotor.attitude_lag": {
        "states": ("phi", "p", "theta", "q", "psi", "r", "U2_act", "U3_act", "U4_act"),
        "inputs": ("U2", "U3", "U4"),
        "outputs": ("phi", "theta", "psi"),
    },
}

# The named models that play each role of the cascade (firmware_sim.flight.stack).
MODEL_FAMILIES = {
    "quadrotor.altitude": ("quadrotor.altitude",),
    "quadrotor.xy": ("quadrotor.xy",),
    "quadrotor.attitude": ("quadrotor.attitude", "quadrotor.attitude_lag"),
}

C_IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
C_KEYWORDS = frozenset(
    "auto break case char const continue default do double else enum extern float for goto if "
    "inline int long register restrict return short signed sizeof static struct switch typedef "
    "union unsigned void volatile while _Bool _Complex _Imaginary".split()
)


@dataclass(frozen=True)
class Vehicle:
    """Physical parameters of the quadrotor (``[vehicle]``); defaults are the QDrone 2
    estimates (config.toml gives each one's source and confidence)."""

    mass: float = 1.504
    g: float = 9.81
    inertia: tuple[float, float, float] = (0.0128, 0.0134, 0.0230)
    model_inertia: tuple[float, float, float] = (0.01277, 0.01337, 0.03047)
    arm_roll: float = 0.1068
    arm_pitch: float = 0.0879
    thrust_max: float = 8.5
    lift_constant: float = 1.895e-6
    yaw_coefficient: float = 0.01234
    motor_tau: float = 0.04
    rotor_inertia: float = 2e-5
    drag_linear: tuple[float, float, float] = (0.5, 0.5, 0.3)
    drag_angular: tuple[float, float, float] = (0.005, 0.005, 0.01)
    model_drag: bool = False  # the controllers' named models include the linear drag above
    pwm_map: tuple[tuple[float, ...], ...] = (
        (0.0489, -0.4581, 0.5566, 5.1335),
        (0.0489, -0.4581, -0.5566, -5.1335),
        (0.0489, 0.4581, 0.5566, -5.1335),
        (0.0489, 0.4581, -0.5566, 5.1335),
    )
    pwm_map_voltage: float = 12.9  # battery voltage at which pwm_map gives its thrust (see config.toml)
    battery_capacity_ah: float = 3.7
    battery_v_full: float = 16.6
    battery_v_cutoff: float = 14.0
    battery_r_internal: float = 0.022


@dataclass(frozen=True)
class Target:
    """Timing of the flight computer (``[target]``).

    ``timing`` says where a solve's time on the target comes from: ``"work"`` (default) from
    its counted work, ``solve_base_us + iteration_us * iterations`` (the QP iterations the
    solver reports; a law that reports none counts as 0 iterations), so that a flight depends
    on the config and the seed alone; ``"host"`` from the solve's time measured on this host
    times ``scale`` (a Jetson Xavier NX core is several times slower than a desktop x86 core),
    which depends on the host's speed and load.
    ``budget_us`` maps a controller name to its time budget per solve on the target, in µs;
    a controller not listed gets ``default_budget_fraction`` of its sample period.
    """

    timing: str = "work"
    clock_mhz: float = 1900.0  # the target core's clock (a Jetson Xavier NX Carmel core)
    ipc: float = 1.0  # instructions per cycle assumed of it (mpcgen bench's flight table)
    solve_base_us: float = 3.0  # target µs of a solve's fixed work (mpcgen bench calibrates it)
    iteration_us: float = 0.5  # target µs per QP iteration (a factor update and a solve)
    scale: float = 5.0
    budget_us: dict[str, float] = field(default_factory=dict)
    default_budget_fraction: float = 0.2


@dataclass(frozen=True)
class SimSettings:
    """Software-in-the-loop settings (``[sim]``), read by ``firmware_sim``."""

    preview: bool = True  # references over the horizon from the trajectory's known future
    attitude_reference: str = "planned"  # "planned" (x-y MPC's planned moves) or "held"
    input_feedforward: bool = True  # the MPCs' input target follows the trajectory's steady input
    estimate_latency: bool = False  # the MPC stack learns the mocap latency in flight
    tilt_compensation: bool = True  # the MPC stack's thrust is U1 / (cos phi cos theta)
    # the x-y MPC's tilts are accelerations g theta, turned into attitudes by the thrust's
    # direction (atan) and measured back the same way (firmware_sim.flight.frames.tilt_command)
    tilt_inversion: bool = False
    takeoff_altitude: float = 1.0  # m; the helix (66) is flown around it
    lemniscate_altitude: float = 1.0  # m; (67) gives no z
    seed: int = 0
    physics_dt: float = 1.0 / 600.0  # s; integrator step of the plant (<= 5 ms)
    mocap_rate: float = 120.0  # Hz
    mocap_noise: float = 0.0005  # m, 1-sigma
    mocap_latency: float = 0.005  # s
    imu_angle_noise: float = 0.002  # rad, 1-sigma
    imu_rate_noise: float = 0.01  # rad/s, 1-sigma
    accel_noise: float = 0.05  # m/s^2, 1-sigma, accelerometer (specific force, body frame)
    velocity_filter_hz: float = 15.0  # cut-off of the filtered-difference velocity estimate
    gust_force: float = 2.5  # N, peak of the wind gust (scenario 3)
    gust_noise: float = 0.25  # relative amplitude of the gust's coloured noise (clip; sigma = half)
    gust_tau: float = 0.3  # s, time constant of the gust's coloured noise
    gust_ramp: float = 0.3  # s, duration of the 1-cos ramps at the start and end of the gust
    gust_direction_deg: float = 45.0  # direction of the gust force in the x-y plane
    gust_intervals: str = "common"  # "common": 7.005-23 s for every controller; "table5": per row
    wind_duration: float = 30.0  # s, length of the wind hover scenario
    hover_current: float = 22.0  # A drawn at hover (sets the battery current model)
    battery_soc0: float = 1.0  # state of charge at take-off
    battery_thrust_exponent: float = 2.0  # thrust at fixed PWM ~ (V / V_full)^exponent
    battery_compensation: bool = True  # the stack scales PWM by (V_full / V_measured)^exponent
    deadline_policy: str = "late"  # over budget: "late" (applied late), "hold", or "count" only
    piv_rate: float = 200.0  # Hz, rate of the PIV baselines (commander and stabilizer)
    # [[sim.scenario]] tables of a config that is not the quadrotor cascade, read by
    # firmware_sim.generic (which validates them).
    scenario: tuple[dict, ...] = ()
    rejoin_time: float = 1.0  # s, the MPC stack's blend back onto the trajectory after a hold


@dataclass(frozen=True)
class Analysis:
    """Closed-loop analysis of the cascade (``[analysis]``, used by ``mpcgen check``).

    ``delay`` maps a controller name to the time between its sampling and its output taking
    effect (computation and sensing), in s. ``resolution`` is the time grid of the lifted
    model (it must divide every Ts and delay). ``--strict`` fails when the cascade is
    unstable or a loop's delay margin is below ``min_delay_margin`` (s) or its gain range
    does not include [1 / min_gain_margin, min_gain_margin].
    """

    delay: dict[str, float] = field(default_factory=dict)
    resolution: float = 0.001
    min_delay_margin: float = 0.0
    min_gain_margin: float = 1.0


TIMINGS = ("work", "host")  # [target].timing: counted work, or host time x scale

# The string settings of [sim] and the values each may take.
SIM_CHOICES = {
    "attitude_reference": ("planned", "held"),
    "gust_intervals": ("common", "table5"),
    "deadline_policy": ("late", "hold", "count"),
}


@dataclass(frozen=True)
class MatrixModel:
    """A linear model of one controller: ``xdot = A x + B u + affine`` (with ``discrete``,
    ``x(k+1) = A x(k) + B u(k) + affine`` at the controller's Ts) and ``y = C x + D u +
    y_offset``.

    Given as matrices, or obtained from a CasADi function (``source`` says which) linearised
    at the operating point ``x_op``, ``u_op``; ``function`` is then that CasADi function
    ``(x, u) -> xdot[, y]``, for the SIL. ``names`` holds the optional state, input and
    output names (keys "states", "inputs", "outputs").
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    affine: np.ndarray
    D: np.ndarray | None = None
    y_offset: np.ndarray | None = None
    discrete: bool = False
    names: dict[str, tuple[str, ...]] = field(default_factory=dict)
    source: str = "matrices"
    function: Any = None
    x_op: np.ndarray | None = None
    u_op: np.ndarray | None = None


DISTURBANCE_MODELS = ("input", "output", "none")


@dataclass(frozen=True)
class ObserverSpec:
    """An offset-free Kalman observer of one controller (``[controllers.NAME.observer]``).

    The observer's state is ``[x; d; b]``: the model's states, ``nd`` constant disturbances
    (``"input"``: one on each input, entering as ``B d``; ``"output"``: a bias on each output;
    ``"none"``) and one constant bias on each derivative measurement. It measures the model's
    outputs ``C x`` (plus ``d`` for output disturbances) and, for each state index ``k`` of
    ``derivative_of``, the state's time derivative ``(A x + B (u + d) + c)_k + b_k`` (an
    accelerometer, for a velocity state). ``rate`` (Hz) and ``delay`` (s) default to the
    simulator's motion-capture rate and latency (``None`` here).
    """

    disturbance: str
    nd: int
    rate: float | None
    delay: float | None
    derivative_of: tuple[int, ...]
    derivative_bias: bool
    process_noise: np.ndarray  # (ns, ns) covariance per observer step, ns = nx + nd + nb
    measurement_noise: np.ndarray  # (nm, nm)
    gate: float  # innovations beyond gate sigmas on any channel are rejected; 0: no gate
    max_std: float  # an output's std above this marks the estimate unreliable
    gate_reset: int  # after this many gated frames in a row, the next frame is accepted
    max_delay: float = 0.25  # s, the longest delay the C's input buffer holds (set at run time)
    initial_std: np.ndarray | None = None  # (ns,): added to the initial covariance's diagonal

    @property
    def nb(self) -> int:
        """Bias states (one per derivative measurement, when estimated)."""
        return len(self.derivative_of) if self.derivative_bias else 0


@dataclass(frozen=True)
class Constraint:
    """``lb <= Ax x(k+i) + Au u(k+i) <= ub`` on the predicted steps ``steps``
    (``[[controllers.NAME.constraint]]``); an absent side is ±inf. ``soft``: the weight ρ of
    the quadratic penalty ρ s² on the slack s of each row and step (None: hard)."""

    Ax: np.ndarray
    Au: np.ndarray
    lb: np.ndarray
    ub: np.ndarray
    steps: tuple[int, ...]
    soft: float | None = None


@dataclass(frozen=True)
class ControllerSpec:
    """One MPC (``[controllers.NAME]``)."""

    name: str
    Ts: float
    N: int
    Q: np.ndarray
    R: np.ndarray
    u_min: np.ndarray
    u_max: np.ndarray
    u_ref: np.ndarray
    law: Law
    model: str | MatrixModel
    nx: int
    nu: int
    ny: int
    qp_max_iter: int
    input_guard: float  # |x|, |w|, |ud| above this are rejected as absurd by the C
    optimize: str = "speed"  # "speed": dense gains per block; "size": Toeplitz gradient, less data
    terminal: str | np.ndarray | None = None  # "dare", a (nx, nx) weight P, or None (no term)
    y_min: np.ndarray | None = None  # output bounds on steps 1..N (absent side: -inf / +inf)
    y_max: np.ndarray | None = None
    du_min: np.ndarray | None = None  # bounds on u(k+i) - u(k+i-1), i = 0..N-1
    du_max: np.ndarray | None = None
    Rd: np.ndarray | None = None  # weight on the same differences
    constraints: tuple[Constraint, ...] = ()
    # move blocking: the lengths of the blocks of steps over which each input is held (they
    # sum to N; Nc is [1] * (Nc - 1) + [N - Nc + 1]); None: every move free
    move_blocks: tuple[int, ...] | None = None
    y_soft: np.ndarray | None = None  # (ny,) bool: output bounds that are soft
    soft_weight: float = 0.0  # quadratic weight rho of a soft output's slack (rho s^2)
    soft_l1: float = 0.0  # exact L1 weight of a soft output's slack (l1 s)

    @property
    def general(self) -> bool:
        """Whether the QP has more than input bounds (the general-inequality solver)."""
        return (self.y_min is not None or self.du_min is not None or self.Rd is not None
                or bool(self.constraints) or self.move_blocks is not None)

    @property
    def n_moves(self) -> int:
        """The free moves per input: the blocks (N without blocking)."""
        return self.N if self.move_blocks is None else len(self.move_blocks)
    observer: ObserverSpec | None = None  # offset-free state estimator ([controllers.NAME.observer])
    region: dict | None = None  # the keys of [controllers.NAME.region] (mpcgen.config.region)

    @property
    def nd(self) -> int:
        """Disturbance states the MPC's model is augmented with (0 without an observer)."""
        return 0 if self.observer is None else self.observer.nd

    @property
    def nx_model(self) -> int:
        """States of the model itself; ``nx`` (what the C takes) adds the ``nd`` disturbances."""
        return self.nx - self.nd

    @property
    def labels(self) -> dict[str, tuple[str, ...]]:
        """State, input and output labels (the model's names, else x0.., u0.., y0..)."""
        if isinstance(self.model, str):
            lab = dict(NAMED_MODELS[self.model])
        else:
            default = {
                "states": tuple(f"x{i}" for i in range(self.nx_model)),
                "inputs": tuple(f"u{i}" for i in range(self.nu)),
                "outputs": tuple(f"y{i}" for i in range(self.ny)),
            }
            lab = {k: self.model.names.get(k, v) for k, v in default.items()}
        if self.observer is not None:
            on = lab["inputs"] if self.observer.disturbance == "input" else lab["outputs"]
            lab["states"] = tuple(lab["states"]) + tuple(f"d_{n}" for n in on)
        return lab


@dataclass(frozen=True)
class CascadeLink:
    """Input j of controller ``source`` is the reference of output ``into[j]`` of ``target``."""

    source: str
    target: str
    into: tuple[int, ...]


@dataclass(frozen=True)
class Config:
    """A validated configuration."""

    name: str
    path: Path | None
    sha256: str
    vehicle: Vehicle | None
    controllers: dict[str, ControllerSpec]
    cascade: tuple[CascadeLink, ...]
    target: Target
    sim: SimSettings
    analysis: Analysis = field(default_factory=lambda: Analysis())

    def controller_for(self, model: str) -> ControllerSpec | None:
        """The controller whose model is the named model ``model`` (or one of its family in
        ``MODEL_FAMILIES``: ``"quadrotor.attitude"`` also finds ``"quadrotor.attitude_lag"``)."""
        family = MODEL_FAMILIES.get(model, (model,))
        for c in self.controllers.values():
            if c.model in family:
                return c
        return None


# ------------------------------------------------------------------------------------------
