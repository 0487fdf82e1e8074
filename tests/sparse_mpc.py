"""An independent MPC reference for the tests: the problem in its sparse (state-space) form,
solved by Clarabel and polished on its active set.

The variables are the predicted states x_1..x_N and every move u_0..u_{N-1}; the dynamics
x_{i+1} = A x_i + B u_i + c and the move blocking (u_i = u_{i-1} inside a block) are
equality rows; input, rate and output bounds are inequality rows; a soft output bound has a
slack s >= 0 per output and step with cost rho s^2 + l1 s. Nothing here is shared with
mpcgen's condensing: it checks the condensed QP, the blocking matrix and the rows.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import clarabel
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla


@dataclass
class Problem:
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    c: np.ndarray
    N: int
    Q: np.ndarray
    R: np.ndarray
    u_min: np.ndarray
    u_max: np.ndarray
    Rd: np.ndarray | None = None
    du_min: np.ndarray | None = None
    du_max: np.ndarray | None = None
    y_min: np.ndarray | None = None
    y_max: np.ndarray | None = None
    blocks: tuple[int, ...] | None = None
    y_soft: np.ndarray | None = None  # (ny,) bool
    soft_weight: float = 0.0
    soft_l1: float = 0.0
    x_rows: list | None = None  # [(Ax, lb, ub, steps)] hard state rows on steps 1..N


def _kkt_solve(K: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """The KKT system by a sparse LU (SuperLU); a least-squares solve where the active rows
    are dependent and the LU is singular."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", spla.MatrixRankWarning)
        x = spla.spsolve(sp.csc_matrix(K), rhs)
    if np.all(np.isfinite(x)) and np.linalg.norm(K @ x - rhs) <= 1e-9 * (1 + np.linalg.norm(rhs)):
        return x
    return np.linalg.lstsq(K, rhs, rcond=1e-14)[0]


