"""Flying a fault and measuring the flight: :func:`fly_fault` (the MPC stack or a baseline, in
the fault's world), :func:`flight_metrics` (the numbers of the fault table) and
:func:`run_one` (one (fault, seed), never raising)."""

from __future__ import annotations

import math
import traceback

import numpy as np

from firmware_sim.faults.catalogue import SKIPPED, Fault
from firmware_sim.faults.injection import Injection, realize
from firmware_sim.faults.wrappers import SkippingLaw, fault_world, hold_through_skips
from firmware_sim.flight.stack import FlightStack
from firmware_sim.harness import fly
from firmware_sim.metrics import at_clip, deadline_misses, deviation, pwm as pwm_of
from firmware_sim.run import make_controller
from firmware_sim.scenarios import flight_scenario
from mpcgen.config.types import Config

RECOVERY_TOL = 0.1  # m
RECOVERY_HOLD = 2.0  # s, the drone must stay within RECOVERY_TOL at least this long at the end


def reset_laws(laws: dict) -> None:
    """Cold-start every law (fresh C workspace), so each flight is independent."""
    for law in laws.values():
        ctl = getattr(law, "ctl", None)
        if ctl is not None and hasattr(ctl, "init"):
            ctl.init()


def fly_fault(cfg: Config, fault: Fault, laws: dict, *, seed: int, scenario: str = "helix",
              duration: float = 12.0, deadline_policy: str | None = "count",
              pwm_max: float | None = None, controller: str = "mpc", stack: str = "python",
              build_dir=None):
    """Fly ``fault`` once with the MPC stack on ``laws`` (cold-started first; ``stack = "c"``:
    the generated flight C of the fault's config, ``laws`` unused, compiled into ``build_dir``),
    or with the baseline ``controller`` (``laws`` unused), in the fault's world
    (:func:`fault_world`); returns ``(log, injection, stack)``. A baseline's skipped solve holds
    its previous command (it has no plan)."""
    cfg2, inj = realize(cfg, fault, seed, deadline_policy)
    sc = flight_scenario(scenario, cfg2.sim, duration)
    if controller != "mpc":
        stack = make_controller(cfg2, controller, sc)
        if fault.kind == "skip":
            inj.end = inj.onset
            for lp in stack.loops:
                Ts = lp.period * cfg2.sim.physics_dt
                first = math.ceil(inj.onset / Ts - 1e-9)
                hold_through_skips(lp, first, int(fault.value))
                inj.end = max(inj.end, (first + int(fault.value)) * Ts)
    elif stack == "c":
        stack = make_controller(cfg2, "mpc", sc, stack="c", build_dir=build_dir)
        if fault.kind == "skip":
            for name, first in inj.skip_first.items():
                stack.skip_solves(name, first, int(fault.value))
    else:
        reset_laws(laws)
        use = dict(laws)
        if fault.kind == "skip":
            for name, first in inj.skip_first.items():
                spec = cfg2.controllers[name]
                use[name] = SkippingLaw(laws[name], spec.N, spec.nu, first, int(fault.value))
        stack = FlightStack(cfg2, use, sc)
    log = fly(cfg2, sc, stack, world=fault_world(inj, pwm_max), seed=seed)
    return log, inj, stack


