"""Know before flight: the linear multi-rate cascade in closed loop, lifted to its period.

The quadrotor linearised at hover (plant parameters: its inertia, drag and a first-order
motor lag) is flown in discrete time on a fine grid of step ``h`` (``analysis.resolution``).
Each controller samples its states at its own period Ts, computes its explicit law (the
unconstrained first move; the attitude loop's references come from the x-y loop's planned
moves or its held command, as the SIL flies it), and its output takes effect after the
loop's delay (``analysis.delay``: computation and sensing) and is held (zero-order hold)
until the next one. Over the common period T (the least common multiple of the Ts) this
is a linear periodic system; its monodromy matrix Φ_T maps the lifted state at t to t + T,
and the cascade is stable exactly when the spectral radius ρ(Φ_T) < 1.

Deviation coordinates around hover make the affine terms (gravity, the hover thrust u_ref)
cancel, so only the gains Kx (on the state) and Kw (on the references) enter.

Margins: for each loop, the largest extra delay (on the grid) and the range of gain factors
on its law for which the whole cascade stays stable. Time-scale separation: each loop's
closed-loop time constant on its own model, and the ratio between a loop and the loop it
commands.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.linalg

from mpcgen.config.types import NAMED_MODELS, Config, Vehicle
from mpcgen.laws import LawData, all_law_data
from mpcgen.models import STATES, quadrotor_dynamics

RENAME = {"theta_d": "theta", "phi_d": "phi"}
PLANT_INPUTS = ("U1", "U2", "U3", "U4")


def plant_state(label: str) -> int:
    """Index in the analysis plant's state ``[X(12), U_act(4)]`` of a named model's state
    (``U2_act`` of ``quadrotor.attitude_lag`` is the plant's delivered U2)."""
    if label.endswith("_act") and label[:-4] in PLANT_INPUTS:
        return 12 + PLANT_INPUTS.index(label[:-4])
    return STATES.index(RENAME.get(label, label))
LATENCY_CAP = 0.25  # s, the largest extra latency the margin search tries


@dataclass
class LoopPart:
    """One controller inside the lifted model."""

    name: str
    period: int  # fine steps
    delay: int  # fine steps
    data: LawData
    states: list[int]  # indices into the 12 plant states
    plant_inputs: list[int] | None  # indices into U1..U4, or None for a loop feeding another
    gain: float = 1.0


def _lcm_time(periods: list[float], h: float) -> int:
    steps = [round(p / h) for p in periods]
    for p, s in zip(periods, steps):
        if abs(s * h - p) > 1e-9 * p:
            raise ValueError(f"sample time {p} is not a multiple of the grid step {h}")
    return math.lcm(*steps)


def plant_model(vehicle: Vehicle) -> tuple[np.ndarray, np.ndarray]:
    """Continuous linearisation at hover of the plant with motor lag: state [X(12), U_act(4)],
    input U_cmd(4) (deviation from hover), with the plant's inertia and drag."""
    f = quadrotor_dynamics(vehicle, drag=True, gyro=True)
    X, U = ca.SX.sym("X", 12), ca.SX.sym("U", 4)
    xdot = f(X, U, 0, ca.DM.zeros(3))
    fn = ca.Function("plant_jacobians", [X, U], [ca.jacobian(xdot, X), ca.jacobian(xdot, U)])
    A, B = (np.array(v, dtype=float) for v in fn(np.zeros(12), [vehicle.mass * vehicle.g, 0, 0, 0]))
    tau = vehicle.motor_tau
    Ac = np.zeros((16, 16))
    Ac[:12, :12], Ac[:12, 12:] = A, B
    Ac[12:, 12:] = -np.eye(4) / tau
    Bc = np.zeros((16, 4))
    Bc[12:] = np.eye(4) / tau
    return Ac, Bc


@functools.lru_cache(maxsize=8)
def discrete_plant(vehicle: Vehicle, h: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`plant_model` held over one grid step ``h`` (ZOH). Cached: the margin search
    builds many lifted models of the same plant. The arrays are read-only."""
    Ac, Bc = plant_model(vehicle)
    M = np.zeros((20, 20))
    M[:16, :16], M[:16, 16:] = Ac * h, Bc * h
    E = scipy.linalg.expm(M)
    Phi, Gam = E[:16, :16].copy(), E[:16, 16:].copy()
    Phi.flags.writeable = Gam.flags.writeable = False
    return Phi, Gam


class LiftedCascade:
    """The cascade of a quadrotor config as a linear periodic system on a fine grid."""

    def __init__(self, cfg: Config, datas: dict[str, LawData] | None = None,
                 delays: dict[str, float] | None = None, resolution: float | None = None,
                 attitude_reference: str | None = None):
        if cfg.vehicle is None or any(not isinstance(s.model, str) for s in cfg.controllers.values()):
            raise ValueError("the cascade analysis needs the quadrotor models (a [vehicle] table "
                             "and named models); matrix models are analysed loop by loop")
        self.cfg = cfg
        self.datas = datas or all_law_data(cfg)
        an = cfg.analysis
        self.h = resolution or an.resolution
        self.mode = attitude_reference or cfg.sim.attitude_reference
        delays = dict(an.delay, **(delays or {}))
        Ts = [s.Ts for s in cfg.controllers.values()]
        self.n_period = _lcm_time(Ts + [self.h], self.h)
        self.links = {l.source: l for l in cfg.cascade}
        self.feeds = {l.target: l for l in cfg.cascade}
        self.parts: list[LoopPart] = []
        for name, spec in cfg.controllers.items():  # config order: outer loops first
            lab = NAMED_MODELS[spec.model]
            st = [plant_state(s) for s in lab["states"]]
            ins = [PLANT_INPUTS.index(u) for u in lab["inputs"]] if lab["inputs"][0] in PLANT_INPUTS else None
            if ins is None and name not in self.links:
                raise ValueError(f"controller {name!r} drives no plant input and feeds no loop")
            self.parts.append(LoopPart(name, round(spec.Ts / self.h), round(delays.get(name, 0.0) / self.h),
                                       self.datas[name], st, ins))
        self.Phi, self.Gam = discrete_plant(cfg.vehicle, self.h)
        self._layout()

    # -- state layout: [plant 16 | held plant inputs 4 | per loop: held output, pending output]
    def _layout(self):
        self.idx = {}
        n = 20
        for p in self.parts:
            s = p.data.spec
            # a loop that feeds another keeps its whole plan (for "planned" references)
            width = s.N * s.nu if p.plant_inputs is None else s.nu
            self.idx[p.name] = (n, n + width, n + width, n + 2 * width)  # held, pending
            n += 2 * width
        self.n = n

    def _law_rows(self, p: LoopPart, step: int) -> np.ndarray:
        """Rows giving the loop's new output (or plan) from the lifted state at ``step``."""
        d, s = p.data, p.data.spec
        G = d.G if p.plant_inputs is None else d.K  # plan or first move, unconstrained
        Gw = G[:, s.nx : s.nx + s.N * s.ny]
        rows = p.gain * self._state_rows(p, G)
        link = self.feeds.get(p.name)
        if link is not None:  # references from the source loop's plan or held command
            src = next(q for q in self.parts if q.name == link.source)
            ss = src.data.spec
            h0, h1, _, _ = self.idx[src.name]
            # fine steps since the sample of the source's plan now held (the source runs
            # first in a step; a delayed plan is the previous period's until it falls due)
            since = step % src.period
            if src.delay > 0 and since < src.delay:
                since += src.period
            for i in range(s.N):
                if self.mode == "planned":
                    t_ref = since + (i + 1) * p.period
                    m = min(max(t_ref // src.period, 0), ss.N - 1)
                else:
                    m = 0
                for j, k in enumerate(link.into):
                    col = h0 + m * ss.nu + j
                    rows[:, col] += p.gain * Gw[:, i * s.ny + k]
        return rows

    def _state_rows(self, p: LoopPart, G: np.ndarray) -> np.ndarray:
        """The law's state and input-target part ``G_x x + G_ud (ud - u_ref)`` as rows over
        the lifted state: here the plant's states (state feedback, disturbance estimates 0)."""
        rows = np.zeros((G.shape[0], self.n))
        rows[:, p.states] = G[:, : p.data.spec.nx_model]
        return rows

    def monodromy(self) -> np.ndarray:
        """The state-transition matrix of the lifted loop over one period of the cascade
        (all rates, holds and delays): the cascade is stable when its spectral radius is < 1.
        Built by updating only the rows each event changes."""
        Mono = np.eye(self.n)
        for step in range(self.n_period):
            # 1. delayed outputs that fall due, then new samples (outer to inner)
            for p in self.parts:
                h0, h1, p0, p1 = self.idx[p.name]
                if p.delay > 0 and (step - p.delay) % p.period == 0 and step >= 0:
                    Mono[h0:h1] = Mono[p0:p1]
                    self._route(p, Mono)
                if step % p.period == 0:
                    rows = self._law_rows(p, step) @ Mono
                    if p.delay == 0:
                        Mono[h0:h1] = rows
                        Mono[p0:p1] = 0  # the pending register is unused
                        self._route(p, Mono)
                    else:
                        Mono[p0:p1] = rows
            # 2. plant over one fine step with the held plant inputs
            Mono[:16] = self.Phi @ Mono[:16] + self.Gam @ Mono[16:20]
        return Mono

    def work(self) -> float:
        """Floating-point operations of one :meth:`monodromy` (an estimate)."""
        law = sum(self.n_period / p.period * (self.idx[p.name][1] - self.idx[p.name][0])
                  for p in self.parts)
        return 2.0 * self.n * self.n * (law + self.n_period * 20.0 / self.n * 16.0 + 1.0)

    def _route(self, p: LoopPart, Mono: np.ndarray) -> None:
        """Copy a plant-driving loop's held output into the held plant inputs (in place)."""
        if p.plant_inputs is None:
            return
        h0, h1, _, _ = self.idx[p.name]
        for j, u in enumerate(p.plant_inputs):
            Mono[16 + u] = Mono[h0 + j]

    def rho(self) -> float:
        """Spectral radius of the monodromy matrix."""
        return float(np.abs(np.linalg.eigvals(self.monodromy())).max())


# Bounds of the analysis, so that `mpcgen check` ends within a minute on any accepted config:
# the common period of the loops on the grid (the shipped cascade needs 250 steps), and the
# estimated floating-point work of the spectral radius and of the margin search (the shipped
# cascade needs about 1e7 and 5e9, a few seconds). Beyond them check says what it skipped and why.
MAX_PERIOD_STEPS = 4000
MAX_WORK = 1e9
MAX_MARGIN_WORK = 1.5e10


def not_analysable(cfg: Config, datas: dict[str, LawData] | None = None) -> str | None:
    """Why the cascade of ``cfg`` cannot be analysed within the bounds, or None."""
    if cfg.vehicle is None or any(not isinstance(s.model, str) for s in cfg.controllers.values()):
        return "it needs the quadrotor models (named models and [vehicle])"
    h = cfg.analysis.resolution
    for name, s in cfg.controllers.items():
        if abs(round(s.Ts / h) * h - s.Ts) > 1e-9 * s.Ts:
            return (f"controllers.{name}.Ts = {s.Ts:g} s is not a multiple of "
                    f"analysis.resolution = {h:g} s")
    links = {l.source for l in cfg.cascade}
    for name, s in cfg.controllers.items():
        if NAMED_MODELS[s.model]["inputs"][0] not in PLANT_INPUTS and name not in links:
            return f"controller {name!r} drives no plant input and feeds no loop (no [[cascade]] from it)"
    steps = math.lcm(*(round(s.Ts / h) for s in cfg.controllers.values()))
    if steps > MAX_PERIOD_STEPS:
        return (f"the loops' common period is {steps} steps of analysis.resolution = {h:g} s, "
                f"more than {MAX_PERIOD_STEPS} (choose sample times with a shorter common multiple)")
    with np.errstate(all="ignore"):
        try:
            Phi, Gam = discrete_plant(cfg.vehicle, h)
            finite = bool(np.isfinite(Phi).all() and np.isfinite(Gam).all())
        except (ValueError, ArithmeticError, np.linalg.LinAlgError):
            finite = False
    if not finite:
        return "the linearised plant over one grid step is not finite (extreme [vehicle] values)"
    lifted = LiftedCascade(cfg, datas)
    if lifted.work() > MAX_WORK:
        return (f"the lifted model has {lifted.n} states over {lifted.n_period} steps: about "
                f"{lifted.work():.2g} operations, more than {MAX_WORK:g}")
    return None


def loop_time_constant(d: LawData) -> float:
    """Slowest closed-loop time constant of the loop on its own model with its explicit law, s."""
    s, m = d.spec, d.model
    n = s.nx_model  # the model's own states (not its constant disturbances)
    Acl = m.A[:n, :n] + m.B[:n] @ d.K[:, :n]
    lam = np.abs(np.linalg.eigvals(Acl)).max()
    if lam >= 1:
        return math.inf
    return -s.Ts / math.log(max(lam, 1e-300))
