"""What mpcgen accepts beyond types: sizes, names, numeric ranges.

The bounds keep every command within bounded time and memory on any accepted config
(``mpcgen check`` of the largest within a minute: docs/reliability.md), names clear of the
generated files and symbols, and the values the models, the generated C and the simulator
rely on. Each check raises :class:`~mpcgen.config.ConfigError` naming the key.
"""

from __future__ import annotations

import functools
import re

import numpy as np

from mpcgen.config.readers import ConfigError, positive
from mpcgen.config.types import SimSettings, Vehicle
from mpcgen.template_names import TEMPLATES, code_of

# Size bounds. Condensing, the generated data and `mpcgen check` grow with the QP size nz = N nu
# (as nz^2 to nz^3) and the parameters np = nx + N ny + nu: these keep `mpcgen check` of the
# largest accepted config within a minute (docs/reliability.md) and sit far above the
# paper's horizons of 10 to 15 and the few tens of variables of a flight MPC.
MAX_HORIZON = 500
MAX_QP_SIZE = 1000  # nz = N nu per controller
MAX_PARAMS = 4000  # np = nx + N ny + nu per controller
MAX_DIM = 60  # nx, nu, ny each
MAX_CONTROLLERS = 16
MAX_TOTAL_QP_SIZE = 3000  # sum of nz over the controllers of a config
MAX_NAME = 64  # characters of a config or controller name (file names, C identifiers)
MAX_ITER_CAP = 32767  # qp_max_iter: the smallest INT_MAX C99 allows (ws.max_iter is an int)
MAX_BOUND = 1e300  # |u_min|, |u_max|: the solver's bounds widened by its tolerance stay finite


def bounds(key: str, b: np.ndarray) -> np.ndarray:
    """``b`` (the bounds at ``key``) within +-MAX_BOUND."""
    for i, e in enumerate(b):
        if abs(e) > MAX_BOUND:
            raise ConfigError(f"{key}[{i}]", float(e), f"a bound within +-{MAX_BOUND:g} "
                              "(beyond it is no bound, and the solver's widened bound overflows)")
    return b


def sizes(key: str, N: int, nx: int, nu: int, ny: int) -> None:
    """The size bounds of one controller (see MAX_QP_SIZE)."""
    nz, npar = N * nu, nx + N * ny + nu
    if nz > MAX_QP_SIZE:
        raise ConfigError(f"{key}.N", N, f"N * {nu} inputs = {nz} QP variables at most {MAX_QP_SIZE}")
    if npar > MAX_PARAMS:
        raise ConfigError(f"{key}.N", N, f"{nx} states + N * {ny} outputs + {nu} inputs = {npar} "
                          f"parameters at most {MAX_PARAMS}")


def check_names(cname: str, names: list[str]) -> None:
    """Refuse controller names whose generated files or C symbols would collide."""
    if len(cname) > MAX_NAME:
        raise ConfigError("name", cname, f"a name of at most {MAX_NAME} characters")
    for n in names:
        if len(n) > MAX_NAME:
            raise ConfigError(f"controllers.{n[:20]}...", n, f"a name of at most {MAX_NAME} characters")
        clash = name_clash(cname, n, [m for m in names if m != n])
        if clash:
            raise ConfigError(f"controllers.{n}", n, f"a name whose generated code does not collide ({clash})")


@functools.lru_cache(maxsize=1)
def _template_names():
    """The C identifiers the templates give a controller and the solver, as (case, suffix)
    pairs: of a controller's header (seen by every controller's and the extension's
    translation unit), of its source (with the header), and of the solver (the ``cfg_``
    names its ``#define`` block maps; its macros keep the ``CFG_`` spelling)."""
    def read(*names):
        return "\n".join((TEMPLATES / n).read_text() for n in names if (TEMPLATES / n).is_file())

    def scan(text, pattern):
        return frozenset(("lower" if m.group(1).islower() else "upper", m.group(2))
                         for m in re.finditer(pattern, code_of(text)))

    header = scan(read("controller.h", "controller_general.h", "observer.h"), r"\$\{?([pP])\}?_(\w+)")
    source = header | scan(read("controller.c", "controller_general.c", "observer.c"), r"\b(ctl)_(\w+)")
    solver = scan(read("solver.h", "solver.c", "solver_general.h", "solver_general.c"), r"\b(cfg)_(\w+)")
    return header, source, solver


def name_clash(cfg_name: str, name: str, others=()) -> str | None:
    """Why controller ``name`` of config ``cfg_name`` cannot be generated, or None: its files
    would overwrite the shared solver's, its names would be spelled like the templates' (whose
    ``ctl_``/``cfg_`` names the generated ``#define`` lines map), or one of its C identifiers
    would be one of the solver's or of the controllers ``others``."""
    if name.lower() == f"{cfg_name}_solver".lower():
        return f"its files would be the shared solver's {cfg_name}_solver.c/.h"
    if re.match(r"(?i)cfg(_|$)", name) or re.match(r"(ctl|CTL)_", name):
        return "the names it gives would be the templates' own (their prefixes ctl_/cfg_)"

    header, source, solver = _template_names()

    def ids(prefix, suffixes):
        return {(prefix if case == "lower" else prefix.upper()) + "_" + s: s for case, s in suffixes}

    both = sorted(set(ids(name, source)) & set(ids(cfg_name, solver)))
    if both:
        return f"{both[0]} would be defined by the controller and by the solver"
    for other in others:
        both = sorted(set(ids(name, header)) & set(ids(other, header)))
        if both:
            return f"{both[0]} would be defined by controllers {name!r} and {other!r}"
    return None


