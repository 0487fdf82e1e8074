"""The reference's share of the unconstrained plan by a backward pass (LQ tracking).

The unconstrained plan of a general controller is ``z = K [x; w̃; u^d; u_prev] + k0``. Its
reference part ``K_w w̃`` is N·nu × N·ny: dense, O(N²) per solve. The same numbers come from
the time-varying LQ problem behind the condensed QP (its cost with x, u^d, u_prev and the
model's constants at zero, which the other columns of K and k0 carry):

    min Σ_{i=1..N} ‖C x_i − w_i‖²_Q + Σ_{i=0..N-1} (‖u_i‖²_R + ‖u_i − u_{i−1}‖²_Rd)
        + ‖x_N − S w_N‖²_P,      x_{i+1} = A x_i + B u_i,  x_0 = 0,  u_{−1} = 0,

over the state ξ = [x; u_{−1}] (ξ = x without a rate weight), ξ_{i+1} = Â ξ_i + B̂ u_i. With
the value function V_i(ξ) = ξᵀP_iξ + 2 s_iᵀξ: the gains K_i and H_i = (R + Rd + B̂ᵀP_{i+1}B̂)⁻¹
depend on the model and weights only (computed here, backwards from P_N = C'QC + P), and per
solve

    s_N = −(CᵀQ + P S) w_N,    b_i = B̂ᵀ s_{i+1},   k_i = H_i b_i,
    s_i = Âᵀ s_{i+1} − K_iᵀ b_i − CᵀQ w_i           (i = N−1 .. 1),
    u_i = −K_i ξ_i − k_i,      ξ_{i+1} = Â ξ_i + B̂ u_i   (i = 0 .. N−1, ξ_0 = 0):

O(N (nx + nu)²) per solve. A model with feedthrough D has no such pass here (its held last
move at step N couples x_N and u_{N−1}): those controllers keep the dense K_w.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mpcgen.condense import steady_state_map
from mpcgen.exact import inv, mul
from mpcgen.laws import LawData

# Largest difference between the pass's K_w and the condensed one (by H⁻¹), relative to the
# largest entry of K_w, for the pass to be used: both are exact up to rounding, and the
# condensed one's rounding grows with κ(H).
AGREEMENT = 1e-8


@dataclass(frozen=True)
class TrackingPass:
    """The offline part of the backward pass: ``A`` (nx, nx), ``B`` (nx, nu), per move i the
    gain ``K[i]`` (nu, n) over ξ = [x; u_prev] (n = nx + nu with a rate weight, else nx) and
    ``Hinv[i]`` (nu, nu), and the reference maps ``CQ = CᵀQ`` and ``TN = CᵀQ + P S`` (nx, ny)."""

    A: np.ndarray
    B: np.ndarray
    K: np.ndarray
    Hinv: np.ndarray
    CQ: np.ndarray
    TN: np.ndarray
    rate: bool  # ξ carries u_prev (a rate weight)

    @property
    def n(self) -> int:
        """Length of ξ."""
        return self.K.shape[2]

    def plan(self, W: np.ndarray) -> np.ndarray:
        """``K_w W`` by the pass: W (N·ny, k) references as columns -> (N·nu, k) plans."""
        A, B, K = self.A, self.B, self.K
        N, nu, n = K.shape
        nx, ny = self.CQ.shape
        W = np.asarray(W, float).reshape(N, ny, -1)
        s = np.zeros((n, W.shape[2]))
        s[:nx] = -self.TN @ W[N - 1]
        kk = np.zeros((N, nu, W.shape[2]))
        for i in range(N - 1, -1, -1):
            b = B.T @ s[:nx] + (s[nx:] if self.rate else 0.0)
            kk[i] = self.Hinv[i] @ b
            if i > 0:
                s_new = -K[i].T @ b
                s_new[:nx] += A.T @ s[:nx] - self.CQ @ W[i - 1]
                s = s_new
        xi = np.zeros_like(s)
        z = np.zeros_like(kk)
        for i in range(N):
            u = -K[i] @ xi - kk[i]
            z[i] = u
            x_next = A @ xi[:nx] + B @ u
            xi = np.vstack([x_next, u]) if self.rate else x_next
        return z.reshape(N * nu, -1)


def tracking_pass(data: LawData) -> TrackingPass | None:
    """The backward pass of a general controller's reference term, or None (a model with
    feedthrough, or a pass that does not reproduce the condensed K_w to AGREEMENT)."""
    m, s, q = data.model, data.spec, data.qp
    if m.D is not None or q.T is not None:  # feedthrough, or blocked moves
        return None
    A, B, C = m.A, m.B, m.C
    nx, nu, N = m.nx, m.nu, s.N
    Q, R = np.atleast_2d(s.Q), np.atleast_2d(s.R)
    CQC = mul(C.T, Q, C)
    rate = s.Rd is not None
    n = nx + nu if rate else nx
    Ah, Bh = np.zeros((n, n)), np.zeros((n, nu))
    Ah[:nx, :nx], Bh[:nx] = A, B
    Qxx, Nux, Ruu = np.zeros((n, n)), np.zeros((nu, n)), R.copy()
    Qxx[:nx, :nx] = CQC
    if rate:
        Rd = np.atleast_2d(s.Rd)
        Bh[nx:] = np.eye(nu)
        Qxx[nx:, nx:] = Rd
        Nux[:, nx:] = -Rd
        Ruu = Ruu + Rd
    Pn = np.zeros((n, n))
    Pn[:nx, :nx] = CQC + (q.P if q.P is not None else 0.0)
    K, Hinv = np.zeros((N, nu, n)), np.zeros((N, nu, nu))
    try:
        for i in range(N - 1, -1, -1):
            Huu = Ruu + mul(Bh.T, Pn, Bh)
            G = Nux + mul(Bh.T, Pn, Ah)
            Hi = inv(0.5 * (Huu + Huu.T))
            Hinv[i] = 0.5 * (Hi + Hi.T)
            K[i] = mul(Hinv[i], G)
            Pn = (Qxx if i >= 1 else 0.0) + mul(Ah.T, Pn, Ah) - mul(G.T, K[i])
            Pn = 0.5 * (Pn + Pn.T)
        CQ = mul(C.T, Q)
        TN = CQ + (mul(q.P, steady_state_map(m, s.nd)[0]) if q.P is not None else 0.0)
    except (ValueError, np.linalg.LinAlgError):  # the pass overflows (Q = 1.8e308): no pass
        return None
    tp = TrackingPass(A=A.copy(), B=B.copy(), K=K, Hinv=Hinv, CQ=CQ, TN=TN, rate=rate)
    Kw = data.G[:, nx:nx + N * m.ny]
    with np.errstate(all="ignore"):
        Z = tp.plan(np.eye(N * m.ny))
    ok = np.all(np.isfinite(Z)) and np.abs(Z - Kw).max() <= AGREEMENT * max(np.abs(Kw).max(), 1e-300)
    return tp if ok else None
