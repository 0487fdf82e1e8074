"""``mpcgen campaign``: robustness campaigns of SIL flights over uncertain plant parameters.

A campaign flies K flights of one scenario. Flight ``i`` has its own noise seed and its own
sampled plant parameters, both derived from ``(campaign seed, i)`` alone, so the same flight
gets the same numbers whatever the scheduling, the number of workers or the order the flights
finish in. Each selected controller flies every flight (a paired comparison: same parameters,
same seed). **The plant varies; the controllers keep their nominal model**: the flight
controller is built from the config as written, the plant (and the world around it: sensing
latency, wind, sensor noise) from a copy with the sampled values.

Parameters (``--vary NAME=RANGE,...``; unvaried ones stay nominal):

========== ========= ================================================================
name       unit      what it changes
========== ========= ================================================================
mass       kg        ``vehicle.mass`` of the plant
inertia    x nominal all three axes of ``vehicle.inertia``, one common factor
wind       N         peak of the gust (``sim.gust_force``); any wind > 0 turns the gust
                     on for any scenario. The gust blows over ``sim.gust_intervals``
                     (7.005-23 s), so a flight shorter than 7 s sees none
wind_dir   deg       direction of the gust in the x-y plane (``sim.gust_direction_deg``)
latency    s         motion-capture latency (``sim.mocap_latency``, rounded to physics ticks)
noise      x nominal all sensor noise levels (mocap, IMU angles and rates)
battery    soc       state of charge at take-off (``sim.battery_soc0``)
motor_tau  s         rotor time constant (``vehicle.motor_tau``)
drag       x nominal translational and rotational drag
========== ========= ================================================================

RANGE is ``±P%`` (or ``+-P%``: nominal times a factor uniform in [1-P/100, 1+P/100]),
``A..B`` with an optional unit (uniform in [A, B], e.g. ``0..4N``, ``0..0.1s``), ``A%..B%``
(a factor of the nominal) or one value (fixed). Each parameter has its own random stream,
seeded from ``(seed, flight, name)``: adding a parameter does not move the others.

Execution: Dask tasks, one per (flight, controller), or ``--batch B`` consecutive pairs per
task. By default a ``LocalCluster`` of ``--workers`` processes with one thread each;
``--scheduler ADDRESS`` uses an existing cluster instead (its workers need mpcgen installed
and a C compiler); ``--workers 0`` flies in this process without Dask. For a local cluster
this process builds the C laws of the config once, while the workers start, and the workers
load that build (``CampaignSpec.c_module``); a worker without it (an external cluster's)
compiles them once into its own temporary directory. Either way a process keeps its laws for
all its flights (:func:`_laws`); their workspaces are re-initialised before every flight so
that no flight warm-starts from another, and a row does not depend on the batch it was flown
in. Dask's statistical profiler is off and its periodic checks are slowed
(:data:`DASK_QUIET`): with as many workers as cores, their cycles are taken from the
flights. A worker that dies (a crash in C, the OOM killer) is restarted by its nanny and the
task retried up to ``--retries`` times; a batch that still fails is flown again one flight
per task, and a single flight that still fails is recorded as an error row.

Scaling (``--scaling``): instead of a campaign, the wall time of the same work on 1 and on
``--workers`` cores, ``--repeat`` times: a pure-Python loop, the flights in plain processes
without Dask, and the campaign through Dask (:func:`measure_scaling`).

Results (``DIR/flights.csv``): one row per (flight, controller), appended and flushed as each
result arrives. A flight that raises is a row whose status is ``"error: ..."``; one that
leaves the finite range, touches the ground or strays more than ``--diverge-m`` from the
reference is ``"diverged"``; otherwise ``"ok"``. Rerunning with the same DIR skips the
flights it already holds (resume; ``--retry-errors`` flies error rows again);
``DIR/campaign.json`` records the settings and a rerun with other settings is refused.

Reproducibility: the deadline policy defaults to ``"count"`` here (misses are counted, every
command applied on time), so that a flight's trajectory does not depend on how loaded the
host is; ``--deadline-policy late`` folds host timing in (as ``mpcgen sim`` does) at the
price of exactly reproducible rows. ``deadline_misses`` and ``wall_s`` are host timing
either way (:data:`TIMING_COLUMNS`).

Report (``DIR/report.md``, ``DIR/summary.json``, ``DIR/hist.png``,
``DIR/rmse_vs_params.png``): success rate, RMSE percentiles, the worst flights with the
command that replays each alone (``--only I``: flies flight I in this process and writes its
row to ``replay.csv``, its time series and a plot).
"""

from __future__ import annotations

import argparse
import atexit
import contextlib
import csv
import dataclasses
import hashlib
import json
import math
import os
import re
import shlex
import shutil
import sys
import tempfile
import threading
import time
import tomllib
import warnings
import zlib
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable, Iterable, Sequence

import numpy as np

from mpcgen.cli import count_arg, seed_arg
from mpcgen.config import Config, ConfigError, parse, read_config_bytes
from mpcgen.limits import MAX_SIM_DURATION
from mpcgen.progress import bar

from . import harness
from .harness import POLICIES, FlightLog, fly
from .metrics import summarize
from .scenarios import LOG_DT, NAMES as SCENARIOS, scenario as make_scenario

CONTROLLER_CHOICES = {
    "mpc": ("mpc",), "piv": ("piv",), "piv_stock": ("piv_stock",), "se3": ("se3",),
    "both": ("mpc", "piv_stock"),  # the MPC and the PIV baseline that flies (piv_stock)
    "all": ("mpc", "piv", "piv_stock", "se3"),
}
METRIC_COLUMNS = ("status", "rmse_x", "rmse_y", "rmse_z", "rmse_xyz", "max_dev_m",
                  "sat_time_s", "crash_t", "deadline_misses", "wall_s")
TIMING_COLUMNS = ("deadline_misses", "wall_s")  # host timing: not reproducible
INT_COLUMNS = ("flight", "seed", "deadline_misses")
STR_COLUMNS = ("controller", "status")
RESULTS = "flights.csv"
META = "campaign.json"
PERCENTILES = (50, 90, 95, 99)


class CampaignError(ValueError):
    """Invalid campaign settings (the command line prints it and exits 2)."""


# -- parameters ----------------------------------------------------------------------------
@dataclass(frozen=True)
class Param:
    """A plant or world parameter a campaign can vary."""

    name: str
    unit: str
    doc: str
    nominal: Callable[[Config, str], float]  # (config, scenario name) -> nominal value
    apply: Callable[[Config, float], Config]  # plant config with the value
    minimum: float = 0.0
    strict: bool = True  # value must be > minimum (else >=)
    maximum: float = math.inf


def _veh(cfg: Config, **kw) -> Config:
    return replace(cfg, vehicle=replace(cfg.vehicle, **kw))


def _sim(cfg: Config, **kw) -> Config:
    return replace(cfg, sim=replace(cfg.sim, **kw))


def _scaled(t, f: float) -> tuple:
    return tuple(float(e) * f for e in t)


PARAMS: dict[str, Param] = {p.name: p for p in (
    Param("mass", "kg", "vehicle.mass", lambda c, s: c.vehicle.mass,
          lambda c, v: _veh(c, mass=v)),
    Param("inertia", "x", "vehicle.inertia (all axes)", lambda c, s: 1.0,
          lambda c, v: _veh(c, inertia=_scaled(c.vehicle.inertia, v))),
    Param("wind", "N", "peak gust force (sim.gust_force)",
          lambda c, s: c.sim.gust_force if s == "wind" else 0.0,
          lambda c, v: _sim(c, gust_force=v), strict=False),
    Param("wind_dir", "deg", "gust direction (sim.gust_direction_deg)",
          lambda c, s: c.sim.gust_direction_deg,
          lambda c, v: _sim(c, gust_direction_deg=v), minimum=-math.inf),
    Param("latency", "s", "motion-capture latency (sim.mocap_latency)",
          lambda c, s: c.sim.mocap_latency, lambda c, v: _sim(c, mocap_latency=v), strict=False),
    Param("noise", "x", "sensor noise levels", lambda c, s: 1.0,
          lambda c, v: _sim(c, mocap_noise=c.sim.mocap_noise * v,
                            imu_angle_noise=c.sim.imu_angle_noise * v,
                            imu_rate_noise=c.sim.imu_rate_noise * v), strict=False),
    Param("battery", "soc", "state of charge at take-off (sim.battery_soc0)",
          lambda c, s: c.sim.battery_soc0, lambda c, v: _sim(c, battery_soc0=v), maximum=1.0),
    Param("motor_tau", "s", "rotor time constant (vehicle.motor_tau)",
          lambda c, s: c.vehicle.motor_tau, lambda c, v: _veh(c, motor_tau=v)),
    Param("drag", "x", "translational and rotational drag",
          lambda c, s: 1.0,
          lambda c, v: _veh(c, drag_linear=_scaled(c.vehicle.drag_linear, v),
                            drag_angular=_scaled(c.vehicle.drag_angular, v)), strict=False),
)}

