"""Offset-free state estimation: the disturbance model, the Kalman observer and its reference.

A controller with ``[controllers.NAME.observer]`` is designed on its model augmented with
``nd`` constant disturbances (:func:`augment`):

- ``disturbance = "input"``: ``xdot = A x + B (u + d) + c``: a constant load on each input;
- ``disturbance = "output"``: ``y = C x + d``: a constant bias on each output;
- ``"none"``: no disturbance states (a plain Kalman filter).

The MPC's own model is this augmented model: its state is ``[x; d]`` (``NAME_NX`` = nx + nd),
so the prediction carries the estimated disturbance, and the steady-state input target moves
with it (:func:`target_shift`): ``u^d = u_ref + T d`` (input disturbance: ``T = -I``, the
input that cancels the load; output disturbance: the change of the steady-state input that
moves the outputs by ``-d``, zero for integrating plants). With a constant disturbance, a
steady state of the closed loop with a converged estimate therefore has zero tracking error.

The observer runs at its own period ``h`` (``observer.rate``, default the motion capture's).
Its state ``s = [x; d; b]`` adds one bias ``b`` per derivative measurement (an accelerometer
measures a velocity state's derivative plus a bias). Discrete model at ``h`` (exact ZOH):
``s+ = Ao s + Bo u + co``; measurement ``y = Cm s + Dm u + em + v``. The filter:

1. *predict*: ``s = Ao s + Bo u + co``, ``P = Ao P Aoᵀ + W`` (W: ``process_noise``);
2. *correct* (fresh frame only): innovation ``ν = y - (Cm s + Dm u + em)``,
   ``S = Cm P Cmᵀ + V``; rejected (gated) when ``|ν_i| > gate sqrt(S_ii)`` on any channel
   unless ``gate_reset`` frames in a row were gated; else ``K = P Cmᵀ S⁻¹``,
   ``s += K ν``, ``P = (I - K Cm) P (I - K Cm)ᵀ + K V Kᵀ`` (Joseph form).

``P`` starts at the steady-state posterior of the discrete Riccati equation
(:func:`mpcgen.exact.dare`, with the gain and covariances by :mod:`mpcgen.exact`: the same
bytes on every BLAS kernel): with a fresh frame every step it stays there, so in normal operation
this *is* the steady-state Kalman filter; during a sensor gap ``P`` grows, which widens the
gate for the frame that ends the gap and tells the flight stack how far the estimate can be
trusted (``ystd``, the std of each model output, against ``max_std``).

Delay: measurements are ``nd_delay = round(delay / h)`` steps old. The filter runs at the
measurement time; the current estimate is its prediction over the last ``nd_delay`` applied
inputs, kept in a ring buffer.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from mpcgen.config.limits import MAX_OBSERVER_RATE as MAX_RATE, MIN_OBSERVER_RATE as MIN_RATE
from mpcgen.config.readers import ConfigError
from mpcgen.config.types import Config, ControllerSpec, ObserverSpec
from mpcgen.discretise import zoh
from mpcgen.exact import dare, lstsq, mul, solve
from mpcgen.models import LinearModel, augment, continuous_model

CORRECTED = 0  # fresh measurement used
PREDICTED = 1  # no fresh measurement: predicted through
GATED = 2  # fresh measurement rejected by the innovation gate
BAD_INPUT = -1  # non-finite or absurd measurement or input: nothing changed
NUMERICAL_ERROR = -2  # the update failed: the filter restarted (lost until corrected), time unmoved
HUGE = 1e300  # a covariance entry beyond this is not finite (the double C's CTL_OBS_HUGE)
# a squared Cholesky pivot below PD_TOL times its diagonal entry: not positive definite (a
# correlation condition number past ~1e10 is singular to rounding); the float C's PD_TOL_FLOAT
PD_TOL, PD_TOL_FLOAT = 1e-10, 1e-5
MAX_DELAY_STEPS = 1000  # observer steps of delay the C's input buffer may hold
MAX_INIT_COND = 1e12  # cond(S) of the first correction from P_init (double keeps ~4 digits)
RESTART_DECADES, RESTART_COND = 6, 1e8  # the restart covariance's search (restart_covariance)
STEADY_TOL = 1e-2  # |P - P_post| <= this * max|P_post| entry by entry: the steady state again


def target_shift(model: LinearModel, obs: ObserverSpec | None) -> np.ndarray:
    """``T`` (nu, nd) with ``u^d = u_ref + T d``: the steady-state input target's shift."""
    n, m = model.B.shape
    if obs is None or obs.nd == 0:
        return np.zeros((m, 0))
    if obs.disturbance == "input":
        return -np.eye(m)
    # 0 = A dx + B du, C dx = -d: least-squares (exact where a steady state exists; an
    # integrating plant needs no input change, and gets none)
    p = model.C.shape[0]
    K = np.block([[model.A, model.B], [model.C, np.zeros((p, m))]])
    rhs = np.vstack([np.zeros((n, p)), -np.eye(p)])
    sol = lstsq(K, rhs)
    T = sol[n:]
    T[np.abs(T) < 1e-12 * max(1.0, np.abs(T).max(initial=0.0))] = 0.0
    return T


