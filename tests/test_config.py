"""Configuration validation and ``mpcgen check``: bad input and the valid cases.

Every invalid config must give exactly one line on stderr naming the key path, the value
seen and what was expected, exit status 2 and no traceback. Each case below is one small
TOML document (mostly a 1-state matrix model) written to ``tmp_path`` and checked with
``mpcgen.cli.main(["check", path])`` in-process.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mpcgen.cli import main
from mpcgen.config import Law, load

SHIPPED = Path(__file__).resolve().parent.parent / "config.toml"

# ------------------------------------------------------------------------------------------
# Building small configs.

# A 1-state, 1-input, 1-output stable model and a tuning that is valid for it.
BASE_CTL = {"Ts": "0.1", "N": "5", "Q": "[1.0]", "R": "[1.0]", "u_min": "[-1.0]", "u_max": "[1.0]"}
BASE_MODEL = {"A": "[[-1.0]]", "B": "[[1.0]]", "C": "[[1.0]]"}
# The same with 2 states, 2 inputs and 2 outputs (for full-matrix weights).
TWO_CTL = {"Q": "[1.0, 1.0]", "R": "[1.0, 1.0]", "u_min": "[-1.0, -1.0]", "u_max": "[1.0, 1.0]"}
TWO_MODEL = {
    "A": "[[-1.0, 0.0], [0.0, -2.0]]",
    "B": "[[1.0, 0.0], [0.0, 1.0]]",
    "C": "[[1.0, 0.0], [0.0, 1.0]]",
}


def controller(name: str = "c", ctl: dict | None = None, model: dict | str | None = None,
               two: bool = False) -> str:
    """A ``[controllers.NAME]`` table. ``ctl``/``model`` override raw TOML values (None drops
    a key); a string ``model`` is written as ``model = <string>`` (e.g. a named model)."""
    keys = dict(BASE_CTL, **(TWO_CTL if two else {}))
    keys.update(ctl or {})
    lines = [f"[controllers.{name}]"] + [f"{k} = {v}" for k, v in keys.items() if v is not None]
    if isinstance(model, str):
        lines.append(f"model = {model}")
    else:
        m = dict(BASE_MODEL, **(TWO_MODEL if two else {}))
        m.update(model or {})
        lines += [f"[controllers.{name}.model]"] + [f"{k} = {v}" for k, v in m.items() if v is not None]
    return "\n".join(lines) + "\n"


def cascade(frm: str = '"outer"', to: str = '"inner"', into: str | None = "[0]", extra: str = "") -> str:
    """Two 1-input/1-output controllers ``outer`` and ``inner`` and one ``[[cascade]]`` link."""
    link = ["[[cascade]]", f"from = {frm}", f"to = {to}"]
    if into is not None:
        link.append(f"into = {into}")
    return controller("outer") + controller("inner") + "\n".join(link) + "\n" + extra


def write(tmp_path: Path, text: str, name: str = "cfg.toml") -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def check(capsys, path) -> tuple[int, str, str]:
    rc = main(["check", str(path)])
    out, err = capsys.readouterr()
    return rc, out, err


def assert_config_error(rc: int, out: str, err: str, key: str, value: str, expected: str):
    """Exit 2, no traceback, one stderr line with ``key``, then ``value``, then ``expected``."""
    assert "Traceback" not in err, err
    assert rc == 2, (rc, err)
    lines = err.splitlines()
    assert len(lines) == 1, err
    line = lines[0]
    head = f" {key}: "  # delimited, so controllers.c.Q does not match controllers.c.Q[0]
    assert head in line, f"key path {key!r} not named in {line!r}"
    rest = line.split(head, 1)[1]
    seen, sep, wanted = rest.rpartition("expected")
    assert sep, f"no 'expected' in {line!r}"
    assert value in seen, f"value {value!r} not shown in {line!r}"
    assert expected in wanted, f"{expected!r} not in what was expected: {line!r}"
    assert "valid" not in out  # nothing claims the config is valid


# ------------------------------------------------------------------------------------------
# Bad input: (TOML, key path, value shown, part of what was expected).



BAD = [
    # -- unknown and missing keys
    pytest.param("foo = 42\n" + controller(), "foo", "42", "known keys", id="unknown-key-top-level"),
    pytest.param(controller(ctl={"Tss": "0.1"}), "controllers.c.Tss", "0.1", "known keys",
                 id="unknown-key-controller"),
    pytest.param(controller() + "[vehicle]\nmasss = 1.5\n", "vehicle.masss", "1.5", "known keys",
                 id="unknown-key-vehicle"),
    pytest.param(controller() + "[sim]\nspeed = 3\n", "sim.speed", "3", "known keys",
                 id="unknown-key-sim"),
    pytest.param(controller() + "[target]\nclock = 7\n", "target.clock", "7", "known keys",
                 id="unknown-key-target"),
    pytest.param(controller(model={"E": "[[0.0]]"}), "controllers.c.model.E", "[[0.0]]",
                 "known keys", id="unknown-key-model"),
    pytest.param(cascade(extra="via = 1\n"), "cascade[0].via", "1", "known keys",
                 id="unknown-key-cascade"),
    pytest.param(controller(ctl={"Ts": None}), "controllers.c.Ts", "no value", "required",
                 id="missing-key-Ts"),
    pytest.param(controller(model={"C": None}), "controllers.c.model.C", "no value", "required",
                 id="missing-key-model-C"),
    # -- wrong types
    pytest.param(controller(ctl={"N": '"10"'}), "controllers.c.N", "'10'", "an integer",
                 id="type-N-string"),
    pytest.param(controller(ctl={"N": "true"}), "controllers.c.N", "True", "an integer",
                 id="type-N-bool"),
    pytest.param(controller(ctl={"Ts": "true"}), "controllers.c.Ts", "True", "a number",
                 id="type-Ts-bool"),
    pytest.param(controller(ctl={"Ts": '"0.1"'}), "controllers.c.Ts", "'0.1'", "a number",
                 id="type-Ts-string"),
    pytest.param(controller(ctl={"Q": "{ a = 1.0 }"}), "controllers.c.Q", "{'a': 1.0}", "list",
                 id="type-Q-table"),
    pytest.param(controller(ctl={"R": '"1.0"'}), "controllers.c.R", "'1.0'", "list",
                 id="type-R-string"),
    pytest.param(controller(ctl={"u_min": "-1.0"}), "controllers.c.u_min", "-1.0", "list",
                 id="type-u_min-scalar"),
    pytest.param(controller(ctl={"u_ref": '["0"]'}), "controllers.c.u_ref[0]", "'0'", "a number",
                 id="type-u_ref-element-string"),
    pytest.param(controller(ctl={"law": '"lqr"'}), "controllers.c.law", "'lqr'", '"explicit", "qp" or "pwa"',
                 id="value-law-unknown"),
    pytest.param(controller(ctl={"law": "1"}), "controllers.c.law", "1", '"explicit", "qp" or "pwa"',
                 id="type-law-number"),
    pytest.param(controller(ctl={"qp_max_iter": "0"}), "controllers.c.qp_max_iter", "0",
                 "an integer >= 1", id="value-qp_max_iter-zero"),
    pytest.param(controller(ctl={"input_guard": "-1.0"}), "controllers.c.input_guard", "-1.0",
                 "> 0", id="value-input_guard-negative"),
    pytest.param(controller(model="3"), "controllers.c.model", "3", "a table", id="type-model-number"),
    pytest.param(controller(model='"quadrotor.z"') + "[vehicle]\n", "controllers.c.model",
                 "'quadrotor.z'", "quadrotor.altitude", id="value-model-unknown-name"),
    pytest.param(controller(model={"A": "[-1.0]"}), "controllers.c.model.A", "[-1.0]",
                 "list of lists", id="type-A-flat-list"),
    pytest.param(controller(two=True, model={"A": "[[-1.0, 0.0], [-2.0]]"}), "controllers.c.model.A",
                 "[[-1.0, 0.0], [-2.0]]", "equal length", id="type-A-ragged"),
    pytest.param(controller(model={"B": '[["1"]]'}), "controllers.c.model.B[0][0]", "'1'", "a number",
                 id="type-B-element-string"),
    pytest.param(controller() + '[vehicle]\nmass = "heavy"\n', "vehicle.mass", "'heavy'", "a number",
                 id="type-vehicle-mass-string"),
    pytest.param(controller() + "[vehicle]\ninertia = [0.01, 0.01]\n", "vehicle.inertia",
                 "[0.01, 0.01]", "a list of 3 numbers", id="dim-vehicle-inertia"),
    pytest.param(controller() + "[vehicle]\nmass = -1.0\n", "vehicle.mass", "-1.0", "> 0",
                 id="value-vehicle-mass-negative"),
    pytest.param(controller() + "[sim]\npreview = 1\n", "sim.preview", "1", "true or false",
                 id="type-sim-preview-int"),
    pytest.param(controller() + "[sim]\nseed = 1.5\n", "sim.seed", "1.5", "an integer",
                 id="type-sim-seed-float"),
    pytest.param(controller() + '[sim]\nattitude_reference = "free"\n', "sim.attitude_reference",
                 "'free'", '"planned" or "held"', id="value-sim-attitude_reference"),
    pytest.param(controller() + "[sim]\nphysics_dt = 0.01\n", "sim.physics_dt", "0.01", "(0, 0.005]",
                 id="value-sim-physics_dt-too-large"),
    pytest.param(controller() + '[target]\nscale = "fast"\n', "target.scale", "'fast'", "a number",
                 id="type-target-scale-string"),
    pytest.param(controller() + "[target]\nscale = 0.0\n", "target.scale", "0.0", "> 0",
                 id="value-target-scale-zero"),
    pytest.param(controller() + "[target.budget_us]\nzz = 100.0\n", "target.budget_us.zz", "'zz'",
                 "a controller name", id="value-target-budget-unknown-controller"),
    pytest.param("name = 3\n" + controller(), "name", "3", "C identifier", id="type-name-number"),
    pytest.param('name = "my config"\n' + controller(), "name", "'my config'", "C identifier",
                 id="value-name-not-identifier"),
    pytest.param("controllers = 1\n", "controllers", "1", "[controllers.NAME]",
                 id="type-controllers-not-table"),
    pytest.param("[controllers]\n", "controllers", "{}", "at least one", id="value-controllers-empty"),
    pytest.param("[controllers]\nc = 1\n", "controllers.c", "1", "a table", id="type-controller-not-table"),
    pytest.param("cascade = 1\n" + controller(), "cascade", "1", "[[cascade]]", id="type-cascade-not-array"),
    # -- dimension mismatches between A, B, C, Q, R, the bounds and u_ref
    pytest.param(controller(model={"A": "[[-1.0, 0.0]]"}), "controllers.c.model.A", "[[-1.0, 0.0]]",
                 "square", id="dim-A-not-square"),
    pytest.param(controller(model={"B": "[[1.0], [1.0]]"}), "controllers.c.model.B", "[[1.0], [1.0]]",
                 "1 rows", id="dim-B-rows-vs-A"),
    pytest.param(controller(model={"C": "[[1.0, 0.0]]"}), "controllers.c.model.C", "[[1.0, 0.0]]",
                 "1 columns", id="dim-C-columns-vs-A"),
    pytest.param(controller(model={"affine": "[0.0, 0.0]"}), "controllers.c.model.affine", "[0.0, 0.0]",
                 "a list of 1 numbers", id="dim-affine-vs-A"),
    pytest.param(controller(ctl={"Q": "[1.0, 1.0]"}), "controllers.c.Q", "[1.0, 1.0]",
                 "a list of 1 numbers", id="dim-Q-diagonal-vs-C"),
    pytest.param(controller(ctl={"Q": "[[1.0, 0.0], [0.0, 1.0]]"}), "controllers.c.Q",
                 "[[1.0, 0.0], [0.0, 1.0]]", "a 1x1 matrix", id="dim-Q-matrix-vs-C"),
    pytest.param(controller("xy", two=True, ctl={"R": "[1.0]"}), "controllers.xy.R", "[1.0]",
                 "a list of 2 numbers", id="dim-R-diagonal-vs-B"),
    pytest.param(controller(ctl={"R": "[[1.0, 0.0], [0.0, 1.0]]"}), "controllers.c.R",
                 "[[1.0, 0.0], [0.0, 1.0]]", "a 1x1 matrix", id="dim-R-matrix-vs-B"),
    pytest.param(controller(ctl={"u_min": "[-1.0, -1.0]"}), "controllers.c.u_min", "[-1.0, -1.0]",
                 "a list of 1 numbers", id="dim-u_min-vs-B"),
    pytest.param(controller(ctl={"u_max": "[1.0, 1.0]"}), "controllers.c.u_max", "[1.0, 1.0]",
                 "a list of 1 numbers", id="dim-u_max-vs-B"),
    pytest.param(controller(ctl={"u_ref": "[0.0, 0.0]"}), "controllers.c.u_ref", "[0.0, 0.0]",
                 "a list of 1 numbers", id="dim-u_ref-vs-B"),
    pytest.param(controller("xy", model='"quadrotor.xy"', two=True, ctl={"Q": "[1.0]"}) + "[vehicle]\n",
                 "controllers.xy.Q", "[1.0]", "a list of 2 numbers", id="dim-Q-vs-named-model"),
    # -- horizon and sample period
    pytest.param(controller(ctl={"N": "0"}), "controllers.c.N", "0", "an integer >= 1", id="value-N-zero"),
    pytest.param(controller(ctl={"N": "-3"}), "controllers.c.N", "-3", "an integer >= 1",
                 id="value-N-negative"),
    pytest.param(controller(ctl={"N": "2.5"}), "controllers.c.N", "2.5", "an integer", id="type-N-2.5"),
    pytest.param(controller(ctl={"Ts": "0.0"}), "controllers.c.Ts", "0.0", "> 0", id="value-Ts-zero"),
    pytest.param(controller(ctl={"Ts": "-0.1"}), "controllers.c.Ts", "-0.1", "> 0", id="value-Ts-negative"),
    pytest.param(controller(ctl={"Ts": "nan"}), "controllers.c.Ts", "nan", "finite", id="value-Ts-nan"),
    pytest.param(controller(ctl={"Ts": "inf"}), "controllers.c.Ts", "inf", "finite", id="value-Ts-inf"),
    pytest.param(controller(ctl={"Ts": "-inf"}), "controllers.c.Ts", "-inf", "finite",
                 id="value-Ts-minus-inf"),
    # -- weights
    pytest.param(controller(two=True, ctl={"Q": "[[1.0, 0.5], [0.0, 1.0]]"}), "controllers.c.Q",
                 "[[1.0, 0.5], [0.0, 1.0]]", "symmetric", id="value-Q-not-symmetric"),
    pytest.param(controller(two=True, ctl={"Q": "[[1.0, 2.0], [2.0, 1.0]]"}), "controllers.c.Q",
                 "[[1.0, 2.0], [2.0, 1.0]]", "positive semi-definite", id="value-Q-matrix-not-psd"),
    pytest.param(controller(ctl={"Q": "[-1.0]"}), "controllers.c.Q", "[-1.0]", "positive semi-definite",
                 id="value-Q-diagonal-negative"),
    pytest.param(controller(ctl={"R": "[0.0]"}), "controllers.c.R", "[0.0]", "positive definite",
                 id="value-R-zero"),
    pytest.param(controller(ctl={"R": "[-1.0]"}), "controllers.c.R", "[-1.0]", "positive definite",
                 id="value-R-negative"),
    pytest.param(controller(two=True, ctl={"R": "[[1.0, 1.0], [1.0, 1.0]]"}), "controllers.c.R",
                 "[[1.0, 1.0], [1.0, 1.0]]", "positive definite", id="value-R-matrix-singular"),
    pytest.param(controller(two=True, ctl={"R": "[[1.0, 0.5], [0.0, 1.0]]"}), "controllers.c.R",
                 "[[1.0, 0.5], [0.0, 1.0]]", "symmetric", id="value-R-not-symmetric"),
    # -- bounds and u_ref
    pytest.param(controller(ctl={"u_min": "[2.0]", "u_max": "[1.0]"}), "controllers.c.u_min[0]", "2.0",
                 "<= u_max[0]", id="value-u_min-above-u_max"),
    pytest.param(controller(ctl={"u_ref": "[1.5]"}), "controllers.c.u_ref[0]", "1.5", "within [-1.0, 1.0]",
                 id="value-u_ref-above-u_max"),
    pytest.param(controller(ctl={"u_ref": "[-1.5]"}), "controllers.c.u_ref[0]", "-1.5",
                 "within [-1.0, 1.0]", id="value-u_ref-below-u_min"),
    # -- NaN and Inf anywhere
    pytest.param(controller(model={"A": "[[nan]]"}), "controllers.c.model.A[0][0]", "nan", "finite",
                 id="nan-in-A"),
    pytest.param(controller(model={"B": "[[inf]]"}), "controllers.c.model.B[0][0]", "inf", "finite",
                 id="inf-in-B"),
    pytest.param(controller(model={"C": "[[-inf]]"}), "controllers.c.model.C[0][0]", "-inf", "finite",
                 id="minus-inf-in-C"),
    pytest.param(controller(model={"affine": "[nan]"}), "controllers.c.model.affine[0]", "nan", "finite",
                 id="nan-in-affine"),
    pytest.param(controller(ctl={"Q": "[nan]"}), "controllers.c.Q[0]", "nan", "finite",
                 id="nan-in-Q-diagonal"),
    pytest.param(controller(two=True, ctl={"Q": "[[1.0, 0.0], [0.0, inf]]"}), "controllers.c.Q[1][1]",
                 "inf", "finite", id="inf-in-Q-matrix"),
    pytest.param(controller(ctl={"R": "[inf]"}), "controllers.c.R[0]", "inf", "finite", id="inf-in-R"),
    pytest.param(controller(ctl={"u_max": "[inf]"}), "controllers.c.u_max[0]", "inf", "finite",
                 id="inf-in-u_max"),
    pytest.param(controller(ctl={"u_min": "[nan]"}), "controllers.c.u_min[0]", "nan", "finite",
                 id="nan-in-u_min"),
    pytest.param(controller(ctl={"u_ref": "[nan]"}), "controllers.c.u_ref[0]", "nan", "finite",
                 id="nan-in-u_ref"),
    pytest.param(controller(ctl={"input_guard": "inf"}), "controllers.c.input_guard", "inf", "finite",
                 id="inf-in-input_guard"),
    pytest.param(controller() + "[vehicle]\nmass = nan\n", "vehicle.mass", "nan", "finite",
                 id="nan-in-vehicle"),
    pytest.param(controller() + "[vehicle]\npwm_map = [[nan, 0.0, 0.0, 0.0]]\n", "vehicle.pwm_map[0][0]",
                 "nan", "finite", id="nan-in-vehicle-matrix"),
    pytest.param(controller() + "[sim]\nmocap_rate = inf\n", "sim.mocap_rate", "inf", "finite",
                 id="inf-in-sim"),
    pytest.param(controller() + "[target.budget_us]\nc = nan\n", "target.budget_us.c", "nan", "finite",
                 id="nan-in-target-budget"),
    # -- controller names that are not C identifiers
    pytest.param(controller("2fast"), "controllers.2fast", "'2fast'", "C identifier",
                 id="name-starts-with-digit"),
    pytest.param(controller("my-ctl"), "controllers.my-ctl", "'my-ctl'", "C identifier",
                 id="name-with-dash"),
    pytest.param(controller("int"), "controllers.int", "'int'", "C identifier", id="name-C-keyword"),
    pytest.param(controller('"café"'), "controllers.café", "'café'", "C identifier", id="name-non-ascii"),
    pytest.param(controller('""'), "controllers.", "''", "C identifier", id="name-empty"),
    # the key path must stay on one line too: the newline in it is shown escaped
    pytest.param(controller('"abc\\n"'), "controllers.abc\\n", "'abc\\n'", "C identifier",
                 id="name-trailing-newline"),
    pytest.param('name = "abc\\n"\n' + controller(), "name", "'abc\\n'", "C identifier",
                 id="config-name-trailing-newline"),
    pytest.param(controller("ctl") + controller("CTL"), "controllers.CTL", "'CTL'", "distinct",
                 id="name-clash-when-upper-cased"),
    # -- named model without [vehicle]
    pytest.param(controller(model='"quadrotor.altitude"'), "controllers.c.model", "'quadrotor.altitude'",
                 "[vehicle]", id="named-model-without-vehicle"),
    # -- cascade
    pytest.param(cascade(frm='"nowhere"'), "cascade[0].from", "'nowhere'", "a controller name",
                 id="cascade-unknown-from"),
    pytest.param(cascade(to='"nowhere"'), "cascade[0].to", "'nowhere'", "a controller name",
                 id="cascade-unknown-to"),
    pytest.param(cascade(into="[1]"), "cascade[0].into[0]", "1", "below 1", id="cascade-index-out-of-range"),
    pytest.param(cascade(into="[-1]"), "cascade[0].into[0]", "-1", "an integer >= 0",
                 id="cascade-index-negative"),
    pytest.param(cascade(into="[0, 0]"), "cascade[0].into", "[0, 0]", "a list of 1",
                 id="cascade-into-length-vs-inputs"),
    pytest.param(cascade(into=None), "cascade[0].into", "no value", "required", id="cascade-missing-into"),
    pytest.param(controller("outer", two=True) + controller("inner", two=True)
                 + '[[cascade]]\nfrom = "outer"\nto = "inner"\ninto = [0, 0]\n',
                 "cascade[0].into", "[0, 0]", "distinct", id="cascade-into-duplicate"),
    pytest.param(cascade(frm='["outer"]'), "cascade[0].from", "['outer']", "a controller name",
                 id="cascade-from-not-a-string"),
    # -- values that pass the readers but are still invalid (bugs)
    pytest.param(controller(ctl={"Ts": "1" + "0" * 400}), "controllers.c.Ts", "1000000000", "finite",
                 id="huge-integer-literal"),
    pytest.param(controller(ctl={"N": "1" + "0" * 400}), "controllers.c.N", "1000000000", "integer",
                 id="N-absurdly-large"),
    pytest.param(controller() + '[sim]\ndeadline_policy = "lat"\n', "sim.deadline_policy", "'lat'",
                 '"late"', id="value-sim-deadline_policy"),
    pytest.param(controller() + '[sim]\ngust_intervals = "all"\n', "sim.gust_intervals", "'all'",
                 '"common"', id="value-sim-gust_intervals"),
    # -- names whose generated files or C symbols collide (config "cfg" below)
    *[pytest.param('name = "q"\n' + controller(n), f"controllers.{n}", f"'{n}'", why, id=f"name-{n}")
      for n, why in [("q_solver", "q_solver.c"), ("Q_Solver", "q_solver.c"), ("q_block", "q_block_qp"),
                     ("q_blocks", "q_blocks_solve"), ("cfg", "prefixes"), ("CFG", "prefixes"),
                     ("Cfg", "prefixes"), ("cfg_x", "prefixes"), ("ctl_x", "prefixes"),
                     ("CTL_x", "prefixes")]],
    pytest.param(controller("c" * 65), "controllers." + "c" * 20 + "...", "'ccc",
                 "at most 64 characters", id="name-too-long"),
    pytest.param(f'name = "{"n" * 300}"\n' + controller(), "name", "'nnn", "at most 64 characters",
                 id="config-name-too-long"),
    # -- values the generated C cannot represent
    pytest.param(controller(ctl={"u_max": "[1.7976931348623157e308]"}), "controllers.c.u_max[0]",
                 "1.797", "within +-1e+300", id="bound-near-DBL_MAX"),
    pytest.param(controller(ctl={"u_min": "[-1.7976931348e308]"}), "controllers.c.u_min[0]",
                 "-1.797", "within +-1e+300", id="lower-bound-near-minus-DBL_MAX"),
    pytest.param(controller(ctl={"qp_max_iter": str(2**31)}), "controllers.c.qp_max_iter",
                 "2147483648", "<= 32767", id="qp_max_iter-beyond-int"),
    pytest.param(controller(ctl={"qp_max_iter": "32768"}), "controllers.c.qp_max_iter",
                 "32768", "<= 32767", id="qp_max_iter-beyond-16-bit-int"),
    # -- sizes beyond the bounds that keep check within a minute
    pytest.param(controller(ctl={"N": "1000"}), "controllers.c.N", "1000", "<= 500", id="N-1000"),
    pytest.param(controller(ctl={"N": "334", "R": "[1.0, 1.0, 1.0]", "u_min": "[-1.0, -1.0, -1.0]",
                                 "u_max": "[1.0, 1.0, 1.0]"},
                            model={"A": "[[-1.0]]", "B": "[[1.0, 1.0, 1.0]]", "C": "[[1.0]]"}),
                 "controllers.c.N", "334", "at most 1000", id="qp-size"),
    pytest.param(controller(ctl={"N": "450"}, model={"A": "[[-1.0]]", "B": "[[1.0]]",
                                                     "C": "[" + ", ".join(["[1.0]"] * 9) + "]"})
                 .replace("Q = [1.0]", "Q = [" + ", ".join(["1.0"] * 9) + "]"),
                 "controllers.c.N", "450", "parameters at most 4000", id="parameter-count"),
    pytest.param(controller(model={"A": "[" + ", ".join(["[" + ", ".join(["0.0"] * 61) + "]"] * 61) + "]",
                                   "B": "[" + ", ".join(["[1.0]"] * 61) + "]",
                                   "C": "[[" + ", ".join(["1.0"] * 61) + "]]"}),
                 "controllers.c.model.A", "61 states", "at most 60", id="too-many-states"),
    pytest.param("".join(controller(f"c{i}", ctl={"N": "500"}) for i in range(7)), "controllers",
                 "3500 QP variables", "at most 3000", id="total-qp-size"),
    pytest.param("".join(controller(f"c{i}") for i in range(17)), "controllers",
                 "17 controllers", "at most 16", id="controller-count"),
    # -- a Hessian the solver cannot factor: an unstable model over a long horizon
    pytest.param(controller(ctl={"N": "60", "Ts": "0.5", "R": "[1e-6]"},
                            model={"A": "[[0.5]]", "B": "[[1.0]]", "C": "[[1.0]]"}),
                 "controllers.c", "kappa(H)", "kappa(H) <= 1e+13", id="kappa-beyond-factor"),
]


@pytest.mark.parametrize(("text", "key", "value", "expected"), BAD)
def test_bad_config_is_one_line_exit_2(tmp_path, capsys, text, key, value, expected):
    rc, out, err = check(capsys, write(tmp_path, text))
    assert_config_error(rc, out, err, key, value, expected)


def test_weight_that_overflows_the_hessian_is_one_line_exit_2(tmp_path, capsys):
    rc, out, err = check(capsys, write(tmp_path, controller(ctl={"R": "[1e308]"})))
    assert "Traceback" not in err
    assert rc == 2
    assert len(err.splitlines()) == 1 and " controllers.c" in err, err


def _missing(tmp_path):
    return tmp_path / "nope.toml", "No such file or directory", "readable"


def _directory(tmp_path):
    (tmp_path / "adir.toml").mkdir()
    return tmp_path / "adir.toml", "Is a directory", "readable"


def _not_toml(tmp_path):
    p = tmp_path / "prose.toml"
    p.write_text("this is not toml\n")
    return p, "line 1", "valid TOML"


def _not_utf8(tmp_path):
    p = tmp_path / "binary.toml"
    p.write_bytes(b"\xff\xfe\x00\x01")
    return p, "utf-8", "valid TOML"


@pytest.mark.parametrize("make", [_missing, _directory, _not_toml, _not_utf8],
                         ids=["missing-path", "directory", "not-toml", "not-utf8"])
def test_unreadable_or_non_toml_file_is_one_line_exit_2(tmp_path, capsys, make):
    path, value, expected = make(tmp_path)
    rc, out, err = check(capsys, path)
    assert_config_error(rc, out, err, str(path), value, expected)


@pytest.mark.slow
def test_bad_config_from_the_command_line_exits_2_without_traceback(tmp_path):
    bad = write(tmp_path, controller(ctl={"R": "[0.0]"}))
    r = subprocess.run([sys.executable, "-m", "mpcgen.cli", "check", str(bad)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr
    assert len(r.stderr.splitlines()) == 1 and "controllers.c.R" in r.stderr, r.stderr


# ------------------------------------------------------------------------------------------
# Valid configs.


def _blocks(stdout: str) -> dict[str, str]:
    """The per-controller blocks of ``mpcgen check``'s output, by controller name."""
    out = {}
    for block in stdout.split("\n\n"):
        m = re.match(r"controller (\w+)\s", block)
        if m:
            out[m.group(1)] = block
    return out


