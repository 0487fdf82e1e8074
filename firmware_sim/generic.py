"""``mpcgen sim`` for a config that is not the quadrotor cascade: each controller against its
own model.

The plant of a controller is its model: the CasADi function ``(x, u) -> xdot[, y]`` when the
config gives one, integrated over each sample by CasADi (CVODES, tolerances 1e-10) from the
nonlinear dynamics -- the controller only knows their linearisation -- and otherwise the
linear model itself (exact zero-order hold, or the given discrete matrices). The loop runs
at the controller's Ts: the state is measured (full state feedback) with additive Gaussian
noise, the law (the compiled C or the Python reference) computes the input from the
references over its horizon (the scenario's future with ``sim.preview``, else the current
reference held), and the input is held over the sample.

Scenarios are ``[[sim.scenario]]`` tables::

    [[sim.scenario]]
    name = "step"                      # names the output files
    controller = "motor"               # optional when the config has one controller
    duration = 4.0                     # s
    x0 = [0.0, 0.0, 0.0]               # initial state (default: the operating point x_op, or 0)
    noise = [1e-3, 0.0, 0.0]           # 1-sigma measurement noise per state (or one number)
    offset = [0.0]                     # the references' base value per output (default: the
                                       #   output at the operating point, or 0)
    reference = [                      # added to the offset; output by name or index
      { output = "theta", step = 1.0, at = 0.5 },                # a step of 1 from t = 0.5 s
      { output = "theta", sine = 0.2, period = 2.0, at = 1.0 },  # 0.2 sin(2 pi (t - at) / period), t >= at
    ]

Outputs in the ``--out`` folder: ``SCENARIO_CONTROLLER.csv`` (t, states, outputs and their
references, inputs, status, solve time), ``SCENARIO.png`` and ``summary.json`` (per scenario
and controller: per-output RMSE, largest and final error, settling time, the fraction of
samples with an input at a bound, the count of each status, solve-time statistics, and
``failed`` with its ``failures``: diverged, an output beyond its bounds, or more than half
the solves infeasible). The table shows the status counts and marks failed flights.
"""

from __future__ import annotations

import json
import math
import re
import time
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from firmware_sim.metrics import solve_stats
from mpcgen.config.limits import MAX_SIM_DURATION
from mpcgen.config.readers import ConfigError
from mpcgen.config.types import Config, ControllerSpec, MatrixModel
from mpcgen.discretise import discrete_model
from mpcgen.laws import PythonLaw, law_data
from mpcgen.progress import bar, wrote
from mpcgen.runtime import c_laws

_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]*")
_SCENARIO_KEYS = {"name", "controller", "duration", "x0", "noise", "offset", "reference"}
_TERM_KEYS = {"output", "step", "sine", "at", "period"}
SETTLE_BAND = 0.02  # settling: the error stays within 2 % of the output's largest excursion
DIVERGED = 1e6  # a state this far from the start (relative) ends the flight as diverged


@dataclass(frozen=True)
class Term:
    """One reference term on output ``output``: a step of ``amplitude`` from ``at``, or a
    sine of that amplitude and ``period`` starting at ``at``."""

    output: int
    kind: str
    amplitude: float
    at: float
    period: float = 0.0

    def __call__(self, t: np.ndarray) -> np.ndarray:
        on = t >= self.at
        if self.kind == "step":
            return np.where(on, self.amplitude, 0.0)
        return np.where(on, self.amplitude * np.sin(2 * np.pi * (t - self.at) / self.period), 0.0)


