"""Runtime guards of the generated C, through the public API only.

tests/test_codegen.py already checks the xy controller's qp/solve/explicit with NaN, ±Inf
and 1e7 at index 1 of x, w or u^d, the altitude safe output, and an iteration cap of 1 on
attitude. This file extends that to every entry point of every controller of the shipped
config, in double and in float, for both laws and both data routes ("speed", "size"):

- NaN (both signs), ±Inf, the next value above the guard and values far beyond it, at the
  first, a middle and the last entry of each of x, w and u^d: status exactly BAD_INPUT, the
  output buffer overwritten with u_ref clipped, the workspace byte for byte unchanged, and
  the next good call bit for bit what a twin controller that never saw the bad call returns;
- the guard itself (|v| = guard) and subnormals are accepted and solved;
- overflow inside the solver (a controller whose guard admits 1e308) is NUMERICAL_ERROR with
  the safe output and a reset workspace, never a NaN reported as solved;
- iteration caps: every cap below the iterations a solve needs gives MAX_ITER_REACHED with a
  feasible plan whose first move is the output; a cap equal to them changes nothing;
- init makes a workspace filled with garbage usable.
"""

from __future__ import annotations

import copy
import subprocess
import sys
import tomllib
import warnings
import zlib
from pathlib import Path

import numpy as np
import pytest

from helpers import sample_instance
from mpcgen.build import build_extension, load_extension
from mpcgen.codegen import generate
from mpcgen.config import parse
from mpcgen.laws import OUT_OF_BOUNDS, law_data
from mpcgen.runtime import CController, compile_config

pytestmark = pytest.mark.slow  # its module fixture compiles every variant of the shipped controllers

ROOT = Path(__file__).resolve().parent.parent
SHIPPED_TOML = tomllib.loads((ROOT / "config.toml").read_text())
SHIPPED_NAMES = tuple(SHIPPED_TOML["controllers"])

BAD_INPUT, NUMERICAL_ERROR, MAX_ITER_REACHED = -1, -2, 2

# Every shipped controller as shipped, on the "size" data route, and with the explicit law.
VARIANTS = {"": {}, "_size": {"optimize": "size"}, "_expl": {"law": "explicit"}}
GUARDED = tuple(n + v for n in SHIPPED_NAMES for v in VARIANTS)
QP_CONTROLLERS = tuple(n + v for n in SHIPPED_NAMES for v in ("", "_size"))
PRECISIONS = ("double", "float")

# A controller whose guard lets inputs overflow the gain products (double build only): its
# gains reach 2e3 with both signs, so inputs near 1.7e308 give +Inf and -Inf terms (NaN).
HUGE_GUARD = {
    "Ts": 0.01, "N": 5, "Q": [1e4], "R": [1e-3], "u_min": [-2.0], "u_max": [2.0],
    "input_guard": 1.7e308,
    "model": {"A": [[0.0, 1.0], [9.0, 0.0]], "B": [[0.0], [1.0]], "C": [[1.0, 0.0]]},
}


def guard_config(precision: str):
    """The shipped controllers in all VARIANTS (plus the huge-guard one in double)."""
    ctl = {}
    for name, table in SHIPPED_TOML["controllers"].items():
        for suffix, change in VARIANTS.items():
            t = copy.deepcopy(table)
            t.update(change)
            ctl[name + suffix] = t
    if precision == "double":
        ctl["huge"] = copy.deepcopy(HUGE_GUARD)
        ctl["huge_expl"] = dict(copy.deepcopy(HUGE_GUARD), law="explicit")
    data = {"name": f"guards_{precision}", "vehicle": SHIPPED_TOML["vehicle"], "controllers": ctl}
    return parse(data, name=data["name"])


_CHILD = "import sys; from mpcgen.build import build_extension; build_extension(sys.argv[1], sys.argv[2])"


