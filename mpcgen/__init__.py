"""mpcgen: linear MPC from a TOML config (or a dict) to dependency-free C99.

The Python API (:mod:`mpcgen.api`): :func:`load` a config file or :func:`parse` a dict,
:func:`compile` it into :class:`Controller` objects, ``solve(x, w, ud)`` from numpy.
"""

__version__ = "0.1.0"

from mpcgen.api import Controller, compile, load, parse

__all__ = ["Controller", "compile", "load", "parse", "__version__"]
