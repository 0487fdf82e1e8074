"""Law data and the Python reference laws.

From the condensed QP this module derives what the generated C needs (the *law data*):

- ``G = -H⁻¹ [F1 F2 F3]`` and ``g0 = -H⁻¹ F4``, so the unconstrained optimum of all moves is
  one matrix-vector product ``ũ_unc = G p + g0`` with ``p = [x; w̃; u^d]``; the explicit law
  is its first ``nu`` rows (paper (52)-(53) with Π_1);
- ``M = H⁻¹``, used by the box-constrained QP path;
- the per-move bounds.

It also holds the Python reference laws that the C is tested against: the explicit law
computed by a linear solve with H (not with G), and the box-constrained QP solved by OSQP
at high accuracy with its solution polished on the active set.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import osqp
import scipy.linalg
import scipy.sparse as sp

from .condense import CondensedQP, condense, dare_terminal_weight
from .config import Config, ConfigError, ControllerSpec, Law, Vehicle
from .discretise import DiscreteModel, discrete_model

# Status codes, the same as the generated C's (NAME_SOLVED, ...).
SOLVED = 0
SOLVED_ACTIVE = 1
MAX_ITER = 2
OUT_OF_BOUNDS = 3  # NAME_explicit only: the unclipped move lies outside the bounds
BAD_INPUT = -1


@dataclass(frozen=True)
class Block:
    """An independent part of a controller's QP (see ``templates/solver.h``).

    The moves of the inputs ``umap`` share no cost term with the other inputs' moves, so
    they form a QP of their own: gradient ``f = F1 x[xmap] + Σ_{i>=m} T[i-m] w_i[ymap] +
    R2 ud[umap] + F4`` for move m, unconstrained optimum ``-M f``.
    """

    umap: tuple[int, ...]
    xmap: tuple[int, ...]
    ymap: tuple[int, ...]
    rows: np.ndarray  # indices of the block's moves in the controller's z, move-major
    F1: np.ndarray  # (nz_b, nx_b)
    T: np.ndarray  # (N, nu_b, ny_b)
    R2: np.ndarray  # (nu_b, nu_b)
    F4: np.ndarray  # (nz_b,)
    M: np.ndarray  # (nz_b, nz_b)
    lb: np.ndarray  # (nu_b,)
    ub: np.ndarray
    pmap: tuple[int, ...]  # parameters p = [x; w; ud] the block's gain reads
    G: np.ndarray  # (nz_b, len(pmap)): zunc = G p[pmap] + g0 (the "speed" route)
    g0: np.ndarray  # (nz_b,)

    @property
    def nz(self) -> int:
        """Number of variables of the block (N times its inputs)."""
        return self.rows.size


def _input_groups(H: np.ndarray, nu: int, N: int) -> list[list[int]]:
    """Connected components of the inputs under "some move of a and some move of b share a
    nonzero entry of H" (exact structural zeros, with a 1e-14 relative floor)."""
    scale = np.sqrt(np.outer(np.diag(H), np.diag(H)))
    coupled = np.abs(H) > 1e-14 * scale
    parent = list(range(nu))

    def root(a):
        while parent[a] != a:
            a = parent[a]
        return a

    for a in range(nu):
        for b in range(a + 1, nu):
            ia = np.arange(N) * nu + a
            ib = np.arange(N) * nu + b
            if coupled[np.ix_(ia, ib)].any():
                parent[root(b)] = root(a)
    groups: dict[int, list[int]] = {}
    for a in range(nu):
        groups.setdefault(root(a), []).append(a)
    return sorted(groups.values())