def flight_metrics(log, inj: Injection) -> dict:
    """The per-flight numbers of the fault table (see the module doc)."""
    C = log.columns
    t = np.asarray(C["t"])
    e = deviation(log)
    nan = not all(np.all(np.isfinite(np.asarray(v, float))) for v in C.values())
    crash_t = log.crashed_t
    after = t >= inj.onset - 1e-9
    ea = np.where(np.isfinite(e[after]), e[after], np.inf)
    worst = float(np.max(ea)) if ea.size else float("nan")
    out = np.flatnonzero(ea > RECOVERY_TOL)
    t_a = t[after]
    t_last_out = float(t_a[out[-1]]) if out.size else None
    T = float(t[-1])
    recovered = (not nan and crash_t is None and inj.onset <= T - RECOVERY_HOLD  # the fault was flown
                 and (t_last_out is None or t_last_out <= T - RECOVERY_HOLD))
    rec_time = None
    if recovered:
        rec_time = 0.0 if t_last_out is None else max(0.0, t_last_out - inj.end)
    phi, theta = np.asarray(C["phi"]), np.asarray(C["theta"])
    tilt = np.degrees(np.arccos(np.clip(np.cos(phi) * np.cos(theta), -1, 1)))
    pwm = pwm_of(log)
    fin = np.all(np.isfinite(pwm), axis=1)
    clip = log.pwm_max
    flying = (t >= inj.onset - 1e-9) & (t <= (T if crash_t is None else crash_t))
    sat_by_motor = [float(np.mean(at_clip(pwm[flying & fin, i], clip))) if np.any(flying & fin)
                    else 0.0 for i in range(4)]
    statuses = {name: {int(k): int(v) for k, v in lp["statuses"].items()}
                for name, lp in log.loops.items() if lp.get("kind", "control") == "control"}
    observed = {name: {int(k): int(v) for k, v in lp["statuses"].items()}
                for name, lp in log.loops.items() if lp.get("kind") == "observer"}
    solves = sum(sum(s.values()) for s in statuses.values())
    count = lambda pred: sum(v for s in statuses.values() for k, v in s.items() if pred(k))
    tail = t >= T - 1.0
    return {
        "onset_s": round(inj.onset, 4), "end_s": round(inj.end, 4),
        "motor": inj.motor,
        "nan": bool(nan), "crashed": crash_t is not None,
        "crash_t": None if crash_t is None else float(crash_t),
        "worst_dev_m": worst,
        "final_err_m": float(np.mean(e[tail])) if np.all(np.isfinite(e[tail])) else float("inf"),
        "recovered": bool(recovered), "recovery_s": rec_time,
        "max_tilt_deg": float(np.nanmax(tilt)) if np.any(np.isfinite(tilt)) else float("nan"),
        "min_z_m": float(np.nanmin(C["z"])),
        "pwm_max": float(np.max(pwm[fin])) if fin.any() else float("nan"),
        "pwm_saturated_frac": float(np.mean(np.any(at_clip(pwm[fin], clip), axis=1)))
        if fin.any() else float("nan"),
        "pwm_saturated_by_motor": sat_by_motor,  # from the onset to the end (or the crash)
        "solves": int(solves),
        "status_active": int(count(lambda k: k == 1)),
        "status_max_iter": int(count(lambda k: k == 2)),
        "status_rejected": int(count(lambda k: k < 0)),
        "status_skipped": int(count(lambda k: k == SKIPPED)),
        "statuses": statuses,
        "observer_statuses": observed,  # 0 corrected, 1 predicted, 2 gated, -1 bad frame
        "frames_gated": int(sum(v for s in observed.values() for k, v in s.items() if k == 2)),
        "frames_rejected": int(sum(v for s in observed.values() for k, v in s.items() if k < 0)),
        "deadline_misses": deadline_misses(log),
        "mocap_lost": int(inj.lost),
        "wall_s": float(log.wall_s),
    }


def run_one(cfg: Config, fault: Fault, laws: dict, seed: int, **kw) -> dict:
    """Fly one (fault, seed); exceptions are caught and reported, never raised."""
    rec = {"fault": fault.name, "seed": int(seed), "exception": None}
    try:
        log, inj, _ = fly_fault(cfg, fault, laws, seed=seed, **kw)
        rec.update(flight_metrics(log, inj))
    except Exception as e:  # a crash of the software is a result
        rec["exception"] = f"{type(e).__name__}: {e}"
        rec["traceback"] = traceback.format_exc()
        rec.update(nan=False, crashed=False, recovered=False, worst_dev_m=float("nan"))
    return rec