@dataclass(frozen=True)
class ObserverDesign:
    """The discrete observer of one controller (everything its generated C is made from)."""

    spec: ControllerSpec
    h: float  # s, observer period
    delay_steps: int
    max_delay_steps: int  # the buffer's length: the largest delay set_delay accepts
    Ao: np.ndarray  # (ns, ns)
    Bo: np.ndarray  # (ns, nu)
    co: np.ndarray  # (ns,)
    Cm: np.ndarray  # (nm, ns)
    Dm: np.ndarray  # (nm, nu)
    em: np.ndarray  # (nm,)
    W: np.ndarray  # process noise (ns, ns)
    V: np.ndarray  # measurement noise (nm, nm)
    P_prior: np.ndarray  # steady-state prior covariance (the DARE's solution)
    P_post: np.ndarray  # steady-state posterior covariance
    P_init: np.ndarray  # covariance at reset: P_post plus diag(observer.initial_std^2)
    P_restart: np.ndarray  # covariance after a failed update (restart_covariance)
    L: np.ndarray  # steady-state gain (ns, nm)
    T: np.ndarray  # (nu, nd) target shift
    Cy: np.ndarray  # (ny, ns): the model outputs of the observer state (for ystd)

    @property
    def ns(self) -> int:
        """Observer states (model states, disturbances, biases)."""
        return self.Ao.shape[0]

    @property
    def init_transient(self) -> bool:
        """Whether the filter starts away from its steady state (``observer.initial_std``)."""
        return bool(np.any(self.P_init != self.P_post))

    @property
    def nm(self) -> int:
        """Measured values (outputs, then derivative measurements)."""
        return self.Cm.shape[0]

    @property
    def obs(self) -> ObserverSpec:
        """The observer's configuration."""
        return self.spec.observer


def positive_definite(M: np.ndarray) -> bool:
    """Whether the symmetric ``M`` is finite (entries within :data:`HUGE`) and positive
    definite: its Cholesky factorisation succeeds with every squared pivot above
    :data:`PD_TOL` times its diagonal entry (as the generated C tests it)."""
    if not np.all(np.abs(M) <= HUGE):
        return False
    try:
        L = np.linalg.cholesky(M)
    except np.linalg.LinAlgError:
        return False
    piv = np.diag(L) ** 2
    return bool(np.all(np.isfinite(L)) and np.all(piv > PD_TOL * np.diag(M)))


def _detectable(A: np.ndarray, C: np.ndarray) -> bool:
    """PBH test: every mode with |λ| >= 1 is seen by C (discrete time)."""
    n = A.shape[0]
    for lam in np.linalg.eigvals(A):
        if abs(lam) >= 1 - 1e-9:
            M = np.vstack([lam * np.eye(n) - A, C])
            if np.linalg.matrix_rank(M, tol=1e-9 * max(1.0, np.abs(M).max())) < n:
                return False
    return True


