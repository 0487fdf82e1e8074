"""The worst-case cost of the explicit law (law "pwa", :mod:`mpcgen.pwa`), known rather than
sampled.

``NAME_solve`` of a pwa controller walks one root-to-leaf path of the point-location tree (one
dot product per node), checks the leaf's critical regions (one dot product per variable of
each, early exit on the first row that fails) and fills the plan. Its control flow is fixed by
the leaf and the region that holds, so the cost of every path is that of one parameter on it:
a *witness per (leaf, region)*, the Chebyshev centre of the leaf's cell intersected with the
region (linear programs over the scaled region). Running every witness through the compiled
``NAME_solve`` under callgrind gives the instructions of every path. Where each leaf holds a
single region (the altitude loop) that is the exact worst case over the region, but for the
few data-dependent branches of the plan's fill (an active variable's side, a clip within the
tolerance). Where a leaf holds several, a parameter whose earlier candidates fail only at their
last row costs more than the witness; the static count (dot products, :func:`static_count`)
bounds every path.
"""

from __future__ import annotations

import shutil
import subprocess
import tempfile
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mpcgen.bench.drivers import Driver
from mpcgen.bench.measure import run_callgrind
from mpcgen.codegen import generate
from mpcgen.partition.certificate import block_problems
from mpcgen.pwa import PwaError, chebyshev_centre, explicit_law

WITNESS_RADIUS = 1e-9  # smallest Chebyshev radius (scaled region) of a path kept as a witness


@dataclass
class PwaCost:
    """The explicit law's size and worst-case cost, as ``check --certify`` reports it."""

    regions: int
    nodes: int
    depth: int
    max_leaf: int  # most regions checked at one leaf
    dots: int  # static worst case: dot products of NZ + 1 terms (tree + leaf rows), + NZ of NG
    witnesses: int  # paths with a witness (each leaf's regions)
    instructions: int | None  # max over the witnesses of NAME_solve's instructions (callgrind)
    exact: bool  # every leaf holds one region: the witnesses cover every path
    why: str = ""  # why no instruction count


def static_count(ex) -> int:
    """The most dot products of ``NZ + 1`` terms any evaluation takes: the longest path's nodes
    plus every row of its leaf's regions (the ``NZ`` products of ``NG`` terms forming zunc come
    on top)."""
    nz = ex.G.shape[0]
    return max(d + nz * len(ex.leaves[leaf]) for leaf, d, _ in _paths(ex))


def _paths(ex):
    """Per leaf: (leaf index, nodes on its path, the path's halfspaces over [zunc; 1] <= 0)."""
    if not ex.nodes:
        return [(0, 0, [])]
    out, todo = [], [(0, 0, [])]
    while todo:
        i, d, cell = todo.pop()
        h, left, right = ex.nodes[i]
        for child, row in ((left, h), (right, -h)):
            path = cell + [row]
            if child < 0:
                out.append((-child - 1, d + 1, path))
            else:
                todo.append((child, d + 1, path))
    return sorted(out, key=lambda t: t[0])


def witnesses(ex, data, region) -> list[tuple[int, int, tuple]]:
    """A parameter ``(x, w, ud)`` per (leaf, region of the leaf) whose cell meets it over the
    controller's region: ``(leaf, region index, parameter)``."""
    probs, d, to_param = block_problems(data, region)
    Zaff = probs[0].Zaff
    n = Zaff.shape[0]

    def to_u(h):
        r = h[:n] @ Zaff
        r[d] += h[n]
        return r

    out = []
    for leaf, _, cell in _paths(ex):
        cu = [to_u(h) for h in cell]
        for k in ex.leaves[leaf]:
            rows = np.vstack(cu + [to_u(h) for h in ex.regions[k].rows]) if cu or len(
                ex.regions[k].rows) else np.zeros((0, d + 1))
            rad, ctr = chebyshev_centre(rows, d) if d else (1.0, np.zeros(0))
            if rad > WITNESS_RADIUS:
                out.append((leaf, k, to_param(ctr)))
    return out