@dataclass(frozen=True)
class Scenario:
    """One validated ``[[sim.scenario]]``."""

    name: str
    controller: str
    duration: float
    x0: np.ndarray
    noise: np.ndarray
    offset: np.ndarray
    terms: tuple[Term, ...]

    def reference(self, t) -> np.ndarray:
        """The references of all outputs at times ``t``: (len(t), ny)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        r = np.tile(self.offset, (t.size, 1))
        for term in self.terms:
            r[:, term.output] += term(t)
        return r


def can_fly(cfg: Config) -> None:
    """Raise :class:`ConfigError` naming what this simulator cannot fly in ``cfg``."""
    if cfg.cascade:
        raise ConfigError("cascade", [f"{c.source} -> {c.target}" for c in cfg.cascade],
                          "no [[cascade]] outside the quadrotor (its controllers are flown one by one)")
    for n, s in cfg.controllers.items():
        if isinstance(s.model, str):
            raise ConfigError(f"controllers.{n}.model", s.model,
                              "a model table: named quadrotor models fly only in the quadrotor cascade "
                              "(all three, with a [vehicle] table)")
    if not cfg.sim.scenario:
        raise ConfigError("sim.scenario", None,
                          "at least one [[sim.scenario]] table (name, duration, x0, reference, ...)")


def _number(key, v, positive=False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or (positive and v <= 0):
        raise ConfigError(key, v, "a number > 0" if positive else "a finite number")
    return float(v)


def _duration(key, v) -> float:
    """A flight's length in (0, MAX_SIM_DURATION] s (the harness keeps every step in memory)."""
    d = _number(key, v, positive=True)
    if d > MAX_SIM_DURATION:
        raise ConfigError(key, v, f"a duration in (0, {MAX_SIM_DURATION:g}] s")
    return d


def _numbers(key, v, n: int, scalar_ok=False) -> np.ndarray:
    if scalar_ok and not isinstance(v, list):
        return np.full(n, _number(key, v))
    if not isinstance(v, list) or len(v) != n:
        raise ConfigError(key, v, f"a list of {n} numbers" + (" or one number" if scalar_ok else ""))
    return np.array([_number(f"{key}[{i}]", e) for i, e in enumerate(v)])


def operating_output(spec: ControllerSpec) -> np.ndarray:
    """The model's output at its operating point (zeros for a model given as matrices)."""
    m = spec.model
    if not isinstance(m, MatrixModel) or m.x_op is None:
        return np.zeros(spec.ny)
    y = m.C @ m.x_op + (m.D @ m.u_op if m.D is not None else 0.0)
    return y + (m.y_offset if m.y_offset is not None else 0.0)


def _term(key: str, t, spec: ControllerSpec) -> Term:
    if not isinstance(t, dict):
        raise ConfigError(key, t, "a table { output = ..., step = ... } or { output = ..., sine = ..., period = ... }")
    for k in t:
        if k not in _TERM_KEYS:
            raise ConfigError(f"{key}.{k}", t[k], f"one of the known keys {sorted(_TERM_KEYS)}")
    outs = spec.labels["outputs"]
    o = t.get("output", 0 if spec.ny == 1 else None)
    if isinstance(o, str) and o in outs:
        o = outs.index(o)
    if isinstance(o, bool) or not isinstance(o, int) or not 0 <= o < spec.ny:
        raise ConfigError(f"{key}.output", o,
                          f"an output of {spec.name!r}: one of {list(outs)} or an index below {spec.ny}")
    if ("step" in t) == ("sine" in t):
        raise ConfigError(key, t, "exactly one of step = AMPLITUDE or sine = AMPLITUDE")
    kind = "step" if "step" in t else "sine"
    at = _number(f"{key}.at", t.get("at", 0.0))
    if kind == "sine":
        if "period" not in t:
            raise ConfigError(f"{key}.period", None, "a value (a sine needs its period, s)")
        return Term(o, kind, _number(f"{key}.sine", t["sine"]), at, _number(f"{key}.period", t["period"], True))
    if "period" in t:
        raise ConfigError(f"{key}.period", t["period"], "no value: a step has no period")
    return Term(o, kind, _number(f"{key}.step", t["step"]), at)


