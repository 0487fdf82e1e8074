"""An adversarial review of mpcgen, as a re-runnable campaign of about 500 cases.

Each case is a config (written to its own temporary folder) and an ``mpcgen`` invocation,
or an oracle (a function of this file run in its own process) that compares the generated
C with an independent computation. Each runs in a child process under a time limit
(``--timeout``, 60 s) and its peak memory is measured (2 GB budget). A case ends as one of

- ``refused``: exit 2 with exactly one stderr line ``mpcgen: error: ...`` naming the field;
- ``worked``: exit 0 (or 1 for ``check --strict``), and its checks held (no ``nan``/``inf``
  literal in the generated C, the oracle's comparison);
- ``crashed``: a traceback, a signal, an exit status other than 0/1/2, memory past 2 GB;
- ``hung``: past the time limit (CPU seconds: its own and its children's);
- ``wrong``: accepted where the value must be refused, refused where it must work, or an
  oracle's comparison failed;
- ``malformed``: refused, but not as one prefixed line naming the field.

Categories (``--only`` selects by prefix): ``value`` (bad and absurd values of every key of
every config table), ``type`` (wrong types), ``file`` (missing and unreadable files), ``size``
(size-like keys at their biggest accepted values: check and build within 60 s and 2 GB),
``code`` (code in configs), ``observer`` and ``qp`` (oracles), ``cli`` (bad invocations of
every subcommand).

Usage::

    python tools/review_cases.py                  # all cases, 2 at a time; a summary table
    python tools/review_cases.py --only value.sim --jobs 1 --verbose
    python tools/review_cases.py --json out.json  # every case's outcome
    python tools/review_cases.py --oracle NAME    # one oracle, in this process
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import resource
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _tree_of(argv: list[str]) -> Path:
    """The tree of ``--tree PATH`` in ``argv`` (read before mpcgen is imported), else ROOT."""
    for i, a in enumerate(argv):
        if a == "--tree" and i + 1 < len(argv):
            return Path(argv[i + 1]).resolve()
        if a.startswith("--tree="):
            return Path(a.split("=", 1)[1]).resolve()
    return ROOT


sys.path.insert(0, str(_tree_of(sys.argv)))  # the tree under test is the mpcgen imported here

import mpcgen.cli  # noqa: E402 - after the tree under test is put first on the path
from mpcgen.config import ConfigError, limits, load, parse  # noqa: E402 - after the tree under test is put first on the path
from mpcgen.config.constraints import MAX_ROWS  # noqa: E402 - after the tree under test is put first on the path
from mpcgen.laws import gradient_extended, law_data, python_laws  # noqa: E402 - after the tree under test is put first on the path
from mpcgen.runtime import CController, compile_config, laws_of_module  # noqa: E402 - after the tree under test is put first on the path

MEM_BUDGET_KB = 2 * 1024 * 1024  # 2 GB of peak resident memory per case
WALL_FACTOR = 5  # a case's time limit is CPU time (its own and its children's, as on an idle
# 2-core host); it is stopped after this many times the limit of wall time (a loaded host)
NAN, INF = float("nan"), float("inf")
ROOT_USER = "either" if os.geteuid() == 0 else "refuse"  # the expectation of a permission case


# ------------------------------------------------------------------------------------------
# A minimal TOML writer (the configs are dicts; values include nan and inf)


def _tv(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_tv(e) for e in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{json.dumps(k)} = {_tv(e)}" for k, e in v.items()) + "}"
    if isinstance(v, Raw):
        return v.text
    raise TypeError(v)


class Raw:
    """A TOML value written as it is (for values no Python object spells)."""

    def __init__(self, text: str):
        self.text = text


def _is_table_array(v) -> bool:
    return isinstance(v, list) and v and all(isinstance(e, dict) for e in v)


def dumps(d: dict, prefix: str = "") -> str:
    """``d`` as TOML: scalars and arrays first, then sub-tables and arrays of tables."""
    lines = []
    d = {k: v for k, v in d.items() if v is not None}  # None: the key left out
    for k, v in d.items():
        if not isinstance(v, dict) and not _is_table_array(v):
            lines.append(f"{json.dumps(k) if not re.fullmatch(r'[A-Za-z0-9_-]+', k) else k} = {_tv(v)}")
    for k, v in d.items():
        name = f"{prefix}.{k}" if prefix else k
        if isinstance(v, dict):
            lines.append(f"\n[{name}]")
            lines.append(dumps(v, name))
        elif _is_table_array(v):
            for e in v:
                lines.append(f"\n[[{name}]]")
                lines.append(dumps(e, name))
    return "\n".join(x for x in lines if x != "")


# ------------------------------------------------------------------------------------------
# Base configs


def servo(**extra) -> dict:
    """A damped mass with an observer, output, rate and row constraints, a region: every
    controller table of a general config."""
    c = {
        "Ts": 0.1,
        "N": 10,
        "Q": [10.0],
        "R": [0.1],
        "u_min": [-1.0],
        "u_max": [1.0],
        "u_ref": [0.0],
        "law": "qp",
        "y_min": [-2.0],
        "y_max": [2.0],
        "du_min": [-0.5],
        "du_max": [0.5],
        "Rd": [0.01],
        "model": {"A": [[0.0, 1.0], [0.0, -0.5]], "B": [[0.0], [1.0]], "C": [[1.0, 0.0]]},
        "observer": {
            "disturbance": "input",
            "rate": 50.0,
            "delay": 0.0,
            "process_noise": [1e-6, 1e-6, 1e-4],
            "measurement_noise": [1e-4],
        },
        "constraint": [{"Ax": [[0.0, 1.0]], "lb": [-1.0], "ub": [1.0]}],
        "region": {"state": [[-1.0, 1.0], [-1.0, 1.0], [-0.1, 0.1]], "reference": [[-1.0, 1.0]]},
    }
    c.update(extra)
    return c


def general(**ctl) -> dict:
    c = servo(**ctl)
    if c.get("observer") is None and "region" not in ctl:  # no disturbance state
        c["region"] = {"state": [[-1.0, 1.0], [-1.0, 1.0]], "reference": [[-1.0, 1.0]]}
    return {
        "name": "rv",
        "controllers": {"c": c},
        "sim": {"scenario": [{"name": "step", "duration": 2.0, "reference": [{"step": 0.5, "at": 0.5}]}]},
    }


def soft_servo(**extra) -> dict:
    c = servo(y_soft=[True], soft_weight=1.0, soft_l1=100.0)
    del c["observer"]
    c["region"] = {"state": [[-1.0, 1.0], [-1.0, 1.0]], "reference": [[-1.0, 1.0]]}
    c.update(extra)
    return c


def box(**extra) -> dict:
    """A discrete double integrator with input bounds only (the box QP, and explicit)."""
    c = {
        "Ts": 1.0,
        "N": 5,
        "Q": [1.0],
        "R": [0.1],
        "u_min": [-1.0],
        "u_max": [1.0],
        "model": {"A": [[1.0, 1.0], [0.0, 1.0]], "B": [[0.5], [1.0]], "C": [[1.0, 0.0]], "discrete": True},
    }
    c.update(extra)
    return c


def quad_text() -> str:
    return (ROOT / "config.toml").read_text()


def quad(section: str, key: str, value) -> str:
    """config.toml with ``key = value`` set in ``[section]`` (appended to the table, or the
    table added; for a key already there, that line replaced)."""
    text = quad_text()
    line = f"{key} = {_tv(value)}"
    head = f"[{section}]"
    lines = text.splitlines()
    if head not in lines:
        return text + f"\n{head}\n{line}\n"
    i = lines.index(head)
    j = i + 1
    while j < len(lines) and not lines[j].startswith("["):
        if re.match(rf"{re.escape(key)}\s*=", lines[j]):
            # a multi-line array: drop its continuation lines
            k = j + 1
            if lines[j].rstrip().endswith("["):
                while k < len(lines) and not lines[k].startswith("]"):
                    k += 1
                k += 1
            lines[j:k] = [line]
            return "\n".join(lines) + "\n"
        j += 1
    lines.insert(i + 1, line)
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------------------------------
# Cases


@dataclass
class Case:
    name: str
    argv: list[str]  # {cfg} is the config's path
    files: dict[str, str] = field(default_factory=dict)
    expect: str = "refuse"  # "refuse", "work" or "either"
    needle: str | None = None  # a refusal's line must hold it (the field)
    timeout: float = 60.0
    oracle: str | None = None
    allow_status: tuple[int, ...] = (0,)


CHECK = ["check", "{cfg}", "--no-certify"]
CHECK_FULL = ["check", "{cfg}"]
BUILD = ["build", "{cfg}", "--out", "out", "--build-dir", "bld"]
BUILD_NC = ["build", "{cfg}", "--out", "out", "--no-compile"]


def cfg_case(name, cfg, argv=CHECK, expect="refuse", needle=None, timeout=60.0, files=None) -> Case:
    text = cfg if isinstance(cfg, str) else dumps(cfg)
    return Case(name, list(argv), {"cfg.toml": text, **(files or {})}, expect, needle, timeout)


# bad values by kind: (label, value, expect)
SCALAR_POS = [
    ("neg", -1.0, "refuse"),
    ("zero", 0.0, "refuse"),
    ("nan", NAN, "refuse"),
    ("inf", INF, "refuse"),
    ("huge", 1e300, "either"),
    ("tiny", 1e-300, "either"),
    ("str", "x", "refuse"),
    ("bool", True, "refuse"),
    ("list", [1.0], "refuse"),
]
INTEGER = [
    ("neg", -1, "refuse"),
    ("zero", 0, "refuse"),
    ("float", 2.5, "refuse"),
    ("huge", 9223372036854775807, "refuse"),
    ("str", "10", "refuse"),
    ("bool", True, "refuse"),
]


def vec_bad(n: int):
    return [
        ("short", [1.0] * (n + 1), "refuse"),
        ("nan", [NAN] * n, "refuse"),
        ("inf", [INF] * n, "refuse"),
        ("huge", [1e300] * n, "either"),
        ("max", [1.7976931348623157e308] * n, "either"),
        ("neg", [-1.0] * n, "either"),
        ("empty", [], "refuse"),
        ("str", "x", "refuse"),
        ("nested", [[1.0]] * n, "either" if n == 1 else "refuse"),
        ("zero", [0.0] * n, "either"),
    ]


def pick(bads, labels):
    return [b for b in bads if b[0] in labels]


def value_cases() -> list[Case]:
    out: list[Case] = []
    key = "controllers.c"
    # controller scalars
    for k, bads in (
        ("Ts", pick(SCALAR_POS, ["neg", "zero", "nan", "huge", "tiny", "str"])),
        ("input_guard", pick(SCALAR_POS, ["neg", "nan", "huge", "tiny"])),
        ("soft_weight", pick(SCALAR_POS, ["neg", "nan", "huge", "tiny"])),
        ("soft_l1", pick(SCALAR_POS, ["neg", "nan", "huge", "tiny"])),
    ):
        for lab, v, ex in bads:
            mk = soft_servo if k.startswith("soft") else servo
            cfg = {"name": "rv", "controllers": {"c": mk(**{k: v})}}
            out.append(
                cfg_case(f"value.controller.{k}.{lab}", cfg, CHECK_FULL if ex == "either" else CHECK, ex, f"{key}.{k}")
            )
    for k, bads in (("N", INTEGER), ("qp_max_iter", INTEGER), ("Nc", pick(INTEGER, ["neg", "zero", "huge", "float"]))):
        for lab, v, ex in bads:
            out.append(cfg_case(f"value.controller.{k}.{lab}", general(**{k: v}), CHECK, ex, f"{key}.{k}"))
    out.append(cfg_case("value.controller.N.501", general(N=501), CHECK, "refuse", f"{key}.N"))
    out.append(cfg_case("value.controller.Nc.above_N", general(Nc=11), CHECK, "refuse", f"{key}.Nc"))
    # vectors of the controller
    for k, n in (
        ("Q", 1),
        ("R", 1),
        ("u_min", 1),
        ("u_max", 1),
        ("u_ref", 1),
        ("y_min", 1),
        ("y_max", 1),
        ("du_min", 1),
        ("du_max", 1),
        ("Rd", 1),
    ):
        labs = ["short", "nan", "huge", "max", "neg", "empty", "nested"]
        if k in ("Q", "R", "Rd"):
            labs.append("zero")
        for lab, v, ex in pick(vec_bad(n), labs):
            if k in ("u_min", "u_max", "u_ref", "y_min", "y_max", "du_min", "du_max") and lab == "neg":
                continue
            cfg = general(**{k: v})
            out.append(
                cfg_case(f"value.controller.{k}.{lab}", cfg, CHECK_FULL if ex == "either" else CHECK, ex, f"{key}.{k}")
            )
    # matrices and choices
    out += [
        cfg_case("value.controller.Q.asym", general(Q=[[1.0, 2.0], [0.0, 1.0]]), CHECK, "refuse", f"{key}.Q"),
        cfg_case("value.controller.R.indefinite", general(R=[-1.0]), CHECK, "refuse", f"{key}.R"),
        cfg_case("value.controller.law.bad", general(law="lqr"), CHECK, "refuse", f"{key}.law"),
        cfg_case("value.controller.law.explicit_rows", general(law="explicit"), CHECK, "refuse", f"{key}.law"),
        cfg_case("value.controller.optimize.bad", general(optimize="fast"), CHECK, "refuse", f"{key}.optimize"),
        cfg_case("value.controller.terminal.bad", general(terminal="lqr"), CHECK, "refuse", f"{key}.terminal"),
        cfg_case("value.controller.terminal.neg", general(terminal=[-1.0, -1.0]), CHECK, "refuse", f"{key}.terminal"),
        cfg_case(
            "value.controller.terminal.huge", general(terminal=[1e300, 1e300]), CHECK_FULL, "either", f"{key}.terminal"
        ),
        cfg_case(
            "value.controller.terminal.dare_box",
            {"name": "rv", "controllers": {"c": box(terminal="dare")}},
            CHECK_FULL,
            "work",
        ),
        cfg_case("value.controller.u_min.above_max", general(u_min=[2.0]), CHECK, "refuse", f"{key}.u_min"),
        cfg_case("value.controller.u_ref.outside", general(u_ref=[5.0]), CHECK, "refuse", f"{key}.u_ref"),
        cfg_case("value.controller.y_min.above_max", general(y_min=[3.0]), CHECK, "refuse", f"{key}.y_"),
        cfg_case(
            "value.controller.du_min.above_max", general(du_min=[1.0], du_max=[0.5]), CHECK, "refuse", f"{key}.du_"
        ),
        cfg_case(
            "value.controller.move_blocks.sum", general(move_blocks=[1, 2]), CHECK, "refuse", f"{key}.move_blocks"
        ),
        cfg_case(
            "value.controller.move_blocks.zero", general(move_blocks=[0, 10]), CHECK, "refuse", f"{key}.move_blocks"
        ),
        cfg_case("value.controller.move_blocks.both", general(move_blocks=[5, 5], Nc=2), CHECK, "refuse", f"{key}.Nc"),
        cfg_case(
            "value.controller.y_soft.no_bounds",
            {"name": "rv", "controllers": {"c": soft_servo(y_min=None)}},
            CHECK,
            "refuse",
            None,
        ),
        cfg_case(
            "value.controller.y_soft.len",
            {"name": "rv", "controllers": {"c": soft_servo(y_soft=[True, False])}},
            CHECK,
            "refuse",
            f"{key}.y_soft",
        ),
        cfg_case("value.controller.unknown_key", general(Qf=[1.0]), CHECK, "refuse", f"{key}.Qf"),
        cfg_case(
            "value.controller.name.keyword",
            {"name": "rv", "controllers": {"int": servo()}},
            CHECK,
            "refuse",
            "controllers.int",
        ),
        cfg_case(
            "value.controller.name.clash",
            {"name": "rv", "controllers": {"rv_solver": servo()}},
            CHECK,
            "refuse",
            "controllers.rv_solver",
        ),
        cfg_case(
            "value.controller.name.case",
            {"name": "rv", "controllers": {"a": box(), "A": box()}},
            CHECK,
            "refuse",
            "controllers.",
        ),
    ]
    # the soft_servo with y_min=None: drop the key
    for c in out:
        if c.name == "value.controller.y_soft.no_bounds":
            d = {"name": "rv", "controllers": {"c": soft_servo()}}
            del d["controllers"]["c"]["y_min"], d["controllers"]["c"]["y_max"]
            c.files["cfg.toml"] = dumps(d)
    # model table
    mk = "controllers.c.model"
    for k, v, ex in (
        ("A", [[0.0, 1.0]], "refuse"),
        ("A", [[NAN, 1.0], [0.0, 0.0]], "refuse"),
        ("A", [[1e200, 0.0], [0.0, 0.0]], "either"),
        ("A", [[0.0, 1.0], [2.0, 0.0]], "either"),
        ("B", [[0.0]], "refuse"),
        ("B", [[0.0], [1e300]], "either"),
        ("B", [[0.0], [0.0]], "either"),
        ("C", [[1.0]], "refuse"),
        ("C", [[1e300, 0.0]], "either"),
        ("C", [[0.0, 0.0]], "either"),
        ("D", [[1.0, 2.0]], "refuse"),
        ("affine", [1.0], "refuse"),
        ("affine", [0.0, 1e300], "either"),
        ("discrete", "yes", "refuse"),
        ("discrete", True, "refuse"),
        ("states", [1, 2], "refuse"),
        ("states", ["a"], "refuse"),
        ("outputs", ["y", "y2"], "refuse"),
        ("inputs", ["u", "u"], "refuse"),
        ("A", [[0.0, 1.0], [0.0, "x"]], "refuse"),
        ("zz", 1.0, "refuse"),
    ):
        model = dict(servo()["model"])
        model[k] = v
        lab = re.sub(r"\W+", "_", json.dumps(v))[:20]
        needle = ("discrete" if k == "discrete" else f"{mk}.{k}") if ex == "refuse" else None
        out.append(
            cfg_case(
                f"value.model.{k}.{lab}", general(model=model), CHECK_FULL if ex == "either" else CHECK, ex, needle
            )
        )
    # observer table
    ok = "controllers.c.observer"
    obs_bad = [
        ("disturbance", "both", "refuse"),
        ("disturbance", 1, "refuse"),
        ("rate", -1.0, "refuse"),
        ("rate", 1e-300, "refuse"),
        ("rate", 1e6, "either"),
        ("rate", 1e7, "either"),
        ("rate", NAN, "refuse"),
        ("delay", -0.1, "refuse"),
        ("delay", 2.0, "refuse"),
        ("delay", 0.3, "either"),
        ("derivative_of", [5], "refuse"),
        ("derivative_of", [1, 1], "refuse"),
        ("derivative_of", 1, "refuse"),
        ("derivative_bias", 1, "refuse"),
        ("process_noise", [1.0], "refuse"),
        ("process_noise", [-1.0] * 3, "refuse"),
        ("process_noise", [1e300] * 3, "either"),
        ("process_noise", [0.0] * 3, "either"),
        ("measurement_noise", [0.0], "refuse"),
        ("measurement_noise", [1e300], "either"),
        ("measurement_noise", [1e-300], "either"),
        ("gate", -1.0, "refuse"),
        ("gate", 1e300, "either"),
        ("gate", 0.0, "either"),
        ("max_std", 0.0, "refuse"),
        ("max_std", 1e-300, "either"),
        ("gate_reset", 0, "refuse"),
        ("gate_reset", 10**9, "refuse"),
        ("max_delay", 5.0, "refuse"),
        ("max_delay", 1.0, "either"),
        ("initial_std", [1e200] * 3, "either"),
        ("initial_std", [0.0, 0.0, 1e15], "either"),
        ("initial_std", [-1.0] * 3, "refuse"),
        ("initial_std", [1.0], "refuse"),
        ("initial_std", [NAN] * 3, "refuse"),
        ("zz", 1, "refuse"),
    ]
    for k, v, ex in obs_bad:
        o = dict(servo()["observer"])
        o[k] = v
        lab = re.sub(r"\W+", "_", json.dumps(v))[:20]
        out.append(
            cfg_case(
                f"value.observer.{k}.{lab}",
                general(observer=o),
                BUILD if ex == "either" else CHECK,
                ex,
                f"{ok}.{k}" if ex == "refuse" else None,
            )
        )
    # observer rate x max_delay at the memory edge
    o = dict(servo()["observer"], rate=1e5, max_delay=1.0)
    out.append(cfg_case("value.observer.rate_x_max_delay", general(observer=o), BUILD, "either", None))
    o = dict(servo()["observer"], disturbance="output")
    out.append(
        cfg_case(
            "value.observer.unstable_output",
            general(observer=o, model={"A": [[0.0, 1.0], [2.0, 0.0]], "B": [[0.0], [1.0]], "C": [[1.0, 0.0]]}),
            BUILD,
            "either",
        )
    )
    # region table
    rk = "controllers.c.region"
    for k, v in (
        ("state", [[1.0, -1.0], [0.0, 1.0], 0.0]),
        ("state", [[0.0, 1.0]]),
        ("state", [[NAN, 1.0], 0.0, 0.0]),
        ("reference", [[0.0, 1.0, 2.0]]),
        ("reference_profile", "ramp"),
        ("desired", [5.0, 1.0]),
        ("previous_input", ["x"]),
        ("zz", 1),
    ):
        r = dict(servo()["region"])
        r[k] = v
        out.append(
            cfg_case(
                f"value.region.{k}.{re.sub(r'[^a-z0-9]+', '_', json.dumps(v))[:16]}",
                general(region=r),
                CHECK,
                "refuse",
                f"{rk}.{k}",
            )
        )
    r = dict(servo()["region"], state=[[-1e300, 1e300], [-1.0, 1.0], [-0.1, 0.1]])
    out.append(cfg_case("value.region.state.huge", general(region=r), CHECK_FULL, "either", f"{rk}.state"))
    # constraint tables
    ck = "controllers.c.constraint[0]"
    for k, v, ex in (
        ("Ax", [[0.0]], "refuse"),
        ("Ax", [[0.0, 1e300]], "refuse"),
        ("Ax", [[0.0, 0.0]], "refuse"),
        ("Au", [[1e300]], "refuse"),
        ("Au", [[1.0, 1.0]], "refuse"),
        ("lb", [2.0], "refuse"),
        ("lb", [NAN], "refuse"),
        ("ub", [1e300], "refuse"),
        ("ub", [-INF], "refuse"),
        ("steps", [0], "refuse"),
        ("steps", [11], "refuse"),
        ("steps", [], "refuse"),
        ("soft", -1.0, "refuse"),
        ("soft", 1e300, "refuse"),
        ("soft", 1e12, "refuse"),
        ("soft", 1e-300, "either"),
        ("zz", 1, "refuse"),
    ):
        row = dict(servo()["constraint"][0])
        row[k] = v
        lab = re.sub(r"\W+", "_", json.dumps(v))[:16]
        out.append(
            cfg_case(
                f"value.constraint.{k}.{lab}",
                general(constraint=[row]),
                CHECK_FULL if ex == "either" else CHECK,
                ex,
                f"{ck}.{k}" if ex == "refuse" else None,
            )
        )
    out.append(
        cfg_case(
            "value.constraint.contradictory",
            general(constraint=[{"Ax": [[1.0, 0.0]], "lb": [1.0]}, {"Ax": [[1.0, 0.0]], "ub": [0.0]}]),
            CHECK_FULL,
            "either",
            None,
        )
    )
    out.append(
        cfg_case("value.constraint.neither_side", general(constraint=[{"Ax": [[1.0, 0.0]]}]), CHECK, "refuse", f"{ck}")
    )
    # top level
    out += [
        cfg_case("value.top.name.bad", dict(general(), name="a b"), CHECK, "either"),
        cfg_case("value.top.name.long", dict(general(), name="n" * 200), CHECK, "refuse", "name"),
        cfg_case("value.top.name.int", dict(general(), name=3), CHECK, "refuse", "name"),
        cfg_case("value.top.allow_code.str", dict(general(), allow_code="yes"), CHECK, "refuse", "allow_code"),
        cfg_case("value.top.unknown", dict(general(), extra=1), CHECK, "refuse", "extra"),
        cfg_case("value.top.controllers.empty", {"name": "rv", "controllers": {}}, CHECK, "refuse", "controllers"),
        cfg_case("value.top.controllers.missing", {"name": "rv"}, CHECK, "refuse", "controllers"),
        cfg_case(
            "value.top.controllers.17",
            {"name": "rv", "controllers": {f"c{i}": box() for i in range(17)}},
            CHECK,
            "refuse",
            "controllers",
        ),
    ]
    # [target] and [analysis] on the general config
    for k, v, ex in (
        ("timing", "wall", "refuse"),
        ("clock_mhz", 0.0, "refuse"),
        ("clock_mhz", 1e300, "refuse"),
        ("ipc", NAN, "refuse"),
        ("solve_base_us", -1.0, "refuse"),
        ("iteration_us", 1e300, "refuse"),
        ("scale", 0.0, "refuse"),
        ("budget_us", {"zz": 1.0}, "refuse"),
        ("budget_us", {"c": -1.0}, "refuse"),
        ("budget_us", {"c": 1e-300}, "either"),
        ("default_budget_fraction", -1.0, "refuse"),
        ("default_budget_fraction", 1e300, "either"),
    ):
        out.append(
            cfg_case(
                f"value.target.{k}.{re.sub(r'[^a-z0-9]+', '_', json.dumps(v))[:12]}",
                dict(general(), target={k: v}),
                CHECK_FULL if ex == "either" else CHECK,
                ex,
                f"target.{k}" if ex == "refuse" else None,
            )
        )
    for k, v, ex in (
        ("delay", {"zz": 0.01}, "refuse"),
        ("delay", {"c": -1.0}, "refuse"),
        ("resolution", 0.0, "refuse"),
        ("resolution", 1e-12, "either"),
        ("min_delay_margin", NAN, "refuse"),
        ("min_gain_margin", 0.5, "refuse"),
        ("min_gain_margin", 1e300, "either"),
    ):
        out.append(
            cfg_case(
                f"value.analysis.{k}.{re.sub(r'[^a-z0-9]+', '_', json.dumps(v))[:12]}",
                dict(general(), analysis={k: v}),
                ["check", "{cfg}", "--no-certify", "--strict"],
                ex,
                f"analysis.{k}" if ex == "refuse" else None,
            )
        )
    # [[sim.scenario]] of a general config: flown by mpcgen sim
    SIM = ["sim", "{cfg}", "--out", "out", "--build-dir", "bld", "--quiet"]
    for lab, sc, ex, nd in (
        ("ok", {"name": "s", "duration": 1.0, "reference": [{"step": 0.5}]}, "work", None),
        ("duration_huge", {"name": "s", "duration": 1e300}, "refuse", "sim.scenario[0].duration"),
        ("duration_nan", {"name": "s", "duration": NAN}, "refuse", "sim.scenario[0].duration"),
        ("x0_len", {"name": "s", "x0": [1.0]}, "refuse", "sim.scenario[0].x0"),
        ("x0_huge", {"name": "s", "duration": 1.0, "x0": [1e300, 0.0, 0.0]}, "either", None),
        ("noise_inf", {"name": "s", "noise": INF}, "refuse", "sim.scenario[0].noise"),
        ("name_bad", {"name": "../x"}, "refuse", "sim.scenario[0].name"),
        ("ctl_bad", {"name": "s", "controller": "zz"}, "refuse", "sim.scenario[0].controller"),
        ("sine_no_period", {"name": "s", "reference": [{"sine": 1.0}]}, "refuse", "period"),
        ("period_zero", {"name": "s", "reference": [{"sine": 1.0, "period": 0.0}]}, "refuse", "period"),
        ("step_huge", {"name": "s", "duration": 1.0, "reference": [{"step": 1e300}]}, "either", None),
        ("output_bad", {"name": "s", "reference": [{"output": 3, "step": 1.0}]}, "refuse", "output"),
    ):
        cfg = dict(general(), sim={"scenario": [sc]})
        out.append(cfg_case(f"value.scenario.{lab}", cfg, SIM, ex, nd, timeout=120))
    out += quad_value_cases()
    return out


VEHICLE_SCALARS = (
    "mass",
    "g",
    "arm_roll",
    "arm_pitch",
    "thrust_max",
    "lift_constant",
    "yaw_coefficient",
    "motor_tau",
    "rotor_inertia",
    "pwm_map_voltage",
    "battery_capacity_ah",
    "battery_v_full",
    "battery_v_cutoff",
    "battery_r_internal",
)
VEHICLE_VECTORS = ("inertia", "model_inertia", "drag_linear", "drag_angular")


def quad_value_cases() -> list[Case]:
    """Bad and absurd values of [vehicle], [sim], [[cascade]] and the quadrotor's controllers
    (config.toml with one key changed)."""
    out = []
    for k in VEHICLE_SCALARS:
        for lab, v, ex in (("neg", -1.0, "refuse"), ("huge", 1e300, "either")):
            if k in ("rotor_inertia", "battery_r_internal") and lab == "neg":
                pass
            out.append(
                cfg_case(
                    f"value.vehicle.{k}.{lab}",
                    quad("vehicle", k, v),
                    CHECK,
                    ex,
                    f"vehicle.{k}" if ex == "refuse" else None,
                )
            )
    for k in VEHICLE_VECTORS:
        for lab, v, ex in (("len", [1.0], "refuse"), ("huge", [1e300] * 3, "either"), ("nan", [NAN] * 3, "refuse")):
            out.append(
                cfg_case(
                    f"value.vehicle.{k}.{lab}",
                    quad("vehicle", k, v),
                    CHECK,
                    ex,
                    f"vehicle.{k}" if ex == "refuse" else None,
                )
            )
    out += [
        cfg_case(
            "value.vehicle.model_drag.str", quad("vehicle", "model_drag", "yes"), CHECK, "refuse", "vehicle.model_drag"
        ),
        cfg_case(
            "value.vehicle.pwm_map.singular",
            quad("vehicle", "pwm_map", [[1.0] * 4] * 4),
            CHECK,
            "refuse",
            "vehicle.pwm_map",
        ),
        cfg_case(
            "value.vehicle.pwm_map.shape",
            quad("vehicle", "pwm_map", [[1.0] * 3] * 4),
            CHECK,
            "refuse",
            "vehicle.pwm_map",
        ),
        cfg_case(
            "value.vehicle.cutoff_above_full",
            quad("vehicle", "battery_v_cutoff", 20.0),
            CHECK,
            "refuse",
            "vehicle.battery_v_cutoff",
        ),
    ]
    sim_floats = (
        "takeoff_altitude",
        "lemniscate_altitude",
        "physics_dt",
        "mocap_rate",
        "mocap_noise",
        "mocap_latency",
        "imu_angle_noise",
        "imu_rate_noise",
        "accel_noise",
        "velocity_filter_hz",
        "gust_force",
        "gust_noise",
        "gust_tau",
        "gust_ramp",
        "gust_direction_deg",
        "wind_duration",
        "hover_current",
        "battery_soc0",
        "battery_thrust_exponent",
        "piv_rate",
        "rejoin_time",
    )
    for k in sim_floats:
        for lab, v, ex in (("neg", -1.0, "refuse"), ("huge", 1e300, "either")):
            if k == "gust_direction_deg" and lab == "neg":
                ex = "either"
            out.append(
                cfg_case(f"value.sim.{k}.{lab}", quad("sim", k, v), CHECK, ex, f"sim.{k}" if ex == "refuse" else None)
            )
    for k, v in (
        ("attitude_reference", "free"),
        ("gust_intervals", "x"),
        ("deadline_policy", "drop"),
        ("seed", -1),
        ("seed", 2**63 - 1),
        ("preview", 1),
        ("scenario", 3),
    ):
        out.append(
            cfg_case(
                f"value.sim.{k}.{re.sub(r'[^a-z0-9]+', '_', json.dumps(v))[:12]}",
                quad("sim", k, v),
                CHECK,
                "refuse" if k != "seed" or v < 0 else "either",
                f"sim.{k}",
            )
        )
    # flown: a short wind hover with an absurd but accepted sim value
    FLY = ["sim", "{cfg}", "--scenario", "wind", "--controller", "mpc", "--out", "out", "--build-dir", "bld", "--quiet"]
    for k, v in (("gust_force", 1e6), ("mocap_noise", 10.0), ("gust_direction_deg", 1e9)):
        text = quad("sim", k, v).replace("[sim]\n", "[sim]\nwind_duration = 1.0\n", 1)
        out.append(cfg_case(f"value.sim_flown.{k}", text, FLY, "either", None, timeout=180))
    # cascade
    for lab, v in (
        ("from_bad", {"from": "zz", "to": "attitude", "into": [1, 0]}),
        ("into_len", {"from": "xy", "to": "attitude", "into": [1]}),
        ("into_range", {"from": "xy", "to": "attitude", "into": [1, 9]}),
        ("self", {"from": "xy", "to": "xy", "into": [1, 0]}),
        ("extra", {"from": "xy", "to": "attitude", "into": [1, 0], "gain": 2.0}),
    ):
        text = quad_text().replace(
            '[[cascade]]\nfrom = "xy"\nto = "attitude"\ninto = [1, 0]',
            "[[cascade]]\n" + "\n".join(f"{a} = {_tv(b)}" for a, b in v.items()),
        )
        out.append(cfg_case(f"value.cascade.{lab}", text, CHECK, "refuse", "cascade"))
    # the quadrotor's controllers
    for sec, k, v, ex in (
        ("controllers.xy", "Q", [1e308, 1e308], "either"),
        ("controllers.altitude", "Q", [1e308], "either"),
        ("controllers.altitude", "R", [1e-300], "either"),
        ("controllers.xy", "N", 500, "either"),
        ("controllers.attitude", "model", "quadrotor.yaw", "refuse"),
        ("controllers.altitude.observer", "rate", 1e-300, "refuse"),
        ("controllers.altitude.observer", "initial_std", [0.0, 0.0, 1e15, 0.0], "either"),
        ("controllers.altitude.observer", "initial_std", [1e200] * 4, "either"),
        ("controllers.xy.observer", "gate", 1e300, "either"),
    ):
        out.append(
            cfg_case(
                f"value.quad.{sec.split('.', 1)[1]}.{k}.{re.sub(r'[^a-z0-9]+', '_', json.dumps(v))[:10]}",
                quad(sec, k, v),
                BUILD if ex == "either" else CHECK,
                ex,
                f"{sec}.{k}" if ex == "refuse" else None,
                timeout=120,
            )
        )
    return out


def type_cases() -> list[Case]:
    """Wrong types at the tables themselves and broken TOML."""
    raw = [
        ("type.toml.syntax", "name = \n", "cfg.toml"),
        ("type.toml.binary", "\x00\x01\x02", "cfg.toml"),
        ("type.toml.deep", "a = " + "[" * 5000 + "]" * 5000 + "\n", "cfg.toml"),
        ("type.toml.dup", "name = 'a'\nname = 'b'\n", "cfg.toml"),
        ("type.toml.latin1", "name = 'caf\xe9'\n", None),
    ]
    out = [Case(n, list(CHECK), {"cfg.toml": t} if f else {}, "refuse", "cfg.toml") for n, t, f in raw]
    out[-1].files = {"cfg.toml": None}  # written as latin-1 bytes below
    for sec, v in (
        ("controllers", 1),
        ("controllers", [1]),
        ("vehicle", 1),
        ("sim", "x"),
        ("target", [1]),
        ("analysis", 2.0),
        ("cascade", 1),
        ("cascade", [1]),
    ):
        d = general() if sec not in ("vehicle", "cascade") else None
        if d is not None:
            d[sec] = v
            text = dumps(d)
        else:
            text = dumps(general()) + f"\n{sec} = {_tv(v)}\n"
            text = text.replace('name = "rv"', f'name = "rv"\n{sec} = {_tv(v)}', 1).rsplit("\n", 2)[0] + "\n"
        out.append(cfg_case(f"type.{sec}.{type(v).__name__}", text, CHECK, "refuse", sec))
    for k, v in (
        ("model", 3),
        ("model", [1.0]),
        ("observer", 1),
        ("observer", [1]),
        ("region", "all"),
        ("constraint", {"Ax": [[1.0, 0.0]]}),
        ("constraint", [1]),
        ("y_soft", True),
        ("Q", {"a": 1}),
    ):
        out.append(
            cfg_case(
                f"type.controller.{k}.{type(v).__name__}", general(**{k: v}), CHECK, "refuse", f"controllers.c.{k}"
            )
        )
    d = general()
    d["controllers"] = {"c": 1}
    out.append(cfg_case("type.controller.table", d, CHECK, "refuse", "controllers.c"))
    return out


def file_cases() -> list[Case]:
    cas = (
        "import casadi as ca\nx, u = ca.SX.sym('x', 2), ca.SX.sym('u', 1)\n"
        "ca.Function('f', [x, u], [ca.vertcat(x[1], u[0])]).save('m.casadi')\n"
    )
    model_c = {"casadi": "m.casadi", "C": [[1.0, 0.0]]}
    return [
        Case("file.config.missing", ["check", "nope.toml", "--no-certify"], {}, "refuse", "nope.toml"),
        Case("file.config.dir", ["check", ".", "--no-certify"], {}, "refuse", "."),
        Case("file.config.devnull", ["check", "/dev/null", "--no-certify"], {}, "refuse", None),
        Case(
            "file.config.unreadable",
            ["check", "{cfg}", "--no-certify"],
            {"cfg.toml": "@unreadable"},
            ROOT_USER,  # permissions do not bind root: then either
            "cfg.toml",
        ),
        Case("file.config.big", ["check", "{cfg}", "--no-certify"], {"cfg.toml": "@big"}, "refuse", "cfg.toml"),
        Case("file.config.fifo", ["check", "fifo.toml", "--no-certify"], {"fifo.toml": "@fifo"}, "refuse", "fifo.toml"),
        cfg_case("file.casadi.missing", general(model=model_c, observer=None), CHECK, "refuse", "casadi"),
        cfg_case(
            "file.casadi.garbage",
            general(model=model_c, observer=None),
            CHECK,
            "refuse",
            "casadi",
            files={"m.casadi": "not a casadi file " * 500},
        ),
        cfg_case(
            "file.casadi.truncated",
            general(model=model_c, observer=None),
            CHECK,
            "refuse",
            "casadi",
            files={"m.casadi": "@casadi_truncated", "mk.py": cas},
        ),
        cfg_case(
            "file.casadi.mutated",
            general(model=model_c, observer=None),
            CHECK,
            "refuse",
            "casadi",
            files={"m.casadi": "@casadi_mutated", "mk.py": cas},
        ),
        cfg_case(
            "file.casadi.ok",
            general(model=model_c, observer=None),
            CHECK,
            "work",
            files={"m.casadi": "@casadi_ok", "mk.py": cas},
        ),
        cfg_case("file.casadi.dir", general(model=dict(model_c, casadi="."), observer=None), CHECK, "refuse", "casadi"),
        cfg_case(
            "file.casadi.abs_missing",
            general(model=dict(model_c, casadi="/nonexistent/m.casadi"), observer=None),
            CHECK,
            "refuse",
            "casadi",
        ),
        Case(
            "file.out.is_file",
            ["build", "{cfg}", "--out", "cfg.toml/x", "--no-compile"],
            {"cfg.toml": dumps(general())},
            "refuse",
            "--out",
        ),
        Case(
            "file.out.readonly",
            ["build", "{cfg}", "--out", "ro/x", "--no-compile"],
            {"cfg.toml": dumps(general()), "ro": "@readonly_dir"},
            ROOT_USER,  # permissions do not bind root: then either
            "--out",
        ),
        Case(
            "file.build_dir.is_file",
            ["build", "{cfg}", "--out", "out", "--build-dir", "cfg.toml"],
            {"cfg.toml": dumps(general())},
            "refuse",
            "--build-dir",
        ),
        Case(
            "file.out.foreign_manifest",
            ["build", "{cfg}", "--out", "out", "--no-compile"],
            {"cfg.toml": dumps(general()), "out/manifest.json": '{"not": "mpcgen"}'},
            "refuse",
            "out",
        ),
        Case(
            "file.out.two_configs",
            ["build", "b.toml", "--out", "out", "--no-compile"],
            {
                "cfg.toml": dumps(general()),
                "b.toml": dumps(dict(general(), name="other")),
                "@pre": "build-cfg-into-out",
            },
            "either",
            "out",
        ),
        Case(
            "file.sim.out_is_file",
            ["sim", "{cfg}", "--out", "cfg.toml", "--quiet"],
            {"cfg.toml": dumps(general())},
            "refuse",
            "--out",
        ),
    ]


def size_cases() -> list[Case]:
    """Size-like keys at their biggest accepted values: check and build within 60 s, 2 GB."""

    def masses(n):
        nx = 2 * n
        A = [[0.0] * nx for _ in range(nx)]
        B = [[0.0] * n for _ in range(nx)]
        C = [[0.0] * nx for _ in range(n)]
        for i in range(n):
            A[2 * i][2 * i + 1] = 1.0
            A[2 * i + 1][2 * i + 1] = -0.1
            A[2 * i + 1][2 * i] = -1.0 - (i > 0) - (i < n - 1)
            if i > 0:
                A[2 * i + 1][2 * i - 2] = 1.0
            if i < n - 1:
                A[2 * i + 1][2 * i + 2] = 1.0
            B[2 * i + 1][i] = 1.0
            C[i][2 * i] = 1.0
        return {"A": A, "B": B, "C": C}

    def big(n, N, **extra):
        c = {
            "Ts": 0.1,
            "N": N,
            "Q": [10.0] * n,
            "R": [0.1] * n,
            "u_min": [-1.0] * n,
            "u_max": [1.0] * n,
            "model": masses(n),
        }
        c.update(extra)
        return {"name": "big", "controllers": {"c": c}}

    dim = limits.MAX_DIM
    wide = {
        "Ts": 0.1,
        "N": 2,
        "Q": [1.0] * dim,
        "R": [1.0] * dim,
        "u_min": [-1.0] * dim,
        "u_max": [1.0] * dim,
        "model": {
            "A": [[-1.0 if i == j else 0.0 for j in range(dim)] for i in range(dim)],
            "B": [[1.0 if i == j else 0.0 for j in range(dim)] for i in range(dim)],
            "C": [[1.0 if i == j else 0.0 for j in range(dim)] for i in range(dim)],
        },
    }
    rows_per_step = MAX_ROWS // 10
    many_rows = servo(
        constraint=[
            {
                "Ax": [[0.0, 1.0]] * rows_per_step,
                "lb": [-1.0 - 0.001 * i for i in range(rows_per_step)],
                "ub": [1.0 + 0.001 * i for i in range(rows_per_step)],
            }
        ]
    )
    del many_rows["y_min"], many_rows["y_max"], many_rows["du_min"], many_rows["du_max"]
    cases = []
    for lab, cfg in (
        ("nz1000_n500", big(2, 500)),
        ("nz1000_nu4", big(4, 250)),
        ("N500_qp", big(1, 500)),
        ("N500_rows", big(2, 500, y_min=[-0.9, -0.9], y_max=[0.9, 0.9])),
        ("N500_explicit", big(1, 500, law="explicit")),
        ("N500_size", big(1, 500, optimize="size")),
        ("dim60", {"name": "big", "controllers": {"c": wide}}),
        ("rows_max", {"name": "big", "controllers": {"c": many_rows}}),
        ("total_qp", {"name": "big", "controllers": {f"c{i}": big(2, 500)["controllers"]["c"] for i in range(3)}}),
        ("controllers16", {"name": "big", "controllers": {f"c{i}": box() for i in range(16)}}),
        ("qp_max_iter", {"name": "big", "controllers": {"c": box(qp_max_iter=limits.MAX_ITER_CAP)}}),
        ("observer_rate_max_delay", general(observer=dict(servo()["observer"], rate=1e4, max_delay=1.0))),
    ):
        for what, argv in (("check", CHECK_FULL), ("build", BUILD)):
            cases.append(cfg_case(f"size.{lab}.{what}", cfg, argv, "work", None, timeout=60))
    return cases


def code_cases() -> list[Case]:
    mod = (
        "import casadi as ca\ndef f():\n    x, u = ca.SX.sym('x', 2), ca.SX.sym('u', 1)\n"
        "    return ca.Function('f', [x, u], [ca.vertcat(x[1], u[0])])\n"
    )
    py = {"python": "um:f", "C": [[1.0, 0.0]]}

    def cfg(model, allow=None, **kw):
        d = general(model=model, observer=None)
        del d["controllers"]["c"]["observer"]
        if allow is not None:
            d = {"allow_code": allow, **d}
        return d

    def gen(name, body, expect, needle=None, allow=True, argv=CHECK):
        return cfg_case(name, cfg(py, allow), argv, expect, needle, files={"um.py": body})

    return [
        gen("code.python.no_opt_in", "open('RAN', 'w').write('1')\n" + mod, "refuse", "allow", allow=None),
        gen("code.python.opt_out", mod, "refuse", "allow_code", allow=False),
        gen("code.python.ok", mod, "work"),
        Case(
            "code.python.flag",
            ["check", "{cfg}", "--no-certify", "--allow-code"],
            {"cfg.toml": dumps(cfg(py)), "um.py": mod},
            "work",
        ),
        gen("code.python.exit0", "import sys\nsys.exit(0)\n", "refuse", "controllers.c.model.python"),
        gen("code.python.abort", "import os\ndef f():\n    os.abort()\n", "refuse", "controllers.c.model.python"),
        gen("code.python.raise", "def f():\n    raise KeyError('x')\n", "refuse", "controllers.c.model.python"),
        gen("code.python.hang", "def f():\n    while True: pass\n", "refuse", "controllers.c.model.python"),
        gen("code.python.returns_int", "def f():\n    return 3\n", "refuse", "controllers.c.model.python"),
        gen("code.python.no_function", mod, "refuse", "controllers.c.model.python", argv=CHECK)
        if False
        else cfg_case(
            "code.python.no_function",
            cfg({"python": "um:g", "C": [[1.0, 0.0]]}, True),
            CHECK,
            "refuse",
            "controllers.c.model.python",
            files={"um.py": mod},
        ),
        cfg_case(
            "code.python.no_module",
            cfg({"python": "nomod:f", "C": [[1.0, 0.0]]}, True),
            CHECK,
            "refuse",
            "controllers.c.model.python",
        ),
        cfg_case(
            "code.python.bad_spec",
            cfg({"python": "um", "C": [[1.0, 0.0]]}, True),
            CHECK,
            "refuse",
            "controllers.c.model.python",
            files={"um.py": mod},
        ),
        cfg_case(
            "code.python.path_escape",
            cfg({"python": "../../etc/passwd:f", "C": [[1.0, 0.0]]}, True),
            CHECK,
            "refuse",
            "controllers.c.model.python",
        ),
        gen("code.python.memory", "def f():\n    x = bytearray(10**11)\n", "refuse", "controllers.c.model.python"),
        gen("code.python.syntax", "def f(:\n", "refuse", "controllers.c.model.python"),
        cfg_case(
            "code.casadi.external",
            cfg({"casadi": "ext.casadi", "C": [[1.0, 0.0]]}),
            CHECK,
            "refuse",
            "casadi",
            files={"ext.casadi": "@casadi_external"},
        ),
        cfg_case(
            "code.casadi.both",
            cfg({"casadi": "m.casadi", "python": "um:f", "C": [[1.0, 0.0]]}, True),
            CHECK,
            "refuse",
            "controllers.c.model",
        ),
    ]


def observer_cases() -> list[Case]:
    return [
        Case(f"observer.{n}", [], {}, "work", oracle=f"observer_{n}", timeout=120)
        for n in ("unstable_gap", "initial_std", "bad_x0", "fuzz", "quad_wind_initial_std")
    ]


def qp_cases() -> list[Case]:
    return [
        Case(f"qp.{n}", [], {}, "work", oracle=f"qp_{n}", timeout=120)
        for n in ("soft_extreme", "hard_au", "setters_inf", "degenerate_rows", "planted_box", "l1_reference")
    ]


def cli_cases() -> list[Case]:
    g = dumps(general())
    F = {"cfg.toml": g}
    Q = {"cfg.toml": quad_text()}
    out = [
        Case("cli.none", [], {}, "refuse", "COMMAND"),
        Case("cli.unknown_cmd", ["fly"], {}, "refuse", "fly"),
        Case("cli.version", ["--version"], {}, "work"),
        Case("cli.help", ["--help"], {}, "work"),
    ]
    for cmd in ("check", "build", "sim", "campaign", "faults", "bench"):
        out += [
            Case(f"cli.{cmd}.help", [cmd, "--help"], {}, "work"),
            Case(f"cli.{cmd}.no_config", [cmd], {}, "refuse", "config"),
            Case(f"cli.{cmd}.unknown_flag", [cmd, "{cfg}", "--frobnicate"], F, "refuse", "--frobnicate"),
            Case(
                f"cli.{cmd}.missing_file",
                [cmd, "nope.toml", *(["--flights", "1"] if cmd == "campaign" else [])],
                {},
                "refuse",
                "nope.toml",
            ),
        ]
    out += [
        Case("cli.check.samples0", ["check", "{cfg}", "--samples", "0"], F, "refuse", "--samples"),
        Case("cli.check.samples_str", ["check", "{cfg}", "--samples", "x"], F, "refuse", "--samples"),
        Case("cli.check.samples_huge", ["check", "{cfg}", "--samples", "1000000000000"], F, "either", "--samples"),
        Case(
            "cli.check.max_regions0",
            ["check", "{cfg}", "--certify", "--max-regions", "0"],
            F,
            "refuse",
            "--max-regions",
        ),
        Case(
            "cli.check.certify_seconds_neg",
            ["check", "{cfg}", "--certify", "--certify-seconds", "-1"],
            F,
            "refuse",
            "--certify-seconds",
        ),
        Case(
            "cli.check.certify_short",
            ["check", "{cfg}", "--certify", "--certify-seconds", "1"],
            F,
            "work",
            allow_status=(0, 1),
        ),
        Case("cli.build.precision", ["build", "{cfg}", "--precision", "half"], F, "refuse", "--precision"),
        Case(
            "cli.build.float_then_double",
            ["build", "{cfg}", "--out", "out", "--no-compile"],
            {**F, "@pre": "build-float-into-out"},
            "refuse",
            "--out",
        ),
        Case(
            "cli.build.float",
            ["build", "{cfg}", "--out", "out", "--precision", "float", "--build-dir", "bld"],
            F,
            "work",
        ),
        Case(
            "cli.build.report_no_tools",
            ["build", "{cfg}", "--out", "out", "--report", "--build-dir", "bld"],
            F,
            "either",
        ),
        Case("cli.sim.scenario_bad", ["sim", "{cfg}", "--scenario", "nope", "--out", "o"], F, "refuse", "nope"),
        Case("cli.sim.controller_bad", ["sim", "{cfg}", "--controller", "nope", "--out", "o"], F, "refuse", "nope"),
        Case("cli.sim.seed_neg", ["sim", "{cfg}", "--seed", "-1"], F, "refuse", "--seed"),
        Case(
            "cli.sim.seed_huge",
            ["sim", "{cfg}", "--seed", str(2**70), "--out", "o", "--quiet", "--build-dir", "b"],
            F,
            "either",
            "--seed",
        ),
        Case("cli.sim.stack_bad", ["sim", "{cfg}", "--stack", "rust"], F, "refuse", "--stack"),
        Case(
            "cli.sim.law_python",
            ["sim", "{cfg}", "--law", "python", "--stack", "python", "--out", "o", "--quiet"],
            F,
            "work",
            timeout=120,
        ),
        Case("cli.sim.quad_scenario_bad", ["sim", "{cfg}", "--scenario", "moon", "--out", "o"], Q, "refuse", "moon"),
        Case("cli.sim.quad_controller_bad", ["sim", "{cfg}", "--controller", "lqr", "--out", "o"], Q, "refuse", "lqr"),
        Case("cli.campaign.flights0", ["campaign", "{cfg}", "--flights", "0"], Q, "refuse", "--flights"),
        Case(
            "cli.campaign.flights_huge",
            ["campaign", "{cfg}", "--flights", "1000000000", "--out", "o"],
            Q,
            "refuse",
            "--flights",
        ),
        Case(
            "cli.campaign.workers0",
            ["campaign", "{cfg}", "--flights", "1", "--workers", "0", "--out", "o"],
            Q,
            "either",  # 0 workers: in this process; --only replays any flight index
            "--workers",
        ),
        Case(
            "cli.campaign.workers999",
            ["campaign", "{cfg}", "--flights", "1", "--workers", "999", "--out", "o"],
            Q,
            "refuse",
            "--workers",
        ),
        Case(
            "cli.campaign.vary_bad",
            ["campaign", "{cfg}", "--flights", "1", "--vary", "zz=1,2", "--out", "o"],
            Q,
            "refuse",
            "--vary",
        ),
        Case(
            "cli.campaign.vary_syntax",
            ["campaign", "{cfg}", "--flights", "1", "--vary", "mass", "--out", "o"],
            Q,
            "refuse",
            "--vary",
        ),
        Case(
            "cli.campaign.duration_neg",
            ["campaign", "{cfg}", "--flights", "1", "--duration", "-1", "--out", "o"],
            Q,
            "refuse",
            "--duration",
        ),
        Case(
            "cli.campaign.duration_nan",
            ["campaign", "{cfg}", "--flights", "1", "--duration", "nan", "--out", "o"],
            Q,
            "refuse",
            "--duration",
        ),
        Case(
            "cli.campaign.batch0",
            ["campaign", "{cfg}", "--flights", "1", "--batch", "0", "--out", "o"],
            Q,
            "refuse",
            "--batch",
        ),
        Case(
            "cli.campaign.retries_neg",
            ["campaign", "{cfg}", "--flights", "1", "--retries", "-1", "--out", "o"],
            Q,
            "refuse",
            "--retries",
        ),
        Case(
            "cli.campaign.only_bad",
            ["campaign", "{cfg}", "--flights", "2", "--only", "5", "--out", "o"],
            Q,
            "either",  # 0 workers: in this process; --only replays any flight index
            "--only",
        ),
        Case(
            "cli.campaign.scheduler_bad",
            ["campaign", "{cfg}", "--flights", "1", "--scheduler", "nohost:99999", "--out", "o"],
            Q,
            "refuse",
            "--scheduler",
            timeout=90,
        ),
        Case(
            "cli.campaign.diverge_neg",
            ["campaign", "{cfg}", "--flights", "1", "--diverge-m", "-1", "--out", "o"],
            Q,
            "refuse",
            "--diverge-m",
        ),
        Case("cli.campaign.general", ["campaign", "{cfg}", "--flights", "1", "--out", "o"], F, "refuse", None),
        Case("cli.faults.seeds0", ["faults", "{cfg}", "--seeds", "0"], Q, "refuse", "--seeds"),
        Case("cli.faults.seeds_huge", ["faults", "{cfg}", "--seeds", "1000000000"], Q, "refuse", "--seeds"),
        Case("cli.faults.seeds_float", ["faults", "{cfg}", "--seeds", "1e9"], Q, "refuse", "--seeds"),
        Case(
            "cli.faults.workers999", ["faults", "{cfg}", "--seeds", "1", "--workers", "999"], Q, "refuse", "--workers"
        ),
        Case("cli.faults.workers0", ["faults", "{cfg}", "--seeds", "1", "--workers", "0"], Q, "refuse", "--workers"),
        Case("cli.faults.empty", ["faults", "{cfg}", "--faults", ""], Q, "refuse", "--faults"),
        Case("cli.faults.unknown", ["faults", "{cfg}", "--faults", "meteor"], Q, "refuse", "meteor"),
        Case("cli.faults.duration_neg", ["faults", "{cfg}", "--duration", "-1"], Q, "refuse", "--duration"),
        Case("cli.faults.duration_inf", ["faults", "{cfg}", "--duration", "inf"], Q, "refuse", "--duration"),
        Case("cli.faults.pwm_max_nan", ["faults", "{cfg}", "--pwm-max", "nan"], Q, "refuse", "--pwm-max"),
        Case("cli.faults.general", ["faults", "{cfg}", "--seeds", "1"], F, "refuse", None),
        Case(
            "cli.faults.one",
            [
                "faults",
                "{cfg}",
                "--seeds",
                "1",
                "--faults",
                "mocap_nan",
                "--duration",
                "2",
                "--out",
                "o",
                "--quiet",
                "--build-dir",
                "b",
            ],
            Q,
            "work",
            timeout=180,
        ),
        Case("cli.bench.general", ["bench", "{cfg}", "--help"], F, "work"),
        Case("cli.bench.bad_flag", ["bench", "{cfg}", "--samples", "-5"], F, "refuse", None),
        Case("cli.allow_code_twice", ["check", "{cfg}", "--allow-code", "--allow-code", "--no-certify"], F, "work"),
    ]
    return out


def all_cases() -> list[Case]:
    return (
        value_cases()
        + type_cases()
        + file_cases()
        + size_cases()
        + code_cases()
        + observer_cases()
        + qp_cases()
        + cli_cases()
    )


# ------------------------------------------------------------------------------------------
# Running and classifying


def _prepare(case: Case, d: Path) -> None:
    py = sys.executable
    for name, text in case.files.items():
        p = d / name
        if name == "@pre":
            continue
        p.parent.mkdir(parents=True, exist_ok=True)
        if text is None:
            p.write_bytes(b"name = 'caf\xe9'\n")
        elif text == "@unreadable":
            p.write_text(dumps(general()))
            p.chmod(0)
        elif text == "@big":
            p.write_text("# " + "x" * 11_000_000 + "\n")
        elif text == "@fifo":
            os.mkfifo(p)
        elif text == "@readonly_dir":
            p.mkdir()
            p.chmod(0o500)
        elif text.startswith("@casadi"):
            continue
        else:
            p.write_text(text)
    for name, text in case.files.items():
        if isinstance(text, str) and text.startswith("@casadi"):
            kind = text[len("@casadi_") :]
            if kind == "external":
                src = (
                    "import casadi as ca\nx, u = ca.SX.sym('x', 2), ca.SX.sym('u', 1)\n"
                    "ca.Function('f', [x, u], [ca.vertcat(x[1], u[0])]).generate('f_gen.c')\n"
                )
                subprocess.run([py, "-c", src], cwd=d, check=True)
                subprocess.run(["cc", "-shared", "-fPIC", "-o", "libf.so", "f_gen.c"], cwd=d, check=True)
                subprocess.run(
                    [py, "-c", "import casadi as ca; ca.external('f', './libf.so').save('ext.casadi')"],
                    cwd=d,
                    check=True,
                )
                continue
            subprocess.run([py, "mk.py"], cwd=d, check=True)
            b = (d / "m.casadi").read_bytes()
            if kind == "truncated":
                (d / "m.casadi").write_bytes(b[: len(b) // 2])
            elif kind == "mutated":
                import random

                r = random.Random(7)
                ba = bytearray(b * 8)
                for _ in range(40):
                    ba[r.randrange(len(ba))] = r.randrange(32, 127)
                (d / "m.casadi").write_bytes(bytes(ba))
    pre = case.files.get("@pre")
    if pre:
        env = _env()
        if pre == "build-cfg-into-out":
            subprocess.run(
                [py, "-m", "mpcgen", "build", "cfg.toml", "--out", "out", "--no-compile"],
                cwd=d,
                env=env,
                capture_output=True,
            )
        elif pre == "build-float-into-out":
            subprocess.run(
                [py, "-m", "mpcgen", "build", "cfg.toml", "--out", "out", "--no-compile", "--precision", "float"],
                cwd=d,
                env=env,
                capture_output=True,
            )


TREE = [ROOT]  # the mpcgen tree under test (--tree)


def _env() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(TREE[0]) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    env.pop("MPCGEN_ALLOW_CODE", None)
    env["OMP_NUM_THREADS"] = env["OPENBLAS_NUM_THREADS"] = "1"
    return env


def _child(case: Case, d: Path) -> None:
    """In the forked child: the case's invocation in folder ``d``, its output in ``d``'s
    .stdout/.stderr; never returns."""
    import traceback

    try:
        os.setsid()
        gb = 6 * 1024**3  # an address-space backstop far above the 2 GB resident budget
        resource.setrlimit(resource.RLIMIT_AS, (gb, gb))
        os.chdir(d)
        for fd, name in ((1, ".stdout"), (2, ".stderr")):
            f = os.open(d / name, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
            os.dup2(f, fd)
            os.close(f)
        sys.stdout = open(1, "w", closefd=False)
        sys.stderr = open(2, "w", closefd=False)
        os.environ.pop("MPCGEN_ALLOW_CODE", None)
        if case.oracle:
            rc = run_oracle(case.oracle)
        else:

            sys.argv = ["mpcgen", *[a.replace("{cfg}", "cfg.toml") for a in case.argv]]
            try:
                rc = mpcgen.cli.main(sys.argv[1:])
            except SystemExit as e:  # argparse's --help and --version, sys.exit in code
                rc = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
    except BaseException:  # an uncaught exception: a traceback, as the interpreter prints it
        traceback.print_exc()
        rc = 1
    try:
        sys.stdout.flush()
        sys.stderr.flush()
    finally:
        os._exit(rc if isinstance(rc, int) and 0 <= rc < 256 else 1)


def run_case(case: Case, timeout: float | None = None) -> dict:
    """Run one case in a forked child of this process (which has imported mpcgen: the case
    costs its own work only), under its time limit; its outcome."""
    timeout = timeout or case.timeout
    with tempfile.TemporaryDirectory(prefix="mpcgen-review-") as tmp:
        d = Path(tmp)
        try:
            _prepare(case, d)
        except Exception as e:  # a broken case, not a finding
            return {"name": case.name, "outcome": "setup", "detail": repr(e)}
        sys.stdout.flush()
        sys.stderr.flush()
        t0 = time.perf_counter()
        pid = os.fork()
        if pid == 0:
            _child(case, d)
        status, rss, hung = None, 0, False
        while True:
            got, st, ru = os.wait4(pid, os.WNOHANG)
            if got:
                status, rss, cpu = st, ru.ru_maxrss, ru.ru_utime + ru.ru_stime
                break
            if time.perf_counter() - t0 > WALL_FACTOR * timeout:  # a backstop: CPU time decides
                hung = True
                os.killpg(pid, signal.SIGKILL)
                _, status, ru = os.wait4(pid, 0)
                rss, cpu = ru.ru_maxrss, ru.ru_utime + ru.ru_stime
                break
            time.sleep(0.02)
        try:  # what the case started and left behind (its process group)
            os.killpg(pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
        secs = time.perf_counter() - t0
        out = (d / ".stdout").read_text(errors="replace") if (d / ".stdout").exists() else ""
        err = (d / ".stderr").read_text(errors="replace") if (d / ".stderr").exists() else ""
        rc = os.waitstatus_to_exitcode(status)
        generated = ""
        for f in sorted((d / "out").glob("**/*.[ch]")) if (d / "out").is_dir() else []:
            generated += f.read_text(errors="replace")
        for q in d.rglob("*"):  # let the temporary folder be removed
            try:
                q.chmod(0o700)
            except OSError:
                pass
    hung = hung or cpu > timeout
    res = {
        "name": case.name,
        "rc": rc,
        "seconds": round(secs, 2),
        "cpu": round(cpu, 2),
        "rss_mb": round(rss / 1024),
        "stderr": err[-2000:],
        "stdout_tail": out[-600:],
    }
    res["outcome"], res["detail"] = classify(case, rc, out, err, hung, rss, generated)
    return res


_BAD_LITERAL = re.compile(r"(?<![\w.])(-?(?:inf|nan|INFINITY|NAN))(?![\w(])")


def classify(case: Case, rc: int, out: str, err: str, hung: bool, rss_kb: int, generated: str) -> tuple[str, str]:
    if hung:
        return "hung", f"past {case.timeout:g} s of CPU time (or {WALL_FACTOR} times that of wall time)"
    if "Traceback (most recent call last)" in err or rc < 0 or rc not in (0, 1, 2, 3):
        last = err.strip().splitlines()[-1] if err.strip() else f"exit {rc}"
        return "crashed", f"exit {rc}: {last[:200]}"
    if rss_kb > MEM_BUDGET_KB and case.name.startswith("size."):
        return "crashed", f"{rss_kb / 1024:.0f} MB resident, past the 2 GB budget"
    if case.oracle:
        if rc == 0:
            return "worked", out.strip().splitlines()[-1][:200] if out.strip() else ""
        return "wrong", (out + err).strip().splitlines()[-1][:300] if (out + err).strip() else f"exit {rc}"
    lines = [ln for ln in err.splitlines() if ln.strip()]
    errs = [ln for ln in lines if ln.startswith("mpcgen: error:")]
    if rc == 2:
        # a progress bar or warnings on stderr are not the refusal; the refusal is one line
        if len(errs) != 1 or any(("error" in ln.lower() and not ln.startswith("mpcgen: error:")) for ln in lines):
            return "malformed", " | ".join(lines)[:300]
        if case.needle and case.needle not in errs[0]:
            return "malformed", f"does not name {case.needle!r}: {errs[0][:250]}"
        if case.expect == "work":
            return "wrong", f"refused a case that must work: {errs[0][:250]}"
        return "refused", errs[0][:300]
    if rc in (0, 1) and rc in case.allow_status + ((1,) if "--strict" in case.argv else ()):
        if case.expect == "refuse":
            return "wrong", f"accepted (exit {rc}) a value that must be refused"
        bad = _BAD_LITERAL.search(
            "\n".join(ln for ln in generated.splitlines() if not ln.lstrip().startswith(("*", "/*", "//")))
        )
        if bad:
            return "wrong", f"generated C holds the literal {bad.group(1)!r}"
        if re.search(r"(?<![\w])nan(?![\w])", out, re.I) and "check" in case.argv[:1]:
            return "wrong", "check printed nan"
        return "worked", ""
    return "crashed", f"exit {rc}: {(lines or [''])[-1][:200]}"


# ------------------------------------------------------------------------------------------
# Oracles: the generated C against an independent computation (each exits 0 when right,
# 3 with a message when wrong)


class Wrong(Exception):
    pass


def _compiled(cfg_dict: dict, tmp: Path):

    cfg = parse(cfg_dict)
    return cfg, compile_config(cfg, tmp)


def _truthful(ob, where: str) -> None:
    """healthy => a finite estimate and a positive definite covariance."""
    import numpy as np

    if not ob.healthy:
        return
    x = np.concatenate([ob.x, ob.xd])
    P = ob.P
    if not np.all(np.isfinite(x)):
        raise Wrong(f"{where}: healthy with a non-finite estimate")
    if not np.all(np.isfinite(P)):
        raise Wrong(f"{where}: healthy with a non-finite covariance")
    dg = np.diag(P)
    if not np.all(dg > 0):
        raise Wrong(f"{where}: healthy with a covariance that is not positive definite (diagonal)")
    s = 1.0 / np.sqrt(dg)  # the correlation matrix: its eigenvalues are accurate to eps
    if np.linalg.eigvalsh(s[:, None] * (0.5 * (P + P.T)) * s[None, :]).min() <= 0:
        raise Wrong(f"{where}: healthy with a covariance that is not positive definite")


def _c_observer(cfg, mod, name="c"):

    return laws_of_module(mod, cfg)[name].observer


def oracle_observer_unstable_gap(tmp: Path) -> str:
    import numpy as np

    d = {
        "name": "ob",
        "controllers": {
            "c": {
                "Ts": 0.02,
                "N": 10,
                "Q": [1.0],
                "R": [0.1],
                "u_min": [-5.0],
                "u_max": [5.0],
                "optimize": "size",
                "model": {"A": [[0.0, 1.0], [2.0, 0.0]], "B": [[0.0], [1.0]], "C": [[1.0, 0.0]]},
                "observer": {"disturbance": "output", "rate": 50.0, "delay": 0.0},
            }
        },
    }
    cfg, mod = _compiled(d, tmp)
    ob = _c_observer(cfg, mod)
    u = np.zeros(1)
    for k in range(1500):  # 25 s without a frame after the first second
        fresh = k < 50 or k >= 1300
        ob.update(np.array([0.01 * np.sin(k)]), fresh, u)
        _truthful(ob, f"step {k}")
    return "unstable plant after a 25 s gap: healthy => finite, P > 0 on 1500 steps"


def oracle_observer_initial_std(tmp: Path) -> str:
    import numpy as np


    for init in ([0.0, 0.0, 1e15], [1e6] * 3, [1e3, 0.0, 1e3]):
        d = general(observer=dict(servo()["observer"], initial_std=init))
        try:
            cfg, mod = _compiled(d, tmp / str(len(list(tmp.iterdir()))))
        except ConfigError:
            continue
        ob = _c_observer(cfg, mod)
        for k in range(400):
            ob.update(np.array([0.1]), True, np.zeros(1))
            _truthful(ob, f"initial_std {init}, step {k}")
    return "extreme initial_std: healthy => finite, P > 0"


def oracle_observer_bad_x0(tmp: Path) -> str:
    import numpy as np

    cfg, mod = _compiled(general(), tmp)
    ob = _c_observer(cfg, mod)
    for bad in (float("nan"), float("inf"), -float("inf"), 1.7976931348623157e308, 1e300):
        st = ob.reset(np.array([bad, 0.0, 0.0]))
        if st >= 0 and ob.healthy:
            for k in range(20):
                ob.update(np.array([0.0]), True, np.zeros(1))
                _truthful(ob, f"x0 {bad}, step {k}")
    return "bad x0: refused or truthful"


def oracle_observer_fuzz(tmp: Path) -> str:
    import numpy as np

    rng = np.random.default_rng(30)
    n = 0
    for case in range(24):
        a = rng.uniform(-2, 3)
        d = {
            "name": "fz",
            "controllers": {
                "c": {
                    "Ts": 0.02,
                    "N": 5,
                    "Q": [1.0],
                    "R": [0.1],
                    "u_min": [-5.0],
                    "u_max": [5.0],
                    "optimize": "size",
                    "model": {"A": [[0.0, 1.0], [a, -0.1]], "B": [[0.0], [1.0]], "C": [[1.0, 0.0]]},
                    "observer": {
                        "disturbance": ["input", "output"][case % 2],
                        "rate": 50.0,
                        "delay": 0.0,
                        "measurement_noise": [10.0 ** rng.uniform(-8, 2)],
                        "process_noise": list(10.0 ** rng.uniform(-10, 1, 3)),
                    },
                }
            },
        }
        cfg, mod = _compiled(d, tmp / f"f{case}")
        ob = _c_observer(cfg, mod)
        gap = int(rng.integers(0, 3000))
        for k in range(600 + gap):
            fresh = not (100 <= k < 100 + gap)
            y = np.array([rng.normal() * 10.0 ** rng.uniform(-4, 3)])
            ob.update(y, fresh, np.array([rng.uniform(-5, 5)]))
            _truthful(ob, f"case {case}, step {k}")
            n += 1
    return f"observer fuzz: 24 plants x gaps x noise, {n} steps, healthy => finite, P > 0"


def oracle_observer_quad_wind_initial_std(tmp: Path) -> str:
    import numpy as np


    p = tmp / "q.toml"
    p.write_text(quad("controllers.altitude.observer", "initial_std", [0.0, 0.0, 1e15, 0.0]))

    try:
        cfg = load(p)
        mod = compile_config(cfg, tmp / "b")
    except ConfigError as e:
        return f"initial_std = [0, 0, 1e15, 0] refused ({e.key})"
    ob = _c_observer(cfg, mod, "altitude")
    for k in range(200):
        ob.update(np.array([1.0, 0.0]), True, np.array([14.75]))
        _truthful(ob, f"step {k}")
    return "altitude observer, initial_std 1e15: truthful"


def _slack_linear(d):
    """The slacks' part of the linear term: their exact L1 weights (zeros without)."""
    import numpy as np

    n = d.H_full.shape[0] - d.nz
    lin = getattr(d.rows, "slack_linear", None) if d.rows is not None else None
    return np.zeros(n) if lin is None or len(lin) != n else np.asarray(lin, float)


