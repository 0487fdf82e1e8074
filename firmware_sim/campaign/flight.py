"""One flight of a campaign: its row (flight, controller, seed, sampled parameters, metrics),
flown against the perturbed plant with the nominal controller, and :class:`CampaignJob`, the
campaign as the executors (:mod:`.executors`) see it."""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass, replace
from typing import Sequence

import numpy as np

from firmware_sim.campaign.laws import compiled, flight_laws
from firmware_sim.campaign.spec import METRIC_COLUMNS, CampaignSpec, flight_scenario, flight_seed, plant_config, sample
from firmware_sim.harness import FlightLog, fly
from firmware_sim.metrics import at_clip, deviation, pwm, summarize
from firmware_sim.run import make_controller as default_make_controller
from firmware_sim.scenarios import LOG_DT


def base_row(spec: CampaignSpec, index: int, controller: str, cfg=None) -> dict:
    """The row of flight ``index`` before it flies: its seed and sampled parameters."""
    row = {"flight": int(index), "controller": controller, "seed": flight_seed(spec.seed, index)}
    row.update(sample(spec, index, cfg))
    row.update({c: None for c in METRIC_COLUMNS})
    return row


def error_status(e: BaseException) -> str:
    """The status of a flight that raised ``e``: ``"error: Type: message"`` (one line)."""
    msg = " ".join(str(e).split())
    msg = f"{type(e).__name__}: {msg}" if msg else type(e).__name__
    return "error: " + (msg if len(msg) <= 300 else msg[:297] + "...")


def error_row(spec: CampaignSpec, index: int, controller: str, e: BaseException) -> dict:
    """The row of a flight that failed with ``e``."""
    row = base_row(spec, index, controller)
    row["status"] = error_status(e)
    return row


def flight_metrics(log: FlightLog, diverge_m: float) -> dict:
    """The metric columns of a flown flight."""
    s = summarize(log)
    dev = deviation(log)
    finite = bool(np.all(np.isfinite(dev)))
    max_dev = float(np.max(dev)) if finite else math.inf
    t = log.columns["t"]
    flying = np.ones(len(t), bool) if log.crashed_t is None else t < log.crashed_t
    p = pwm(log)
    with np.errstate(invalid="ignore"):
        sat = np.any(at_clip(p, log.pwm_max) | (p <= 1e-9), axis=1) & flying
    ok = finite and log.crashed_t is None and max_dev <= diverge_m
    r = s["rmse"]
    return {"status": "ok" if ok else "diverged", "rmse_x": r["x"], "rmse_y": r["y"],
            "rmse_z": r["z"], "rmse_xyz": r["xyz"], "max_dev_m": max_dev,
            "sat_time_s": float(np.count_nonzero(sat) * LOG_DT),
            "crash_t": None if log.crashed_t is None else float(log.crashed_t),
            "deadline_misses": int(s["deadline_misses"])}


def fly_flight(spec: CampaignSpec, index: int, controller: str, make_controller=None
               ) -> tuple[dict, FlightLog | None]:
    """Fly flight ``index`` with ``controller``; returns its row and log (None on error).
    Never raises for a failing flight: the exception becomes the row's status.
    ``make_controller(cfg, name, scenario, laws)`` builds the flight controller (default:
    :func:`firmware_sim.run.make_controller`, the MPC as the generated flight C under
    ``spec.stack = "c"``; a caller's builder gets the laws of ``spec.law``)."""
    custom = make_controller is not None  # a caller's (cfg, name, scenario, laws) builder
    if make_controller is None:
        make_controller = default_make_controller
    t0 = time.perf_counter()
    row = base_row(spec, index, controller)
    log = None
    try:
        cfg = spec.config()
        params = {v.name: row[v.name] for v in spec.vary}
        pcfg = plant_config(spec, cfg, params)
        sc = flight_scenario(spec, cfg, params)
        if controller == "mpc" and spec.stack == "c" and not custom:  # the flight C, nominal model
            ctl = make_controller(cfg, controller, sc, stack="c",
                                  module=compiled(cfg, "c", spec.c_module))
        else:
            laws = flight_laws(cfg, spec.law, spec.c_module) if controller == "mpc" else None
            ctl = make_controller(cfg, controller, sc, laws)  # nominal model
        with warnings.catch_warnings():  # same rows whatever the caller's warning filters
            warnings.simplefilter("ignore", RuntimeWarning)  # overflow in a diverging flight
            log = fly(pcfg, sc, ctl, seed=row["seed"])  # perturbed plant
            row.update(flight_metrics(log, spec.diverge_m))
    except Exception as e:  # a crashing flight is a row, not a lost campaign
        row["status"] = error_status(e)
    row["wall_s"] = time.perf_counter() - t0
    return row, log


def fly_one(spec: CampaignSpec, index: int, controller: str, make_controller=None) -> dict:
    """One flight's row."""
    return fly_flight(spec, index, controller, make_controller)[0]


@dataclass(frozen=True)
class CampaignJob:
    """The campaign's flights for the executors: an item is a ``(flight, controller)`` pair,
    its result the flight's row."""

    spec: CampaignSpec

    def fly(self, item: tuple[int, str]) -> dict:
        """The row of one (flight, controller)."""
        return fly_one(self.spec, *item)

    def error_row(self, item: tuple[int, str], e: BaseException) -> dict:
        """The row of a (flight, controller) whose task failed with ``e`` (its worker died)."""
        return error_row(self.spec, *item, e)

    def task_name(self, item: tuple[int, str]) -> str:
        """A readable name of the item's task."""
        return f"flight-{item[0]}-{item[1]}"

    def prepared(self, items: Sequence[tuple[int, str]]) -> CampaignJob:
        """The job with the config's C laws built in this process (for workers on this
        host), when any of ``items`` flies them; else itself."""
        spec = self.spec
        if (spec.law != "c" and spec.stack != "c") or not any(c == "mpc" for _, c in items):
            return self
        mod = compiled(spec.config(), "c")
        return replace(self, spec=replace(spec, c_module=str(mod.__file__)))