@dataclass(frozen=True)
class LawData:
    """Everything the generated C of one controller is made from."""

    spec: ControllerSpec
    model: DiscreteModel
    qp: CondensedQP

    @property
    def nz(self) -> int:
        """Number of decision variables N·nu."""
        return self.qp.nz

    @property
    def n_param(self) -> int:
        """Length of p = [x; w̃; u^d]."""
        s = self.spec
        return s.nx + s.N * s.ny + s.nu

    @cached_property
    def G(self) -> np.ndarray:
        """(nz, n_param): ũ_unc = G p + g0."""
        q = self.qp
        return -solve_refined(q.H, np.hstack([q.F1, q.F2, q.F3]))

    @cached_property
    def g0(self) -> np.ndarray:
        """(nz,) constant part of the unconstrained plan (from the model's affine term)."""
        return -solve_refined(self.qp.H, self.qp.F4)

    @property
    def lb(self) -> np.ndarray:
        """Lower bounds of the stacked moves (u_min repeated N times)."""
        return np.tile(self.spec.u_min, self.spec.N)

    @property
    def ub(self) -> np.ndarray:
        """Upper bounds of the stacked moves (u_max repeated N times)."""
        return np.tile(self.spec.u_max, self.spec.N)

    @cached_property
    def K(self) -> np.ndarray:
        """(nu, n_param) first-move gain of the explicit law: u = K p + k0."""
        return self.G[: self.spec.nu]

    @cached_property
    def k0(self) -> np.ndarray:
        """(nu,) constant part of the explicit first move."""
        return self.g0[: self.spec.nu]

    @cached_property
    def blocks(self) -> tuple[Block, ...]:
        """The QP split into independent blocks (one block when it does not separate)."""
        s, q, m = self.spec, self.qp, self.model
        nu, N = s.nu, s.N
        # T[d] = -2 B'(A')^d C'Q, so that F2 = the block-Toeplitz arrangement of the T[d]
        T = np.zeros((N, nu, s.ny))
        AtCQ = m.C.T @ s.Q
        for d in range(N):
            T[d] = -2 * m.B.T @ AtCQ
            AtCQ = m.A.T @ AtCQ
        out = []
        for grp in _input_groups(q.H, nu, N):
            rows = np.array([mm * nu + a for mm in range(N) for a in grp])
            F1 = q.F1[rows]
            xmap = tuple(int(j) for j in np.flatnonzero(np.abs(F1).max(axis=0) > 0)) or (0,)
            Tb = T[:, grp, :]
            ymap = tuple(int(j) for j in np.flatnonzero(np.abs(Tb).max(axis=(0, 1)) > 0)) or (0,)
            Gb = self.G[rows]
            pmap = tuple(int(j) for j in np.flatnonzero(np.abs(Gb).max(axis=0) > 0)) or (0,)
            out.append(Block(
                pmap=pmap, G=Gb[:, list(pmap)], g0=self.g0[rows],
                umap=tuple(grp), xmap=xmap, ymap=ymap, rows=rows, F1=F1[:, list(xmap)],
                T=Tb[:, :, list(ymap)], R2=-2 * s.R[np.ix_(grp, grp)], F4=q.F4[rows],
                M=_sym(solve_refined(q.H[np.ix_(rows, rows)], np.eye(rows.size))),
                lb=s.u_min[grp], ub=s.u_max[grp],
            ))
        return tuple(out)

    @cached_property
    def cond_H(self) -> float:
        """2-norm condition number of the condensed Hessian H."""
        return float(np.linalg.cond(self.qp.H))

def law_data(spec: ControllerSpec, vehicle: Vehicle | None) -> LawData:
    """Model -> discretise -> condense for one controller.

    Raises
    ------
    ConfigError
        Naming the controller, when weights and model give a condensed Hessian that is not
        finite and positive definite in double precision (e.g. R = 1e308).
    """
    with np.errstate(all="ignore"):
        try:
            dm = discrete_model(spec, vehicle)
        except (ValueError, np.linalg.LinAlgError):
            dm = None
        ok = dm is not None and bool(np.isfinite(dm.A).all() and np.isfinite(dm.B).all())
        P = terminal_weight(spec, dm) if ok else None
        try:
            d = LawData(spec, dm, condense(dm, spec.N, spec.Q, spec.R, P=P)) if ok else None
            ok = ok and bool(np.isfinite(d.qp.H).all() and np.isfinite(d.G).all())
        except (ValueError, np.linalg.LinAlgError):
            ok = False
    if not ok:
        raise ConfigError(
            f"controllers.{spec.name}", {"Q": np.diag(spec.Q).tolist(), "R": np.diag(spec.R).tolist()},
            "weights and a model whose condensed Hessian is finite and positive definite in double",
        )
    return d


def terminal_weight(spec: ControllerSpec, dm: DiscreteModel) -> np.ndarray | None:
    """The terminal weight P of a controller (None without ``terminal``).

    Raises
    ------
    ConfigError
        For ``terminal = "dare"`` when the Riccati equation has no stabilising solution.
    """
    if spec.terminal is None or not isinstance(spec.terminal, str):
        return spec.terminal
    try:
        return dare_terminal_weight(dm, spec.Q, spec.R)
    except ValueError:
        raise ConfigError(f"controllers.{spec.name}.terminal", "dare",
                          "a model and Q, R whose discrete Riccati equation has a stabilising "
                          "solution ((A, B) stabilisable, (C'QC, A) detectable), or a matrix") from None


