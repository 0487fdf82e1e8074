"""The nonlinear quadrotor plant of the SIL harness, built in CasADi.

State (17): ``[x y z  vx vy vz  phi theta psi  p q r  f1 f2 f3 f4  soc]``

- position and velocity in the inertial frame (z up), paper (17)-(19) with drag k_d^L and an
  external force (wind) ``F_ext``;
- ZYX Euler angles with the exact kinematics ``eta_dot = W(eta) gamma`` (inverse of R_R, (9));
- body rates with Euler's equation (12): ``I gamma_dot = tau - gamma x (I gamma) - mu - k_d^R gamma``
  with the rotor gyroscopic moment ``mu = I_R gamma x e3 * omega_Gamma`` ((15), (20)-(22));
- four rotor thrusts with a first-order lag ``motor_tau`` towards ``clip(F1 * PWM * (V/V_nom)^kappa,
  0, thrust_max)``, where ``F1 = 1 / (4 T_m[0,0])`` (PWM 1.0 ~ 5.11 N at ``V_nom = vehicle.pwm_map_voltage``,
  12.9 V: so that PWM 1.0 reaches ``thrust_max`` at full charge)
  and ``kappa = sim.battery_thrust_exponent`` (thrust ~ omega^2 ~ V^2 at fixed duty);
- battery state of charge: the current is ``I = c * sum f_i^1.5`` (momentum theory), with ``c``
  chosen so that hover draws ``sim.hover_current``; the terminal voltage is
  ``V = V_oc(soc) - R_int I`` with ``V_oc`` linear from ``battery_v_cutoff`` (soc 0) to
  ``battery_v_full`` (soc 1).

Input (7): ``[PWM1..PWM4, Fx, Fy, Fz]``.

The mixer (thrusts -> U1..U4) is the inverse of the PWM map T_m scaled by F1, so it is
consistent with T_m by construction (arm lengths 0.1068 / 0.0879 m; note that T_m implies a yaw
coefficient of 0.00953 m, not the ``vehicle.yaw_coefficient`` 0.01234 m: the plant follows T_m).
Motor layout of T_m: M1 rear-right, M2 front-right, M3 rear-left, M4 front-left; M1 and M4 spin
clockwise seen from above.

Ground: the plant cannot go below z = 0. The ODE has no contact force (the flights never ask
for one); instead :meth:`Plant.ground_contact` finds the first integration step that ends below
the ground and the harness treats it as a crash and stops the flight there
(:mod:`firmware_sim.harness`), the wreck resting at :meth:`Plant.at_rest_on_ground`.

The plant uses ``vehicle.inertia`` (physically consistent), not ``model_inertia``.
Integration: a CasADi-built fixed-step RK4 ``Function`` with step ``sim.physics_dt``. ``Plant.run``
integrates many steps with one call: by default of CasADi's C of that function, compiled
(:mod:`firmware_sim.world.plant_c`: same instruction sequence, states equal to rounding), else (no C
compiler, or ``backend="casadi"``) of a cached ``mapaccum`` of the CasADi function itself, the
reference the compiled plant is tested against. :meth:`Plant.sense` gives the accelerometer's
specific force and the battery voltage the same way (``quad_sense``).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import casadi as ca
import numpy as np

from firmware_sim.flight.frames import rotation
from firmware_sim.world.plant_c import compiled_plant
from mpcgen.build import ToolchainError
from mpcgen.config.types import Config, SimSettings, Vehicle

NX = 17
NU = 7
IDX_POS = slice(0, 3)
IDX_VEL = slice(3, 6)
IDX_ATT = slice(6, 9)
IDX_RATE = slice(9, 12)
IDX_THRUST = slice(12, 16)
IDX_SOC = 16
# rotor spin directions (+1 counter-clockwise seen from above): M1, M4 clockwise
SPIN = np.array([-1.0, 1.0, 1.0, -1.0])


@dataclass(frozen=True)
class Contact:
    """The first ground contact in a run of states (see :meth:`Plant.ground_contact`)."""

    step: int  # index of the first state below the ground (>= 1)
    fraction: float  # contact time in steps from the first state, interpolated in (step-1, step]
    speed: float  # m/s, speed at the contact (norm of the velocity, interpolated likewise)


@dataclass(frozen=True)
class PlantParams:
    """Numbers the plant is built from (derived from ``[vehicle]`` and ``[sim]``)."""

    mass: float
    g: float
    inertia: np.ndarray  # (3,)
    drag_linear: np.ndarray
    drag_angular: np.ndarray
    rotor_inertia: float
    lift_constant: float
    motor_tau: float
    thrust_max: float
    T_m: np.ndarray  # (4, 4): PWM = T_m @ U
    F1: float  # N per unit PWM per motor at V_nom
    mixer: np.ndarray  # (4, 4): U = mixer @ f
    v_full: float
    v_cutoff: float
    r_internal: float
    capacity_ah: float
    v_nom: float
    thrust_exponent: float
    current_coeff: float  # A / N^1.5 per motor

    @classmethod
    def from_config(cls, vehicle: Vehicle, sim: SimSettings) -> "PlantParams":
        T_m = np.array(vehicle.pwm_map, dtype=float)
        F1 = 1.0 / (4.0 * T_m[0, 0])
        mixer = np.linalg.inv(T_m) / F1  # U = T_m^-1 PWM = T_m^-1 f / F1
        f_hover = vehicle.mass * vehicle.g / 4.0
        c = sim.hover_current / (4.0 * f_hover**1.5)
        return cls(
            mass=vehicle.mass, g=vehicle.g, inertia=np.array(vehicle.inertia, float),
            drag_linear=np.array(vehicle.drag_linear, float),
            drag_angular=np.array(vehicle.drag_angular, float),
            rotor_inertia=vehicle.rotor_inertia, lift_constant=vehicle.lift_constant,
            motor_tau=vehicle.motor_tau, thrust_max=vehicle.thrust_max, T_m=T_m, F1=F1,
            mixer=mixer, v_full=vehicle.battery_v_full, v_cutoff=vehicle.battery_v_cutoff,
            r_internal=vehicle.battery_r_internal, capacity_ah=vehicle.battery_capacity_ah,
            v_nom=vehicle.pwm_map_voltage, thrust_exponent=sim.battery_thrust_exponent,
            current_coeff=c,
        )


def _rotation(phi, theta, psi):
    """R_L of (7) (body -> inertial), as CasADi expressions."""
    cf, sf = ca.cos(phi), ca.sin(phi)
    ct, st = ca.cos(theta), ca.sin(theta)
    cp, sp = ca.cos(psi), ca.sin(psi)
    return ca.vertcat(
        ca.horzcat(cp * ct, cp * st * sf - sp * cf, cp * st * cf + sp * sf),
        ca.horzcat(sp * ct, sp * st * sf + cp * cf, sp * st * cf - cp * sf),
        ca.horzcat(-st, ct * sf, ct * cf),
    )


def battery_expr(P: PlantParams, f, soc):
    """Battery current (A) and terminal voltage (V) for rotor thrusts ``f`` (CasADi, or numpy:
    ``f`` (..., 4) and ``soc`` (...), one value per row)."""
    fpos = ca.fmax(f, 0) if isinstance(f, (ca.SX, ca.MX)) else np.maximum(f, 0.0)
    if isinstance(f, (ca.SX, ca.MX)):
        current = P.current_coeff * ca.sum1(fpos * ca.sqrt(fpos + 1e-9))
    else:
        current = P.current_coeff * np.sum(fpos * np.sqrt(fpos + 1e-9), axis=-1)
    v_oc = P.v_cutoff + (P.v_full - P.v_cutoff) * soc
    return current, v_oc - P.r_internal * current


def soc_for_voltage(P: PlantParams, voltage: float, current: float) -> float:
    """The state of charge whose terminal voltage under ``current`` is ``voltage``
    (:func:`battery_expr`'s voltage solved for the state of charge)."""
    return (voltage + P.r_internal * current - P.v_cutoff) / (P.v_full - P.v_cutoff)


def _const(v):
    """A number of the plant in an expression: symbolic as it is, numeric as a DM."""
    return v if isinstance(v, (ca.SX, ca.MX)) else ca.DM(v)


def _ode(P: PlantParams, x, u):
    """The right-hand side ``xdot(x, u)`` as an SX expression (``P``'s numbers numeric or
    symbolic)."""
    vel = x[3:6]
    phi, theta, psi = x[6], x[7], x[8]
    om = x[9:12]
    f = x[12:16]
    soc = x[16]
    pwm = u[0:4]
    fext = u[4:7]

    current, volt = battery_expr(P, f, soc)
    f_ss = ca.fmin(ca.fmax(P.F1 * pwm * (volt / P.v_nom) ** P.thrust_exponent, 0), P.thrust_max)
    fdot = (f_ss - f) / P.motor_tau

    U = ca.mtimes(_const(P.mixer), f)
    U1, tau = U[0], U[1:4]

    Rl = _rotation(phi, theta, psi)
    thrust_w = ca.mtimes(Rl, ca.vertcat(0, 0, U1))
    acc = (thrust_w - _const(P.drag_linear) * vel + fext) / P.mass - ca.vertcat(0, 0, P.g)

    # Euler-angle kinematics: eta_dot = W gamma (W = R_R^-1)
    p, q, r = om[0], om[1], om[2]
    ct, tt = ca.cos(theta), ca.tan(theta)
    cf, sf = ca.cos(phi), ca.sin(phi)
    eta_dot = ca.vertcat(p + sf * tt * q + cf * tt * r, cf * q - sf * r, (sf * q + cf * r) / ct)

    J = _const(P.inertia)
    omega_rotor = ca.sqrt(ca.fmax(f, 0) / P.lift_constant + 1e-6)
    omega_gamma = ca.dot(ca.DM(SPIN), omega_rotor)
    mu = P.rotor_inertia * omega_gamma * ca.vertcat(q, -p, 0)  # I_R gamma x e3 omega_Gamma
    om_dot = (tau - ca.cross(om, J * om) - mu - _const(P.drag_angular) * om) / J

    soc_dot = -current / (3600.0 * P.capacity_ah)
    return ca.vertcat(vel, acc, eta_dot, om_dot, fdot, soc_dot)


def dynamics(P: PlantParams) -> ca.Function:
    """Continuous-time right-hand side ``xdot = f(x, u)`` as a CasADi SX Function."""
    x = ca.SX.sym("x", NX)
    u = ca.SX.sym("u", NU)
    return ca.Function("quad_ode", [x, u], [_ode(P, x, u)], ["x", "u"], ["xdot"])


def _rk4(P: PlantParams, dt, x, u):
    """One RK4 step of length ``dt`` from ``x`` under ``u`` (SX)."""
    k1 = _ode(P, x, u)
    k2 = _ode(P, x + dt / 2 * k1, u)
    k3 = _ode(P, x + dt / 2 * k2, u)
    k4 = _ode(P, x + dt * k3, u)
    return x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def rk4_step(P: PlantParams, dt: float) -> ca.Function:
    """One fixed RK4 step of length ``dt``: ``x_next = F(x, u)``, ``P``'s numbers and ``dt``
    folded in as constants."""
    x = ca.SX.sym("x", NX)
    u = ca.SX.sym("u", NU)
    return ca.Function("quad_rk4", [x, u], [_rk4(P, dt, x, u)], ["x", "u"], ["x_next"])


def _sensed(P: PlantParams, x, fext):
    """What the sensors read of a state: ``[specific force (3, body frame); battery current;
    terminal voltage]`` (:meth:`Plant.specific_force`, :func:`battery_expr`), SX."""
    Rl = _rotation(x[6], x[7], x[8])
    f_world = Rl[:, 2] * ca.sum1(x[12:16]) - _const(P.drag_linear) * x[3:6] + fext
    current, volt = battery_expr(P, x[12:16], x[16])
    return ca.vertcat(ca.mtimes(Rl.T, f_world) / P.mass, current, volt)


# The plant's numbers as one parameter vector p = [dt; these fields, in this order] (the mixer
# column by column): the input of the parametric functions, so one compiled plant serves
# every vehicle (a campaign varies mass and inertia from flight to flight).
PARAM_LAYOUT = (("mass", 1), ("g", 1), ("inertia", 3), ("drag_linear", 3), ("drag_angular", 3),
                ("rotor_inertia", 1), ("lift_constant", 1), ("motor_tau", 1), ("thrust_max", 1),
                ("F1", 1), ("mixer", 16), ("v_full", 1), ("v_cutoff", 1), ("r_internal", 1),
                ("capacity_ah", 1), ("v_nom", 1), ("thrust_exponent", 1), ("current_coeff", 1))
NP = 1 + sum(n for _, n in PARAM_LAYOUT)


def param_vector(P: PlantParams, dt: float) -> np.ndarray:
    """``p`` of the parametric functions (:data:`PARAM_LAYOUT`) for the numbers ``P``, step ``dt``."""
    parts = [np.array([float(dt)])]
    parts += [np.ravel(np.asarray(getattr(P, name), float), order="F") for name, _ in PARAM_LAYOUT]
    p = np.concatenate(parts)
    assert p.size == NP
    return p


def _symbolic(p: ca.SX) -> tuple[PlantParams, ca.SX]:
    """The numbers and the step of the parameter vector ``p``, symbolic."""
    fields, k = {}, 1
    for name, n in PARAM_LAYOUT:
        fields[name] = ca.reshape(p[k:k + n], 4, 4) if name == "mixer" else p[k] if n == 1 else p[k:k + n]
        k += n
    return PlantParams(T_m=np.zeros((4, 4)), **fields), p[0]


@functools.lru_cache(maxsize=None)
def parametric() -> tuple[ca.Function, ca.Function]:
    """``quad_rk4(x, u, p)`` (one RK4 step) and ``quad_sense(x, fext, p)`` (what the sensors read)
    with the plant's numbers and step in ``p`` (:func:`param_vector`)."""
    x, u, fext = ca.SX.sym("x", NX), ca.SX.sym("u", NU), ca.SX.sym("fext", 3)
    p = ca.SX.sym("p", NP)
    P, dt = _symbolic(p)
    step = ca.Function("quad_rk4", [x, u, p], [_rk4(P, dt, x, u)], ["x", "u", "p"], ["x_next"])
    sense = ca.Function("quad_sense", [x, fext, p], [_sensed(P, x, fext)], ["x", "fext", "p"],
                        ["sensed"])
    return step, sense


@functools.lru_cache(maxsize=256)
def _mapaccum(n: int) -> ca.Function:
    """``n`` steps of the parametric RK4 in one call (CasADi's evaluation)."""
    return parametric()[0].mapaccum("quad_rk4_acc", n)


BACKENDS = ("auto", "c", "casadi")


class Plant:
    """The simulated quadrotor: holds the state and integrates it.

    Parameters
    ----------
    vehicle, sim : the config's tables.
    backend : ``"auto"`` (the compiled plant if a C compiler works, else CasADi), ``"c"``
        (the compiled plant, :mod:`firmware_sim.world.plant_c`; no compiler is a ToolchainError) or
        ``"casadi"`` (CasADi's own evaluation of the same functions).
    """

    def __init__(self, vehicle: Vehicle, sim: SimSettings, backend: str = "auto"):
        if backend not in BACKENDS:
            raise ValueError(f"plant backend: got {backend!r}, expected one of {BACKENDS}")
        self.params = PlantParams.from_config(vehicle, sim)
        self.dt = sim.physics_dt
        self.p = param_vector(self.params, self.dt)
        self.step_fn, self.sense_fn = parametric()  # (x, u, p) and (x, fext, p)
        self.backend = backend
        self._c = None  # the compiled plant, built at first use (backend "auto" or "c")
        self.x = np.zeros(NX)

    @classmethod
    def from_config(cls, cfg: Config, backend: str = "auto") -> "Plant":
        if cfg.vehicle is None:
            raise ValueError("the SIL plant needs a [vehicle] table")
        return cls(cfg.vehicle, cfg.sim, backend)

    # -- equilibrium and helpers ---------------------------------------------------------
    def hover_state(self, pos, soc: float = 1.0, yaw: float = 0.0) -> np.ndarray:
        """State hovering at ``pos`` with each rotor at m g / 4."""
        x = np.zeros(NX)
        x[0:3] = pos
        x[8] = yaw
        x[12:16] = self.params.mass * self.params.g / 4.0
        x[16] = soc
        return x

    def battery(self, x=None) -> tuple[float, float]:
        """(current A, terminal voltage V) at state ``x`` (default: the current state)."""
        x = self.x if x is None else x
        current, volt = battery_expr(self.params, np.asarray(x[12:16]), float(x[16]))
        return float(current), float(volt)

    @staticmethod
    def ground_contact(X: np.ndarray) -> Contact | None:
        """The first ground contact in the states ``X`` (n, NX) of consecutive steps, ``X[0]``
        being the state the run started from: the first ``X[k]``, k >= 1, with z < 0, or None."""
        z = X[1:, 2]
        if z.size == 0 or z.min() >= 0.0:  # the common case, fast (NaN falls through)
            return None
        below = np.flatnonzero(z < 0.0)
        if below.size == 0:
            return None
        k = int(below[0]) + 1
        z0, z1 = float(X[k - 1, 2]), float(X[k, 2])
        a = z0 / (z0 - z1) if z0 > 0 else 0.0
        v = (1 - a) * X[k - 1, IDX_VEL] + a * X[k, IDX_VEL]
        return Contact(k, k - 1 + a, float(np.linalg.norm(v)))

    @staticmethod
    def at_rest_on_ground(x: np.ndarray) -> np.ndarray:
        """The wreck after a contact at state ``x``: same x, y, attitude and charge; z = 0;
        velocities, body rates and rotor thrusts zero (motors cut)."""
        y = np.array(x, float)
        y[2] = 0.0
        y[IDX_VEL] = 0.0
        y[IDX_RATE] = 0.0
        y[IDX_THRUST] = 0.0
        return y

    def specific_force(self, x, fext=(0.0, 0.0, 0.0)) -> np.ndarray:
        """What an accelerometer at the centre of mass measures at state ``x``: the non-
        gravitational force per unit mass (thrust, drag, the external force ``fext``) in the
        body frame, m/s^2 (at hover: ``[0, 0, g]``)."""
        P = self.params
        x = np.asarray(x, float)
        R = rotation(*x[6:9])
        f_world = R[:, 2] * float(np.sum(x[12:16])) - P.drag_linear * x[3:6] + np.asarray(fext, float)
        return R.T @ f_world / P.mass

    def thrust_command(self, pwm, voltage: float) -> np.ndarray:
        """Steady-state rotor thrusts that ``pwm`` gives at battery ``voltage``."""
        P = self.params
        f = P.F1 * np.asarray(pwm, float) * (voltage / P.v_nom) ** P.thrust_exponent
        return np.clip(f, 0.0, P.thrust_max)

    def compiled(self):
        """The compiled plant (:class:`~firmware_sim.world.plant_c.CompiledPlant`), or None when
        this plant evaluates with CasADi (backend ``"casadi"``, or ``"auto"`` without a
        working C compiler)."""
        if self._c is None and self.backend != "casadi":
            try:
                self._c = compiled_plant(self.step_fn, self.sense_fn)
            except (ToolchainError, OSError):  # no compiler, or no place to build
                if self.backend == "c":
                    raise
                self.backend = "casadi"
        return self._c

    def sense(self, x, fext) -> tuple[np.ndarray, float]:
        """(specific force (3,), battery voltage) at state ``x`` under the external force
        ``fext``: :meth:`specific_force` and :meth:`battery`'s voltage, in one call of
        ``quad_sense`` (compiled, or CasADi's)."""
        c = self.compiled()
        x = np.ascontiguousarray(x, dtype=float)
        fext = np.ascontiguousarray(fext, dtype=float)
        out = (c.sense(x, fext, self.p) if c is not None
               else np.asarray(self.sense_fn(x, fext, self.p)).ravel())
        return out[0:3].copy(), float(out[4])

    def _mapaccum(self, n: int) -> ca.Function:
        return _mapaccum(n)

    # -- integration ---------------------------------------------------------------------
    def run(self, pwm, fext: np.ndarray) -> np.ndarray:
        """Integrate ``len(fext)`` steps with constant ``pwm`` and a per-step external force
        ``fext`` (n, 3). Returns the states after each step, shape (n, NX)."""
        fext = np.ascontiguousarray(fext, dtype=float).reshape(-1, 3)
        n = fext.shape[0]
        c = self.compiled()
        if c is not None:
            X = c.run(np.ascontiguousarray(self.x, dtype=float),
                      np.ascontiguousarray(pwm, dtype=float), fext, self.p)
            if n:
                self.x = X[-1].copy()
            return X
        U = np.empty((NU, n))
        U[0:4, :] = np.asarray(pwm, float)[:, None]
        U[4:7, :] = fext.T
        X = np.asarray(self._mapaccum(n)(self.x, U, np.repeat(self.p[:, None], n, 1)))  # (NX, n)
        self.x = X[:, -1].copy()
        return X.T
