"""The exact worst-case iterations of the box QP ``NAME_qp`` over a controller's region, cold
and warm-started, and the replay of its witness through the compiled C.

The controller's blocks are grouped by the free parameters they read; each group's region is
partitioned by the solver's decision sequences (:mod:`mpcgen.partition.regions`, which states
the method) and the groups' worst cases add up. The warm start's certificate starts from every
active set a previous solve of the region can leave (:func:`certify_warm`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from mpcgen.config.region import parameter_map
from mpcgen.partition.regions import BlockProblem, Certifier


@dataclass
class ControllerCertificate:
    """The certified worst case of one controller's ``NAME_qp`` over its region."""

    name: str
    complete: bool
    worst: int  # iterations, all blocks (the cap when a leaf reached it)
    capped: bool  # some instance of the region reaches the cap
    witness: tuple | None  # (x, w, ud) attaining ``worst`` from the start below
    start: tuple | None  # None: cold start; else the active set per block it starts from
    regions: int
    lps: int
    seconds: float
    why: str = ""
    leaves: list = field(default_factory=list)  # per group, the Leaf list
    before: list | None = None  # warm: the instances (x, w, ud) to solve first (None: none found)


def block_problems(data, region, prec_tol: float = 1e-10):
    """The blocks of ``data`` (:class:`mpcgen.laws.LawData`) over ``region``: their problems
    over u in [-1, 1]^d, and the map u -> (x, w, ud)."""
    spec = data.spec
    P, p0, lo, hi = parameter_map(spec, region)
    npar = spec.nx + spec.N * spec.ny + spec.nu
    c, s = (lo + hi) / 2, (hi - lo) / 2
    Pu = P[:npar] * s[None, :] if P.size else np.zeros((npar, 0))
    pc = (P[:npar] @ c if P.size else 0) + p0[:npar]
    probs = []
    for b in data.blocks:
        pm = list(b.pmap)
        Z = b.G @ Pu[pm]
        z0 = b.G @ pc[pm] + b.g0
        n = b.nz
        lbv, ubv = np.tile(b.lb, n // b.lb.size), np.tile(b.ub, n // b.ub.size)
        probs.append(BlockProblem(
            M=b.M, Zaff=np.hstack([Z, z0[:, None]]), lb=lbv, ub=ubv,
            lbt=lbv - prec_tol * (1 + np.abs(lbv)), ubt=ubv + prec_tol * (1 + np.abs(ubv)),
            nu=len(b.umap), has_H=spec.optimize == "speed"))

    def to_param(u):
        p = Pu @ np.asarray(u, float) + pc
        return p[:spec.nx], p[spec.nx:spec.nx + spec.N * spec.ny], p[spec.nx + spec.N * spec.ny:]

    return probs, Pu.shape[1], to_param


def _groups(probs) -> list[list[int]]:
    """Blocks that read a common free parameter, together (connected components)."""
    reads = [set(np.flatnonzero(np.abs(p.Zaff[:, :-1]).max(axis=0) > 0)) if p.Zaff.shape[1] > 1
             else set() for p in probs]
    groups: list[list[int]] = []
    seen: set[int] = set()
    for i in range(len(probs)):
        if i in seen:
            continue
        grp, cols, todo = [], set(), [i]
        while todo:
            j = todo.pop()
            if j in seen:
                continue
            seen.add(j)
            grp.append(j)
            cols |= reads[j]
            todo += [k for k in range(len(probs)) if k not in seen and reads[k] & cols]
        groups.append(sorted(grp))
    return groups


def certify_controller(data, region, max_iter: int | None = None, max_regions: int = 20000,
                       start=None, progress=None, prec_tol: float = 1e-10,
                       max_seconds: float | None = None) -> ControllerCertificate:
    """The exact worst-case iterations of ``NAME_qp`` of ``data`` over ``region``, from a cold
    start (``start`` None) or from the active sets ``start`` (one tuple per block, as the
    workspace's ``active`` holds them by block) with the factor rebuilt; it stops (and claims
    nothing) beyond ``max_regions`` regions per group or ``max_seconds`` in all."""
    spec = data.spec
    max_iter = spec.qp_max_iter if max_iter is None else max_iter
    probs, d, to_param = block_problems(data, region, prec_tol)
    t0 = time.perf_counter()
    u = np.zeros(d)
    worst = lps = regions = 0
    capped = False
    all_leaves = []
    for grp in _groups(probs):
        cols = sorted(set().union(*[set(np.flatnonzero(np.abs(probs[b].Zaff[:, :-1]).max(axis=0) > 0))
                                    for b in grp])) if d else []
        sub = []
        for b in grp:
            p = probs[b]
            sub.append(BlockProblem(p.M, np.hstack([p.Zaff[:, cols], p.Zaff[:, -1:]]), p.lb, p.ub,
                                    p.lbt, p.ubt, p.nu, p.has_H))
        st = None if start is None else [start[b] for b in grp]
        prog = None if progress is None else (lambda nl, ns, g=grp: progress(spec.name, g, nl, ns))
        cert = Certifier(sub, len(cols), max_iter, max_regions, st, prog,
                         deadline=None if max_seconds is None else t0 + max_seconds).run()
        lps += cert.lps
        regions += cert.regions
        all_leaves.append((grp, cols, cert.leaves))
        if not cert.complete:
            return ControllerCertificate(spec.name, False, cert.worst, False, None, start, regions,
                                         lps, time.perf_counter() - t0,
                                         f"group of blocks {grp}: {cert.why}", all_leaves)
        worst += cert.worst
        capped |= any(lf.capped for lf in cert.leaves)
        u[cols] = cert.witness
    witness = to_param(u)
    return ControllerCertificate(spec.name, True, min(worst, max_iter), capped, witness, start,
                                 regions, lps, time.perf_counter() - t0, "", all_leaves)


def shifted(active: tuple, nu: int) -> tuple:
    """The warm start's shifted guess: move m takes move m + 1's activity, the last keeps its own."""
    n = len(active)
    return tuple(active[i + nu] if i + nu < n else active[i] for i in range(n))


def certify_warm(data, region, cold: ControllerCertificate, max_iter: int | None = None,
                 max_regions: int = 20000, max_starts: int = 200, progress=None,
                 prec_tol: float = 1e-10, max_seconds: float | None = None) -> ControllerCertificate:
    """The worst case of a warm-started ``NAME_qp`` over the region, from any start the
    previous solve of an instance of the region can leave: each final active set of the cold
    partition ``cold``, as it is and shifted by one move (and each final set those starts
    reach, until no new one appears). Per group of blocks; the witness's ``start`` holds the
    active set to put in the workspace (by block), the factor rebuilt."""
    spec = data.spec
    max_iter = spec.qp_max_iter if max_iter is None else max_iter
    probs, d, to_param = block_problems(data, region, prec_tol)
    t0 = time.perf_counter()
    u = np.zeros(d)
    start_all = [tuple(0 for _ in range(p.M.shape[0])) for p in probs]
    worst = lps = regions = 0
    capped = False
    for grp, cols, leaves in cold.leaves:
        sub = [BlockProblem(probs[b].M, np.hstack([probs[b].Zaff[:, cols], probs[b].Zaff[:, -1:]]),
                            probs[b].lb, probs[b].ub, probs[b].lbt, probs[b].ubt, probs[b].nu,
                            probs[b].has_H) for b in grp]
        finals = {lf.finals for lf in leaves}
        finals0 = set(finals)  # starts a previous solve of the region leaves as they are
        done: set = set()
        todo = []
        for f in sorted(finals):
            todo += [f, tuple(shifted(a, probs[b].nu) for a, b in zip(f, grp))]
        best = (-1, None, None)
        while todo:
            f = todo.pop()
            if f in done:
                continue
            done.add(f)
            if len(done) > max_starts:
                return ControllerCertificate(spec.name, False, best[0], False, None, None, regions,
                                             lps, time.perf_counter() - t0,
                                             f"group of blocks {grp}: more than {max_starts} warm starts")
            if progress:
                progress(spec.name, grp, len(done), len(todo))
            cert = Certifier(sub, len(cols), max_iter, max_regions, list(f),
                             deadline=None if max_seconds is None else t0 + max_seconds).run()
            lps += cert.lps
            regions += cert.regions
            if not cert.complete:
                return ControllerCertificate(spec.name, False, max(best[0], cert.worst), False, None,
                                             None, regions, lps, time.perf_counter() - t0,
                                             f"group of blocks {grp}, a warm start: {cert.why}")
            capped |= any(lf.capped for lf in cert.leaves)
            if cert.worst > best[0] or (cert.worst == best[0] and f in finals0):
                best = (cert.worst, cert.witness, f)
            for lf in cert.leaves:
                if lf.finals not in finals:
                    finals.add(lf.finals)
                    todo += [lf.finals, tuple(shifted(a, probs[b].nu) for a, b in zip(lf.finals, grp))]
        worst += best[0]
        u[cols] = best[1]
        for a, b in zip(best[2], grp):
            start_all[b] = a
    out = ControllerCertificate(spec.name, True, min(worst, max_iter), capped, to_param(u),
                                tuple(start_all), regions, lps, time.perf_counter() - t0)
    pre = prelude(cold, out, probs)
    out.before = None if pre is None else [to_param(v) for v in pre]
    return out


def _misses(a: tuple, b: tuple, nu: int) -> tuple[int, int]:
    """The warm start's rule (cfg_warm_start): (miss_same, miss_shift) of the last set a
    against the set before it, b."""
    n = len(a)
    same = sum(x != y for x, y in zip(a, b))
    shift = sum(a[i] != (b[i + nu] if i + nu < n else b[i]) for i in range(n))
    return same, shift


def prelude(cold: ControllerCertificate, warm: ControllerCertificate, probs) -> list | None:
    """Two instances (points u) whose solves, cold then warm, leave the workspace so that the
    next warm start is ``warm.start``: a region of the cold partition ending in the start set
    (solved twice), or, for a shifted set, one ending in a set whose shift rule picks it first.
    None when the cold partition has no such regions."""
    d = probs[0].Zaff.shape[1] - 1
    first, second = np.zeros(d), np.zeros(d)
    for grp, cols, leaves in cold.leaves:
        want = tuple(warm.start[b] for b in grp)
        hit = next((lf for lf in leaves if lf.finals == want), None)
        if hit is not None:
            first[cols] = second[cols] = hit.point
            continue
        found = False
        for la in leaves:  # the set A whose shift is the start, and a B before it
            if tuple(shifted(a, probs[b].nu) for a, b in zip(la.finals, grp)) != want:
                continue
            for lb in leaves:
                if all(_misses(a, bb, probs[b].nu)[1] < _misses(a, bb, probs[b].nu)[0]
                       for a, bb, b in zip(la.finals, lb.finals, grp)):
                    first[cols], second[cols] = lb.point, la.point
                    found = True
                    break
            if found:
                break
        if not found:
            return None
    return [first, second]


def replay(ctl, cert: ControllerCertificate) -> int | None:
    """The iterations of the compiled controller ``ctl`` (:class:`mpcgen.runtime.CController`)
    at the certificate's witness: after ``init`` (cold), or for a warm certificate after
    ``init`` and the solves of ``cert.before`` (:func:`prelude`), which leave its start in
    the workspace (None: no such instances were found)."""
    ctl.init()
    if cert.start is not None:
        if cert.before is None:
            return None
        for p in cert.before:
            ctl.qp(*p)
    ctl.qp(*cert.witness)
    return ctl.iterations