def _clarabel_qp(H, f, G, lo, hi):
    import clarabel
    import numpy as np
    import scipy.sparse as sp

    # rows scaled to a largest |entry| of 1, the objective to a largest |H| of 1: the
    # optimum is the same, and Clarabel's absolute tolerances mean the same on every row
    r = np.abs(G).max(axis=1)
    r[r == 0] = 1.0
    G, lo, hi = G / r[:, None], lo / r, hi / r
    c = max(float(np.abs(H).max()), 1e-300)
    H, f = H / c, f / c
    up, dn = np.isfinite(hi), np.isfinite(lo)
    A = sp.csc_matrix(np.vstack([G[up], -G[dn]]))
    b = np.concatenate([hi[up], -lo[dn]])
    st = clarabel.DefaultSettings()
    st.verbose = False
    st.tol_gap_abs = st.tol_gap_rel = st.tol_feas = 1e-12
    st.max_iter = 500
    sol = clarabel.DefaultSolver(sp.csc_matrix(np.triu(H)), f, A, b, [clarabel.NonnegativeConeT(len(b))], st).solve()
    return (np.array(sol.x) if str(sol.status) in ("Solved", "AlmostSolved") else None), str(sol.status)


def _qp_sweep(cfg, mod, name, rng, n, x_scale=1.0, tol=1e-7) -> tuple[int, int]:
    """Status >= 0 => hard rows hold and the plan is Clarabel's optimum (within ``tol``,
    relative to 1 + the largest move); returns (solved, infeasible)."""
    import numpy as np


    spec = cfg.controllers[name]
    d = law_data(spec, cfg.vehicle)
    ctl = CController(mod, name)
    solved = infeas = 0
    for k in range(n):
        x = rng.normal(size=spec.nx) * x_scale
        w = rng.uniform(-1, 1, size=spec.N * spec.ny)
        ud = np.array(spec.u_ref, float)
        u_prev = np.clip(rng.normal(size=spec.nu) * 0.2, spec.u_min, spec.u_max)
        ctl.set_u_prev(u_prev)
        u, st = ctl.solve(x, w, ud)
        if st < 0:
            infeas += 1
            continue
        solved += 1
        z = np.asarray(ctl.plan, float).ravel()
        rows = d.rows
        lo, hi = rows.bounds(x, u_prev)
        hard = ~np.any(rows.G[:, d.nz :] != 0, axis=1)
        v = rows.G[hard, : d.nz] @ z[: d.nz]
        scale = 1 + np.abs(z).max()
        with np.errstate(invalid="ignore"):
            over = np.nanmax(
                np.where(np.isfinite(hi[hard]), (v - hi[hard]) / (np.abs(hi[hard]) + scale), -np.inf), initial=-np.inf
            )
            under = np.nanmax(
                np.where(np.isfinite(lo[hard]), (lo[hard] - v) / (np.abs(lo[hard]) + scale), -np.inf), initial=-np.inf
            )
        if max(over, under) > 1e-8:
            raise Wrong(f"{name} step {k}: status {st} with a hard row violated by {max(over, under):.3g}")
        f = np.concatenate(
            [np.asarray(gradient_extended(d, x, w, ud, u_prev), float), _slack_linear(d)]
        )
        ref, rs = _clarabel_qp(d.H_full, f, rows.G, lo, hi)
        if ref is None:
            raise Wrong(f"{name} step {k}: status {st} where Clarabel says {rs}")
        err = np.abs(z[: d.nz] - ref[: d.nz]).max() / (1 + np.abs(ref[: d.nz]).max())
        if err > tol:
            # a weakly determined optimum: compare the objectives instead
            def J(zz):
                full = ref.copy()
                full[: d.nz] = zz
                return 0.5 * full @ d.H_full @ full + f @ full

            if not np.isfinite(J(z[: d.nz])) or J(z[: d.nz]) - J(ref[: d.nz]) > tol * (1 + abs(J(ref[: d.nz]))):
                raise Wrong(f"{name} step {k}: plan differs from Clarabel's by {err:.3g}")
    return solved, infeas


