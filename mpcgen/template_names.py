"""The names of the C templates, and the ``#define`` block that gives them their prefix.

The templates (``templates/*.c``) are C that compiles on its own: they spell the names of one
controller ``ctl_X`` / ``CTL_X`` and those of the config's solver ``cfg_X`` / ``CFG_X``. A
generated file copies a template verbatim, after a block of ``#define`` lines that maps each
of those names to the generated one (as CasADi's ``CASADI_PREFIX`` and zlib's ``Z_PREFIX``
do), so the text of the template, its comments included, is never rewritten:

    #define ctl_qp xy_qp
    #define CTL_NX XY_NX

Mapped are the template's lower-case names of its prefix (functions, data, types) and the
upper-case ones it uses but does not define itself (the sizes and statuses of the public
header); the macros a template defines, and those the generated configuration defines for
it (``defined``), keep their template spelling.
"""

from __future__ import annotations

import re
from pathlib import Path

# The C templates: package data of an installed mpcgen (mpcgen/templates/, pyproject.toml),
# else the repository's templates/ (a source checkout or an editable install).
TEMPLATES = Path(__file__).resolve().parent / "templates"
if not (TEMPLATES / "solver.c").is_file():
    TEMPLATES = Path(__file__).resolve().parent.parent / "templates"

_COMMENT = re.compile(r"/\*.*?\*/|//[^\n]*", re.S)


def code_of(text: str) -> str:
    """C text without its comments (the templates hold no string literals with ``/*``)."""
    return _COMMENT.sub(" ", text)


def macros_defined(text: str) -> set[str]:
    """The macro names that ``text`` defines with ``#define``."""
    return set(re.findall(r"^[ \t]*#[ \t]*define[ \t]+(\w+)", code_of(text), re.M))


def template_names(text: str, prefix: str, defined=()) -> list[str]:
    """The names of ``text``'s code with ``prefix`` (``ctl`` or ``cfg``, either case) that a
    generated file maps, sorted: every lower-case one, and the upper-case ones defined neither
    in ``text`` nor in ``defined``."""
    code = code_of(text)
    keep = macros_defined(text) | set(defined)
    lower = set(re.findall(rf"\b{prefix}_\w+", code))
    upper = set(re.findall(rf"\b{prefix.upper()}_\w+", code)) - keep
    return sorted(lower) + sorted(upper)


def prefixed(name: str, prefix: str, new: str) -> str:
    """The generated spelling of template name ``name``: ``prefix_X`` becomes ``new_X`` and
    ``PREFIX_X`` becomes ``NEW_X``."""
    if name.startswith(prefix + "_"):
        return new + name[len(prefix):]
    if name.startswith(prefix.upper() + "_"):
        return new.upper() + name[len(prefix):]
    raise ValueError(f"{name!r} does not start with {prefix}_ or {prefix.upper()}_")


def define_block(names, prefix: str, new: str) -> list[str]:
    """``#define`` lines mapping each template name to its generated spelling (none where the
    two agree: a controller named ``ctl``)."""
    return [f"#define {n} {prefixed(n, prefix, new)}" for n in names if prefixed(n, prefix, new) != n]
