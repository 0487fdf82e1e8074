"""Shared fixtures: the shipped config, its controllers compiled once per session, and the
compiled SIL plant's cache directory."""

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


@pytest.fixture(scope="session", autouse=True)
def plant_cache(tmp_path_factory):
    """The compiled SIL plant (firmware_sim/world/plant_c.py) is built into this session's temporary
    directory (``MPCGEN_PLANT_DIR``, inherited by the CLI subprocesses), not the user's cache."""
    import os

    old = os.environ.get("MPCGEN_PLANT_DIR")
    os.environ["MPCGEN_PLANT_DIR"] = str(tmp_path_factory.mktemp("sil_plant"))
    yield
    if old is None:
        os.environ.pop("MPCGEN_PLANT_DIR", None)
    else:
        os.environ["MPCGEN_PLANT_DIR"] = old


@pytest.fixture
def record_property(request):
    """pytest's ``record_property`` with numpy scalars turned into Python numbers: pytest-xdist
    sends a test's properties from its worker, and its serialiser refuses numpy types."""

    def record(name: str, value) -> None:
        request.node.user_properties.append((name, value.item() if hasattr(value, "item") else value))

    return record
