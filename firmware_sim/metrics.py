"""Flight metrics: RMSE (69) per axis and in 3-D, PWM fluctuation, solve-time statistics."""

from __future__ import annotations

import numpy as np

from firmware_sim.harness import FlightLog


def rmse(ref, actual) -> float:
    """RMSE (69): sqrt(mean((y_d - y)^2)) over the samples."""
    e = np.asarray(ref, float) - np.asarray(actual, float)
    return float(np.sqrt(np.mean(e * e)))


def rmse_xyz(ref: np.ndarray, actual: np.ndarray) -> dict:
    """Per-axis RMSE and "xyz", the RMS of the 3-D error norm, for (n, 3) arrays."""
    e = np.asarray(ref, float) - np.asarray(actual, float)
    out = {a: float(np.sqrt(np.mean(e[:, i] ** 2))) for i, a in enumerate("xyz")}
    out["xyz"] = float(np.sqrt(np.mean(np.sum(e * e, axis=1))))
    return out


def pwm_fluctuation(pwm: np.ndarray) -> list[float]:
    """RMS change of each motor's PWM per 5 ms sample, for an (n, 4) array."""
    d = np.diff(np.asarray(pwm, float), axis=0)
    return [float(np.sqrt(np.mean(d[:, i] ** 2))) if len(d) else 0.0 for i in range(d.shape[1])]


def solve_stats(ns) -> dict:
    """median / p99 / max of solve times given in ns, in µs."""
    us = np.asarray(ns, float) / 1e3
    if us.size == 0:
        return {"median": 0.0, "p99": 0.0, "max": 0.0}
    return {"median": float(np.median(us)), "p99": float(np.percentile(us, 99)),
            "max": float(us.max())}


def host_timing(log: FlightLog, scale: float = 1.0) -> dict:
    """What a flight's host took (timing.json, not summary.json: it depends on the host's
    speed and load): the solves' host times, their target estimate under ``[target].timing =
    "host"`` (times ``scale``), and the simulated seconds per wall second."""
    timed = [lp for lp in log.loops.values() if len(lp["solve_ns"]) and lp["budget_us"] is not None]
    all_ns = np.concatenate([lp["solve_ns"] for lp in timed]) if timed else np.zeros(0)
    return {"solve_us": solve_stats(all_ns), "host_target_solve_us_p99": solve_stats(all_ns)["p99"] * scale,
            "realtime_factor": float(log.sim_s / log.wall_s) if log.wall_s > 0 else float("inf"),
            "loops": {n: solve_stats(lp["solve_ns"]) for n, lp in log.loops.items()}}


def summarize(log: FlightLog, scale: float = 1.0) -> dict:
    """The summary.json entry of one flight: what the config and the seed decide (the same on
    every host; host timing is :func:`host_timing`'s). Solve times are the target's
    (``[target].timing``)."""
    C = log.columns
    ref = np.column_stack([C["x_ref"], C["y_ref"], C["z_ref"]])
    pos = np.column_stack([C["x"], C["y"], C["z"]])
    finite = bool(np.all(np.isfinite(pos)))
    r = rmse_xyz(ref, pos) if finite else {k: float("inf") for k in ("x", "y", "z", "xyz")}
    timed = [lp for lp in log.loops.values() if len(lp["solve_ns"]) and lp["budget_us"] is not None]
    pwm = np.column_stack([C[f"pwm{i}"] for i in range(1, 5)])
    loops = {}
    for name, lp in log.loops.items():
        loops[name] = {
            "period_s": lp["period_s"], "budget_us": lp["budget_us"], "solves": lp["solves"],
            "timed": len(lp["solve_ns"]),
            "deadline_misses": lp["deadline_misses"], "dropped": lp["dropped"],
            "statuses": {str(k): v for k, v in lp["statuses"].items()},
            "target_solve_us": solve_stats(np.asarray(lp.get("target_us", ()), float) * 1e3),
        }
    return {
        "rmse": r,
        "samples": log.samples,
        "deadline_misses": deadline_misses(log),
        "target_solve_us": solve_stats(np.concatenate(
            [np.asarray(lp.get("target_us", ()), float) for lp in timed]) * 1e3
            if timed else np.zeros(0)),
        "pwm_fluctuation": pwm_fluctuation(pwm),
        "finite": finite,
        "crashed": log.crashed,
        "crash_t": log.crashed_t,
        "impact_speed": log.impact_speed,
        "max_abs_error_m": float(np.max(np.abs(ref - pos))) if finite else float("inf"),
        "battery_v": [float(C["vbat"][0]), float(C["vbat"][-1])],
        "loops": loops,
    }


