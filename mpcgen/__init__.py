"""mpcgen: linear MPC from a TOML config (or a dict) to dependency-free C99.

The Python API (:mod:`mpcgen.api`): :func:`load` a config file or :func:`parse` a dict,
:func:`compile` it into :class:`Controller` objects, ``solve(x, w, ud)`` from numpy.

The pipeline reads from the packages: :mod:`mpcgen.config` (the TOML read into a typed
spec) -> :mod:`mpcgen.models`, :mod:`mpcgen.discretise`, :mod:`mpcgen.condense`,
:mod:`mpcgen.laws` (and :mod:`mpcgen.observer`) -> :mod:`mpcgen.codegen` (the C) ->
:mod:`mpcgen.build` (the compiled extension) and :mod:`mpcgen.runtime`; beside it
the analysis package (``mpcgen/analysis/``: what ``mpcgen check``
reports), :mod:`mpcgen.cli` and :mod:`mpcgen.args` (the command line).
"""

from mpcgen.version import __version__

__all__ = ["Controller", "compile", "load", "parse", "__version__"]


def __getattr__(name: str):
    """The API's names, imported on first use (PEP 562), so that importing one stage
    (``mpcgen.config``, or the child process of :mod:`mpcgen.user_code`) does not load the
    whole pipeline and its compiler."""
    if name in ("Controller", "compile", "load", "parse"):
        from mpcgen import api

        return getattr(api, name)
    raise AttributeError(f"module 'mpcgen' has no attribute {name!r}")
