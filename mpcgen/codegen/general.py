"""Render the C of a controller with more than input bounds (the general-inequality QP).

A controller with output bounds, rate bounds, a rate weight or ``[[constraint]]`` tables gets
``NAME.h`` from ``templates/controller_general.h`` and ``NAME.c``: its data (the dense gain
K of the unconstrained plan over [x; w; ud; u_prev], or over [x; ud; u_prev] with the
reference's share by the tracking pass of :mod:`mpcgen.tracking`, the rows G and W = G M of
:class:`mpcgen.condense.ConstraintRows`, the rows' sides and their state shares E) followed
by ``templates/controller_general.c``. The config's shared solver gets
``templates/solver_general.h`` and ``solver_general.c`` appended. Whatever ``optimize`` says,
these controllers use this one dense form.
"""

from __future__ import annotations

import math
import string

import numpy as np

from mpcgen.codegen.header import about, cascade_text, controller_preamble
from mpcgen.codegen.text import comment, real_type
from mpcgen.exact import mul
from mpcgen.laws import LawData
from mpcgen.template_names import define_block, macros_defined, template_names
from mpcgen.tracking import tracking_pass

# Smallest Schur complement of a row against the active rows, relative to its diagonal of
# S = G M G', below which the row counts as dependent on them. Larger than the box path's
# pivot tolerance: S is formed from the rounded W = G M, and the rate, input and output rows
# of one move are often exactly dependent.
GENERAL_PIVOT_TOL = {"double": 1e-10, "float": 1e-4}


def general_pivot_tol(prec) -> str:
    """The general path's line of the solver's configuration (CFG_GPIVOT_TOL)."""
    return f"#define CFG_GPIVOT_TOL {prec.literal(GENERAL_PIVOT_TOL[prec.name])} /* general rows */"


def _literal(prec, v: float) -> str:
    if math.isinf(v):
        huge = "HUGE_VAL" if prec.name == "double" else "HUGE_VALF"
        return huge if v > 0 else "-" + huge
    return prec.literal(v)


def _vec(prec, values, per_line: int = 6) -> str:
    vals = [_literal(prec, v) for v in np.ravel(values).tolist()]  # Python floats: 10x faster
    lines = [", ".join(vals[i:i + per_line]) for i in range(0, len(vals), per_line)]
    return "{\n" + ",\n".join("    " + ln for ln in lines) + "\n}"


def rollout_pays(data: LawData) -> bool:
    """Whether the solver's scan evaluates the rows of predicted states from a rollout of the
    model (N nx (nx + nu) + m nx products per scan) rather than over their spans of G (the
    spans' total length, O(N²)): when the spans take more than twice the rollout's products
    (its short loops over nx cost more per product than the spans' dot products in four
    partial sums)."""
    s, rows = data.spec, data.rows
    state_rows = rows.step >= 0
    if not np.any(state_rows) or data.qp.T is not None:  # blocked moves: no per-step rollout
        return False
    Gm = rows.G[:, :data.nz]
    spans = sum(int(nz[-1] - nz[0] + 1) for nz in (np.flatnonzero(Gm[r]) for r in
                                                  np.flatnonzero(state_rows)) if nz.size)
    return spans > 2 * (s.N * s.nx * (s.nx + s.nu) + rows.m * s.nx)


def _packed(M: np.ndarray) -> tuple[list[int], np.ndarray]:
    """Each row's span of nonzero entries, and per row its first and one past its last
    nonzero column and its offset in the packed array. A span whose values already stand,
    bit for bit, as a run of the packed array is not stored again: the row points at that run
    (the rows of one output at successive steps are runs of the last step's row, a Toeplitz
    form: c'A^d B at lag d). Rows go in by decreasing length, so the longest come first."""
    spans = []
    for r in range(M.shape[0]):
        nzr = np.flatnonzero(M[r])
        spans.append((int(nzr[0]), int(nzr[-1]) + 1) if nzr.size else (0, 0))
    offset = [0] * M.shape[0]
    pool, pool_bytes = [], b""
    for r in sorted(range(M.shape[0]), key=lambda r: (spans[r][0] - spans[r][1], r)):
        c0, c1 = spans[r]
        v = np.ascontiguousarray(M[r, c0:c1], dtype=np.float64)
        key, at = v.tobytes(), -1
        start = pool_bytes.find(key) if v.size else 0
        while start >= 0:  # a run starts on a value's boundary
            if start % 8 == 0:
                at = start // 8
                break
            start = pool_bytes.find(key, start + 1)
        if at < 0:
            at = sum(len(p) for p in pool)
            pool.append(v)
            pool_bytes += key
        offset[r] = at
    span = [x for r in range(M.shape[0]) for x in (*spans[r], offset[r])]
    return span, (np.concatenate(pool) if any(v.size for v in pool) else np.zeros(1))


