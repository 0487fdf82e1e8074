"""High-accuracy reference solutions of the benchmark's instances, and the accuracy of a
solver's first moves against them.

The reference of an instance is the QP optimum on the best active set any solver found,
solved again in extended precision and checked against the KKT conditions (the explicit law
and the plain loop are held against the unconstrained optimum, which is what they compute).
"""

from __future__ import annotations

import numpy as np

from mpcgen.bench.sequences import Sequence
from mpcgen.laws import LawData, gradient_extended
from mpcgen.reference import kkt_residual, solve_on_active_set

OFF_TOL = 1e-6  # an instance whose first move is off by more (relative to the range) is "off"


def gradients(data: LawData, seq: Sequence) -> np.ndarray:
    """(n, nz) ``F1 x + F2 w̃ + F3 u^d + F4`` per instance, in extended precision."""
    return np.array([gradient_extended(data, x, w, ud) for x, w, ud in zip(seq.x, seq.w, seq.ud)])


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
            z = solve_on_active_set(H, f_ext[i], lb, ub, c[i])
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

