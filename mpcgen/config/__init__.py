"""The first stage of the pipeline: ``config.toml`` read into a typed, validated :class:`Config`.

- :mod:`.loader`: the document (:func:`load`, :func:`parse`) and its top-level tables;
- :mod:`.types`: the specification's dataclasses and enums;
- :mod:`.readers`: the typed readers and :class:`ConfigError`;
- :mod:`.controller`, :mod:`.constraints`, :mod:`.observer`, :mod:`.region`: the tables of
  one controller;
- :mod:`.limits`: what mpcgen accepts beyond types (sizes, names, ranges).

This package imports nothing of the later stages (tests/test_layering.py): the modules of the
pipeline import from it, never the other way round. Its public names are re-exported here.
"""

from mpcgen.config.loader import load, parse, read_config_bytes
from mpcgen.config.readers import ConfigError
from mpcgen.config.types import (
                                 Analysis,
                                 CascadeLink,
                                 Config,
                                 Constraint,
                                 ControllerSpec,
                                 Law,
                                 MatrixModel,
                                 ObserverSpec,
                                 SimSettings,
                                 Target,
                                 Vehicle,
)

__all__ = ["Analysis", "CascadeLink", "Config", "ConfigError", "Constraint", "ControllerSpec", "Law",
           "MatrixModel", "ObserverSpec", "SimSettings", "Target", "Vehicle", "load", "parse",
           "read_config_bytes"]