def oracle_qp_soft_extreme(tmp: Path) -> str:
    import numpy as np


    msgs = []
    for soft in (1e-6, 1.0, 1e3, 1e6, 1e12, 1e300):
        c = servo(constraint=[{"Ax": [[0.0, 1.0]], "lb": [-0.5], "ub": [0.5], "soft": soft}])
        del c["observer"]
        c["region"] = {"state": [[-1.0, 1.0], [-1.0, 1.0]], "reference": [[-1.0, 1.0]]}
        try:
            cfg, mod = _compiled({"name": "qs", "controllers": {"c": c}}, tmp / f"s{len(msgs)}")
        except ConfigError as e:
            msgs.append(f"{soft:g}: refused ({e.key})")
            continue
        s, i = _qp_sweep(cfg, mod, "c", np.random.default_rng(1), 100)
        msgs.append(f"{soft:g}: {s} solved, {i} infeasible")
    return "soft rows: " + "; ".join(msgs)


def oracle_qp_hard_au(tmp: Path) -> str:
    import numpy as np


    msgs = []
    for a in (1e-9, 1.0, 1e9, 1e300):
        c = servo(constraint=[{"Au": [[a]], "ub": [0.5 * a]}])
        del c["observer"]
        c["region"] = {"state": [[-1.0, 1.0], [-1.0, 1.0]], "reference": [[-1.0, 1.0]]}
        try:
            cfg, mod = _compiled({"name": "qh", "controllers": {"c": c}}, tmp / f"h{len(msgs)}")
        except ConfigError as e:
            msgs.append(f"{a:g}: refused ({e.key})")
            continue
        s, i = _qp_sweep(cfg, mod, "c", np.random.default_rng(2), 100)
        msgs.append(f"{a:g}: {s} solved, {i} infeasible")
    return "hard Au rows: " + "; ".join(msgs)


