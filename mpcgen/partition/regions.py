"""The partition behind the certification of the box QP ``NAME_qp`` (:mod:`mpcgen.partition.certificate`).

Method: the complexity certification of Arnström and Axehill (IEEE TAC 2022), specialised to
the generated solver. Over the region the parameter is ``th = c + s u`` with ``u`` in the
box [-1, 1]^d (the free components of [x; w; u^d], :func:`mpcgen.config.region.parameter_map`),
and each block's unconstrained plan is affine in ``u``. Along one sequence of the solver's
decisions every quantity it compares is then affine in ``u`` too: the point z, the
multipliers, the violations of the bounds (``z_i - ubt_i``, ``lbt_i - z_i``), the step lengths
``t_full`` and ``t_j``. So the region splits into polyhedra, one per decision sequence, and
this module follows the solver's decisions exactly as ``templates/solver.c`` makes them:

- the warm start's drops (cold start: none): the most negative signed multiplier leaves first,
  the first in the list on ties, until the set is dual feasible;
- the most violated inactive bound beyond the widened bounds lbt, ubt, scanned by index, the
  upper side before the lower, the first on ties (strict ``>``);
- the dual step: the blocking bound of the smallest ``t_j``, the first in the list on ties; a
  partial step when ``t_j < t_full``, else the full step;
- the list order of the factor form (removal shifts) and of the complement form (the last
  entry takes the removed one's place), the iteration cap, and each block of the controller
  in turn with the cap less the iterations spent.

A polyhedron is kept when it has a ball of radius ``EPS`` (in ``u``) inside it (a linear
program, scipy's HiGHS); thinner pieces of the partition, and ties on sets of measure zero,
are not enumerated. A branch that a sample point of its parent reaches needs no program.
Each final polyhedron gives its iteration count and a point inside it (the witness of the
worst). Beyond ``max_regions`` polyhedra, or past its deadline, it stops and says so: no bound
is then claimed.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linprog

EPS = 1e-7  # smallest Chebyshev radius of a polyhedron that is explored, in u (box [-1, 1])
FREE_MAX, FREE_KEPT = 4, 1  # the complement form's limits (templates/solver.c CFG_FREE_MAX, _KEPT)


def max_last(A: np.ndarray, b: np.ndarray) -> np.ndarray | None:
    """argmax of the last variable r in [0, 1] subject to A [u; r] <= b, u free (None when
    infeasible): HiGHS, through highspy when installed (an instance kept: a tenth of the
    overhead), else through scipy's linprog."""
    n = A.shape[1]
    if _HIGHS is not None:
        h, hs = _HIGHS
        h.clearModel()
        lp = hs.HighsLp()
        lp.num_col_, lp.num_row_ = n, A.shape[0]
        lp.col_cost_ = np.r_[np.zeros(n - 1), -1.0]
        lp.col_lower_ = np.r_[np.full(n - 1, -hs.kHighsInf), 0.0]
        lp.col_upper_ = np.r_[np.full(n - 1, hs.kHighsInf), 1.0]
        lp.row_lower_ = np.full(A.shape[0], -hs.kHighsInf)
        lp.row_upper_ = b
        lp.a_matrix_.format_ = hs.MatrixFormat.kRowwise
        lp.a_matrix_.start_ = np.arange(0, A.size + 1, n, dtype=np.int32)
        lp.a_matrix_.index_ = np.tile(np.arange(n, dtype=np.int32), A.shape[0])
        lp.a_matrix_.value_ = A.ravel()
        h.passModel(lp)
        h.run()
        if h.getModelStatus() != hs.HighsModelStatus.kOptimal:
            return None
        return np.array(h.getSolution().col_value)
    c = np.zeros(n)
    c[-1] = -1.0
    r = linprog(c, A_ub=A, b_ub=b, bounds=[(None, None)] * (n - 1) + [(0, 1)], method="highs")
    return r.x if r.status == 0 else None


