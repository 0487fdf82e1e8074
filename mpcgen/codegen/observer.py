"""Render the C of each controller's observer: ``NAME_observer.h`` and ``NAME_observer.c``.

The header comes from ``templates/observer.h``; the source is the observer's constant data
(the discrete model, measurement model, noise covariances, the steady-state covariance and
the target shift, from :mod:`mpcgen.observer`), the ``#define`` block that gives the template's
names the controller's prefix (:mod:`mpcgen.template_names`), then ``templates/observer.c`` verbatim.
"""

from __future__ import annotations

import math
import string

import numpy as np

from mpcgen.codegen.text import banner, comment, vector
from mpcgen.config.types import Config
from mpcgen.exact import mul
from mpcgen.observer import PD_TOL, PD_TOL_FLOAT, STEADY_TOL, ObserverDesign, observer_designs
from mpcgen.precision import Precision
from mpcgen.template_names import TEMPLATES, define_block, macros_defined, template_names


def _describe(d: ObserverDesign) -> dict[str, str]:
    s, o = d.spec, d.spec.observer
    lab = s.labels
    outs = list(lab["outputs"])
    der = [f"d/dt {lab['states'][k]}" + (" + bias" if o.derivative_bias else "")
           for k in o.derivative_of]
    return {
        "states": ", ".join(lab["states"][: s.nx_model]),
        "disturbance": {"input": "one load on each input, B d", "output": "one bias on each output",
                        "none": "none"}[o.disturbance],
        "measured": ", ".join(outs + der),
        "target": {"input": "T = -I: the input that cancels the load",
                   "output": "the steady-state input change that moves the outputs by -d",
                   "none": "no disturbance: ud = u_ref"}[o.disturbance],
    }


def render_observer_header(cfg: Config, d: ObserverDesign) -> str:
    """``NAME_observer.h``: sizes, statuses, the struct and the prototypes."""
    s, o = d.spec, d.spec.observer
    tmpl = string.Template((TEMPLATES / "observer.h").read_text())
    text = tmpl.substitute(
        banner=banner(cfg, s.name), name=s.name, ns=d.ns, nm=d.nm, nxm=s.nx_model, nd=o.nd,
        nb=o.nb, nu=s.nu, ny=s.ny, delay=d.delay_steps, max_delay=d.max_delay_steps, period=f"{d.h:.17g}",
        gate=f"{o.gate:g}", gate_reset=o.gate_reset,
        max_std="max_std (no limit)" if math.isinf(o.max_std) else f"max_std = {o.max_std:g}",
        p=s.name, P=s.name.upper(), **_describe(d),
    )
    return text


def render_observer_source(cfg: Config, d: ObserverDesign, prec: Precision) -> str:
    """``NAME_observer.c``: the constant data, then the template's entry points."""
    s, o = d.spec, d.spec.observer
    lit = prec.literal
    real = "mpcgen_real"
    p = s.name
    T = d.T if d.T.size else np.zeros((1, 1))

    def arr(name: str, M, what: str) -> str:
        M = np.asarray(M, float)
        return f"/* {what} */\nstatic const {real} {p}_obs_{name}[{max(M.size, 1)}] = " \
               f"{vector(prec, M.ravel() if M.size else [0.0])};"

    config = [
        "/* The configuration of templates/observer.c for this observer. */",
        f"#define CTL_OBS_FABS {prec.fabs}",
        f"#define CTL_OBS_SQRT {prec.sqrt}",
        f"#define CTL_OBS_ZERO {lit(0.0)}",
        f"#define CTL_OBS_ONE {lit(1.0)}",
        f"#define CTL_OBS_HALF {lit(0.5)}",
        f"#define CTL_OBS_GUARD {lit(s.input_guard)} /* |y|, |u|, |x0| above this are rejected, "
        "an estimate beyond it is lost */",
        f"#define CTL_OBS_HUGE {lit(1e300 if prec.name == 'double' else 1e37)} "
        "/* a covariance entry beyond this is not finite */",
        f"#define CTL_OBS_PD_TOL {lit(PD_TOL if prec.name == 'double' else PD_TOL_FLOAT)} "
        "/* a squared Cholesky pivot of P below this times its diagonal: not positive definite */",
        f"#define CTL_OBS_GATE {lit(o.gate)} /* sigmas; 0: no gate */",
        f"#define CTL_OBS_MAX_STD {lit(min(o.max_std, 1e30))}",
        f"#define CTL_OBS_STEADY_TOL {lit(STEADY_TOL * float(np.abs(d.P_post).max()))} "
        "/* |P - P0| entry by entry: the steady state again */",
        f"#define CTL_OBS_INIT_TRANSIENT {int(d.init_transient)} "
        "/* 1: init starts the full filter at Pi (observer.initial_std) */",
    ]
    template = (TEMPLATES / "observer.c").read_text()
    names = template_names(template, "ctl", macros_defined("\n".join(config)))
    parts = [
        f"/* {banner(cfg, s.name)} */",
        "#include <math.h>",
        f'#include "{s.name}_observer.h"',
        "",
        *config,
        "",
        arr("Ao", d.Ao, f"Ao ({d.ns} x {d.ns}), row-major: s+ = Ao s + Bo u + co"),
        arr("Bo", d.Bo, f"Bo ({d.ns} x {s.nu})"),
        arr("co", d.co, "co"),
        arr("Cm", d.Cm, f"Cm ({d.nm} x {d.ns}): y = Cm s + Dm u + em"),
        arr("Dm", d.Dm, f"Dm ({d.nm} x {s.nu})"),
        arr("em", d.em, "em"),
        arr("W", d.W, "W: process noise covariance per step"),
        arr("V", d.V, "V: measurement noise covariance"),
        arr("P0", d.P_post, "P0: steady-state posterior covariance (discrete Riccati equation)"),
        *([arr("Pi", d.P_init, "Pi: covariance at init (P0 plus observer.initial_std squared)")]
          if d.init_transient else []),
        arr("Pp", d.P_prior, "Pp: steady-state prior covariance"),
        arr("Pr", d.P_restart, "Pr: covariance after a failed update (mpcgen.observer.restart_covariance)"),
        arr("L", d.L, f"L ({d.ns} x {d.nm}): steady-state gain"),
        arr("Sss", np.diag(mul(d.Cm, d.P_prior, d.Cm.T) + d.V), "Sss: steady-state innovation variances"),
        arr("T", T, f"T ({s.nu} x {o.nd}): input target shift, ud = u_ref + T d"),
        arr("u0", s.u_ref, "u0: the input history after init (u_ref)"),
        arr("Cy", d.Cy, f"Cy ({s.ny} x {d.ns}): the model outputs of the observer state"),
        "",
        "/*", *comment(
            f"templates/observer.c follows verbatim. Its names ctl_X and CTL_X are this "
            f"controller's {p}_X and {p.upper()}_X (of {p}_observer.h and the data above):"), " */",
        *define_block(names, "ctl", p),
        "",
        template,
    ]
    return "\n".join(parts)


def render_observers(cfg: Config, prec: Precision) -> tuple[dict[str, str], dict[str, dict]]:
    """The observer files of every controller with one, and their sizes for the manifest."""
    files, sizes = {}, {}
    for name, d in observer_designs(cfg).items():
        files[f"{name}_observer.h"] = render_observer_header(cfg, d)
        files[f"{name}_observer.c"] = render_observer_source(cfg, d, prec)
        sizes[name] = {"ns": d.ns, "nm": d.nm, "delay": d.delay_steps,
                       "max_delay": d.max_delay_steps, "period": d.h}
    return files, sizes
