"""``NAME.c`` of a box-constrained controller: one code generator per storage route.

``NAME.c`` is the controller's configuration (``CTL_`` macros) and constant data, the
``#define`` block that gives ``templates/controller.c`` the controller's names, the template
verbatim, and the functions it declares and the generator writes for the controller: the
explicit first move and, on the speed route, the gain products of the blocks.

Routes (``optimize`` per controller), each a subclass of :class:`BoxSource`:
:class:`SpeedRoute` stores per block the gain G = -M [F1 F2 F3] (column-major) and the full
inverse Hessian M, and generates each block's gain product with compile-time sizes;
:class:`SizeRoute` stores the Toeplitz gradient data and M's packed lower triangle (about
half the bytes, at two to three times the instructions), and forms the explicit first move
from them too.
"""

from __future__ import annotations

import numpy as np

from mpcgen.codegen.header import controller_preamble
from mpcgen.codegen.text import banner, comment, int_vector, vector
from mpcgen.config.types import Config, Law
from mpcgen.exact import mul
from mpcgen.laws import Block, LawData
from mpcgen.precision import Precision
from mpcgen.template_names import TEMPLATES, define_block, macros_defined, template_names

# Largest block kept in scalar accumulators by the gain product (registers on most FPUs).
MAX_UNROLLED_NZ = 16


def index_type(n: int) -> str:
    """The smallest unsigned C type holding indices below n."""
    return "unsigned char" if n <= 256 else ("unsigned short" if n <= 65536 else "unsigned int")


def block_offsets(data: LawData) -> list[int]:
    """First variable of each block in the controller's block-ordered arrays (zb, zunc)."""
    return [int(v) for v in np.cumsum([0] + [b.nz for b in data.blocks[:-1]])]


def signature(head: str, args: list[str], width: int = 96) -> list[str]:
    """``head(args...)`` over as many lines as it needs, the arguments aligned after the
    parenthesis, each line within ``width`` columns."""
    lines, cur = [], head + "("
    for i, a in enumerate(args):
        piece = a + ("," if i + 1 < len(args) else ")")
        if cur.endswith("(") or len(cur) + 1 + len(piece) <= width:
            cur += ("" if cur.endswith("(") else " ") + piece
        else:
            lines.append(cur)
            cur = " " * (len(head) + 1) + piece
    return lines + [cur]


