"""Render the explicit MPC of one controller (law "pwa", :mod:`mpcgen.pwa`): ``NAME_pwa.h``
and ``NAME_pwa.c``, its critical regions and point-location tree as static data, then
``templates/pwa.c`` verbatim. The files stand on their own (they include no other generated
header), so the law can sit beside the controller's QP as its fast path: where
``NAME_pwa`` returns ``NAME_PWA_OUTSIDE`` the parameter is in no critical region that was
computed (outside the region of ``[controllers.NAME.region]``), and the caller solves the QP."""

from __future__ import annotations

import numpy as np

from mpcgen.codegen.text import REAL_TYPE, banner, comment, int_vector, vector
from mpcgen.config.readers import ConfigError
from mpcgen.config.region import region_of_spec
from mpcgen.precision import PRECISION
from mpcgen.pwa import PwaError, explicit_law
from mpcgen.template_names import TEMPLATES, define_block, template_names

TOL = {"double": 1e-9, "float": 1e-4}  # a halfspace holds when row . zu <= TOL (unit rows)


def _sizes(spec, ex) -> dict[str, int]:
    return {"NX": spec.nx, "NW": spec.N * spec.ny, "NUD": spec.nu, "NU": len(ex.umap),
            "NZ": ex.G.shape[0], "NG": ex.G.shape[1]}


def pwa_files(cfg, data, precision: str) -> dict[str, str]:
    """The explicit MPC files of controller ``data`` (law "pwa") over its region; a
    :class:`~mpcgen.config.ConfigError` naming ``controllers.NAME.law`` where it does not apply
    (more than :data:`mpcgen.pwa.MAX_REGIONS` critical regions, or not a single block)."""
    spec = data.spec
    try:
        ex = explicit_law(data, region_of_spec(spec))
    except PwaError as e:
        raise ConfigError(f"controllers.{spec.name}.law", "pwa", f'"qp": {e}') from None
    return render_pwa(spec, ex, precision, banner(cfg, spec.name))


def _sum(v: str, n: int) -> list[str]:
    """``return a[0] * v[0] + ... + a[n-1] * v[n-1];`` over lines of four terms."""
    terms = [f"a[{i}] * {v}[{i}]" for i in range(n)]
    lines = [" + ".join(terms[i:i + 4]) for i in range(0, n, 4)]
    return ["    return " + lines[0] + ("" if len(lines) > 1 else ";")] + [
        "        + " + ln + (";" if k == len(lines) - 2 else "") for k, ln in enumerate(lines[1:])]