@pytest.mark.slow
def test_shipped_config_checks_with_its_rates_and_horizons(capsys):
    rc, out, err = check(capsys, SHIPPED)
    assert rc == 0, err
    blocks = _blocks(out)
    assert set(blocks) == {"altitude", "xy", "attitude"}, out
    # Table 4's horizons and rates, except the 10 Hz altitude loop (its reason: the header)
    for name, Ts, N in (("altitude", 0.1, 10), ("xy", 0.05, 10), ("attitude", 0.025, 15)):
        assert re.search(rf"\bTs {Ts:g} s\b", blocks[name]), blocks[name]
        assert re.search(rf"\bhorizon N {N}\b", blocks[name]), blocks[name]


def test_shipped_config_loads_its_rates_and_horizons():
    cfg = load(SHIPPED)
    got = {n: (c.Ts, c.N) for n, c in cfg.controllers.items()}
    assert got == {"altitude": (0.1, 10), "xy": (0.05, 10), "attitude": (0.025, 15)}
    table4 = load(SHIPPED.parent / "configs" / "paper_table4.toml")
    got = {n: (c.Ts, c.N) for n, c in table4.controllers.items()}
    assert got == {"altitude": (0.25, 10), "xy": (0.05, 10), "attitude": (0.025, 15)}


