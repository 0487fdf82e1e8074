"""Render the C sources of every controller of a config.

For a controller NAME the output directory gets ``NAME.h`` (sizes, the workspace struct,
status codes and prototypes, rendered from ``templates/controller.h``) and ``NAME.c`` (the
controller's constant data followed by the entry points of ``templates/controller.c``, its
``ctl_``/``CTL_`` prefix replaced by the controller's, with the controller-specific code
generated here in place of its ``@LAW_FUNCTIONS@`` marker: the explicit first move and, on
the speed route, the blocks' gain products with compile-time sizes). The config's
controllers share ``CONFIG_solver.c`` (``templates/solver.c``). A ``manifest.json`` records
the config hash, the tool versions and the sizes. Output is deterministic: the same config
and tool versions give the same bytes (no dates, no absolute paths).

Routes (``optimize`` per controller): "speed" stores per block the gain G = -M [F1 F2 F3]
(column-major) and the full inverse Hessian M; "size" stores the Toeplitz gradient data and
M's packed lower triangle, about half the bytes, at two to three times the instructions.
"""

from __future__ import annotations

import hashlib
import json
import re
import string
import textwrap
import warnings
from dataclasses import dataclass
from pathlib import Path

import casadi
import numpy as np

from . import __version__
from .codegen_constraints import general_terms, render_general_header, render_general_source, solver_parts
from .config import Config, ConfigError, Law
from .laws import LawData, all_law_data
from .outputs import write_files

# The C templates: package data of an installed mpcgen (mpcgen/templates/, pyproject.toml),
# else the repository's templates/ (a source checkout or an editable install).
TEMPLATES = Path(__file__).resolve().parent / "templates"
if not (TEMPLATES / "solver.c").is_file():
    TEMPLATES = Path(__file__).resolve().parent.parent / "templates"

PRECISIONS = ("double", "float")


class PrecisionWarning(UserWarning):
    """A build of a controller whose H is too ill-conditioned for its precision."""


@dataclass(frozen=True)
class Precision:
    name: str
    real: str
    fabs: str
    sqrt: str
    tol: float  # bound tolerance of the QP, relative to 1 + |bound|
    pivot_tol: float  # smallest accepted Schur complement, relative to the diagonal

    def literal(self, v: float, inward: int = 0) -> str:
        """A C literal that round-trips (``%.17g`` in double, ``%.9g`` + ``f`` in float).

        In float, values beyond the float range saturate at ±FLT_MAX, and ``inward`` = +1
        (-1) rounds a value that float cannot hold up (down), so that a lower (upper) bound
        never widens the configured box.
        """
        v = float(v)
        if v == 0.0:
            v = 0.0  # no "-0" in the output
        if self.name == "float":
            fmax = float(np.finfo(np.float32).max)
            v = min(max(v, -fmax), fmax)
            f = np.float32(v)
            if inward > 0 and float(f) < v:
                f = np.nextafter(f, np.float32(np.inf))
            elif inward < 0 and float(f) > v:
                f = np.nextafter(f, np.float32(-np.inf))
            v = float(f)
        s = f"{v:.17g}" if self.name == "double" else f"{np.float32(v):.9g}"
        if not any(ch in s for ch in ".en"):
            s += ".0"
        return s + ("f" if self.name == "float" else "")


PRECISION = {
    "double": Precision("double", "double", "fabs", "sqrt", 1e-10, 1e-14),
    "float": Precision("float", "float", "fabsf", "sqrtf", 1e-6, 1e-7),
}


def _prefix(text: str, name: str | None, cfg_name: str) -> str:
    if name is not None:
        text = re.sub(r"\bctl_", f"{name}_", text)
        text = re.sub(r"\bCTL_", f"{name.upper()}_", text)
    text = re.sub(r"\bcfg_", f"{cfg_name}_", text)
    return re.sub(r"\bCFG_", f"{cfg_name.upper()}_", text)


def _vector(prec: Precision, values, per_line: int = 6, indent: str = "    ", inward: int = 0) -> str:
    vals = [prec.literal(v, inward) for v in np.ravel(values)]
    lines = [", ".join(vals[i : i + per_line]) for i in range(0, len(vals), per_line)]
    return "{\n" + ",\n".join(indent + ln for ln in lines) + "\n}"