class BoxSource:
    """The parts of ``NAME.c`` both storage routes share; a route fills in
    :meth:`block_data` (the block's constant arrays), :meth:`block_entry` (its fields of the
    solver's block table) and :meth:`law_functions`."""

    optimize = ""  # the route's value of ``optimize``

    def __init__(self, cfg: Config, data: LawData, prec: Precision):
        self.cfg, self.data, self.prec, self.s = cfg, data, prec, data.spec
        self.p, self.P, self.c = self.s.name, self.s.name.upper(), cfg.name
        self.itype = index_type(data.n_param)

    def block_data(self, k: int, b: Block) -> list[str]:
        """The block's constant arrays (route-specific)."""
        raise NotImplementedError

    def block_entry(self, k: int, b: Block) -> tuple[int, int, int, str, str]:
        """The block's fields .nx, .ny, .packed, the gradient's flags (``.has_f4 = ...``) and
        .grad (route-specific)."""
        raise NotImplementedError

    def law_functions(self) -> list[str]:
        """The functions templates/controller.c declares (route-specific)."""
        raise NotImplementedError

    def hessian_ref(self, k: int) -> str:
        """The block's .H: its Hessian's array, or 0 where the route stores none."""
        return "0"

    def config_lines(self) -> list[str]:
        """The CTL_ configuration of templates/controller.c for this controller."""
        s, lit, prec = self.s, self.prec.literal, self.prec
        return [
            "/* The configuration of templates/controller.c for this controller. */",
            f"#define CTL_LAW_QP {int(s.law in (Law.QP, Law.PWA))}",
            f"#define CTL_LAW_PWA {int(s.law is Law.PWA)}"
            + (f' /* NAME_solve: {self.p}_pwa_plan ({self.p}_pwa.h), else the QP */'
               if s.law is Law.PWA else ""),
            *([f'#include "{self.p}_pwa.h"'] if s.law is Law.PWA else []),
            f"#define CTL_FABS {prec.fabs}",
            f"#define CTL_ZERO {lit(0.0)}",
            f"#define CTL_ONE {lit(1.0)}",
            f"#define CTL_TOL {lit(prec.tol)} /* bounds met to TOL * (1 + |bound|) */",
            f"#define CTL_INF {'HUGE_VAL' if prec.name == 'double' else 'HUGE_VALF'}",
            f"#define CTL_GUARD {lit(s.input_guard)}",
            f"#define CTL_SPEED {int(self.optimize == 'speed')} /* optimize = \"{self.optimize}\" */",
        ]

    def source(self) -> str:
        """The text of ``NAME.c``."""
        s, p, P, c = self.s, self.p, self.P, self.c
        config = self.config_lines()
        template = (TEMPLATES / "controller.c").read_text()
        names = template_names(template, "ctl", macros_defined("\n".join(config)))
        parts = [
            *controller_preamble(self.cfg, banner(self.cfg, p), p, config),
            f"static const mpcgen_real {p}_uref_clipped[{P}_NU] = "
            f"{vector(self.prec, np.clip(s.u_ref, s.u_min, s.u_max))};",
        ]
        for k, b in enumerate(self.data.blocks):
            parts += self.block_data(k, b)
        parts += ["", f"static const {c}_block {p}_blocks[{P}_NBLOCKS] = {{"]
        for k, b in enumerate(self.data.blocks):
            nx, ny, packed, flags, grad = self.block_entry(k, b)
            parts.append(
                f"    {{ .N = {s.N}, .nu = {len(b.umap)}, .nx = {nx}, .ny = {ny}, .nz = {b.nz}, "
                f".packed = {packed}, {flags},\n"
                f"      .map = {p}_b{k}_map, .grad = {grad}, .M = {p}_b{k}_M, "
                f".H = {self.hessian_ref(k)} }},")
        parts += [
            "};",
            f"static const int {p}_block_offset[{P}_NBLOCKS] = {int_vector(block_offsets(self.data))};",
            "/* The controller as the shared solver sees it. */",
            f"static const {c}_controller {p}_problem = {{",
            f"    .nblocks = {P}_NBLOCKS, .nu = {P}_NU, .nx = {P}_NX, .ny = {P}_NY,",
            f"    .blocks = {p}_blocks, .offset = {p}_block_offset",
            "};",
            "",
            "/*", *comment(
                f"templates/controller.c follows verbatim. Its names ctl_X and CTL_X are this "
                f"controller's {p}_X and {P}_X (of {p}.h, the data above and the functions "
                "below):"), " */",
            *define_block(names, "ctl", p),
            "",
            template.rstrip("\n"),
            "",
            f"/* The functions templates/controller.c declares, for controller \"{p}\". */",
            *self.law_functions(),
            "",
        ]
        return "\n".join(parts)

    def block_head(self, k: int, b: Block, maps: list[int], what: str) -> list[str]:
        """The block's opening comment and its index maps."""
        names = ", ".join(self.s.labels["inputs"][a] for a in b.umap)
        nm = f"{self.p}_b{k}"
        out = ["", f"/* Block {k}: inputs {names}; {b.nz} variables. */", f"/* {what} */",
               f"static const int {nm}_map[{len(maps)}] = {int_vector(maps)};"]
        if self.optimize == "speed":  # the parameters its gain reads
            out.append(f"static const {self.itype} {nm}_pmap[{len(b.pmap)}] = {int_vector(b.pmap)};")
        return out

    def block_tail(self, k: int, b: Block, packed: bool) -> list[str]:
        """The block's inverse Hessian."""
        prec, nm, real = self.prec, f"{self.p}_b{k}", "static const mpcgen_real"
        if packed:
            hess = ["/* inverse Hessian M, its lower triangle packed by rows */",
                    f"{real} {nm}_M[{b.nz * (b.nz + 1) // 2}] = {vector(prec, b.M[np.tril_indices(b.nz)])};"]
        else:
            hess = ["/* inverse Hessian M, full and row-major */",
                    f"{real} {nm}_M[{b.M.size}] = {vector(prec, b.M)};"]
        return hess


