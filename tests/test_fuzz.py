"""Property-based fuzzing of the C entry points, with hypothesis.

Inputs are arbitrary doubles (NaN, ±Inf, subnormals, values up to and beyond the guard, any
float hypothesis draws) mixed into otherwise plausible states, references and u^d, for every
entry point (explicit, qp, solve) of the shipped controllers in double (the shipped module)
and in float, and of their explicit-law and "size"-route variants (tests/test_reliability.py
builds those), with random warm starts, iteration caps and warm_start flags. Properties:

- the status is one of the five documented codes;
- the output is always finite;
- status < 0  <=>  some input is non-finite or beyond the guard (as the build's real type
  holds it); then status is BAD_INPUT, the output is u_ref clipped and the workspace is
  byte for byte unchanged (no overflow is possible within a guard of 1e6, so a valid input
  must never give NUMERICAL_ERROR here);
- status >= 0: qp/solve plans within the bounds; the output is the plan's first move and
  within the bounds (to the solver's bound tolerance: see test_planted_qp for the bug that
  makes this tolerance necessary); explicit: the first move of G p + g0 to the rounding
  bound of the dot products; qp with status 0: bit for bit the explicit move; qp status 0/1:
  the plan satisfies the QP's KKT conditions; explicit-law solve: the explicit move clipped,
  status 1 exactly when clipping changed it;
- the next plausible call after any call solves normally, to the same plan as a fresh
  controller.

Derandomized (the same examples on every run) so that CI is reproducible; the number of
cases run is printed and recorded as a junit property.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import os
import tempfile
from pathlib import Path

import numpy as np
import pytest
from config_variants import SHIPPED, mutate, mutations, toml_text
from hypothesis import HealthCheck, given, settings, strategies as st

from helpers import analysis_work_bound, count_analysis_work, sample_instance
from mpcgen.config import Law, SimSettings, Vehicle
from mpcgen.laws import OUT_OF_BOUNDS, gradient_extended, law_data
from mpcgen.reference import kkt_residual
from mpcgen.runtime import CController
from test_reliability import GUARDED, box, call, guard_modules, safe_output, ws_bytes

pytestmark = pytest.mark.slow  # hypothesis runs hundreds of examples through the C and the CLI

EXAMPLES = {"double": 1200, "float": 1000}
BAD_INPUT, NUMERICAL_ERROR = -1, -2
STATUSES = {-2, -1, 0, 1, 2, 3}


@pytest.fixture(scope="module")
def modules(tmp_path_factory):
    return guard_modules(tmp_path_factory.getbasetemp() / "mpcgen-guard-builds")


class Target:
    """One controller under fuzzing, with its reference data."""

    def __init__(self, mod, spec, vehicle):
        self.mod, self.spec = mod, spec
        self.ctl = CController(mod, spec.name)
        self.fresh = CController(mod, spec.name)
        self.data = law_data(spec, vehicle)
        self.real = self.ctl.real
        self.eps = float(np.finfo(self.ctl.dtype).eps)
        self.lo, self.hi = box(spec, self.ctl)
        self.safe = safe_output(spec, self.ctl)
        self.guard = float(self.ctl.dtype(spec.input_guard))
        self.tol = 1e-10 if self.real == "double" else 1e-6  # the solver's bound tolerance


def targets(modules, shipped_module, shipped_cfg, precision):
    cfg, mod = modules[precision]
    out = []
    for name in GUARDED:
        if precision == "double" and name in shipped_cfg.controllers:  # the shipped build itself
            out.append(Target(shipped_module, shipped_cfg.controllers[name], shipped_cfg.vehicle))
        else:
            out.append(Target(mod, cfg.controllers[name], cfg.vehicle))
    return out


def special_values(t: Target):
    g = t.guard
    above = float(np.nextafter(t.ctl.dtype(g), t.ctl.dtype(np.inf)))
    return [0.0, -0.0, 5e-324, -5e-324, 2.2250738585072014e-308, 1.4e-45, -1.1754942e-38,
            g, -g, above, -above, 1e300, -1e300, 3.5e38, 1.7976931348623157e308,
            np.nan, -np.nan, np.inf, -np.inf, 1e-300, 123456.789]


def vector(draw, t: Target, base: np.ndarray):
    """``base`` with a few entries replaced by arbitrary doubles, or a wholly arbitrary
    vector now and then."""
    n = base.size
    any_float = st.floats(allow_nan=True, allow_infinity=True, allow_subnormal=True)
    within = st.floats(min_value=-t.guard, max_value=t.guard, allow_subnormal=True)
    element = st.one_of(any_float, within, st.sampled_from(special_values(t)))
    kind = draw(st.sampled_from(["base", "base", "within", "within", "edit", "edit", "arbitrary"]))
    v = base.copy()
    if kind == "arbitrary":
        return np.array(draw(st.lists(st.one_of(within, any_float), min_size=n, max_size=n)))
    if kind in ("within", "edit"):
        for _ in range(draw(st.integers(1, 3))):
            v[draw(st.integers(0, n - 1))] = draw(within if kind == "within" else element)
    return v


def check_case(t: Target, entry: str, args, cap, warm_flag, history, rng_seed, stats):
    spec, ctl = t.spec, t.ctl
    ctl.init()
    for h in history:
        ctl.qp(*h)
    if cap is not None:
        ctl.max_iter = cap
    ctl.ws.warm_start = warm_flag
    before = ws_bytes(ctl)
    x, w, ud = args
    with np.errstate(over="ignore"):
        seen = np.concatenate([x, w, ud]).astype(t.ctl.dtype).astype(float)
    valid = bool(np.all(np.isfinite(seen)) and np.all(np.abs(seen) <= t.guard))
    u, st_ = call(ctl, entry, x, w, ud)
    what = f"{spec.name} ({t.real}) {entry}, cap {cap}, warm {warm_flag}: x={x!r} w={w!r} ud={ud!r}"
    assert st_ in STATUSES, f"{what}: status {st_}"
    assert np.all(np.isfinite(u)), f"{what}: output {u} (status {st_})"
    stats["cases"] += 1
    if not valid:
        stats["rejected"] += 1
        assert st_ == BAD_INPUT, f"{what}: invalid input gave status {st_}"
        assert np.array_equal(u, t.safe), f"{what}: output {u} is not u_ref clipped {t.safe}"
        assert ws_bytes(ctl) == before, f"{what}: the workspace changed"
    else:
        assert st_ >= 0, f"{what}: valid input gave status {st_}"
        stats[f"status{st_}"] += 1
        p = seen
        if entry == "explicit":
            K, k0 = t.data.G[: spec.nu], t.data.g0[: spec.nu]
            ref = K.astype(np.longdouble) @ p.astype(np.longdouble) + k0
            bound = 4 * (p.size + 2) * t.eps * (np.abs(K) @ np.abs(p) + np.abs(k0)) + 1e-300
            err = np.abs(u - np.asarray(ref, float))
            assert np.all(err <= bound), f"{what}: explicit {u} vs {ref} (bound {bound})"
            outside = bool(np.any(u < t.lo) or np.any(u > t.hi))
            assert st_ == (OUT_OF_BOUNDS if outside else 0), f"{what}: status {st_}, u {u}"
        else:
            plan = ctl.plan
            assert np.all(plan >= t.lo) and np.all(plan <= t.hi), f"{what}: plan outside the bounds"
            slack = t.tol * (1 + np.maximum(np.abs(t.lo), np.abs(t.hi)))
            assert np.all(u >= t.lo - slack) and np.all(u <= t.hi + slack), f"{what}: u {u} outside"
            if np.any(u < t.lo) or np.any(u > t.hi):
                stats["u_within_tolerance_outside"] += 1
            u_e, st_e = call(t.fresh, "explicit", x, w, ud)
            qp_law = entry == "qp" or spec.law is Law.QP
            if qp_law:
                if st_ == 0:
                    assert np.array_equal(u, u_e), f"{what}: status 0 but not the explicit move"
                else:
                    assert np.array_equal(u, plan[0]), f"{what}: output is not the plan's first move"
                if st_ in (0, 1):
                    H = t.data.qp.H
                    f = np.asarray(gradient_extended(t.data, p[: spec.nx],
                                                     p[spec.nx: spec.nx + spec.N * spec.ny],
                                                     p[spec.nx + spec.N * spec.ny:]), float)
                    r = kkt_residual(H, f, np.tile(t.lo, spec.N), np.tile(t.hi, spec.N), plan.ravel())
                    kkt_tol = 1e-8 if t.real == "double" else 1e-3
                    stats["worst_kkt"] = max(stats["worst_kkt"], r)
                    assert r <= kkt_tol, f"{what}: KKT residual {r:.3g} of the plan"
                if st_ == 2:
                    stats["capped"] += 1
            else:  # the explicit law: the explicit move clipped
                clipped = np.clip(u_e, t.lo, t.hi)
                assert np.array_equal(u, clipped), f"{what}: {u} is not clip({u_e})"
                assert st_ == (1 if not np.array_equal(clipped, u_e) else 0), what
    # the next plausible call solves normally, as a fresh controller does
    rng = np.random.default_rng(rng_seed)
    nxt = sample_instance(rng, spec, 0.5)
    ctl.max_iter = ctl.default_max_iter
    ctl.ws.warm_start = 1
    u1, st1 = call(ctl, "solve", *nxt)
    t.fresh.init()
    u2, st2 = call(t.fresh, "solve", *nxt)
    assert st1 >= 0 and st2 >= 0 and np.all(np.isfinite(u1)), f"{what}: next call status {st1}"
    rel = 1e-9 if t.real == "double" else 1e-4
    assert np.abs(u1 - u2).max() <= rel * (1 + np.abs(u2).max()), f"{what}: next call {u1} vs fresh {u2}"


def run_fuzz(ts, n_examples):
    stats = {"cases": 0, "rejected": 0, "status0": 0, "status1": 0, "status2": 0, "status3": 0,
             "capped": 0,
             "worst_kkt": 0.0, "u_within_tolerance_outside": 0}

    @settings(max_examples=n_examples, deadline=None, database=None, derandomize=True,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                     HealthCheck.filter_too_much, HealthCheck.large_base_example],
              print_blob=True)
    @given(st.data())
    def fuzz(data):
        t = data.draw(st.sampled_from(ts), label="controller")
        spec = t.spec
        entry = data.draw(st.sampled_from(["explicit", "qp", "solve"]), label="entry")
        seed = data.draw(st.integers(0, 2**32 - 1), label="seed")
        rng = np.random.default_rng(seed)
        x0, w0, ud0 = sample_instance(rng, spec, 1.0)
        args = tuple(vector(data.draw, t, b) for b in (x0, w0, ud0))
        cap = data.draw(st.one_of(st.none(), st.integers(0, t.ctl.default_max_iter)), label="cap")
        warm = data.draw(st.integers(0, 1), label="warm_start")
        history = [sample_instance(rng, spec, 2.0) for _ in range(data.draw(st.integers(0, 2)))]
        check_case(t, entry, args, cap, warm, history, seed + 1, stats)

    fuzz()
    return stats


def _summary(what, stats, record_property):
    for k, v in stats.items():
        record_property(f"fuzz_{what}_{k}", v)
    print(f"\nfuzz ({what}): {stats['cases']} cases, {stats['rejected']} rejected as bad input, "
          f"status 0/1/2/3: {stats['status0']}/{stats['status1']}/{stats['status2']}/"
          f"{stats['status3']}, worst KKT "
          f"residual {stats['worst_kkt']:.3g}, outputs beyond a bound within the solver "
          f"tolerance: {stats['u_within_tolerance_outside']}")


@pytest.mark.parametrize("precision", ["double", "float"])
def test_fuzz_entry_points(modules, shipped_module, shipped_cfg, precision, record_property):
    ts = targets(modules, shipped_module, shipped_cfg, precision)
    stats = run_fuzz(ts, EXAMPLES[precision])
    _summary(precision, stats, record_property)
    assert stats["cases"] >= EXAMPLES[precision] * 0.9
    # the mix reached both sides of the guard and both solver outcomes
    assert stats["rejected"] >= 0.1 * stats["cases"]
    assert stats["status0"] > 0 and stats["status1"] > 0
    assert stats["status3"] > 0  # explicit moves beyond a bound were reached and flagged


# ---- configs derived from the shipped one, through check, build and a compile ----------------
#
# Each example mutates the shipped config.toml (values replaced by odd numbers, strings,
# lists or tables, scaled, deleted, lists resized, controllers renamed, horizons changed), then
# runs `mpcgen check` (which compiles the C and solves sampled QPs) and, when check accepts
# it, `mpcgen build --no-compile`. Every config is either refused in one line
# `mpcgen: error: ...` with exit 2 or accepted by both, within the time bound of check;
# nothing escapes as a traceback. [sim] and [vehicle] mutations fly a short flight (the
# Python law) or are refused in one line. MPCGEN_FUZZ_CONFIGS / MPCGEN_FUZZ_SIMS set the
# number of examples (CI sizes below; docs/reliability.md gives a bigger run).

CONFIG_EXAMPLES = int(os.environ.get("MPCGEN_FUZZ_CONFIGS", "24"))
SIM_EXAMPLES = int(os.environ.get("MPCGEN_FUZZ_SIMS", "25"))


def _cli(argv) -> tuple[int, str]:
    from mpcgen.cli import main

    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            rc = main(argv)
        except SystemExit as e:
            rc = e.code
    return rc, err.getvalue()


def _one_line(rc, err, what):
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert rc == 2 and len(lines) == 1 and lines[0].startswith("mpcgen: error: "), (what, rc, err)


def _fuzz_settings(n):
    return settings(max_examples=n, deadline=None, database=None, derandomize=True,
                    suppress_health_check=list(HealthCheck), print_blob=True)


def test_fuzz_configs_through_check_build_and_compile(record_property, monkeypatch):
    stats = {"examples": 0, "accepted": 0, "refused": 0, "most_analysis_ops": 0.0}
    work = count_analysis_work(monkeypatch)
    refused_keys: dict = {}

    @_fuzz_settings(CONFIG_EXAMPLES)
    @given(mutations(st))
    def fuzz(changes):
        data = mutate(changes)
        with tempfile.TemporaryDirectory(prefix="mpcgen-fuzz-") as tmp:
            path = Path(tmp) / "fuzz.toml"
            path.write_text(toml_text(data))
            ops0 = work["ops"]
            rc, err = _cli(["check", str(path), "--samples", "20"])
            took = work["ops"] - ops0
            stats["examples"] += 1
            stats["most_analysis_ops"] = max(stats["most_analysis_ops"], float(f"{took:.3g}"))
            assert took <= analysis_work_bound(), (changes, took)
            if rc == 2:
                _one_line(rc, err, changes)
                stats["refused"] += 1
                key = err.split("mpcgen: error: ", 1)[1].split(":", 1)[0].split("[")[0]
                refused_keys[key] = refused_keys.get(key, 0) + 1
                return
            assert rc == 0 and "Traceback" not in err, (changes, rc, err)
            stats["accepted"] += 1
            rc, err = _cli(["build", str(path), "--out", str(Path(tmp) / "out"), "--no-compile"])
            assert rc == 0, (changes, rc, err)

    fuzz()
    for k, v in stats.items():
        record_property(f"fuzz_configs_{k}", v)
    print(f"\nfuzz (configs): {stats['examples']} mutated configs, {stats['accepted']} accepted "
          f"(checked, compiled, built), {stats['refused']} refused in one line; most analysis work "
          f"{stats['most_analysis_ops']:g} operations; refused keys {dict(sorted(refused_keys.items()))}")
    assert stats["examples"] >= CONFIG_EXAMPLES * 0.9
    assert stats["accepted"] > 0 and stats["refused"] > 0


SIM_KEYS = [k for k in SHIPPED.get("sim", {})] + [
    "physics_dt", "mocap_rate", "mocap_noise", "mocap_latency", "imu_angle_noise",
    "imu_rate_noise", "velocity_filter_hz", "gust_force", "gust_noise", "gust_tau", "gust_ramp",
    "gust_direction_deg", "wind_duration", "hover_current", "battery_soc0",
    "battery_thrust_exponent", "piv_rate", "takeoff_altitude", "lemniscate_altitude", "seed",
    "deadline_policy", "attitude_reference", "gust_intervals", "battery_compensation",
    "accel_noise", "rejoin_time"]
VEHICLE_KEYS = list(SHIPPED["vehicle"])


def test_fuzz_sim_settings_through_a_short_flight(record_property):
    """[sim] and [vehicle] values through the validator and a 0.4 s flight of each kind of
    controller (the Python law, the PIV baseline) in a drawn scenario."""
    from firmware_sim.run import run_flight
    from mpcgen.config import ConfigError, parse

    stats = {"examples": 0, "flown": 0, "refused": 0, "refused_at_flight": 0}
    value = st.one_of(st.sampled_from(ODD_NUMBERS_SIM), st.floats(-1e3, 1e3),
                      st.integers(-5, 10**6), st.booleans(),
                      st.sampled_from(("late", "hold", "count", "held", "x")))
    defaults = {**{f.name: f.default for f in dataclasses.fields(SimSettings)},
                **{f.name: f.default for f in dataclasses.fields(Vehicle)}}
    mild = st.sampled_from((0.0, 0.3, 0.5, 0.9, 1.1, 2.0, 3.0))
    change = st.one_of(  # a default scaled (mostly valid), or an odd value (mostly refused)
        st.tuples(st.sampled_from(("sim", "vehicle")), st.sampled_from(sorted(set(SIM_KEYS))),
                  mild.map(lambda f: ("scale", f))),
        st.tuples(st.just("sim"), st.sampled_from(sorted(set(SIM_KEYS))), value),
        st.tuples(st.just("vehicle"), st.sampled_from(VEHICLE_KEYS),
                  st.one_of(value, st.lists(value, min_size=3, max_size=4))))

    @_fuzz_settings(SIM_EXAMPLES)
    @given(st.lists(change, min_size=1, max_size=3),
           st.sampled_from(("helix", "lemniscate", "wind")), st.sampled_from(("mpc", "piv_stock")))
    def fuzz(changes, scenario, controller):
        data = mutate([])
        for table, key, v in changes:
            if isinstance(v, tuple):  # scale the key's default (of [sim] or [vehicle])
                table = "vehicle" if key in VEHICLE_KEYS else "sim"
                v = _scale(defaults.get(key), v[1])
                if v is None:
                    continue
            data.setdefault(table, {})[key] = v
        stats["examples"] += 1
        try:
            cfg = parse(data, name="fuzz")
        except ConfigError as e:
            assert "\n" not in str(e)
            stats["refused"] += 1
            return
        try:
            log = run_flight(cfg, scenario, controller, duration=0.4, law="python")
        except ConfigError as e:  # a period the physics step does not divide, say
            assert "\n" not in str(e)
            stats["refused_at_flight"] += 1
            return
        assert log.sim_s > 0 or log.crashed_t is not None, changes
        stats["flown"] += 1

    fuzz()
    for k, v in stats.items():
        record_property(f"fuzz_sims_{k}", v)
    print(f"\nfuzz (sim settings): {stats['examples']} examples, {stats['flown']} flown, "
          f"{stats['refused']} refused by the validator, {stats['refused_at_flight']} refused "
          "in one line when flying")
    assert stats["flown"] > 0 and stats["refused"] > 0


def _scale(v, f):
    if isinstance(v, bool) or not isinstance(v, (int, float, tuple)):
        return None
    if isinstance(v, tuple):
        return [_scale(e, f) for e in v] if all(isinstance(e, (int, float)) for e in v) else None
    return type(v)(v * f) if isinstance(v, float) else int(v * f)


ODD_NUMBERS_SIM = (0, -1, 1, 0.0, -0.0, 1e-300, 1e300, float("nan"), float("inf"), 0.004,
                   0.001, 1 / 600, 0.005, 1e-4, 120.0, 200.0, 7.0, 0.5, 1e6, 2**31, 30.0)
