"""The block solver the controllers of a config share: ``CONFIG_solver.h`` and ``.c``.

``CONFIG_solver.h`` is private to the generated code (the config's sources include it, callers
include only ``NAME.h``): the solver's configuration (the real type, the precision's
constants, the config's routes), the ``#define`` block that gives the templates' ``cfg_``
names the config's prefix (:mod:`mpcgen.template_names`), then ``templates/solver.h`` (and
``solver_general.h``) verbatim. ``CONFIG_solver.c`` includes it and is ``templates/solver.c``
(and ``solver_general.c``, when some controller has constraints beyond input bounds) verbatim.
"""

from __future__ import annotations

import numpy as np

from mpcgen.codegen.general import general_pivot_tol
from mpcgen.codegen.text import banner, comment, real_type
from mpcgen.config.types import Config
from mpcgen.precision import Precision
from mpcgen.template_names import TEMPLATES, define_block, macros_defined, template_names

# The QP solver recomputes its point from the active set after its steps when they were large
# enough (sum of |multiplier step| M[q,q]) that their rounding could reach TOL / DRIFT_MARGIN.
DRIFT_MARGIN = 1e3


def scalar_gradients(cfg: Config, datas: dict | None) -> bool:
    """Whether every block of the size-route controllers has one input and one output and no
    feedthrough or terminal term (their gradient then needs only the scalar loop)."""
    if datas is None:
        return False
    for name, c in cfg.controllers.items():
        if c.optimize != "size" or c.general:
            continue
        for b in datas[name].blocks:
            if len(b.umap) != 1 or len(b.ymap) != 1 or np.any(b.Dt != 0) or np.any(b.WN != 0):
                return False
    return True


def solver_config(cfg: Config, prec: Precision, datas: dict | None = None) -> list[str]:
    """The solver's configuration: the constants of the precision and the config's routes
    (the macros templates/solver.h names); with the controllers' law data ``datas``, whether
    the size route's gradients are all scalar (CFG_GRAD_SCALAR)."""
    lit = prec.literal
    routes = {c.optimize for c in cfg.controllers.values()}
    general = any(c.general for c in cfg.controllers.values())
    lines = [
        "/* Constants of the solver in this precision. */",
        f"#define CFG_FABS {prec.fabs}",
        f"#define CFG_SQRT {prec.sqrt}",
        f"#define CFG_ZERO {lit(0.0)}",
        f"#define CFG_ONE {lit(1.0)}",
        f"#define CFG_TOL {lit(prec.tol)} /* bounds met to TOL * (1 + |bound|) */",
        *([f"#define CFG_CHECK_TOL {lit(prec.tol * (1.0 if prec.name == 'double' else 10.0))} "
           "/* the general solver's final row check: rows met to CHECK_TOL * (1 + |side| + "
           "max |z|) (float: 10 TOL, its rows' rollout rounding) */"] if general else []),
        f"#define CFG_PIVOT_TOL {lit(prec.pivot_tol)}",
        f"#define CFG_DRIFT_MAX {lit(prec.tol / (DRIFT_MARGIN * prec.eps))} /* steps whose rounding "
        "could reach TOL / DRIFT_MARGIN */",
        f"#define CFG_SIZE_ROUTE {int('size' in routes)} /* some controller has optimize = \"size\" */",
        f"#define CFG_SPEED_ROUTE {int('speed' in routes)} /* ... optimize = \"speed\" */",
        f"#define CFG_GRAD_SCALAR {int(scalar_gradients(cfg, datas))} /* size route: every block one "
        "input, one output, no feedthrough or terminal term */",
    ]
    if general:
        lines.append(general_pivot_tol(prec))
    return lines


def render_solver(cfg: Config, prec: Precision, datas: dict | None = None) -> dict[str, str]:
    """The block solver shared by the config's controllers: ``CONFIG_solver.h``, its private
    header (the configuration, the names, templates/solver.h), and ``CONFIG_solver.c``
    (templates/solver.c verbatim after the header); ``datas``: the controllers' law data."""
    general = any(c.general for c in cfg.controllers.values())
    heads = ["solver.h"] + (["solver_general.h"] if general else [])
    bodies = ["solver.c"] + (["solver_general.c"] if general else [])
    texts = {f: (TEMPLATES / f).read_text() for f in heads + bodies}
    config = solver_config(cfg, prec, datas)
    names = template_names("\n".join(texts.values()), "cfg", macros_defined("\n".join(config)))
    guard = f"{cfg.name.upper()}_SOLVER_H"
    h = "\n".join([
        f"/* {banner(cfg)} */",
        "/*", *comment(
            f'The private header of the block solver shared by the controllers of config "{cfg.name}": '
            f"included by {cfg.name}_solver.c and by each controller's NAME.c, not by their callers "
            "(their header is NAME.h). The solver's configuration, the #defines that give the names "
            f"of the templates the config's prefix (cfg_X is {cfg.name}_X), then "
            + " and ".join(f"templates/{f}" for f in heads) + " verbatim."), " */",
        f"#ifndef {guard}", f"#define {guard}", "",
        real_type(prec), "", *config, "",
        f"/* The templates' names cfg_X are the config's {cfg.name}_X: */",
        *define_block(names, "cfg", cfg.name), "",
        *[texts[f] for f in heads],
        f"#endif /* {guard} */", ""])
    c = "\n".join([
        f"/* {banner(cfg)} */",
        f"/* The solver shared by the controllers of config \"{cfg.name}\": "
        + " and ".join(f"templates/{f}" for f in bodies) + f" verbatim, configured and named by "
        f"{cfg.name}_solver.h. */",
        f'#include "{cfg.name}_solver.h"', "", *[texts[f] for f in bodies]])
    return {f"{cfg.name}_solver.h": h, f"{cfg.name}_solver.c": c}
