"""Condensing: the MPC over the horizon as one dense QP in the stacked moves.

Prediction (42)-(43): ``x(k+i) = Φ_i x(k) + Ψ_i ũ + Θ_i g̃``, i = 1..N. Cost (46)

    J = Σ_i ||C x(k+i) - w(k+i)||²_Q + Σ_i ||u(k+i-1) - u^d||²_R
      = ½ ũᵀ H ũ + (F1 x + F2 w̃ + F3 u^d + F4)ᵀ ũ + const,

with the paper's errata corrected (docs/paper.md): H = 2 Σ (Ψ_iᵀ CᵀQC Ψ_i + Π_iᵀ R Π_i) (R, not Q, in
the second term) and the affine term discretised with the model.

A model with feedthrough predicts ``y(k+i) = C x(k+i) + D u(k+min(i, N-1)) + e`` (the last
move held at step N), and an optional terminal term ``‖x(k+N) - x_s‖²_P`` is added, with
``x_s = S w(k+N) + s0`` the steady state whose output is the last reference (the least-squares,
minimum-norm solution of ``x = A x + B u + c``, ``C x + D u + e = w``). For ``terminal =
"dare"``, ``P = P_∞ - CᵀQC`` with ``P_∞`` the discrete Riccati solution of the output-weighted
problem, so that x(k+N) is weighted by ``P_∞`` in all: with D = 0 and a consistent reference,
the horizon-N cost is then the infinite-horizon cost and the unconstrained first move is the
LQR's.

Every product, the pseudo-inverse and the Riccati solution are computed by :mod:`mpcgen.exact`
(exactly, rounded once), so the matrices do not depend on the BLAS kernel; sums of two
rounded terms are IEEE additions, the same everywhere.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from mpcgen.discretise import DiscreteModel
from mpcgen.exact import dare, mul, pinv


@dataclass(frozen=True)
class CondensedQP:
    """Matrices of the condensed problem for horizon ``N``.

    ``Phi`` is (N·nx, nx), ``Psi`` (N·nx, N·nu), ``Theta_g`` (N·nx,) = Θ g̃ (the affine
    term's contribution to the predicted states), ``H`` (N·nu, N·nu), ``F1`` (N·nu, nx),
    ``F2`` (N·nu, N·ny), ``F3`` (N·nu, nu), ``F4`` (N·nu,).
    """

    model: DiscreteModel
    N: int
    Q: np.ndarray
    R: np.ndarray
    Phi: np.ndarray
    Psi: np.ndarray
    Theta_g: np.ndarray
    H: np.ndarray
    F1: np.ndarray
    F2: np.ndarray
    F3: np.ndarray
    F4: np.ndarray
    P: np.ndarray | None = None  # the terminal weight, None without a terminal term
    F5: np.ndarray | None = None  # (N·nu, nu): the previous input's term, with a weight Rd
    # move blocking: the moves are T v over the free moves v (N·nu, nb·nu); Psi, H, F1..F5
    # are then over v (their N·nu above reads nb·nu). None: every move free (T = I)
    T: np.ndarray | None = None

    def expand(self, v) -> np.ndarray:
        """The N·nu moves of the variables v (T v; v itself without blocking)."""
        v = np.asarray(v)
        return v if self.T is None else self.T @ v

    def move_rows(self, i: int) -> np.ndarray:
        """(nu, nz): move i of the horizon over the QP's variables."""
        nu = self.model.nu
        if self.T is not None:
            return self.T[i * nu:(i + 1) * nu]
        S = np.zeros((nu, self.nz))
        S[:, i * nu:(i + 1) * nu] = np.eye(nu)
        return S

    @property
    def nz(self) -> int:
        """Number of decision variables N·nu."""
        return self.H.shape[0]

    def gradient(self, x, w, ud, u_prev=None) -> np.ndarray:
        """Linear term ``F1 x + F2 w̃ + F3 u^d + F4 (+ F5 u_prev with Rd)`` of the cost."""
        f = self.F1 @ x + self.F2 @ w + self.F3 @ ud + self.F4
        return f if self.F5 is None else f + self.F5 @ np.ravel(u_prev)

    def cost(self, u, x, w, ud) -> float:
        """``½ ũᵀHũ + fᵀũ`` (the constant term is left out)."""
        return float(0.5 * u @ self.H @ u + self.gradient(x, w, ud) @ u)

    def output_prediction(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``Yx`` (N·ny, nx), ``Yu`` (N·ny, N·nu), ``Yc`` (N·ny,): the predicted outputs
        y(k+1..k+N) stacked are ``Yx x + Yu ũ + Yc`` (feedthrough of the held last move at N)."""
        m, N = self.model, self.N
        nx, nu, ny = m.nx, m.nu, m.ny
        Yx = np.zeros((N * ny, nx))
        Yu = np.zeros((N * ny, self.Psi.shape[1]))
        Yc = np.zeros(N * ny)
        for i in range(1, N + 1):
            rows, xr = slice((i - 1) * ny, i * ny), slice((i - 1) * nx, i * nx)
            Yx[rows] = mul(m.C, self.Phi[xr])
            Yu[rows] = mul(m.C, self.Psi[xr])
            Yc[rows] = mul(m.C, self.Theta_g[xr]) + m.em
            if m.D is not None:
                j = min(i, N - 1)
                if self.T is None:
                    Yu[rows, j * nu : (j + 1) * nu] += m.D
                else:
                    Yu[rows] += mul(m.D, self.move_rows(j))
        return Yx, Yu, Yc


def steady_state_map(model: DiscreteModel, nd: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """``S`` (nx, ny), ``s0`` (nx,): ``x_s = S w + s0`` is the least-squares, minimum-norm
    steady state of the model whose output is w (``x = A x + B u + c``, ``y = w``). With
    ``nd`` disturbance states last (an observer's, constant), the steady state of the
    model's own states for the current disturbance: ``x_s = S w + Sd d + s0``
    (:func:`disturbance_steady_state`); S and s0 are then those of the model's states
    (zero rows for the disturbances)."""
    A, B, C, D = model.A, model.B, model.C, model.Dm
    nx = model.nx - nd
    M = np.block([[A[:nx, :nx] - np.eye(nx), B[:nx]], [C[:, :nx], D]])
    Mp = pinv(M)[:nx]
    S, s0 = Mp[:, nx:], mul(Mp, np.concatenate([-model.c[:nx], -model.em]))
    if nd:
        S, s0 = np.vstack([S, np.zeros((nd, S.shape[1]))]), np.concatenate([s0, np.zeros(nd)])
    return S, s0


def disturbance_steady_state(model: DiscreteModel, nd: int) -> np.ndarray:
    """``Sx`` (nx, nx): the current state's share of the steady state x_s (nonzero only in
    the columns of the ``nd`` disturbance states: x = A x + B u + A_d d + c, C x + D u +
    C_d d = w)."""
    A, B, C, D = model.A, model.B, model.C, model.Dm
    n, nx = model.nx - nd, model.nx
    Sx = np.zeros((nx, nx))
    if nd:
        M = np.block([[A[:n, :n] - np.eye(n), B[:n]], [C[:, :n], D]])
        Mp = pinv(M)[:n]
        Sx[:n, n:] = -mul(Mp, np.vstack([A[:n, n:], C[:, n:]]))
    return Sx


def dare_terminal_weight(model: DiscreteModel, Q: np.ndarray, R: np.ndarray) -> np.ndarray:
    """``P_∞ - CᵀQC``: the terminal weight of ``terminal = "dare"``, from the discrete
    Riccati equation of the output-weighted problem (state weight CᵀQC, input weight
    R + DᵀQD, cross term CᵀQD).

    Raises
    ------
    ValueError
        When the equation has no stabilising solution (e.g. (A, B) not stabilisable).
    """
    A, B, C, D = model.A, model.B, model.C, model.Dm
    Qx, S, Ru = mul(C.T, Q, C), mul(C.T, Q, D), R + mul(D.T, Q, D)
    try:  # scipy's solution says whether there is one; exact.dare gives its bytes
        P = scipy.linalg.solve_discrete_are(A, B, Qx, Ru, s=S)
        if not np.all(np.isfinite(P)):
            raise ValueError("not finite")
        P = dare(A, B, Qx, Ru, S)
    except (np.linalg.LinAlgError, ValueError) as e:
        raise ValueError(f"no stabilising solution of the discrete Riccati equation ({e})") from None
    Pt = P - Qx
    return 0.5 * (Pt + Pt.T)


def blocking_matrix(blocks, nu: int) -> np.ndarray:
    """``T`` (N·nu, nb·nu): move i of the horizon is the free move of the block holding step
    i (``blocks``: the blocks' lengths, in steps)."""
    N, nb = sum(blocks), len(blocks)
    T = np.zeros((N * nu, nb * nu))
    i = 0
    for b, length in enumerate(blocks):
        for _ in range(length):
            T[i * nu:(i + 1) * nu, b * nu:(b + 1) * nu] = np.eye(nu)
            i += 1
    return T


def condense(model: DiscreteModel, N: int, Q: np.ndarray, R: np.ndarray,
             P: np.ndarray | None = None, Rd: np.ndarray | None = None,
             blocks: tuple[int, ...] | None = None, nd: int = 0) -> CondensedQP:
    """Build Φ, Ψ, Θg̃, H and F1..F4 for horizon ``N``, with the terminal weight ``P``
    (the term ``‖x(k+N) - x_s‖²_P``) when given; with a rate weight ``Rd`` the cost gains
    Σ_{i=0..N-1} ‖u(k+i) - u(k+i-1)‖²_Rd (u(k-1) the previous input): H gets 2 Dᵀ(I⊗Rd)D
    (D the move differences) and F5 = -2 Rd on the first move."""
    A, B, C, c = model.A, model.B, model.C, model.c
    nx, nu, ny = model.nx, model.nu, model.ny
    Phi = np.zeros((N * nx, nx))
    Psi = np.zeros((N * nx, N * nu))
    Theta_g = np.zeros(N * nx)
    Ai = np.eye(nx)
    g_acc = np.zeros(nx)
    AiB = [B]  # A^j B, j = 0..N-1
    for j in range(1, N):
        AiB.append(mul(A, AiB[-1]))
    for i in range(1, N + 1):
        g_acc = mul(A, g_acc) + c  # Σ_{j<i} A^j c
        Ai = mul(A, Ai)
        rows = slice((i - 1) * nx, i * nx)
        Phi[rows] = Ai
        Theta_g[rows] = g_acc
        for j in range(i):  # u(k+j) reaches x(k+i) through A^{i-1-j} B
            Psi[rows, j * nu : (j + 1) * nu] = AiB[i - 1 - j]
    # Σ_i Ψ_iᵀ CᵀQC X_i = Ψᵀ (I ⊗ CᵀQC) X: each sum over the horizon exact, rounded once
    CQC_N = np.kron(np.eye(N), mul(C.T, Q, C))
    H = 2 * mul(Psi.T, CQC_N, Psi)
    F1 = 2 * mul(Psi.T, CQC_N, Phi)
    F2 = -2 * mul(Psi.T, np.kron(np.eye(N), mul(C.T, Q)))
    F3 = np.zeros((N * nu, nu))
    F4 = 2 * mul(Psi.T, CQC_N, Theta_g)
    for i in range(N):
        H[i * nu : (i + 1) * nu, i * nu : (i + 1) * nu] += 2 * R  # Π_iᵀ R Π_i
        F3[i * nu : (i + 1) * nu] = -2 * R
    qp = CondensedQP(model, N, Q, R, Phi, Psi, Theta_g, H, F1, F2, F3, F4, P)
    if model.D is not None:  # the output terms again, from the predicted outputs
        Yx, Yu, Yc = qp.output_prediction()
        Qb = np.kron(np.eye(N), Q)
        H = 2 * mul(Yu.T, Qb, Yu)
        for i in range(N):
            H[i * nu : (i + 1) * nu, i * nu : (i + 1) * nu] += 2 * R
        F1, F2, F4 = 2 * mul(Yu.T, Qb, Yx), -2 * mul(Yu.T, Qb), 2 * mul(Yu.T, Qb, Yc)
    elif model.e is not None:  # ‖C x + e - w‖ = ‖C x - (w - e)‖
        F4 = F4 - mul(F2, np.tile(model.e, N))
    if P is not None:
        S, s0 = steady_state_map(model, nd)
        rows = slice((N - 1) * nx, N * nx)
        PsiP = mul(Psi[rows].T, P)
        H = H + 2 * mul(PsiP, Psi[rows])
        F1 = F1 + 2 * mul(PsiP, Phi[rows] - disturbance_steady_state(model, nd) if nd else Phi[rows])
        F2 = F2.copy()
        F2[:, (N - 1) * ny :] += -2 * mul(PsiP, S)
        F4 = F4 + 2 * mul(PsiP, Theta_g[rows] - s0)
    F5 = None
    if Rd is not None:
        Dm = np.eye(N * nu) - np.eye(N * nu, k=-nu)
        H = H + 2 * mul(Dm.T, np.kron(np.eye(N), Rd), Dm)
        F5 = np.zeros((N * nu, nu))
        F5[:nu] = -2 * Rd
    H = 0.5 * (H + H.T)
    if blocks is not None:  # the cost over the free moves v, u = T v (exact: J is quadratic in u)
        T = blocking_matrix(blocks, nu)
        H, Psi = mul(T.T, H, T), mul(Psi, T)
        F1, F2, F3, F4 = mul(T.T, F1), mul(T.T, F2), mul(T.T, F3), mul(T.T, F4)
        F5 = None if F5 is None else mul(T.T, F5)
        return CondensedQP(model, N, Q, R, Phi, Psi, Theta_g, 0.5 * (H + H.T), F1, F2, F3, F4, P,
                           F5, T)
    return CondensedQP(model, N, Q, R, Phi, Psi, Theta_g, H, F1, F2, F3, F4, P, F5)


@dataclass(frozen=True)
class ConstraintRows:
    """The QP's inequality rows ``lo <= G z <= hi`` over z = [moves (N·nu); slacks].

    ``lo = lo0 + E q`` and ``hi = hi0 + E q`` with q = [x; u(k-1)]; ``lo0 = base + off``
    where ``base`` is the configured bound of the row (u_min, du_min, y_min or a
    constraint's lb, ±inf when absent) and ``off`` a constant of the model (the affine
    term's share). Rows, in order: input bounds (move i, input a at i·nu + a), rate bounds
    (same order), output bounds (step i = 1..N, output j), then the constraint tables (per
    table, per step, per row; a soft row becomes one row per finite side, with its own
    slack, whose cost is ρ s²). ``kind`` names the row's group: 0 input, 1 rate, 2 output,
    3 table; ``comp`` the input/output/table row; ``nxt[r]`` the row of the same
    constraint one step later (r itself at its last step), for the shifted warm start.
    ``step[r]`` is the predicted state a row reads (-1: none, input and rate rows) and each
    row is ``G[r] = Xc[r] Ψ_step + U[r]`` over the moves (Ψ_0 = 0): ``Xc`` (m, nx) its state
    coefficients, ``U`` (m, N·nu) its direct dependence on the moves, so that G z can be
    evaluated from the states x(k+i) predicted from x = 0 by the model.
    """

    G: np.ndarray  # (m, nz)
    E: np.ndarray  # (m, nx + nu)
    off: np.ndarray  # (m,)
    lo_base: np.ndarray
    hi_base: np.ndarray
    kind: np.ndarray
    comp: np.ndarray
    nxt: np.ndarray
    slack_weight: np.ndarray  # (n_slack,) ρ of each slack: Hessian entry 2ρ
    slack_linear: np.ndarray | None = None  # (n_slack,) L1 weight of each slack: gradient entry
    step: np.ndarray | None = None  # (m,) the predicted state each row reads, -1: none
    Xc: np.ndarray | None = None  # (m, nx)
    U: np.ndarray | None = None  # (m, N·nu)

    @property
    def m(self) -> int:
        """Number of rows."""
        return self.G.shape[0]

    @property
    def lo0(self) -> np.ndarray:
        """Lower sides before the state's share: ``lo_base + off``."""
        return self.lo_base + self.off

    @property
    def hi0(self) -> np.ndarray:
        """Upper sides before the state's share: ``hi_base + off``."""
        return self.hi_base + self.off

    def bounds(self, x, u_prev) -> tuple[np.ndarray, np.ndarray]:
        """``lo, hi`` of the rows for state x and previous input u_prev."""
        q = np.concatenate([np.ravel(x), np.ravel(u_prev)])
        e = self.E @ q
        return self.lo0 + e, self.hi0 + e


def constraint_rows(spec, qp: CondensedQP) -> ConstraintRows:
    """The inequality rows of controller ``spec`` (see :class:`ConstraintRows`)."""
    m_ = qp.model
    nx, nu, ny, N = m_.nx, m_.nu, m_.ny, qp.N
    nzm = qp.nz  # N nu, or nb nu with move blocking
    rows = []  # (G row over moves, slack coefficient or None, E row, off, lo, hi, kind, comp, key,
    #          step, state coefficients or None, direct row over the moves)

    def pred(i):  # x(k+i) = P z + Px x + p0
        if i == 0:
            return np.zeros((nx, nzm)), np.eye(nx), np.zeros(nx)
        r = slice((i - 1) * nx, i * nx)
        return qp.Psi[r], qp.Phi[r], qp.Theta_g[r]

    sel = qp.move_rows
    # with move blocking, the input and rate rows of a block's first step only (the others
    # repeat them, or are zero)
    starts = list(range(N)) if qp.T is None else [int(v) for v in np.cumsum((0,) + spec.move_blocks[:-1])]
    for i in starts:
        for a in range(nu):
            rows.append((sel(i)[a], None, np.zeros(nx + nu), 0.0, spec.u_min[a], spec.u_max[a], 0, a,
                         (0, a), i, None, sel(i)[a]))
    if spec.du_min is not None:
        for i in starts:
            D = sel(i) - (sel(i - 1) if i > 0 else 0)
            for a in range(nu):
                e = np.zeros(nx + nu)
                if i == 0:
                    e[nx + a] = 1.0
                rows.append((D[a], None, e, 0.0, spec.du_min[a], spec.du_max[a], 1, a, (1, a), i,
                             None, D[a]))
    n_slack = 0
    weights, linear = [], []
    soft_y = []  # slacks of the soft outputs, whose sign rows follow the tables
    if spec.y_min is not None:
        Yx, Yu, Yc = qp.output_prediction()  # with the feedthrough of a model with D
        for i in range(1, N + 1):
            for j in range(ny):
                r = (i - 1) * ny + j
                e = np.concatenate([-Yx[r], np.zeros(nu)])
                direct = np.zeros(nzm)
                if m_.D is not None:
                    direct = m_.D[j] @ sel(min(i, N - 1))
                more = (i, m_.C[j], direct)
                if spec.y_soft is None or not spec.y_soft[j]:
                    rows.append((Yu[r], None, e, -Yc[r], spec.y_min[j], spec.y_max[j], 2, j, (2, j),
                                 *more))
                    continue
                # a soft output: one slack s >= 0 per step moves both sides (rho s^2 + l1 s);
                # the row keeps its kind (the setter of y bounds moves its sides)
                s = n_slack
                n_slack += 1
                weights.append(spec.soft_weight)
                linear.append(spec.soft_l1)
                soft_y.append(s)
                rows.append((Yu[r], (s, -1.0), e, -Yc[r], -np.inf, spec.y_max[j], 2, j, (2, j, 1),
                             *more))
                rows.append((Yu[r], (s, 1.0), e, -Yc[r], spec.y_min[j], np.inf, 2, j, (2, j, -1),
                             *more))
    for t, c in enumerate(spec.constraints):
        for i in c.steps:
            P, Px, p0 = pred(i)
            Gu = mul(c.Au, sel(i)) if i < N else np.zeros((c.Ax.shape[0], nzm))  # Au = 0 on step N
            Gm = mul(c.Ax, P) + Gu
            for r in range(c.Ax.shape[0]):
                e = np.concatenate([-mul(c.Ax, Px)[r], np.zeros(nu)])
                off = -mul(c.Ax, p0)[r]
                key = (3, t, r)
                more = (c.Ax[r], Gu[r])
                if c.soft is None:
                    rows.append((Gm[r], None, e, off, c.lb[r], c.ub[r], 3, r, key, i, *more))
                    continue
                s = n_slack
                n_slack += 1
                weights.append(c.soft)
                linear.append(0.0)
                if np.isfinite(c.ub[r]):
                    rows.append((Gm[r], (s, -1.0), e, off, -np.inf, c.ub[r], 3, r, key + (1,), i,
                                 *more))
                if np.isfinite(c.lb[r]):
                    rows.append((Gm[r], (s, 1.0), e, off, c.lb[r], np.inf, 3, r, key + (-1,), i,
                                 *more))
    for s in soft_y:  # s >= 0 (an L1 weight would otherwise pay a negative slack)
        rows.append((np.zeros(nzm), (s, 1.0), np.zeros(nx + nu), 0.0, 0.0, np.inf, 4, s, (4, s), -1,
                     None, np.zeros(nzm)))
    m = len(rows)
    G = np.zeros((m, nzm + n_slack))
    for k, row in enumerate(rows):
        G[k, :nzm] = row[0]
        if row[1] is not None:
            G[k, nzm + row[1][0]] = row[1][1]
    # the same constraint one step later (slacks: the slack of the same table row)
    where = {(row[8], row[9]): k for k, row in enumerate(rows)}
    nxt = np.array([where.get((row[8], row[9] + 1), k) for k, row in enumerate(rows)], dtype=int)
    return ConstraintRows(
        G=G, E=np.array([r[2] for r in rows]).reshape(m, nx + nu),
        off=np.array([r[3] for r in rows], float), lo_base=np.array([r[4] for r in rows], float),
        hi_base=np.array([r[5] for r in rows], float), kind=np.array([r[6] for r in rows], int),
        comp=np.array([r[7] for r in rows], int), nxt=nxt, slack_weight=np.array(weights, float),
        slack_linear=np.array(linear, float),
        step=np.array([-1 if r[10] is None else r[9] for r in rows], int).reshape(m),
        Xc=np.array([np.zeros(nx) if r[10] is None else r[10] for r in rows]).reshape(m, nx),
        U=np.array([r[11] for r in rows]).reshape(m, nzm),
    )