def scenarios(cfg: Config, flying: bool = True) -> list[Scenario]:
    """The validated ``[[sim.scenario]]`` tables of ``cfg``; with ``flying`` (``mpcgen sim``)
    also what this simulator cannot fly (:func:`can_fly`), without it the tables alone
    (``mpcgen check``).

    Raises
    ------
    ConfigError
        Naming the key of the first invalid entry.
    """
    if flying:
        can_fly(cfg)
    out, seen = [], set()
    for i, t in enumerate(cfg.sim.scenario):
        key = f"sim.scenario[{i}]"
        for k in t:
            if k not in _SCENARIO_KEYS:
                raise ConfigError(f"{key}.{k}", t[k], f"one of the known keys {sorted(_SCENARIO_KEYS)}")
        name = t.get("name")
        if not isinstance(name, str) or not _NAME.fullmatch(name) or name == "all":
            raise ConfigError(f"{key}.name", name, "a name of letters, digits, _ . - (it names the output files)")
        if name in seen:
            raise ConfigError(f"{key}.name", name, "a name distinct from the other scenarios'")
        seen.add(name)
        ctl = t.get("controller", next(iter(cfg.controllers)) if len(cfg.controllers) == 1 else None)
        if ctl not in cfg.controllers:
            raise ConfigError(f"{key}.controller", ctl, f"a controller name, one of {sorted(cfg.controllers)}")
        spec = cfg.controllers[ctl]
        m = spec.model
        x_op = getattr(m, "x_op", None)
        x_op = x_op if x_op is not None else np.zeros(spec.nx)
        terms = t.get("reference", [])
        if not isinstance(terms, list):
            raise ConfigError(f"{key}.reference", terms, "a list of reference terms")
        out.append(Scenario(
            name=name, controller=ctl,
            duration=_duration(f"{key}.duration", t.get("duration", 5.0)),
            x0=_numbers(f"{key}.x0", t["x0"], spec.nx) if "x0" in t else x_op.copy(),
            noise=np.abs(_numbers(f"{key}.noise", t.get("noise", 0.0), spec.nx, scalar_ok=True)),
            offset=(_numbers(f"{key}.offset", t["offset"], spec.ny) if "offset" in t
                    else operating_output(spec)),
            terms=tuple(_term(f"{key}.reference[{j}]", e, spec) for j, e in enumerate(terms)),
        ))
    return out