def render_general_header(cfg, data: LawData, prec, banner: str, templates) -> str:
    """``NAME.h`` of a general controller."""
    s, rows = data.spec, data.rows
    lab = s.labels
    counts = [int(np.sum(rows.kind == k)) for k in range(5)]
    summary = (f"{counts[0]} input, {counts[1]} rate, {counts[2]} output, "
               f"{counts[3]} constraint-table rows" + (f", {counts[4]} slack signs" if counts[4] else ""))
    protos = []
    if s.du_min is not None:
        protos += ["", "/* Rate bounds: du_min[j] <= u_i[j] - u_{i-1}[j] <= du_max[j] (+-Inf: none). */",
                   f"int {s.name}_set_du_bounds({s.name}_workspace *ws, const mpcgen_real *du_min, "
                   "const mpcgen_real *du_max);"]
    if s.y_min is not None and s.y_soft is None:
        protos += ["", "/* Output bounds: y_min[j] <= y_i[j] <= y_max[j], i = 1..N (+-Inf: none). */",
                   f"int {s.name}_set_y_bounds({s.name}_workspace *ws, const mpcgen_real *y_min, "
                   "const mpcgen_real *y_max);"]
    def init(v, inward=0):
        return "{" + ", ".join(prec.literal(e, inward) for e in v) + "}"

    tmpl = string.Template((templates / "controller_general.h").read_text())
    return tmpl.substitute(
        banner=banner, about=about(cfg, data), P=s.name.upper(), p=s.name, name=s.name,
        cfg=cfg.name, u_min=init(s.u_min, 1), u_max=init(s.u_max, -1), u_ref=init(s.u_ref),
        cascade=cascade_text(cfg, s.name)[0],
        nx=s.nx, nu=s.nu, ny=s.ny, N=s.N, nz=s.N * s.nu, nv=rows.G.shape[1], nm=data.nz,
        nm_what="NZ" if s.move_blocks is None else
        f"{s.n_moves} blocks of steps {list(s.move_blocks)} times NU, each input held over a block",
        nslack=rows.slack_weight.size, nc=rows.m, rows=summary, np=data.n_param,
        Ts=prec.literal(s.Ts), max_iter=s.qp_max_iter, guard=f"{s.input_guard:g}",
        states=", ".join(lab["states"]), inputs=", ".join(lab["inputs"]),
        outputs=", ".join(lab["outputs"]),
        setter_protos="\n".join(protos) + ("\n" if protos else ""),
        real_type=real_type(prec), sp=" " * len(s.name),
        internal_reals=4 * rows.m + 6 * rows.G.shape[1] + rows.G.shape[1] * (rows.G.shape[1] + 1) // 2
        + ((s.N + 1) * s.nx if rollout_pays(data) else 0),
    )


