"""mpcgen.exact against independent computations: Python's exact fractions (products, solves),
the defining equations (pseudo-inverse, Riccati), scipy (exponential, Riccati) and numpy."""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest
import scipy.linalg

from mpcgen import exact


def _wide(rng, shape):
    """Doubles over a wide exponent range (1e-12 .. 1e12), with some exact zeros."""
    v = rng.standard_normal(shape) * 10.0 ** rng.integers(-12, 13, shape)
    v[rng.random(shape) < 0.2] = 0.0
    return v


def _frac(M):
    return [[Fraction(float(v)) for v in row] for row in np.atleast_2d(M)]


def test_product_is_the_correctly_rounded_exact_product():
    # Given matrices whose products cancel heavily, when multiplied by exact.mul,
    # then each entry is the exact sum of exact products rounded once (Fraction -> float)
    rng = np.random.default_rng(1)
    for _ in range(20):
        A, B, C = _wide(rng, (4, 5)), _wide(rng, (5, 3)), _wide(rng, (3, 2))
        fa, fb, fc = _frac(A), _frac(B), _frac(C)
        ab = [[sum(fa[i][k] * fb[k][j] for k in range(5)) for j in range(3)] for i in range(4)]
        abc = [[float(sum(ab[i][k] * fc[k][j] for k in range(3))) for j in range(2)] for i in range(4)]
        assert exact.mul(A, B, C).tolist() == abc


def test_product_shapes_follow_numpy():
    A, x = np.arange(6.0).reshape(2, 3), np.array([1.0, -2.0, 0.5])
    assert exact.mul(A, x).shape == (2,)
    assert exact.mul(x, A.T).shape == (2,)
    assert float(exact.mul(x, x)) == 5.25
    assert exact.mul(np.zeros((2, 0)), np.zeros((0, 3))).tolist() == [[0.0] * 3] * 2


def test_cancellation_that_double_loses_is_kept():
    # 1e16 + 1 - 1e16 in one dot product: double arithmetic gives 0 or 2, exactly 1
    assert exact.mul(np.array([1e16, 1.0, -1e16]), np.ones(3)) == 1.0


def _solve_fraction(A, B):
    """Gauss-Jordan elimination in exact fractions."""
    n = len(A)
    M = [row[:] + brow[:] for row, brow in zip(_frac(A), _frac(B))]
    for c in range(n):
        p = next(r for r in range(c, n) if M[r][c] != 0)
        M[c], M[p] = M[p], M[c]
        M[c] = [v / M[c][c] for v in M[c]]
        for r in range(n):
            if r != c and M[r][c] != 0:
                M[r] = [a - M[r][c] * b for a, b in zip(M[r], M[c])]
    return [[float(v) for v in row[n:]] for row in M]


def test_solve_is_the_correctly_rounded_exact_solution():
    rng = np.random.default_rng(2)
    for _ in range(10):
        X = rng.standard_normal((6, 6))
        A = X @ X.T + 1e-3 * np.eye(6)  # kappa up to ~1e5
        B = _wide(rng, (6, 3))
        assert exact.solve(A, B).tolist() == _solve_fraction(A, B)


def test_solve_of_a_singular_matrix_raises():
    with pytest.raises(np.linalg.LinAlgError):
        exact.solve(np.array([[1.0, 2.0], [2.0, 4.0]]), np.eye(2))


def test_pinv_meets_the_penrose_conditions_of_an_exactly_rank_deficient_matrix():
    rng = np.random.default_rng(3)
    M = (rng.integers(-3, 4, (5, 2)) @ rng.integers(-3, 4, (2, 4))).astype(float) / 8  # rank 2
    P = exact.pinv(M)
    assert np.allclose(P, np.linalg.pinv(M), rtol=0, atol=1e-13 * np.abs(P).max())
    for lhs, rhs in ((M @ P @ M, M), (P @ M @ P, P), ((M @ P).T, M @ P), ((P @ M).T, P @ M)):
        assert np.allclose(lhs, rhs, rtol=0, atol=1e-12 * np.abs(rhs).max())


