"""The public header ``NAME.h`` of a box-constrained controller, and the parts every
controller's header shares: the opening comment stating the problem, the cascade links.

``NAME.h`` is ``templates/controller.h`` with its ``${...}`` fields filled in: what a caller
needs (sizes, the configured inputs, status codes, the workspace and the entry points).
"""

from __future__ import annotations

import string

import numpy as np

from mpcgen.codegen.text import NBSP, banner, box_literals, comment, int_vector, real_type, weight_text
from mpcgen.config.types import Config
from mpcgen.laws import LawData
from mpcgen.precision import Precision
from mpcgen.template_names import TEMPLATES


def general_terms(data: LawData) -> tuple[str, list[str]]:
    """For the header's comment: the cost's extra terms, and the constraints paragraphs."""
    s = data.spec
    cost = ""
    if s.Rd is not None:
        cost += " + sum_{i=0..N-1} ||u_i - u_{i-1}||_Rd^2"
    soft = [c for c in s.constraints if c.soft is not None]
    if soft:
        cost += " + sum_t rho_t sum s^2"
    lines = ["     u_min <= u_i <= u_max                            i = 0..N-1"]
    if s.du_min is not None:
        lines.append("     du_min <= u_i - u_{i-1} <= du_max                i = 0..N-1")
    if s.y_min is not None and s.y_soft is not None:
        soft_out = [n for n, f in zip(s.labels["outputs"], s.y_soft) if f]
        cost += f" + sum_i (rho s_i^2 + l1 s_i) over the soft outputs ({', '.join(soft_out)})"
        lines.append(f"     y_min - s_i <= y_i <= y_max + s_i, s_i >= 0       i = 1..N "
                     f"(soft: rho = {s.soft_weight:g}, l1 = {s.soft_l1:g}; the others hard)")
    elif s.y_min is not None:
        lines.append("     y_min <= y_i <= y_max                            i = 1..N")
    for t, c in enumerate(s.constraints):
        what = f"soft, rho_{t} = {c.soft:g}" if c.soft is not None else "hard"
        steps = list(c.steps)
        shown = (f"{steps[0]}..{steps[-1]}" if steps == list(range(steps[0], steps[-1] + 1))
                 else ", ".join(map(str, steps)))
        lines.append(f"     lb_{t} <= Ax_{t} x_i + Au_{t} u_i <= ub_{t}  ({c.Ax.shape[0]} rows, {what})"
                     f"   i = {shown}")
    paras = ["\n".join(lines)]
    if soft:
        paras.append("A soft row's sides are moved by a slack s >= its violation, and the cost "
                     "grows by rho s^2 per row and step (the QP is then feasible whatever the "
                     "state, as far as the soft rows go).")
    paras.append(
        f"u_{{-1}} is the previous input (ws->u_prev: the last output, u_ref clipped after "
        f"{s.name}_init, or set by {s.name}_set_u_prev). The bounds in force start at the "
        f"config's and change with the setters below. {s.name}_solve applies u_0 of the "
        "exact optimum.")
    return cost, paras


def about(cfg: Config, data: LawData) -> str:
    """The header's opening comment: the problem the controller solves."""
    s, m = data.spec, data.model
    if isinstance(s.model, str):
        model = f'the model "{s.model}", linearised at hover by CasADi'
    elif s.model.source == "matrices":
        model = "the model given as matrices"
    else:
        model = f"the CasADi model ({s.model.source}) linearised at its operating point"
    discrete = not isinstance(s.model, str) and s.model.discrete
    timing = (f"given in discrete time at Ts{NBSP}={NBSP}{s.Ts:g}{NBSP}s" if discrete else
              f"in continuous time, discretised with a zero-order hold at Ts{NBSP}={NBSP}{s.Ts:g}{NBSP}s")
    feed = m.D is not None and np.any(m.D != 0)
    offset = m.e is not None and np.any(m.e != 0)
    y = "C x_i" + (" + D u_min(i,N-1)" if feed else "") + (" + e" if offset else "")
    stage = "||C x_i - w_i||_Q^2" if y == "C x_i" else "||y_i - w_i||_Q^2"
    term = " + ||x_N - x_s||_P^2" if s.terminal is not None else ""
    extra_cost, subject = general_terms(data) if s.general else ("", None)
    formula = [f"     J = sum_{{i=1..N}} {stage} + sum_{{i=0..N-1}} ||u_i - u^d||_R^2{term}{extra_cost},",
               "     x_{i+1} = A x_i + B u_i + c,"
               + (f"   y_i = {y}," if y != "C x_i" else "") + "   ||v||_W^2 = v' W v,",
               f"     Q = {weight_text(s.Q)}, R = {weight_text(s.R)},"]
    paras = [
        f'Controller "{s.name}" of config "{cfg.name}": linear MPC of {model}, {timing}'
        f" (x+{NBSP}={NBSP}A{NBSP}x{NBSP}+{NBSP}B{NBSP}u{NBSP}+{NBSP}c).",
        "At each sample, from the state x_0 = x, the references w_1..w_N and the desired "
        f"input u^d, it minimises over the moves u_0..u_{{N-1}} (N = {s.N})",
        "\n".join(formula),
    ]
    how = ""
    if term:
        how = ("with P the discrete Riccati solution less C'QC" if isinstance(s.terminal, str)
               else "with P the configured terminal weight") + (
            " and x_s the steady state whose output is w_N, ")
    if subject is not None:
        paras += [f"{how}subject to", *subject]
        return "\n".join(comment(*paras))
    paras.append(
        f"{how}subject to U_MIN <= u_i <= U_MAX for every move ({s.name}_qp; the bounds in force, "
        f"set by {s.name}_set_u_bounds, U_MIN and U_MAX by default), and applies u_0 "
        f'({s.name}_solve with law{NBSP}={NBSP}"qp": the box-constrained optimum; with '
        f'law{NBSP}={NBSP}"explicit": the unconstrained optimum\'s u_0 clipped to the bounds).')
    return "\n".join(comment(*paras))