_NUM = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_REL = re.compile(rf"(?:±|\+-|\+/-)\s*({_NUM})\s*%")
_RANGE = re.compile(rf"({_NUM})\s*(%?)\s*([A-Za-z]*)\s*\.\.\s*({_NUM})\s*(%?)\s*([A-Za-z]*)")
_ONE = re.compile(rf"({_NUM})\s*(%?)\s*([A-Za-z]*)")


def _num(v: float) -> str:
    """Shortest text that reads back as ``v``."""
    s = repr(float(v))
    return s[:-2] if s.endswith(".0") else s


@dataclass(frozen=True)
class Variation:
    """One varied parameter: uniform in [lo, hi], a factor of the nominal when ``relative``."""

    name: str
    lo: float
    hi: float
    relative: bool

    @property
    def param(self) -> Param:
        return PARAMS[self.name]

    def text(self) -> str:
        """Canonical ``NAME=RANGE`` (parses back to the same variation)."""
        p = self.param
        if self.relative:
            if math.isclose(self.lo + self.hi, 2.0) and self.hi >= 1.0:
                return f"{self.name}=±{_num(round((self.hi - 1) * 100, 12))}%"
            a, b = (_num(round(x * 100, 12)) for x in (self.lo, self.hi))
            return f"{self.name}={a}%..{b}%"
        unit = "" if p.unit in ("x", "soc") else p.unit
        if self.lo == self.hi:
            return f"{self.name}={_num(self.lo)}{unit}"
        return f"{self.name}={_num(self.lo)}..{_num(self.hi)}{unit}"

    def value(self, nominal: float, u: float) -> float:
        v = self.lo + (self.hi - self.lo) * u
        return nominal * v if self.relative else v


def parse_vary(texts: str | Iterable[str] | None) -> tuple[Variation, ...]:
    """``"mass=±20%,inertia=±30%,wind=0..4N"`` (one string or several) -> variations."""
    if texts is None:
        return ()
    if isinstance(texts, str):
        texts = [texts]
    out: list[Variation] = []
    for text in texts:
        for item in (s.strip() for s in text.split(",")):
            if not item:
                continue
            name, eq, rng = (s.strip() for s in item.partition("="))
            if not eq or not rng:
                raise CampaignError(f"--vary: {item!r}: expected NAME=RANGE, e.g. mass=±20%")
            if name not in PARAMS:
                raise CampaignError(f"--vary: unknown parameter {name!r}, expected one of "
                                    f"{', '.join(PARAMS)}")
            if any(v.name == name for v in out):
                raise CampaignError(f"--vary: {name} is given twice")
            unit = PARAMS[name].unit

            def unit_ok(u: str) -> None:
                if u and u != unit:
                    raise CampaignError(f"--vary: {item!r}: unit {u!r}, expected {unit!r} or none")

            if m := _REL.fullmatch(rng):
                p = float(m.group(1))
                if not 0 <= p:
                    raise CampaignError(f"--vary: {item!r}: a percentage >= 0")
                out.append(Variation(name, 1 - p / 100, 1 + p / 100, True))
            elif m := _RANGE.fullmatch(rng):
                a, pa, ua, b, pb, ub = m.groups()
                if bool(pa) != bool(pb):
                    raise CampaignError(f"--vary: {item!r}: both ends in % or neither")
                unit_ok(ua)
                unit_ok(ub)
                lo, hi = float(a), float(b)
                if hi < lo:
                    raise CampaignError(f"--vary: {item!r}: the range's low end is above its high end")
                out.append(Variation(name, lo / 100 if pa else lo, hi / 100 if pa else hi,
                                     bool(pa)))
            elif m := _ONE.fullmatch(rng):
                a, pa, ua = m.groups()
                unit_ok(ua)
                v = float(a) / 100 if pa else float(a)
                out.append(Variation(name, v, v, bool(pa)))
            else:
                raise CampaignError(f"--vary: {item!r}: expected ±P%, A..B[unit], A%..B% or a value")
    return tuple(out)


def vary_text(vary: Sequence[Variation]) -> str:
    return ",".join(v.text() for v in vary)


# -- the campaign ---------------------------------------------------------------------------
@dataclass(frozen=True)
class CampaignSpec:
    """Everything that decides the flights' rows (and is sent to the workers).

    The config travels as its TOML text, so a remote worker needs no copy of the file.
    ``faults`` (flight index -> ``"raise"``, ``"exit"`` or ``"exit-once"``, optionally
    ``":CONTROLLER"`` for one controller only) is a test hook: the flight raises, or kills its
    worker process (always, or on its first attempt only, marked by a file in ``fault_dir``).
    """

    config_text: str
    config_name: str = "config"
    config_arg: str = "config.toml"  # the path as given, for replay commands
    scenario: str = "helix"
    vary: tuple[Variation, ...] = ()
    seed: int = 0
    duration: float | None = None
    law: str = "c"
    deadline_policy: str = "count"
    diverge_m: float = 1.0
    faults: tuple[tuple[int, str], ...] = ()
    fault_dir: str | None = None
    # the config's C module as built by the parent process, for workers on this host (not
    # part of the identity: it decides where the laws are loaded from, not what they compute)
    c_module: str | None = None

    @property
    def sha256(self) -> str:
        return hashlib.sha256(self.config_text.encode()).hexdigest()

    def config(self) -> Config:
        return _config(self.config_text, self.config_name)

    def identity(self) -> dict:
        """The settings a resumed campaign must share (``campaign.json``)."""
        return {"config_sha256": self.sha256, "config_name": self.config_name,
                "scenario": self.scenario, "vary": vary_text(self.vary), "seed": self.seed,
                "duration": self.duration, "law": self.law,
                "deadline_policy": self.deadline_policy, "diverge_m": self.diverge_m}

    @property
    def columns(self) -> list[str]:
        return ["flight", "controller", "seed", *(v.name for v in self.vary), *METRIC_COLUMNS]


def make_spec(config: str | Path, *, scenario: str = "helix", vary=None, seed: int | None = None,
              duration: float | None = None, law: str = "c", deadline_policy: str = "count",
              diverge_m: float = 1.0, faults: dict | None = None,
              fault_dir: str | Path | None = None) -> CampaignSpec:
    """A validated :class:`CampaignSpec` for the config file ``config``."""
    p = Path(config)
    try:
        text = read_config_bytes(p).decode("utf-8")  # bytes as load() hashes them
    except UnicodeDecodeError as e:
        raise ConfigError(str(p), str(e), "valid TOML") from None
    name = re.sub(r"\W", "_", p.stem) or "config"
    cfg = _config(text, name)
    if cfg.vehicle is None:
        raise CampaignError("vehicle: the simulation needs a [vehicle] table")
    if scenario not in SCENARIOS:
        raise CampaignError(f"--scenario: {scenario!r}, expected one of {SCENARIOS}")
    if law not in ("c", "python"):
        raise CampaignError(f'--law: {law!r}, expected "c" or "python"')
    if deadline_policy not in POLICIES:
        raise CampaignError(f"--deadline-policy: {deadline_policy!r}, expected one of {POLICIES}")
    shortest = 4 * max(s.Ts for s in cfg.controllers.values())  # 4 samples of the slowest loop
    if duration is not None and not shortest <= duration <= MAX_SIM_DURATION:
        raise CampaignError(f"--duration: {duration}, expected a time in [{shortest:g}, "
                            f"{MAX_SIM_DURATION:g}] s (at least 4 samples of the slowest loop)")
    if seed is not None and seed < 0:
        raise CampaignError(f"--seed: {seed}, expected an integer seed >= 0")
    if not diverge_m > 0:
        raise CampaignError(f"--diverge-m: {diverge_m}, expected a distance > 0 m")
    if not (isinstance(vary, tuple) and all(isinstance(v, Variation) for v in vary)):
        vary = parse_vary(vary)
    for v in vary:
        p_ = v.param
        nom = p_.nominal(cfg, scenario)
        if v.relative and nom == 0:
            raise CampaignError(f"--vary: {v.name} is 0 nominally here: give a range A..B")
        for end in (v.value(nom, 0.0), v.value(nom, 1.0)):
            low_ok = end > p_.minimum if p_.strict else end >= p_.minimum
            if not (low_ok and end <= p_.maximum and math.isfinite(end)):
                rel = ">" if p_.strict else ">="
                raise CampaignError(f"--vary: {v.text()}: {v.name} would be {end:g} {p_.unit}, "
                                    f"expected {rel} {p_.minimum:g}"
                                    + (f" and <= {p_.maximum:g}" if p_.maximum < math.inf else ""))
    return CampaignSpec(
        config_text=text, config_name=name, config_arg=str(config), scenario=scenario,
        vary=tuple(vary), seed=int(cfg.sim.seed if seed is None else seed),
        duration=None if duration is None else float(duration), law=law,
        deadline_policy=deadline_policy, diverge_m=float(diverge_m),
        faults=tuple(sorted((int(k), str(m)) for k, m in (faults or {}).items())),
        fault_dir=None if fault_dir is None else str(fault_dir))


