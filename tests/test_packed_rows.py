"""The general controller's rows stored by their spans (mpcgen.codegen.general._packed):
a span already in the packed array as a run is not stored again, and every row reads back
bit for bit."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mpcgen.bench.public_problem import problem
from mpcgen.codegen.general import _packed
from mpcgen.config import load

ROOT = Path(__file__).resolve().parents[1]


def _unpack(span, pool, shape):
    out = np.zeros(shape)
    for r in range(shape[0]):
        c0, c1, at = span[3 * r: 3 * r + 3]
        out[r, c0:c1] = pool[at: at + c1 - c0]
    return out


def test_toeplitz_rows_share_one_run_and_read_back_exactly():
    """Given the cart-pole's hard state rows at N = 20 (per output, the rows of successive
    steps are runs of the last one), when they are packed, then every row reads back bit for
    bit and the packed array holds one run per output and the input rows' one value, not the
    spans' total."""
    G = problem(load(ROOT / "configs" / "cartpole.toml"), 20).G
    span, pool = _packed(G)
    assert np.array_equal(_unpack(span, pool, G.shape), G)
    total = sum(np.ptp(np.flatnonzero(r)) + 1 for r in G if np.any(r))
    assert pool.size <= 2 * 20 + 1 < total


def test_rows_without_shared_runs_are_stored_whole():
    """Given random dense rows (no row a run of another), when packed, then each is stored
    once in full and reads back exactly."""
    G = np.random.default_rng(0).normal(size=(6, 9))
    span, pool = _packed(G)
    assert pool.size == G.size
    assert np.array_equal(_unpack(span, pool, G.shape), G)