def design(spec: ControllerSpec, model: LinearModel, rate: float, delay: float) -> ObserverDesign:
    """The observer of ``spec`` on its continuous model ``model`` (not augmented).

    ``rate`` and ``delay`` are used where the config leaves ``observer.rate`` / ``.delay``
    out (the simulator's motion-capture rate and latency).

    Raises
    ------
    ConfigError
        Naming the controller's observer, when the disturbance model is not detectable from
        the measurements (the augmented pair fails the rank test), or when the Riccati
        equation has no stabilising solution.
    """
    obs = spec.observer
    key = f"controllers.{spec.name}.observer"
    h = 1.0 / (obs.rate if obs.rate is not None else rate)
    delay = obs.delay if obs.delay is not None else delay
    if not MIN_RATE <= 1.0 / h <= MAX_RATE:
        raise ConfigError(f"{key}.rate", 1.0 / h, f"an observer rate in [{MIN_RATE:g}, {MAX_RATE:g}] Hz "
                          "(without observer.rate: sim.mocap_rate)")
    for k, v in ((f"{key}.delay" if obs.delay is not None else "sim.mocap_latency", delay),
                 (f"{key}.max_delay", obs.max_delay)):
        if round(v / h) > MAX_DELAY_STEPS:
            raise ConfigError(k, v, f"a delay of at most {MAX_DELAY_STEPS} observer steps ({MAX_DELAY_STEPS * h:g} s "
                              f"at the observer's {1.0 / h:g} Hz: the C's input buffer holds them)")
    aug = augment(model, obs)
    n, m = model.B.shape
    nd, nb = obs.nd, obs.nb
    ns = n + nd + nb
    # continuous augmented model with the bias states (constant)
    Ac = np.zeros((ns, ns))
    Ac[: n + nd, : n + nd] = aug.A
    Bc = np.vstack([aug.B, np.zeros((nb, m))])
    cc = np.concatenate([aug.c, np.zeros(nb)])
    dm = zoh(LinearModel(Ac, Bc, np.zeros((0, ns)), cc), h)
    rows_C = np.hstack([aug.C, np.zeros((aug.C.shape[0], nb))])
    der = list(obs.derivative_of)
    rows_D = np.hstack([Ac[der], np.zeros((len(der), 0))]) if der else np.zeros((0, ns))
    if der and nb:
        rows_D[:, n + nd:] = np.eye(nb)
    Cm = np.vstack([rows_C, rows_D])
    p = aug.C.shape[0]
    D_out = aug.D if aug.D is not None else np.zeros((p, m))
    e_out = aug.e if aug.e is not None else np.zeros(p)
    Dm = np.vstack([D_out, Bc[der] if der else np.zeros((0, m))])
    em = np.concatenate([e_out, cc[der] if der else np.zeros(0)])
    if not _detectable(dm.A, Cm):
        raise ConfigError(key, obs.disturbance,
                          "a disturbance model detectable from the measurements (the augmented "
                          "model fails the rank test: fewer independent measurements than "
                          "disturbances, or a disturbance the outputs cannot see)")
    W, V = obs.process_noise, obs.measurement_noise
    try:
        with np.errstate(all="ignore"):
            P = scipy.linalg.solve_discrete_are(dm.A.T, Cm.T, W, V)
        if not np.all(np.isfinite(P)):
            raise ValueError
        P = dare(dm.A.T, Cm.T, W, V)  # scipy's says there is a solution; this one's bytes
    except (ValueError, np.linalg.LinAlgError):
        raise ConfigError(key, {"process_noise": np.diag(W).tolist()},
                          "noise covariances for which the Riccati equation has a stabilising "
                          "solution (every unstable or constant mode excited and measured)") from None
    S = mul(Cm, P, Cm.T) + V
    L = solve(S, mul(Cm, P)).T
    I_KC = np.eye(ns) - mul(L, Cm)
    P_post = mul(I_KC, P, I_KC.T) + mul(L, V, L.T)
    Cy = np.hstack([model.C, np.zeros((model.C.shape[0], nd + nb))])
    P_post = 0.5 * (P_post + P_post.T)
    if obs.initial_std is not None and np.any(obs.initial_std > spec.input_guard):
        raise ConfigError(f"{key}.initial_std", obs.initial_std.tolist(),
                          f"standard deviations <= the input guard {spec.input_guard:g}")
    P_init = P_post + (np.diag(obs.initial_std ** 2) if obs.initial_std is not None else 0.0)
    if not (positive_definite(P) and positive_definite(P_post)):
        raise ConfigError(f"{key}.process_noise", np.diag(W).tolist(),
                          "noise covariances that make the steady-state covariance positive definite "
                          "(a small process noise on every state)")
    if obs.initial_std is not None:
        _check_initial_std(key, obs, dm.A, Cm, W, V, P_init)
    return ObserverDesign(
        spec=spec, h=h, delay_steps=int(round(delay / h)),
        max_delay_steps=max(int(round(delay / h)), int(round(obs.max_delay / h))), Ao=dm.A, Bo=dm.B, co=dm.c,
        Cm=Cm, Dm=Dm, em=em, W=W, V=V, P_prior=P, P_post=P_post, L=L, P_init=P_init,
        P_restart=restart_covariance(dm.A, Cm, W, V, P_init),
        T=target_shift(model, obs), Cy=Cy,
    )


