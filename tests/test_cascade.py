"""The lifted model of the multi-rate cascade against an independent step-by-step simulation
of the same linear multi-rate loop, and its verdicts against SIL flights."""

from __future__ import annotations

import tomllib

import numpy as np
import pytest
import scipy.linalg

from firmware_sim.run import run_flight
from mpcgen.cascade import LiftedCascade, analyse, plant_model
from mpcgen.config import parse
from mpcgen.laws import all_law_data, explicit_move, explicit_plan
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


def simulate_linear_cascade(cfg, X0, periods, h, mode, delays=None):
    """Step-by-step simulation with the Python reference laws in absolute coordinates: the
    linearised plant (deviation from a hover at z = 1 m), each loop at its own rate."""
    delays = delays or {}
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
    for step in range(n_steps):
        for s in (alt, xy, att):
            if dl[s.name] and (step - dl[s.name]) % r[s.name] == 0 and s.name in pending:
                plan, plan_step = apply(pending.pop(s.name), U, plan, plan_step)
            if step % r[s.name]:
                continue
            X = xi[:12]
            pad = lambda v, s=s: np.concatenate([v, np.zeros(s.nd)])
            if s is alt:
                u = explicit_move(datas[s.name], pad([HOVER_Z + X[2], X[5]]), np.full(s.N, HOVER_Z), s.u_ref)
                res = ("alt", u, step)
            elif s is xy:
                res = ("xy", explicit_plan(datas[s.name], pad([X[0], X[3], X[1], X[4]]), np.zeros(s.N * 2), s.u_ref)
                       .reshape(s.N, s.nu), step)
            else:
                W = np.zeros((s.N, 3))
                for i in range(s.N):
                    m = 0
                    if mode == "planned":
                        m = min((step - plan_step + (i + 1) * r[att.name]) // r[xy.name], xy.N - 1)
                    W[i, 1], W[i, 0] = plan[m, 0], plan[m, 1]  # theta_d -> theta, phi_d -> phi
                u = explicit_move(datas[s.name], pad([X[6], X[9], X[7], X[10], X[8], X[11]]), W.ravel(), s.u_ref)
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
def test_analysis_verdict_is_confirmed_by_a_sil_flight(root, case, tmp_path, monkeypatch):
    path, changes = CASES[case]
    cfg = variant(root, path, **changes)
    # The analysis models the QPs' bounds, not the motors' PWM range [0, 1]: its verdict is
    # confirmed in a SIL flight without PWM saturation (the limits: tests/test_sim_ground.py).
    import firmware_sim.harness as harness
    monkeypatch.setattr(harness, "PWM_MAX", float("inf"))
    stable = analyse(cfg, margins=False).stable
    log = run_flight(cfg, "helix", "mpc", laws=c_laws(cfg, tmp_path), seed=1, duration=30.0)
    c = log.columns
    err = np.sqrt((c["x"] - c["x_ref"]) ** 2 + (c["y"] - c["y_ref"]) ** 2 + (c["z"] - c["z_ref"]) ** 2)
    late = err[len(err) // 2:]  # the second half of the flight: settled, or not
    # Stable: tracking within 0.15 m. Unstable: the linear loop diverges; the bounds of the QP
    # or clipping may hold it in a limit cycle, but never within 0.3 m of the reference.
    if stable:
        assert np.all(np.isfinite(err)) and late.max() < 0.15, f"{case}: predicted stable, flew {late.max():.3g} m off"
    else:
        assert not np.all(np.isfinite(late)) or late.max() > 0.3, \
            f"{case}: predicted unstable, flew within {late.max():.3g} m"
    expected = {"shipped": True, "paper_table4": False, "altitude_R_1e-5": False,
                "table4_xy_attitude_held": False, "shipped_held": True}[case]
    assert stable == expected