def cascade_text(cfg: Config, name: str) -> tuple[str, list[str]]:
    """Header lines and source definitions of the cascade links of controller ``name``."""
    head, src = [], []
    for link in cfg.cascade:
        if link.source == name:
            tgt = cfg.controllers[link.target]
            pairs = ", ".join(f"{cfg.controllers[name].labels['inputs'][j]} -> "
                              f"{tgt.labels['outputs'][o]}" for j, o in enumerate(link.into))
            P, T = name.upper(), link.target.upper()
            head += ["/*", *comment(
                f'Cascade ([[cascade]] from = "{name}", to = "{link.target}"): input j of this '
                f'controller is the reference of output {P}_INTO_{T}[j] of controller '
                f'"{link.target}" ({link.target}.h): {pairs}.'), " */",
                f"#define {P}_INTO_{T} {int_vector(link.into)}",
                f"extern const int {name}_into_{link.target}[{P}_NU];",
            ]
            src.append(f"const int {name}_into_{link.target}[{P}_NU] = {P}_INTO_{T};")
        if link.target == name:
            outs = ", ".join(cfg.controllers[name].labels["outputs"][o] for o in link.into)
            head += ["/*", *comment(
                f"Cascade: the references of outputs {outs} come from the inputs of controller "
                f'"{link.source}" ({link.source}.h, {link.source.upper()}_INTO_{name.upper()}).'),
                " */"]
    return ("\n" + "\n".join(head) + "\n" if head else ""), src


def render_header(cfg: Config, data: LawData, prec: Precision) -> str:
    """``NAME.h``: the problem, sizes, configured inputs, cascade links, status codes, the
    workspace and the prototypes (``templates/controller.h``)."""
    s = data.spec
    lab = s.labels
    tmpl = string.Template((TEMPLATES / "controller.h").read_text())
    blocks = "; ".join("inputs " + ", ".join(lab["inputs"][a] for a in b.umap) for b in data.blocks)

    def init(v, inward=0):
        return "{" + ", ".join(prec.literal(e, inward) for e in v) + "}"

    box = box_literals(prec, s.u_min, s.u_max)
    nzb = max(b.nz for b in data.blocks)
    nl = sum(b.nz * (b.nz + 1) // 2 for b in data.blocks)  # the blocks' packed factors

    return tmpl.substitute(
        banner=banner(cfg, s.name), about=about(cfg, data), P=s.name.upper(), p=s.name,
        name=s.name, cfg=cfg.name,
        nblocks=len(data.blocks), blocks=blocks, nzb=nzb,
        nx=s.nx, nu=s.nu, ny=s.ny,
        N=s.N, nz=data.nz, np=data.n_param, Ts=prec.literal(s.Ts), max_iter=s.qp_max_iter,
        guard=f"{s.input_guard:g}", law=s.law.value, states=", ".join(lab["states"]),
        inputs=", ".join(lab["inputs"]), outputs=", ".join(lab["outputs"]),
        u_min="{" + ", ".join(box[0]) + "}", u_max="{" + ", ".join(box[1]) + "}", u_ref=init(s.u_ref),
        cascade=cascade_text(cfg, s.name)[0], real_type=real_type(prec), sp=" " * len(s.name),
        nl=nl, internal_reals=2 * data.nz + 4 * nzb + nl + 4 * s.nu,
    )


def controller_preamble(cfg: Config, banner_text: str, name: str, config: list[str]) -> list[str]:
    """The opening of a controller's ``NAME.c``: banner, includes, the template's configuration
    ``config``, the configured inputs and the cascade links' definitions."""
    P = name.upper()
    return [
        f"/* {banner_text} */",
        "#include <math.h>",
        f'#include "{name}.h"',
        f'#include "{cfg.name}_solver.h"',
        "",
        *config,
        "",
        f"/* The configured inputs ({name}.h) and the safe output: u_ref clipped to the bounds. */",
        f"const mpcgen_real {name}_u_min[{P}_NU] = {P}_U_MIN;",
        f"const mpcgen_real {name}_u_max[{P}_NU] = {P}_U_MAX;",
        f"const mpcgen_real {name}_u_ref[{P}_NU] = {P}_U_REF;",
        *cascade_text(cfg, name)[1],
    ]
