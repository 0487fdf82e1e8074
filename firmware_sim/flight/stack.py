"""The cascaded MPC flight stack (paper Section 4.2, Figure 4) around three control laws.

Loops (each at its ``spec.Ts``; run outer to inner in the same tick):

- altitude (``quadrotor.altitude``): state ``[z, zdot]`` from mocap z and the filtered-difference
  velocity; references z over its horizon; output U1 (N).
- x-y (``quadrotor.xy``): state ``[x, xdot, y, ydot]``; references x, y; outputs
  ``[theta_d, phi_d]`` which, through ``cfg.cascade`` (``into = [1, 0]``), become the attitude
  MPC's references for theta and phi.
- attitude (``quadrotor.attitude``): state ``[phi, p, theta, q, psi, r]`` (IMU roll, pitch and
  body rates, mocap yaw); references phi, theta from the x-y MPC and psi = 0; outputs U2..U4.

References over a horizon: with ``sim.preview`` the trajectory's known future at
``t + (i+1) Ts``, i = 0..N-1; otherwise the current reference held over the horizon. With
``sim.attitude_reference = "planned"`` the attitude horizon follows the x-y MPC's planned moves
(``law.plan``, zero-order hold at the x-y rate, resampled at the attitude rate, last move held
past its horizon); with ``"held"`` the current x-y command is held.

The stack is a :class:`~firmware_sim.flight.stepping.Stepper`: any simulator (the SIL harness
included) flies it with ``reset(meas)`` and ``U = step(t, meas)``, ``meas`` the named
:class:`~firmware_sim.flight.stepping.Measurements`; the loops run when due. Each ``law.solve`` is
timed and held against the loop's budget there. A status < 0 is a rejected (bad) input: the
law's safe output is applied as it returned it, and the status counted.

Observers: a controller whose law carries an observer (``law.observer``, from
``[controllers.NAME.observer]``) is fed at the observer's own rate (a loop ``obs_NAME`` of the
scheduler, run before the MPCs in a tick): its measurement is the model's outputs (mocap
position) and, for its ``derivative_of`` states, the accelerometer turned into the world frame
(``R(phi, theta, psi) f - g e3``, delayed by the observer's delay so that it is aligned with the
mocap frame); a frame is fresh when the mocap frame counter advanced. Its input is the input
actually applied: U1 for the altitude model, the IMU's measured theta and phi for the x-y model
(whose inputs are attitudes). The MPC then takes ``[x; d]`` and ``ud = u_ref + T d`` from the
estimate (``observer.mpc_input``).

Sensor loss: while an observer's estimate is not healthy (an output's std above
``observer.max_std``, as when motion capture is lost long enough), the position references of
every loop hold the estimated position at that moment instead of chasing the trajectory; once
healthy again, the references blend back onto the trajectory over ``sim.rejoin_time``
(a smoothstep from the hold point), so the commands do not jump (:class:`ReferenceGovernor`).

With ``record=True`` the stack keeps every solve's instance in ``self.instances`` as tuples
``(controller name, x, w, ud, u, status)`` (the recorded instance sequence of a flight, for
replaying it through another build, e.g. float vs double).
"""

from __future__ import annotations

import math
import time

import numpy as np

from firmware_sim.flight.frames import tilt_command, tilt_measured, to_body, to_world, world_acceleration
from firmware_sim.flight.governor import ReferenceGovernor
from firmware_sim.flight.latency import LatencyEstimator
from firmware_sim.flight.stepping import Loop, Measurements, Stepper
from mpcgen.config.readers import ConfigError
from mpcgen.config.types import Config
from mpcgen.flight_design import flight_design

clock = time.perf_counter_ns  # the solve timer (a module attribute, so tests can replace it)


_SENSOR_OF = {"x": ("pos", 0), "y": ("pos", 1), "z": ("pos", 2),
              "xdot": ("acc", 0), "ydot": ("acc", 1), "zdot": ("acc", 2)}


