"""Condensing: the MPC over the horizon as one dense QP in the stacked moves.

Prediction (42)-(43): ``x(k+i) = Φ_i x(k) + Ψ_i ũ + Θ_i g̃``, i = 1..N. Cost (46)

    J = Σ_i ||C x(k+i) - w(k+i)||²_Q + Σ_i ||u(k+i-1) - u^d||²_R
      = ½ ũᵀ H ũ + (F1 x + F2 w̃ + F3 u^d + F4)ᵀ ũ + const,

with the errata of paper-notes applied: H = 2 Σ (Ψ_iᵀ CᵀQC Ψ_i + Π_iᵀ R Π_i) (R, not Q, in
the second term) and the affine term discretised with the model.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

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


def condense(model: DiscreteModel, N: int, Q: np.ndarray, R: np.ndarray) -> CondensedQP:
    """Build Φ, Ψ, Θg̃, H and F1..F4 for horizon ``N``."""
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
    H = 0.5 * (H + H.T)
    return CondensedQP(model, N, Q, R, Phi, Psi, Theta_g, H, F1, F2, F3, F4)
