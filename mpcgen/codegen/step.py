"""Render the per-controller step of a config that is not the quadrotor cascade: for each
controller with an observer, ``NAME_step.h`` / ``NAME_step.c`` (templates/step.[ch]): the
observer update, the MPC's input from the estimate and the solve as one function, wired as the
SIL wires them. (A cascade config gets its whole flight software instead:
:mod:`mpcgen.codegen.flight`.)"""

from __future__ import annotations

import string

from mpcgen.codegen.flight import has_flight
from mpcgen.codegen.text import banner
from mpcgen.config.types import Config
from mpcgen.template_names import TEMPLATES, define_block, template_names


def render_steps(cfg: Config) -> dict[str, str]:
    """The step files of every controller with an observer (none for a cascade config)."""
    if has_flight(cfg):
        return {}
    files = {}
    head = string.Template((TEMPLATES / "step.h").read_text())
    body = (TEMPLATES / "step.c").read_text()
    for name, s in cfg.controllers.items():
        o = s.observer
        if o is None:
            continue
        lab = s.labels
        measured = ", ".join(list(lab["outputs"]) + [f"d/dt {lab['states'][k]}"
                                                     for k in o.derivative_of])
        rate = 1.0 / o.rate if o.rate is not None else 1.0 / cfg.sim.mocap_rate
        files[f"{name}_step.h"] = head.substitute(
            banner=banner(cfg, name), p=name, P=name.upper(), nm=s.ny + len(o.derivative_of),
            measured=measured, ts=f"{s.Ts:g}", rate=f"{rate:g}")
        files[f"{name}_step.c"] = "\n".join([
            f"/* {banner(cfg, name)} */", f'#include "{name}_step.h"', "",
            "/* templates/step.c follows verbatim; its names as this controller's: */",
            *define_block(template_names(body, "ctl"), "ctl", name), "", body])
    return files
