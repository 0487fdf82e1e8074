"""Render the C sources of every controller of a config.

For a controller NAME the output directory gets ``NAME.h``, its public header (the problem,
sizes, the workspace, status codes and prototypes: :mod:`mpcgen.codegen_header`), and
``NAME.c`` (its data, then ``templates/controller.c`` verbatim under the controller's names,
then the functions generated for its storage route: :mod:`mpcgen.codegen_box`; a controller
with constraints beyond input bounds: :mod:`mpcgen.codegen_constraints`). The config's
controllers share ``CONFIG_solver.h`` / ``.c`` (:mod:`mpcgen.codegen_solver`); controllers
with an observer get ``NAME_observer.h`` / ``.c`` (:mod:`mpcgen.observer_codegen`). A
``manifest.json`` records the config hash, the tool versions and the sizes. Output is
deterministic: the same config and tool versions give the same bytes (no dates, no absolute
paths), and every emitted number is computed by :mod:`mpcgen.exact` (exactly, rounded once),
so the bytes do not depend on the CPU or its BLAS kernel either. This module also holds the
precision checks of a build.
"""

from __future__ import annotations

import hashlib
import json
import warnings
from pathlib import Path

import casadi
import numpy as np

from . import __version__
from .c_text import PRECISION, PRECISIONS, TEMPLATES, Precision, banner
from .codegen_box import render_source
from .codegen_constraints import render_general_header, render_general_source
from .codegen_flight import flight_or_reason, has_flight, render_flight
from .codegen_header import render_header
from .codegen_solver import render_solver
from .codegen_step import render_steps
from .config import Config, ConfigError
from .exact import cond_spd
from .laws import LawData, all_law_data
from .outputs import write_files

__all__ = ["PRECISION", "PRECISIONS", "TEMPLATES", "Precision", "PrecisionWarning", "banner",
           "float_ok", "generate", "precision_warning", "render_header", "render_solver",
           "render_source"]


class PrecisionWarning(UserWarning):
    """A build of a controller whose H is too ill-conditioned for its precision."""


def float_ok(data: LawData) -> bool:
    """Single precision is adequate where κ(H)·2⁻²⁴ <= 1e-5."""
    return data.cond_H <= FLOAT_KAPPA_LIMIT


FLOAT_KAPPA_LIMIT = 1e-5 * 2.0**24  # κ(H) of a float build: κ·2⁻²⁴ <= 1e-5
# κ(H) above which the double solver's result may be inaccurate, per route: from the error
# of the generated solver against planted optima (docs/reliability.md), the κ where its worst
# relative error passes 1e-6 (the size route forms the gradient from the Toeplitz data and
# loses about κ² eps) or the end of the measured range (the speed route).
DOUBLE_KAPPA_WARN = {"speed": 1e11, "size": 1e7}
FLOAT_MAX = float(np.finfo(np.float32).max)


def precision_warning(data: LawData, precision: str) -> str | None:
    """The warning a build of ``data`` in ``precision`` deserves, or None."""
    k, s = data.cond_H, data.spec
    if precision == "float" and not float_ok(data):
        return (f"controller {s.name!r}: kappa(H) = {k:.4g} is above {FLOAT_KAPPA_LIMIT:.4g}, the "
                f"limit of a float build (kappa * 2^-24 <= 1e-5); expect errors near "
                f"{k * 2**-24:.1g} relative, or build it in double")
    if precision == "double" and k > DOUBLE_KAPPA_WARN[s.optimize]:
        return (f"controller {s.name!r}: kappa(H) = {k:.3g} is above {DOUBLE_KAPPA_WARN[s.optimize]:g}, "
                f"where the solver's results on the {s.optimize!r} route may be inaccurate "
                "(relative errors above 1e-6); scale the weights or shorten the horizon"
                + (', or use optimize = "speed"' if s.optimize == "size" else ""))
    return None


def _float_range(data: LawData) -> None:
    """Refuse a float build whose constant data is beyond the float range (it would saturate)."""
    arrays = [data.qp.H] + [v for b in getattr(data, "blocks", ()) for v in vars(b).values()
                            if isinstance(v, np.ndarray) and v.dtype.kind == "f" and v.size]
    worst = float(max(np.abs(a).max() for a in arrays))
    if not worst <= FLOAT_MAX / 1e3:
        raise ConfigError(f"controllers.{data.spec.name}", f"data up to {worst:.3g}",
                          f"values within the float range (<= {FLOAT_MAX / 1e3:.3g}) for a float "
                          "build; build it in double or scale the weights")


def _flight_manifest(cfg: Config) -> dict:
    """The flight software's sizes, for the cffi build (mpcgen.build)."""
    from .flight_design import flight_design

    d = flight_design(cfg)
    return {"alt": d.alt.name, "pos": d.xy.name, "att": d.att.name, "lags": d.max_lag + 1,
            "history": d.history, "observers": sorted(d.observers)}


def generate(cfg: Config, outdir: Path, precision: str = "double") -> dict[str, str]:
    """Write ``NAME.h``, ``NAME.c`` per controller and ``manifest.json`` into ``outdir``.

    Returns the written files' contents by file name. Warns with :class:`PrecisionWarning`
    for each controller whose conditioning is too poor for a float build.
    """
    prec = PRECISION[precision]
    datas = all_law_data(cfg)
    files: dict[str, str] = {}
    sizes = {}
    for name, d in datas.items():
        if precision == "float":
            _float_range(d)
        message = precision_warning(d, precision)
        if message:
            warnings.warn(message, PrecisionWarning, stacklevel=2)
        s = d.spec
        if s.general:
            files[f"{name}.h"] = render_general_header(cfg, d, prec, banner(cfg, name), TEMPLATES)
            files[f"{name}.c"] = render_general_source(cfg, d, prec, banner(cfg, name), TEMPLATES)
        else:
            files[f"{name}.h"] = render_header(cfg, d, prec)
            files[f"{name}.c"] = render_source(cfg, d, prec)
        if s.law.value == "pwa":  # explicit MPC beside the QP (mpcgen/pwa.py)
            from .codegen_pwa import pwa_files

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
    from .observer_codegen import render_observers

    obs_files, obs_sizes = render_observers(cfg, prec)
    files.update(obs_files)
    for name, o in obs_sizes.items():
        sizes[name]["observer"] = o
    flight = render_flight(cfg, prec)  # the cascade's flight software (mpcgen.codegen_flight)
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
