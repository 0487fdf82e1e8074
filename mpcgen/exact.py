"""The linear algebra of emitted numbers, independent of the BLAS kernel.

numpy and scipy hand matrix products, solves and factorisations to OpenBLAS, whose kernels
(chosen per CPU: ``OPENBLAS_CORETYPE``) sum in different orders and fuse different
multiply-adds, so the last digits of their results depend on the machine. Every number that
reaches the generated C is therefore computed here instead, from double inputs:

- products exactly, in integer arithmetic (FLINT's ``fmpz_mat``: a double is an integer
  times a power of two), rounded once to the nearest double: the correctly rounded value of
  the exact expression;
- linear solves, the matrix exponential and the discrete Riccati solution in
  FLINT's ball arithmetic (``arb_mat``) at ``SOLVE_PREC`` or ``PREC`` bits, by fixed
  algorithms (Taylor series with scaling and squaring; the structure-preserving doubling
  algorithm), whose midpoints are rounded once.

FLINT's arithmetic is exact integer arithmetic underneath (GMP), the same on every CPU, so
each result is a function of its double inputs alone, and so is everything computed from
them: the bytes of ``mpcgen build`` depend on the config and the package versions only.
numpy's double results remain in use for decisions (detectability, κ(H), existence of a
Riccati solution), never for emitted values.

Examples
--------
>>> import numpy as np
>>> mul(np.array([[0.1, 0.2]]), np.array([0.3, 0.4]))  # correctly rounded 0.1·0.3 + 0.2·0.4
array([0.11])
"""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
from flint import arb, arb_mat, ctx, fmpq_mat, fmpz_mat

PREC = 256  # bits of the ball arithmetic of expm and dare (results rounded to 53)
SOLVE_PREC = 128  # bits of the linear solves (κ(H) <= 1e13 leaves more than 80)


def _scaled(A: np.ndarray) -> tuple[fmpz_mat, int]:
    """``A`` (2-D, finite doubles) as ``Z · 2^e`` exactly, Z an integer matrix."""
    A = np.asarray(A, dtype=float)
    if not np.all(np.isfinite(A)):
        raise ValueError("non-finite entry")
    m, e = np.frexp(A)  # A = m 2^e, 0.5 <= |m| < 1: m 2^53 is an integer
    mant = (m * 2.0**53).astype(np.int64)
    e = e.astype(np.int64) - 53
    where = np.flatnonzero(mant)
    e0 = int(e.ravel()[where].min()) if where.size else 0
    ints = [0] * A.size
    for i, v, s in zip(where.tolist(), mant.ravel()[where].tolist(), (e.ravel()[where] - e0).tolist()):
        ints[i] = v << s
    return fmpz_mat(A.shape[0], A.shape[1], ints), e0


def _round_int(z: int, e: int) -> float:
    """``z · 2^e`` rounded to the nearest double (ties to even)."""
    if z == 0:
        return 0.0
    bits = abs(z).bit_length()
    try:
        if bits + e > -1000 and bits < 1000:  # normal range: float(z) rounds once, ldexp is exact
            return math.ldexp(float(z), e)
        return float(Fraction(z) * Fraction(2) ** e)  # subnormal or a huge z: one correct rounding
    except OverflowError:  # beyond the double range (z itself may be beyond it: no float(z))
        return math.inf if z > 0 else -math.inf


def _round_ints(Z: fmpz_mat, e: int) -> np.ndarray:
    """Every entry ``z · 2^e`` of Z rounded to the nearest double, row-major."""
    ints = [int(z) for z in Z.entries()]
    try:
        out = np.ldexp(np.array([float(z) for z in ints]), e)  # float(int) rounds once
    except OverflowError:
        out = None
    if out is None or not np.all(np.isfinite(out)) or np.any((out != 0) & (np.abs(out) < 2.0**-1021)):
        out = np.array([_round_int(z, e) for z in ints])  # huge or subnormal: one rounding each
    return out


def _round_q(p: int, q: int, e: int) -> float:
    """``p / q · 2^e`` rounded to the nearest double."""
    if p == 0:
        return 0.0
    try:  # Fraction.__float__: integer true division, correctly rounded
        return float(Fraction(p, q) * (Fraction(2) ** e))
    except OverflowError:
        return math.copysign(math.inf, p)


def _2d(A) -> tuple[np.ndarray, bool]:
    A = np.asarray(A, dtype=float)
    return (A.reshape(-1, 1), True) if A.ndim == 1 else (A, False)


