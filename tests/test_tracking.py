"""The tracking pass (mpcgen/tracking.py) against the condensed QP.

Given random controllers (with and without a rate weight, a DARE or a given terminal weight,
an affine term), the pass's plan for a random reference equals the condensed unconstrained
optimum's reference share, -H⁻¹ F2 w̃ solved with refinement (the plan at that reference minus
the plan at w̃ = 0, every other parameter held), to 1e-9 of its size; a model with
feedthrough has no pass; and the cart-pole of the public benchmark has one at every
horizon the bench runs (its κ(H) reaches 3e7 at N = 125). The C of the pass is checked
through the generated controllers against the reference QP (tests/test_constraints.py,
tests/test_public_bench.py).
"""

from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path

import numpy as np
import pytest

from helpers import random_controller_toml
from mpcgen.config import load, parse
from mpcgen.laws import explicit_plan, law_data
from mpcgen.tracking import tracking_pass

ROOT = Path(__file__).resolve().parent.parent


def _controller(seed: int, terminal, rate: bool, feedthrough: bool = False):
    rng = np.random.default_rng(seed)
    text = random_controller_toml(rng, "c", feedthrough=feedthrough, terminal=terminal)
    spec = parse(tomllib.loads(text)).controllers["c"]
    if rate:
        spec = dataclasses.replace(spec, Rd=np.diag(rng.random(spec.nu) + 0.1))
    return law_data(spec, None), rng


def _reference_share(d, w):
    """-H⁻¹ F2 w̃ from the condensed problem (refined solves, extended-precision gradient)."""
    s = d.spec
    x, ud, up = np.zeros(s.nx), np.zeros(s.nu), np.zeros(s.nu)
    return explicit_plan(d, x, w, ud, up) - explicit_plan(d, x, np.zeros_like(w), ud, up)


@pytest.mark.parametrize("seed", range(12))
@pytest.mark.parametrize("terminal", [None, "dare", "matrix"])
@pytest.mark.parametrize("rate", [False, True])
def test_pass_equals_the_condensed_reference_share(seed, terminal, rate):
    d, rng = _controller(seed, terminal, rate)
    tp = tracking_pass(d)
    assert tp is not None
    assert tp.rate == rate and tp.n == d.spec.nx + (d.spec.nu if rate else 0)
    w = rng.normal(size=d.spec.N * d.spec.ny)
    ref = _reference_share(d, w)
    got = tp.plan(w[:, None])[:, 0]
    assert np.abs(got - ref).max() <= 1e-9 * (1 + np.abs(ref).max())


def test_feedthrough_has_no_pass():
    d, _ = _controller(3, "dare", True, feedthrough=True)
    assert tracking_pass(d) is None


@pytest.mark.parametrize("N", [50, 125])
def test_cartpole_benchmark_has_a_pass(N):
    from mpcgen.bench.public_problem import problem

    d = problem(load(ROOT / "configs" / "cartpole.toml"), N).data
    tp = tracking_pass(d)
    assert tp is not None and tp.rate
    w = np.tile([1.0, 0.0], N)  # the step scenario's reference
    ref = _reference_share(d, w)
    assert np.abs(tp.plan(w[:, None])[:, 0] - ref).max() <= 1e-9 * (1 + np.abs(ref).max())