def solve(p: Problem, x0, w, ud, u_prev) -> np.ndarray | None:
    """The optimal moves (N, nu), or None when Clarabel finds the problem infeasible."""
    nx, nu, ny, N = p.A.shape[0], p.B.shape[1], p.C.shape[0], p.N
    soft = np.zeros(ny, bool) if p.y_soft is None else np.asarray(p.y_soft, bool)
    ns = int(soft.sum()) * N if p.y_min is not None else 0
    n = N * nx + N * nu + ns
    X = lambda i: slice((i - 1) * nx, i * nx)
    U = lambda i: slice(N * nx + i * nu, N * nx + (i + 1) * nu)
    Pm = np.zeros((n, n))
    q = np.zeros(n)
    w = np.asarray(w).reshape(N, ny)
    for i in range(1, N + 1):
        Pm[X(i), X(i)] += 2 * p.C.T @ p.Q @ p.C
        q[X(i)] += -2 * p.C.T @ p.Q @ w[i - 1]
    for i in range(N):
        Pm[U(i), U(i)] += 2 * p.R
        q[U(i)] += -2 * p.R @ ud
    if p.Rd is not None:
        for i in range(N):
            Pm[U(i), U(i)] += 2 * p.Rd
            if i == 0:
                q[U(0)] += -2 * p.Rd @ u_prev
            else:
                Pm[U(i - 1), U(i - 1)] += 2 * p.Rd
                Pm[U(i), U(i - 1)] += -2 * p.Rd
                Pm[U(i - 1), U(i)] += -2 * p.Rd
    for k in range(ns):
        Pm[N * nx + N * nu + k, N * nx + N * nu + k] = 2 * p.soft_weight
        q[N * nx + N * nu + k] = p.soft_l1
    eq, beq, ineq, hi = [], [], [], []  # rows: eq z = beq; ineq z <= hi

    def row():
        return np.zeros(n)

    for i in range(N):  # x_{i+1} - A x_i - B u_i = c (+ A x0 at i = 0)
        for j in range(nx):
            r = row()
            r[X(i + 1)][j] = 1.0
            r[U(i)] -= p.B[j]
            if i > 0:
                r[X(i)] -= p.A[j]
            eq.append(r)
            beq.append(p.c[j] + (p.A[j] @ x0 if i == 0 else 0.0))
    if p.blocks is not None:
        starts = set(np.cumsum((0,) + tuple(p.blocks[:-1])).tolist())
        for i in range(1, N):
            if i not in starts:
                for a in range(nu):
                    r = row()
                    r[U(i)][a], r[U(i - 1)][a] = 1.0, -1.0
                    eq.append(r)
                    beq.append(0.0)

    def bound(r, lo, up):
        if np.isfinite(up):
            ineq.append(r)
            hi.append(up)
        if np.isfinite(lo):
            ineq.append(-r)
            hi.append(-lo)

    for i in range(N):
        for a in range(nu):
            r = row()
            r[U(i)][a] = 1.0
            bound(r, p.u_min[a], p.u_max[a])
            if p.du_min is not None:
                r = row()
                r[U(i)][a] = 1.0
                if i > 0:
                    r[U(i - 1)][a] = -1.0
                bound(r, p.du_min[a] + (u_prev[a] if i == 0 else 0), p.du_max[a] + (u_prev[a] if i == 0 else 0))
    k = 0
    if p.y_min is not None:
        for i in range(1, N + 1):
            for j in range(ny):
                r = row()
                r[X(i)] = p.C[j]
                if soft[j]:
                    s_idx = N * nx + N * nu + k
                    k += 1
                    ru, rl = r.copy(), -r
                    ru[s_idx] = -1.0
                    rl[s_idx] = -1.0
                    if np.isfinite(p.y_max[j]):
                        ineq.append(ru)
                        hi.append(p.y_max[j])
                    if np.isfinite(p.y_min[j]):
                        ineq.append(rl)
                        hi.append(-p.y_min[j])
                    r2 = row()
                    r2[s_idx] = -1.0  # s >= 0
                    ineq.append(r2)
                    hi.append(0.0)
                else:
                    bound(r, p.y_min[j], p.y_max[j])
    for Ax, lb, ub, steps in p.x_rows or ():
        for i in steps:
            for j in range(Ax.shape[0]):
                r = row()
                r[X(i)] = Ax[j]
                bound(r, lb[j], ub[j])
    Aeq, Ain = np.array(eq), np.array(ineq)
    Acl = sp.csc_matrix(np.vstack([Aeq, Ain]))
    b = np.concatenate([beq, hi])
    st = clarabel.DefaultSettings()
    st.verbose = False
    st.tol_gap_abs = st.tol_gap_rel = st.tol_feas = 1e-12
    st.tol_ktratio = 1e-10
    cones = [clarabel.ZeroConeT(len(eq)), clarabel.NonnegativeConeT(len(ineq))]
    sol = clarabel.DefaultSolver(sp.csc_matrix(np.triu(Pm)), q, Acl, b, cones, st).solve()
    if str(sol.status) not in ("Solved", "AlmostSolved"):
        return None
    z = np.array(sol.x)
    hi = np.array(hi)
    # polish: the KKT system of the rows Clarabel leaves active, corrected row by row (add
    # the most violated row, or drop the most negative multiplier) until it is optimal
    act = set(np.flatnonzero(Ain @ z >= hi - 1e-7 * (1 + np.abs(hi))).tolist())
    scale = 1 + np.abs(q).max()
    for _ in range(200):
        rows = sorted(act)
        Ae = np.vstack([Aeq, Ain[rows]])
        K = np.block([[Pm, Ae.T], [Ae, np.zeros((Ae.shape[0], Ae.shape[0]))]])
        sol_k = _kkt_solve(K, np.concatenate([-q, beq, hi[rows]]))
        zp, lam = sol_k[:n], sol_k[n + len(eq):]
        viol = Ain @ zp - hi - 1e-10 * (1 + np.abs(hi))
        if viol.max() > 0:
            act.add(int(np.argmax(viol)))
        elif lam.size and lam.min() < -1e-9 * scale:
            act.discard(rows[int(np.argmin(lam))])
        else:
            z = zp
            break
    return z[N * nx:N * nx + N * nu].reshape(N, nu)