def mul(*mats) -> np.ndarray:
    """The exact product ``mats[0] @ mats[1] @ ...`` rounded once to double; 1-D arrays are
    vectors as in numpy (a leading one a row, any other a column)."""
    arrs = [np.asarray(a, dtype=float) for a in mats]
    first_vec, last_vec = arrs[0].ndim == 1, arrs[-1].ndim == 1 and len(arrs) > 1
    if first_vec:
        arrs[0] = arrs[0].reshape(1, -1)
    if last_vec:
        arrs[-1] = arrs[-1].reshape(-1, 1)
    shape = (arrs[0].shape[0], arrs[-1].shape[1])
    if 0 in shape or any(0 in a.shape for a in arrs):
        out = np.zeros(shape)
    else:
        Z, e = _scaled(arrs[0])
        for a in arrs[1:]:
            Za, ea = _scaled(a)
            Z, e = Z * Za, e + ea
        out = _round_ints(Z, e).reshape(shape)
    if first_vec:
        out = out[0]
    if last_vec:
        out = out[..., 0] if not first_vec else out.reshape(())
    return out


def solve(A, B) -> np.ndarray:
    """The solution X of ``A X = B`` (A square, nonsingular), to double.

    Solved in ball arithmetic at ``SOLVE_PREC`` bits (4 times that when the balls cannot
    show A nonsingular, then exactly in rational arithmetic); each entry is the double
    nearest its ball's midpoint, and 0 where the ball holds 0. The balls are narrower than
    κ(A) 2^-SOLVE_PREC relative, so this is the correctly rounded exact solution unless an
    entry lies that close to a rounding boundary; either way it is the same on every CPU.

    Raises
    ------
    numpy.linalg.LinAlgError
        When A is singular (exactly).
    """
    A = np.asarray(A, dtype=float)
    B2, vec = _2d(B)
    if B2.size == 0:
        return np.zeros(np.shape(B))
    old = ctx.prec
    out = None
    try:
        for prec in (SOLVE_PREC, 4 * SOLVE_PREC):
            ctx.prec = prec
            try:
                X = _arb(A).solve(_arb(B2))
            except ZeroDivisionError:  # not shown nonsingular at this precision
                continue
            out = np.array([0.0 if x.contains(0) else _mid_double(x) for x in X.entries()])
            break
    finally:
        ctx.prec = old
    if out is None:
        Za, ea = _scaled(A)
        Zb, eb = _scaled(B2)
        try:
            X = fmpq_mat(Za).solve(fmpq_mat(Zb))
        except ZeroDivisionError:
            raise np.linalg.LinAlgError("singular matrix") from None
        out = np.array([_round_q(int(x.p), int(x.q), eb - ea) for x in X.entries()])
    out = out.reshape(B2.shape)
    return out[:, 0] if vec else out


def inv(A) -> np.ndarray:
    """The exact inverse of A rounded once to double."""
    return solve(A, np.eye(np.asarray(A).shape[0]))


def pinv(M) -> np.ndarray:
    """The Moore-Penrose pseudo-inverse of M, exact from its rank factorisation ``M = F G``
    (``M⁺ = Gᵀ (G Gᵀ)⁻¹ (Fᵀ F)⁻¹ Fᵀ``) and rounded once to double, when M's exact rank is
    its numerical rank (numpy's SVD with numpy's tolerance). A matrix that is singular only
    to rounding (an exact rank above the numerical one) gets numpy's ``pinv``, whose last
    digits are the BLAS kernel's: no exact computation gives the pseudo-inverse it means."""
    M = np.asarray(M, dtype=float)
    if M.size == 0 or not np.any(M):
        return np.zeros(M.shape[::-1])
    Z, e = _scaled(M)
    Q = fmpq_mat(Z)
    R, rank = Q.rref()
    if rank != np.linalg.matrix_rank(M):
        return np.linalg.pinv(M)
    G = fmpq_mat(rank, M.shape[1], [R[i, j] for i in range(rank) for j in range(M.shape[1])])
    piv = [next(j for j in range(M.shape[1]) if R[i, j] != 0) for i in range(rank)]
    F = fmpq_mat(M.shape[0], rank, [Q[i, j] for i in range(M.shape[0]) for j in piv])
    Gt, Ft = G.transpose(), F.transpose()
    P = Gt * (G * Gt).inv() * (Ft * F).inv() * Ft  # pinv(Z); pinv(M) = pinv(Z) 2^-e
    return np.array([_round_q(int(x.p), int(x.q), -e) for x in P.entries()]).reshape(M.shape[::-1])


def lstsq(M, B) -> np.ndarray:
    """The minimum-norm least-squares solution ``M⁺ B`` (exact, rounded once)."""
    return mul(pinv(M), B)


# ------------------------------------------------------------------------------------------
# Ball arithmetic: the matrix exponential and the discrete Riccati equation


def _arb(A) -> arb_mat:
    A = np.atleast_2d(np.asarray(A, dtype=float))
    if not np.all(np.isfinite(A)):
        raise ValueError("non-finite entry")
    return arb_mat(A.shape[0], A.shape[1], [arb(float(v)) for v in A.ravel().tolist()])