def flight_seed(seed: int, index: int) -> int:
    """The noise seed of flight ``index`` (shared by all controllers of that flight)."""
    return int(np.random.SeedSequence([seed, index]).generate_state(1, np.uint32)[0])


def sample(spec: CampaignSpec, index: int, cfg: Config | None = None) -> dict[str, float]:
    """The sampled parameters of flight ``index`` (depends on (seed, index, name) only)."""
    cfg = spec.config() if cfg is None else cfg
    out = {}
    for v in spec.vary:
        ss = np.random.SeedSequence([spec.seed, index, zlib.crc32(v.name.encode())])
        u = float(np.random.default_rng(ss).random())
        out[v.name] = v.value(v.param.nominal(cfg, spec.scenario), u)
    return out


def plant_config(spec: CampaignSpec, cfg: Config, params: dict[str, float]) -> Config:
    """The config the plant (and world) of a flight is built from; the controller keeps
    ``cfg``. The deadline policy (a harness setting) is the campaign's."""
    pcfg = _sim(cfg, deadline_policy=spec.deadline_policy)
    for name, value in params.items():
        pcfg = PARAMS[name].apply(pcfg, value)
    return pcfg


def flight_scenario(spec: CampaignSpec, cfg: Config, params: dict[str, float]):
    sc = make_scenario(spec.scenario, cfg.sim, spec.duration)
    if params.get("wind", 0.0) > 0 and not sc.wind:
        sc = dataclasses.replace(sc, wind=True)
    return sc


# -- per-process caches --------------------------------------------------------------------
_CONFIGS: dict[str, Config] = {}
_COMPILED: dict[tuple[str, str], object] = {}  # (config sha, law) -> cffi module / law data
_LOCK = threading.Lock()
_LOCAL = threading.local()  # per thread: the laws (C workspaces are not shared by threads)
_BUILD_ROOT: list[Path] = []


def _config(text: str, name: str) -> Config:
    key = hashlib.sha256(text.encode()).hexdigest() + name
    cfg = _CONFIGS.get(key)
    if cfg is None:
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as e:
            raise ConfigError(name, str(e), "valid TOML") from None
        except RecursionError:
            raise ConfigError(name, "nesting too deep to read", "valid TOML of a config") from None
        cfg = _CONFIGS[key] = parse(data, name=name, raw=text.encode())
    return cfg


def _build_root() -> Path:
    """This process's temporary build directory (removed at exit)."""
    if not _BUILD_ROOT:
        d = Path(tempfile.mkdtemp(prefix=f"mpcgen-campaign-{os.getpid()}-"))
        atexit.register(shutil.rmtree, d, True)
        _BUILD_ROOT.append(d)
    return _BUILD_ROOT[0]


def _compiled(spec: CampaignSpec, cfg: Config):
    """The config's compiled C module (or Python law data), built once per process."""
    key = (cfg.sha256, spec.law)
    with _LOCK:
        got = _COMPILED.get(key)
        if got is None:
            if spec.law == "c" and spec.c_module and os.path.exists(spec.c_module):
                from mpcgen.build import load_extension
                got = load_extension(Path(spec.c_module))  # built by the parent
            elif spec.law == "c":
                from mpcgen.runtime import compile_config
                got = compile_config(cfg, _build_root() / cfg.sha256[:16])
            else:
                from mpcgen.laws import all_law_data
                got = all_law_data(cfg)
            _COMPILED[key] = got
    return got


def _laws(spec: CampaignSpec, cfg: Config) -> dict:
    """The MPC laws: compiled once per process and config, with workspaces of this thread,
    re-initialised for every flight (no warm start from the previous flight)."""
    got = _compiled(spec, cfg)
    if spec.law == "python":
        from mpcgen.laws import PythonLaw
        return {n: PythonLaw(d) for n, d in got.items()}
    from mpcgen.runtime import laws_of_module
    cache = getattr(_LOCAL, "laws", None)
    if cache is None:
        cache = _LOCAL.laws = {}
    laws = cache.get(cfg.sha256)
    if laws is None:
        laws = cache[cfg.sha256] = laws_of_module(got, cfg)
    for law in laws.values():
        law.ctl.init()
    return laws


# -- one flight ----------------------------------------------------------------------------
def base_row(spec: CampaignSpec, index: int, controller: str, cfg: Config | None = None) -> dict:
    row = {"flight": int(index), "controller": controller, "seed": flight_seed(spec.seed, index)}
    row.update(sample(spec, index, cfg))
    row.update({c: None for c in METRIC_COLUMNS})
    return row


def _error(e: BaseException) -> str:
    msg = " ".join(str(e).split())
    msg = f"{type(e).__name__}: {msg}" if msg else type(e).__name__
    return "error: " + (msg if len(msg) <= 300 else msg[:297] + "...")


def error_row(spec: CampaignSpec, index: int, controller: str, e: BaseException) -> dict:
    row = base_row(spec, index, controller)
    row["status"] = _error(e)
    return row


def _inject(spec: CampaignSpec, index: int, controller: str) -> None:
    mode = dict(spec.faults).get(index)
    if mode is None:
        return
    mode, _, only = mode.partition(":")
    if only and only != controller:
        return
    if mode == "raise":
        raise RuntimeError(f"injected fault in flight {index}")
    if mode == "exit":
        os._exit(70)
    if mode == "exit-once":
        marker = (Path(spec.fault_dir or tempfile.gettempdir())
                  / f"exit-once-{spec.sha256[:8]}-{index}-{controller}")
        if not marker.exists():
            marker.touch()
            os._exit(70)
        return
    raise ValueError(f"unknown fault {mode!r}")


def flight_metrics(log: FlightLog, diverge_m: float) -> dict:
    """The metric columns of a flown flight."""
    s = summarize(log)
    C = log.columns
    err = np.column_stack([C[f"{a}_ref"] - C[a] for a in "xyz"])
    finite = bool(np.all(np.isfinite(err)))
    dev = np.sqrt(np.sum(err * err, axis=1))
    max_dev = float(np.max(dev)) if finite else math.inf
    pwm = np.column_stack([C[f"pwm{i}"] for i in range(1, 5)])
    crash_t = getattr(log, "crashed_t", None)  # ground contact (harness crash detection)
    flying = np.ones(len(C["t"]), bool) if crash_t is None else C["t"] < crash_t
    pwm_max = getattr(harness, "PWM_MAX", 1.0)
    with np.errstate(invalid="ignore"):
        sat = np.any((pwm >= pwm_max - 1e-9) | (pwm <= 1e-9), axis=1) & flying
    ok = finite and crash_t is None and max_dev <= diverge_m
    r = s["rmse"]
    return {"status": "ok" if ok else "diverged", "rmse_x": r["x"], "rmse_y": r["y"],
            "rmse_z": r["z"], "rmse_xyz": r["xyz"], "max_dev_m": max_dev,
            "sat_time_s": float(np.count_nonzero(sat) * LOG_DT),
            "crash_t": None if crash_t is None else float(crash_t),
            "deadline_misses": int(s["deadline_misses"])}


def fly_flight(spec: CampaignSpec, index: int, controller: str) -> tuple[dict, FlightLog | None]:
    """Fly flight ``index`` with ``controller``; returns its row and log (None on error).
    Never raises for a failing flight: the exception becomes the row's status."""
    from .run import make_controller

    t0 = time.perf_counter()
    row = base_row(spec, index, controller)
    log = None
    try:
        _inject(spec, index, controller)
        cfg = spec.config()
        params = {v.name: row[v.name] for v in spec.vary}
        pcfg = plant_config(spec, cfg, params)
        sc = flight_scenario(spec, cfg, params)
        laws = _laws(spec, cfg) if controller == "mpc" else None
        ctl = make_controller(cfg, controller, sc, laws)  # nominal model
        with warnings.catch_warnings():  # same rows whatever the caller's warning filters
            warnings.simplefilter("ignore", RuntimeWarning)  # overflow in a diverging flight
            log = fly(pcfg, sc, ctl, seed=row["seed"])  # perturbed plant
            row.update(flight_metrics(log, spec.diverge_m))
    except Exception as e:  # a crashing flight is a row, not a lost campaign
        row["status"] = _error(e)
    row["wall_s"] = time.perf_counter() - t0
    return row, log


def fly_one(spec: CampaignSpec, index: int, controller: str) -> dict:
    """One flight's row."""
    return fly_flight(spec, index, controller)[0]


