"""The generated flight software (``NAME_flight.c``) as a flight controller of the SIL.

:class:`CFlightStack` has the interface the harness flies (:class:`~firmware_sim.harness.FlightController`):
``reset(meas)``, ``step(t, meas) -> U``, ``due``, ``next_event``, ``loops``. Everything that
decides a command runs in the C: the schedule, the observers' feeds, the latency estimate,
the reference governor, the feed-forward, tilt compensation and the PWM chain
(:attr:`pwm_out`, which the harness applies). This wrapper only samples the trajectory where the
loops due at a step read it (``NAME_flight_reference``) and copies the loops' statuses into
:class:`~firmware_sim.flight.stepping.Loop` statistics.

Solve times: the C models each solve's target time from its QP iterations (``[target].timing
= "work"``), recorded in ``Loop.target_us``; ``Loop.solve_ns`` records the host time of the
whole step in which the loop ran (a bound of its solve's).
"""

from __future__ import annotations

import math
import time

import numpy as np

from firmware_sim.flight.stepping import Loop, Measurements
from mpcgen.config.types import Config
from mpcgen.flight_design import POLICIES, flight_design
from mpcgen.targets.pil import PilProcess

LOOP_ROLES = ("alt", "xy", "att")


class CFlightStack:
    """The generated flight C of ``cfg`` in the compiled module ``mod`` (built from sources
    with ``NAME_flight.c``), flying ``scenario`` (``position(times)`` and, for the input
    feed-forward, ``reference(times)``)."""

    kind = "mpc"

    def __init__(self, cfg: Config, mod, scenario, name: str = "mpc"):
        self.cfg, self.scenario, self.name = cfg, scenario, name
        self.design = d = flight_design(cfg)
        self.ffi, self.lib = mod.ffi, mod.lib
        p = cfg.name
        if not hasattr(self.lib, f"{p}_flight_step"):
            raise ValueError(f"the compiled module has no {p}_flight_step (built without the "
                             "flight software)")
        self._reset = getattr(self.lib, f"{p}_flight_reset")
        self._due = getattr(self.lib, f"{p}_flight_due")
        self._next = getattr(self.lib, f"{p}_flight_next_tick")
        self._step = getattr(self.lib, f"{p}_flight_step")
        self.ws = self.ffi.new(f"{p}_flight_workspace *")
        self.m = self.ffi.new(f"{p}_flight_measurements *")
        self.ref = self.ffi.new(f"{p}_flight_reference *")
        self.out = self.ffi.new(f"{p}_flight_output *")
        self.real = np.float64 if self.ffi.typeof("mpcgen_real").cname == "double" else np.float32
        self.dt = self.base_dt = d.dt
        specs = (d.alt, d.xy, d.att)
        self._index = []  # C loop index of each of self.loops
        self.loops: list[Loop] = []
        for i, s in enumerate(specs):
            if s.name in d.observers:
                self._index.append(i)
                self.loops.append(Loop(f"obs_{s.name}", d.observers[s.name].period, None, None,
                                       kind="observer"))
        for i, s in enumerate(specs):
            self._index.append(3 + i)
            self.loops.append(Loop(s.name, d.periods[i], None, None, d.budgets_us[i]))
        self.instances = None
        self.has_reference = hasattr(scenario, "reference")
        self.scale = cfg.target.scale
        self.pwm_out = np.zeros(4)
        self.policy: int | None = None  # set_timing's, else the generated default
        self._skips: dict[int, tuple[int, int]] = {}  # MPC j -> (first solve, count)

    def skip_solves(self, controller: str, first: int, count: int) -> None:
        """Make solves ``first .. first+count-1`` (0-based) of ``controller`` follow its last
        plan instead (``ws->skip``, status ``NAME_FLIGHT_SKIPPED``): the fault campaign's
        missed solves."""
        names = [s.name for s in (self.design.alt, self.design.xy, self.design.att)]
        self._skips[names.index(controller)] = (int(first), int(count))

    def set_timing(self, policy: str, scale: float) -> None:
        """The deadline policy of this flight (``ws->policy`` after each reset; the generated
        default is ``sim.deadline_policy``) and the target's time scale."""
        if policy not in POLICIES:
            raise ValueError(f"deadline policy: got {policy!r}, expected one of {POLICIES}")
        self.policy, self.scale = POLICIES.index(policy), float(scale)

    def tick(self, t: float) -> int:
        """The base tick a time ``t`` (s) falls in."""
        return int(math.floor(t / self.base_dt + 1e-6))

    def _measure(self, meas: Measurements) -> None:
        m = self.m
        m.position[0:3] = meas.position.tolist()
        m.velocity[0:3] = meas.velocity.tolist()
        m.rates[0:3] = meas.rates.tolist()
        m.specific_force[0:3] = meas.specific_force.tolist()
        m.attitude[0:2] = meas.attitude.tolist()
        m.yaw, m.frame, m.voltage = meas.yaw, meas.frame, meas.voltage

    def _horizon(self, t: float, spec) -> np.ndarray:
        if self.cfg.sim.preview:
            return t + spec.Ts * np.arange(1, spec.N + 1)
        return np.full(spec.N, t)

    def _sample(self, t: float, due: int) -> None:
        """The trajectory where the MPC loops due at ``t`` read it, from one call of the
        scenario: the position now, each due loop's horizon and (with derivatives) the
        position, velocity and acceleration one period ahead."""
        d, ref, sc = self.design, self.ref, self.scenario
        if not due & (0b11 << 3):
            return
        loops = [(bit, spec) for bit, spec in ((3, d.alt), (4, d.xy)) if due & (1 << bit)]
        times = [np.array([t])]
        times += [self._horizon(t, spec) for _, spec in loops]
        if self.has_reference:
            times += [np.array([t + spec.Ts]) for _, spec in loops]
            p, v, a = sc.reference(np.concatenate(times))
        else:
            p = sc.position(np.concatenate(times))
        ref.position_now[0:3] = p[0].tolist()
        ref.derivatives = int(self.has_reference)
        k = 1
        for bit, spec in loops:
            if bit == 3:
                ref.altitude_z[0:spec.N] = p[k:k + spec.N, 2].tolist()
            else:
                ref.xy_position[0:2 * spec.N] = p[k:k + spec.N, 0:2].ravel().tolist()
            k += spec.N
        if self.has_reference:
            for bit, _ in loops:
                target = ref.altitude_ahead if bit == 3 else ref.xy_ahead
                target[0:9] = p[k].tolist() + v[k].tolist() + a[k].tolist()
                k += 1

    def reset(self, meas: Measurements) -> None:
        """Start a flight from the measurements ``meas``."""
        self._measure(meas)
        self._reset(self.ws, self.m, 0)
        if self.policy is not None:
            self.ws.policy = self.policy
        self.pwm_out = np.array(list(self.ws.out.pwm), float)

    def due(self, t: float) -> bool:
        """Whether :meth:`step` at ``t`` would run a loop."""
        return self._due(self.ws, self.tick(t)) != 0

    def next_event(self) -> float:
        """The time (s) of the next loop release or late command."""
        return self._next(self.ws) * self.base_dt

    def step(self, t: float, meas: Measurements) -> np.ndarray:
        """One step of the flight C at ``t``: returns ``U`` (N, N m); :attr:`pwm_out` is its PWM.
        A ``t`` that is not finite or before the last step's is a ValueError naming it."""
        if not math.isfinite(t):
            raise ValueError(f"step: t = {t!r} s is not a finite time")
        k = self.tick(t)
        due = self._due(self.ws, k)
        for j, (first, count) in self._skips.items():
            lp = self.loops[self._index.index(3 + j)]
            if due & (1 << (3 + j)) and sum(lp.statuses.values()) == first:
                self.ws.skip[j] = count
        self._measure(meas)
        self._sample(t, due)
        t0 = time.perf_counter_ns()
        result = self._step(self.ws, k, self.m, self.ref, self.out)
        step_ns = time.perf_counter_ns() - t0
        if result < 0:
            raise ValueError(f"the flight C refused tick {k} (t = {t!r} s): before the last step's")
        out, ws = self.out, self.ws
        misses, dropped, ran = list(ws.misses), list(ws.dropped), out.ran
        if ran:
            status = list(out.status)
            if ran & 0b111000:
                per_iteration = self.cfg.target.iteration_us
                base = self.cfg.target.solve_base_us
                iters = (ws.alt.iterations, ws.pos.iterations, ws.att.iterations)
        for lp, i in zip(self.loops, self._index):
            lp.misses, lp.dropped = misses[i], dropped[i]
            if not ran & (1 << i):
                continue
            st = int(status[i])
            lp.last_status = st
            lp.statuses[st] = lp.statuses.get(st, 0) + 1
            if i >= 3:
                lp.target_us.append(base + per_iteration * iters[i - 3])
                lp.solve_ns.append(step_ns)  # the whole step's host time: a bound of the solve's
        self.pwm_out = np.array(list(out.pwm), float)
        return np.array(list(out.U), float)

    def command(self) -> np.ndarray:
        """The command in force after the last step."""
        return np.array(list(self.out.U), float)