class SpeedRoute(BoxSource):
    """``optimize = "speed"``: per block the gain G and the full M; a gain product per block
    shape with compile-time sizes, and a straight-line explicit first move."""

    optimize = "speed"

    def block_data(self, k: int, b: Block) -> list[str]:
        """The block's maps, gain G (column-major), constant g0 if any and M."""
        nm, real = f"{self.p}_b{k}", "static const mpcgen_real"
        out = self.block_head(k, b, list(b.umap), "the inputs of the block")
        out += [f"/* zunc = G p[pmap] + g0, G column-major ({b.nz} x {len(b.pmap)}) */",
                f"{real} {nm}_G[{b.G.size}] = {vector(self.prec, b.G.T)};"]
        if np.any(b.g0 != 0):
            out.append(f"{real} {nm}_g0[{b.g0.size}] = {vector(self.prec, b.g0)};")
        out += self.block_tail(k, b, packed=False)
        return out + ["/* Hessian H = inv(M), full and row-major: the complement form of sets "
                      "with few free moves */", f"{real} {nm}_H[{b.H.size}] = {vector(self.prec, b.H)};"]

    def hessian_ref(self, k: int) -> str:
        """The block's Hessian array."""
        return f"{self.p}_b{k}_H"

    def block_entry(self, k: int, b: Block) -> tuple[int, int, int, str, str]:
        """No gradient data, M full."""
        return 0, 0, 0, ".has_f4 = 0, .has_d = 0, .has_wn = 0, .has_model = 0", "0"

    def param_ref(self, j: int) -> str:
        """The C expression of parameter j of p = [x; w; ud]."""
        s = self.s
        nw = s.N * s.ny
        if j < s.nx:
            return f"x[{j}]"
        return f"w[{j - s.nx}]" if j < s.nx + nw else f"ud[{j - s.nx - nw}]"

    def gain_function(self, nz: int, npar: int) -> list[str]:
        """zunc = G p[pmap] (+ g0) of a block of shape nz x npar, G column-major: a loop over
        the parameters with the plan in nz accumulators (compile-time sizes, so the compiler
        can keep them in registers and pair them in vector instructions)."""
        head = [f"/* zunc = G p[pmap] + g0 of a {nz} x {npar} block (G column-major; g0 may be 0). */",
                *signature(f"static void {self.p}_gain_{nz}x{npar}",
                           ["const mpcgen_real *G", f"const {self.itype} *pmap", "const mpcgen_real *g0",
                            "const mpcgen_real *p", "mpcgen_real *z"]), "{"]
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

    def law_functions(self) -> list[str]:
        """The explicit first move (straight-line: the terms each input reads, in the order
        of the QP's gain product), the gain products by block shape, and the plans of all
        blocks (``ctl_gains``)."""
        p, data = self.p, self.data
        out = ["/* The explicit first move u = K p + k0 with p = [x; w; ud], block by block: the",
               " * same sums, term by term, as the first move of the QP's unconstrained plan. */",
               *signature(f"static void {p}_first_move", ["const mpcgen_real *x", "const mpcgen_real *w",
                                                          "const mpcgen_real *ud", "mpcgen_real *u"]),
               "{", "    mpcgen_real acc;"]
        for k, b in enumerate(data.blocks):
            nm, has_g0 = f"{p}_b{k}", bool(np.any(b.g0 != 0))  # as the gains pass g0
            for a in range(len(b.umap)):
                out.append(f"    acc = {nm}_g0[{a}];" if has_g0 else "    acc = CTL_ZERO;")
                for jj, j in enumerate(b.pmap):  # row a of the column-major G
                    out.append(f"    acc += {nm}_G[{jj * b.nz + a}] * {self.param_ref(j)};")
                out.append(f"    u[{b.umap[a]}] = acc;")
        out.append("}")
        for nz, npar in sorted({(b.nz, len(b.pmap)) for b in data.blocks}):
            out += [""] + self.gain_function(nz, npar)
        out += ["", f"/* The unconstrained plans of all blocks into z (block by block, {p}_block_offset). */",
                f"static void {p}_gains(const mpcgen_real *p, mpcgen_real *z)", "{"]
        for k, (b, off) in enumerate(zip(data.blocks, block_offsets(data))):
            nm = f"{p}_b{k}"
            g0 = f"{nm}_g0" if np.any(b.g0 != 0) else "0"
            out.append(f"    {p}_gain_{b.nz}x{len(b.pmap)}({nm}_G, {nm}_pmap, {g0}, p, z + {off});")
        return out + ["}"]