@pytest.mark.slow
def test_matrix_only_config_without_vehicle_is_valid(tmp_path, capsys):
    rc, out, err = check(capsys, write(tmp_path, controller(two=True)))
    assert rc == 0, err
    assert "valid" in out.splitlines()[0]
    assert "controller c " in out


VALID_EDGES = [
    pytest.param({"Q": "[0.0]"}, id="Q-zero-is-psd"),
    pytest.param({"N": "1"}, id="N-one"),
    pytest.param({"Ts": "1"}, id="Ts-integer-literal"),
    pytest.param({"u_ref": "[1.0]"}, id="u_ref-on-the-bound"),
    pytest.param({"u_min": "[0.5]", "u_max": "[0.5]", "u_ref": "[0.5]"}, id="u_min-equals-u_max"),
    pytest.param({"law": '"explicit"'}, id="law-explicit"),
]


@pytest.mark.parametrize("ctl", VALID_EDGES)
@pytest.mark.slow
def test_boundary_values_are_valid(tmp_path, capsys, ctl):
    rc, out, err = check(capsys, write(tmp_path, controller(ctl=ctl)))
    assert rc == 0, err


def test_list_weight_is_a_diagonal(tmp_path):
    cfg = load(write(tmp_path, controller(two=True, ctl={"Q": "[1.0, 2.0]"})))
    np.testing.assert_array_equal(cfg.controllers["c"].Q, np.diag([1.0, 2.0]))