class FlightStack(Stepper):
    """The cascaded MPC as flight software: ``reset(meas)``, then ``step(t, meas) -> U``
    (:mod:`firmware_sim.flight.stepping`).

    Parameters
    ----------
    cfg : mpcgen.config.Config
        The quadrotor config (its three controllers, ``[sim]`` for the sensing and timing).
    laws : dict
        Controller name -> law (:func:`mpcgen.compile` or :func:`firmware_sim.run.make_laws`:
        the compiled C or the Python reference, each with its observer).
    scenario : object with ``position(times) -> (n, 3)``
        The position reference (a :class:`~firmware_sim.scenarios.Scenario`). When it also
        has ``reference(times) -> (position, velocity, acceleration)``, the altitude and x-y
        MPCs' input targets follow the reference's steady input (``sim.input_feedforward``).
    """

    kind = "mpc"

    def __init__(self, cfg: Config, laws: dict, scenario, name: str = "mpc",
                 record: bool = False):
        self.name = name
        self.instances: list | None = [] if record else None
        self.cfg, self.scenario = cfg, scenario
        try:
            self.design = d = flight_design(cfg)  # what the generated flight C reads too
        except ConfigError as e:
            raise ValueError(f"the MPC stack: {e}") from None
        specs = (d.alt, d.xy, d.att)
        for spec in specs:
            if spec.name not in laws:
                raise ValueError(f"no law for controller {spec.name!r}")
            if spec.observer is not None and getattr(laws[spec.name], "observer", None) is None:
                raise ValueError(f"controller {spec.name!r} has an observer table but its law no "
                                 "observer (build the laws with mpcgen.compile)")
        self.alt, self.xy, self.att = specs
        self.laws = {s.name: laws[s.name] for s in specs}
        self.into = d.into  # input j of xy -> output into[j] of attitude
        self._schedule(cfg)
        self.dt = d.dt
        self.observers = {s.name: self.laws[s.name].observer for s in specs
                          if s.name in d.observers}
        obs_loops = [Loop(f"obs_{name}", d.observers[name].period,
                          lambda tick, t, n=name: self._observe(n), lambda out: None,
                          kind="observer") for name in self.observers]
        self.governor = ReferenceGovernor(cfg.sim.rejoin_time)
        self.loops = obs_loops + [
            Loop(s.name, period, fn, ap, budget,
                 work=lambda n=s.name: self._iterations.get(n, 0))
            for s, fn, ap, period, budget in zip(
                specs, (self._alt, self._xy, self._att),
                (self._apply_alt, self._apply_xy, self._apply_att), d.periods, d.budgets_us)
        ]
        # the input feed-forward (sim.input_feedforward), when the reference has derivatives
        self._ff = d.feedforward if hasattr(scenario, "reference") else {}
        self._lag_decay = d.lag_decay  # quadrotor.attitude_lag: the motors' decay per period
        self._iterations: dict[str, int] = {}  # QP iterations of each loop's last solve
        self._feeds = {self.alt.name: self._feed_alt, self.xy.name: self._feed_xy,
                       self.att.name: self._feed_att}
        self._last_yaw, self._h_obs, self._r_buf = 0.0, 0.0, []  # the carried yaw (reset)
        self._reset_outputs()

    def _reset_outputs(self) -> None:
        self.U1 = float(np.clip(self.alt.u_ref, self.alt.u_min, self.alt.u_max)[0])
        self.ang_cmd = np.zeros(self.xy.nu)
        self.xy_plan = np.zeros((self.xy.N, self.xy.nu))
        self.xy_t = 0.0
        self.tau = np.zeros(3)
        self._tau_act = np.zeros(3)  # the torques the motors deliver (quadrotor.attitude_lag)

    def reset(self, meas: Measurements) -> None:
        """Start a flight from the measurements ``meas`` (at rest: the observers start at the
        measured state, every loop runs at the first :meth:`step`)."""
        self._start(meas)
        self._reset_outputs()
        self.governor = ReferenceGovernor(self.cfg.sim.rejoin_time)
        self._frame_seen = {n: meas.frame for n in self.observers}
        self._h_obs, self._r_buf = 0.0, []
        att = self.design.observers.get(self.att.name)
        self._h_att = att.period_s if att is not None else 1.0 / self.cfg.sim.mocap_rate
        self._last_yaw = meas.yaw
        self._acc_buf = {}
        d = self.design
        for name, ob in self.observers.items():
            spec = self.cfg.controllers[name]
            ob.reset(self._model_state(spec, meas))
            n = d.observers[name].delay  # the known latency of the position source
            if ob.set_delay(n) < 0:
                raise ConfigError(f"controllers.{name}.observer.max_delay", spec.observer.max_delay,
                                  "at least the measurement delay (sim.mocap_latency or "
                                  "observer.delay)")
            self._acc_buf[name] = [np.zeros(3)] * (n + 1)
            if name == self.xy.name:
                self._h_obs, self._r_buf = d.observers[name].period_s, [0.0] * n
        self.latency = None  # the online latency estimate (sim.estimate_latency)
        self._hist, self._delay_due = {}, {}
        if d.latency:
            self.latency = LatencyEstimator(self._h_obs, len(self._acc_buf[self.xy.name]) - 1,
                                            d.max_lag)
            self._hist = {n: [(np.zeros(3), 0.0)] * (self.latency.max_lag + 1)
                          for n in self.observers if n != self.att.name}

    @staticmethod
    def _model_state(spec, meas: Measurements) -> np.ndarray:
        """The model states as measured (by the model's state labels); the delivered torques
        of quadrotor.attitude_lag start at zero (the flight starts at hover)."""
        m = meas
        val = {"x": m.position[0], "y": m.position[1], "z": m.position[2],
               "xdot": m.velocity[0], "ydot": m.velocity[1], "zdot": m.velocity[2],
               "phi": m.attitude[0], "theta": m.attitude[1], "psi": m.yaw,
               "p": m.rates[0], "q": m.rates[1], "r": m.rates[2]}
        return np.array([val.get(s, 0.0) for s in spec.labels["states"][: spec.nx_model]])

    # ---------------------------------------------------------------------------------------
    def _yaw(self) -> float:
        """The latest finite mocap yaw (a NaN frame does not reach the attitude loop), carried
        over the known latency by the gyro's yaw rate when the stack has observers."""
        y = float(self.meas.yaw)
        if math.isfinite(y):
            self._last_yaw = y
        return self._last_yaw + self._h_obs * float(sum(self._r_buf))

    def _specific_thrust(self) -> float:
        """``sim.tilt_inversion``: the vertical thrust per unit mass the altitude model
        believes in, ``(U1 + d) / m`` (``d`` its observer's load on U1, which absorbs a mass
        or thrust-map error), within ``[g / 2, 2 g]``."""
        d, g = self.design, self.cfg.vehicle.g
        f = self.U1
        if d.load_index >= 0:
            f += float(self.observers[self.alt.name].x[d.load_index])
        f /= self.cfg.vehicle.mass
        return min(max(f, 0.5 * g), 2.0 * g) if math.isfinite(f) else g

    def _to_world(self, theta: float, phi: float) -> tuple[float, float]:
        """Body pitch and roll as the x-y model's world-frame inputs at the carried yaw
        (with ``sim.tilt_inversion`` the accelerations they give, over g)."""
        if self.design.inversion:
            return tilt_measured(theta, phi, self._yaw(), self._specific_thrust(),
                                 self.cfg.vehicle.g)
        return to_world(theta, phi, self._yaw())

    def _to_body(self, moves: np.ndarray) -> np.ndarray:
        """The x-y MPC's world-frame moves (theta_w, phi_w columns) as body pitch and roll."""
        lab = self.xy.labels["inputs"]
        if set(lab) != {"theta_d", "phi_d"} or not self.observers:
            return moves
        it, ip = lab.index("theta_d"), lab.index("phi_d")
        yaw = self._yaw()
        out = np.array(moves, float)
        if self.design.inversion:
            fz, g = self._specific_thrust(), self.cfg.vehicle.g
            for i in range(out.shape[0]):
                out[i, it], out[i, ip] = tilt_command(moves[i, it], moves[i, ip], yaw, fz, g)
            return out
        for i in range(out.shape[0]):
            out[i, it], out[i, ip] = to_body(moves[i, it], moves[i, ip], yaw)
        return out

    def _world_accel(self) -> np.ndarray:
        s = self.meas
        return world_acceleration(float(s.attitude[0]), float(s.attitude[1]), self._yaw(),
                                  s.specific_force, self.cfg.vehicle.g)

    def _feed_position(self, spec, acc) -> tuple[list, list]:
        """A position observer's measurement: the mocap outputs and, for its derivative states,
        the delayed world acceleration (``_SENSOR_OF``)."""
        s, lab = self.meas, spec.labels
        y = [s.position[_SENSOR_OF[o][1]] for o in lab["outputs"]]
        y += [acc[_SENSOR_OF[lab["states"][k]][1]] for k in spec.observer.derivative_of]
        return y, []

    def _feed_alt(self, spec, acc) -> tuple[list, list]:
        """The altitude observer: mocap z (and the vertical acceleration); input U1 applied."""
        return self._feed_position(spec, acc)[0], [self.U1]

    def _feed_xy(self, spec, acc) -> tuple[list, list]:
        """The x-y observer: mocap x, y (and accelerations); its inputs are attitudes, which
        the IMU measures (turned into the world frame at the carried yaw)."""
        s = self.meas
        th_w, ph_w = self._to_world(float(s.attitude[1]), float(s.attitude[0]))
        u = [th_w if lab_u == "theta_d" else ph_w for lab_u in spec.labels["inputs"]]
        return self._feed_position(spec, acc)[0], u

    def _feed_att(self, spec, acc) -> tuple[list, list]:
        """The attitude observer: IMU angles, the latency-compensated yaw, IMU rates; input the
        torques commanded."""
        s = self.meas
        y = [s.attitude[0], s.attitude[1], self._yaw()][: spec.ny]
        y += [float(s.rates[(0, 2, 4).index(k)]) for k in spec.observer.derivative_of]
        return y, list(self.tau)

    def _observe(self, name: str):
        """One observer step: the latest frame (if new), the delayed accelerometer, the input
        actually applied (its feed: :meth:`_feed_alt`, :meth:`_feed_xy`, :meth:`_feed_att`)."""
        ob, spec, s = self.observers[name], self.cfg.controllers[name], self.meas
        acc_now = self._world_accel()
        if name in self._hist:
            self._follow_latency(name, acc_now)
        buf = self._acc_buf[name]
        buf.append(acc_now)
        buf.pop(0)
        y, u = self._feeds[name](spec, buf[0])
        fresh = s.frame != self._frame_seen[name]
        self._frame_seen[name] = s.frame
        if name == self.att.name:  # the IMU is always fresh; a missing mocap yaw is
            if not fresh:          # replaced by the estimate's own prediction of it
                y[2] = float(ob.x[4] + ob.x[5] * self._h_att)
            fresh = True
        if name == self.xy.name and self._r_buf:  # yaw rates over the latency window
            self._r_buf.append(float(s.rates[2]))
            self._r_buf.pop(0)
        status = ob.update(np.array(y, float), fresh, np.array(u, float))
        if status < 0:  # a bad frame: rejected, then predicted through
            ob.update(np.array(y, float), False, np.array(u, float))
        return None, int(status), None

    def _follow_latency(self, name: str, acc_now: np.ndarray) -> None:
        """``sim.estimate_latency``: the x-y observer's step feeds the latency estimate; a
        changed estimate becomes the delay of every motion-capture observer at its next step,
        with its accelerometer (and the yaw's rate) buffers re-cut from the recent samples."""
        hist = self._hist[name]
        k = self._delay_due.pop(name, None)
        if k is not None and self.observers[name].set_delay(k) >= 0:
            self._acc_buf[name] = [a for a, _ in hist[len(hist) - k - 1:]]
            if name == self.xy.name:
                self._r_buf = [r for _, r in hist[len(hist) - k:]] if k else []
        hist.append((acc_now, float(self.meas.rates[2])))
        hist.pop(0)
        if name == self.xy.name:
            s = self.meas
            lag = self.latency.step(acc_now, np.asarray(s.position, float),
                                    s.frame != self._frame_seen[name])
            if lag != len(self._acc_buf[name]) - 1:
                self._delay_due.update({n: lag for n in self._hist})

    def _feedforward(self, spec, t: float) -> np.ndarray:
        """The input target (:mod:`.feedforward`): from the trajectory's position, velocity and
        acceleration at ``t + Ts``, ``u_ref`` while the governor holds, a blend while it
        rejoins."""
        ff = self._ff.get(spec.name)
        weight = self.governor.weight(t)
        if ff is None or weight == 0.0:
            return np.ravel(spec.u_ref).astype(float)
        p, v, a = (q[0] for q in self.scenario.reference(np.array([t + spec.Ts])))
        return ff.target(spec.u_ref, weight, p, v, a)

    def _estimate(self, spec, fallback: np.ndarray, t: float | None = None):
        """The MPC's state and input target: from the observer when there is one."""
        ob = self.observers.get(spec.name)
        u_ref = spec.u_ref if t is None else self._feedforward(spec, t)
        if ob is None:
            return fallback, u_ref
        x, ud = ob.mpc_input(u_ref)
        pairs = self.design.latency_shift.get(spec.name)
        if pairs and self.latency is not None and self.latency.fit is not None:
            # the latency's fraction of a frame that the observer's whole-frame delay misses
            k = len(self._acc_buf[spec.name]) - 1
            frac = min(max(self.latency.fit - k, -1.0), 1.0)
            dt = frac * self.design.observers[spec.name].period_s
            for ip, iv in pairs:
                x[ip] = x[ip] + dt * x[iv]
        return x, ud

    def _govern(self, t: float) -> None:
        healthy = all(ob.healthy for ob in self.observers.values())
        pos = np.array(self.meas.position, float)
        for name, ob in self.observers.items():
            spec = self.cfg.controllers[name]
            for i, st in enumerate(spec.labels["states"][: spec.nx_model]):
                if st in ("x", "y", "z"):
                    pos["xyz".index(st)] = ob.x[i]
        self.governor.update(t, healthy, pos, self.scenario.position(np.array([t]))[0])

    def _references(self, t: float, spec, axes: slice) -> np.ndarray:
        """The position references over ``spec``'s horizon (N, k) as the governor passes them."""
        times = self._horizon(t, spec)
        return self.governor.blend(times, self.scenario.position(times)[:, axes], axes)

    # ---------------------------------------------------------------------------------------
    def _horizon(self, t: float, spec) -> np.ndarray:
        """Reference times of a horizon: t + (i+1) Ts with preview, else t held."""
        if self.cfg.sim.preview:
            return t + spec.Ts * np.arange(1, spec.N + 1)
        return np.full(spec.N, t)

    def _timed(self, spec, x, w, ud=None):
        law = self.laws[spec.name]
        ud = spec.u_ref if ud is None else ud
        t0 = clock()
        u, status = law.solve(x, w, ud)
        ns = clock() - t0
        u = np.array(u, dtype=float).ravel()
        self._iterations[spec.name] = int(getattr(getattr(law, "ctl", None), "iterations", 0))
        if self.instances is not None:
            self.instances.append((spec.name, np.array(x, float), np.array(w, float),
                                   np.array(ud, float), u.copy(), int(status)))
        return u, int(status), ns

    def _alt(self, tick: int, t: float):
        s = self.meas
        self._govern(t)
        x, ud = self._estimate(self.alt, np.array([s.position[2], s.velocity[2]]), t)
        w = self._references(t, self.alt, slice(2, 3))[:, 0].copy()
        u, st, ns = self._timed(self.alt, x, w, ud)
        return u, st, ns

    def _apply_alt(self, u) -> None:
        self.U1 = float(u[0])

    def _xy(self, tick: int, t: float):
        s = self.meas
        self._govern(t)
        x, ud = self._estimate(self.xy, np.array([s.position[0], s.velocity[0], s.position[1],
                                                  s.velocity[1]]), t)
        w = self._references(t, self.xy, slice(0, 2)).ravel()
        u, st, ns = self._timed(self.xy, x, w, ud)
        plan = None
        if self.cfg.sim.attitude_reference == "planned":
            plan = np.asarray(self.laws[self.xy.name].plan, float).reshape(self.xy.N, self.xy.nu)
        return (u, plan, t), st, ns

    def _apply_xy(self, out) -> None:
        u, plan, t = out
        self.ang_cmd = u
        if plan is not None:
            self.xy_plan, self.xy_t = plan, t

    def attitude_references(self, t: float) -> np.ndarray:
        """The attitude MPC's reference horizon (N, ny) at time ``t``."""
        spec = self.att
        W = np.zeros((spec.N, spec.ny))
        if self.cfg.sim.attitude_reference == "planned":
            times = t + spec.Ts * np.arange(1, spec.N + 1)
            m = np.floor((times - self.xy_t) / self.xy.Ts + 1e-9).astype(int)
            moves = self.xy_plan[np.clip(m, 0, self.xy.N - 1)]
        else:
            moves = np.tile(self.ang_cmd, (spec.N, 1))
        moves = self._to_body(moves)
        for j, k in enumerate(self.into):
            W[:, k] = moves[:, j]
        return W  # psi reference stays 0

    def _att(self, tick: int, t: float):
        s = self.meas
        x = np.array([s.attitude[0], s.rates[0], s.attitude[1], s.rates[1],
                      math.remainder(self._yaw(), 2 * math.pi), s.rates[2]])
        if self._lag_decay is not None:  # quadrotor.attitude_lag: the delivered torques, from
            # the commands through the motors' lag (the command is held between ticks)
            self._tau_act = self.tau + (self._tau_act - self.tau) * self._lag_decay
            x = np.concatenate([x, self._tau_act])
        w = self.attitude_references(t).ravel()
        x, ud = self._estimate(self.att, x)
        if self.att.name in self.observers:
            x = np.array(x, float)
            x[4] = math.remainder(x[4], 2 * math.pi)
        return self._timed(self.att, x, w, ud)

    def _apply_att(self, u) -> None:
        self.tau = u

    def _lead_tilt(self, meas: Measurements) -> tuple[float, float]:
        """Roll and pitch ``design.tilt_lead`` s ahead: ``phi + tau (p + (q sin phi + r cos phi)
        tan theta)``, ``theta + tau (q cos phi - r sin phi)`` (the measured ones when a rate is
        not finite)."""
        phi, theta = float(meas.attitude[0]), float(meas.attitude[1])
        p, q, r = (float(v) for v in meas.rates)
        tau = self.design.tilt_lead
        if tau > 0.0 and math.isfinite(p) and math.isfinite(q) and math.isfinite(r):
            return (phi + tau * (p + (q * math.sin(phi) + r * math.cos(phi)) * math.tan(theta)),
                    theta + tau * (q * math.cos(phi) - r * math.sin(phi)))
        return phi, theta

    def command(self) -> np.ndarray:
        """The command in force, ``[U1, tau_phi, tau_theta, tau_psi]`` (N, N m).

        With ``sim.tilt_compensation`` the altitude MPC's U1 is the *vertical* force it asks
        for (its model's input), so the collective thrust is ``U1 / (cos phi cos theta)`` at
        the IMU's attitude (tilts past 60 deg are compensated as 60 deg), within the
        altitude controller's bounds. The attitude is the IMU's predicted one motor time
        constant ahead (``vehicle.motor_tau``) by the gyro's Euler rates: the thrust the
        compensation asks for arrives that much later (:meth:`_lead_tilt`)."""
        U1 = self.U1
        if self.cfg.sim.tilt_compensation:
            att = getattr(self, "meas", None)
            if att is not None:
                phi, theta = self._lead_tilt(att)
                if math.isfinite(phi) and math.isfinite(theta):
                    c = math.cos(phi) * math.cos(theta)
                    U1 = float(np.clip(U1 / max(c, 0.5), self.alt.u_min[0], self.alt.u_max[0]))
        return np.array([U1, self.tau[0], self.tau[1], self.tau[2]])