def _deepest(rows: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """The point of ``pts`` (rows [u; 1]) farthest inside {rows . [u; 1] <= 0} and the box:
    the witness least exposed to rounding."""
    d = pts.shape[1] - 1
    depth = 1.0 - np.abs(pts[:, :d]).max(axis=1) if d else np.ones(pts.shape[0])
    if rows.size:
        nrm = np.maximum(np.linalg.norm(rows[:, :d], axis=1), 1e-300)
        depth = np.minimum(depth, (-(rows @ pts.T) / nrm[:, None]).min(axis=0))
    return pts[int(np.argmax(depth))]


def _highs():
    try:
        import highspy
    except ImportError:
        return None
    h = highspy.Highs()
    h.setOptionValue("output_flag", False)
    h.setOptionValue("threads", 1)
    h.setOptionValue("presolve", "off")
    return h, highspy


_HIGHS = _highs()


@dataclass
class BlockProblem:
    """One block's QP over u: zunc = Z u + z0, bounds per variable and M."""

    M: np.ndarray
    Zaff: np.ndarray  # (n, d + 1): [Z, z0]
    lb: np.ndarray  # (n,)
    ub: np.ndarray
    lbt: np.ndarray  # widened by the tolerance, as cfg_set_bounds
    ubt: np.ndarray
    nu: int
    has_H: bool  # the speed route keeps H: the complement form is possible


@dataclass
class State:
    """The solver's state along one decision sequence (affine quantities: rows over [u; 1])."""

    blk: int
    active: np.ndarray
    lst: list
    mult: np.ndarray  # (k, d + 1)
    z: np.ndarray  # (n, d + 1)
    iters: int
    total: int
    cm: bool
    phase: str  # "drop", "pick", "step"
    q: int = -1
    sq: int = 0
    t_acc: np.ndarray | None = None
    finals: tuple = ()
    capped: bool = False
    step: tuple | None = None  # the step's direction: dvec, zdir, the bound b_q

    def copy(self) -> State:
        """An independent copy (the branches of a decision each take one)."""
        return State(self.blk, self.active.copy(), list(self.lst), self.mult.copy(), self.z.copy(),
                     self.iters, self.total, self.cm, self.phase, self.q, self.sq,
                     None if self.t_acc is None else self.t_acc.copy(), self.finals, self.capped,
                     self.step)


@dataclass
class Leaf:
    iterations: int
    point: np.ndarray  # u inside the polyhedron
    finals: tuple  # final active set of each block
    capped: bool


@dataclass
class Certificate:
    """The outcome of :func:`certify_blocks`."""

    complete: bool  # False: stopped at max_regions, nothing proven
    worst: int  # worst-case iterations (over the leaves found, if not complete)
    witness: np.ndarray | None  # u attaining it
    regions: int
    lps: int
    seconds: float
    leaves: list = field(default_factory=list)
    why: str = ""


def _start(prob: list[BlockProblem], b: int, total: int, d: int, start) -> State:
    p = prob[b]
    n = p.M.shape[0]
    active = np.zeros(n, np.int8) if start is None else np.array(start[b], np.int8)
    st = State(b, active, [], np.zeros((0, d + 1)), p.Zaff.copy(), 0, total, False, "drop")
    k = int(np.count_nonzero(active))
    st.lst = [i for i in range(n) if active[i] != 0]  # rebuilt in index order (a cold workspace)
    # the complement form: a kept factor (after init: none of none) unless fewer than
    # CFG_FREE_KEPT are free; a rebuilt one unless fewer than CFG_FREE_MAX
    st.cm = p.has_H and n - k <= (FREE_KEPT if start is None else FREE_MAX)
    return st


def _multipliers(p: BlockProblem, st: State) -> np.ndarray:
    """mult = M[A,A]^-1 (zunc[A] - b[A]) as rows over [u; 1]."""
    A = st.lst
    if not A:
        return np.zeros((0, p.Zaff.shape[1]))
    rhs = p.Zaff[A].copy()
    bnd = np.where(st.active[A] > 0, p.ub[A], p.lb[A])
    rhs[:, -1] -= bnd
    return np.linalg.solve(p.M[np.ix_(A, A)], rhs)


def _primal(p: BlockProblem, st: State) -> np.ndarray:
    A = st.lst
    z = p.Zaff.copy()
    if A:
        z -= p.M[:, A] @ st.mult
        for q in A:
            z[q] = 0.0
            z[q, -1] = p.ub[q] if st.active[q] > 0 else p.lb[q]
    return z


def _remove(st: State, j: int) -> None:
    """Remove list position j as the solver's current form does."""
    st.active[st.lst[j]] = 0
    if st.cm:
        st.lst[j] = st.lst[-1]
        st.mult[j] = st.mult[-1]
        st.lst.pop()
        st.mult = st.mult[:-1]
    else:
        st.lst.pop(j)
        st.mult = np.delete(st.mult, j, axis=0)


class Certifier:
    """The partition of one group of blocks (those sharing parameters) over u in [-1, 1]^d."""

    def __init__(self, prob: list[BlockProblem], d: int, max_iter: int, max_regions: int,
                 start=None, progress=None, samples: int = 256, seed: int = 0,
                 deadline: float | None = None):
        self.prob, self.d, self.max_iter, self.max_regions = prob, d, max_iter, max_regions
        self.deadline = deadline  # time.perf_counter() beyond which it stops
        self.start, self.progress = start, progress
        self.lps = 0
        rng = np.random.default_rng(seed)
        pts = rng.uniform(-1, 1, size=(samples, d)) if d else np.zeros((1, 0))
        self.points = np.hstack([pts, np.ones((pts.shape[0], 1))])

    # -- the decisions, as branches: (rows g with g . [u; 1] <= 0, strictness, action) ------
    def _advance(self, st: State):
        """Run the solver until it reaches a decision; returns (kind, data) or ("leaf", None)."""
        while True:
            if st.phase == "leaf":
                return "leaf", None
            p = self.prob[st.blk]
            n = p.M.shape[0]
            if st.phase == "drop":
                if not st.lst:
                    st.z = p.Zaff.copy()
                    st.phase = "pick"
                    continue
                st.mult = _multipliers(p, st)
                sgn = st.active[st.lst].astype(float)
                return "drop", sgn[:, None] * st.mult  # signed multipliers, affine
            if st.phase == "pick":
                cands, vals = [], []
                for i in range(n):
                    if st.active[i] == 0:
                        hi = st.z[i].copy()
                        hi[-1] -= p.ubt[i]
                        lo = -st.z[i]
                        lo[-1] += p.lbt[i]
                        cands += [(i, 1), (i, -1)]
                        vals += [hi, lo]
                if not cands:
                    self._finish_block(st)
                    if st.phase == "leaf":
                        return "leaf", None
                    continue
                return "pick", (cands, np.array(vals))
            if st.phase == "step":
                q, sq = st.q, st.sq
                k = len(st.lst)
                if st.total + st.iters >= self.max_iter or k >= n:
                    st.capped = True
                    self._finish_block(st)
                    if st.phase == "leaf":
                        return "leaf", None
                    continue
                st.iters += 1
                A = st.lst
                mqq = p.M[q, q]
                if A:
                    dvec = np.linalg.solve(p.M[np.ix_(A, A)], p.M[A, q])
                    zdir = p.M[:, q] - p.M[:, A] @ dvec
                else:
                    dvec = np.zeros(0)
                    zdir = p.M[:, q].copy()
                zdir[A] = 0.0
                sigma = zdir[q]
                if not sigma > 1e-14 * mqq:
                    st.capped = True
                    self._finish_block(st)
                    if st.phase == "leaf":
                        return "leaf", None
                    continue
                bq = p.ub[q] if sq > 0 else p.lb[q]
                tf = st.z[q].copy() * sq
                tf[-1] -= sq * bq
                tf /= sigma
                blk, ts = [], []
                for j, a in enumerate(A):
                    sj = int(st.active[a])
                    rate = dvec[j] if sj * sq > 0 else -dvec[j]
                    if rate > 0:
                        blk.append(j)
                        ts.append(sj * st.mult[j] / rate)
                st.step = (dvec, zdir, bq)
                return "step", (tf, blk, np.array(ts).reshape(len(ts), self.d + 1))
            raise AssertionError(st.phase)

    def _finish_block(self, st: State) -> None:
        st.finals = st.finals + (tuple(int(a) for a in st.active),)
        total = st.total + st.iters
        if st.blk + 1 < len(self.prob):
            nxt = _start(self.prob, st.blk + 1, total, self.d, self.start)
            nxt.finals, nxt.capped = st.finals, st.capped
            st.__dict__.update(nxt.__dict__)
        else:
            st.total, st.iters = total, 0
            st.phase = "leaf"

    def _branches(self, kind, data):
        """Each branch: (rows <= 0 on closure, classify fn for a point's values, action)."""
        if kind == "drop":
            snu = data  # (k, d + 1)
            k = snu.shape[0]
            out = [("none", snu * -1.0)]  # -snu <= 0
            for j in range(k):
                rows = [snu[j]] + [snu[j] - snu[i] for i in range(k) if i != j]
                out.append((j, np.array(rows)))
            return out
        if kind == "pick":
            cands, vals = data
            out = [("none", vals)]
            for j in range(len(cands)):
                rows = [-vals[j]] + [vals[i] - vals[j] for i in range(len(cands)) if i != j]
                out.append((j, np.array(rows)))
            return out
        tf, blk, ts = data
        out = [("full", np.array([tf - t for t in ts]).reshape(len(ts), self.d + 1))]
        for j in range(len(blk)):
            rows = [ts[j] - tf] + [ts[j] - ts[i] for i in range(len(blk)) if i != j]
            out.append((j, np.array(rows)))
        return out

    @staticmethod
    def _classify(kind, data, P):
        """The branch the solver takes at each point (columns of P, rows [u; 1])."""
        if kind == "drop":
            v = data @ P  # (k, npts)
            idx = np.argmin(v, axis=0)  # first of the smallest
            neg = v[idx, np.arange(P.shape[1])] < 0
            return [int(i) if ng else "none" for i, ng in zip(idx, neg)]
        if kind == "pick":
            _, vals = data
            v = vals @ P
            idx = np.argmax(v, axis=0)
            pos = v[idx, np.arange(P.shape[1])] > 0
            return [int(i) if ps else "none" for i, ps in zip(idx, pos)]
        tf, blk, ts = data
        f = tf @ P
        if not blk:
            return ["full"] * P.shape[1]
        v = ts @ P
        idx = np.argmin(v, axis=0)
        part = v[idx, np.arange(P.shape[1])] < f
        return [int(i) if pt else "full" for i, pt in zip(idx, part)]

    def _apply(self, st: State, kind, data, label) -> None:
        p = self.prob[st.blk]
        if kind == "drop":
            if label == "none":
                st.z = _primal(p, st)
                st.phase = "pick"
                return
            _remove(st, label)
            if st.cm and p.M.shape[0] - len(st.lst) > FREE_MAX:
                st.cm = False  # the factor after all, in list order
            return
        if kind == "pick":
            if label == "none":
                self._finish_block(st)
                return
            st.q, st.sq = data[0][label]
            st.t_acc = np.zeros(self.d + 1)
            st.phase = "step"
            return
        tf, blk, ts = data
        dvec, zdir, bq = st.step
        if label == "full":
            step = tf
        else:
            step = ts[label]
        st.z = st.z - st.sq * np.outer(zdir, step)
        if len(st.lst):
            st.mult = st.mult - st.sq * np.outer(dvec, step)
        if label == "full":
            q = st.q
            st.z[q] = 0.0
            st.z[q, -1] = bq
            st.mult = np.vstack([st.mult, st.sq * (st.t_acc + tf)])
            st.lst.append(q)
            st.active[q] = st.sq
            st.phase = "pick"
            return
        st.t_acc = st.t_acc + ts[label]
        _remove(st, blk[label])
        if st.cm and p.M.shape[0] - len(st.lst) > FREE_MAX:
            st.cm = False

    # -- polyhedra -------------------------------------------------------------------------
    def _chebyshev(self, rows: np.ndarray):
        """The largest ball in {u in [-1,1]^d : rows . [u; 1] <= 0}: (radius, centre)."""
        d = self.d
        A = rows[:, :d]
        b = -rows[:, d]
        nrm = np.linalg.norm(A, axis=1)
        keep = nrm > 1e-12
        if np.any(~keep & (b < 0)):
            return -1.0, None  # a constant row that fails
        A, b, nrm = A[keep], b[keep], nrm[keep]
        box = np.vstack([np.eye(d), -np.eye(d)])
        Aub = np.vstack([np.hstack([A, nrm[:, None]]), np.hstack([box, np.ones((2 * d, 1))])])
        bub = np.concatenate([b, np.ones(2 * d)])
        self.lps += 1
        x = max_last(Aub, bub)
        return (-1.0, None) if x is None else (float(x[-1]), x[:d])

    def run(self) -> Certificate:
        """Explore the partition depth first; the certificate of the group."""
        t0 = time.perf_counter()
        d = self.d
        leaves: list[Leaf] = []
        root = _start(self.prob, 0, 0, d, self.start)
        stack = [(np.zeros((0, d + 1)), self.points, root)]
        last = t0
        while stack:
            rows, pts, st = stack.pop()
            kind, data = self._advance(st)
            if kind == "leaf":
                leaves.append(Leaf(st.total, _deepest(rows, pts)[:d].copy(), st.finals, st.capped))
                over = len(leaves) + len(stack) > self.max_regions
                late = self.deadline is not None and time.perf_counter() > self.deadline
                if over or late:
                    why = (f"the partition passed {self.max_regions} regions" if over else
                           f"the time limit was reached at {len(leaves)} regions")
                    return Certificate(False, max(lf.iterations for lf in leaves), None,
                                       len(leaves), self.lps, time.perf_counter() - t0, leaves, why)
                if self.progress and time.perf_counter() - last > 2.0:
                    last = time.perf_counter()
                    self.progress(len(leaves), len(stack))
                continue
            branches = self._branches(kind, data)
            labels = self._classify(kind, data, pts.T)
            for label, brows in branches:
                sel = np.array([lab == label for lab in labels], bool)
                sub = pts[sel]
                if brows.size:  # over the box [-1, 1]^d: rows that always hold, or never
                    l1 = np.abs(brows[:, :d]).sum(axis=1)
                    if np.any(brows[:, d] - l1 > 0):
                        continue
                    brows = brows[brows[:, d] + l1 > 0]
                allrows = np.vstack([rows, brows]) if brows.size else rows
                if sub.shape[0]:  # a sample point reaches it: kept, no program
                    margin = (allrows @ sub.T).max(axis=0) if allrows.size else -np.ones(sub.shape[0])
                    if np.any(margin < -1e-9):
                        child = st.copy()
                        self._apply(child, kind, data, label)
                        stack.append((allrows, sub, child))
                        continue
                rad, ctr = self._chebyshev(allrows) if allrows.size else (1.0, np.zeros(d))
                if rad > EPS:
                    child = st.copy()
                    self._apply(child, kind, data, label)
                    newp = np.concatenate([ctr, [1.0]])[None, :]
                    stack.append((allrows, np.vstack([newp, sub]) if sub.shape[0] else newp, child))
        worst = max(leaves, key=lambda lf: lf.iterations)
        # the witness: the Chebyshev centre of the worst polyhedron is found again below
        return Certificate(True, worst.iterations, worst.point, len(leaves), self.lps,
                           time.perf_counter() - t0, leaves)