def fly_batch(spec: CampaignSpec, items: Sequence[tuple[int, str]]) -> list[dict]:
    """The Dask task: the rows of several (flight, controller) pairs, in order. A flight's row
    does not depend on the batch it is flown in (:func:`_laws` re-initialises the laws)."""
    return [fly_one(spec, i, c) for i, c in items]


def batches(todo: Sequence, size: int) -> list[list]:
    """``todo`` in consecutive batches of ``size`` (the last one shorter)."""
    if size < 1:
        raise CampaignError(f"--batch: {size}, expected a number of flights >= 1")
    return [list(todo[k:k + size]) for k in range(0, len(todo), size)]


# -- the results table ---------------------------------------------------------------------
def _cell(v) -> str:
    if v is None:
        return ""
    if isinstance(v, (bool, np.bool_)):
        return str(bool(v))
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        return repr(float(v))
    return str(v)


def _parse_cell(col: str, s: str):
    if s == "":
        return None
    if col in STR_COLUMNS:
        return s
    if col in INT_COLUMNS:
        return int(s)
    return float(s)


def read_rows(path: Path) -> list[dict]:
    """Rows of a results CSV (typed); a torn last line (an interrupted write) is ignored."""
    path = Path(path)
    if not path.exists():
        return []
    with open(path, newline="", encoding="utf-8") as f:
        text = f.read()
    if not text.endswith("\n"):
        text = text[: text.rfind("\n") + 1]
    lines = list(csv.reader(text.splitlines()))
    if not lines:
        return []
    header, out = lines[0], []
    for n, r in enumerate(lines[1:], start=2):
        if len(r) != len(header):
            continue
        try:
            out.append({c: _parse_cell(c, s) for c, s in zip(header, r)})
        except ValueError:
            bad = next(c for c, s in zip(header, r) if not _parses(c, s))
            raise CampaignError(f"{path}: line {n}: {bad} = {r[header.index(bad)]!r} is not a "
                                "number: the table is damaged (fix or remove that line)") from None
    return out


def _parses(col: str, s: str) -> bool:
    try:
        _parse_cell(col, s)
        return True
    except ValueError:
        return False


class ResultsTable:
    """``DIR/flights.csv``, appended one flushed row at a time."""

    def __init__(self, path: Path, columns: list[str]):
        self.path, self.columns = Path(path), columns
        if self.path.exists():
            with open(self.path, "rb+") as f:  # cut a torn last line left by an interruption
                data = f.read()
                if data and not data.endswith(b"\n"):
                    f.truncate(data.rfind(b"\n") + 1)
            with open(self.path, newline="", encoding="utf-8") as f:
                header = next(csv.reader(f), None)
            if header is None:
                self.path.unlink()
            elif header != columns:
                raise CampaignError(f"{self.path}: its columns {header} are not this campaign's "
                                    f"{columns}; use another --out")
        new = not self.path.exists()
        self.f = open(self.path, "a", newline="", encoding="utf-8")
        self.w = csv.writer(self.f)
        if new:
            self.w.writerow(columns)
            self._flush()

    def _flush(self) -> None:
        self.f.flush()
        os.fsync(self.f.fileno())

    def append(self, row: dict) -> None:
        self.w.writerow([_cell(row.get(c)) for c in self.columns])
        self._flush()

    def close(self) -> None:
        self.f.close()


def latest(rows: Iterable[dict]) -> dict[tuple[int, str], dict]:
    """Rows by (flight, controller); a later row (a retried flight) replaces an earlier one."""
    out = {}
    for r in rows:
        out[(r["flight"], r["controller"])] = r
    return out


def is_error(row: dict) -> bool:
    return str(row.get("status") or "").startswith("error")


# -- progress ------------------------------------------------------------------------------
class CampaignProgress:
    """Flights done / failed and the running worst case (a :func:`mpcgen.progress.bar`)."""

    def __init__(self, total: int, done: int = 0, quiet: bool = False):
        self.total, self.done, self.start_done, self.failed = total, done, done, 0
        self.worst: tuple[float, int, str] | None = None
        self.bar = bar(total, "campaign", unit="flight", quiet=quiet, initial=done)

    def __call__(self, row: dict) -> None:
        """Count one finished flight (a results row)."""
        self.done += 1
        if row.get("status") != "ok":
            self.failed += 1
        r = row.get("rmse_xyz")
        if r is not None and (self.worst is None or r > self.worst[0] or
                              (math.isnan(self.worst[0]) and not math.isnan(r))):
            self.worst = (r, row["flight"], row["controller"])
        worst = "-" if self.worst is None else f"{self.worst[0]:.3f} m (#{self.worst[1]} {self.worst[2]})"
        self.bar.set_postfix_str(f"failed {self.failed}, worst RMSE {worst}", refresh=False)
        self.bar.update(1)
        if self.done >= self.total:
            self.bar.close()


# -- running -------------------------------------------------------------------------------
def _check_meta(spec: CampaignSpec, out: Path) -> None:
    meta = out / META
    ident = spec.identity()
    if meta.exists():
        try:
            old = json.loads(meta.read_text())
            if not isinstance(old, dict):
                raise ValueError("not a JSON object")
        except (ValueError, UnicodeDecodeError) as e:
            raise CampaignError(f"{meta} is damaged ({e}): it is not the settings of a campaign; "
                                "move it away, or use another --out") from None
        old_ident = old.get("identity", {})
        diff = sorted(k for k in set(ident) | set(old_ident) if ident.get(k) != old_ident.get(k))
        if diff:
            shown = ", ".join(f"{k}: {old_ident.get(k)!r} there, {ident.get(k)!r} now" for k in diff)
            raise CampaignError(f"{out} holds a campaign with other settings ({shown}); "
                                "use another --out to start a new one")
    else:
        tmp = meta.with_name(f".{META}.tmp")  # written whole, then renamed: never torn
        tmp.write_text(json.dumps({"identity": ident, "columns": spec.columns,
                                   "config": spec.config_arg}, indent=2) + "\n")
        os.replace(tmp, meta)


def _run_serial(spec, todo, on_row) -> None:
    for i, c in todo:
        on_row(fly_one(spec, i, c))


# Dask's own periodic work, slowed down: on a machine with as many cores as workers, every
# cycle the scheduler, the nannies and the workers' event loops spend is taken from a flight
# (measured: docs/campaigns.md, "Scaling"). The statistical profiler samples the flight's
# thread every 10 ms by default, the event-loop health check ticks every 20 ms, the system
# monitor every 500 ms.
DASK_QUIET = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.tick.interval": "1s",
    "distributed.admin.tick.limit": "30s",
    "distributed.admin.system-monitor.interval": "5s",
    "distributed.admin.system-monitor.disk": False,
    "distributed.worker.memory.monitor-interval": "1s",
}


class _Background:
    """``fn(*args)`` in a thread; :meth:`result` is its value, or None if it raised."""

    def __init__(self, fn, *args):
        self._value = None
        self._thread = threading.Thread(target=self._run, args=(fn, args), daemon=True)
        self._thread.start()

    def _run(self, fn, args) -> None:
        try:
            self._value = fn(*args)
        except Exception:  # the workers build again and report the error
            self._value = None

    def result(self):
        self._thread.join()
        return self._value


SCHEDULER_TIMEOUT_S = 10


def _connect(Client, scheduler: str):
    """A client of the Dask scheduler at ``scheduler``; nothing answering like one within
    SCHEDULER_TIMEOUT_S (a closed port, another server) is a :class:`CampaignError`. The
    client is made in a thread with a deadline: against a server that accepts the connection
    and never answers, distributed's own timeout does not end the handshake."""
    import dask

    got: dict = {}

    def attempt():
        try:
            with dask.config.set({"distributed.comm.timeouts.connect": f"{SCHEDULER_TIMEOUT_S}s"}):
                got["client"] = Client(scheduler, timeout=f"{SCHEDULER_TIMEOUT_S}s")
        except Exception as e:  # reported below, in one line
            got["error"] = e

    t = threading.Thread(target=attempt, name="dask-connect", daemon=True)
    t.start()
    t.join(SCHEDULER_TIMEOUT_S + 2)
    if "client" in got:
        return got["client"]
    why = type(got["error"]).__name__ if "error" in got else "no answer"
    raise CampaignError(f"--scheduler {scheduler}: no Dask scheduler answered within "
                        f"{SCHEDULER_TIMEOUT_S} s ({why})")


def scheduler_address(text: str) -> str:
    """An argparse type: a Dask scheduler address, ``[PROTOCOL://]HOST:PORT``."""
    m = re.fullmatch(r"(?:(?:tcp|tls|ws|wss|ucx)://)?([^\s:/\[\]]+|\[[0-9a-fA-F:]+\]):(\d{1,5})", text)
    if not m or not 0 < int(m.group(2)) < 65536:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a Dask scheduler address, "
                                         "e.g. tcp://scheduler-host:8786")
    return text