class Plant:
    """The plant of one controller: its CasADi model integrated by CVODES, else its linear
    model stepped exactly (see the module docstring)."""

    def __init__(self, spec: ControllerSpec, cfg: Config):
        self.spec = spec
        m = spec.model
        self.function = m.function if isinstance(m, MatrixModel) else None
        self.lin = discrete_model(spec, cfg.vehicle)
        if self.function is not None:
            f = self.function
            x, u = ca.MX.sym("x", spec.nx), ca.MX.sym("u", spec.nu)
            outs = f(x, u)
            xdot = outs[0] if isinstance(outs, (list, tuple)) else outs
            self._F = ca.integrator("plant", "cvodes", {"x": x, "p": u, "ode": xdot}, 0.0, spec.Ts,
                                    {"abstol": 1e-10, "reltol": 1e-10})
            self._y = (ca.Function("y", [x, u], [outs[1]]) if f.n_out() == 2 else None)
            self.kind = "nonlinear CasADi model (CVODES)"
        else:
            self.kind = "linear model" + (" (discrete)" if m.discrete else " (exact ZOH)")

    def step(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """The state one sample later with input u held."""
        if self.function is None:
            d = self.lin
            return d.A @ x + d.B @ u + d.c
        return np.array(self._F(x0=x, p=u)["xf"], dtype=float).ravel()

    def output(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """The outputs y at state x with input u."""
        if self.function is not None and self._y is not None:
            return np.array(self._y(x, u), dtype=float).ravel()
        d = self.lin
        return d.C @ x + d.Dm @ u + d.em


@dataclass
class Flight:
    """One flown scenario: samples at Ts (arrays of equal length) and run statistics."""

    scenario: Scenario
    spec: ControllerSpec
    t: np.ndarray
    x: np.ndarray  # (n, nx), at the sample instants
    y: np.ndarray  # (n, ny)
    r: np.ndarray  # (n, ny) references
    u: np.ndarray  # (n, nu) input applied over [t, t + Ts)
    status: np.ndarray
    solve_ns: np.ndarray
    wall_s: float
    diverged_t: float | None
    plant: str


def fly(cfg: Config, sc: Scenario, law, seed: int | None = None) -> Flight:
    """Fly scenario ``sc`` with ``law`` (``solve(x, w, ud) -> (u, status)``, fresh)."""
    spec = cfg.controllers[sc.controller]
    plant = Plant(spec, cfg)
    rng = np.random.default_rng(np.random.SeedSequence([cfg.sim.seed if seed is None else seed,
                                                        sum(map(ord, sc.name))]))
    n = round(sc.duration / spec.Ts)
    t = np.arange(n) * spec.Ts
    r = sc.reference(t)
    ahead = t[:, None] + spec.Ts * np.arange(1, spec.N + 1)[None, :]
    xs, ys, us = np.full((n, spec.nx), np.nan), np.full((n, spec.ny), np.nan), np.full((n, spec.nu), np.nan)
    status = np.zeros(n, dtype=int)
    solve_ns = np.zeros(n, dtype=np.int64)
    x = sc.x0.astype(float).copy()
    scale = 1.0 + np.abs(x).max()
    diverged = None
    wall = time.perf_counter()
    for k in range(n):
        if cfg.sim.preview:
            w = sc.reference(ahead[k]).ravel()
        else:
            w = np.tile(r[k], spec.N)
        meas = x + sc.noise * rng.standard_normal(spec.nx)
        t0 = time.perf_counter_ns()
        u, st = law.solve(meas, w, spec.u_ref)
        solve_ns[k] = time.perf_counter_ns() - t0
        u = np.asarray(u, dtype=float).ravel()
        xs[k], us[k], status[k] = x, u, st
        ys[k] = plant.output(x, u)
        try:
            x = plant.step(x, u)
        except RuntimeError:  # the integrator failed: the state ran away
            x = np.full(spec.nx, np.nan)
        if not np.all(np.isfinite(x)) or np.abs(x).max() > DIVERGED * scale:
            diverged = float(t[k] + spec.Ts)
            break
    return Flight(sc, spec, t, xs, ys, r, us, status, solve_ns, time.perf_counter() - wall,
                  diverged, plant.kind)


def settling_time(t: np.ndarray, e: np.ndarray, band: float) -> float:
    """The first time after which |e| stays within ``band`` (inf when it never does)."""
    out = np.flatnonzero(np.abs(e) > band)
    if out.size == 0:
        return 0.0
    last = out[-1]
    return float(t[last + 1]) if last + 1 < t.size else float("inf")


INFEASIBLE_SHARE = 0.5  # a flight whose solves are more often infeasible than this failed
BOUND_TOL = 1e-6  # relative: an output beyond its bound by more than this has left it


def failures(f: Flight, ok: bool) -> list[str]:
    """Why the flight failed (empty: it did not): it diverged, an output left its bounds
    (y_min/y_max) or most solves were infeasible (status -3)."""
    spec, lab = f.spec, f.spec.labels
    why = [] if ok else [f"diverged at {f.diverged_t:.3g} s"]
    if spec.y_min is not None and ok:
        for j, name in enumerate(lab["outputs"]):
            lo, hi = spec.y_min[j], spec.y_max[j]
            tol = BOUND_TOL * (1 + max(abs(lo) if np.isfinite(lo) else 0, abs(hi) if np.isfinite(hi) else 0))
            worst = max(float(np.max(lo - f.y[:, j])), float(np.max(f.y[:, j] - hi)))
            if worst > tol:
                why.append(f"output {name} left its bounds [{lo:g}, {hi:g}] by {worst:.3g}")
    share = float(np.mean(f.status == -3)) if f.status.size else 0.0
    if share > INFEASIBLE_SHARE:
        why.append(f"{share:.0%} of the solves infeasible")
    return why


def summarize(f: Flight, scale: float = 1.0) -> dict:
    """The summary.json entry of one flight (see the module docstring)."""
    spec, lab = f.spec, f.spec.labels
    ok = f.diverged_t is None
    per = {}
    for j, name in enumerate(lab["outputs"]):
        e = f.r[:, j] - f.y[:, j]
        excursion = max(np.ptp(f.r[:, j]), np.abs(e).max(), 1e-12)
        per[name] = {
            "rmse": float(np.sqrt(np.mean(e * e))) if ok else float("inf"),
            "max_abs_error": float(np.abs(e).max()) if ok else float("inf"),
            "final_abs_error": float(abs(e[-1])) if ok else float("inf"),
            "settling_s": settling_time(f.t, e, SETTLE_BAND * excursion) if ok else float("inf"),
        }
    done = np.isfinite(f.u).all(axis=1)
    tol = 1e-9 * (1 + np.maximum(np.abs(spec.u_min), np.abs(spec.u_max)))
    at_bound = ((f.u[done] <= spec.u_min + tol) | (f.u[done] >= spec.u_max - tol)).any(axis=1)
    stats = solve_stats(f.solve_ns[done])
    why = failures(f, ok)
    return {
        "plant": f.plant,
        "outputs": per,
        "samples": int(f.t.size),
        "diverged": not ok,
        "diverged_t": f.diverged_t,
        "failed": bool(why),
        "failures": why,
        "input_at_bound_fraction": float(at_bound.mean()) if at_bound.size else 0.0,
        "statuses": {str(int(s)): int(c) for s, c in zip(*np.unique(f.status[done], return_counts=True))},
        "solve_us": stats,
        "target_solve_us_p99": stats["p99"] * scale,
        "realtime_factor": float(f.t[-1] + f.spec.Ts) / f.wall_s if f.wall_s > 0 else float("inf"),
    }


def write_csv(f: Flight, path: Path) -> None:
    """The flight's samples, one row per sample."""
    lab = f.spec.labels
    cols = {"t": f.t}
    cols.update({f"x_{s}": f.x[:, i] for i, s in enumerate(lab["states"])})
    cols.update({f"y_{s}": f.y[:, i] for i, s in enumerate(lab["outputs"])})
    cols.update({f"ref_{s}": f.r[:, i] for i, s in enumerate(lab["outputs"])})
    cols.update({f"u_{s}": f.u[:, i] for i, s in enumerate(lab["inputs"])})
    cols["status"] = f.status
    cols["solve_us"] = f.solve_ns / 1e3
    data = np.column_stack([np.asarray(c, dtype=float) for c in cols.values()])
    header = ",".join(cols)
    np.savetxt(path, data, delimiter=",", header=header, comments="", fmt="%.9g")


def plot(f: Flight, path: Path) -> Path:
    """Outputs against their references, and the inputs with their bounds."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    spec, lab = f.spec, f.spec.labels
    rows = spec.ny + spec.nu
    fig, axes = plt.subplots(rows, 1, figsize=(8, 2.2 * rows), sharex=True, squeeze=False)
    for j, name in enumerate(lab["outputs"]):
        ax = axes[j][0]
        ax.plot(f.t, f.r[:, j], "k--", lw=1, label="reference")
        ax.plot(f.t, f.y[:, j], lw=1.2, label=spec.name)
        ax.set_ylabel(name)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    for a, name in enumerate(lab["inputs"]):
        ax = axes[spec.ny + a][0]
        ax.step(f.t, f.u[:, a], where="post", lw=1)
        for b in (spec.u_min[a], spec.u_max[a]):
            ax.axhline(b, color="r", ls=":", lw=0.8)
        ax.set_ylabel(name)
        ax.grid(True, alpha=0.3)
    title = f"{f.scenario.name}: {spec.name} against its {f.plant}"
    if f.diverged_t is not None:
        title += f" (diverged at {f.diverged_t:.2f} s)"
    axes[0][0].set_title(title, fontsize=10)
    axes[-1][0].set_xlabel("t [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def _laws(cfg: Config, law: str, build_dir):
    if law == "python":
        return {n: (lambda s=s: PythonLaw(law_data(s, cfg.vehicle))) for n, s in cfg.controllers.items()}
    built = c_laws(cfg, Path(build_dir) if build_dir else Path("build") / cfg.name)

    def fresh(name):
        built[name].ctl.init()
        return built[name]

    return {n: (lambda n=n: fresh(n)) for n in built}


def table(summary: dict) -> str:
    """The terminal table: one line per scenario, controller and output."""
    lines = [(f"{'scenario':<12} {'controller':<12} {'output':<10} {'rmse':>9} {'max err':>9} "
              f"{'final':>9} {'settle s':>8} {'u at bound':>10} {'solve p99 us':>12}  statuses")]
    for s, d in summary.items():
        for c, e in d.items():
            counts = " ".join(f"{k}:{v}" for k, v in sorted(e["statuses"].items(), key=lambda kv: int(kv[0])))
            for o, v in e["outputs"].items():
                lines.append(f"{s:<12} {c:<12} {o:<10} {v['rmse']:9.4g} {v['max_abs_error']:9.4g} "
                             f"{v['final_abs_error']:9.3g} {v['settling_s']:8.3g} "
                             f"{e['input_at_bound_fraction']:10.2f} {e['solve_us']['p99']:12.1f}  {counts}"
                             + ("  FAILED: " + "; ".join(e["failures"]) if e["failed"] else ""))
    lines.append("statuses: count per NAME_solve status (0 solved, 1 active, 2 iteration cap, "
                 "-1 bad input, -2 numerical error, -3 infeasible: the plan shifted)")
    return "\n".join(lines)


def main(cfg: Config, args) -> int:
    """``mpcgen sim`` for a config that is not the quadrotor cascade (see the module doc)."""
    scen = scenarios(cfg)
    if args.scenario != "all":
        if args.scenario not in {s.name for s in scen}:
            raise ConfigError("--scenario", args.scenario, f"one of {[s.name for s in scen]} or all")
        scen = [s for s in scen if s.name == args.scenario]
    if args.controller != "all":
        if args.controller not in cfg.controllers:
            raise ConfigError("--controller", args.controller, f"one of {sorted(cfg.controllers)} or all")
        scen = [s for s in scen if s.controller == args.controller]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    law_kind = getattr(args, "law", "c")
    laws = _laws(cfg, law_kind, getattr(args, "build_dir", None))
    summary: dict = {}
    written: list[Path] = []
    with bar(len(scen), "mpcgen sim", unit="flight", quiet=getattr(args, "quiet", False)) as pb:
        for sc in scen:
            pb.set_postfix_str(f"{sc.name}/{sc.controller}")
            f = fly(cfg, sc, laws[sc.controller](), seed=args.seed)
            written += [out / f"{sc.name}_{sc.controller}.csv", out / f"{sc.name}.png"]
            write_csv(f, written[-2])
            plot(f, written[-1])
            entry = summarize(f, cfg.target.scale)
            entry["law"] = law_kind
            summary.setdefault(sc.name, {})[sc.controller] = entry
            pb.update(1)
    with open(out / "summary.json", "w") as fh:
        json.dump(summary, fh, indent=2, allow_nan=True)
    with open(out / "sim_settings.json", "w") as fh:
        json.dump({"config": str(cfg.path), "config_sha256": cfg.sha256, "preview": cfg.sim.preview,
                   "seed": cfg.sim.seed if args.seed is None else args.seed}, fh, indent=2)
    print(table(summary))
    print(wrote(out, sorted(set(written)) + [out / "summary.json", out / "sim_settings.json"]))
    return 0