def oracle_qp_setters_inf(tmp: Path) -> str:
    import numpy as np


    cfg, mod = _compiled(general(), tmp)
    ctl, py = CController(mod, "c"), python_laws(cfg)["c"]
    bad = []
    for kind in ("y", "du", "u"):
        for lo, hi in ((np.inf, np.inf), (-np.inf, -np.inf), (np.nan, 1.0), (1.0, -1.0)):
            r = getattr(ctl, f"set_{kind}_bounds")(np.array([lo]), np.array([hi]))
            if r >= 0:
                bad.append(f"C set_{kind}_bounds({lo}, {hi}) accepted")
            try:
                rp = py.set_bounds(kind, np.array([lo]), np.array([hi]))
            except (ValueError, TypeError):
                rp = -1
            if rp is None or rp >= 0:
                bad.append(f"Python set_bounds({kind!r}, {lo}, {hi}) accepted")
    if bad:
        raise Wrong("; ".join(bad))
    return "setters refuse empty and non-finite bounds"


def oracle_qp_degenerate_rows(tmp: Path) -> str:
    import numpy as np

    c = servo(
        constraint=[
            {"Ax": [[0.0, 1.0]] * 4, "lb": [-0.3] * 4, "ub": [0.3] * 4},
            {"Ax": [[1.0, 0.0], [2.0, 0.0]], "ub": [0.8, 1.6]},
        ]
    )
    del c["observer"]
    c["region"] = {"state": [[-1.0, 1.0], [-1.0, 1.0]], "reference": [[-1.0, 1.0]]}
    cfg, mod = _compiled({"name": "qd", "controllers": {"c": c}}, tmp)
    s, i = _qp_sweep(cfg, mod, "c", np.random.default_rng(3), 150)
    return f"repeated and parallel rows: {s} solved, {i} infeasible"


