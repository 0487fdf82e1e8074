"""Whatever the validator accepts, the commands handle: configs at the edges of what is valid.

Each case is the shipped config with a few values changed, each one a config the validator
accepted before and ``mpcgen check`` then failed on with a traceback, or ran for minutes.
``check`` must now end with exit 0 and either the cascade analysis or one line saying why
there is none, within the analysis's work bound (counted in operations, not seconds). Names
next to the refused ones compile; a float build of a point box (u_min == u_max) keeps its
output in the box; a double build warns where its conditioning makes the solver inaccurate,
and a float build whose data overflows the float range is refused.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from config_variants import DELETE, SHIPPED, variant, write

from helpers import analysis_work_bound, count_analysis_work
from mpcgen.cli import main
from mpcgen.codegen import generate
from mpcgen.config import ConfigError, parse
from mpcgen.precision import PrecisionWarning
from mpcgen.runtime import CController, compile_config

XY_ONLY = {"name": "xyonly", "vehicle": SHIPPED["vehicle"],
           "controllers": {"xy": SHIPPED["controllers"]["xy"]}}

CHECK_CASES = [
    pytest.param(variant({"cascade": DELETE}), "'xy' drives no plant input", id="no-cascade"),
    pytest.param(XY_ONLY, "'xy' drives no plant input", id="xy-only"),
    pytest.param(variant({"controllers.xy.Ts": 0.0505}), "not a multiple", id="xy-Ts-0.0505"),
    pytest.param(variant({"analysis.resolution": 0.0007}), "not a multiple", id="resolution-0.0007"),
    pytest.param(variant({"vehicle.motor_tau": 1e-300}), "2: vehicle.motor_tau", id="motor_tau-1e-300"),
    pytest.param(variant({"vehicle.inertia": [1e-300, 0.0134, 0.023]}), "2: vehicle.inertia[0]",
                 id="inertia-1e-300"),
    pytest.param(variant({"controllers.altitude.Ts": 0.997}), "common period", id="Ts-0.997"),
    pytest.param(variant({"controllers.xy.Ts": 0.049}), "common period", id="Ts-0.049"),
    pytest.param(variant({"controllers.attitude.Ts": 0.041}), "common period", id="Ts-0.041"),
    pytest.param(variant({"analysis.resolution": 1e-6}), "common period", id="resolution-1e-6"),
    pytest.param(variant({"controllers.attitude.N": 40, "controllers.xy.N": 60,
                          "controllers.altitude.N": 100}), None, id="largest-horizons"),
]

# the cases that reach the cascade analysis take a minute each on a busy host: slow
CHECK_CASES = [p if p.values[1] and p.values[1].startswith("2: ")
               else pytest.param(*p.values, marks=(*p.marks, pytest.mark.slow), id=p.id) for p in CHECK_CASES]


@pytest.mark.parametrize(("data", "why"), CHECK_CASES)
def test_check_ends_cleanly_on_accepted_configs(tmp_path, capsys, monkeypatch, data, why):
    path = write(tmp_path, data)
    work = count_analysis_work(monkeypatch)
    rc = main(["check", str(path), "--samples", "100"])
    out, err = capsys.readouterr()
    assert work["ops"] <= analysis_work_bound(), f"the analysis did {work['ops']:.3g} operations"
    if why and why.startswith("2: "):  # now refused by the validator, in one line
        assert rc == 2 and err.startswith("mpcgen: error: " + why[3:]) and len(err.splitlines()) == 1
        return
    assert rc == 0 and "Traceback" not in err, err
    if why is None:
        assert "spectral radius" in out and "QP work bound" in out
    else:
        line = next(ln for ln in out.splitlines() if ln.startswith("no cascade analysis: "))
        assert why in line, line
        assert "QP work bound" in out


_SMALL = {"Ts": 0.1, "N": 3, "Q": [1.0], "R": [0.1], "u_min": [-1.0], "u_max": [1.0],
          "model": {"A": [[0.0, 1.0], [0.0, 0.0]], "B": [[0.0], [1.0]], "C": [[1.0, 0.0]]}}


@pytest.mark.slow
def test_names_next_to_the_refused_ones_compile_and_solve(tmp_path):
    """The refused patterns are exactly the colliding ones: their neighbours build."""
    names = ["q", "Ctl_x", "q_blockx", "q_x", "ctl", "a", "a_b0", "a_qp", "x", "x_max", "n" * 64]
    cfg = parse({"name": "q", "controllers": {n: _SMALL for n in names}}, name="q")
    mod = compile_config(cfg, tmp_path)
    for n in names:
        u, st = CController(mod, n).solve([1.0, 0.0], [0.0] * 3, [0.0])
        assert st in (0, 1) and -1.0 <= u[0] < 0.0, (n, u, st)  # pushes back towards 0


def test_refused_names_are_refused_by_the_config_check():
    for n in ("q_solver", "q_block", "q_blocks", "cfg", "CFG", "cfg_x", "ctl_x", "n" * 65):
        with pytest.raises(ConfigError):
            parse({"name": "q", "controllers": {n: _SMALL}}, name="q")


def test_float_build_of_a_point_box_stays_in_the_box(tmp_path):
    """u_min == u_max = 0.1 (not a float): rounding each end inward inverted the box, and every
    output was status 1 and outside it. Both ends are now the float nearest 0.1."""
    ctl = dict(_SMALL, u_min=[0.1], u_max=[0.1], u_ref=[0.1])
    cfg = parse({"name": "point", "controllers": {"c": ctl}}, name="point")
    c = CController(compile_config(cfg, tmp_path, precision="float"), "c")
    f = float(np.float32(0.1))
    rng = np.random.default_rng(0)
    for _ in range(50):
        for entry in (c.solve, c.qp):
            u, st = entry(rng.normal(size=2), rng.normal(size=3), [0.1])
            assert u[0] == f and st in (0, 1), (u, st)


def test_double_build_warns_where_the_solver_is_inaccurate(tmp_path):
    """An unstable model over a long horizon: kappa(H) ~ 3e9 warns on the size route (its
    measured error there reaches 1e-3), not on the speed route."""
    ctl = dict(_SMALL, Ts=0.5, N=60, R=[1e-6], model={"A": [[0.3]], "B": [[1.0]], "C": [[1.0]]})
    for route, warns in (("size", True), ("speed", False)):
        cfg = parse({"name": "ill", "controllers": {"c": dict(ctl, optimize=route)}}, name="ill")
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            generate(cfg, tmp_path / route)
        got = [str(w.message) for w in caught if issubclass(w.category, PrecisionWarning)]
        assert bool(got) == warns, got
        if warns:
            assert "kappa(H) = 3.38e+09 is above 1e+07" in got[0]


def test_float_build_beyond_the_float_range_is_refused(tmp_path):
    cfg = parse({"name": "big", "controllers": {"c": dict(_SMALL, Q=[1e200], R=[1e199])}},
                name="big")
    generate(cfg, tmp_path / "d")  # double holds it
    with pytest.raises(ConfigError, match="float range"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            generate(cfg, tmp_path / "f", precision="float")


def test_float_warning_does_not_contradict_itself():
    """kappa(H) = 168 was reported as 'kappa * 2^-24 = 1e-05 > 1e-5'."""
    from config_variants import ROOT

    from mpcgen.config import load
    from mpcgen.laws import all_law_data
    from mpcgen.precision import precision_warning

    d = all_law_data(load(ROOT / "config.toml"))["attitude"]
    text = precision_warning(d, "float")
    assert text and "1e-05 > 1e-5" not in text and f"{d.cond_H:.4g} is above 167.8" in text, text


def _planted_errors(tmp_path, route: str, kappas, sizes=(12, 30), qps: int = 40):
    """Worst relative error of the plan against planted optima, per kappa (tests/test_planted_qp)."""
    import test_planted_qp as tp

    rng = np.random.default_rng(11)
    controllers, planted = {}, []
    for i, kap in enumerate(kappas):
        for n in sizes:
            H = tp.planted_hessian(rng, n, kap, 1, float(10.0 ** rng.uniform(-2, 2)))
            lb, ub = tp.planted_box(rng, n, "centred", 0, False)
            name = f"k{i}n{n}"
            controllers[name] = {
                "Ts": 0.1, "N": 1, "Q": [0.0], "R": (H / 2).tolist(), "u_min": lb.tolist(),
                "u_max": ub.tolist(), "u_ref": ((lb + ub) / 2).tolist(), "input_guard": 1e300,
                "optimize": route, "qp_max_iter": 1000,
                "model": {"A": [[0.0]], "B": [[0.0] * n], "C": [[1.0]]}}
            planted.append((kap, tp.Planted(name, H, lb, ub, kap, 1, 1.0)))
    cfg = parse({"name": f"kappa_{route}", "controllers": controllers}, name="k")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PrecisionWarning)
        mod = compile_config(cfg, tmp_path / route)
    worst = dict.fromkeys(kappas, 0.0)
    for kap, p in planted:
        ctl = CController(mod, p.name)
        for k in range(qps):
            if k % 3 == 0:
                ctl.init()
            ud, z, _, _ = tp.plant(rng, p)
            _, st = ctl.qp([0.0], [0.0], ud)
            assert st in (0, 1), (p.name, st)
            err = float(np.abs(ctl.plan.ravel() - z).max() / (1 + np.abs(z).max()))
            worst[kap] = max(worst[kap], err)
    return worst


@pytest.mark.slow
def test_double_warning_thresholds_follow_the_measured_error(tmp_path):
    """Below its threshold each route is accurate to 1e-6 relative; the size route well past
    its threshold is not (the error the warning announces: with exactly rounded data it
    passes 1e-6 near kappa = 3e10, so the threshold 1e7 has room)."""
    from mpcgen.precision import DOUBLE_KAPPA_WARN

    size = _planted_errors(tmp_path, "size", (DOUBLE_KAPPA_WARN["size"], 1e11))
    assert size[DOUBLE_KAPPA_WARN["size"]] <= 1e-6 < size[1e11], size
    speed = _planted_errors(tmp_path, "speed", (DOUBLE_KAPPA_WARN["speed"],))
    assert speed[DOUBLE_KAPPA_WARN["speed"]] <= 1e-6, speed


def test_summary_counts_every_computation_of_a_loop():
    """A PIV flight (no timed solves) said "solves": 0 beside "statuses": {"0": 625}."""
    from config_variants import ROOT

    from firmware_sim.metrics import summarize
    from firmware_sim.run import run_flight
    from mpcgen.config import load

    cfg = load(ROOT / "config.toml")
    entry = summarize(run_flight(cfg, "helix", "piv_stock", duration=0.5, seed=0), 5.0)
    for lp in entry["loops"].values():
        assert lp["solves"] == sum(lp["statuses"].values()) > 0 and lp["timed"] == 0, lp
