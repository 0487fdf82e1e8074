"""Reference solvers that the generated C is tested against (pure Python, high accuracy).

- :func:`solve_refined`: ``H⁻¹ B`` by Cholesky with iterative refinement in extended
  precision;
- :class:`BoxQP`: the box-constrained QP by OSQP at high accuracy, polished on its active set
  (:func:`solve_on_active_set`), with :func:`kkt_residual` as the check;
- :class:`GeneralQP`: the same for general inequality rows (:func:`kkt_residual_general`).

:mod:`mpcgen.laws` builds the Python reference laws on these.
"""

from __future__ import annotations

import numpy as np
import osqp
import scipy.linalg
import scipy.optimize
import scipy.sparse as sp

# n^2 k above which solve_refined forms its residual in double: the extended-precision
# product runs without BLAS (about 1e8 products a second), so a QP of 1000 moves with 1000
# parameters would spend tens of seconds there; this keeps it for every QP of up to 120
# moves and 300 parameters.
EXTENDED_RESIDUAL_LIMIT = 5e6


def solve_refined(H: np.ndarray, B: np.ndarray, steps: int = 3) -> np.ndarray:
    """``H⁻¹ B`` for symmetric positive definite H, with iterative refinement whose residual
    is formed in extended precision, so the result is accurate to double rounding even
    for κ(H) near 1e6 (the paper's altitude MPC)."""
    c = scipy.linalg.cho_factor(H)
    X = scipy.linalg.cho_solve(c, np.asarray(B, dtype=float))
    if H.shape[0] ** 2 * (1 if np.ndim(B) == 1 else np.shape(B)[1]) > EXTENDED_RESIDUAL_LIMIT:
        # too large for the unvectorised extended-precision product: one refinement step
        # with the residual in double (accurate to about kappa(H) eps, as a plain solve)
        return X + scipy.linalg.cho_solve(c, np.asarray(B, dtype=float) - H @ X)
    Hl, Bl = H.astype(np.longdouble), np.asarray(B, dtype=np.longdouble)
    for _ in range(steps):
        Xl = X.astype(np.longdouble)
        r = np.asarray(Bl - Hl @ Xl, dtype=float)
        X = np.asarray(Xl + scipy.linalg.cho_solve(c, r).astype(np.longdouble), dtype=float)
    return X



def kkt_residual(H, f, lb, ub, z) -> float:
    """Largest violation of the box-QP optimality conditions at ``z``.

    With gradient ``g = H z + f``: primal ``lb <= z <= ub``; stationarity ``g_i = 0`` on free
    entries, ``g_i >= 0`` at a lower bound, ``g_i <= 0`` at an upper bound. Measured relative
    to ``1 + |f|_inf`` for the gradient and absolutely (in input units) for the bounds.
    """
    z = np.asarray(z, float)
    g = H @ z + f
    scale = 1.0 + np.abs(f).max() + np.abs(H).max() * (1 + np.abs(z).max())
    prim = max(0.0, float(np.max(lb - z)), float(np.max(z - ub)))
    tol = 1e-9 * (1 + np.maximum(np.abs(lb), np.abs(ub)))
    at_lb = z <= lb + tol
    at_ub = z >= ub - tol
    dual = np.where(at_lb & ~at_ub, np.minimum(g, 0.0), g)
    dual = np.where(at_ub & ~at_lb, np.maximum(dual, 0.0), dual)
    dual = np.where(at_lb & at_ub, 0.0, dual)
    return max(prim, float(np.abs(dual).max()) / scale)


def solve_on_active_set(H, f, lb, ub, z):
    """The optimum of ``min ½ zᵀHz + fᵀz`` with the bounds that ``z`` shows active (within
    1e-7 of the range) held fixed, the free entries by :func:`solve_refined` (``f`` may be
    extended precision). None when the free part is singular or the result leaves the
    bounds (by more than 1e-12 relative)."""
    tol = 1e-7 * (1 + (ub - lb))
    lo = z <= lb + tol
    hi = (z >= ub - tol) & ~lo
    fr = ~(lo | hi)
    out = np.where(lo, lb, np.where(hi, ub, 0.0)).astype(np.longdouble)
    if fr.any():
        ld = np.longdouble
        rhs = -(np.asarray(f, ld)[fr] + H[np.ix_(fr, ~fr)].astype(ld) @ out[~fr])
        try:
            out[fr] = solve_refined(H[np.ix_(fr, fr)], rhs)
        except (np.linalg.LinAlgError, ValueError):
            return None
    zz = np.asarray(out, dtype=float)
    if np.any(zz < lb - 1e-12 * (1 + abs(lb))) or np.any(zz > ub + 1e-12 * (1 + abs(ub))):
        return None
    return zz