def first_correction_sound(Ao, Cm, W, V, P0, max_cond: float = MAX_INIT_COND) -> bool:
    """Whether the first correction of the full filter from ``P0`` is sound: its innovation
    covariance positive definite of condition number at most ``max_cond``, the covariance
    after it positive definite (:func:`positive_definite`)."""
    with np.errstate(all="ignore"):
        P = Ao @ P0 @ Ao.T + W
        S = Cm @ P @ Cm.T + V
        if not (positive_definite(S) and np.linalg.cond(S) <= max_cond):
            return False
        K = np.linalg.solve(S, Cm @ P).T
        I_KC = np.eye(len(P)) - K @ Cm
        return positive_definite(I_KC @ P @ I_KC.T + K @ V @ K.T)


def restart_covariance(Ao, Cm, W, V, P_init) -> np.ndarray:
    """The covariance a failed update restarts the filter from: ``P_init + r^2 I`` with the
    largest ``r^2 = 10^k max(diag P_init)``, k = 0..RESTART_DECADES, whose first correction is
    sound with margin (condition number <= RESTART_COND), so that the frames after a failure
    pull the estimate to the measurements; ``P_init`` itself when none is."""
    scale = float(np.abs(np.diag(P_init)).max())
    best = P_init
    for k in range(RESTART_DECADES + 1):
        Pr = P_init + 10.0 ** k * scale * np.eye(len(P_init))
        if not first_correction_sound(Ao, Cm, W, V, Pr, RESTART_COND):
            break
        best = Pr
    return best


def _check_initial_std(key: str, obs: ObserverSpec, Ao, Cm, W, V, P_init) -> None:
    """The first correction from ``P_init`` sound (:func:`first_correction_sound`)."""
    k = f"{key}.initial_std"
    if not first_correction_sound(Ao, Cm, W, V, P_init):
        raise ConfigError(k, obs.initial_std.tolist(),
                          f"standard deviations small enough for the first correction to be sound "
                          f"(the innovation covariance's condition number <= {MAX_INIT_COND:g} against "
                          "measurement_noise, and a positive definite covariance after it)")