class PilFlightStack(CFlightStack):
    """The generated flight C on the target's ISA (processor in the loop): the PIL driver of
    :mod:`mpcgen.targets.pil` (built by :func:`~mpcgen.targets.pil.build_pil`) run under
    ``emulator`` in lockstep with the SIL, one pipe round trip per step. The same interface and
    statistics as :class:`CFlightStack`; ``process.sent`` is the command stream it sent."""

    def __init__(self, cfg: Config, exe, scenario, emulator: str | None = "qemu-aarch64",
                 name: str = "mpc"):
        from types import SimpleNamespace

        self.process = PilProcess(exe, emulator)
        d = flight_design(cfg)
        ns = SimpleNamespace
        lib = ns(**{f"{cfg.name}_flight_{k}": getattr(self, f"_pil_{k}")
                    for k in ("reset", "due", "next_tick", "step")})
        super().__init__(cfg, ns(ffi=_PilFfi(), lib=lib), scenario, name)
        self.present = [d.alt.name in d.observers, d.xy.name in d.observers,
                        d.att.name in d.observers, True, True, True]
        zeros = lambda n: [0.0] * n
        self.ws = ns(release=[0] * 6, pend_tick=[-1] * 3, misses=[0] * 6, dropped=[0] * 6,
                     alt=ns(iterations=0), pos=ns(iterations=0), att=ns(iterations=0),
                     holds=0, skip=[0] * 3, out=ns(pwm=zeros(4), U=zeros(4)))
        self.m = ns(position=zeros(3), velocity=zeros(3), rates=zeros(3),
                    specific_force=zeros(3), attitude=zeros(2), yaw=0.0, frame=0, voltage=0.0)
        self.ref = ns(position_now=zeros(3), altitude_z=zeros(d.alt.N),
                      xy_position=zeros(2 * d.xy.N), altitude_ahead=zeros(9),
                      xy_ahead=zeros(9), derivatives=0)
        self.out = ns(U=zeros(4), thrust=zeros(4), pwm=zeros(4), status=[0] * 6, ran=0, mode=0,
                      healthy=1, latency=0)
        self.trace: list = []  # per step: (loops ran, QP iterations of the three MPCs)

    def skip_solves(self, controller: str, first: int, count: int) -> None:
        """Not on the target: the PIL driver has no skip command."""
        raise NotImplementedError("the PIL driver has no skip command")

    def set_timing(self, policy: str, scale: float) -> None:
        """The PIL driver flies the generated default policy (``sim.deadline_policy``) only."""
        if policy != self.cfg.sim.deadline_policy:
            raise ValueError(f"the PIL driver flies sim.deadline_policy = "
                             f"{self.cfg.sim.deadline_policy!r}, not {policy!r}")
        self.scale = float(scale)

    @staticmethod
    def _fmt(v) -> str:
        return " ".join(f"{float(x):.17g}" for x in v)

    def _meas_text(self, m) -> str:
        return " ".join([self._fmt(m.position), f"{float(m.yaw):.17g}", str(int(m.frame)),
                         self._fmt(m.velocity), self._fmt(m.attitude), self._fmt(m.rates),
                         self._fmt(m.specific_force), f"{float(m.voltage):.17g}"])

    def _take(self, f: list[str]) -> int:
        """The answer's fields into out and ws; returns the step's result."""
        o, ws = self.out, self.ws
        vals = f[1:f.index("|")]
        rest = [int(x) for x in f[f.index("|") + 1:]]
        o.U, o.thrust, o.pwm = ([float(x) for x in vals[i:i + 4]] for i in (0, 4, 8))
        o.status = [int(x) for x in vals[12:18]]
        o.ran, o.mode, o.healthy, o.latency = (int(x) for x in vals[18:22])
        ws.release, ws.pend_tick = rest[0:6], rest[6:9]
        ws.misses, ws.dropped = rest[9:15], rest[15:21]
        ws.alt.iterations, ws.pos.iterations, ws.att.iterations, ws.holds = rest[21:25]
        ws.out.pwm, ws.out.U = o.pwm, o.U
        return int(f[0])

    def _pil_reset(self, ws, m, first_tick) -> None:
        self._take(self.process.ask("R " + self._meas_text(m)))

    def _pil_due(self, ws, tick) -> int:
        return sum(1 << i for i in range(6) if self.present[i] and tick >= ws.release[i])

    def _pil_next_tick(self, ws) -> int:
        k = min(r for r, p in zip(ws.release, self.present) if p)
        pend = [t for t in ws.pend_tick if t >= 0]
        return min([k, *pend])

    def _pil_step(self, ws, tick, m, ref, out) -> int:
        r = ref
        text = " ".join(["S", str(int(tick)), self._meas_text(m), self._fmt(r.position_now),
                         self._fmt(r.altitude_z), self._fmt(r.xy_position),
                         self._fmt(r.altitude_ahead), self._fmt(r.xy_ahead), str(r.derivatives)])
        result = self._take(self.process.ask(text))
        self.trace.append((self.out.ran, (ws.alt.iterations, ws.pos.iterations, ws.att.iterations)))
        return result


class _PilFfi:
    """The part of cffi's interface CFlightStack uses, for the PIL stack (no C memory here)."""

    @staticmethod
    def new(_kind):
        return None

    @staticmethod
    def typeof(_kind):
        from types import SimpleNamespace
        return SimpleNamespace(cname="double")