class BoxQP:
    """The reference solver of ``min ½ zᵀHz + fᵀz, lb <= z <= ub``.

    OSQP at tight tolerance, then an exact solve on the active set it found (our own polish
    step), kept only if it satisfies the KKT conditions at least as well."""

    def __init__(self, H: np.ndarray, lb: np.ndarray, ub: np.ndarray):
        self.H, self.lb, self.ub = H, lb, ub
        n = H.shape[0]
        self._solver = osqp.OSQP()
        self._solver.setup(
            P=sp.csc_matrix(np.triu(H)), q=np.zeros(n), A=sp.identity(n, format="csc"),
            l=lb, u=ub, eps_abs=1e-11, eps_rel=1e-11, max_iter=200000, polishing=False,
            verbose=False,
        )

    def solve(self, f: np.ndarray) -> np.ndarray:
        """The box-constrained minimiser of ½ zᵀHz + fᵀz for the gradient ``f``."""
        self._solver.update(q=f)
        z = np.clip(self._solver.solve(raise_error=False).x, self.lb, self.ub)
        refined = self._refine(f, z)
        if refined is not None and kkt_residual(self.H, f, self.lb, self.ub, refined) <= \
                kkt_residual(self.H, f, self.lb, self.ub, z):
            return refined
        return z

    def _refine(self, f, z):
        """Solve the equality-constrained problem on the active set that ``z`` shows."""
        return solve_on_active_set(self.H, f, self.lb, self.ub, z)


def kkt_residual_general(H, f, G, lo, hi, z, lam) -> float:
    """Largest violation of the optimality conditions of ``min ½zᵀHz + fᵀz, lo <= Gz <= hi``
    at (z, λ) with ``Hz + f + Gᵀλ = 0``, λ_j >= 0 only at an upper side, <= 0 only at a lower
    side: stationarity relative to 1 + |f| + |H|(1 + |z|), primal violation and
    complementarity (|λ_j| times the distance to its side) absolutely."""
    z, lam = np.asarray(z, float), np.asarray(lam, float)
    g = G @ z
    scale = 1.0 + np.abs(f).max() + np.abs(H).max() * (1 + np.abs(z).max())
    stat = float(np.abs(H @ z + f + G.T @ lam).max()) / scale
    prim = max(0.0, float(np.max(lo - g, initial=0.0)), float(np.max(g - hi, initial=0.0)))
    with np.errstate(invalid="ignore"):
        dist = np.where(lam > 0, hi - g, np.where(lam < 0, g - lo, 0.0))
    side = np.isfinite(dist)
    comp = float(np.max(np.abs(lam[side]) * dist[side], initial=0.0))
    # a multiplier pushing on a side that is absent (a sign error): its size, as stationarity
    # (a solver's rounding leaves such multipliers of 1e-30 on one-sided rows)
    sign = float(np.max(np.abs(lam[~side]), initial=0.0))
    return max(stat, prim, comp / scale, sign / scale)