def all_law_data(cfg: Config) -> dict[str, LawData]:
    """The law data of every controller of ``cfg``, by name."""
    return {n: law_data(s, cfg.vehicle) for n, s in cfg.controllers.items()}


def _sym(M: np.ndarray) -> np.ndarray:
    return 0.5 * (M + M.T)


def solve_refined(H: np.ndarray, B: np.ndarray, steps: int = 3) -> np.ndarray:
    """``H⁻¹ B`` for symmetric positive definite H, with iterative refinement whose residual
    is formed in extended precision, so the result is accurate to double rounding even
    for κ(H) near 1e6 (the paper's altitude MPC)."""
    c = scipy.linalg.cho_factor(H)
    Hl, Bl = H.astype(np.longdouble), np.asarray(B, dtype=np.longdouble)
    X = scipy.linalg.cho_solve(c, np.asarray(B, dtype=float))
    for _ in range(steps):
        Xl = X.astype(np.longdouble)
        r = np.asarray(Bl - Hl @ Xl, dtype=float)
        X = np.asarray(Xl + scipy.linalg.cho_solve(c, r).astype(np.longdouble), dtype=float)
    return X


# ------------------------------------------------------------------------------------------
# Reference computations


def gradient_extended(data: LawData, x, w, ud) -> np.ndarray:
    """``F1 x + F2 w̃ + F3 u^d + F4`` accumulated in extended precision: with large gains
    (R = 1e-5 on the altitude thrust) its terms cancel heavily, and a double sum would
    lose several digits before the solve with H amplifies the loss by κ(H)."""
    q, ld = data.qp, np.longdouble
    return (q.F1.astype(ld) @ np.asarray(x, ld) + q.F2.astype(ld) @ np.asarray(w, ld)
            + q.F3.astype(ld) @ np.asarray(ud, ld) + q.F4.astype(ld))


def explicit_plan(data: LawData, x, w, ud) -> np.ndarray:
    """Unconstrained optimum of all moves, ``-H⁻¹ f``, by a Cholesky solve with H."""
    return -solve_refined(data.qp.H, gradient_extended(data, x, w, ud))


def explicit_move(data: LawData, x, w, ud) -> np.ndarray:
    """The paper's law (52)-(53): first move of the unconstrained optimum, no clipping."""
    return explicit_plan(data, x, w, ud)[: data.spec.nu]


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


class PythonLaw:
    """The reference implementation of ``NAME_solve`` for one controller.

    ``solve(x, w, ud)`` returns ``(u, status)``: the first move of the plan chosen by the
    config's ``law``; ``plan`` is the last plan as an (N, nu) array.
    """

    def __init__(self, data: LawData):
        self.data = data
        self.spec = data.spec
        self._qp = BoxQP(data.qp.H, data.lb, data.ub) if data.spec.law is Law.QP else None
        self._plan = np.tile(np.clip(data.spec.u_ref, data.spec.u_min, data.spec.u_max), (data.spec.N, 1))

    def solve(self, x, w, ud) -> tuple[np.ndarray, int]:
        """The first move and status of the configured law for state ``x``, references
        ``w`` and desired input ``ud`` (the plan is kept for :meth:`plan`)."""
        s = self.spec
        vals = np.concatenate([np.ravel(x), np.ravel(w), np.ravel(ud)])
        if not np.all(np.isfinite(vals)) or np.abs(vals).max() > s.input_guard:
            return np.clip(s.u_ref, s.u_min, s.u_max), BAD_INPUT
        if self._qp is None:
            z = np.clip(explicit_plan(self.data, x, w, ud), self.data.lb, self.data.ub)
        else:
            f = gradient_extended(self.data, np.ravel(x), np.ravel(w), np.ravel(ud))
            z = self._qp.solve(np.asarray(f, dtype=float))
        self._plan = z.reshape(s.N, s.nu)
        tol = 1e-9 * (1 + np.maximum(np.abs(self.data.lb), np.abs(self.data.ub)))
        active = np.any((z <= self.data.lb + tol) | (z >= self.data.ub - tol))
        if self._qp is None:  # explicit law: "active" means the first move was clipped
            u_unc = explicit_move(self.data, x, w, ud)
            active = np.any(np.abs(u_unc - z[: s.nu]) > 0)
        return z[: s.nu].copy(), SOLVED_ACTIVE if active else SOLVED

    @property
    def plan(self) -> np.ndarray:
        """The last plan, (N, nu)."""
        return self._plan.copy()


def python_laws(cfg: Config) -> dict[str, PythonLaw]:
    """The reference laws of every controller of ``cfg``, by name."""
    return {n: PythonLaw(d) for n, d in all_law_data(cfg).items()}
