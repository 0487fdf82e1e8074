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
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from .discretise import DiscreteModel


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

    @property
    def nz(self) -> int:
        """Number of decision variables N·nu."""
        return self.H.shape[0]

    def gradient(self, x, w, ud) -> np.ndarray:
        """Linear term ``F1 x + F2 w̃ + F3 u^d + F4`` of the cost."""
        return self.F1 @ x + self.F2 @ w + self.F3 @ ud + self.F4

    def cost(self, u, x, w, ud) -> float:
        """``½ ũᵀHũ + fᵀũ`` (the constant term is left out)."""
        return float(0.5 * u @ self.H @ u + self.gradient(x, w, ud) @ u)

    def output_prediction(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``Yx`` (N·ny, nx), ``Yu`` (N·ny, N·nu), ``Yc`` (N·ny,): the predicted outputs
        y(k+1..k+N) stacked are ``Yx x + Yu ũ + Yc`` (feedthrough of the held last move at N)."""
        m, N = self.model, self.N
        nx, nu, ny = m.nx, m.nu, m.ny
        Yx = np.zeros((N * ny, nx))
        Yu = np.zeros((N * ny, N * nu))
        Yc = np.zeros(N * ny)
        for i in range(1, N + 1):
            rows, xr = slice((i - 1) * ny, i * ny), slice((i - 1) * nx, i * nx)
            Yx[rows] = m.C @ self.Phi[xr]
            Yu[rows] = m.C @ self.Psi[xr]
            Yc[rows] = m.C @ self.Theta_g[xr] + m.em
            if m.D is not None:
                j = min(i, N - 1)
                Yu[rows, j * nu : (j + 1) * nu] += m.D
        return Yx, Yu, Yc


def steady_state_map(model: DiscreteModel) -> tuple[np.ndarray, np.ndarray]:
    """``S`` (nx, ny), ``s0`` (nx,): ``x_s = S w + s0`` is the least-squares, minimum-norm
    steady state of the model whose output is w (``x = A x + B u + c``, ``y = w``)."""
    A, B, C, D = model.A, model.B, model.C, model.Dm
    nx = model.nx
    M = np.block([[A - np.eye(nx), B], [C, D]])
    Mp = np.linalg.pinv(M)[:nx]
    return Mp[:, nx:], Mp @ np.concatenate([-model.c, -model.em])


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
    Qx, S, Ru = C.T @ Q @ C, C.T @ Q @ D, R + D.T @ Q @ D
    try:
        P = scipy.linalg.solve_discrete_are(A, B, Qx, Ru, s=S)
    except (np.linalg.LinAlgError, ValueError) as e:
        raise ValueError(f"no stabilising solution of the discrete Riccati equation ({e})") from None
    if not np.all(np.isfinite(P)):
        raise ValueError("no stabilising solution of the discrete Riccati equation")
    Pt = P - Qx
    return 0.5 * (Pt + Pt.T)


def condense(model: DiscreteModel, N: int, Q: np.ndarray, R: np.ndarray,
             P: np.ndarray | None = None) -> CondensedQP:
    """Build Φ, Ψ, Θg̃, H and F1..F4 for horizon ``N``, with the terminal weight ``P``
    (the term ``‖x(k+N) - x_s‖²_P``) when given."""
    A, B, C, c = model.A, model.B, model.C, model.c
    nx, nu, ny = model.nx, model.nu, model.ny
    Phi = np.zeros((N * nx, nx))
    Psi = np.zeros((N * nx, N * nu))
    Theta_g = np.zeros(N * nx)
    Ai = np.eye(nx)
    g_acc = np.zeros(nx)
    AiB = [B]  # A^j B, j = 0..N-1
    for j in range(1, N):
        AiB.append(A @ AiB[-1])
    for i in range(1, N + 1):
        g_acc = A @ g_acc + c  # Σ_{j<i} A^j c
        Ai = A @ Ai
        rows = slice((i - 1) * nx, i * nx)
        Phi[rows] = Ai
        Theta_g[rows] = g_acc
        for j in range(i):  # u(k+j) reaches x(k+i) through A^{i-1-j} B
            Psi[rows, j * nu : (j + 1) * nu] = AiB[i - 1 - j]
    CQC = C.T @ Q @ C
    H = np.zeros((N * nu, N * nu))
    F1 = np.zeros((N * nu, nx))
    F2 = np.zeros((N * nu, N * ny))
    F3 = np.zeros((N * nu, nu))
    F4 = np.zeros(N * nu)
    for i in range(1, N + 1):
        rows = slice((i - 1) * nx, i * nx)
        Psi_i = Psi[rows]
        H += 2 * Psi_i.T @ CQC @ Psi_i
        H[(i - 1) * nu : i * nu, (i - 1) * nu : i * nu] += 2 * R  # Π_iᵀ R Π_i
        F1 += 2 * Psi_i.T @ CQC @ Phi[rows]
        F2[:, (i - 1) * ny : i * ny] = -2 * Psi_i.T @ C.T @ Q
        F3[(i - 1) * nu : i * nu] = -2 * R
        F4 += 2 * Psi_i.T @ CQC @ Theta_g[rows]
    qp = CondensedQP(model, N, Q, R, Phi, Psi, Theta_g, H, F1, F2, F3, F4, P)
    if model.D is not None:  # the output terms again, from the predicted outputs
        Yx, Yu, Yc = qp.output_prediction()
        Qb = np.kron(np.eye(N), Q)
        H = 2 * Yu.T @ Qb @ Yu
        for i in range(N):
            H[i * nu : (i + 1) * nu, i * nu : (i + 1) * nu] += 2 * R
        F1, F2, F4 = 2 * Yu.T @ Qb @ Yx, -2 * Yu.T @ Qb, 2 * Yu.T @ Qb @ Yc
    elif model.e is not None:  # ‖C x + e - w‖ = ‖C x - (w - e)‖
        F4 = F4 - F2 @ np.tile(model.e, N)
    if P is not None:
        S, s0 = steady_state_map(model)
        rows = slice((N - 1) * nx, N * nx)
        PsiP = Psi[rows].T @ P
        H = H + 2 * PsiP @ Psi[rows]
        F1 = F1 + 2 * PsiP @ Phi[rows]
        F2 = F2.copy()
        F2[:, (N - 1) * ny :] += -2 * PsiP @ S
        F4 = F4 + 2 * PsiP @ (Theta_g[rows] - s0)
    H = 0.5 * (H + H.T)
    return CondensedQP(model, N, Q, R, Phi, Psi, Theta_g, H, F1, F2, F3, F4, P)