def _box_literals(prec: Precision, lb, ub) -> tuple[list[str], list[str]]:
    """The bounds as literals, rounded inward (the box never widens), except where rounding
    inward would invert a box narrower than the precision (u_min == u_max, not representable):
    there both ends are the nearest value of the precision."""
    lo = [prec.literal(v, 1) for v in lb]
    hi = [prec.literal(v, -1) for v in ub]
    for i, (a, b) in enumerate(zip(lo, hi)):
        if float(a.rstrip("f")) > float(b.rstrip("f")):
            lo[i] = hi[i] = prec.literal(0.5 * (lb[i] + ub[i]))
    return lo, hi


def banner(cfg: Config, name: str | None = None) -> str:
    """The first line of every generated file: tool versions and the config's hash."""
    what = f'controller "{name}" of ' if name else ""
    return (
        f"Generated by mpcgen {__version__} (CasADi {casadi.__version__}) from {what}config "
        f'"{cfg.name}" (sha256 {cfg.sha256[:16]}). Do not edit: run `mpcgen build` again.'
    )


def _weight_text(W: np.ndarray) -> str:
    """A weight matrix as the config gives it: diag(...) or its rows."""
    W = np.atleast_2d(W)
    if np.array_equal(W, np.diag(np.diag(W))):
        return "diag(" + ", ".join(f"{v:g}" for v in np.diag(W)) + ")"
    return "[" + "; ".join(", ".join(f"{v:g}" for v in row) for row in W) + "]"


NBSP = "\u00a0"  # a space _comment does not break at


def _comment(*paragraphs: str) -> list[str]:
    """Paragraphs as the lines of a C block comment (" * " prefixed, 95 columns); a paragraph
    starting with spaces is kept as it is (a formula)."""
    out: list[str] = []
    for i, par in enumerate(paragraphs):
        if i:
            out.append(" *")
        if par.startswith(" "):
            out += [f" *{ln}" for ln in par.split("\n")]
        else:
            wrapped = textwrap.wrap(par, 95, initial_indent=" * ", subsequent_indent=" * ")
            out += [ln.replace(NBSP, " ") for ln in wrapped]
    return out


def _about(cfg: Config, data: LawData) -> str:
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
               f"     Q = {_weight_text(s.Q)}, R = {_weight_text(s.R)},"]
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
        return "\n".join(_comment(*paras))
    paras.append(
        f"{how}subject to U_MIN <= u_i <= U_MAX for every move ({s.name}_qp; the bounds in force, "
        f"set by {s.name}_set_u_bounds, U_MIN and U_MAX by default), and applies u_0 "
        f'({s.name}_solve with law{NBSP}={NBSP}"qp": the box-constrained optimum; with '
        f'law{NBSP}={NBSP}"explicit": the unconstrained optimum\'s u_0 clipped to the bounds).')
    return "\n".join(_comment(*paras))