def oracle_qp_planted_box(tmp: Path) -> str:
    import numpy as np

    msgs = []
    for q, r in ((1e-6, 1e6), (1e6, 1e-6), (1.0, 1.0)):
        c = servo(Q=[q], R=[r], du_min=[-0.2], du_max=[0.2])
        del c["observer"]
        c["region"] = {"state": [[-1.0, 1.0], [-1.0, 1.0]], "reference": [[-1.0, 1.0]]}
        cfg, mod = _compiled({"name": "qb", "controllers": {"c": c}}, tmp / f"b{len(msgs)}")
        s, i = _qp_sweep(cfg, mod, "c", np.random.default_rng(4), 100, tol=1e-6)
        msgs.append(f"Q {q:g} R {r:g}: {s} solved")
    return "extreme weights: " + "; ".join(msgs)


def oracle_qp_l1_reference(tmp: Path) -> str:
    """The Python reference's plan on exact-L1 soft outputs against Clarabel."""
    import numpy as np


    c = soft_servo(soft_l1=1e3, y_min=[-0.5], y_max=[0.6], du_min=[-0.4], du_max=[0.4], N=12)
    del c["constraint"], c["Rd"]
    cfg = parse({"name": "l1", "controllers": {"c": c}})
    law = python_laws(cfg)["c"]
    d = law_data(cfg.controllers["c"], None)
    rng = np.random.default_rng(5)
    worst = 0.0
    for k in range(80):
        x = rng.normal(size=2) * (0.3 if k % 4 else 1.5)
        w = np.full(12, rng.uniform(-1.5, 1.5))
        u_prev = np.zeros(1)
        law.set_u_prev(u_prev)
        u, st = law.solve(x, w, np.zeros(1))
        f = np.concatenate(
            [np.asarray(gradient_extended(d, x, w, np.zeros(1), u_prev), float), _slack_linear(d)]
        )
        lo, hi = d.rows.bounds(x, u_prev)
        ref, rs = _clarabel_qp(d.H_full, f, d.rows.G, lo, hi)
        if ref is None or st < 0:
            continue
        worst = max(
            worst,
            float(np.abs(np.asarray(law.plan).ravel()[: d.nz] - ref[: d.nz]).max() / (1 + np.abs(ref[: d.nz]).max())),
        )
    if worst > 1e-6:
        raise Wrong(f"Python reference's exact-L1 plan differs from Clarabel's by {worst:.3g}")
    return f"Python reference on exact-L1 soft outputs: worst {worst:.2g} against Clarabel"


