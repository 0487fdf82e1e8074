"""Per-solve timing of every controller of the shipped config, through cffi: the explicit
law (``NAME_explicit``), the QP (``NAME_qp``, warm started along the sequence) and the
Python reference law, on the closed-loop instance sequence of ``mpcgen bench`` (generated
once and cached under build/bench/, or the recording named by $MPCGEN_BENCH_SEQUENCE).

Each benchmarked call solves the next instance of the sequence, in order; the QP's workspace
is reset when the sequence starts again. The cffi call overhead (a few hundred ns) is part
of these figures; ``mpcgen bench`` gives the C-only times and instruction counts.
"""

from __future__ import annotations

import itertools
import os
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "config.toml"
BUILD = ROOT / "build" / "bench"
CONTROLLERS = ("altitude", "xy", "attitude")  # those of config.toml

pytestmark = pytest.mark.bench


@pytest.fixture(scope="module")
def cfg():
    from mpcgen.config import load

    c = load(CONFIG)
    assert tuple(c.controllers) == CONTROLLERS, "update CONTROLLERS to the config's"
    return c


@pytest.fixture(scope="module")
def module(cfg):
    from mpcgen.runtime import compile_config

    return compile_config(cfg, BUILD / cfg.name / "sim")


@pytest.fixture(scope="module")
def sequences(cfg, module):
    from mpcgen import bench

    rec = os.environ.get("MPCGEN_BENCH_SEQUENCE")
    if rec:
        return bench.load_sequences(Path(rec))
    return bench.sequences_for(cfg, 1000, 0, BUILD / cfg.name, mod=module)


def _c_calls(module, name, seq):
    """cffi pointers into the instance arrays, made once, so that a call is one C call."""
    ffi, lib = module.ffi, module.lib
    p = np.ascontiguousarray(seq.params(), dtype=np.float64)
    nx, nw = seq.x.shape[1], seq.w.shape[1]
    rows = [ffi.from_buffer("double[]", r) for r in p]
    args = [(r, r + nx, r + nx + nw) for r in rows]
    u = ffi.new("double[]", seq.ud.shape[1])
    ws = ffi.new(f"{name}_workspace *")
    return lib, args, u, ws


@pytest.mark.parametrize("name", CONTROLLERS)
def test_explicit(benchmark, module, sequences, name):
    lib, args, u, _ = _c_calls(module, name, sequences[name])
    fn = getattr(lib, f"{name}_explicit")
    it = itertools.cycle(args)

    def step():
        x, w, ud = next(it)
        return fn(x, w, ud, u)

    assert benchmark(step) == 0


@pytest.mark.parametrize("name", CONTROLLERS)
def test_qp(benchmark, module, sequences, name):
    lib, args, u, ws = _c_calls(module, name, sequences[name])
    fn, init = getattr(lib, f"{name}_qp"), getattr(lib, f"{name}_init")
    init(ws)
    state = {"i": 0}

    def step():
        i = state["i"]
        if i == len(args):
            init(ws)
            i = 0
        state["i"] = i + 1
        return fn(ws, *args[i], u)

    assert benchmark(step) in (0, 1)


@pytest.mark.parametrize("name", CONTROLLERS)
def test_python_reference(benchmark, cfg, sequences, name):
    from mpcgen.laws import PythonLaw, law_data

    seq = sequences[name]
    law = PythonLaw(law_data(cfg.controllers[name], cfg.vehicle))
    rows = itertools.cycle(zip(seq.x, seq.w, seq.ud))

    def step():
        return law.solve(*next(rows))[1]

    assert benchmark(step) in (0, 1)