def guard_modules(base: Path):
    """{precision: (cfg, module)} of the guard configs, compiled concurrently into ``base``
    (a second call with the same ``base`` reuses the compiled extensions)."""
    out, dirs = {}, {}
    for prec in PRECISIONS:
        cfg = guard_config(prec)
        src, ext = base / prec / "src", base / prec / "ext"
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # PrecisionWarning: altitude in float
            generate(cfg, src, precision=prec)
        dirs[prec] = (cfg, src, ext)
    procs = [subprocess.Popen([sys.executable, "-c", _CHILD, str(s), str(e)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
             for _, s, e in dirs.values()]
    for p in procs:
        p.wait()
    for prec, (cfg, src, ext) in dirs.items():
        out[prec] = (cfg, load_extension(build_extension(src, ext)))
    return out


@pytest.fixture(scope="module")
def modules(tmp_path_factory):
    return guard_modules(tmp_path_factory.getbasetemp() / "mpcgen-guard-builds")


# ---- helpers ---------------------------------------------------------------------------------


def ws_bytes(ctl: CController) -> bytes:
    return bytes(ctl.ffi.buffer(ctl.ws))


def cast(ctl: CController, values) -> np.ndarray:
    """``values`` in the controller's real type (huge doubles become ±Inf in float)."""
    with np.errstate(over="ignore"):
        return np.ascontiguousarray(np.asarray(values, dtype=np.float64).astype(ctl.dtype))


def call(ctl: CController, entry: str, x, w, ud, sentinel: float = 1234.5):
    """Call ``NAME_<entry>`` with buffers of exactly the documented sizes; the output buffer
    starts as ``sentinel`` so that a safe output that was not written shows."""
    ffi, lib = ctl.ffi, ctl.lib
    bufs = [cast(ctl, a) for a in (x, w, ud)]
    for b, n in zip(bufs, (ctl.nx, ctl.N * ctl.ny, ctl.nu)):
        assert b.size == n
    u = np.full(ctl.nu, sentinel, dtype=ctl.dtype)
    ptrs = [ffi.from_buffer(f"{ctl.real}[]", b) for b in bufs + [u]]
    fn = getattr(lib, f"{ctl.name}_{entry}")
    st = fn(*ptrs) if entry == "explicit" else fn(ctl.ws, *ptrs)
    return u.astype(np.float64), st


def same(a, b) -> bool:
    """Two (u, status) results bit for bit equal."""
    return a[1] == b[1] and np.array_equal(a[0], b[0])


def box(spec, ctl: CController):
    """The bounds as the build represents them: in a float build rounded inward to floats,
    so that the box never widens (a float nearest to 0.7853981633974483 lies outside it)."""
    lo, hi = cast(ctl, spec.u_min), cast(ctl, spec.u_max)
    if lo.dtype == np.float32:
        lo = np.where(lo.astype(float) < spec.u_min, np.nextafter(lo, np.float32(np.inf)), lo)
        hi = np.where(hi.astype(float) > spec.u_max, np.nextafter(hi, np.float32(-np.inf)), hi)
        assert np.all(lo.astype(float) >= spec.u_min) and np.all(hi.astype(float) <= spec.u_max)
    return lo.astype(float), hi.astype(float)


def safe_output(spec, ctl: CController) -> np.ndarray:
    return cast(ctl, np.clip(spec.u_ref, spec.u_min, spec.u_max)).astype(float)


def good_inputs(spec, rng, scale: float = 1.0):
    x, w, ud = sample_instance(rng, spec, scale)
    return x, w, ud


def saturating_inputs(spec, rng, ctl, tries: int = 200):
    """Inputs for which a cold QP solve ends with bounds active (a warm start worth keeping)."""
    for k in range(tries):
        x, w, ud = good_inputs(spec, rng, 0.5 + 0.05 * k)
        ctl.init()
        _, st = ctl.qp(x, w, ud)
        if st == 1:
            return x, w, ud
    raise AssertionError(f"{spec.name}: no instance with active bounds found")


def bad_values(ctl: CController, guard: float):
    g = ctl.dtype(guard)
    above = float(np.nextafter(g, ctl.dtype(np.inf)))
    vals = [np.nan, float(np.copysign(np.nan, -1.0)), np.inf, -np.inf, above, -above]
    vals += [1e300, -1.7976931348623157e308] if ctl.real == "double" else [1e30, -3.4028235e38]
    return vals


def positions(n: int):
    return sorted({0, n // 2, n - 1})


# ---- non-finite and absurd inputs ------------------------------------------------------------


@pytest.mark.parametrize("where", ["x", "w", "ud"])
@pytest.mark.parametrize("entry", ["explicit", "qp", "solve"])
@pytest.mark.parametrize("name", GUARDED)
@pytest.mark.parametrize("precision", PRECISIONS)
def test_bad_input_is_rejected_with_safe_output_and_untouched_workspace(
        modules, precision, name, entry, where):
    cfg, mod = modules[precision]
    spec = cfg.controllers[name]
    ctl, twin = CController(mod, name), CController(mod, name)
    rng = np.random.default_rng(zlib.crc32(f"{precision} {name} {entry} {where}".encode()))
    warm = saturating_inputs(spec, rng, ctl)
    safe = safe_output(spec, ctl)
    tried = 0
    for value in bad_values(ctl, spec.input_guard):
        for pos in positions({"x": spec.nx, "w": spec.N * spec.ny, "ud": spec.nu}[where]):
            # the same good history on both controllers
            for c in (ctl, twin):
                c.init()
                c.qp(*warm)
            before = ws_bytes(ctl)
            assert before == ws_bytes(twin)
            args = dict(zip(("x", "w", "ud"), (a.copy() for a in good_inputs(spec, rng))))
            args[where][pos] = value
            u, st = call(ctl, entry, args["x"], args["w"], args["ud"])
            what = f"{name} {entry}: {where}[{pos}] = {value!r}"
            assert st == BAD_INPUT, f"{what}: status {st}"
            assert np.array_equal(u, safe), f"{what}: output {u}, expected u_ref clipped {safe}"
            assert ws_bytes(ctl) == before, f"{what}: the workspace changed"
            # the next good call: exactly what the undisturbed twin returns
            nxt = good_inputs(spec, rng)
            u1, st1 = call(ctl, entry, *nxt)
            u2, st2 = call(twin, entry, *nxt)
            assert st1 == st2 and st1 >= 0, f"{what}: next call status {st1} (twin {st2})"
            assert np.array_equal(u1, u2) and np.all(np.isfinite(u1)), f"{what}: next call {u1} vs {u2}"
            assert ws_bytes(ctl) == ws_bytes(twin), f"{what}: next call left another workspace"
            tried += 1
    assert tried >= 8


@pytest.mark.parametrize("entry", ["explicit", "qp", "solve"])
@pytest.mark.parametrize("precision", PRECISIONS)
def test_every_entry_bad_everywhere_at_once(modules, precision, entry):
    """All entries NaN, or all +Inf: still the safe output, on every controller."""
    cfg, mod = modules[precision]
    for name in GUARDED:
        spec = cfg.controllers[name]
        ctl = CController(mod, name)
        before = ws_bytes(ctl)
        for value in (np.nan, np.inf):
            u, st = call(ctl, entry, np.full(spec.nx, value), np.full(spec.N * spec.ny, value),
                         np.full(spec.nu, value))
            assert st == BAD_INPUT and np.array_equal(u, safe_output(spec, ctl)), (name, value, st, u)
            assert ws_bytes(ctl) == before


# ---- values that must be accepted ----------------------------------------------------------


def _check_solved(spec, ctl, entry, u, st, what):
    assert np.all(np.isfinite(u)), f"{what}: output {u}"
    if entry == "explicit":  # the explicit first move is not clipped (the paper's law) ...
        lo, hi = box(spec, ctl)
        outside = np.any(u < lo) or np.any(u > hi)  # ... and its status says when it is outside
        assert st == (OUT_OF_BOUNDS if outside else 0), f"{what}: status {st}, output {u}"
    else:
        assert st in (0, 1, 2), f"{what}: status {st}"
        lo, hi = box(spec, ctl)
        tol = 1e-10 if ctl.real == "double" else 1e-6  # see test_planted_qp: u vs tolerance
        assert np.all(u >= lo - tol * (1 + np.abs(lo))) and np.all(u <= hi + tol * (1 + np.abs(hi))), \
            f"{what}: output {u} outside [{lo}, {hi}]"
        plan = ctl.plan
        assert np.all(plan >= lo) and np.all(plan <= hi), f"{what}: plan outside the bounds"


@pytest.mark.parametrize("entry", ["explicit", "qp", "solve"])
@pytest.mark.parametrize("precision", PRECISIONS)
def test_values_at_the_guard_are_accepted(modules, precision, entry):
    cfg, mod = modules[precision]
    for name in GUARDED:
        spec = cfg.controllers[name]
        ctl = CController(mod, name)
        rng = np.random.default_rng(7)
        for where in ("x", "w", "ud"):
            for sign in (1.0, -1.0):
                args = dict(zip(("x", "w", "ud"), (a.copy() for a in good_inputs(spec, rng))))
                args[where][0] = sign * spec.input_guard  # |v| == guard: not absurd
                ctl.init()
                u, st = call(ctl, entry, args["x"], args["w"], args["ud"])
                _check_solved(spec, ctl, entry, u, st, f"{name} {entry}: {where}[0] = guard")


@pytest.mark.parametrize("entry", ["explicit", "qp", "solve"])
@pytest.mark.parametrize("precision", PRECISIONS)
def test_subnormal_inputs_are_accepted_and_act_as_zero(modules, precision, entry):
    cfg, mod = modules[precision]
    tiny = (5e-324, -5e-324, 2.2250738585072009e-308) if precision == "double" else \
        (1.4e-45, -1.4e-45, 1.1754942e-38)
    for name in GUARDED:
        spec = cfg.controllers[name]
        ctl = CController(mod, name)
        x0, w0 = np.zeros(spec.nx), np.zeros(spec.N * spec.ny)
        ud0 = np.clip(spec.u_ref, spec.u_min, spec.u_max)
        ctl.init()
        u_ref, st_ref = call(ctl, entry, x0, w0, ud0)
        assert st_ref >= 0
        for where in ("x", "w", "ud"):
            for v in tiny:
                args = {"x": x0.copy(), "w": w0.copy(), "ud": ud0.copy()}
                args[where][:] = np.where(args[where] == 0.0, v, args[where])  # the zeros
                ctl.init()
                u, st = call(ctl, entry, args["x"], args["w"], args["ud"])
                what = f"{name} {entry}: subnormal {v!r} in {where}"
                _check_solved(spec, ctl, entry, u, st, what)
                scale = 1.0 + np.abs(u_ref).max()
                assert np.abs(u - u_ref).max() <= 1e-12 * scale, f"{what}: {u} vs {u_ref}"


# ---- overflow inside the solver ----------------------------------------------------------


NAN_WARM_BUG = (
    "BUG (templates/solver.c, cfg_block_qp): when the unconstrained optimum is NaN (gain "
    "products overflowed) and the warm start has every bound of a block active, the NaN "
    "multipliers pass the dual-feasibility test (s_nu < most is false for NaN) and every z "
    "is set to its bound, so the stale warm-start plan is returned as SOLVED_ACTIVE (1) "
    "after 0 iterations instead of NUMERICAL_ERROR"
)


def test_explicit_law_plan_that_overflows_beyond_the_first_move_is_a_numerical_error(modules):
    """The explicit law's solve clips the whole unconstrained plan: a move beyond the first
    that overflows to +-Inf must not be clipped into a plausible bound (it was, before).
    One input is set so that the largest gain of that input overflows while the first move's
    gain of it does not (chosen from the Python gains, independently of the C)."""
    cfg, mod = modules["double"]
    spec = cfg.controllers["huge_expl"]
    d = law_data(spec, cfg.vehicle)
    ctl = CController(mod, "huge_expl")
    G = np.abs(d.G)
    # a parameter the first move reads, with a later gain above its own and large enough
    # (> 1.2) that an input within the guard overflows it
    ok = (G[0] > 0) & (G.max(axis=0) > 1.2)
    ratio = np.where(ok, G.max(axis=0) / np.where(ok, G[0], 1.0), 0.0)
    j = int(np.argmax(ratio))
    assert ratio[j] > 1.3, "no parameter with a later gain well above the first move's"
    v = np.finfo(float).max / G[:, j].max() * 1.1  # the largest term: 1.1 DBL_MAX, so Inf
    assert v <= spec.input_guard and G[0, j] * v < 0.9 * np.finfo(float).max
    p = np.zeros(d.n_param)
    p[j] = v
    x, w, ud = p[: spec.nx], p[spec.nx: spec.nx + spec.N * spec.ny], p[spec.nx + spec.N * spec.ny:]
    ctl.init()
    u_e, st_e = call(ctl, "explicit", x, w, ud)
    assert st_e == OUT_OF_BOUNDS and np.all(np.isfinite(u_e))  # the first move is finite
    u, st = call(ctl, "solve", x, w, ud)
    assert st == NUMERICAL_ERROR, f"status {st}, output {u}, plan {ctl.plan.ravel()}"
    assert np.array_equal(u, safe_output(spec, ctl))


@pytest.mark.parametrize("entry, warm", [
    ("explicit", None), ("qp", "none"), ("solve", "none"), ("qp", "partial"),
    ("solve", "partial"),
    pytest.param("qp", "all"),
    pytest.param("solve", "all"),
])
def test_overflow_in_the_solver_is_a_numerical_error_never_a_nan(modules, entry, warm):
    """Inputs within a guard of 1.7e308 overflow the gain products (+Inf and -Inf terms:
    NaN): status NUMERICAL_ERROR, the safe output, a reset workspace; the next call solves
    as a fresh controller does. ``warm``: the bounds active before the call (none; some;
    every one, where the warm start alone would fix every move)."""
    cfg, mod = modules["double"]
    spec = cfg.controllers["huge"]
    ctl, fresh = CController(mod, "huge"), CController(mod, "huge")
    safe = safe_output(spec, ctl)
    history = {None: None, "none": [0.0, 0.0], "partial": [0.003, 0.0], "all": [0.5, 0.0]}[warm]
    rng = np.random.default_rng(11)
    for big in (1e306, 1.7e308):
        for sign in (1.0, -1.0):
            ctl.init()
            if history is not None:
                ctl.qp(np.array(history), np.zeros(5), np.zeros(1))
                n_active = int(np.count_nonzero(ctl.active)) if hasattr(ctl.ws, "active") else None
                if n_active is not None:
                    assert (n_active == 0) == (warm == "none")
                    assert (n_active == spec.N) == (warm == "all"), (warm, ctl.active)
            ctl.max_iter = 7
            u, st = call(ctl, entry, np.full(2, sign * big), np.full(5, sign * big),
                         np.array([sign * big]))
            what = f"huge {entry}, inputs {sign * big:g}, warm start {warm}"
            assert st == NUMERICAL_ERROR, f"{what}: status {st}, output {u}, plan {ctl.plan.ravel()}"
            assert np.array_equal(u, safe), f"{what}: output {u}"
            if entry != "explicit":  # the workspace is reset (as by init)
                assert ctl.max_iter == ctl.default_max_iter and ctl.ws.warm_start == 1
                assert ctl.iterations == 0
                np.testing.assert_array_equal(ctl.plan, np.tile(safe, (spec.N, 1)))
            nxt = good_inputs(spec, rng)
            u1, st1 = call(ctl, entry, *nxt)
            assert st1 >= 0 and np.all(np.isfinite(u1)), what
            fresh.init()
            assert same(call(fresh, entry, *nxt), (u1, st1)), what
            if entry != "explicit":
                assert np.array_equal(ctl.plan, fresh.plan), what


# ---- iteration caps ------------------------------------------------------------------------


@pytest.mark.parametrize("name", QP_CONTROLLERS)
@pytest.mark.parametrize("precision", PRECISIONS)
def test_iteration_caps_give_status_2_and_a_feasible_plan(modules, precision, name):
    cfg, mod = modules[precision]
    spec = cfg.controllers[name]
    ctl = CController(mod, name)
    lo, hi = box(spec, ctl)
    rng = np.random.default_rng(3)
    rel = 1e-9 if precision == "double" else 1e-4
    instances = 0
    for k in range(300):
        x, w, ud = good_inputs(spec, rng, 0.5 + 0.02 * k)
        ctl.init()
        u_full, st_full = ctl.qp(x, w, ud)
        iters, plan_full = ctl.iterations, ctl.plan
        if st_full != 1 or iters < 2:
            continue
        instances += 1
        for cap in range(0, iters):
            for warm in (False, True):
                ctl.init()
                if warm:  # a warm start from an unrelated solve
                    ctl.qp(*good_inputs(spec, rng, 1.0))
                ctl.max_iter = cap
                u, st = ctl.qp(x, w, ud)
                what = f"{name}: cap {cap} of {iters} iterations, warm {warm}"
                if not warm:
                    assert st == MAX_ITER_REACHED, f"{what}: status {st}"
                else:  # a warm start may need fewer iterations
                    assert st in (1, MAX_ITER_REACHED), f"{what}: status {st}"
                assert ctl.iterations <= cap, what
                plan = ctl.plan
                assert np.all(np.isfinite(plan)) and np.all(plan >= lo) and np.all(plan <= hi), what
                assert np.array_equal(u, plan[0]), f"{what}: output is not the plan's first move"
                # restoring the cap solves normally, warm-started from the capped active set
                ctl.max_iter = ctl.default_max_iter
                u2, st2 = ctl.qp(x, w, ud)
                assert st2 == 1, f"{what}: then status {st2}"
                assert np.abs(ctl.plan - plan_full).max() <= rel * (1 + np.abs(plan_full).max()), what
        ctl.init()
        ctl.max_iter = iters  # exactly enough: nothing changes
        u, st = ctl.qp(x, w, ud)
        assert st == st_full and np.array_equal(u, u_full) and np.array_equal(ctl.plan, plan_full)
        if instances >= 4:
            break
    assert instances >= 1, f"{name}: no instance needing 2 or more iterations"


@pytest.mark.parametrize("precision", PRECISIONS)
def test_explicit_law_ignores_the_iteration_cap(modules, precision):
    cfg, mod = modules[precision]
    for name in SHIPPED_NAMES:
        spec = cfg.controllers[name + "_expl"]
        a, b = CController(mod, spec.name), CController(mod, spec.name)
        b.max_iter = 0
        rng = np.random.default_rng(5)
        for _ in range(20):
            args = good_inputs(spec, rng, 2.0)
            ua, sa = a.solve(*args)
            ub, sb = b.solve(*args)
            assert sa == sb and sa in (0, 1) and np.array_equal(ua, ub)


# ---- init ----------------------------------------------------------------------------------


@pytest.mark.parametrize("precision", PRECISIONS)
def test_init_makes_a_garbage_workspace_usable(modules, precision):
    cfg, mod = modules[precision]
    for name in GUARDED:
        spec = cfg.controllers[name]
        ctl, fresh = CController(mod, name), CController(mod, name)
        for fill in (b"\xff", b"\x7f", b"\x00"):  # NaN patterns, huge values, zeros
            size = len(ctl.ffi.buffer(ctl.ws))
            ctl.ffi.memmove(ctl.ws, fill * size, size)
            ctl.init()
            assert ctl.max_iter == ctl.default_max_iter and ctl.ws.warm_start == 1
            assert ctl.iterations == 0
            np.testing.assert_array_equal(ctl.plan, np.tile(safe_output(spec, ctl), (spec.N, 1)))
            fresh.init()
            rng = np.random.default_rng(9)
            for _ in range(3):
                args = good_inputs(spec, rng, 1.5)
                assert same(call(ctl, "solve", *args), call(fresh, "solve", *args)), name
                assert np.array_equal(ctl.plan, fresh.plan), f"{name}: plan after garbage + init"


# ---- genuine bugs found by these tests (xfail until fixed) --------------------------------


def test_float_build_with_a_guard_beyond_float_range_compiles(tmp_path):
    t = copy.deepcopy(HUGE_GUARD)
    t["input_guard"] = 1e39
    cfg = parse({"name": "bigguard", "controllers": {"bigguard": t}}, name="bigguard")
    mod = compile_config(cfg, tmp_path, precision="float")
    ctl = CController(mod, "bigguard")
    u, st = ctl.qp([0.1, 0.0], np.zeros(5), [0.0])
    assert st >= 0 and np.all(np.isfinite(u))
    u, st = ctl.qp([np.inf, 0.0], np.zeros(5), [0.0])
    assert st == BAD_INPUT


def test_float_build_saturates_within_the_configured_bounds(modules):
    cfg, mod = modules["float"]
    outside = []
    for name in GUARDED:
        spec = cfg.controllers[name]
        ctl = CController(mod, name)
        for sign in (1.0, -1.0):
            for scale in (3.0, 10.0):
                x, w, ud = good_inputs(spec, np.random.default_rng(1), 0.0)
                x = x + sign * scale * np.ones(spec.nx)
                ctl.init()
                u, st = ctl.solve(x, w, ud)
                if st >= 0 and (np.any(u < spec.u_min) or np.any(u > spec.u_max)):
                    outside.append((name, sign * scale, u.tolist(), spec.u_min.tolist(), spec.u_max.tolist()))
    assert not outside, outside
