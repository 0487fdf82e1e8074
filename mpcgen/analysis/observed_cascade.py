"""The lifted cascade with its observers: output feedback instead of state feedback.

A controller with an observer (:mod:`mpcgen.observer`) does not see the plant's state: its
MPC takes the observer's current estimate ``[x̂; d̂]`` and the input target
``u_ref + T d̂`` (in deviation coordinates around hover ``u_ref`` cancels, ``T d̂`` does not).
Each observer runs at its own period ``h_o`` as the steady-state Kalman filter (gain ``L``,
on the augmented discrete model ``Ao, Bo, Cm, Dm`` at ``h_o``), as the SIL flies it
(``firmware_sim/flight/stack.py`` and the generated flight C, both from
:func:`mpcgen.flight_design.flight_design`):

- measurements: the plant's outputs (mocap position for x, y, z; the IMU's angles and the
  latency-compensated yaw for the attitude loop) and, for its ``derivative_of`` states, the
  derivative of the plant state (the accelerometer's acceleration, the gyro's rates);
- position frames are ``sim.mocap_latency`` old (plus any extra latency under analysis); the
  accelerometer is delayed in the stack by the observer's own ``delay_steps`` so that it is
  aligned with the frame it believes it has; IMU angles and rates are current (the yaw's
  compensation by the gyro is taken as exact);
- its input is the input applied: the held U1 or torques, for the x-y observer the plant's
  attitude (theta, phi) at the update;
- the filter runs ``delay_steps`` behind and predicts forward over its buffered inputs.

Observer states (the filter's state at the measurement time, the buffered inputs, and the
buffered delayed measurements) join the lifted state vector; an update is one more linear map
in the monodromy. The loops' own output delays (``analysis.delay``: sensing for the
state-feedback stack) are 0 here, since the sensing is modelled in the observers; a
measurement delay is then an extra unknown latency on the position frames only (the part the
observer does not compensate), which is what the margins search over.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from fractions import Fraction

import numpy as np

from mpcgen.analysis.cascade import PLANT_INPUTS, RENAME, LiftedCascade, LoopPart, plant_model, plant_state
from mpcgen.config.types import Config
from mpcgen.models import STATES
from mpcgen.observer import ObserverDesign, observer_designs

MOCAP = ("x", "y", "z")  # outputs measured by the motion capture (delayed)


@dataclass
class ObserverPart:
    """One observer inside the lifted model."""

    name: str
    d: ObserverDesign
    period: int  # fine steps
    channels: list  # per measurement: (row over the 16 plant states, delay in fine steps)
    inputs: list  # per observer input: index into the lifted state
    xd: tuple = (0, 0)  # filter state (at the measurement time)
    hist: tuple = (0, 0)  # the last delay_steps inputs, oldest first
    fifos: dict = field(default_factory=dict)  # delay -> (start, entries, channel indices)
    mocap: bool = False  # whether it measures positions from the motion capture


def observer_grid(cfg: Config, designs: dict[str, ObserverDesign], resolution: float) -> float:
    """The largest grid step <= ``resolution`` of which every sample time (controllers and
    observers) is a whole multiple."""
    periods = [Fraction(s.Ts).limit_denominator(10 ** 7) for s in cfg.controllers.values()]
    periods += [Fraction(d.h).limit_denominator(10 ** 7) for d in designs.values()]
    den = math.lcm(*(p.denominator for p in periods))
    g = Fraction(math.gcd(*(int(p * den) for p in periods)), den)
    k = max(1, math.ceil(float(g) / resolution - 1e-9))
    return float(g / k)


class ObservedCascade(LiftedCascade):
    """:class:`~mpcgen.analysis.cascade.LiftedCascade` with each controller's observer in the loop.

    ``extra_latency`` (s, by observer name, or ``"all"``): added to the position frames'
    latency of that observer (all of them for ``"all"``), not known to the observer.
    """

    def __init__(self, cfg: Config, datas=None, delays=None, resolution=None,
                 attitude_reference=None, designs=None, extra_latency=None):
        self.designs = designs if designs is not None else observer_designs(cfg)
        res = observer_grid(cfg, self.designs, resolution or cfg.analysis.resolution)
        self.extra = dict(extra_latency or {})
        zero = {n: 0.0 for n in cfg.controllers if n in self.designs}
        super().__init__(cfg, datas, dict(zero, **(delays or {})), res, attitude_reference)

    def _layout(self):
        super()._layout()
        Ac, _ = plant_model(self.cfg.vehicle)
        lat = self.cfg.sim.mocap_latency
        n = self.n
        self.obs: dict[str, ObserverPart] = {}
        for p in self.parts:
            d = self.designs.get(p.name)
            if d is None:
                continue
            s, lab = d.spec, d.spec.labels
            P = round(d.h / self.h)
            extra = self.extra.get(p.name, self.extra.get("all", 0.0))
            chans = []
            for o in lab["outputs"]:
                row = np.zeros(16)
                row[plant_state(o)] = 1.0
                chans.append((row, round((lat + extra) / self.h) if o in MOCAP else 0))
            for k in s.observer.derivative_of:  # d/dt of the plant state: accelerometer, gyro
                i = plant_state(lab["states"][k])
                chans.append((Ac[i].copy(), d.delay_steps * P))
            ins = [16 + PLANT_INPUTS.index(u) if u in PLANT_INPUTS else STATES.index(RENAME.get(u, u))
                   for u in lab["inputs"]]
            op = ObserverPart(p.name, d, P, chans, ins, mocap=any(o in MOCAP for o in lab["outputs"]))
            op.xd = (n, n + d.ns)
            n += d.ns
            m = len(ins)
            op.hist = (n, n + d.delay_steps * m)
            n += d.delay_steps * m
            for D in sorted({D for _, D in chans if D > 0}):
                idx = [j for j, (_, Dj) in enumerate(chans) if Dj == D]
                entries = D // P + 1
                op.fifos[D] = (n, entries, idx)
                n += entries * len(idx)
            self.obs[p.name] = op
        self.n = n
        for op in self.obs.values():
            op.now = self._estimate_rows(op)

    def _estimate_rows(self, op: ObserverPart) -> np.ndarray:
        """Rows giving the observer's current estimate (its prediction over the buffered
        inputs) from the lifted state."""
        d = op.d
        rows = np.zeros((d.ns, self.n))
        rows[:, op.xd[0]:op.xd[1]] = np.linalg.matrix_power(d.Ao, d.delay_steps)
        m = len(op.inputs)
        for j in range(d.delay_steps):  # input j (oldest first) is followed by delay-1-j steps
            a = op.hist[0] + j * m
            rows[:, a:a + m] = np.linalg.matrix_power(d.Ao, d.delay_steps - 1 - j) @ d.Bo
        return rows

    def _state_rows(self, p: LoopPart, G: np.ndarray) -> np.ndarray:
        op = self.obs.get(p.name)
        if op is None:
            return super()._state_rows(p, G)
        s = p.data.spec
        ud0 = s.nx + s.N * s.ny
        X = op.now[: s.nx]
        dist = op.now[s.nx_model: s.nx]
        return G[:, : s.nx] @ X + G[:, ud0: ud0 + s.nu] @ op.d.T @ dist

    def _update_observers(self, step: int, Mono: np.ndarray) -> None:
        plant = Mono[:16]
        for op in self.obs.values():  # measurements sampled for later use (before the update)
            for D, (a, entries, idx) in op.fifos.items():
                if (step + D) % op.period == 0:
                    w = len(idx)
                    Mono[a:a + (entries - 1) * w] = Mono[a + w:a + entries * w].copy()
                    Mono[a + (entries - 1) * w:a + entries * w] = np.array(
                        [op.channels[j][0] for j in idx]) @ plant
        for op in self.obs.values():
            if step % op.period:
                continue
            d = op.d
            u = Mono[op.inputs].copy()
            y = np.empty((d.nm, self.n))
            for j, (row, D) in enumerate(op.channels):
                if D == 0:
                    y[j] = row @ plant
                else:
                    a, _, idx = op.fifos[D]
                    y[j] = Mono[a + idx.index(j)]
            h0, h1 = op.hist
            m = len(op.inputs)
            u_del = Mono[h0:h0 + m].copy() if h1 > h0 else u
            ILC = np.eye(d.ns) - d.L @ d.Cm
            xd = ILC @ d.Ao @ Mono[op.xd[0]:op.xd[1]] + (ILC @ d.Bo - d.L @ d.Dm) @ u_del + d.L @ y
            if h1 > h0:
                Mono[h0:h1 - m] = Mono[h0 + m:h1].copy()
                Mono[h1 - m:h1] = u
            Mono[op.xd[0]:op.xd[1]] = xd

    def monodromy(self) -> np.ndarray:
        """The lifted state's transition over one period, observers included."""
        Mono = np.eye(self.n)
        for step in range(self.n_period):
            for p in self.parts:  # delayed outputs that fall due
                h0, h1, p0, p1 = self.idx[p.name]
                if p.delay > 0 and (step - p.delay) % p.period == 0:
                    Mono[h0:h1] = Mono[p0:p1]
                    self._route(p, Mono)
            self._update_observers(step, Mono)
            for p in self.parts:  # new samples, outer to inner
                if step % p.period == 0:
                    h0, h1, p0, p1 = self.idx[p.name]
                    new = self._law_rows(p, step) @ Mono
                    if p.delay == 0:
                        Mono[h0:h1] = new
                        Mono[p0:p1] = 0
                        self._route(p, Mono)
                    else:
                        Mono[p0:p1] = new
            Mono[:16] = self.Phi @ Mono[:16] + self.Gam @ Mono[16:20]
        return Mono


def latency_margin(make, period: float, cap: float, h: float) -> float:
    """Largest extra latency (s, on the grid ``h``) for which ``make(extra)`` is stable: a scan
    in steps of ``period`` up to ``cap``, then a bisection on the grid in the last step."""
    lo = 0.0
    while lo + period <= cap + 1e-12 and make(lo + period).rho() < 1:
        lo += period
    if lo + period > cap + 1e-12:
        return lo
    a, b = round(lo / h), round((lo + period) / h)  # stable at a, unstable at b
    while b - a > 1:
        mid = (a + b) // 2
        if make(mid * h).rho() < 1:
            a = mid
        else:
            b = mid
    return a * h