def test_list_of_lists_weight_is_a_full_matrix(tmp_path):
    cfg = load(write(tmp_path, controller(two=True, ctl={"Q": "[[2.0, 0.5], [0.5, 1.0]]"})))
    np.testing.assert_array_equal(cfg.controllers["c"].Q, np.array([[2.0, 0.5], [0.5, 1.0]]))


def test_list_of_lists_R_is_a_full_matrix(tmp_path):
    cfg = load(write(tmp_path, controller(two=True, ctl={"R": "[[2.0, -0.5], [-0.5, 1.0]]"})))
    np.testing.assert_array_equal(cfg.controllers["c"].R, np.array([[2.0, -0.5], [-0.5, 1.0]]))


def test_u_ref_defaults_to_zeros(tmp_path):
    cfg = load(write(tmp_path, controller(two=True)))
    u_ref = cfg.controllers["c"].u_ref
    assert u_ref.shape == (2,)
    np.testing.assert_array_equal(u_ref, [0.0, 0.0])


def test_u_ref_is_read_when_given(tmp_path):
    cfg = load(write(tmp_path, controller(two=True, ctl={"u_ref": "[0.25, -0.5]"})))
    np.testing.assert_array_equal(cfg.controllers["c"].u_ref, [0.25, -0.5])


def test_law_defaults_to_qp(tmp_path):
    cfg = load(write(tmp_path, controller()))
    assert cfg.controllers["c"].law is Law.QP