def _run_dask(spec, todo, on_row, workers: int, scheduler: str | None, retries: int,
              batch: int = 1) -> None:
    try:
        import dask
        from distributed import Client, LocalCluster, as_completed
    except ImportError as e:  # pragma: no cover - depends on the install
        raise CampaignError(f"the campaign needs Dask ({e}): pip install 'mpcgen[campaign]', "
                            "or fly in this process with --workers 0") from None
    import logging
    import uuid

    cluster = client = None
    settings = {"distributed.scheduler.allowed-failures": int(retries),
                # one task at a time per worker thread: a dying worker takes only its own
                # flight with it, and flights spread evenly
                "distributed.scheduler.worker-saturation": 1.0,
                **DASK_QUIET}
    build = None
    try:
        if not scheduler and spec.law == "c" and any(c == "mpc" for _, c in todo):
            # build the laws once, here, while the workers start
            build = _Background(_compiled, spec, spec.config())
        with dask.config.set(settings):
            if scheduler:
                client = _connect(Client, scheduler)
            else:
                cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                       dashboard_address=None, silence_logs=logging.ERROR)
                client = Client(cluster)
        if build is not None:
            mod = build.result()
            if mod is not None:  # else the workers build (and report) it themselves
                spec = replace(spec, c_module=str(mod.__file__))
        tag = uuid.uuid4().hex[:8]
        futures = {}

        def submit(items: list) -> None:
            (i, c), n = items[0], len(items)
            key = f"flight-{i}-{c}-{tag}" if n == 1 else f"flights-{i}-{c}-x{n}-{tag}"
            f = client.submit(fly_batch, spec, items, key=key, pure=False)
            futures[f] = items
            pending.add(f)

        pending = as_completed()
        for items in batches(todo, batch):
            submit(items)
        for f in pending:
            items = futures.pop(f)
            try:
                rows = f.result()
            except Exception as e:  # the worker died (KilledWorker) or the task was lost
                if len(items) > 1:  # fly them one by one: lose only the one that kills
                    for item in items:
                        submit([item])
                    f.release()
                    continue
                rows = [error_row(spec, *items[0], e)]
            for row in rows:
                on_row(row)
            f.release()
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()


def run_campaign(spec: CampaignSpec, out: str | Path, flights: Iterable[int] | int,
                 controllers: Sequence[str] = ("mpc", "piv_stock"), *, workers: int = 0,
                 scheduler: str | None = None, retries: int = 3, retry_errors: bool = False,
                 quiet: bool = True, batch: int = 1) -> list[dict]:
    """Fly the flights not yet in ``out/flights.csv`` and return the rows of the selection
    (flights x controllers), read back from the table, in flight then controller order.

    ``workers=0`` (and no ``scheduler``) flies in this process, without Dask; otherwise each
    Dask task flies ``batch`` consecutive (flight, controller) pairs (the rows are the same)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    flights = list(range(flights)) if isinstance(flights, int) else list(flights)
    with _exclusive(out):
        _check_meta(spec, out)
        _fly_missing(spec, out, flights, controllers, workers, scheduler, retries,
                     retry_errors, quiet, batch)
    have = latest(read_rows(out / RESULTS))
    return [have[(i, c)] for i in flights for c in controllers if (i, c) in have]


@contextlib.contextmanager
def _exclusive(out: Path):
    """Hold ``out/.lock``: two campaigns appending to one table would interleave rows."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX: no lock
        yield
        return
    with open(out / ".lock", "w") as f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise CampaignError(f"another campaign is running in {out}") from None
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def _fly_missing(spec, out, flights, controllers, workers, scheduler, retries, retry_errors,
                 quiet, batch=1) -> None:
    table = ResultsTable(out / RESULTS, spec.columns)
    t0, started = time.monotonic(), time.strftime("%Y-%m-%d %H:%M:%S")
    todo: list = []
    try:
        have = latest(read_rows(table.path))
        todo = [(i, c) for i in flights for c in controllers
                if (i, c) not in have or (retry_errors and is_error(have[(i, c)]))]
        total = len(flights) * len(controllers)
        progress = CampaignProgress(total, total - len(todo), quiet)

        def on_row(row: dict) -> None:
            table.append(row)
            progress(row)

        if todo:
            if workers == 0 and not scheduler:
                _run_serial(spec, todo, on_row)
            else:
                _run_dask(spec, todo, on_row, workers, scheduler, retries, batch)
    finally:
        table.close()
        if todo:  # the runs that flew something, for the report
            meta = json.loads((out / META).read_text())
            meta.setdefault("runs", []).append({
                "started": started, "elapsed_s": round(time.monotonic() - t0, 2),
                "flights_flown": progress.done - progress.start_done, "of": len(todo),
                "workers": None if scheduler else workers, "scheduler": scheduler})
            (out / META).write_text(json.dumps(meta, indent=2) + "\n")


# -- report --------------------------------------------------------------------------------
def _pct(values: np.ndarray, q: float) -> float:
    """Empirical percentile (no interpolation, so a diverged flight's inf stays inf)."""
    if values.size == 0:
        return float("nan")
    return float(np.percentile(values, q, method="inverted_cdf"))


def stats(rows: Sequence[dict], controllers: Sequence[str]) -> dict:
    """Per controller: counts, success rate and RMSE / deviation percentiles.

    Percentiles are over the flights that flew (ok and diverged; errors excluded), with a
    non-finite flight's RMSE as inf."""
    out = {}
    for c in controllers:
        rs = [r for r in rows if r["controller"] == c]
        flown = [r for r in rs if not is_error(r)]
        ok = sum(r["status"] == "ok" for r in rs)
        e = np.array([r["rmse_xyz"] for r in flown], float)
        e_ok = np.array([r["rmse_xyz"] for r in rs if r["status"] == "ok"], float)
        d = np.array([r["max_dev_m"] for r in flown], float)
        ax = {a: np.array([r[f"rmse_{a}"] for r in flown], float) for a in "xyz"}
        out[c] = {
            "flights": len(rs), "ok": ok, "diverged": sum(r["status"] == "diverged" for r in rs),
            "error": sum(is_error(r) for r in rs),
            "success_rate": ok / len(rs) if rs else float("nan"),
            "rmse_xyz": {f"p{q}": _pct(e, q) for q in PERCENTILES} | {"max": _pct(e, 100)},
            "rmse_xyz_ok": {f"p{q}": _pct(e_ok, q) for q in (50, 95)} | {"max": _pct(e_ok, 100)},
            "rmse_axis_p50": {a: _pct(v, 50) for a, v in ax.items()},
            "max_dev_m": {f"p{q}": _pct(d, q) for q in PERCENTILES} | {"max": _pct(d, 100)},
            "sat_time_s_mean": float(np.mean([r["sat_time_s"] for r in flown])) if flown else float("nan"),
            "deadline_misses": int(sum(r["deadline_misses"] or 0 for r in flown)),
        }
    return out


def _f(v, digits: int = 3) -> str:
    if v is None:
        return "-"
    v = float(v)
    if math.isnan(v):
        return "-"
    if math.isinf(v):
        return "inf"
    return f"{v:.{digits}f}"


def summary_table(st: dict) -> str:
    """The summary table of a campaign (docs/campaigns.md): one column per controller."""
    cs = list(st)
    lines = ["| | " + " | ".join(f"`{c}`" for c in cs) + " |",
             "|---|" + "---:|" * len(cs)]

    def row(label, fn):
        lines.append(f"| {label} | " + " | ".join(fn(st[c]) for c in cs) + " |")

    row("flights", lambda s: str(s["flights"]))
    row("success rate", lambda s: f"{100 * s['success_rate']:.1f} %")
    row("diverged / error", lambda s: f"{s['diverged']} / {s['error']}")
    for q in PERCENTILES:
        row(f"3-D RMSE p{q} [m]", lambda s, q=q: _f(s["rmse_xyz"][f"p{q}"]))
    row("3-D RMSE max [m]", lambda s: _f(s["rmse_xyz"]["max"]))
    row("3-D RMSE of the successful flights p50 / p95 / max [m]",
        lambda s: " / ".join(_f(s["rmse_xyz_ok"][k]) for k in ("p50", "p95", "max")))
    row("worst deviation p95 [m]", lambda s: _f(s["max_dev_m"]["p95"]))
    row("RMSE x / y / z p50 [m]",
        lambda s: " / ".join(_f(s["rmse_axis_p50"][a]) for a in "xyz"))
    row("PWM saturation, mean [s]", lambda s: _f(s["sat_time_s_mean"], 2))
    return "\n".join(lines)


