"""Benchmarks (``make bench``): skipped unless the run selects them with ``-m bench``.

Plain ``pytest`` (``make test``) collects the tests of this folder but skips them at once,
before any fixture builds anything, so they cost nothing there; ``pytest -m bench
--benchmark-enable tests/bench`` runs them. ``--benchmark-disable`` (pyproject's addopts)
would otherwise still run each benchmarked function once, with its fixtures.
"""

from __future__ import annotations

from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent


def _bench_selected(config) -> bool:
    expr = config.getoption("markexpr", "") or ""
    return "bench" in expr and "not bench" not in expr


def pytest_collection_modifyitems(config, items):
    if _bench_selected(config):
        return
    skip = pytest.mark.skip(reason="benchmark: run with `make bench` (pytest -m bench "
                                   "--benchmark-enable tests/bench)")
    for item in items:
        if item.get_closest_marker("bench") and HERE in Path(str(item.fspath)).resolve().parents:
            item.add_marker(skip)
