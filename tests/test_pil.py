"""Processor in the loop: the flight C built for aarch64, run under qemu-aarch64 in lockstep
with the SIL, against the same C built for the host; and the instruction counter's
attribution of a step's instructions to the loops that ran in it."""

from __future__ import annotations

import numpy as np
import pytest

from firmware_sim.flight.c_stack import PilFlightStack
from firmware_sim.harness import fly
from firmware_sim.run import flight_module, make_controller
from firmware_sim.scenarios import scenario
from mpcgen.config import load
from mpcgen.targets.pil import build_pil, count_instructions
from mpcgen.targets.toolchain import AARCH64_TOOLS, missing_tools

pytestmark = [pytest.mark.slow,  # qemu-aarch64 in lockstep, then under its execution trace
              pytest.mark.skipif(bool(missing_tools(AARCH64_TOOLS)),
                                 reason="needs " + ", ".join(missing_tools(AARCH64_TOOLS)))]


@pytest.fixture(scope="module")
def lockstep(tmp_path_factory):
    cfg = load("config.toml")
    work = tmp_path_factory.mktemp("pil")
    exe = build_pil(cfg, work)
    sc = scenario("helix", cfg.sim, 1.5)
    pil = PilFlightStack(cfg, exe, sc)
    try:
        a = fly(cfg, sc, pil, seed=2)
    finally:
        pil.process.close()
    host = make_controller(cfg, "mpc", sc, stack="c", module=flight_module(cfg, work / "host"))
    b = fly(cfg, sc, host, seed=2)
    return cfg, exe, pil.process.sent, a, b, work


def test_aarch64_commands_equal_the_host_build(lockstep):
    _, _, _, a, b, _ = lockstep
    for c in ("U1", "U2", "U3", "U4", "pwm1", "pwm2", "pwm3", "pwm4", "x", "y", "z"):
        d = np.abs(a.columns[c] - b.columns[c]) / (1.0 + np.abs(b.columns[c]))
        assert float(d.max()) <= 1e-12, c
    assert a.loops["attitude"]["statuses"] == b.loops["attitude"]["statuses"]


def test_instructions_go_to_the_loops_that_ran(lockstep):
    cfg, exe, sent, a, _, work = lockstep
    steps = [s for s in sent if s.startswith("S")][:16]
    counts = count_instructions(exe, [sent[0], *steps], cfg, work / "trace.log")
    assert len(counts) == len(steps)
    ticks = [int(s.split()[1]) for s in steps]
    for tick, c in zip(ticks, counts):
        assert c.total == sum(c.parts.values()) > 0
        assert c.parts.get("observers", 0) > 0  # every step of the helix runs the observers
        for name, period in (("altitude", 60), ("xy", 30), ("attitude", 15)):
            ran = tick % period == 0
            assert (c.parts.get(name, 0) > 0) == ran, (tick, name, c.parts)
    again = count_instructions(exe, [sent[0], *steps], cfg, work / "trace2.log")
    assert [c.total for c in again] == [c.total for c in counts]  # the count is exact