def test_law_explicit_is_read(tmp_path):
    cfg = load(write(tmp_path, controller(ctl={"law": '"explicit"'})))
    assert cfg.controllers["c"].law is Law.EXPLICIT


# ------------------------------------------------------------------------------------------
# Stabilizability: legal, but warned about.

# ẋ1 = x1 + u, ẋ2 = x2: the second state is unstable (eigenvalue +1) and no input reaches it.
UNSTABILIZABLE = {"A": "[[1.0, 0.0], [0.0, 1.0]]", "B": "[[1.0], [0.0]]", "C": "[[1.0, 0.0]]"}


@pytest.mark.slow
def test_unstabilizable_model_is_accepted_with_a_warning(tmp_path, capsys):
    rc, out, err = check(capsys, write(tmp_path, controller("drift", model=UNSTABILIZABLE)))
    assert rc == 0, err
    assert "warning" in err and "drift" in err and "stabilizable" in err, err
    assert "Traceback" not in err


@pytest.mark.slow
def test_stabilizable_model_gives_no_warning(tmp_path, capsys):
    # Same structure, but the input-free state is stable (eigenvalue -1): stabilizable.
    model = dict(UNSTABILIZABLE, A="[[1.0, 0.0], [0.0, -1.0]]")
    rc, out, err = check(capsys, write(tmp_path, controller("drift", model=model)))
    assert rc == 0, err
    assert "stabilizable" not in err, err
