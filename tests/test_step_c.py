"""The generated per-controller step (NAME_step.c) of a config that is not the cascade: the
observer update, the MPC's input from the estimate and the solve in one C call, against the
Python reference's observer and law called in that order."""

from __future__ import annotations

import subprocess

import numpy as np
import pytest

from mpcgen.codegen import generate
from mpcgen.config import parse
from mpcgen.laws import python_laws
from mpcgen.runtime import compile_config


def _config() -> dict:
    """A double integrator with an input-load observer at the controller's rate (10 Hz)."""
    obs = {"disturbance": "input", "rate": 10.0, "delay": 0.0,
           "process_noise": [1e-8, 1e-4, 1e-4], "measurement_noise": [1e-6]}
    return {"name": "di", "controllers": {"di": {
        "model": {"A": [[0.0, 1.0], [0.0, 0.0]], "B": [[0.0], [1.0]], "C": [[1.0, 0.0]]},
        "Ts": 0.1, "N": 20, "Q": [10.0], "R": [0.1], "u_min": [-2.0], "u_max": [2.0],
        "law": "qp", "observer": obs}}}


def test_step_equals_the_reference_wiring(tmp_path):
    cfg = parse(_config(), name="di")
    mod = compile_config(cfg, tmp_path)
    ffi, lib = mod.ffi, mod.lib
    ws, ob = ffi.new("di_workspace *"), ffi.new("di_observer *")
    lib.di_init(ws)
    lib.di_observer_init(ob, ffi.NULL)
    ref = python_laws(cfg)["di"]
    pob = ref.observer
    pob.reset(None)
    rng = np.random.default_rng(4)
    x, load, u_prev = np.array([0.5, 0.0]), -0.7, 0.0  # an unknown constant input load
    st_o = ffi.new("int *")
    u_c = ffi.new("double[1]")
    for k in range(120):
        y = np.array([x[0] + 1e-3 * rng.standard_normal()])
        fresh = int(k % 7 != 3)  # now and then a missed frame
        if k == 50:
            y[0] = np.nan  # a bad frame: rejected, then predicted through
        w = np.full(20, 1.0)
        st = lib.di_step(ws, ob, ffi.new("double[]", list(y)), fresh, ffi.new("double[]", [u_prev]),
                         ffi.new("double[]", list(w)), ffi.new("double[]", [0.0]), u_c, st_o)
        s_ref = pob.update(y, bool(fresh), np.array([u_prev]))
        if s_ref < 0:
            pob.update(y, False, np.array([u_prev]))
        xm, ud = pob.mpc_input(np.array([0.0]))
        u_ref, st_ref = ref.solve(xm, w, ud)
        assert st_o[0] == s_ref and st == st_ref, k
        assert abs(u_c[0] - u_ref[0]) <= 1e-9 * (1 + abs(u_ref[0])), (k, u_c[0], u_ref[0])
        u_prev = float(u_c[0])
        x = np.array([x[0] + 0.1 * x[1] + 0.005 * (u_prev + load), x[1] + 0.1 * (u_prev + load)])
    assert abs(x[0] - 1.0) < 0.02  # offset-free under the load


def test_step_source_is_strict_c99(tmp_path):
    generate(parse(_config(), name="di"), tmp_path)
    assert (tmp_path / "di_step.c").exists()
    r = subprocess.run(["gcc", "-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Wconversion",
                        "-Werror", "-c", "di_step.c", "-o", "s.o"], cwd=tmp_path,
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr


@pytest.mark.parametrize("config", ["config.toml"])
def test_the_cascade_gets_its_flight_software_instead(config, tmp_path):
    from mpcgen.config import load

    files = generate(load(config), tmp_path)
    assert not any(f.endswith("_step.c") for f in files) and "qdrone2_flight.c" in files