def render_general_source(cfg, data: LawData, prec, banner: str, templates) -> str:
    """``NAME.c`` of a general controller."""
    s, rows = data.spec, data.rows
    lit = prec.literal
    real = "static const mpcgen_real"
    u_safe = np.clip(s.u_ref, s.u_min, s.u_max)
    tp = tracking_pass(data)
    nx, nw = s.nx, s.N * s.ny
    K = np.hstack([data.G, data.G_prev])  # (nz, np + nu) over [x; w; ud; u_prev]
    if tp is not None:  # the reference's columns by the tracking pass
        K = np.hstack([K[:, :nx], K[:, nx + nw:]])
    has_k0 = bool(np.any(data.g0 != 0))
    l1 = rows.slack_linear if rows.slack_linear is not None else np.zeros(0)
    has_l1 = bool(np.any(l1 != 0))
    nm = data.nz
    Gm = rows.G[:, :nm]
    W = mul(Gm, data.M_full[:nm, :nm])  # row r: (M G_r')' over the moves (M block diagonal)
    sl = np.full(rows.m, -1)
    coef = np.zeros(rows.m)
    for r in range(rows.m):
        nzs = np.flatnonzero(rows.G[r, nm:])
        if nzs.size:
            sl[r], coef[r] = nzs[0], rows.G[r, nm + nzs[0]]
    hs = 1.0 / (2.0 * rows.slack_weight) if rows.slack_weight.size else np.zeros(1)
    srr = (np.array([mul(g, v) for g, v in zip(Gm, W)]).reshape(rows.m)
           + np.where(sl >= 0, coef ** 2 * hs[np.maximum(sl, 0)], 0.0))
    rscale = 1.0 / np.sqrt(np.maximum(srr, np.finfo(float).tiny))
    span, Gp = _packed(Gm)
    roll = rollout_pays(data)
    uspan, Up = _packed(rows.U)
    first = {k: int(np.flatnonzero(rows.kind == k)[0]) if np.any(rows.kind == k) else 0
             for k in (1, 2)}
    p, P = s.name, s.name.upper()
    config = [
        "/* The configuration of templates/controller_general.c for this controller. */",
        f"#define CTL_FABS {prec.fabs}",
        f"#define CTL_ZERO {lit(0.0)}",
        f"#define CTL_ONE {lit(1.0)}",
        f"#define CTL_TOL {lit(prec.tol)} /* rows met to TOL * (1 + |side|) */",
        f"#define CTL_INF {'HUGE_VAL' if prec.name == 'double' else 'HUGE_VALF'}",
        f"#define CTL_GUARD {lit(s.input_guard)}",
        f"#define CTL_HAS_DU {int(s.du_min is not None)}",
        f"#define CTL_HAS_Y {int(s.y_min is not None and s.y_soft is None)}",
        f"#define CTL_ROW_DU {first[1]} /* first rate row */",
        f"#define CTL_ROW_Y {first[2]} /* first output row */",
        f"#define CTL_K0(i) {f'{p}_k0[i]' if has_k0 else 'CTL_ZERO'}",
        f"#define CTL_TRACK {int(tp is not None)} /* the reference's share by the tracking pass */",
        f"#define CTL_NT {tp.n if tp is not None else nx}",
        f"#define CTL_NB {s.n_moves} /* free moves per input */",
        "#define CTL_SLACK_UNC(i) " + (f"({p}_slack_unc[i])" if has_l1 else "CTL_ZERO"),
        "#define CTL_MOVE_OF(i) " + ("(i) /* every move free */" if s.move_blocks is None else
                                     f"({p}_move_of[i]) /* the block of step i */"),
        f"#define CTL_XS_REALS {(s.N + 1) * nx if roll else 0} /* predicted states of the scan */",
    ]
    template = (templates / "controller_general.c").read_text()
    names = template_names(template, "ctl", macros_defined("\n".join(config)))
    parts = [
        *controller_preamble(cfg, banner, p, config),
        f"{real} {p}_uref_clipped[{P}_NU] = {_vec(prec, u_safe)};",
        "",
        f"/* unconstrained plan K [x; {'' if tp is not None else 'w; '}ud; u_prev] + k0"
        f"{' + (the tracking pass of w)' if tp is not None else ''}, K column-major "
        f"({data.nz} x {K.shape[1]}) */",
        f"{real} {p}_K[{K.size}] = {_vec(prec, K.T)};",
    ]
    if tp is not None or roll:
        parts += [
            "/* the model x+ = A x + B u (row-major) of the tracking pass and the rows' rollout */",
            f"{real} {p}_ta[{data.model.A.size}] = {_vec(prec, data.model.A)};",
            f"{real} {p}_tb[{data.model.B.size}] = {_vec(prec, data.model.B)};",
        ]
    if tp is not None:
        parts += [
            "/* the tracking pass (mpcgen/tracking.py): per move K_i (NU x NT) and H_i (NU x NU),",
            " * C'Q and C'Q + P S (NX x NY), and the first move's row of K_w */",
            f"{real} {p}_tk[{tp.K.size}] = {_vec(prec, tp.K)};",
            f"{real} {p}_th[{tp.Hinv.size}] = {_vec(prec, tp.Hinv)};",
            f"{real} {p}_tq[{tp.CQ.size}] = {_vec(prec, tp.CQ)};",
            f"{real} {p}_tn[{tp.TN.size}] = {_vec(prec, tp.TN)};",
            f"{real} {p}_kw1[{s.nu * nw}] = {_vec(prec, data.G[:s.nu, nx:nx + nw])};",
        ]
    if has_k0:
        parts.append(f"{real} {p}_k0[{data.nz}] = {_vec(prec, data.g0)};")
    if has_l1:
        parts += ["/* each slack's unconstrained value -l1 / (2 rho) (exact L1 weights l1) */",
                  f"{real} {p}_slack_unc[{l1.size}] = {_vec(prec, -l1 / (2 * rows.slack_weight))};"]
    if s.move_blocks is not None:
        of = [b for b, n in enumerate(s.move_blocks) for _ in range(n)]
        parts += ["/* move blocking: the free move (block) each step of the horizon holds */",
                  f"static const int {p}_move_of[{s.N}] = {{{', '.join(map(str, of))}}};"]
    parts += [
        f"/* the rows G over the moves ({rows.m} x {nm}: each row's span of nonzero entries,",
        " * row after row), W = G M (row-major), the slack and its coefficient of each soft",
        " * row, M's slack diagonal 1 / (2 rho), each row's span and its offset in G */",
        f"{real} {p}_G[{Gp.size}] = {_vec(prec, Gp)};",
        f"{real} {p}_W[{W.size}] = {_vec(prec, W)};",
        f"static const int {p}_slack[{rows.m}] = {{{', '.join(str(int(v)) for v in sl)}}};",
        f"{real} {p}_coef[{rows.m}] = {_vec(prec, coef)};",
        f"{real} {p}_hs[{hs.size}] = {_vec(prec, hs)};",
        f"static const int {p}_span[{3 * rows.m}] = {{{', '.join(map(str, span))}}};",
        "/* the rows' default sides lo0, hi0 (+ E [x; u_prev] at each solve), and the model's",
        " * constant share of each (off: lo0 = the configured bound + off) */",
        f"{real} {p}_lo0[{rows.m}] = {_vec(prec, rows.lo0)};",
        f"{real} {p}_hi0[{rows.m}] = {_vec(prec, rows.hi0)};",
        *([f"{real} {p}_off[{rows.m}] = {_vec(prec, rows.off)};"] if s.y_min is not None else []),
        f"{real} {p}_E[{rows.E.size}] = {_vec(prec, rows.E)};",
        f"static const int {p}_nxt[{rows.m}] = {{{', '.join(str(int(v)) for v in rows.nxt)}}};",
        "/* each row's 1 / sqrt(S_rr), S = G M G' (the scan's violations in M's metric) */",
        f"{real} {p}_rscale[{rows.m}] = {_vec(prec, rscale)};",
        *([
            "/* the rows from the predicted states x_i (from x = 0): G_r z = cx_r x_{xstep[r]}",
            " * + the direct entries U_r z (each row's span of them and its offset in U) */",
            f"static const int {p}_xstep[{rows.m}] = {{{', '.join(str(int(v)) for v in rows.step)}}};",
            f"{real} {p}_cx[{rows.Xc.size}] = {_vec(prec, rows.Xc)};",
            f"{real} {p}_U[{Up.size}] = {_vec(prec, Up)};",
            f"static const int {p}_uspan[{3 * rows.m}] = {{{', '.join(map(str, uspan))}}};",
        ] if roll else []),
        f"static const {cfg.name}_general {p}_rowqp = {{\n"
        f"    .nz = {rows.G.shape[1]}, .nm = {nm}, .m = {rows.m}, .G = {p}_G, .W = {p}_W, .nxt = {p}_nxt,\n"
        f"    .slack = {p}_slack, .coef = {p}_coef, .hs = {p}_hs, .span = {p}_span,\n"
        + (f"    .nx = {nx}, .nu = {s.nu}, .A = {p}_ta, .B = {p}_tb, .xstep = {p}_xstep, .cx = {p}_cx,\n"
           f"    .U = {p}_U, .uspan = {p}_uspan,\n" if roll
           else f"    .nx = 0, .nu = {s.nu}, .A = 0, .B = 0, .xstep = 0, .cx = 0, .U = 0, .uspan = 0,\n")
        + f"    .rscale = {p}_rscale\n}};",
        "",
        "/*", *comment(
            f"templates/controller_general.c follows verbatim. Its names ctl_X and CTL_X are "
            f"this controller's {p}_X and {P}_X (of {p}.h and the data above):"), " */",
        *define_block(names, "ctl", p),
        "",
        template,
    ]
    return "\n".join(parts)
