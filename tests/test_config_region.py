"""[controllers.NAME.region]: read, checked, defaulted, and used by check's sampled bound."""

import numpy as np
import pytest

from mpcgen.analysis.work_bound import qp_work_bounds
from mpcgen.cli import main
from mpcgen.config import ConfigError, load
from mpcgen.config.region import describe, parameter_map, region_of_spec, sample
from mpcgen.runtime import CController, compile_config

BASE = """
name = "r"
[controllers.c]
Ts = 1.0
N = 5
Q = [1.0]
R = [0.1]
u_min = [-1.0]
u_max = [1.0]
[controllers.c.model]
A = [[1.0, 1.0], [0.0, 1.0]]
B = [[0.5], [1.0]]
C = [[1.0, 0.0]]
discrete = true
"""


def _cfg(tmp_path, region: str):
    p = tmp_path / "r.toml"
    p.write_text(BASE + region)
    return p


def test_default_region_is_the_unit_box_at_u_ref(tmp_path):
    spec = load(_cfg(tmp_path, "")).controllers["c"]
    r = region_of_spec(spec)
    assert np.all(r.x_lo == -1) and np.all(r.x_hi == 1) and np.all(r.w_hi == 1)
    assert np.all(r.ud_lo == spec.u_ref) and r.reference_profile == "constant" and r.given == ()


def test_region_keys_are_read(tmp_path):
    spec = load(_cfg(tmp_path, '[controllers.c.region]\nstate = [[-5.0, 5.0], 0.5]\n'
                     'reference = [[1.0, 2.0]]\nreference_profile = "constant"\n')).controllers["c"]
    r = region_of_spec(spec)
    assert list(r.x_lo) == [-5.0, 0.5] and list(r.x_hi) == [5.0, 0.5]
    X, W, _, _ = sample(spec, r, np.random.default_rng(0), 50)
    assert np.all(W == W[:, :1]) and np.all((W >= 1) & (W <= 2)) and np.all(X[:, 1] == 0.5)


def test_ramp_region_is_a_set_point_and_a_rate(tmp_path):
    # Given a ramp region: the reference at the first step in [1, 2], rising at [-0.5, 0.5]/s
    spec = load(_cfg(tmp_path, '[controllers.c.region]\nreference = [[1.0, 2.0]]\n'
                     'reference_profile = "ramp"\nreference_rate = [[-0.5, 0.5]]\n')).controllers["c"]
    r = region_of_spec(spec)
    # When it is sampled and mapped to the certifier's box
    _, W, _, _ = sample(spec, r, np.random.default_rng(1), 200)
    P, p0, lo, hi = parameter_map(spec, r)
    # Then each sampled reference is w0 + i Ts v, and the box's corners are such ramps
    steps = np.diff(W, axis=1)
    assert np.allclose(steps, steps[:, :1]) and np.all(np.abs(steps) <= 0.5 * spec.Ts + 1e-12)
    assert np.all((W[:, 0] >= 1) & (W[:, 0] <= 2))
    wrows = slice(spec.nx, spec.nx + spec.N)
    corner = P @ hi + p0
    assert np.allclose(corner[wrows], 2.0 + 0.5 * spec.Ts * np.arange(spec.N))
    assert "(a ramp)" in describe(spec, r)


def test_shipped_loops_default_to_what_the_stack_feeds_them(shipped_cfg):
    profiles = {n: region_of_spec(s).reference_profile for n, s in shipped_cfg.controllers.items()}
    assert profiles == {"altitude": "ramp", "xy": "ramp", "attitude": "constant"}