def _spec_args(spec: CampaignSpec, controllers: Sequence[str]) -> list[str]:
    """The options that reproduce ``spec``'s rows for ``controllers``."""
    parts = [spec.config_arg, "--scenario", spec.scenario,
             "--controller", ",".join(controllers), "--seed", str(spec.seed)]
    if spec.vary:
        parts += ["--vary", vary_text(spec.vary)]
    if spec.duration is not None:
        parts += ["--duration", _num(spec.duration)]
    if spec.law != "c":
        parts += ["--law", spec.law]
    if spec.deadline_policy != "count":
        parts += ["--deadline-policy", spec.deadline_policy]
    if spec.diverge_m != 1.0:
        parts += ["--diverge-m", _num(spec.diverge_m)]
    return parts


def _shell(parts: Sequence[str]) -> str:
    return " ".join(shlex.quote(p) for p in parts)


def campaign_command(spec: CampaignSpec, controllers: Sequence[str], flights: int,
                     out: str | Path, workers: int | None = None,
                     scheduler: str | None = None) -> str:
    """The command that runs (or resumes) this campaign."""
    parts = ["mpcgen", "campaign", *_spec_args(spec, controllers), "--flights", str(flights)]
    if scheduler:
        parts += ["--scheduler", scheduler]
    elif workers is not None:
        parts += ["--workers", str(workers)]
    return _shell(parts + ["--out", str(out)])


def replay_command(spec: CampaignSpec, index: int, controller: str, out: str | Path) -> str:
    """The command that flies flight ``index`` alone with ``controller``."""
    return _shell(["mpcgen", "campaign", *_spec_args(spec, [controller]), "--only", str(index),
                   "--out", str(Path(out) / f"replay-{index}")])


def worst_flights(rows: Sequence[dict], controller: str, n: int = 5) -> list[dict]:
    rs = [r for r in rows if r["controller"] == controller]

    def key(r):
        if is_error(r):
            return (0, 0.0)
        v = r["rmse_xyz"]
        v = math.inf if v is None or math.isnan(v) else v
        return (1 if r["status"] == "diverged" else 2, -v)

    return sorted(rs, key=key)[:n]


def plot_campaign(spec: CampaignSpec, rows: Sequence[dict], controllers: Sequence[str],
                  out: Path) -> list[Path]:
    """``hist.png`` (3-D RMSE and worst deviation) and ``rmse_vs_params.png``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import NullFormatter

    out = Path(out)
    paths = []
    flown = [r for r in rows if not is_error(r)]
    fin = [r["rmse_xyz"] for r in flown if r["rmse_xyz"] is not None and np.isfinite(r["rmse_xyz"])
           and r["rmse_xyz"] > 0]
    top = max(fin) if fin else 1.0
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for k, (col, label) in enumerate((("rmse_xyz", "3-D RMSE [m]"),
                                      ("max_dev_m", "worst deviation [m]"))):
        ax = axes[k]
        vals_all = [r[col] for r in flown if r[col] is not None and np.isfinite(r[col]) and r[col] > 0]
        if vals_all:
            lo, hi = min(vals_all), max(vals_all)
            bins = np.geomspace(lo * 0.95, hi * 1.05 if hi > lo else lo * 1.5, 40)
            for c in controllers:
                v = [r[col] for r in flown if r["controller"] == c and r[col] is not None
                     and np.isfinite(r[col]) and r[col] > 0]
                if v:
                    ax.hist(v, bins=bins, alpha=0.55, label=f"{c} ({len(v)})")
            ax.set_xscale("log")
            ax.xaxis.set_minor_formatter(NullFormatter())
            ax.legend(fontsize=8)
        if col == "max_dev_m":
            ax.axvline(spec.diverge_m, color="k", ls=":", lw=1)
        ax.set_xlabel(label)
        ax.set_ylabel("flights")
        ax.grid(True, alpha=0.3)
    fig.suptitle(f"{spec.config().name} {spec.scenario}: {len(flown)} flights")
    fig.tight_layout()
    paths.append(out / "hist.png")
    fig.savefig(paths[-1], dpi=90)
    plt.close(fig)

    if spec.vary:
        n = len(spec.vary)
        ncol = min(3, n)
        nrow = math.ceil(n / ncol)
        fig, axes = plt.subplots(nrow, ncol, figsize=(4.5 * ncol, 3.6 * nrow), squeeze=False)
        clip = top * 1.5
        for k, v in enumerate(spec.vary):
            ax = axes[k // ncol][k % ncol]
            for j, c in enumerate(controllers):
                rs = [r for r in flown if r["controller"] == c]
                okr = [r for r in rs if r["status"] == "ok"]
                bad = [r for r in rs if r["status"] != "ok"]
                color = f"C{j}"
                ax.scatter([r[v.name] for r in okr], [r["rmse_xyz"] for r in okr], s=8,
                           alpha=0.6, color=color, label=c)
                if bad:
                    ys = [min(r["rmse_xyz"], clip) if r["rmse_xyz"] is not None
                          and np.isfinite(r["rmse_xyz"]) else clip for r in bad]
                    ax.scatter([r[v.name] for r in bad], ys, s=24, marker="x", color=color,
                               label=f"{c} diverged")
            ax.set_yscale("log")
            unit = v.param.unit
            ax.set_xlabel(f"{v.name} [{'x nominal' if unit == 'x' else unit}]")
            ax.set_ylabel("3-D RMSE [m]")
            ax.grid(True, alpha=0.3)
            if k == 0:
                ax.legend(fontsize=7)
        for k in range(n, nrow * ncol):
            axes[k // ncol][k % ncol].set_visible(False)
        fig.tight_layout()
        paths.append(out / "rmse_vs_params.png")
        fig.savefig(paths[-1], dpi=90)
        plt.close(fig)
    return paths


def write_report(spec: CampaignSpec, rows: Sequence[dict], controllers: Sequence[str],
                 out: str | Path, command: str | None = None, elapsed_s: float | None = None) -> Path:
    """``report.md``, ``summary.json`` and the plots in ``out``; returns the report's path."""
    out = Path(out)
    st = stats(rows, controllers)
    plots = plot_campaign(spec, rows, controllers, out)
    cfg = spec.config()
    n_flights = len({r["flight"] for r in rows})
    lines = [f"# Robustness campaign: {cfg.name}, {spec.scenario}", ""]
    if command:
        lines += [f"Command: `{command}`", ""]
    dur = spec.duration if spec.duration is not None else make_scenario(spec.scenario, cfg.sim).duration
    lines += [
        f"- config: `{spec.config_arg}` (sha256 {spec.sha256[:12]})",
        f"- scenario: {spec.scenario}, {dur:g} s per flight; campaign seed {spec.seed}; "
        f"{n_flights} flights x {len(controllers)} controller(s)",
        f"- deadline policy: {spec.deadline_policy}; diverged: non-finite, ground contact or "
        f"worst deviation > {spec.diverge_m:g} m",
        "- the plant varies, the controllers keep their nominal model",
    ]
    if elapsed_s is not None:
        lines.append(f"- wall time of this command: {elapsed_s:.1f} s")
    meta = out / META
    runs = json.loads(meta.read_text()).get("runs", []) if meta.exists() else []
    for r in runs:
        where = f"scheduler {r['scheduler']}" if r.get("scheduler") else \
            (f"{r['workers']} local worker(s)" if r.get("workers") else "in process")
        lines.append(f"- run started {r['started']}: {r['flights_flown']} of {r['of']} flights "
                     f"flown in {r['elapsed_s']:.1f} s ({where})")
    lines += ["", "Varied parameters:", ""]
    if spec.vary:
        lines += ["| parameter | range | nominal | sampled range |", "|---|---|---|---|"]
        for v in spec.vary:
            nom = v.param.nominal(cfg, spec.scenario)
            vals = [r[v.name] for r in rows if r.get(v.name) is not None]
            sampled = f"{min(vals):.4g} .. {max(vals):.4g}" if vals else "-"
            unit = v.param.unit
            lines.append(f"| {v.name} ({unit}) | `{v.text()}` | {nom:.4g} | {sampled} |")
    else:
        lines.append("none (nominal plant; flights differ by their noise seed only)")
    lines += ["", "## Summary", "",
              "Success: status ok. Percentiles over the flights that flew (ok and diverged; "
              "errors excluded) unless said otherwise, empirical (no interpolation; a "
              "non-finite flight counts as inf).",
              "", summary_table(st), ""]
    if "mpc" in controllers and len(controllers) > 1:
        by = latest(rows)
        for other in controllers:
            if other == "mpc":
                continue
            pairs = [(by[(i, "mpc")], by[(i, other)]) for i in sorted({r["flight"] for r in rows})
                     if (i, "mpc") in by and (i, other) in by
                     and not is_error(by[(i, "mpc")]) and not is_error(by[(i, other)])]
            better = sum(a["rmse_xyz"] < b["rmse_xyz"] for a, b in pairs)
            lines.append(f"Paired: `mpc` has the lower 3-D RMSE in {better} of {len(pairs)} "
                         f"flights flown by both `mpc` and `{other}`.")
        lines.append("")
    lines += ["## Worst flights", ""]
    pnames = [v.name for v in spec.vary]
    for c in controllers:
        lines += [f"### `{c}`", "",
                  "| flight | status | 3-D RMSE [m] | worst dev [m] | "
                  + "".join(f"{p} | " for p in pnames) + "replay |",
                  "|---:|---|---:|---:|" + "---:|" * len(pnames) + "---|"]
        for r in worst_flights(rows, c):
            lines.append(f"| {r['flight']} | {r['status']} | {_f(r['rmse_xyz'])} | "
                         f"{_f(r['max_dev_m'])} | "
                         + "".join(f"{r[p]:.4g} | " for p in pnames)
                         + f"`{replay_command(spec, r['flight'], c, out)}` |")
        lines.append("")
    lines += ["## Plots", ""] + [f"![{p.stem}]({p.name})" for p in plots] + [""]
    lines += ["Rows: `flights.csv` (one per flight and controller; "
              "`deadline_misses` and `wall_s` are host timing).", ""]
    path = out / "report.md"
    path.write_text("\n".join(lines))
    with open(out / "summary.json", "w") as f:
        json.dump({"identity": spec.identity(), "controllers": list(controllers),
                   "stats": st}, f, indent=2, allow_nan=True)
    return path


