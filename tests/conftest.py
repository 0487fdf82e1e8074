"""Shared fixtures: the shipped config, and its controllers compiled once per session."""

from __future__ import annotations

from pathlib import Path

import pytest

from mpcgen.config import load

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="session")
def root() -> Path:
    return ROOT


@pytest.fixture(scope="session")
def shipped_cfg():
    return load(ROOT / "config.toml")


@pytest.fixture(scope="session")
def shipped_module(shipped_cfg, tmp_path_factory):
    """The shipped config's C, generated and compiled into a temporary directory."""
    from mpcgen.runtime import compile_config

    return compile_config(shipped_cfg, tmp_path_factory.mktemp("shipped"))
