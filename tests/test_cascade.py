"""The lifted model of the multi-rate cascade against an independent step-by-step simulation
of the same linear multi-rate loop, and its verdicts against SIL flights."""

from __future__ import annotations

import dataclasses
import tomllib

import numpy as np
import pytest
import scipy.linalg

from firmware_sim.run import run_flight
from mpcgen.analysis.cascade import LiftedCascade, plant_model
from mpcgen.analysis.cascade_check import analyse, format_report
from mpcgen.analysis.observed_cascade import ObservedCascade
from mpcgen.config import parse
from mpcgen.laws import all_law_data, explicit_move, explicit_plan
from mpcgen.observer import CORRECTED, PythonObserver, observer_designs
from mpcgen.runtime import c_laws

HOVER_Z = 1.0


def apply(result, U, plan, plan_step):
    """Make a loop's output take effect: thrust and torques into U (in place), a plan held."""
    kind, val, when = result
    if kind == "alt":
        U[0] = val[0]
    elif kind == "xy":
        return val, when
    else:
        U[1:] = val
    return plan, plan_step


def reference_observers(cfg):
    """The Python reference observers of ``cfg`` (gate off: the linear analysis has none;
    started at the steady state, as the analysis has them, whatever observer.initial_std
    says), started at the hover estimate."""
    out = {}
    for n, d in observer_designs(cfg).items():
        spec = dataclasses.replace(d.spec, observer=dataclasses.replace(d.spec.observer, gate=0.0))
        ob = PythonObserver(dataclasses.replace(d, spec=spec, P_init=d.P_post))
        ob.reset([HOVER_Z, 0.0] if n == "altitude" else None)
        out[n] = ob
    return out