def _cascade_text(cfg: Config, name: str) -> tuple[str, list[str]]:
    """Header lines and source definitions of the cascade links of controller ``name``."""
    head, src = [], []
    for link in cfg.cascade:
        if link.source == name:
            tgt = cfg.controllers[link.target]
            pairs = ", ".join(f"{cfg.controllers[name].labels['inputs'][j]} -> "
                              f"{tgt.labels['outputs'][o]}" for j, o in enumerate(link.into))
            P, T = name.upper(), link.target.upper()
            head += ["/*", *_comment(
                f'Cascade ([[cascade]] from = "{name}", to = "{link.target}"): input j of this '
                f'controller is the reference of output {P}_INTO_{T}[j] of controller '
                f'"{link.target}" ({link.target}.h): {pairs}.'), " */",
                f"#define {P}_INTO_{T} {_int_vector(link.into)}",
                f"extern const int {name}_into_{link.target}[{P}_NU];",
            ]
            src.append(f"const int ctl_into_{link.target}[CTL_NU] = CTL_INTO_{T};")
        if link.target == name:
            outs = ", ".join(cfg.controllers[name].labels["outputs"][o] for o in link.into)
            head += ["/*", *_comment(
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

    box = _box_literals(prec, s.u_min, s.u_max)

    return tmpl.substitute(
        banner=banner(cfg, s.name), about=_about(cfg, data), P=s.name.upper(), p=s.name,
        name=s.name, cfg=cfg.name,
        nblocks=len(data.blocks), blocks=blocks, nzb=max(b.nz for b in data.blocks),
        nx=s.nx, nu=s.nu, ny=s.ny,
        N=s.N, nz=data.nz, np=data.n_param, Ts=prec.literal(s.Ts), max_iter=s.qp_max_iter,
        guard=f"{s.input_guard:g}", law=s.law.value, states=", ".join(lab["states"]),
        inputs=", ".join(lab["inputs"]), outputs=", ".join(lab["outputs"]),
        u_min="{" + ", ".join(box[0]) + "}", u_max="{" + ", ".join(box[1]) + "}", u_ref=init(s.u_ref),
        cascade=_cascade_text(cfg, s.name)[0],
    )


def _int_vector(values) -> str:
    return "{" + ", ".join(str(int(v)) for v in values) + "}"


def _param_ref(s, j: int) -> str:
    """The C expression of parameter j of p = [x; w; ud]."""
    nw = s.N * s.ny
    if j < s.nx:
        return f"x[{j}]"
    return f"w[{j - s.nx}]" if j < s.nx + nw else f"ud[{j - s.nx - nw}]"


# Largest block kept in scalar accumulators by the gain product (registers on most FPUs).
MAX_UNROLLED_NZ = 16


def _index_type(n: int) -> str:
    """The smallest unsigned C type holding indices below n."""
    return "unsigned char" if n <= 256 else ("unsigned short" if n <= 65536 else "unsigned int")


def _gain_function(nz: int, npar: int, itype: str) -> list[str]:
    """zunc = G p[pmap] (+ g0) of a block of shape nz x npar, G column-major: a loop over
    the parameters with the plan in nz accumulators (compile-time sizes, so the compiler
    can keep them in registers and pair them in vector instructions)."""
    head = [f"/* zunc = G p[pmap] + g0 of a {nz} x {npar} block (G column-major; g0 may be 0). */",
            f"static void ctl_gain_{nz}x{npar}(const mpcgen_real *G, const {itype} *pmap, "
            "const mpcgen_real *g0,",
            "                            const mpcgen_real *p, mpcgen_real *z)", "{"]
    if nz > MAX_UNROLLED_NZ:
        return head + [
            "    int i, j;",
            f"    for (i = 0; i < {nz}; ++i) {{",
            "        z[i] = g0 ? g0[i] : CTL_ZERO;", "    }",
            f"    for (j = 0; j < {npar}; ++j, G += {nz}) {{",
            "        const mpcgen_real pj = p[pmap[j]];",
            f"        for (i = 0; i < {nz}; ++i) {{", "            z[i] += G[i] * pj;", "        }",
            "    }", "}"]
    acc = [f"z{i}" for i in range(nz)]
    decl = [", ".join(f"{a} = CTL_ZERO" for a in acc[i:i + 6]) for i in range(0, nz, 6)]
    body = ["    int j;", "    mpcgen_real " + ",\n        ".join(decl) + ";", "    if (g0) {"]
    body += [f"        {a} = g0[{i}];" for i, a in enumerate(acc)] + ["    }"]
    body += [f"    for (j = 0; j < {npar}; ++j, G += {nz}) {{",
             "        const mpcgen_real pj = p[pmap[j]];"]
    body += [f"        {a} += G[{i}] * pj;" for i, a in enumerate(acc)] + ["    }"]
    body += [f"    z[{i}] = {a};" for i, a in enumerate(acc)] + ["}"]
    return head + body


def _inverse_hessian(real: str, nm: str, b, prec: Precision, packed: bool) -> list[str]:
    if packed:
        return ["/* inverse Hessian M, its lower triangle packed by rows */",
                f"{real} {nm}_M[{b.nz * (b.nz + 1) // 2}] = "
                f"{_vector(prec, b.M[np.tril_indices(b.nz)])};"]
    return ["/* inverse Hessian M, full and row-major */",
            f"{real} {nm}_M[{b.M.size}] = {_vector(prec, b.M)};"]


def _first_move_size_route(data: LawData) -> list[str]:
    """The explicit first move of the size route: a loop per block over its stored first-move
    gain rows (the rows of G = -M [F1 F2 F3]: one rounding per term, where -M (F p) would
    amplify the gradient's cancellation by up to kappa(H))."""
    out = ["/* The explicit first move u = K p + k0 with p = [x; w; ud], block by block. */",
           "static void ctl_first_move(const mpcgen_real *x, const mpcgen_real *w,",
           "                           const mpcgen_real *ud, mpcgen_real *u)", "{",
           "    mpcgen_real p[CTL_NP];", "    int a, j;", "    ctl_copy(x, w, ud, p);"]
    for k, b in enumerate(data.blocks):
        nm, nub, npb = f"ctl_b{k}", len(b.umap), len(b.pmap)
        k0 = f"{nm}_k0[a]" if np.any(b.g0[:nub] != 0) else "CTL_ZERO"
        out += [f"    for (a = 0; a < {nub}; ++a) {{ /* block {k} */",
                f"        mpcgen_real acc = {k0};",
                f"        for (j = 0; j < {npb}; ++j) {{",
                f"            acc += {nm}_K[a * {npb} + j] * p[{nm}_pmap[j]];", "        }",
                f"        u[{nm}_map[a]] = acc;", "    }"]
    return out + ["}"]


def _problem() -> list[str]:
    return ["/* The controller as the shared solver sees it. */",
            "static const cfg_controller ctl_problem = {",
            "    CTL_NBLOCKS, CTL_NU, CTL_NX, CTL_NY, ctl_blocks, ctl_block_offset",
            "};"]


def _block_offsets(data: LawData) -> list[int]:
    """First variable of each block in the controller's block-ordered arrays (zb, zunc)."""
    return [int(v) for v in np.cumsum([0] + [b.nz for b in data.blocks[:-1]])]


def _law_functions(data: LawData) -> list[str]:
    """The controller-specific code: the explicit first move (straight-line, the terms each
    input reads, in the order of the QP's gain product) and, on the speed route, the gain
    products of the blocks."""
    s = data.spec
    if s.optimize == "size":
        return _problem() + [""] + _first_move_size_route(data)
    out = ["/* The explicit first move u = K p + k0 with p = [x; w; ud], block by block: the",
           " * same sums, term by term, as the first move of the QP's unconstrained plan. */",
           "static void ctl_first_move(const mpcgen_real *x, const mpcgen_real *w,",
           "                           const mpcgen_real *ud, mpcgen_real *u)", "{",
           "    mpcgen_real acc;"]
    for k, b in enumerate(data.blocks):
        nm, has_g0 = f"ctl_b{k}", bool(np.any(b.g0 != 0))  # as ctl_gains passes g0
        for a in range(len(b.umap)):
            out.append(f"    acc = {nm}_g0[{a}];" if has_g0 else "    acc = CTL_ZERO;")
            for jj, j in enumerate(b.pmap):  # row a of the column-major G
                out.append(f"    acc += {nm}_G[{jj * b.nz + a}] * {_param_ref(s, j)};")
            out.append(f"    u[{b.umap[a]}] = acc;")
    out.append("}")
    shapes = sorted({(b.nz, len(b.pmap)) for b in data.blocks})
    for nz, npar in shapes:
        out += [""] + _gain_function(nz, npar, _index_type(data.n_param))
    out += ["", "/* The unconstrained plans of all blocks into z (block by block, ctl_block_offset). */",
            "static void ctl_gains(const mpcgen_real *p, mpcgen_real *z)", "{"]
    for k, (b, off) in enumerate(zip(data.blocks, _block_offsets(data))):
        nm = f"ctl_b{k}"
        g0 = f"{nm}_g0" if np.any(b.g0 != 0) else "0"
        out.append(f"    ctl_gain_{b.nz}x{len(b.pmap)}({nm}_G, {nm}_pmap, {g0}, p, z + {off});")
    out += ["}", ""]
    return out + _problem()


def render_source(cfg: Config, data: LawData, prec: Precision) -> str:
    """``NAME.c``: the controller's constant data (gains, inverse Hessians, bounds by
    block), its generated law functions and the entry points of ``templates/controller.c``."""
    s = data.spec
    lit = prec.literal
    u_safe = np.clip(s.u_ref, s.u_min, s.u_max)
    real = "static const mpcgen_real"
    parts = [
        f"/* {banner(cfg, s.name)} */",
        "#include <math.h>",
        f'#include "{s.name}.h"',
        "",
        "/* Private constants of this controller. */",
        f"#define CTL_LAW_QP {int(s.law is Law.QP)}",
        f"#define CTL_FABS {prec.fabs}",
        f"#define CTL_ZERO {lit(0.0)}",
        f"#define CTL_ONE {lit(1.0)}",
        f"#define CTL_TOL {lit(prec.tol)} /* bounds met to TOL * (1 + |bound|) */",
        f"#define CTL_INF {'HUGE_VAL' if prec.name == 'double' else 'HUGE_VALF'}",
        f"#define CTL_GUARD {lit(s.input_guard)}",
        f"#define CTL_SPEED {int(s.optimize == 'speed')} /* optimize = \"{s.optimize}\" */",
        "",
        "/* The configured inputs (NAME.h) and the safe output: u_ref clipped to the bounds. */",
        "const mpcgen_real ctl_u_min[CTL_NU] = CTL_U_MIN;",
        "const mpcgen_real ctl_u_max[CTL_NU] = CTL_U_MAX;",
        "const mpcgen_real ctl_u_ref[CTL_NU] = CTL_U_REF;",
        *_cascade_text(cfg, s.name)[1],
        f"{real} ctl_uref_clipped[CTL_NU] = {_vector(prec, u_safe)};",
    ]
    lab = s.labels
    size = s.optimize == "size"
    for k, b in enumerate(data.blocks):
        nm = f"ctl_b{k}"
        names = ", ".join(lab["inputs"][a] for a in b.umap)
        maps = list(b.umap) + (list(b.xmap) + list(b.ymap) if size else [])
        parts += [
            "",
            f"/* Block {k}: inputs {names}; {b.nz} variables. */",
            ("/* inputs of the block, then the states and outputs its gradient reads */"
             if size else "/* the inputs of the block */"),
            f"static const int {nm}_map[{len(maps)}] = {_int_vector(maps)};",
        ]
        if not size:
            parts += [
                f"static const {_index_type(data.n_param)} {nm}_pmap[{len(b.pmap)}] = "
                f"{_int_vector(b.pmap)};",
                f"/* zunc = G p[pmap] + g0, G column-major ({b.nz} x {len(b.pmap)}) */",
                f"{real} {nm}_G[{b.G.size}] = {_vector(prec, b.G.T)};",
            ]
            if np.any(b.g0 != 0):
                parts.append(f"{real} {nm}_g0[{b.g0.size}] = {_vector(prec, b.g0)};")
        else:
            grad = [b.F1.ravel(), b.T.ravel(), b.R2.ravel()]
            names = ["F1 (row-major)", "T (Toeplitz)", "R2"]
            for g, what in ((b.F4, "F4"), (b.Dt, "Dt"), (b.WN, "WN (row-major)")):
                if np.any(g != 0):
                    grad.append(g.ravel())
                    names.append(what)
            nub = len(b.umap)
            parts += [
                f"static const {_index_type(data.n_param)} {nm}_pmap[{len(b.pmap)}] = "
                f"{_int_vector(b.pmap)};",
                "/* first-move gain of the explicit law: the first rows of G = -M [F1 F2 F3] */",
                f"{real} {nm}_K[{nub * len(b.pmap)}] = {_vector(prec, b.G[:nub])};",
            ]
            if np.any(b.g0[:nub] != 0):
                parts.append(f"{real} {nm}_k0[{nub}] = {_vector(prec, b.g0[:nub])};")
            parts += [
                f"/* the gradient: {', '.join(names)} */",
                f"{real} {nm}_grad[{sum(g.size for g in grad)}] = "
                f"{_vector(prec, np.concatenate(grad))};",
            ]
        lits = (sum(_box_literals(prec, b.lb, b.ub), [])
                + [prec.literal(v) for v in b.lb - prec.tol * (1 + np.abs(b.lb))]
                + [prec.literal(v) for v in b.ub + prec.tol * (1 + np.abs(b.ub))])
        parts += [
            *_inverse_hessian(real, nm, b, prec, packed=size),
            "/* bounds lb, ub and the bounds widened by the tolerance lbt, ubt */",
            f"{real} {nm}_bounds[{len(lits)}] = {{{', '.join(lits)}}};",
        ]
    parts += ["", "static const cfg_block ctl_blocks[CTL_NBLOCKS] = {"]
    for k, b in enumerate(data.blocks):
        nm = f"ctl_b{k}"
        nxb, nyb = (len(b.xmap), len(b.ymap)) if size else (0, 0)
        grad = f"{nm}_grad" if size else "0"
        more = "".join(f", .{flag} = 1" for flag, g in (("has_d", b.Dt), ("has_wn", b.WN))
                       if size and np.any(g != 0))
        parts.append(
            f"    {{ .N = {s.N}, .nu = {len(b.umap)}, .nx = {nxb}, .ny = {nyb}, .nz = {b.nz}, "
            f".packed = {int(size)}, .has_f4 = {int(size and bool(np.any(b.F4 != 0)))}{more},\n"
            f"      .map = {nm}_map, .grad = {grad}, .M = {nm}_M, .bounds = {nm}_bounds }},")
    parts += [
        "};",
        f"static const int ctl_block_offset[CTL_NBLOCKS] = {_int_vector(_block_offsets(data))};",
        "",
        (TEMPLATES / "controller.c").read_text().replace(
            "/* @LAW_FUNCTIONS@ */", "\n".join(_law_functions(data))),
    ]
    return _prefix("\n".join(parts), s.name, cfg.name)


def render_solver(cfg: Config, prec: Precision) -> dict[str, str]:
    """The block solver shared by the config's controllers: CONFIG_solver.h / .c."""
    lit = prec.literal
    routes = {c.optimize for c in cfg.controllers.values()}
    status, decls, code = solver_parts(any(c.general for c in cfg.controllers.values()), TEMPLATES,
                                       prec)
    h = string.Template((TEMPLATES / "solver.h").read_text()).substitute(
        banner=banner(cfg), is_double=int(prec.name == "double"), real=prec.real,
        general_status=status, general=decls)
    consts = "\n".join([
        f"/* {banner(cfg)} */",
        "/* Constants of the solver in this precision. */",
        f"#define CFG_FABS {prec.fabs}",
        f"#define CFG_SQRT {prec.sqrt}",
        f"#define CFG_ZERO {lit(0.0)}",
        f"#define CFG_ONE {lit(1.0)}",
        f"#define CFG_TOL {lit(prec.tol)} /* bounds met to TOL * (1 + |bound|) */",
        f"#define CFG_PIVOT_TOL {lit(prec.pivot_tol)}",
        f"#define CFG_SIZE_ROUTE {int('size' in routes)} /* some controller has optimize = \"size\" */",
        f"#define CFG_SPEED_ROUTE {int('speed' in routes)} /* ... optimize = \"speed\" */",
        "",
    ])
    c = consts + (TEMPLATES / "solver.c").read_text() + code
    return {f"{cfg.name}_solver.h": _prefix(h, None, cfg.name),
            f"{cfg.name}_solver.c": _prefix(c, None, cfg.name)}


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
            files[f"{name}.c"] = render_general_source(cfg, d, prec, banner(cfg, name), TEMPLATES,
                                                       _prefix)
        else:
            files[f"{name}.h"] = render_header(cfg, d, prec)
            files[f"{name}.c"] = render_source(cfg, d, prec)
        sizes[name] = {
            "nx": s.nx, "nu": s.nu, "ny": s.ny, "N": s.N, "nz": d.nz, "np": d.n_param,
            "Ts": s.Ts, "law": s.law.value, "cond_H": float(f"{d.cond_H:.6g}"),
            "blocks": [list(b.umap) for b in d.blocks],
            "optimize": s.optimize,
            "nact": d.rows.m if s.general else d.nz,
            "nv": d.rows.G.shape[1] if s.general else d.nz,
            "setters": (["u_bounds"] + (["du_bounds"] if s.du_min is not None else [])
                        + (["y_bounds"] if s.y_min is not None else [])
                        + (["u_prev"] if s.general else [])),
        }
    files.update(render_solver(cfg, prec))  # one solver shared by the config's controllers
    from .observer_codegen import render_observers

    obs_files, obs_sizes = render_observers(cfg, prec)
    files.update(obs_files)
    for name, o in obs_sizes.items():
        sizes[name]["observer"] = o
    manifest = {
        "config": cfg.name,
        "config_sha256": cfg.sha256,
        "mpcgen": __version__,
        "casadi": casadi.__version__,
        "numpy": np.__version__,
        "precision": precision,
        "controllers": sizes,
        "files": {f: hashlib.sha256(t.encode()).hexdigest() for f, t in sorted(files.items())},
    }
    files["manifest.json"] = json.dumps(manifest, indent=2, sort_keys=True) + "\n"
    write_files(Path(outdir), files)  # only files mpcgen owns (mpcgen/outputs.py)
    return files