class PythonObserver:
    """The reference implementation of the generated ``NAME_observer_*`` functions.

    ``update(y, fresh, u)`` takes the measurement (``nm`` values: the outputs, then the
    derivative measurements), whether it is a new frame, and the input applied over the
    step that just ended; returns a status (:data:`CORRECTED`, :data:`PREDICTED`,
    :data:`GATED`, :data:`BAD_INPUT`). ``x`` is the current estimate ``[x; d; b]``.
    """

    def __init__(self, d: ObserverDesign, x0=None):
        self.d = d
        self.guard = d.spec.input_guard
        self.reset(x0)

    def reset(self, x0=None) -> int:
        """Estimate ``[x0; 0; 0]`` (x0 = 0 when left out), P at its start (``P_init``), the
        input history ``u_ref``. Returns :data:`CORRECTED`, or :data:`BAD_INPUT` for an x0
        with a non-finite value or one beyond the input guard: the estimate then starts at
        zero and the observer is lost until its first correction."""
        d = self.d
        self.xd = np.zeros(d.ns)
        ok = x0 is None or bool(np.all(np.abs(np.ravel(np.asarray(x0, float))) <= self.guard))
        if x0 is not None and ok:
            self.xd[: d.spec.nx_model] = np.ravel(x0)
        self.P = d.P_init.copy()
        # applied inputs, oldest first; as if u_ref had been applied before
        self.ubuf = np.tile(np.asarray(d.spec.u_ref, float), (d.max_delay_steps + 1, 1))
        self.delay = d.delay_steps
        self.gated = 0
        self.steady = not d.init_transient
        self.lost = not ok
        self.x = self._now()
        return CORRECTED if ok else BAD_INPUT

    def set_delay(self, steps: int) -> int:
        """The measurement delay in observer steps (0..max_delay_steps), else BAD_INPUT."""
        if not 0 <= int(steps) <= self.d.max_delay_steps:
            return BAD_INPUT
        self.delay = int(steps)
        self.x = self._now()
        return CORRECTED

    def _now(self) -> np.ndarray:
        d, s = self.d, self.xd.copy()
        M = d.max_delay_steps
        for j in range(M - self.delay + 1, M + 1):
            s = d.Ao @ s + d.Bo @ self.ubuf[j] + d.co
        return s

    def update(self, y, fresh: bool, u) -> int:
        """One step: predict with the input ``u`` applied over the step that just ended, then
        correct with ``y`` when ``fresh`` (see the class doc); returns the status."""
        d = self.d
        y, u = np.ravel(np.asarray(y, float)), np.ravel(np.asarray(u, float))
        vals = np.concatenate([u, y]) if fresh else u
        if not np.all(np.isfinite(vals)) or np.abs(vals).max(initial=0.0) > self.guard:
            return BAD_INPUT
        ubuf = self.ubuf
        self.ubuf = np.vstack([self.ubuf[1:], u])
        u_del = self.ubuf[self.d.max_delay_steps - self.delay]
        with np.errstate(all="ignore"):  # overflow is found below, as the C finds it
            xc = d.Ao @ self.xd + d.Bo @ u_del + d.co  # the candidate estimate
            status = PREDICTED
            gate = d.obs.gate
            nu_ = y - (d.Cm @ xc + d.Dm @ u_del + d.em) if fresh else None
            failed = False
            if self.steady:  # the steady-state filter: precomputed gain and covariances
                S_ss = np.diag(d.Cm @ d.P_prior @ d.Cm.T + d.V)
                out = fresh and gate > 0 and self.gated < d.obs.gate_reset and bool(
                    np.any(nu_ * nu_ > gate * gate * S_ss))
                if fresh and not out:
                    xc = xc + d.L @ nu_
                    status = CORRECTED
                elif fresh:
                    status = GATED
                P = d.P_post if status == CORRECTED else d.P_prior
            else:
                P = d.Ao @ self.P @ d.Ao.T + d.W
                if fresh:
                    S = d.Cm @ P @ d.Cm.T + d.V
                    if gate > 0 and self.gated < d.obs.gate_reset and np.any(
                            nu_ * nu_ > gate * gate * np.diag(S)):
                        status = GATED
                    elif not positive_definite(S):
                        failed = True
                    else:
                        K = np.linalg.solve(S, d.Cm @ P).T
                        xc = xc + K @ nu_
                        I_KC = np.eye(d.ns) - K @ d.Cm
                        P = I_KC @ P @ I_KC.T + K @ d.V @ K.T
                        status = CORRECTED
                failed = failed or not positive_definite(P)
            failed = failed or not bool(np.all(np.abs(xc) <= self.guard))
        if failed:
            self.ubuf = ubuf  # the estimate's time does not move
            self._restart(u_del)
            return NUMERICAL_ERROR
        self.xd = xc
        self.lost = self.lost and status != CORRECTED
        self.gated = self.gated + 1 if status == GATED else (0 if status == CORRECTED else self.gated)
        if self.steady:
            self.steady = status == CORRECTED
        elif status == CORRECTED and np.all(
                np.abs(P - d.P_post) <= STEADY_TOL * np.abs(d.P_post).max()):
            P, self.steady = d.P_post, True
        self.P = 0.5 * (P + P.T)
        self.x = self._now()
        return status

    def _restart(self, u_del) -> None:
        """After a failed update: P at ``P_restart`` in the full filter, the next fresh frame
        accepted whatever its innovation, lost until a correction succeeds; the estimate kept
        (zero when its prediction is not finite and within the guard), its time unmoved (the
        caller predicts through, as after BAD_INPUT)."""
        d = self.d
        with np.errstate(all="ignore"):
            xc = d.Ao @ self.xd + d.Bo @ u_del + d.co
        if not np.all(np.abs(xc) <= self.guard):
            self.xd = np.zeros(d.ns)
        self.P = d.P_restart.copy()
        self.steady = False
        self.gated = d.obs.gate_reset
        self.lost = True
        self.x = self._now()

    @property
    def ystd(self) -> np.ndarray:
        """Std of each model output of the estimate (at the measurement time)."""
        return np.sqrt(np.maximum(np.diag(self.d.Cy @ self.P @ self.d.Cy.T), 0.0))

    @property
    def healthy(self) -> bool:
        """Not lost (init and every update since the last failure succeeded), the estimate
        finite and within the input guard, and every output's std within ``max_std``."""
        return (not self.lost and bool(np.all(np.abs(self.x) <= self.guard))
                and bool(np.all(self.ystd <= self.d.obs.max_std)))

    def mpc_input(self, u_ref) -> tuple[np.ndarray, np.ndarray]:
        """The MPC's state ``[x; d]`` and input target ``u_ref + T d`` from the estimate."""
        s = self.d.spec
        xm = self.x[: s.nx]
        dist = self.x[s.nx_model: s.nx]
        return xm.copy(), np.ravel(u_ref) + self.d.T @ dist


def steady_state_by_iteration(d: ObserverDesign, steps: int = 200000, tol: float = 1e-15):
    """The prior covariance by iterating the Riccati recursion from P = W (brute force)."""
    P = d.W.copy()
    for _ in range(steps):
        S = d.Cm @ P @ d.Cm.T + d.V
        K = np.linalg.solve(S, d.Cm @ P).T
        Pn = d.Ao @ (P - K @ d.Cm @ P) @ d.Ao.T + d.W
        Pn = 0.5 * (Pn + Pn.T)
        if np.abs(Pn - P).max() <= tol * max(1.0, np.abs(P).max()):
            return Pn
        P = Pn
    return P


def period_ok(h: float, Ts: float) -> bool:
    """Whether the controller's period is a whole number of observer periods."""
    k = Ts / h
    return abs(k - round(k)) <= 1e-6 * max(1.0, k) and round(k) >= 1


def observer_designs(cfg: Config) -> dict[str, ObserverDesign]:
    """The observers of every controller of ``cfg`` that has one, by controller name."""
    return {n: design(s, continuous_model(s, cfg.vehicle), cfg.sim.mocap_rate, cfg.sim.mocap_latency)
            for n, s in cfg.controllers.items() if s.observer is not None}