def deviation(log: FlightLog) -> np.ndarray:
    """The 3-D distance between the position and the reference at every sample."""
    C = log.columns
    err = np.column_stack([C[a] - C[f"{a}_ref"] for a in "xyz"])
    return np.sqrt(np.sum(err * err, axis=1))


def pwm(log: FlightLog) -> np.ndarray:
    """The four motors' PWM at every sample, (n, 4)."""
    return np.column_stack([log.columns[f"pwm{i}"] for i in range(1, 5)])


def at_clip(pwm: np.ndarray, clip: float) -> np.ndarray:
    """Where a PWM is at its clip (within 1e-9)."""
    return pwm >= clip - 1e-9


def deadline_misses(log: FlightLog) -> int:
    """The deadline misses of every loop of a flight."""
    return int(sum(lp["deadline_misses"] for lp in log.loops.values()))


# the loops whose status 1 means a tilt or thrust limit binds, by controller
LIMIT_LOOPS = {"mpc": ("altitude", "xy"), "px4": ("px4_pos",), "se3": ("se3",), "se3i": ("se3i",)}
MPC_LOOPS = ("altitude", "xy", "attitude")
GROUND_M = 0.01  # a flight whose vehicle gets this close to the floor counts as crashed


def tilt_deg(log: FlightLog) -> np.ndarray:
    """The vehicle's total tilt (angle of its body z axis from the vertical), deg."""
    C = log.columns
    return np.degrees(np.arccos(np.clip(np.cos(C["phi"]) * np.cos(C["theta"]), -1.0, 1.0)))


def limit_summary(log: FlightLog) -> dict:
    """A flight near the limits, in numbers: ``rmse`` (3-D, m), ``worst_m`` (largest 3-D
    deviation), ``at_limits`` (fraction of the samples with a tilt or thrust limit active in
    the controller: a status 1 in :data:`LIMIT_LOOPS`), ``pwm_clip`` (fraction with a motor's
    PWM at its clip), ``max_tilt_deg``, ``crashed`` (a ground contact, or below
    :data:`GROUND_M`) and ``bounds_held`` (the MPC: no solve with a status outside 0-2, i.e.
    every command within its bounds; None for other controllers)."""
    C = log.columns
    pos = np.column_stack([C["x"], C["y"], C["z"]])
    finite = bool(np.all(np.isfinite(pos)))
    dev = deviation(log)
    loops = LIMIT_LOOPS.get(log.controller, ())
    cols = [np.asarray(C[f"status_{n}"]) == 1 for n in loops if f"status_{n}" in C]
    at = np.any(cols, axis=0) if cols else np.zeros(log.samples, bool)
    held = None
    if log.controller == "mpc":
        held = all(int(k) in (0, 1, 2) for n in MPC_LOOPS if n in log.loops
                   for k in log.loops[n]["statuses"])
    return {
        "rmse": float(np.sqrt(np.mean(dev**2))) if finite else float("inf"),
        "worst_m": float(np.max(dev)) if finite else float("inf"),
        "at_limits": float(np.mean(at)),
        "pwm_clip": float(np.mean(np.any(at_clip(pwm(log), log.pwm_max), axis=1))),
        "max_tilt_deg": float(np.nanmax(tilt_deg(log))),
        "crashed": bool(log.crashed or not finite or np.nanmin(C["z"]) < GROUND_M),
        "bounds_held": held,
    }