def run_oracle(name: str) -> int:
    fn = globals()[f"oracle_{name}"]
    with tempfile.TemporaryDirectory(prefix="mpcgen-oracle-") as tmp:
        try:
            print(fn(Path(tmp)))
        except Wrong as e:
            print(f"WRONG: {e}")
            return 3
    return 0


# ------------------------------------------------------------------------------------------


OUTCOMES = ("refused", "worked", "crashed", "hung", "wrong", "malformed", "setup")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--only", action="append", help="run the cases whose names start with this (repeatable)")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--json", help="write every case's result here")
    ap.add_argument("--verbose", action="store_true", help="print every case, not only the findings")
    ap.add_argument("--list", action="store_true", help="list the cases and exit")
    ap.add_argument("--tree", help="the mpcgen source tree to test (default: this file's)")
    ap.add_argument("--oracle", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    TREE[0] = Path(a.tree).resolve() if a.tree else ROOT  # imported from at the top
    if a.oracle:
        return run_oracle(a.oracle)
    cases = all_cases()
    if a.only:
        cases = [c for c in cases if any(c.name.startswith(o) for o in a.only)]
    if a.list:
        for c in cases:
            print(c.name)
        print(len(cases), "cases")
        return 0

    mpcgen.cli.make_parser()  # every subcommand's modules imported once, before the forks
    results = []
    t0 = time.perf_counter()
    shards = [cases[i :: a.jobs] for i in range(a.jobs)]
    pids = {}
    for i, shard in enumerate(shards):  # one forked runner per job, each forking its cases
        r, w = os.pipe()
        pid = os.fork()
        if pid == 0:
            os.close(r)
            with os.fdopen(w, "w") as pipe:
                for c in shard:
                    pipe.write(json.dumps(run_case(c)) + "\n")
                    pipe.flush()
            os._exit(0)
        os.close(w)
        pids[pid] = os.fdopen(r)
    import selectors

    sel = selectors.DefaultSelector()
    for f in pids.values():
        sel.register(f, selectors.EVENT_READ)
    while sel.get_map():
        for key, _ in sel.select():
            line = key.fileobj.readline()
            if not line:
                sel.unregister(key.fileobj)
                continue
            res = json.loads(line)
            results.append(res)
            if a.json:  # as they come: an interrupted campaign keeps what it ran
                with open(a.json + "l", "a") as f:
                    f.write(line)
            if a.verbose or res["outcome"] not in ("refused", "worked"):
                print(
                    f"{res['outcome']:9s} {res['name']:55s} {res.get('seconds', 0):6.1f}s "
                    f"{res.get('rss_mb', 0):5d}MB  {res.get('detail', '')}",
                    flush=True,
                )
            elif len(results) % 25 == 0:
                print(f"... {len(results)} of {len(cases)}", flush=True)
    for pid in pids:
        os.waitpid(pid, 0)
    counts = {o: sum(r["outcome"] == o for r in results) for o in OUTCOMES}
    print(
        f"\n{len(results)} cases in {time.perf_counter() - t0:.0f} s: "
        + ", ".join(f"{n} {o}" for o, n in counts.items() if n or o in OUTCOMES[:5])
    )
    slow = max(results, key=lambda r: r.get("cpu", 0))
    big = max(results, key=lambda r: r.get("rss_mb", 0))
    print(f"slowest {slow['name']} {slow.get('cpu')} s of CPU; largest {big['name']} {big.get('rss_mb')} MB")
    if a.json:
        Path(a.json).write_text(json.dumps(results, indent=1))
    return 0 if counts["crashed"] + counts["hung"] + counts["wrong"] + counts["malformed"] + counts["setup"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