def test_pinv_of_a_matrix_singular_only_to_rounding_is_numpys():
    # a rank-2 product in double is exactly of rank 4: its pseudo-inverse is the SVD's
    rng = np.random.default_rng(3)
    M = rng.standard_normal((5, 2)) @ rng.standard_normal((2, 4))
    assert np.allclose(exact.pinv(M), np.linalg.pinv(M), rtol=1e-10, atol=1e-12)


def test_expm_of_a_nilpotent_matrix_is_its_finite_series():
    # e^N = I + N + N^2/2 for N strictly upper triangular 3 x 3: exact, zeros kept
    N = np.array([[0.0, 0.1, 0.0], [0.0, 0.0, 0.2], [0.0, 0.0, 0.0]])
    E = exact.expm(N)
    assert E.tolist() == [[1.0, 0.1, float(Fraction(0.1) * Fraction(0.2) / 2)], [0.0, 1.0, 0.2], [0.0, 0.0, 1.0]]


def test_expm_agrees_with_scipy():
    rng = np.random.default_rng(4)
    M = rng.standard_normal((8, 8))
    assert np.allclose(exact.expm(M), scipy.linalg.expm(M), rtol=1e-13, atol=0)


def test_dare_solves_the_riccati_equation_and_agrees_with_scipy():
    rng = np.random.default_rng(5)
    A, B = rng.standard_normal((5, 5)) * 0.6, rng.standard_normal((5, 2))
    Q, R = np.diag([1.0, 2.0, 0.5, 1e-3, 1.0]), np.diag([0.1, 2.0])
    S = 0.01 * rng.standard_normal((5, 2))
    P = exact.dare(A, B, Q, R, S)
    assert np.allclose(P, scipy.linalg.solve_discrete_are(A, B, Q, R, s=S), rtol=1e-10, atol=0)
    K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A + S.T)
    res = A.T @ P @ A - P - (A.T @ P @ B + S) @ K + Q
    assert np.abs(res).max() <= 1e-12 * np.abs(P).max()
    assert np.abs(np.linalg.eigvals(A - B @ K)).max() < 1  # the stabilising solution


def test_dare_without_a_stabilising_solution_raises():
    # an unstable mode that the input cannot reach
    A, B = np.diag([2.0, 0.5]), np.array([[0.0], [1.0]])
    with pytest.raises(ValueError):
        exact.dare(A, B, np.eye(2), np.eye(1), iterations=60)


def test_cond_spd_agrees_with_numpy():
    rng = np.random.default_rng(6)
    X = rng.standard_normal((7, 7))
    H = X @ X.T + 0.1 * np.eye(7)
    assert exact.cond_spd(H) == pytest.approx(np.linalg.cond(H), rel=1e-10)
    assert exact.cond_spd(np.diag([2.0, 2.0, 8.0])) == 4.0  # repeated eigenvalues


def test_rayleigh_quotient_is_exact_and_blind_to_eigenvector_noise():
    from fractions import Fraction

    rng = np.random.default_rng(7)
    X = rng.standard_normal((30, 30))
    H = X @ X.T + np.eye(30)
    v = rng.standard_normal(30)
    F = [[Fraction(a) for a in row] for row in H.tolist()]
    fv = [Fraction(a) for a in v.tolist()]
    num = sum(fv[i] * F[i][j] * fv[j] for i in range(30) for j in range(30))
    assert exact.rayleigh(H, v) == float(num / sum(a * a for a in fv))  # one correct rounding
    _, V = np.linalg.eigh(H)
    for k in (0, -1):  # what another BLAS kernel's eigenvector would be: noise of 1e-15
        noisy = V[:, k] + 1e-15 * rng.standard_normal(30)
        assert exact.rayleigh(H, noisy) == exact.rayleigh(H, V[:, k])
