"""High-accuracy reference solutions of the benchmark's instances, and the accuracy of a
solver's first moves against them.

The reference of an instance is the QP optimum on the best active set any solver found,
solved again in extended precision and checked against the KKT conditions (the explicit law
and the plain loop are held against the unconstrained optimum, which is what they compute).
"""

from __future__ import annotations

import numpy as np

from ..laws import LawData, kkt_residual, solve_refined
from .sequences import Sequence

OFF_TOL = 1e-6  # an instance whose first move is off by more (relative to the range) is "off"


def gradients(data: LawData, seq: Sequence) -> np.ndarray:
    """(n, nz) ``F1 x + F2 w̃ + F3 u^d + F4`` per instance, in extended precision."""
    q, ld = data.qp, np.longdouble
    return (seq.x.astype(ld) @ q.F1.T.astype(ld) + seq.w.astype(ld) @ q.F2.T.astype(ld)
            + seq.ud.astype(ld) @ q.F3.T.astype(ld) + q.F4.astype(ld))


def _on_active_set(data: LawData, f_ext: np.ndarray, z: np.ndarray):
    """The optimum with the bounds ``z`` shows active held fixed, in extended precision."""
    H, lb, ub = data.qp.H, data.lb, data.ub
    tol = 1e-7 * (1 + (ub - lb))
    lo = z <= lb + tol
    hi = (z >= ub - tol) & ~lo
    fr = ~(lo | hi)
    out = np.where(lo, lb, np.where(hi, ub, 0.0)).astype(np.longdouble)
    if fr.any():
        rhs = -(f_ext[fr] + H[np.ix_(fr, ~fr)].astype(np.longdouble) @ out[~fr])
        try:
            out[fr] = solve_refined(H[np.ix_(fr, fr)], rhs).astype(np.longdouble)
        except (np.linalg.LinAlgError, ValueError):
            return None
    zz = np.asarray(out, dtype=float)
    if np.any(zz < lb - 1e-12 * (1 + abs(lb))) or np.any(zz > ub + 1e-12 * (1 + abs(ub))):
        return None
    return zz


def reference_plans(data: LawData, f_ext: np.ndarray, candidates: list[np.ndarray]):
    """Per instance, the KKT-best of the candidate plans re-solved on their active sets.
    Returns the plans (n, nz) and their KKT residuals (n,)."""
    n = f_ext.shape[0]
    H, lb, ub = data.qp.H, data.lb, data.ub
    plans, res = np.zeros((n, data.nz)), np.full(n, np.inf)
    for i in range(n):
        f = np.asarray(f_ext[i], dtype=float)
        seen = []
        for c in candidates:
            if c is None:
                continue
            z = _on_active_set(data, f_ext[i], c[i])
            if z is None or any(np.array_equal(z, s) for s in seen):
                continue
            seen.append(z)
            r = kkt_residual(H, f, lb, ub, z)
            if r < res[i]:
                plans[i], res[i] = z, r
    return plans, res


def accuracy(u: np.ndarray, u_ref: np.ndarray, span: np.ndarray) -> dict:
    """Errors of first moves ``u`` (n, nu) against ``u_ref``: absolute (input units) and
    relative to the input range."""
    err = np.abs(np.asarray(u, float) - u_ref)
    rel = (err / span).max(axis=1)
    return {
        "max_abs": float(err.max()), "max_rel": float(rel.max()),
        "p99_rel": float(np.percentile(rel, 99)), "mean_rel": float(rel.mean()),
        "frac_off": float(np.mean(rel > OFF_TOL)), "off_tol_rel": OFF_TOL,
        "max_abs_per_input": [float(e) for e in err.max(axis=0)],
    }