# -- scaling -------------------------------------------------------------------------------
def _host_busy_s() -> float | None:
    """CPU seconds this host's cores have been busy since boot (Linux ``/proc/stat``)."""
    try:
        with open("/proc/stat") as f:
            v = [int(x) for x in f.readline().split()[1:9]]
        return (sum(v) - v[3] - v[4]) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return None


def _children_cpu_s() -> float:
    import resource

    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _spin(n: int) -> None:
    """A CPU-bound pure-Python loop sharing nothing (the machine's own scaling)."""
    s = 0
    for i in range(n):
        s += i * i % 7


def _campaign_process(spec: CampaignSpec, out: str, flights: list, controllers, workers: int):
    run_campaign(spec, out, flights, controllers, workers=workers, quiet=True)


def _wait_idle(limit: float = 0.1, window: float = 3.0, patience: float = 300.0) -> None:
    """Wait (up to ``patience`` s) for a ``window`` in which this host's cores are busy less
    than ``limit`` of the time: someone else's job would slow a measurement down."""
    t_end = time.monotonic() + patience
    while time.monotonic() < t_end:
        b0 = _host_busy_s()
        if b0 is None:
            return
        time.sleep(window)
        if (_host_busy_s() - b0) / (window * (os.cpu_count() or 1)) < limit:
            return


def _timed(jobs: Sequence[tuple], patience: float = 300.0) -> tuple[float, float | None]:
    """Run ``(fn, *args)`` jobs in fresh processes at once, once the host is idle (waiting up
    to ``patience`` s); (wall s, CPU s of other processes on this host meanwhile, or None
    where the host does not say)."""
    import multiprocessing as mp

    _wait_idle(patience=patience)

    ctx = mp.get_context("spawn")
    procs = [ctx.Process(target=fn, args=args) for fn, *args in jobs]
    b0, c0, t0 = _host_busy_s(), _children_cpu_s(), time.perf_counter()
    for p in procs:
        p.start()
    for p in procs:
        p.join()
    wall = time.perf_counter() - t0
    b1, c1 = _host_busy_s(), _children_cpu_s()
    bad = [p.exitcode for p in procs if p.exitcode != 0]
    if bad:
        raise RuntimeError(f"a measured process failed (exit status {bad[0]})")
    foreign = None if b0 is None or b1 is None else max(0.0, (b1 - b0) - (c1 - c0))
    return wall, foreign


def _is_scaling_run(d: Path) -> bool:
    """``d`` is one run of a --scaling measurement: a directory plain-*/dask-* holding at most
    the files :func:`run_campaign` writes."""
    return (d.is_dir() and not d.is_symlink() and d.name.startswith(("plain-", "dask-"))
            and all(f.is_file() and not f.is_symlink() and f.name in (RESULTS, META, ".lock")
                    for f in d.iterdir()))


def _remove_scaling_runs(out: Path, repeat: int) -> None:
    """Remove the ``rep0..rep{repeat-1}`` directories of an earlier measurement in ``out``,
    and nothing else: a ``repK`` holding anything but an earlier measurement's run
    directories is refused, never removed."""
    for r in range(repeat):
        d = out / f"rep{r}"
        if not d.exists() and not d.is_symlink():
            continue
        entries = list(d.iterdir()) if d.is_dir() and not d.is_symlink() else None
        ours = entries is not None and all(_is_scaling_run(e) for e in entries)
        if not ours:
            raise CampaignError(f"{d} is not an earlier --scaling run: move it or give "
                                "--scaling another --out")
    for r in range(repeat):
        shutil.rmtree(out / f"rep{r}", ignore_errors=True)


def measure_scaling(spec: CampaignSpec, out: str | Path, flights: int,
                    controllers: Sequence[str], workers: int = 2, repeat: int = 3,
                    spin: int = 20_000_000, log: Callable[[str], None] = print,
                    patience: float = 300.0) -> dict:
    """Wall time of the same work on 1 and on ``workers`` cores, ``repeat`` times over:

    - ``spin``: a pure-Python loop, in 1 process, then in ``workers`` processes at once
      (``workers`` times the work: the speed-up is ``workers * T1 / Tw``): the machine itself;
    - ``plain``: the campaign's flights in one process without Dask (``workers=0``), then
      split over ``workers`` such processes (flight i in process i mod ``workers``) at once:
      what the flights themselves allow;
    - ``campaign``: :func:`run_campaign` with ``workers=1``, then ``workers``, through Dask.

    Every measurement is a fresh process (start-up, imports and the C build included), into
    a fresh directory under ``out``, started once the host has been idle for a few seconds
    (waiting up to ``patience`` s). ``foreign_cpu_s`` is the CPU time other processes of the
    host took meanwhile (a busy host makes a measurement worthless). The rows of every run
    are compared (host timing aside): they must be identical. Returns what it printed."""
    out = Path(out)
    if (out / RESULTS).exists() or (out / META).exists():
        raise CampaignError(f"{out} holds a campaign: give --scaling another --out")
    out.mkdir(parents=True, exist_ok=True)
    _remove_scaling_runs(out, repeat)
    flight_list = list(range(flights))
    reps = []
    log(f"scaling: 1 vs {workers} on a host of {os.cpu_count()} cores; {flights} flights x "
        f"{len(controllers)} controller(s); wall time 1/{workers} = speed-up (CPU s of other "
        f"processes meanwhile, 1/{workers})")
    for r in range(repeat):
        d = out / f"rep{r}"
        rec: dict = {}
        def pair(kind: str, alone: list, together: list, work: int = 1) -> None:
            one, many = _timed(alone, patience), _timed(together, patience)
            rec[kind] = {"t1": one[0], "tw": many[0], "speedup": work * one[0] / many[0],
                         "foreign_cpu_s": [one[1], many[1]]}

        def camp(name: str, fl: list, w: int) -> tuple:
            return (_campaign_process, spec, str(d / name), fl, controllers, w)

        pair("spin", [(_spin, spin)], [(_spin, spin)] * workers, work=workers)
        pair("plain", [camp("plain-1", flight_list, 0)],
             [camp(f"plain-{workers}-{k}", flight_list[k::workers], 0) for k in range(workers)])
        pair("campaign", [camp("dask-1", flight_list, 1)],
             [camp(f"dask-{workers}", flight_list, workers)])
        runs = [d / "plain-1", d / "dask-1", d / f"dask-{workers}"]
        ref = _strip_timing(read_rows(runs[0] / RESULTS))
        split: dict = {}
        for k in range(workers):
            split.update(_strip_timing(read_rows(d / f"plain-{workers}-{k}" / RESULTS)))
        rec["rows_identical"] = len(ref) == flights * len(controllers) and split == ref and all(
            _strip_timing(read_rows(p / RESULTS)) == ref for p in runs[1:])
        reps.append(rec)
        def fmt(k):
            x = rec[k]
            fr = "/".join("?" if f is None else f"{f:.1f}" for f in x["foreign_cpu_s"])
            return f"{k} {x['t1']:.1f}/{x['tw']:.1f} s = {x['speedup']:.2f}x ({fr})"

        log(f"  run {r + 1}: " + "  ".join(fmt(k) for k in ("spin", "plain", "campaign"))
            + ("" if rec["rows_identical"] else "  ROWS DIFFER"))
    summary = {k: {"median": float(np.median([x[k]["speedup"] for x in reps])),
                   "min": min(x[k]["speedup"] for x in reps),
                   "max": max(x[k]["speedup"] for x in reps)}
               for k in ("spin", "plain", "campaign")}
    log("speed-up, median (min-max): " + ", ".join(
        f"{k} {v['median']:.2f}x ({v['min']:.2f}-{v['max']:.2f})" for k, v in summary.items())
        + "; rows identical in every run: "
        + ("yes" if all(x["rows_identical"] for x in reps) else "NO"))
    result = {"workers": workers, "cores": os.cpu_count(), "flights": flights,
              "controllers": list(controllers), "identity": spec.identity(), "runs": reps,
              "summary": summary}
    (out / "scaling.json").write_text(json.dumps(result, indent=2) + "\n")
    return result


