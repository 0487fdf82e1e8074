"""Render the C sources of every controller of a config.

For a controller NAME the output directory gets ``NAME.h``, its public header (the problem,
sizes, the workspace, status codes and prototypes: :mod:`mpcgen.codegen.header`), and
``NAME.c`` (its data, then ``templates/controller.c`` verbatim under the controller's names,
then the functions generated for its storage route: :mod:`mpcgen.codegen.box`; a controller
with constraints beyond input bounds: :mod:`mpcgen.codegen.general`). The config's
controllers share ``CONFIG_solver.h`` / ``.c`` (:mod:`mpcgen.codegen.solver`); controllers
with an observer get ``NAME_observer.h`` / ``.c`` (:mod:`mpcgen.codegen.observer`). A
``manifest.json`` records the config hash, the tool versions and the sizes. Output is
deterministic: the same config and tool versions give the same bytes (no dates, no absolute
paths), and every emitted number is computed by :mod:`mpcgen.exact` (exactly, rounded once),
so the bytes do not depend on the CPU or its BLAS kernel either. The precision checks of a
build are :mod:`mpcgen.precision`'s.
"""

from __future__ import annotations

import hashlib
import json
import warnings
from pathlib import Path

import casadi
import numpy as np

from mpcgen.codegen.box import render_source
from mpcgen.codegen.flight import flight_or_reason, has_flight, render_flight
from mpcgen.codegen.general import render_general_header, render_general_source
from mpcgen.codegen.header import render_header
from mpcgen.codegen.observer import render_observers
from mpcgen.codegen.pwa import pwa_files
from mpcgen.codegen.solver import render_solver
from mpcgen.codegen.step import render_steps
from mpcgen.codegen.text import banner
from mpcgen.config.types import Config
from mpcgen.exact import cond_spd
from mpcgen.flight_design import flight_design
from mpcgen.laws import all_law_data
from mpcgen.outputs import write_files
from mpcgen.precision import (
    PRECISION,
    PRECISIONS,
    Precision,
    PrecisionWarning,
    check_float_range,
    float_ok,
    precision_warning,
)
from mpcgen.template_names import TEMPLATES
from mpcgen.version import __version__

__all__ = ["PRECISION", "PRECISIONS", "TEMPLATES", "Precision", "PrecisionWarning", "banner",
           "float_ok", "generate", "precision_warning", "render_header", "render_solver",
           "render_source"]


def _flight_manifest(cfg: Config) -> dict:
    """The flight software's sizes, for the cffi build (mpcgen.build)."""
    d = flight_design(cfg)
    return {"alt": d.alt.name, "pos": d.xy.name, "att": d.att.name, "lags": d.max_lag + 1,
            "history": d.history, "observers": sorted(d.observers)}


def generate(cfg: Config, outdir: Path, precision: str = "double", warn: bool = True) -> dict[str, str]:
    """Write ``NAME.h``, ``NAME.c`` per controller and ``manifest.json`` into ``outdir``.

    Returns the written files' contents by file name. Warns with :class:`PrecisionWarning`
    for each controller whose conditioning is too poor for its precision, unless ``warn`` is
    false (callers that check :func:`~mpcgen.precision.float_ok` themselves).
    """
    prec = PRECISION[precision]
    datas = all_law_data(cfg)
    files: dict[str, str] = {}
    sizes = {}
    for name, d in datas.items():
        if precision == "float":
            check_float_range(d)
        message = precision_warning(d, precision)
        if message and warn:
            warnings.warn(message, PrecisionWarning, stacklevel=2)
        s = d.spec
        if s.general:
            files[f"{name}.h"] = render_general_header(cfg, d, prec, banner(cfg, name), TEMPLATES)
            files[f"{name}.c"] = render_general_source(cfg, d, prec, banner(cfg, name), TEMPLATES)
        else:
            files[f"{name}.h"] = render_header(cfg, d, prec)
            files[f"{name}.c"] = render_source(cfg, d, prec)
        if s.law.value == "pwa":  # explicit MPC beside the QP (mpcgen/pwa.py)
            files.update(pwa_files(cfg, d, precision))
        sizes[name] = {
            "nx": s.nx, "nu": s.nu, "ny": s.ny, "N": s.N, "nz": s.N * s.nu, "np": d.n_param,
            "Ts": s.Ts, "law": s.law.value, "cond_H": float(f"{cond_spd(d.qp.H):.6g}"),
            "blocks": d.input_groups,
            "optimize": s.optimize,
            "nact": d.rows.m if s.general else d.nz,
            "nv": d.rows.G.shape[1] if s.general else d.nz,
            "setters": (["u_bounds"] + (["du_bounds"] if s.du_min is not None else [])
                        + (["y_bounds"] if s.y_min is not None and s.y_soft is None else [])
                        + (["u_prev"] if s.general else [])),
        }
        if s.general:  # the QP's free moves (NZ without move blocking)
            sizes[name]["nm"] = d.nz
    files.update(render_solver(cfg, prec, datas))  # one solver shared by the config's controllers
    obs_files, obs_sizes = render_observers(cfg, prec)
    files.update(obs_files)
    for name, o in obs_sizes.items():
        sizes[name]["observer"] = o
    flight = render_flight(cfg, prec)  # the cascade's flight software (mpcgen.codegen.flight)
    files.update(flight)
    steps = render_steps(cfg)  # any other config: each observed controller's step
    files.update(steps)
    for f in steps:
        if f.endswith("_step.h"):
            sizes[f[: -len("_step.h")]]["step"] = True
    manifest = {
        "config": cfg.name,
        "config_sha256": cfg.sha256,
        "mpcgen": __version__,
        "casadi": casadi.__version__,
        "numpy": np.__version__,
        "precision": precision,
        "controllers": sizes,
        **({"flight": _flight_manifest(cfg)} if flight else
           {"flight_skipped": flight_or_reason(cfg)[1]} if has_flight(cfg) else {}),
        "files": {f: hashlib.sha256(t.encode()).hexdigest() for f, t in sorted(files.items())},
    }
    files["manifest.json"] = json.dumps(manifest, indent=2, sort_keys=True) + "\n"
    write_files(Path(outdir), files)  # only files mpcgen owns (mpcgen/outputs.py)
    return files
