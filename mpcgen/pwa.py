"""Explicit MPC: the box QP of one controller solved offline into a piecewise-affine law.

The QP of a single-block controller is ``min 1/2 z'Hz + f'z`` over ``lb <= z <= ub`` with the
unconstrained optimum ``zunc = G p[pmap] + g0`` affine in the parameter ``p = [x; w; u^d]``
(:class:`mpcgen.laws.Block`, ``M = H^-1``). For an active set ``A`` (each bound at its upper
or lower side) the optimum is affine in ``zunc``:

    mult = M_AA^-1 (zunc_A - b_A),   z = zunc - M_:A mult,   z_A = b_A

and it is the optimum exactly where ``z`` keeps its free entries within their bounds and
every signed multiplier is >= 0: the *critical region* of ``A``, a polyhedron in ``zunc``
(and so in ``p``). The multi-parametric QP's solution is the union of these regions.

Which active sets occur over a controller's region comes from the certification's partition
(:mod:`mpcgen.partition.certificate`): each of its final polyhedra ends in the optimal active set of its
points, so the distinct final sets are the critical regions met inside the region (those
holding a ball of radius ``EPS`` of the scaled region; thinner ones are not, and a point
there finds no region: the C then says so and the caller solves the QP).

Point location is a binary search tree over the regions' facets, built offline with linear
programs over the region (scaled to [-1, 1]^d): each node splits the regions that meet its
cell by one facet hyperplane (the one that leaves the fewest regions on its larger side among
up to ``TRIES`` facets), a leaf lists the regions that meet its cell. Online the C forms
``zunc``, walks the tree (one dot product per level) and checks the leaf's regions in turn,
each completely: one dot product per variable (its value when free, its signed multiplier
when at a bound) against its range, so a point outside every region is never given a wrong
law.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mpcgen.partition.certificate import block_problems, certify_controller
from mpcgen.partition.regions import max_last

EPS = 1e-7  # smallest Chebyshev radius (scaled region) of a region or a tree cell kept
TRIES = 64  # facets scored per tree node
EXACT_TRIES = 16  # of those, the best few whose sides are decided exactly, until one splits
MAX_REGIONS = 400  # above this many critical regions "pwa" is refused
MAX_DEPTH = 24
TOL = 1e-9  # online: a region holds when lo - TOL (1 + |lo|) <= aff . [zunc; 1] <= hi + ...
BIG = 1e300  # the upper side of a multiplier's row (none)


class PwaError(ValueError):
    """A controller "pwa" does not take (the reason in one line)."""


@dataclass
class Region:
    active: tuple  # +1 upper, -1 lower, 0 free per variable of the block
    rows: np.ndarray  # (m, nz + 1): halfspaces rows . [zunc; 1] <= 0 (unit norm over zunc)
    law: np.ndarray  # (nu, nz + 1): the first move u = law . [zunc; 1]
    aff: np.ndarray  # (nz, nz + 1): per variable z_i (free) or its signed multiplier (active)
    lo: np.ndarray  # (nz,): the region is lo <= aff . [zunc; 1] <= hi
    hi: np.ndarray

    def holds(self, zu: np.ndarray) -> bool:
        """Whether [zunc; 1] is in the region, as the C decides it (a relative tolerance)."""
        v = self.aff @ zu
        return bool(np.all(v >= self.lo - TOL * (1 + np.abs(self.lo)))
                    and np.all(v <= self.hi + TOL * (1 + np.abs(self.hi))))


@dataclass
class Explicit:
    """The piecewise-affine law of one controller, with its point-location tree."""

    name: str
    G: np.ndarray  # (nz, len(pmap)): zunc = G p[pmap] + g0
    g0: np.ndarray
    pmap: tuple
    umap: tuple
    regions: list
    nodes: list  # (hyperplane (nz + 1,), left child, right child); child < 0: leaf -child - 1
    leaves: list  # per leaf, the region indices to check in order
    coverage: float  # share of a sample of the region inside some critical region
    lb: np.ndarray | None = None  # (nz,): the bounds of the block's variables
    ub: np.ndarray | None = None

    @property
    def depth(self) -> int:
        """The longest path of the tree, in nodes."""
        best, todo = 0, [(0, 1)] if self.nodes else []
        for i, dep in todo:
            best = max(best, dep)
            todo += [(c, dep + 1) for c in self.nodes[i][1:] if c >= 0]
        return best

    def evaluate(self, x, w, ud) -> np.ndarray | None:
        """The law at one parameter in Python (as the C evaluates it; None: no region)."""
        p = np.concatenate([np.ravel(x), np.ravel(w), np.ravel(ud)])
        zu = np.append(self.G @ p[list(self.pmap)] + self.g0, 1.0)
        i = 0
        if self.nodes:
            while i >= 0:
                h, left, right = self.nodes[i]
                i = right if h @ zu > 0 else left
            cands = self.leaves[-i - 1]
        else:
            cands = self.leaves[0]
        for k in cands:
            if self.regions[k].holds(zu):
                return self.regions[k].law @ zu
        return None


def critical_region(b, active) -> Region:
    """The critical region and first-move law of ``active`` for block ``b`` (over zunc)."""
    n = b.nz
    lb, ub = np.tile(b.lb, n // b.lb.size), np.tile(b.ub, n // b.ub.size)
    s = np.asarray(active)
    A = np.flatnonzero(s)
    bA = np.where(s[A] > 0, ub[A], lb[A])
    mult = np.zeros((A.size, n + 1))
    if A.size:
        inv = np.linalg.inv(b.M[np.ix_(A, A)])
        mult[:, A] = inv
        mult[:, n] = -inv @ bA
    z = np.hstack([np.eye(n), np.zeros((n, 1))]) - b.M[:, A] @ mult
    z[A] = 0.0
    z[A, n] = bA
    aff, lo, hi = z.copy(), lb.copy(), ub.copy()
    for k, j in enumerate(A):
        aff[j] = s[j] * mult[k]
        lo[j], hi[j] = 0.0, BIG
    rows = [-s[j] * mult[k] for k, j in enumerate(A)]
    for i in np.flatnonzero(s == 0):
        r = z[i].copy()
        r[n] -= ub[i]
        rows.append(r)
        r = -z[i]
        r[n] += lb[i]
        rows.append(r)
    R = np.array(rows).reshape(len(rows), n + 1)
    nrm = np.linalg.norm(R[:, :n], axis=1)
    R = R[nrm > 1e-14] / nrm[nrm > 1e-14, None]
    return Region(tuple(int(a) for a in active), R, z[:len(b.umap)], aff, lo, hi)


def chebyshev_centre(rows_u: np.ndarray, d: int) -> tuple[float, np.ndarray | None]:
    """The Chebyshev ball of {u in [-1, 1]^d : rows_u . [u; 1] <= 0}: (radius, centre);
    (-1, None) when empty."""
    A, b = rows_u[:, :d], -rows_u[:, d]
    nrm = np.linalg.norm(A, axis=1)
    keep = nrm > 1e-12
    if np.any(~keep & (b < 0)):
        return -1.0, None
    A, b, nrm = A[keep], b[keep], nrm[keep]
    box = np.vstack([np.eye(d), -np.eye(d)])
    Aub = np.vstack([np.hstack([A, nrm[:, None]]), np.hstack([box, np.ones((2 * d, 1))])])
    x = max_last(Aub, np.concatenate([b, np.ones(2 * d)]))
    return (-1.0, None) if x is None else (float(x[-1]), x[:d])


def explicit_law(data, region, max_regions: int | None = None, certificate=None,
                 samples: int = 2000, seed: int = 0) -> Explicit:
    """The explicit law of ``data`` (:class:`mpcgen.laws.LawData`) over ``region``
    (:class:`mpcgen.config.region.RegionSpec`); :class:`PwaError` where it does not apply."""
    spec = data.spec
    max_regions = MAX_REGIONS if max_regions is None else max_regions
    if spec.general or len(data.blocks) != 1 or spec.optimize != "speed":
        raise PwaError("one block of bounds on the speed route only (no output, rate or general "
                       "rows, inputs sharing a cost, optimize = \"speed\")")
    b = data.blocks[0]
    cert = certificate or certify_controller(data, region, max_regions=20000,
                                             max_seconds=120)
    if not cert.complete:
        raise PwaError(f"the region's partition did not finish ({cert.why})")
    finals = sorted({lf.finals[0] for _, _, leaves in cert.leaves for lf in leaves})
    if len(finals) > max_regions:
        raise PwaError(f"{len(finals)} critical regions over the region, above the limit {max_regions}")
    probs, d, to_param = block_problems(data, region)
    Zaff = probs[0].Zaff  # zunc = Zaff . [u; 1]
    n = b.nz
    regions, rows_u, centres = [], [], []
    for f in finals:
        reg = critical_region(b, f)
        ru = reg.rows[:, :n] @ Zaff
        ru[:, d] += reg.rows[:, n]
        rad, ctr = chebyshev_centre(ru, d) if d else (1.0, np.zeros(0))
        if rad > EPS:
            regions.append(reg)
            rows_u.append(ru)
            centres.append(ctr)
    rng = np.random.default_rng(seed)
    U = rng.uniform(-1, 1, size=(samples, d))
    pts = []
    for ru, c in zip(rows_u, centres):  # points inside each region: its centre and samples
        inside = U[np.all(U @ ru[:, :d].T + ru[:, d] <= 0, axis=1)]
        pts.append(np.vstack([c[None, :], inside]))
    nodes, leaves = _tree(regions, rows_u, pts, Zaff, d)
    ex = Explicit(spec.name, b.G, b.g0, tuple(b.pmap), tuple(b.umap), regions, nodes, leaves, 1.0,
                  np.tile(b.lb, n // b.lb.size), np.tile(b.ub, n // b.ub.size))
    ex.coverage = float(np.mean([ex.evaluate(*to_param(u)) is not None for u in U]))
    return ex


def _tree(regions, rows_u, points, Zaff, d):
    """The point-location tree (see the module docstring): nodes and leaves. ``points``: per
    region, points inside it; a facet is scored by them (a region with a point on a side
    meets it), the chosen one's sides are then decided by linear programs."""
    n = Zaff.shape[0]
    nodes: list = []
    leaves: list = []
    rng = np.random.default_rng(0)

    def to_u(h):
        r = h[:n] @ Zaff
        r[d] += h[n]
        return r

    def side(k, cell, hu, pts):
        """Whether region k meets the cell's side hu . [u; 1] <= 0, and its points there."""
        on = pts[k][pts[k] @ hu[:d] + hu[d] < 0]
        if on.shape[0]:
            return True, on
        rad, ctr = chebyshev_centre(np.vstack([rows_u[k]] + cell + [hu[None, :]]), d)
        return rad > EPS, (ctr[None, :] if rad > EPS else None)

    def build(cands, cell, depth, pts):
        if len(cands) <= 1 or depth >= MAX_DEPTH:  # the most sampled region first
            leaves.append(sorted(cands, key=lambda k: -pts[k].shape[0]))
            return -len(leaves)
        facets = {}
        for k in cands:
            for h in regions[k].rows:
                facets.setdefault(tuple(np.round(h, 9)), h)
        keys = sorted(facets)
        if len(keys) > TRIES:
            keys = [keys[i] for i in sorted(rng.choice(len(keys), TRIES, replace=False))]
        scored = []
        for key in keys:  # scored by the points: a lower bound on each side's regions
            h = facets[key]
            hu = to_u(h)
            v = [pts[k] @ hu[:d] + hu[d] for k in cands]
            nl = sum(bool(np.any(x < 0)) for x in v)
            nr = sum(bool(np.any(x > 0)) for x in v)
            scored.append(((max(nl, nr), -min(nl, nr)), key))
        scored.sort()
        sides = None
        for _, key in scored[:EXACT_TRIES]:  # the best that splits by the exact sides
            h = facets[key]
            hu = to_u(h)
            trial = []
            for sgn in (1.0, -1.0):
                ks, kp = [], {}
                for k in cands:
                    ok, on = side(k, cell, sgn * hu, pts)
                    if ok:
                        ks.append(k)
                        kp[k] = on
                trial.append((ks, kp))
            if max(len(trial[0][0]), len(trial[1][0])) < len(cands):
                sides = trial
                break
        if sides is None:
            leaves.append(sorted(cands, key=lambda k: -pts[k].shape[0]))
            return -len(leaves)
        i = len(nodes)
        nodes.append([h, 0, 0])
        nodes[i][1] = build(sides[0][0], cell + [hu[None, :]], depth + 1, sides[0][1])
        nodes[i][2] = build(sides[1][0], cell + [-hu[None, :]], depth + 1, sides[1][1])
        return i

    if not regions:
        return [], [[]]
    root = build(list(range(len(regions))), [], 0, dict(enumerate(points)))
    if root < 0:  # one region: no node
        return [], leaves
    return [tuple(nd) for nd in nodes], leaves