def check_vehicle(v: Vehicle) -> None:
    """Physical ranges of [vehicle] that the models and the simulator rely on."""
    for f in ("mass", "g", "thrust_max", "motor_tau", "battery_capacity_ah", "pwm_map_voltage",
              "arm_roll", "arm_pitch", "lift_constant", "yaw_coefficient", "battery_v_full",
              "battery_v_cutoff"):
        positive(f"vehicle.{f}", getattr(v, f))
    for f in ("inertia", "model_inertia"):
        for i, e in enumerate(getattr(v, f)):
            if not 1e-9 <= e <= 1e6:
                raise ConfigError(f"vehicle.{f}[{i}]", e, "an inertia in [1e-9, 1e6] kg m^2")
    for f in ("rotor_inertia", "battery_r_internal"):
        if getattr(v, f) < 0:
            raise ConfigError(f"vehicle.{f}", getattr(v, f), "a number >= 0")
    for f in ("drag_linear", "drag_angular"):
        for i, e in enumerate(getattr(v, f)):
            if e < 0:
                raise ConfigError(f"vehicle.{f}[{i}]", e, "a drag coefficient >= 0")
    if v.battery_v_cutoff >= v.battery_v_full:
        raise ConfigError("vehicle.battery_v_cutoff", v.battery_v_cutoff,
                          f"a voltage below vehicle.battery_v_full = {v.battery_v_full}")
    if np.linalg.cond(np.array(v.pwm_map)) > 1e12:
        raise ConfigError("vehicle.pwm_map", [list(r) for r in v.pwm_map],
                          "an invertible 4x4 matrix (the stack solves it for the thrusts)")


MAX_SIM_DURATION = 600.0  # s: the harness keeps every step of a flight in memory
MIN_OBSERVER_RATE, MAX_OBSERVER_RATE = 0.01, 10_000.0  # Hz, observer.rate (mpcgen.observer)
MAX_LATENCY = 1.0  # s, sim.mocap_latency (as observer.delay)
MAX_SENSOR_RATE = 10_000.0  # Hz, sim.mocap_rate (an observer's default rate: as observer.rate) and piv_rate


def check_vehicle_sim(v: Vehicle, sim: SimSettings) -> None:
    """[vehicle] against the plant's RK4 step ``sim.physics_dt``: a lag, a drag or a rotational
    drag faster than the step makes the integration diverge (RK4 is stable for a decay rate
    times the step below 2.78)."""
    dt = sim.physics_dt
    if v.motor_tau < dt / 2.5:
        raise ConfigError("vehicle.motor_tau", v.motor_tau,
                          f">= sim.physics_dt / 2.5 = {dt / 2.5:.3g} s (the plant's RK4 "
                          "step is stable for physics_dt < 2.78 motor_tau)")
    for i, k in enumerate(v.drag_linear):
        if k / v.mass * dt > 2.5:
            raise ConfigError(f"vehicle.drag_linear[{i}]", k, f"<= 2.5 mass / sim.physics_dt = "
                              f"{2.5 * v.mass / dt:.3g} N s/m (the plant's RK4 step stays stable)")
    for i, k in enumerate(v.drag_angular):
        if k / v.inertia[i] * dt > 2.5:
            raise ConfigError(f"vehicle.drag_angular[{i}]", k, f"<= 2.5 inertia[{i}] / sim.physics_dt = "
                              f"{2.5 * v.inertia[i] / dt:.3g} N m s (the plant's RK4 step stays stable)")


def check_sim(sim: SimSettings) -> None:
    """Ranges of [sim] that the simulator relies on (its step divides every period: checked
    when it flies, against the controllers it flies)."""
    if not 0 < sim.physics_dt <= 0.005:
        raise ConfigError("sim.physics_dt", sim.physics_dt, "a step in (0, 0.005] s")
    for f in ("mocap_rate", "piv_rate", "gust_tau", "velocity_filter_hz", "takeoff_altitude",
              "lemniscate_altitude", "wind_duration"):
        positive(f"sim.{f}", getattr(sim, f))
    for f in ("mocap_latency", "mocap_noise", "imu_angle_noise", "imu_rate_noise", "accel_noise",
              "gust_force", "gust_noise", "gust_ramp", "hover_current", "battery_thrust_exponent",
              "rejoin_time"):
        if getattr(sim, f) < 0:
            raise ConfigError(f"sim.{f}", getattr(sim, f), "a number >= 0")
    for f in ("mocap_rate", "piv_rate"):
        if getattr(sim, f) > MAX_SENSOR_RATE:
            raise ConfigError(f"sim.{f}", getattr(sim, f), f"a rate in (0, {MAX_SENSOR_RATE:g}] Hz")
    if sim.mocap_latency > MAX_LATENCY:
        raise ConfigError("sim.mocap_latency", sim.mocap_latency, f"a latency in [0, {MAX_LATENCY:g}] s "
                          "(the observers' delays are bounded alike)")
    if sim.wind_duration > MAX_SIM_DURATION:
        raise ConfigError("sim.wind_duration", sim.wind_duration, f"at most {MAX_SIM_DURATION:g} s")
    if not 0 < sim.battery_soc0 <= 1:
        raise ConfigError("sim.battery_soc0", sim.battery_soc0, "a state of charge in (0, 1]")