class SizeRoute(BoxSource):
    """``optimize = "size"``: per block the Toeplitz gradient data and M's packed lower
    triangle (the solver forms the unconstrained plan, and from it the explicit first move)."""

    optimize = "size"

    def block_data(self, k: int, b: Block) -> list[str]:
        """The block's maps, gradient data and packed M."""
        nm, real, prec = f"{self.p}_b{k}", "static const mpcgen_real", self.prec
        out = self.block_head(k, b, list(b.umap) + list(b.xmap) + list(b.ymap),
                              "inputs of the block, then the states and outputs its gradient reads")
        model = self.block_model(b)
        if model is not None:
            grad = [model[0].ravel(), model[1].ravel(), b.T.ravel(), b.R2.ravel()]
            names = ["the model A (row-major) and C in place of F1", "T (Toeplitz)", "R2"]
        else:
            grad = [b.F1.ravel(), b.T.ravel(), b.R2.ravel()]
            names = ["F1 (row-major)", "T (Toeplitz)", "R2"]
        for g, what in ((b.F4, "F4"), (b.Dt, "Dt"), (b.WN, "WN (row-major)")):
            if np.any(g != 0):
                grad.append(g.ravel())
                names.append(what)
        out += [f"/* the gradient: {', '.join(names)} */",
                f"{real} {nm}_grad[{sum(g.size for g in grad)}] = {vector(prec, np.concatenate(grad))};"]
        return out + self.block_tail(k, b, packed=True)

    def block_entry(self, k: int, b: Block) -> tuple[int, int, int, str, str]:
        """The gradient's sizes, flags and data, M packed."""
        # every field given (the table then also compiles as C++ under -Wextra)
        flags = ", ".join(f".{flag} = {int(bool(np.any(g != 0)))}"
                          for flag, g in (("has_f4", b.F4), ("has_d", b.Dt), ("has_wn", b.WN)))
        flags += f", .has_model = {int(self.block_model(b) is not None)}"
        return len(b.xmap), len(b.ymap), 1, flags, f"{self.p}_b{k}_grad"

    def block_model(self, b: Block) -> tuple[np.ndarray, np.ndarray] | None:
        """The block's model (A, C restricted to the states and the output its gradient reads)
        when the solver can form F1 x from it (cfg_gradient_model): one input, one output, no
        feedthrough or terminal term, 2 nx <= nz (its state scratch), fewer numbers than F1,
        and F1 = -sum_(i>=m) T[i-m] C A^(i+1) to 1e-12 of F1 (else None: F1 is stored)."""
        nx, nz, N = len(b.xmap), b.nz, b.T.shape[0]
        if (len(b.umap) != 1 or len(b.ymap) != 1 or np.any(b.Dt != 0) or np.any(b.WN != 0)
                or 2 * nx > nz or nx * nx + nx >= b.F1.size):
            return None
        A, C = self.data.model.A, self.data.model.C
        xm, ym = list(b.xmap), list(b.ymap)
        Ab, Cb = A[np.ix_(xm, xm)], C[np.ix_(ym, xm)]
        F1 = np.zeros_like(b.F1)
        Pk, Afull = mul(Cb, Ab), A.copy()
        for i in range(N):  # C A^(i+1), from the block's model and from the whole one
            Pf = mul(C, Afull)[np.ix_(ym, xm)]
            if not np.allclose(Pk, Pf, rtol=0, atol=1e-13 * (1 + np.abs(Pf).max())):
                return None  # states outside the block reach its output
            F1[: i + 1] -= np.outer(b.T[i::-1, 0, 0], Pk[0])  # rows m <= i: T[i - m]
            Pk, Afull = mul(Pk, Ab), mul(A, Afull)
        if not np.abs(F1 - b.F1).max() <= 1e-12 * np.abs(b.F1).max():
            return None
        return Ab, Cb


    def law_functions(self) -> list[str]:
        """The explicit first move: each block's unconstrained plan formed by the solver from
        its gradient data and M (cfg_block_unconstrained, as the QP forms it), its first moves
        kept. No gain rows stored: fewer bytes, at the instructions of the plan."""
        p, P, c = self.p, self.P, self.c
        return ["/* The explicit first move: the first moves of the blocks' unconstrained plans. */",
                *signature(f"static void {p}_first_move", ["const mpcgen_real *x", "const mpcgen_real *w",
                                                           "const mpcgen_real *ud", "mpcgen_real *u"]),
                "{", f"    mpcgen_real p[{P}_NP], zunc[{P}_NZ], tmp[{P}_NZB];",
                f"    {p}_copy(x, w, ud, p);",
                f"    {c}_first_moves(&{p}_problem, p, zunc, tmp, u);", "}"]


ROUTES = {r.optimize: r for r in (SpeedRoute, SizeRoute)}


def render_source(cfg: Config, data: LawData, prec: Precision) -> str:
    """``NAME.c`` of a box-constrained controller, by the generator of its route."""
    return ROUTES[data.spec.optimize](cfg, data, prec).source()
