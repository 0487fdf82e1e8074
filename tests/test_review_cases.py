"""The findings of the re-run adversarial review (``tools/review_cases.py``), one test each:
every value it found crashing, accepted-but-broken or refused in a malformed line is now
refused in one ``mpcgen: error:`` line naming its field (exit 2), or works.

The campaign itself (about 500 cases, minutes) is a tool, not part of the suite:
``python tools/review_cases.py``.
"""

from __future__ import annotations

import copy
import math
import re
from fractions import Fraction

import pytest

from mpcgen.cli import main
from mpcgen.config import ConfigError, parse
from mpcgen.exact import _round_int

SERVO = {
    "Ts": 0.1, "N": 10, "Q": [10.0], "R": [0.1], "u_min": [-1.0], "u_max": [1.0],
    "du_min": [-0.5], "du_max": [0.5], "Rd": [0.01], "y_min": [-2.0], "y_max": [2.0],
    "model": {"A": [[0.0, 1.0], [0.0, -0.5]], "B": [[0.0], [1.0]], "C": [[1.0, 0.0]]},
    "constraint": [{"Ax": [[0.0, 1.0]], "lb": [-1.0], "ub": [1.0]}],
}


def servo(**extra) -> dict:
    c = copy.deepcopy(SERVO)
    c.update(extra)
    return c


def write(tmp_path, text_or_dict) -> str:
    from config_variants import write as write_cfg

    return str(write_cfg(tmp_path, text_or_dict))


def one_line(capsys, argv, needle) -> str:
    try:
        rc = main([str(a) for a in argv])
    except SystemExit as e:  # argparse's refusals exit from the parser
        rc = e.code
    out, err = capsys.readouterr()
    assert "Traceback" not in err, err
    assert rc == 2, (rc, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("mpcgen: error: "), err
    assert needle in lines[0], (needle, lines[0])
    return lines[0]


@pytest.mark.parametrize("z, e", [(3 << 1100, -1100), (-(5 << 2000), -1998), (1 << 1100, -80),
                                  (7, 5), (1, -1074), (3, -1080)])
def test_rounding_an_integer_beyond_the_double_range_is_exact_or_infinite(z, e):
    # review: Q = 1e300 on a general controller: `float(z)` overflowed inside the rounding of
    # an exact product whose value z 2^e is an ordinary double (OverflowError, a traceback)
    exact = Fraction(z) * Fraction(2) ** e
    try:
        want = float(exact)
    except OverflowError:
        want = math.inf if z > 0 else -math.inf
    assert _round_int(z, e) == want


@pytest.mark.parametrize("extra, key", [
    ({"Q": [1e300]}, "controllers.c.Q"),              # review: OverflowError in check
    ({"R": [1e300]}, "controllers.c.R"),              # review: OverflowError in check
    ({"R": [1.7976931348623157e308]}, "controllers.c.R"),  # review: named no field
    ({"Rd": [1e300]}, "controllers.c.Rd"),
    ({"Ts": 1e300}, "controllers.c."),                 # review: named no field
])
def test_weights_and_periods_that_overflow_the_data_build_or_name_their_key(tmp_path, capsys, extra, key):
    p = write(tmp_path, {"name": "rv", "controllers": {"c": servo(**extra)}})
    rc = main(["build", p, "--no-compile", "--out", str(tmp_path / "out")])
    out, err = capsys.readouterr()
    assert "Traceback" not in err and rc in (0, 2), (rc, err)
    if rc == 2:
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith(f"mpcgen: error: {key}"), err
        assert "got {" not in lines[0]  # the key's own value, not the table's
    else:  # the data it wrote is finite
        literal = re.compile(r"[=,{(]\s*-?(inf|nan|INFINITY|NAN)\b")
        for f in (tmp_path / "out").glob("*.[ch]"):
            assert not literal.search(f.read_text()), f


@pytest.mark.parametrize("table, key", [
    ({"observer": {"rate": 1e-300, "disturbance": "input"}}, "controllers.c.observer.rate"),  # accepted
    ({"observer": {"rate": 1e6, "disturbance": "input"}}, "controllers.c.observer.rate"),
])
def test_observer_rates_are_bounded_at_load(table, key):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        parse({"name": "rv", "controllers": {"c": servo(**table)}})


@pytest.mark.parametrize("section, value, key", [
    ({"target": {"default_budget_fraction": -1.0}}, None, "target.default_budget_fraction"),  # accepted
    ({"target": {"default_budget_fraction": 5.0}}, None, "target.default_budget_fraction"),
    ({"sim": {"mocap_rate": 1e300}}, None, "sim.mocap_rate"),
    ({"sim": {"piv_rate": 1e9}}, None, "sim.piv_rate"),
])
def test_target_and_sim_values_are_bounded_at_load(section, value, key):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        parse({"name": "rv", "controllers": {"c": servo()}, **section})


def test_a_scenario_longer_than_the_harness_keeps_is_refused():
    # review: duration = 1e300 -> ValueError: Maximum allowed size exceeded (mpcgen sim)
    from firmware_sim.generic import scenarios

    cfg = parse({"name": "rv", "controllers": {"c": servo()},
                 "sim": {"scenario": [{"name": "s", "duration": 1e300}]}})
    with pytest.raises(ConfigError, match=r"sim\.scenario\[0\]\.duration"):
        scenarios(cfg, flying=False)


@pytest.mark.parametrize("flag", ["--samples", "--max-regions", "--certify-seconds"])
def test_check_counts_are_bounded(tmp_path, capsys, flag):
    # review: --samples 1000000000000 -> numpy MemoryError (21.8 TiB)
    p = write(tmp_path, {"name": "rv", "controllers": {"c": servo()}})
    one_line(capsys, ["check", p, flag, "1000000000000"], flag)