@pytest.mark.parametrize("table, key", [
    ("state = [[-5.0, 5.0]]", "controllers.c.region.state"),
    ("state = [[5.0, -5.0], 0.0]", "controllers.c.region.state[0]"),
    ("reference = [[0.0, \"a\"]]", "controllers.c.region.reference[0][1]"),
    ('reference_profile = "linear"', "controllers.c.region.reference_profile"),
    ('reference_profile = "any"\nreference_rate = [[0.0, 1.0]]', "controllers.c.region.reference_rate"),
    ("speed = [1.0]", "controllers.c.region.speed"),
])
def test_bad_region_is_one_line_naming_the_key(tmp_path, capsys, table, key):
    p = _cfg(tmp_path, f"[controllers.c.region]\n{table}\n")
    with pytest.raises(ConfigError, match=key.replace("[", r"\[").replace("]", r"\]")):
        load(p)
    assert main(["check", str(p), "--no-certify"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"mpcgen: error: {key}")


def test_sampled_bound_on_a_user_region_holds_on_10000_instances(tmp_path):
    # Given a user region far from the default unit box
    cfg = load(_cfg(tmp_path, "[controllers.c.region]\nstate = [[-8.0, 8.0], [-3.0, 3.0]]\n"
                    "reference = [[-2.0, 2.0]]\n"))
    mod = compile_config(cfg, tmp_path / "build")
    bound = qp_work_bounds(cfg, mod, samples=2000, seed=0)["c"]
    # When 10,000 fresh instances of that region are solved, cold and warm
    spec = cfg.controllers["c"]
    X, W, UD, _ = sample(spec, region_of_spec(spec), np.random.default_rng(99), 10000)
    ctl = CController(mod, "c")
    worst = 0
    for k in range(len(X)):
        if k % 2 == 0:
            ctl.init()
        ctl.qp(X[k], W[k], UD[k])
        worst = max(worst, ctl.iterations)
    # Then none exceeds the bound
    assert worst <= bound.bound
    assert "[config]" in bound.region


GENERAL = """
name = "rg"
[controllers.c]
Ts = 0.1
N = 8
Q = [10.0]
R = [0.1]
u_min = [-1.0]
u_max = [1.0]
du_min = [-0.3]
du_max = [0.3]
y_min = [-1.5]
y_max = [1.5]
[[controllers.c.constraint]]
Ax = [[0.0, 1.0]]
lb = [-0.8]
ub = [0.8]
[controllers.c.model]
A = [[0.0, 1.0], [0.0, -0.5]]
B = [[0.0], [1.0]]
C = [[1.0, 0.0]]
[controllers.c.region]
state = [[-1.2, 1.2], [-0.7, 0.7]]
reference = [[-1.4, 1.4]]
previous_input = [[-1.0, 1.0]]
"""


@pytest.mark.slow
@pytest.mark.parametrize("text, region", [
    (BASE, "[controllers.c.region]\nstate = [[-8.0, 8.0], [-3.0, 3.0]]\nreference = [[-2.0, 2.0]]\n"),
    (GENERAL, ""),
], ids=["box", "general"])
def test_the_bound_check_prints_holds_on_10000_fresh_instances_of_the_region(tmp_path, capsys, text, region):
    """The bound `mpcgen check` prints for a user region (the box solver, and the general
    solver with output, rate and row constraints and a previous-input range) is at least the
    most iterations any of 10,000 fresh instances of that region takes, cold or warm."""
    import re

    p = tmp_path / "r.toml"
    p.write_text(text + region)
    # Given the bound check prints
    assert main(["check", str(p)]) == 0
    out = capsys.readouterr().out
    bound = int(re.search(r"-> bound (\d+)", out).group(1))
    # When 10,000 other instances of the region are solved, cold and warm (after another one)
    cfg = load(p)
    spec = cfg.controllers["c"]
    ctl = CController(compile_config(cfg, tmp_path / "build"), "c")
    X, W, UD, UP = sample(spec, region_of_spec(spec), np.random.default_rng(12345), 10000)
    worst = 0
    for k in range(len(X)):
        if k % 2 == 0:
            ctl.init()
        if spec.general:
            ctl.set_u_prev(UP[k])
        ctl.qp(X[k], W[k], UD[k])
        worst = max(worst, ctl.iterations)
    # Then none takes more
    assert 0 < worst <= bound, (worst, bound)