def _mid_double(x: arb) -> float:
    man, exp = x.mid().man_exp()
    return _round_int(int(man), int(exp))


def _to_numpy(M: arb_mat) -> np.ndarray:
    return np.array([_mid_double(x) for x in M.entries()]).reshape(M.nrows(), M.ncols())


def _mid(M: arb_mat) -> arb_mat:
    """The midpoints of M as exact balls (the iterations below run on points, so their
    results do not carry the growing radii of interval iteration)."""
    return arb_mat(M.nrows(), M.ncols(), [x.mid() for x in M.entries()])


def expm(M) -> np.ndarray:
    """``e^M`` by FLINT's ``arb_mat.exp`` at ``PREC`` bits, rounded once to double."""
    old = ctx.prec
    ctx.prec = PREC
    try:
        return _to_numpy(_arb(M).exp())
    finally:
        ctx.prec = old


def dare(A, B, Q, R, S=None, iterations: int = 200) -> np.ndarray:
    """The stabilising solution P of the discrete algebraic Riccati equation

        Aᵀ P A - P - (Aᵀ P B + S)(R + Bᵀ P B)⁻¹(Bᵀ P A + Sᵀ) + Q = 0,

    by the structure-preserving doubling algorithm (Chu et al. 2004) at ``PREC`` bits:
    with ``Ā = A - B R⁻¹ Sᵀ``, ``G = B R⁻¹ Bᵀ``, ``H = Q - S R⁻¹ Sᵀ``, iterate
    ``W = I + G H``, ``A ← A W⁻¹ A``, ``G ← G + A W⁻¹ G Aᵀ``, ``H ← H + Aᵀ H W⁻¹ A``
    (H converges to P quadratically); rounded once to double.

    Raises
    ------
    ValueError
        When the iteration does not converge (no stabilising solution).
    """
    old = ctx.prec
    ctx.prec = PREC
    try:
        n = np.shape(A)[0]
        Aa, Ba, Qa, Ra = _arb(A), _arb(B), _arb(Q), _arb(R)
        Ri = Ra.inv()
        if S is not None and np.any(np.asarray(S)):
            Sa = _arb(S)
            Ak, Hk = Aa - Ba * Ri * Sa.transpose(), Qa - Sa * Ri * Sa.transpose()
        else:
            Ak, Hk = Aa, Qa
        Gk = Ba * Ri * Ba.transpose()
        eye = arb_mat(n, n, [arb(1 if i == j else 0) for i in range(n) for j in range(n)])
        tol = arb(2) ** (40 - PREC)
        for _ in range(iterations):
            Wi = (eye + Gk * Hk).inv()
            AW = Ak * Wi
            Hn = _mid(Hk + Ak.transpose() * Hk * Wi * Ak)
            Gk = _mid(Gk + AW * Gk * Ak.transpose())
            Ak = _mid(AW * Ak)
            step = max(abs(x.mid()) for x in (Hn - Hk).entries())
            size = max(abs(x.mid()) for x in Hn.entries())
            Hk = Hn
            if step <= tol * size:
                P = _to_numpy(Hk)
                return 0.5 * (P + P.T)
        raise ValueError("the doubling iteration did not converge")
    except ZeroDivisionError:
        raise ValueError("singular matrix in the doubling iteration") from None
    finally:
        ctx.prec = old


def rayleigh(H, v) -> float:
    """``vᵀHv / vᵀv`` of a double vector, exactly (integer arithmetic), rounded once."""
    Zh, eh = _scaled(H)
    Zv, ev = _scaled(np.asarray(v, dtype=float).reshape(-1, 1))
    num = int((Zv.transpose() * Zh * Zv)[0, 0])
    den = int((Zv.transpose() * Zv)[0, 0])
    if den == 0:
        raise ValueError("zero vector")
    return float(Fraction(num, den) * Fraction(2) ** eh)


def cond_spd(H) -> float:
    """The 2-norm condition number ``λ_max / λ_min`` of a symmetric positive definite H.

    The extreme eigenvalues are the exact Rayleigh quotients (``rayleigh``) of numpy's
    extreme eigenvectors, each rounded once. A kernel's last-digit noise ε in an eigenvector
    moves its Rayleigh quotient by O(ε² κ) relative (κ the condition number), far below the
    six digits the manifest keeps for κ ≤ 1e13 (the limit mpcgen accepts). The cost is two
    integer matrix-vector products (H of order 1000 in well under a second), where an
    eigenvalue iteration in ball arithmetic takes O(n³) multiprecision operations."""
    H = np.asarray(H, dtype=float)
    if not np.all(np.isfinite(H)):
        return math.inf
    try:
        _, V = np.linalg.eigh(0.5 * (H + H.T))
    except np.linalg.LinAlgError:
        return math.inf
    lo, hi = rayleigh(H, V[:, 0]), rayleigh(H, V[:, -1])
    return hi / lo if lo > 0 else math.inf