def simulate_linear_cascade(cfg, X0, periods, h, mode, delays=None, observers=None, latency=0.0):
    """Step-by-step simulation with the Python reference laws in absolute coordinates: the
    linearised plant (deviation from a hover at z = 1 m), each loop at its own rate.

    With ``observers`` (:func:`reference_observers`), each runs at its period as the SIL feeds
    it: mocap positions ``latency`` s old, the accelerometer (the plant's acceleration) delayed
    by the observer's own delay, IMU angles and rates now; inputs U1, the plant's theta and
    phi, the torques; the MPCs take ``[x; d]`` and ``ud`` from the estimates."""
    delays = delays or {}
    observers = observers or {}
    hist = []  # plant states at every fine step (before the step's update)
    acc_buf = {n: [np.zeros(3)] * (ob.delay + 1) for n, ob in observers.items()}
    datas = all_law_data(cfg)
    v = cfg.vehicle
    Ac, Bc = plant_model(v)
    E = scipy.linalg.expm(np.block([[Ac * h, Bc * h], [np.zeros((4, 20))]]))
    Phi, Gam = E[:16, :16], E[:16, 16:]
    alt, xy, att = (cfg.controller_for(m) for m in ("quadrotor.altitude", "quadrotor.xy", "quadrotor.attitude"))
    r = {s.name: round(s.Ts / h) for s in (alt, xy, att)}
    dl = {s.name: round(delays.get(s.name, 0.0) / h) for s in (alt, xy, att)}
    hover_U1 = v.mass * v.g
    xi = np.concatenate([X0, np.zeros(4)])
    U = np.array([hover_U1, 0, 0, 0])  # held absolute commands
    plan = np.zeros((xy.N, xy.nu))
    plan_step = 0
    pending = {}
    out = []
    n_steps = periods * np.lcm.reduce(list(r.values()))
    lat = round(latency / h)
    for step in range(n_steps):
        for s in (alt, xy, att):
            if dl[s.name] and (step - dl[s.name]) % r[s.name] == 0 and s.name in pending:
                plan, plan_step = apply(pending.pop(s.name), U, plan, plan_step)
        hist.append(xi[:12].copy())
        X, Xm = xi[:12], (hist[step - lat] if step >= lat else np.zeros(12))
        acc = (Ac @ xi)[3:6]
        for n, ob in observers.items():
            if step % round(ob.d.h / h):
                continue
            acc_buf[n] = acc_buf[n][1:] + [acc]
            a = acc_buf[n][0]
            if n == alt.name:
                y, u = [HOVER_Z + Xm[2], a[2]], [U[0]]
            elif n == xy.name:
                y, u = [Xm[0], Xm[1], a[0], a[1]], [X[7], X[6]]
            else:
                y, u = list(X[6:12]), U[1:]
            assert ob.update(np.array(y), True, np.array(u)) == CORRECTED
        for s in (alt, xy, att):
            if step % r[s.name]:
                continue
            X = xi[:12]

            def state(v, s=s):  # the MPC's state and input target
                if s.name in observers:
                    return observers[s.name].mpc_input(s.u_ref)
                return np.concatenate([v, np.zeros(s.nd)]), s.u_ref
            if s is alt:
                x, ud = state([HOVER_Z + X[2], X[5]])
                u = explicit_move(datas[s.name], x, np.full(s.N, HOVER_Z), ud)
                res = ("alt", u, step)
            elif s is xy:
                x, ud = state([X[0], X[3], X[1], X[4]])
                res = ("xy", explicit_plan(datas[s.name], x, np.zeros(s.N * 2), ud).reshape(s.N, s.nu), step)
            else:
                W = np.zeros((s.N, 3))
                for i in range(s.N):
                    m = 0
                    if mode == "planned":
                        m = min((step - plan_step + (i + 1) * r[att.name]) // r[xy.name], xy.N - 1)
                    W[i, 1], W[i, 0] = plan[m, 0], plan[m, 1]  # theta_d -> theta, phi_d -> phi
                # quadrotor.attitude_lag also takes the delivered torques (the plant's lag states)
                lag = list(xi[13:16]) if s.nx_model > 6 else []
                x, ud = state([X[6], X[9], X[7], X[10], X[8], X[11]] + lag)
                u = explicit_move(datas[s.name], x, W.ravel(), ud)
                res = ("att", u, step)
            if dl[s.name]:
                pending[s.name] = res
            else:
                plan, plan_step = apply(res, U, plan, plan_step)
        xi = Phi @ xi + Gam @ (U - [hover_U1, 0, 0, 0])
        if (step + 1) % (n_steps // periods) == 0:
            out.append(xi[:12].copy())
    return np.array(out)


@pytest.mark.parametrize("mode", ["planned", "held"])
@pytest.mark.parametrize("delays", [{"altitude": 0.0, "xy": 0.0, "attitude": 0.0},
                                    {"altitude": 0.01, "xy": 0.0075, "attitude": 0.005}])
def test_lifted_model_reproduces_the_multirate_simulation(shipped_cfg, mode, delays):
    h = 0.0025
    lc = LiftedCascade(shipped_cfg, delays=delays, resolution=h, attitude_reference=mode)
    Mono = lc.monodromy()
    rng = np.random.default_rng(3)
    X0 = rng.normal(size=12) * np.array([0.2, 0.2, 0.1, 0.1, 0.1, 0.1, 0.05, 0.05, 0.05, 0.1, 0.1, 0.1])
    sim = simulate_linear_cascade(shipped_cfg, X0, 6, h, mode, delays)
    xi = np.zeros(lc.n)
    xi[:12] = X0
    for k in range(6):
        xi = Mono @ xi
        np.testing.assert_allclose(xi[:12], sim[k], atol=1e-9, rtol=0)


@pytest.mark.parametrize("mode", ["planned", "held"])
@pytest.mark.parametrize("extra", [0.0, 0.0123])
def test_lifted_model_with_observers_reproduces_the_multirate_simulation(shipped_cfg, mode, extra):
    """Output feedback: plant, the three observers (with their delays, and an extra unknown
    latency of the position frames), the explicit laws, each at its rate."""
    h = 1 / 1200
    lc = ObservedCascade(shipped_cfg, resolution=h, attitude_reference=mode, extra_latency={"all": extra})
    assert lc.h == pytest.approx(h) and set(lc.obs) == {"altitude", "xy", "attitude"}
    Mono = lc.monodromy()
    rng = np.random.default_rng(4)
    X0 = rng.normal(size=12) * np.array([0.2, 0.2, 0.1, 0.1, 0.1, 0.1, 0.05, 0.05, 0.05, 0.1, 0.1, 0.1])
    obs = reference_observers(shipped_cfg)
    sim = simulate_linear_cascade(shipped_cfg, X0, 6, h, mode, observers=obs,
                                  latency=shipped_cfg.sim.mocap_latency + extra)
    xi = np.zeros(lc.n)
    xi[:12] = X0
    for k in range(6):
        xi = Mono @ xi
        np.testing.assert_allclose(xi[:12], sim[k], atol=1e-9, rtol=0)
    # and the observers' own states (at the measurement time) agree too
    for n, ob in obs.items():
        a, b = lc.obs[n].xd
        hover = np.zeros(ob.d.ns)
        if n == "altitude":
            hover[0] = HOVER_Z
        np.testing.assert_allclose(xi[a:b], ob.xd - hover, atol=1e-9, rtol=0)
    # the output-feedback loop differs from the state-feedback one (the observers matter)
    sf = simulate_linear_cascade(shipped_cfg, X0, 6, h, mode)
    assert np.abs(sf[-1] - sim[-1]).max() > 1e-3


# ---- verdicts of the analysis, confirmed in SIL flights --------------------------------------



def variant(root, path, **changes):
    """A config read from ``path`` with some controller keys or [sim] keys replaced, and its
    observers removed: the analysis is of the state-feedback cascade (the filtered-difference
    velocity and the configured delay), so the SIL flight that confirms it flies that stack."""
    d = tomllib.loads((root / path).read_text())
    for c in d["controllers"].values():
        c.pop("observer", None)
    for key, value in changes.items():
        table, name = key.split("__")
        if table == "sim":
            d.setdefault("sim", {})[name] = value
        else:
            d["controllers"][table][name] = value
    return parse(d)


CASES = {
    "shipped": ("config.toml", {}),
    "paper_table4": ("configs/paper_table4.toml", {}),
    # detuned 1: the shipped cascade with the paper's near-dead-beat altitude weight
    "altitude_R_1e-5": ("config.toml", {"altitude__R": [1e-5]}),
    # detuned 2: the shipped cascade with Table 4's x-y and attitude weights, references held
    "table4_xy_attitude_held": ("config.toml", {"xy__R": [75.0, 50.0], "attitude__R": [200.0, 500.0, 250.0],
                                                "sim__attitude_reference": "held"}),
    # detuned 3 (stable): the shipped tuning with held attitude references
    "shipped_held": ("config.toml", {"sim__attitude_reference": "held"}),
}


@pytest.mark.parametrize("case", list(CASES))
@pytest.mark.slow
def test_analysis_verdict_is_confirmed_by_a_sil_flight(root, case, tmp_path):
    path, changes = CASES[case]
    cfg = variant(root, path, **changes)
    # The analysis models the QPs' bounds, not the motors' PWM range [0, 1]: its verdict is
    # confirmed in a SIL flight without PWM saturation (the limits: tests/test_sim_ground.py).
    from firmware_sim.harness import World
    stable = analyse(cfg, margins=False).stable
    log = run_flight(cfg, "helix", "mpc", laws=c_laws(cfg, tmp_path), seed=1, duration=30.0,
                     world=World(pwm_max=float("inf")))
    c = log.columns
    err = np.sqrt((c["x"] - c["x_ref"]) ** 2 + (c["y"] - c["y_ref"]) ** 2 + (c["z"] - c["z_ref"]) ** 2)
    late = err[len(err) // 2:]  # the second half of the flight: settled, or not
    # Stable: tracking within 0.15 m. Unstable: the linear loop diverges; the bounds of the QP
    # or clipping may hold it in a limit cycle, whose RMS over the late half is tens of times
    # a stable flight's (a few mm)
    if stable:
        assert np.all(np.isfinite(err)) and late.max() < 0.15, f"{case}: predicted stable, flew {late.max():.3g} m off"
    else:
        rms = float(np.sqrt(np.mean(late ** 2))) if np.all(np.isfinite(late)) else np.inf
        assert rms > 0.05, f"{case}: predicted unstable, flew at {rms:.3g} m RMS"
    expected = {"shipped": True, "paper_table4": False, "altitude_R_1e-5": False,
                "table4_xy_attitude_held": False, "shipped_held": True}[case]
    assert stable == expected


def _late_error(log):
    c = log.columns
    err = np.sqrt((c["x"] - c["x_ref"]) ** 2 + (c["y"] - c["y_ref"]) ** 2 + (c["z"] - c["z_ref"]) ** 2)
    return err[len(err) // 2:]


@pytest.mark.slow
def test_output_feedback_margin_is_confirmed_by_sil_flights(root, tmp_path):
    """The shipped stack with its observers: stable as analysed, and its computed margin on an
    extra unknown latency of the motion-capture frames brackets what the SIL flies. The
    observers keep their configured (nominal) delay, as the analysis has them (the stack's
    latency learning, sim.estimate_latency, is off here: tests/test_latency.py flies it);
    only the plant's frames are later."""
    import firmware_sim.harness as harness
    from firmware_sim.run import make_controller
    from firmware_sim.scenarios import scenario
    unclipped = harness.World(pwm_max=float("inf"))
    cfg = parse(tomllib.loads((root / "config.toml").read_text()))
    cfg = dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, deadline_policy="count",
                                                           estimate_latency=False))
    rep = analyse(cfg)
    assert rep.stable and rep.observers == ["altitude", "xy", "attitude"]
    assert "output feedback (observers: altitude, xy, attitude)" in format_report(rep)
    margin = rep.latency_margin
    assert 0.03 < margin <= min(rep.loops["altitude"]["delay_margin"], rep.loops["xy"]["delay_margin"])
    laws = c_laws(cfg, tmp_path)
    for factor, stable in ((0.0, True), (0.8, True), (1.2, False)):
        extra = factor * margin
        assert (ObservedCascade(cfg, extra_latency={"all": extra}).rho() < 1) == stable
        pcfg = dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, mocap_latency=cfg.sim.mocap_latency + extra))
        sc = scenario("helix", cfg.sim, 30.0)
        log = harness.fly(pcfg, sc, make_controller(cfg, "mpc", sc, laws), world=unclipped, seed=1)
        late = _late_error(log)
        if stable:
            assert np.all(np.isfinite(late)) and late.max() < 0.15, \
                f"+{extra * 1e3:.0f} ms: flew {late.max():.3g} m off"
        else:
            # a growing oscillation, which the tilt and torque limits hold in a limit cycle:
            # its RMS over the late half is tens of times a stable flight's (a few mm)
            rms = float(np.sqrt(np.mean(late ** 2))) if np.all(np.isfinite(late)) else np.inf
            assert rms > 0.05, f"+{extra * 1e3:.0f} ms: predicted unstable, flew at {rms:.3g} m RMS"
