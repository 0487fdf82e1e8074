"""Law data and the Python reference laws.

From the condensed QP this module derives what the generated C needs (the *law data*):

- ``G = -H⁻¹ [F1 F2 F3]`` and ``g0 = -H⁻¹ F4``, so the unconstrained optimum of all moves is
  one matrix-vector product ``ũ_unc = G p + g0`` with ``p = [x; w̃; u^d]``; the explicit law
  is its first ``nu`` rows (paper (52)-(53) with Π_1);
- ``M = H⁻¹``, used by the box-constrained QP path;
- the per-move bounds.

The gains and inverses are the exact solutions, rounded once (:func:`mpcgen.exact.solve`),
so the generated C's data does not depend on the BLAS kernel that computes them.

It also holds the Python reference laws that the C is tested against: the explicit law
computed by a linear solve with H (not with G), and the QP solved by the reference solvers
of :mod:`mpcgen.reference` (OSQP at high accuracy, polished on the active set).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import scipy.linalg
import scipy.optimize

from mpcgen.condense import (
    CondensedQP,
    ConstraintRows,
    condense,
    constraint_rows,
    dare_terminal_weight,
    steady_state_map,
)
from mpcgen.config.readers import ConfigError
from mpcgen.config.types import Config, ControllerSpec, Law, Vehicle
from mpcgen.discretise import DiscreteModel, discrete_model
from mpcgen.exact import mul, solve
from mpcgen.observer import PythonObserver, observer_designs
from mpcgen.reference import BoxQP, GeneralQP, solve_refined

# Status codes, the same as the generated C's (NAME_SOLVED, ...).
SOLVED = 0
SOLVED_ACTIVE = 1
MAX_ITER = 2
OUT_OF_BOUNDS = 3  # NAME_explicit only: the unclipped move lies outside the bounds
QP_FALLBACK = 4  # law "pwa": the explicit law did not apply, the QP solved (optimal)
BAD_INPUT = -1
INFEASIBLE = -3


@dataclass(frozen=True)
class Block:
    """An independent part of a controller's QP (see ``templates/solver.h``).

    The moves of the inputs ``umap`` share no cost term with the other inputs' moves, so
    they form a QP of their own: gradient ``f = F1 x[xmap] + Σ_{i>=m} T[i-m] w_i[ymap] +
    Dt w_{m-1}[ymap] (m >= 1) + WN[m] w_{N-1}[ymap] + R2 ud[umap] + F4`` for move m
    (w_i the reference of step i+1), unconstrained optimum ``-M f``. ``Dt = -2 DᵀQ`` is the
    feedthrough's share (move m is in the output of step m), ``WN`` what the last reference
    adds: the terminal term's and the feedthrough of the last move, held at step N.
    """

    umap: tuple[int, ...]
    xmap: tuple[int, ...]
    ymap: tuple[int, ...]
    rows: np.ndarray  # indices of the block's moves in the controller's z, move-major
    F1: np.ndarray  # (nz_b, nx_b)
    T: np.ndarray  # (N, nu_b, ny_b)
    R2: np.ndarray  # (nu_b, nu_b)
    F4: np.ndarray  # (nz_b,)
    Dt: np.ndarray  # (nu_b, ny_b): -2 D'Q of the block (zeros without feedthrough)
    WN: np.ndarray  # (nz_b, ny_b): the last reference's own gain (zeros without P and D)
    M: np.ndarray  # (nz_b, nz_b)
    H: np.ndarray  # (nz_b, nz_b): the block's Hessian, inv(M)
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
    root_diag = np.sqrt(np.diag(H))
    scale = np.outer(root_diag, root_diag)  # sqrt(H_aa H_bb), without overflow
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
    def _unconstrained(self) -> np.ndarray:
        """-H⁻¹ [F1 F2 F3 F4]: G and g0 from one exact solve (the factorisation of H is most
        of its cost: about 200 s of CPU at nz = 1000)."""
        q = self.qp
        return -solve(q.H, np.hstack([q.F1, q.F2, q.F3, np.reshape(q.F4, (-1, 1))]))

    @cached_property
    def G(self) -> np.ndarray:
        """(nz, n_param): ũ_unc = G p + g0."""
        return np.ascontiguousarray(self._unconstrained[:, :-1])

    @cached_property
    def g0(self) -> np.ndarray:
        """(nz,) constant part of the unconstrained plan (from the model's affine term)."""
        return self._unconstrained[:, -1].copy()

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
        """The QP split into independent blocks (one block when it does not separate; none
        with move blocking, which only the general path solves)."""
        s, q = self.spec, self.qp
        if q.T is not None:
            return ()
        nu, N = s.nu, s.N
        T, Dt, WN = self.gradient_terms
        out = []
        for grp in _input_groups(q.H, nu, N):
            rows = np.array([mm * nu + a for mm in range(N) for a in grp])
            F1 = q.F1[rows]
            xmap = tuple(int(j) for j in np.flatnonzero(np.abs(F1).max(axis=0) > 0)) or (0,)
            Tb, Dtb, WNb = T[:, grp, :], Dt[grp], WN[rows]
            reads = np.abs(Tb).max(axis=(0, 1)) + np.abs(Dtb).max(axis=0) + np.abs(WNb).max(axis=0)
            ymap = tuple(int(j) for j in np.flatnonzero(reads > 0)) or (0,)
            Gb = self.G[rows]
            pmap = tuple(int(j) for j in np.flatnonzero(np.abs(Gb).max(axis=0) > 0)) or (0,)
            out.append(Block(
                pmap=pmap, G=Gb[:, list(pmap)], g0=self.g0[rows],
                umap=tuple(grp), xmap=xmap, ymap=ymap, rows=rows, F1=F1[:, list(xmap)],
                T=Tb[:, :, list(ymap)], R2=-2 * s.R[np.ix_(grp, grp)], F4=q.F4[rows],
                Dt=Dtb[:, list(ymap)], WN=WNb[:, list(ymap)],
                M=_sym(solve(q.H[np.ix_(rows, rows)], np.eye(rows.size))),
                H=_sym(q.H[np.ix_(rows, rows)]),
                lb=s.u_min[grp], ub=s.u_max[grp],
            ))
        return tuple(out)

    @property
    def input_groups(self) -> list[list[int]]:
        """The inputs whose moves share cost terms, grouped (the blocks' inputs)."""
        return _input_groups(self.qp.H, self.spec.nu, self.nz // self.spec.nu)

    @cached_property
    def gradient_terms(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``T`` (N, nu, ny), ``Dt`` (nu, ny), ``WN`` (nz, ny): the reference term of the
        gradient, ``F2 w`` with move m's rows ``Σ_{i>=m} T[i-m] w_i + Dt w_{m-1} (m >= 1) +
        WN[m] w_{N-1}`` (w_i the reference of step i+1): ``T[d] = -2 B'(A')^d C'Q`` from the
        outputs' dependence on the moves, ``Dt = -2 D'Q`` (step m's output holds move m), and
        in ``WN`` the terminal term ``-2 (A^(N-1-m) B)' P S`` and the last move's feedthrough
        again (held at step N)."""
        s, q, m = self.spec, self.qp, self.model
        nu, N, ny = s.nu, s.N, s.ny
        T = np.zeros((N, nu, ny))
        AtCQ = mul(m.C.T, s.Q)
        for d in range(N):
            T[d] = -2 * mul(m.B.T, AtCQ)
            AtCQ = mul(m.A.T, AtCQ)
        Dt = -2 * mul(m.D.T, s.Q) if m.D is not None else np.zeros((nu, ny))
        WN = np.zeros((N * nu, ny))
        WN[(N - 1) * nu:] += Dt
        if q.P is not None:
            S, _ = steady_state_map(m, s.nd)
            last = slice((N - 1) * m.nx, N * m.nx)
            WN += -2 * mul(q.Psi[last].T, q.P, S)
        return T, Dt, WN

    @cached_property
    def rows(self) -> ConstraintRows | None:
        """The inequality rows of a controller with more than input bounds, else None."""
        return constraint_rows(self.spec, self.qp) if self.spec.general else None

    @cached_property
    def H_full(self) -> np.ndarray:
        """Hessian over [moves; slacks]: H, then 2ρ for each slack (general controllers)."""
        w = self.rows.slack_weight if self.rows is not None else np.zeros(0)
        return scipy.linalg.block_diag(self.qp.H, np.diag(2 * w))

    @cached_property
    def M_full(self) -> np.ndarray:
        """H_full⁻¹, symmetrised: H⁻¹, then 1/(2ρ) for each slack."""
        w = self.rows.slack_weight if self.rows is not None else np.zeros(0)
        return scipy.linalg.block_diag(_sym(solve(self.qp.H, np.eye(self.nz))), np.diag(1.0 / (2 * w)))

    @cached_property
    def G_prev(self) -> np.ndarray:
        """(nz, nu): the previous input's share of the unconstrained plan (with Rd)."""
        if self.qp.F5 is None:
            return np.zeros((self.nz, self.spec.nu))
        return -solve(self.qp.H, self.qp.F5)

    @cached_property
    def cond_H(self) -> float:
        """2-norm condition number of the condensed Hessian H (symmetric positive definite:
        the ratio of its extreme eigenvalues, from the SVD up to 120 moves)."""
        if self.nz <= 120:
            return float(np.linalg.cond(self.qp.H))
        ev = np.linalg.eigvalsh(self.qp.H)
        return float(ev[-1] / ev[0]) if ev[0] > 0 else float("inf")

    @cached_property
    def cond_H_slack(self) -> float:
        """2-norm condition number of the Hessian over [moves; slacks] (``H_full``): H's
        eigenvalues with the slack weights 2ρ (cond_H without soft rows)."""
        w = self.rows.slack_weight if self.rows is not None else np.zeros(0)
        w = w[w > 0]  # an exact (L1) penalty's slack has no quadratic weight
        if not w.size:
            return self.cond_H
        lam = np.linalg.eigvalsh(self.qp.H)
        return float(max(lam.max(), 2 * w.max()) / min(lam.min(), 2 * w.min()))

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
            d = LawData(spec, dm, condense(dm, spec.N, spec.Q, spec.R, P=P, Rd=spec.Rd,
                                           blocks=spec.move_blocks, nd=spec.nd)) if ok else None
            ok = ok and bool(np.isfinite(d.qp.H).all())
            ok = ok and np.linalg.cholesky(d.qp.H).size > 0 and bool(np.isfinite(d.G).all()) and all(
                np.isfinite(M).all() for M in (d.qp.F1, d.qp.F2, d.qp.F3, d.qp.F4, d.qp.F5, d.qp.Phi,
                                               d.qp.Psi, d.qp.Theta_g) if M is not None)
        except (ValueError, np.linalg.LinAlgError):
            ok = False
    if not ok:
        raise _unusable_data(spec, dm)
    if not d.cond_H <= KAPPA_MAX:
        raise ConfigError(f"controllers.{spec.name}", f"kappa(H) = {d.cond_H:.3g}",
                          f"a condensed Hessian with kappa(H) <= {KAPPA_MAX:g}, which the solver "
                          "can factor (scale the weights, shorten the horizon or stabilise the model)")
    _check_soft_weights(spec, d)
    return d


def _unusable_data(spec: ControllerSpec, dm) -> ConfigError:
    """The error for a controller whose discretised model or condensed data is not finite
    and positive definite in double, naming the key most likely at fault: Ts (or the model)
    when the discretisation overflows, else the weight of largest magnitude."""
    key = f"controllers.{spec.name}"
    if dm is None or not (np.isfinite(dm.A).all() and np.isfinite(dm.B).all()):
        return ConfigError(f"{key}.Ts", spec.Ts, "a sample time (and a model) whose discretisation "
                           "exp(A Ts) is finite in double")
    weights = {"Q": spec.Q, "R": spec.R, "Rd": spec.Rd,
               "terminal": spec.terminal if isinstance(spec.terminal, np.ndarray) else None}
    mag = {k: float(np.abs(W).max()) for k, W in weights.items() if W is not None}
    worst = max(mag, key=mag.get)
    return ConfigError(f"{key}.{worst}", np.diag(weights[worst]).tolist(),
                       "weights that, with the model and the horizon, give a condensed Hessian "
                       "finite and positive definite in double (scale them down)")


# Largest κ of the Hessian with a soft row's slack weight 2ρ: beyond it the slack swamps the
# hard rows in the solver's factor (ρ = 1e12 on a double integrator met a hard rate row only
# to 1e-5; ρ = 1e300 reported 43 of 100 feasible states infeasible). Planted QPs with ρ at the
# edges of the range (tests/test_qp_truth.py): at κ 1e10, 52 of 480 solves met a hard row
# only to 1e-9..1e-6 with costs off by up to 1e4 (now status -2); at 1e6, none.
SOFT_KAPPA_MAX = 1e6


def _check_soft_weights(spec: ControllerSpec, d: LawData) -> None:
    """Each soft table's ρ within the range that keeps the Hessian with its slack weight 2ρ
    of condition number at most SOFT_KAPPA_MAX: 2ρ in [λmax / K, λmin K] of H."""
    if not any(c.soft is not None for c in spec.constraints):
        return
    lam = np.linalg.eigvalsh(d.qp.H)
    lo, hi = lam.max() / SOFT_KAPPA_MAX / 2, lam.min() * SOFT_KAPPA_MAX / 2
    for t, c in enumerate(spec.constraints):
        if c.soft is not None and not lo <= c.soft <= hi:
            raise ConfigError(f"controllers.{spec.name}.constraint[{t}].soft", c.soft,
                              f"a weight in [{lo:.3g}, {hi:.3g}] for this Hessian (kappa of H with "
                              f"the slack weight 2 rho <= {SOFT_KAPPA_MAX:g}; beyond it the slack "
                              "swamps the hard rows)")


def terminal_weight(spec: ControllerSpec, dm: DiscreteModel) -> np.ndarray | None:
    """The terminal weight P of a controller (None without ``terminal``).

    Raises
    ------
    ConfigError
        For ``terminal = "dare"`` when the Riccati equation has no stabilising solution.
    """
    if spec.terminal is None or not isinstance(spec.terminal, str):
        return spec.terminal
    n = spec.nx_model  # with an observer, of the model's own states (the disturbances are
    try:               # constant, no input moves them)
        if spec.nd:
            m = DiscreteModel(A=dm.A[:n, :n], B=dm.B[:n], C=dm.C[:, :n], c=dm.c[:n], Ts=dm.Ts,
                              D=dm.D, e=dm.e)
            return np.pad(dare_terminal_weight(m, spec.Q, spec.R), ((0, spec.nd), (0, spec.nd)))
        return dare_terminal_weight(dm, spec.Q, spec.R)
    except ValueError:
        raise ConfigError(f"controllers.{spec.name}.terminal", "dare",
                          "a model and Q, R whose discrete Riccati equation has a stabilising "
                          "solution ((A, B) stabilisable, (C'QC, A) detectable), or a matrix") from None


# Largest κ(H) accepted: the solver's factor updates refuse pivots below 1e-14 of the diagonal.
KAPPA_MAX = 1e13


def all_law_data(cfg: Config) -> dict[str, LawData]:
    """The law data of every controller of ``cfg``, by name."""
    return {n: law_data(s, cfg.vehicle) for n, s in cfg.controllers.items()}


def _sym(M: np.ndarray) -> np.ndarray:
    return 0.5 * (M + M.T)



# ------------------------------------------------------------------------------------------
# Reference computations


def gradient_extended(data: LawData, x, w, ud, u_prev=None) -> np.ndarray:
    """``F1 x + F2 w̃ + F3 u^d + F4`` accumulated in extended precision: with large gains
    (R = 1e-5 on the altitude thrust) its terms cancel heavily, and a double sum would
    lose several digits before the solve with H amplifies the loss by κ(H)."""
    q, ld = data.qp, np.longdouble
    f = (q.F1.astype(ld) @ np.asarray(x, ld) + q.F2.astype(ld) @ np.asarray(w, ld)
         + q.F3.astype(ld) @ np.asarray(ud, ld) + q.F4.astype(ld))
    if q.F5 is not None:
        f = f + q.F5.astype(ld) @ np.asarray(np.ravel(u_prev), ld)
    return f


def explicit_plan(data: LawData, x, w, ud, u_prev=None) -> np.ndarray:
    """Unconstrained optimum of all moves, ``-H⁻¹ f``, by a Cholesky solve with H (u_prev:
    the previous input, read with a rate weight Rd; u_ref clipped when not given)."""
    if data.qp.F5 is not None and u_prev is None:
        u_prev = np.clip(data.spec.u_ref, data.spec.u_min, data.spec.u_max)
    return -solve_refined(data.qp.H, gradient_extended(data, x, w, ud, u_prev))


def explicit_move(data: LawData, x, w, ud) -> np.ndarray:
    """The paper's law (52)-(53): first move of the unconstrained optimum, no clipping."""
    return explicit_plan(data, x, w, ud)[: data.spec.nu]



class PythonLaw:
    """The reference implementation of ``NAME_solve`` for one controller.

    ``solve(x, w, ud)`` returns ``(u, status)``: the first move of the plan chosen by the
    config's ``law``; ``plan`` is the last plan as an (N, nu) array. Controllers with
    more than input bounds keep the previous input (``u_prev``: u_ref after construction,
    then each solve's output; ``set_u_prev`` overrides it) and their row bounds, which
    ``set_bounds`` changes as the generated setters do.
    """

    def __init__(self, data: LawData, observer=None):
        self.data = data
        self.spec = data.spec
        self.observer = observer  # its mpcgen.observer.PythonObserver, or None
        s = data.spec
        self._qp = BoxQP(data.qp.H, data.lb, data.ub) if s.law in (Law.QP, Law.PWA) and not s.general \
            else None
        self._gqp = GeneralQP(data.H_full, data.rows.G) if s.general else None
        self.u_min, self.u_max = s.u_min.copy(), s.u_max.copy()
        if s.general:
            self.lo_base, self.hi_base = data.rows.lo_base.copy(), data.rows.hi_base.copy()
        self._lb, self._ub = data.lb, data.ub
        self.u_prev = np.clip(s.u_ref, s.u_min, s.u_max)
        self._plan = np.tile(np.clip(s.u_ref, s.u_min, s.u_max), (s.N, 1))
        self._plan_steps = 0  # moves of the last solved plan still ahead (general controllers)

    def set_u_prev(self, u) -> int:
        """The previous input u(k-1) of the next solve, as ``NAME_set_u_prev``: SOLVED, or
        BAD_INPUT (nothing changed) for a NaN, Inf or |u| above the input guard."""
        u = np.array(np.ravel(u), float)
        if not np.all(np.abs(u) <= self.spec.input_guard):
            return BAD_INPUT
        self.u_prev = u
        return SOLVED

    def set_bounds(self, kind: str, lo, hi) -> int:
        """Bounds "u" (inputs), "du" (rates) or "y" (outputs) from the next solve on, as
        ``NAME_set_KIND_bounds``: SOLVED, or BAD_INPUT (nothing changed) for a NaN, a minimum
        above its maximum, a side at the wrong infinity or an infinite input bound."""
        lo, hi = np.array(np.ravel(lo), float), np.array(np.ravel(hi), float)
        if not (np.all(lo <= hi) and np.all(lo < np.inf) and np.all(hi > -np.inf)) or (
                kind == "u" and not np.all(np.isfinite(lo) & np.isfinite(hi))):
            return BAD_INPUT  # (+inf, +inf) is an empty set, not an absent bound
        if kind == "y" and self.spec.y_soft is not None:  # soft outputs: no run-time setter
            return BAD_INPUT
        if kind == "u":
            self.u_min, self.u_max = lo.copy(), hi.copy()
            self._lb, self._ub = np.tile(lo, self.spec.N), np.tile(hi, self.spec.N)
            if self._qp is not None:
                self._qp = BoxQP(self.data.qp.H, self._lb, self._ub)
        if self.spec.general:
            sel = self.data.rows.kind == {"u": 0, "du": 1, "y": 2}[kind]
            comp = self.data.rows.comp[sel]
            self.lo_base[sel], self.hi_base[sel] = lo[comp], hi[comp]
        return SOLVED

    def _safe(self) -> np.ndarray:
        """u_ref clipped to the input bounds in force."""
        return np.clip(self.spec.u_ref, self.u_min, self.u_max)

    def solve(self, x, w, ud) -> tuple[np.ndarray, int]:
        """The first move and status of the configured law for state ``x``, references
        ``w`` and desired input ``ud`` (the plan is kept for :meth:`plan`)."""
        s = self.spec
        vals = np.concatenate([np.ravel(x), np.ravel(w), np.ravel(ud)])
        if not np.all(np.isfinite(vals)) or np.abs(vals).max() > s.input_guard:
            return self._safe(), BAD_INPUT
        if self._gqp is not None:
            return self._solve_general(np.ravel(x), np.ravel(w), np.ravel(ud))
        if self._qp is None:
            z = np.clip(explicit_plan(self.data, x, w, ud), self._lb, self._ub)
        else:
            f = gradient_extended(self.data, np.ravel(x), np.ravel(w), np.ravel(ud))
            z = self._qp.solve(np.asarray(f, dtype=float))
        self._plan = z.reshape(s.N, s.nu)
        tol = 1e-9 * (1 + np.maximum(np.abs(self._lb), np.abs(self._ub)))
        active = np.any((z <= self._lb + tol) | (z >= self._ub - tol))
        if self._qp is None:  # explicit law: "active" means the first move was clipped
            u_unc = explicit_move(self.data, x, w, ud)
            active = np.any(np.abs(u_unc - z[: s.nu]) > 0)
        return z[: s.nu].copy(), SOLVED_ACTIVE if active else SOLVED

    def _solve_general(self, x, w, ud):
        d, s, rows = self.data, self.spec, self.data.rows
        f = np.asarray(gradient_extended(d, x, w, ud, self.u_prev), dtype=float)
        f = np.concatenate([f, rows.slack_linear])  # the slacks' exact L1 weights
        e = rows.E @ np.concatenate([x, self.u_prev])
        lo, hi = self.lo_base + rows.off + e, self.hi_base + rows.off + e
        z = self._gqp.solve(f, lo, hi)
        if z is None:  # the last solved plan shifted by one step, else the safe output
            nxt = self._plan[1] if self._plan_steps > 1 else None
            if nxt is not None and np.all((nxt >= self.u_min) & (nxt <= self.u_max)):
                self._plan = np.vstack([self._plan[1:], self._plan[-1:]])
                self._plan_steps -= 1
                u = self._plan[0].copy()
            else:
                self._plan_steps, u = 0, self._safe()
            self.u_prev = u.copy()
            return u, INFEASIBLE
        self._plan_steps = s.N
        self._plan = np.clip(d.qp.expand(z[: d.nz]).reshape(s.N, s.nu), self.u_min, self.u_max)
        g = rows.G @ z
        tol = 1e-9 * (1 + np.abs(g))
        active = np.any((g >= hi - tol) | (g <= lo + tol))
        u = np.clip(z[: s.nu], self.u_min, self.u_max)
        self.u_prev = u.copy()
        return u, SOLVED_ACTIVE if active else SOLVED

    @property
    def plan(self) -> np.ndarray:
        """The last plan, (N, nu)."""
        return self._plan.copy()


def python_laws(cfg: Config) -> dict[str, PythonLaw]:
    """The reference laws of every controller of ``cfg``, by name."""
    obs = {n: PythonObserver(d) for n, d in observer_designs(cfg).items()}
    return {n: PythonLaw(d, obs.get(n)) for n, d in all_law_data(cfg).items()}