_DRIVER = """/* Every witness of the explicit law through {p}_solve, once each (callgrind counts). */
#include "{p}.h"

static const double {p}_witness[{k}][{P}_NP] = {{
{rows}
}};

int main(void)
{{
    static {p}_workspace ws;
    mpcgen_real x[{P}_NX], w[{P}_N * {P}_NY], ud[{P}_NU], u[{P}_NU];
    int k, i, bad = 0;
    {p}_init(&ws);
    for (k = 0; k < {k}; ++k) {{
        for (i = 0; i < {P}_NX; ++i) x[i] = (mpcgen_real){p}_witness[k][i];
        for (i = 0; i < {P}_N * {P}_NY; ++i) w[i] = (mpcgen_real){p}_witness[k][{P}_NX + i];
        for (i = 0; i < {P}_NU; ++i) ud[i] = (mpcgen_real){p}_witness[k][{P}_NP - {P}_NU + i];
        bad += {p}_solve(&ws, x, w, ud, u) > 1; /* not the explicit law */
    }}
    return bad;
}}
"""


def witness_instructions(cfg, name: str, params, workdir: Path | None = None) -> np.ndarray:
    """Instructions of ``NAME_solve`` on each parameter of ``params`` (callgrind, one dump per
    call; the generated sources compiled with ``cc -O2``); a :class:`RuntimeError` when a
    witness does not run the explicit law or a tool is missing."""
    if not shutil.which("valgrind"):
        raise RuntimeError("valgrind not found")
    with tempfile.TemporaryDirectory(dir=workdir) as tmp:
        src = Path(tmp)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            files = generate(cfg, src / "gen")
        rows = ",\n".join("    {" + ", ".join(f"{v:.17g}" for v in np.concatenate(
            [np.ravel(a) for a in prm])) + "}" for prm in params)
        (src / "witness.c").write_text(_DRIVER.format(p=name, P=name.upper(), k=len(params),
                                                      rows=rows))
        exe = src / "witness"
        cs = [str(src / "gen" / f) for f in sorted(files) if f.endswith(".c")]
        subprocess.run(["cc", "-O2", "-std=c99", "-I", str(src / "gen"), "-o", str(exe),
                        str(src / "witness.c"), *cs, "-lm"], check=True, capture_output=True)
        if subprocess.run([str(exe)]).returncode != 0:
            raise RuntimeError("a witness fell back to the QP (the tree and the C disagree)")
        drv = Driver("pwa", name, exe, src, src, 0, f"{name}_solve")
        return run_callgrind(drv, len(params), src)


def pwa_cost(cfg, spec, data, region, count: bool = True, certificate=None) -> PwaCost:
    """The explicit law of ``spec`` over ``region`` (from the cold start's ``certificate``
    when given): its size, static count and (``count``) the instructions of every witness
    through the compiled ``NAME_solve``."""
    try:
        ex = explicit_law(data, region, certificate=certificate)
    except PwaError as e:
        return PwaCost(0, 0, 0, 0, 0, 0, None, False, why=str(e))
    wit = witnesses(ex, data, region)
    cost = PwaCost(len(ex.regions), len(ex.nodes), ex.depth, max(len(lf) for lf in ex.leaves),
                   static_count(ex), len(wit), None, all(len(lf) <= 1 for lf in ex.leaves))
    if count:
        try:
            cost.instructions = int(witness_instructions(cfg, spec.name, [p for _, _, p in wit]).max())
        except (RuntimeError, OSError, subprocess.CalledProcessError) as e:
            cost.why = str(e)
    return cost


def format_pwa_cost(name: str, c: PwaCost) -> list[str]:
    """``check --certify``'s lines for one pwa controller."""
    head = (f"  {name:<10} explicit law (law \"pwa\"): {c.regions} regions, tree of {c.nodes} nodes "
            f"(depth {c.depth}, up to {c.max_leaf} regions per leaf); worst path {c.dots} dot "
            "products")
    if not c.regions:
        return [f"  {name:<10} explicit law (law \"pwa\") not built: {c.why}"]
    if c.instructions is None:
        return [head, f"             instructions not counted: {c.why}"]
    scope = ("every path (one region per leaf)" if c.exact else
             "each (leaf, region) once; the dot products bound the rest")
    return [head, f"             {name}_solve worst over {c.witnesses} witnesses, {scope}: "
                  f"{c.instructions} instructions (callgrind, cc -O2)"]