class GeneralQP:
    """The reference solver of ``min ½ zᵀHz + fᵀz, lo <= Gz <= hi`` (None: infeasible).

    OSQP at tight tolerance, then an exact solve of the KKT system on the active set its
    multipliers show, kept when it meets the optimality conditions at least as well. OSQP's
    adaptive step size can stall far from the optimum (residual 1e-4 after 400,000
    iterations on exact-L1 soft outputs, whose slack multipliers are a thousand times the
    moves'), where no active set is read off reliably: a solve that ends above
    ``ACCURATE`` is redone with a fixed step size, which converges there."""

    ACCURATE = 1e-10  # KKT residual (kkt_residual_general) below which no second solve runs

    def __init__(self, H: np.ndarray, G: np.ndarray):
        self.H, self.G = H, G
        self._solver = self._setup(adaptive=True)
        self.residual = 0.0

    def _setup(self, adaptive: bool, f=None, lo=None, hi=None):
        s = osqp.OSQP()
        m = self.G.shape[0]
        s.setup(
            P=sp.csc_matrix(np.triu(self.H)), q=np.zeros(self.H.shape[0]) if f is None else f,
            A=sp.csc_matrix(self.G), l=-np.inf * np.ones(m) if lo is None else lo,
            u=np.inf * np.ones(m) if hi is None else hi, eps_abs=1e-12, eps_rel=1e-12,
            eps_prim_inf=1e-9, eps_dual_inf=1e-9, max_iter=50000 if adaptive else 400000,
            adaptive_rho=adaptive, polishing=False, verbose=False,
        )
        return s

    def solve(self, f: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray | None:
        """The optimum for linear term ``f`` and sides ``lo``, ``hi`` (±inf: absent), or None
        when no point meets every row; ``residual`` receives its KKT residual."""
        self._solver.update(q=f, l=lo, u=hi)
        res = self._solver.solve(raise_error=False)
        if "infeasible" in str(res.info.status).lower():
            return None
        best = self._polished(f, lo, hi, res.x, res.y)
        if best[0] > self.ACCURATE:  # set up for these sides: OSQP sets its step per row type
            res = self._setup(adaptive=False, f=f, lo=lo, hi=hi).solve(raise_error=False)
            if "infeasible" not in str(res.info.status).lower() and res.x is not None and \
                    np.all(np.isfinite(res.x)):
                best = min(best, self._polished(f, lo, hi, res.x, res.y), key=lambda b: b[0])
        self.residual = best[0]
        if best[0] > 1e-8 and not self.feasible(lo, hi):
            return None  # OSQP may stop without a certificate: a linear program decides
        return best[1]

    def _polished(self, f, lo, hi, z, lam) -> tuple[float, np.ndarray]:
        """(KKT residual, point): OSQP's (z, lam) or the KKT solve on an active set read off
        them, whichever meets the optimality conditions best."""
        with np.errstate(all="ignore"):
            best = (kkt_residual_general(self.H, f, self.G, lo, hi, z, lam), z)
        if not np.isfinite(best[0]):
            best = (np.inf, z)
        g = self.G @ z
        near = np.maximum(1.0, np.abs(g))
        candidates = []
        for tol in (1e-7, 1e-9, 1e-5):  # active sets from the multipliers, then the sides
            scale = tol * (1 + np.abs(lam).max())
            candidates.append((lam > scale, lam < -scale))
            candidates.append((hi - g <= tol * near, (g - lo <= tol * near) & ~(hi - g <= tol * near)))
        for up, dn in candidates:
            r = self._refine(f, lo, hi, up & np.isfinite(hi), dn & np.isfinite(lo) & ~up)
            if r is not None:
                k = kkt_residual_general(self.H, f, self.G, lo, hi, *r)
                if k <= best[0]:
                    best = (k, r[0])
        return best

    def feasible(self, lo: np.ndarray, hi: np.ndarray) -> bool:
        """Whether some z meets every row (HiGHS on the feasibility linear program)."""
        A = np.vstack([self.G, -self.G])
        b = np.concatenate([hi, -lo])
        ok = np.isfinite(b)
        res = scipy.optimize.linprog(np.zeros(self.G.shape[1]), A_ub=A[ok], b_ub=b[ok],
                                     bounds=[(None, None)] * self.G.shape[1], method="highs")
        return res.status != 2

    def _refine(self, f, lo, hi, up, dn):
        """The KKT system on the rows ``up`` (at hi) and ``dn`` (at lo), reduced to a linearly
        independent subset of them (QR with column pivoting), or None when singular."""
        act = np.flatnonzero(up | dn)
        n = self.H.shape[0]
        if act.size:
            _, Rq, piv = scipy.linalg.qr(self.G[act].T, mode="economic", pivoting=True)
            d = np.abs(np.diag(Rq))
            rank = int(np.sum(d > 1e-10 * max(1.0, d.max())))
            act = np.sort(act[piv[:rank]])
        k = act.size
        b = np.where(up, hi, lo)[act]
        K = np.block([[self.H, self.G[act].T], [self.G[act], np.zeros((k, k))]])
        try:
            z = np.linalg.solve(K, np.concatenate([-f, b]))[:n]
        except np.linalg.LinAlgError:
            return None
        # multipliers of the right signs over all the given rows (with dependent rows they
        # are not unique): non-negative least squares on Hz + f + Gᵀλ = 0
        rows = np.flatnonzero(up | dn)
        lam_full = np.zeros(self.G.shape[0])
        if rows.size:
            sign = np.where(up[rows], 1.0, -1.0)
            mu, _ = scipy.optimize.nnls((self.G[rows] * sign[:, None]).T, -(self.H @ z + f),
                                        maxiter=50 * rows.size)
            lam_full[rows] = sign * mu
        return z, lam_full