def _strip_timing(rows: Iterable[dict]) -> dict:
    return {(r["flight"], r["controller"]): {c: v for c, v in r.items() if c not in TIMING_COLUMNS}
            for r in rows}


# -- command line --------------------------------------------------------------------------
def _controllers(text: str) -> tuple[str, ...]:
    out: list[str] = []
    for part in (p.strip() for p in text.split(",")):
        if part not in CONTROLLER_CHOICES:
            raise argparse.ArgumentTypeError(
                f"{part!r}: expected one of {', '.join(CONTROLLER_CHOICES)} (or a comma list)")
        out += [c for c in CONTROLLER_CHOICES[part] if c not in out]
    return tuple(out)


def _indices(text: str) -> list[int]:
    try:
        out = [int(p) for p in text.split(",") if p.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected flight indices, e.g. 17 or 3,17") from None
    if not out or min(out) < 0:
        raise argparse.ArgumentTypeError(f"{text!r}: expected flight indices >= 0")
    return out


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Declare the arguments of ``mpcgen campaign``."""
    parser.add_argument("config", help="configuration file (config.toml)")
    parser.add_argument("--flights", type=count_arg, help="number of flights K (flight indices 0..K-1)")
    parser.add_argument("--only", type=_indices, metavar="I[,J...]",
                        help="fly only these flights, in this process, and write their rows "
                        "(replay.csv), time series and plot to --out (replays a campaign's flight)")
    parser.add_argument("--scenario", default="helix", choices=SCENARIOS)
    parser.add_argument("--controller", type=_controllers, default=CONTROLLER_CHOICES["both"],
                        metavar="|".join(CONTROLLER_CHOICES),
                        help="controllers flying every flight (default both = mpc,piv_stock)")
    parser.add_argument("--vary", action="append", metavar="NAME=RANGE,...",
                        help="varied plant parameters, e.g. mass=±20%%,inertia=±30%%,wind=0..4N,"
                        f"latency=0..0.1s; names: {', '.join(PARAMS)}")
    parser.add_argument("--seed", type=seed_arg, default=None, help="campaign seed (default sim.seed)")
    parser.add_argument("--duration", type=float, default=None,
                        help="flight length, s (default: the whole scenario)")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1,
                        help="local Dask worker processes, 1 thread each (default: cores); "
                        "0 flies in this process without Dask")
    parser.add_argument("--scheduler", default=None, metavar="ADDRESS", type=scheduler_address,
                        help="an existing Dask scheduler, e.g. tcp://scheduler-host:8786")
    parser.add_argument("--out", default="out/campaign", help="output directory (default out/campaign)")
    parser.add_argument("--law", default="c", choices=("c", "python"),
                        help="MPC law: the compiled C (default) or the Python reference")
    parser.add_argument("--deadline-policy", dest="deadline_policy", default=None,
                        choices=POLICIES, help="harness deadline policy (default count: "
                        "misses counted, commands on time, rows exactly reproducible)")
    parser.add_argument("--diverge-m", dest="diverge_m", type=float, default=1.0,
                        help="a flight straying further than this from the reference (m) has "
                        "diverged (default 1)")
    parser.add_argument("--batch", type=int, default=1,
                        help="(flight, controller) pairs per Dask task (default 1); a batch "
                        "whose worker died is flown again one flight per task")
    parser.add_argument("--retries", type=int, default=3,
                        help="times a flight whose worker process died is retried (local cluster; "
                        "default 3)")
    parser.add_argument("--retry-errors", dest="retry_errors", action="store_true",
                        help="on resume, fly the flights whose row is an error again")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.add_argument("--scaling", action="store_true",
                        help="measure instead of reporting: wall time of these flights on 1 "
                        "and on --workers cores (a pure-Python loop, plain processes, the "
                        "campaign through Dask), --repeat times, into --out; prints the "
                        "speed-ups and writes DIR/scaling.json")
    parser.add_argument("--repeat", type=int, default=3,
                        help="repetitions of a --scaling measurement (default 3)")


def _replay(spec: CampaignSpec, args, controllers) -> int:
    from .plots import plot_scenario
    from .run import write_csv

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for i in args.only:
        logs = {}
        for c in controllers:
            row, log = fly_flight(spec, i, c)
            rows.append(row)
            if log is not None:
                write_csv(log, out / f"flight_{i}_{c}.csv")
                logs[c] = log
        if logs:
            plot_scenario(f"flight_{i}", logs, out)
    with open(out / "replay.csv", "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(spec.columns)
        for r in rows:
            w.writerow([_cell(r.get(c)) for c in spec.columns])
    for r in rows:
        params = " ".join(f"{v.name}={r[v.name]:.6g}" for v in spec.vary)
        print(f"flight {r['flight']} {r['controller']:<9} {r['status']:<9} "
              f"rmse xyz {_f(r['rmse_xyz'])} m  worst dev {_f(r['max_dev_m'])} m  {params}")
    print(f"wrote {out / 'replay.csv'} and the flights' time series and plots in {out}")
    return 0


def main(args: argparse.Namespace) -> int:
    """Run ``mpcgen campaign``; returns the exit status."""
    controllers = args.controller
    try:
        if args.only is None and (args.flights is None or args.flights < 1):
            raise CampaignError("--flights: give the number of flights K >= 1 (or --only I)")
        if args.workers < 0:
            raise CampaignError("--workers: a number >= 0")
        if args.batch < 1:
            raise CampaignError("--batch: a number of flights per task >= 1")
        spec = make_spec(args.config, scenario=args.scenario, vary=args.vary, seed=args.seed,
                         duration=args.duration, law=args.law,
                         deadline_policy=args.deadline_policy or "count", diverge_m=args.diverge_m)
        if args.deadline_policy is None and spec.config().sim.deadline_policy != "count":
            print(f"note: deadline policy count (misses counted, commands on time: rows "
                  f"reproducible), where mpcgen sim flies sim.deadline_policy = "
                  f"{spec.config().sim.deadline_policy}; --deadline-policy to choose",
                  file=sys.stderr)
    except (CampaignError, ConfigError) as e:
        print(f"mpcgen: error: {e}", file=sys.stderr)
        return 2
    if any(v.name == "wind" for v in spec.vary):
        dur = spec.duration if spec.duration is not None else \
            make_scenario(spec.scenario, spec.config().sim).duration
        from .disturbances import gust_interval
        start = min(gust_interval(spec.config().sim, k)[0] for k in ("mpc", "piv"))
        if dur <= start:
            print(f"warning: the gust blows from {start:g} s on: flights of {dur:g} s see no wind",
                  file=sys.stderr)
    from mpcgen.cli import out_dir

    out_dir(args.out, "--out")  # a file, or a path under one, is one line from mpcgen.cli
    if args.only is not None:
        return _replay(spec, args, controllers)
    if args.scaling:
        if args.workers < 2 or args.scheduler or args.repeat < 1:
            print("mpcgen: error: --scaling compares 1 with --workers >= 2 local workers, "
                  "--repeat >= 1 times", file=sys.stderr)
            return 2
        try:
            measure_scaling(spec, args.out, args.flights, controllers, args.workers, args.repeat)
        except CampaignError as e:
            print(f"mpcgen: error: {e}", file=sys.stderr)
            return 2
        return 0
    t0 = time.monotonic()
    out = Path(args.out)
    try:
        rows = run_campaign(spec, out, args.flights, controllers, workers=args.workers,
                            scheduler=args.scheduler, retries=args.retries,
                            retry_errors=args.retry_errors, quiet=args.quiet, batch=args.batch)
    except CampaignError as e:
        print(f"mpcgen: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"\ninterrupted: the finished flights are in {out / RESULTS}; "
              "rerun the same command to resume", file=sys.stderr)
        return 130
    elapsed = time.monotonic() - t0
    cmd = campaign_command(spec, controllers, args.flights, out, args.workers, args.scheduler)
    report = write_report(spec, rows, controllers, out, cmd, elapsed)
    print(summary_table(stats(rows, controllers)))
    print(f"\n{len(rows)} rows in {out / RESULTS}; report {report} ({elapsed:.1f} s)")
    return 0


if __name__ == "__main__":  # pragma: no cover
    # run the module's functions as ``firmware_sim.campaign``, not ``__main__``: Dask sends the
    # tasks by reference, and a worker can import only the former
    from firmware_sim import campaign as _campaign

    p = argparse.ArgumentParser(prog="python -m firmware_sim.campaign")
    _campaign.add_arguments(p)
    sys.exit(_campaign.main(p.parse_args()))