def render_pwa(spec, ex, precision: str = "double", banner: str = "") -> dict[str, str]:
    """The two files of ``ex`` (:class:`mpcgen.pwa.Explicit`) for controller ``spec``."""
    prec = PRECISION[precision]
    p, P = spec.name, spec.name.upper()
    sz = _sizes(spec, ex)
    nz = sz["NZ"]
    nodes = ex.nodes or [(np.zeros(nz + 1), -1, -1)]  # one region: a node whose sides agree
    aff = np.vstack([r.aff for r in ex.regions])
    tol = TOL[precision]
    lo = np.concatenate([r.lo for r in ex.regions])
    hi = np.concatenate([r.hi for r in ex.regions])
    lo, hi = lo - tol * (1 + np.abs(lo)), np.minimum(hi + tol * (1 + np.abs(hi)), 1e300)
    lfirst = np.concatenate([[0], np.cumsum([len(lf) for lf in ex.leaves])])
    depth = max(ex.depth, 1)
    head = [
        f"/* {banner} */",
        f"#ifndef {P}_PWA_H", f"#define {P}_PWA_H", "",
        "/*", *comment(
            f'{p}_pwa: the explicit MPC of controller "{p}" (law "pwa"): the first move of its '
            f"box-constrained QP's optimum, as a piecewise-affine law over {len(ex.regions)} "
            f"critical regions, located by a binary tree of {len(ex.nodes)} nodes (depth "
            f"{ex.depth}, at most {max(len(lf) for lf in ex.leaves)} regions checked at a leaf).",
            f"Arguments as {p}_qp's: x ({sz['NX']} states), w ({sz['NW']} references, w[i*NY + j]), "
            f"ud ({sz['NUD']} desired inputs); u receives {sz['NU']} inputs. Statuses: "
            f"{P}_PWA_SOLVED (no bound active), {P}_PWA_SOLVED_ACTIVE, {P}_PWA_OUTSIDE (no "
            f"critical region holds the parameter: outside the region the law was computed "
            f"over; u is untouched, solve the QP), {P}_PWA_BAD_INPUT (a NaN or infinite input)."),
        " */", "", REAL_TYPE.format(real=prec.real, is_double=int(prec.name == "double")), "",
        f"#define {P}_PWA_SOLVED 0", f"#define {P}_PWA_SOLVED_ACTIVE 1", f"#define {P}_PWA_OUTSIDE 4",
        f"#define {P}_PWA_BAD_INPUT (-1)", "",
        "#ifdef __cplusplus", 'extern "C" {', "#endif", "",
        f"int {p}_pwa(const mpcgen_real *x, const mpcgen_real *w, const mpcgen_real *ud, mpcgen_real *u);",
        "", "/*", *comment(
            f"The whole plan of the same law: z receives {nz} moves (move i of input j at "
            f"z[i*{sz['NU']} + j]), active the active set by block (+1 upper, -1 lower, 0 free), "
            f"both untouched unless the status is {P}_PWA_SOLVED or {P}_PWA_SOLVED_ACTIVE. "
            f"{p}_solve calls it (law \"pwa\") while the config's input bounds are in force."),
        " */",
        f"int {p}_pwa_plan(const mpcgen_real *x, const mpcgen_real *w, const mpcgen_real *ud, mpcgen_real *z,",
        f"{' ' * (len(p) + 14)}signed char *active);",
        "", "#ifdef __cplusplus", "}", "#endif", "", f"#endif /* {P}_PWA_H */", ""]
    body = (TEMPLATES / "pwa.c").read_text()
    defined = [f"CTL_PWA_{k}" for k in ("NX", "NW", "NUD", "NU", "NZ", "NG")]
    names = template_names(body, "ctl", defined)

    def reals(a):
        return vector(prec, np.ravel(a))

    src = [
        f"/* {banner} */", f'#include "{p}_pwa.h"', "",
        *[f"#define CTL_PWA_{k} {v}" for k, v in sz.items()],
        "",
        "/* The unconstrained optimum zunc = G p[pmap] + g0 (p = [x; w; ud]). */",
        f"static const int {p}_pwa_pmap[{sz['NG']}] = {int_vector(ex.pmap)};",
        f"static const mpcgen_real {p}_pwa_G[{nz * sz['NG']}] = {reals(ex.G)};",
        f"static const mpcgen_real {p}_pwa_g0[{nz}] = {reals(ex.g0)};",
        f"static const int {p}_pwa_umap[{sz['NU']}] = {int_vector(ex.umap)};", "",
        f"/* The tree: {len(nodes)} hyperplanes over [zunc; 1], and each side's child (< 0: leaf "
        f"-child - 1); depth {depth}. */",
        f"static const mpcgen_real {p}_pwa_plane[{len(nodes) * (nz + 1)}] = "
        f"{reals(np.array([nd[0] for nd in nodes]))};",
        f"static const int {p}_pwa_child[{2 * len(nodes)}] = "
        f"{int_vector([c for nd in nodes for c in nd[1:]])};",
        f"static const int {p}_pwa_leaf_first[{len(lfirst)}] = {int_vector(lfirst)};",
        f"static const int {p}_pwa_leaf_region[{max(int(lfirst[-1]), 1)}] = "
        f"{int_vector([k for lf in ex.leaves for k in lf] or [0])};", "",
        f"/* The {len(ex.regions)} critical regions: per variable a row over [zunc; 1] and its range "
        "lo <= row . [zunc; 1] <= hi (widened by the tolerance), whether a bound is active, and "
        "the first move's law. */",
        f"static const mpcgen_real {p}_pwa_row[{aff.size}] = {reals(aff)};",
        f"static const mpcgen_real {p}_pwa_lo[{lo.size}] = {reals(lo)};",
        f"static const mpcgen_real {p}_pwa_hi[{hi.size}] = {reals(hi)};",
        f"static const int {p}_pwa_bounds_active[{len(ex.regions)}] = "
        f"{int_vector([int(any(r.active)) for r in ex.regions])};",
        f"static const signed char {p}_pwa_active[{len(ex.regions) * nz}] = "
        f"{int_vector([a for r in ex.regions for a in r.active])};",
        "/* The bounds of the plan's variables (the config's), by block. */",
        f"static const mpcgen_real {p}_pwa_lb[{nz}] = {reals(ex.lb)};",
        f"static const mpcgen_real {p}_pwa_ub[{nz}] = {reals(ex.ub)};", "",
        "/* The dot products, straight-line (the loops' fixed lengths, unrolled). */",
        f"static mpcgen_real {p}_pwa_dot(const mpcgen_real *a, const mpcgen_real *zu)", "{",
        *_sum("zu", nz + 1), "}", "",
        f"static mpcgen_real {p}_pwa_dot_p(const mpcgen_real *a, const mpcgen_real *pg)", "{",
        *_sum("pg", sz["NG"]), "}", "",
        "/* templates/pwa.c follows verbatim; its names as this controller's: */",
        *define_block(names, "ctl", p), "", body]
    return {f"{p}_pwa.h": "\n".join(head), f"{p}_pwa.c": "\n".join(src)}
