"""The public constrained benchmark's problem: the inverted pendulum on a cart of the config
(``configs/cartpole.toml``) at each horizon N, its closed-loop instances, and their
high-accuracy references.

The problem at horizon N is the config's single controller with ``N`` moves, its constraint
tables made hard and extended to the predicted steps 1..N (the benchmark's state
constraints: the same bounds at every step, no slack), everything else as configured. Its
condensed QP, ``min ½ zᵀHz + fᵀz, lo <= G z <= hi`` over the N·nu moves, is what mpcgen,
DAQP, OSQP and cvxpygen are given; TinyMPC solves the same MPC in its own sparse form.

Instances come from the config's ``[[sim.scenario]]`` tables flown on the discrete linear
model without noise, the current reference held over the horizon (as ``mpcgen sim`` does
without preview), each input the reference's first move: the sequence is the optimal closed
loop, and every solver sees the same instances in the same order. The reference of an
instance is Clarabel's interior-point solution (tolerances 1e-12) polished on the active set
its multipliers show (an exact KKT solve), kept when its KKT residual is at most Clarabel's.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from firmware_sim.generic import scenarios
from mpcgen.bench.measure import run_timing
from mpcgen.bench.toolchain import log
from mpcgen.config.readers import ConfigError
from mpcgen.config.types import Config
from mpcgen.discretise import discrete_model
from mpcgen.laws import LawData, law_data
from mpcgen.reference import kkt_residual_general

HORIZONS = (50, 75, 100, 125)


def bench_config(cfg: Config, N: int) -> Config:
    """``cfg`` with its controller at horizon ``N`` and its constraint tables hard on steps
    1..N (see the module docstring)."""
    if len(cfg.controllers) != 1:
        raise ConfigError("controllers", sorted(cfg.controllers),
                          "exactly one controller (the public benchmark's MPC)")
    name, spec = next(iter(cfg.controllers.items()))
    if not spec.constraints and spec.y_min is None:
        raise ConfigError(f"controllers.{name}", "no state constraints",
                          "a controller with [[constraint]] tables or y_min/y_max (the "
                          "benchmark's state constraints)")
    cons = tuple(dataclasses.replace(c, soft=None, steps=tuple(range(1, N + 1)))
                 for c in spec.constraints)
    spec = dataclasses.replace(spec, N=N, constraints=cons)
    return dataclasses.replace(cfg, controllers={name: spec})


@dataclass
class Problem:
    """The condensed QP of one horizon as the drivers build it from the parameters
    ``p = [x; w; ud; u_prev]``: ``f = Fp p + f0``, ``lo = lo0 + E q``, ``hi = hi0 + E q``
    with ``q = [x; u_prev]``."""

    cfg: Config
    data: LawData
    H: np.ndarray
    G: np.ndarray
    Fp: np.ndarray
    f0: np.ndarray
    lo0: np.ndarray
    hi0: np.ndarray
    E: np.ndarray

    @property
    def N(self) -> int:
        """The horizon."""
        return self.data.spec.N

    @property
    def nz(self) -> int:
        """QP variables (the moves)."""
        return self.H.shape[0]

    @property
    def m(self) -> int:
        """QP rows (input bounds first, then the state constraints)."""
        return self.G.shape[0]

    @property
    def n_input_rows(self) -> int:
        """Rows that are bounds on one move each (the first ones)."""
        return int(np.sum(self.data.rows.kind == 0))

    @property
    def n_param(self) -> int:
        """Length of p."""
        return self.Fp.shape[1]

    def split(self, p: np.ndarray) -> tuple:
        """(x, w, ud, u_prev) of parameter vectors p (rows)."""
        s = self.data.spec
        a, b = s.nx, s.nx + s.N * s.ny
        return p[..., :a], p[..., a:b], p[..., b:b + s.nu], p[..., b + s.nu:]

    def qp(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(f, lo, hi) of one instance."""
        x, _, _, up = self.split(p)
        q = np.concatenate([x, up])
        return self.Fp @ p + self.f0, self.lo0 + self.E @ q, self.hi0 + self.E @ q


def problem(cfg: Config, N: int) -> Problem:
    """The benchmark's QP at horizon ``N``."""
    bc = bench_config(cfg, N)
    spec = next(iter(bc.controllers.values()))
    d = law_data(spec, bc.vehicle)
    rows, q = d.rows, d.qp
    if rows.slack_weight.size:
        raise ConfigError(f"controllers.{spec.name}", "soft rows", "hard rows only")
    F5 = q.F5 if q.F5 is not None else np.zeros((d.nz, spec.nu))
    Fp = np.hstack([q.F1, q.F2, q.F3, F5])
    return Problem(bc, d, np.asarray(q.H, float), rows.G, Fp, np.asarray(q.F4, float),
                   rows.lo0, rows.hi0, rows.E)


def single_thread_blas() -> None:
    """Make OpenBLAS (numpy's and scipy's) use one thread: the references' many small dense
    solves are many times slower with threads on a shared machine."""
    import ctypes

    try:
        with open("/proc/self/maps") as fh:
            libs = {ln.split()[-1] for ln in fh if "openblas" in ln.lower()}
    except OSError:
        return
    for path in libs:
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for sym in ("scipy_openblas_set_num_threads64_", "scipy_openblas_set_num_threads",
                    "openblas_set_num_threads64_", "openblas_set_num_threads"):
            if hasattr(lib, sym):
                getattr(lib, sym)(1)
                break


def _polish(H, G, f, lo, hi, up, dn):
    """The KKT point on the rows ``up`` (at hi) and ``dn`` (at lo), or None when singular."""
    import scipy.linalg

    act = np.flatnonzero(up | dn)
    if act.size:  # a linearly independent subset of the rows (QR with column pivoting)
        _, Rq, piv = scipy.linalg.qr(G[act].T, mode="economic", pivoting=True)
        d = np.abs(np.diag(Rq))
        act = np.sort(act[piv[: int(np.sum(d > 1e-10 * max(1.0, d.max())))]])
    n, k = H.shape[0], act.size
    b = np.where(up[act], hi[act], lo[act])
    K = np.block([[H, G[act].T], [G[act], np.zeros((k, k))]])
    rhs = np.concatenate([-f, b])
    try:
        sol = np.linalg.solve(K, rhs)
        sol += np.linalg.solve(K, rhs - K @ sol)  # one step of iterative refinement
    except np.linalg.LinAlgError:
        return None
    lam = np.zeros(G.shape[0])
    lam[act] = sol[n:]
    return sol[:n], lam


class Reference:
    """The high-accuracy solver of the benchmark's QP (see the module docstring)."""

    def __init__(self, prob: Problem):
        import clarabel
        import scipy.sparse as sp

        self.prob, self._clarabel, self._sp = prob, clarabel, sp
        self.P = sp.csc_matrix(np.triu(prob.H))
        G = prob.G
        self.A = sp.csc_matrix(np.vstack([G, -G]))
        s = clarabel.DefaultSettings()
        s.verbose = False
        s.tol_gap_abs = s.tol_gap_rel = s.tol_feas = 1e-10
        s.max_iter = 400
        self.settings = s

    def solve(self, p: np.ndarray) -> tuple[np.ndarray, float]:
        """The reference plan of parameters ``p`` and its KKT residual."""
        prob = self.prob
        f, lo, hi = prob.qp(p)
        b = np.concatenate([np.where(np.isfinite(hi), hi, 1e20), np.where(np.isfinite(lo), -lo, 1e20)])
        cones = [self._clarabel.NonnegativeConeT(b.size)]
        sol = self._clarabel.DefaultSolver(self.P, f, self.A, b, cones, self.settings).solve()
        z, y = np.array(sol.x), np.array(sol.z)
        m = prob.m
        lam = y[:m] - y[m:]
        best = (kkt_residual_general(prob.H, f, prob.G, lo, hi, z, lam), z)
        g = prob.G @ z
        for tol in (1e-7, 1e-9, 1e-5):  # active sets from the multipliers, then the sides
            scale = tol * (1 + np.abs(lam).max())
            near = tol * np.maximum(1.0, np.abs(g))
            for upm, dnm in ((lam > scale, lam < -scale),
                             (hi - g <= near, (g - lo <= near) & ~(hi - g <= near))):
                r = _polish(prob.H, prob.G, f, lo, hi, upm, dnm)
                if r is not None:
                    k = kkt_residual_general(prob.H, f, prob.G, lo, hi, *r)
                    if k <= best[0]:
                        best = (k, r[0])
                    if k <= 1e-13:
                        return best[1], best[0]
        return best[1], best[0]


@dataclass
class Instances:
    """The closed-loop instances of one horizon: parameters ``p`` (n, n_param), reference
    plans (n, nz) and their KKT residuals, the scenario of each instance, and whether a row
    is active at the reference."""

    p: np.ndarray
    plans: np.ndarray
    residual: np.ndarray
    scenario: list[str]
    active: np.ndarray

    @property
    def n(self) -> int:
        """Number of instances."""
        return self.p.shape[0]


def instances(prob: Problem, max_per_scenario: int | None = None) -> Instances:
    """The config's scenarios flown on the linear model by the reference law."""
    single_thread_blas()
    spec = prob.data.spec
    dm = discrete_model(spec, prob.cfg.vehicle)
    ref = Reference(prob)
    ps, plans, res, names, act = [], [], [], [], []
    for sc in scenarios(prob.cfg):
        x = sc.x0.astype(float).copy()
        u_prev = np.clip(spec.u_ref, spec.u_min, spec.u_max).astype(float)
        n = round(sc.duration / spec.Ts)
        if max_per_scenario is not None:
            n = min(n, max_per_scenario)
        for k in range(n):
            w = np.tile(sc.reference(np.array([k * spec.Ts]))[0], spec.N)
            p = np.concatenate([x, w, spec.u_ref, u_prev])
            z, r = ref.solve(p)
            _, lo, hi = prob.qp(p)
            g = prob.G @ z
            tol = 1e-9 * (1 + np.abs(g))
            ps.append(p)
            plans.append(z)
            res.append(r)
            names.append(sc.name)
            act.append(bool(np.any((g >= hi - tol) | (g <= lo + tol))))
            u = z[: spec.nu]
            x = dm.A @ x + dm.B @ u + dm.c
            u_prev = u.copy()
    return Instances(np.array(ps), np.array(plans), np.array(res), names, np.array(act))


def exact_on_active_set(prob: Problem, p: np.ndarray, z: np.ndarray, tol: float = 1e-9):
    """The KKT point on the rows a plan ``z`` holds at a side (within ``tol``), when it is
    primal feasible (to 1e-12 of each side's scale) and its multipliers have the right signs;
    else None. Returns (plan, cost)."""
    f, lo, hi = prob.qp(p)
    g = prob.G @ z
    near_hi = hi - g <= tol * np.maximum(1.0, np.abs(hi))
    near_lo = (g - lo <= tol * np.maximum(1.0, np.abs(lo))) & ~near_hi
    r = _polish(prob.H, prob.G, f, lo, hi, near_hi, near_lo)
    if r is None:
        return None
    zz, lam = r
    gg = prob.G @ zz
    slack = 1e-12 * (1.0 + np.maximum(np.abs(lo), np.abs(hi)))
    if np.any(gg > hi + slack) or np.any(gg < lo - slack):
        return None
    lam_tol = 1e-9 * (1.0 + np.abs(lam).max())
    if np.any(lam[near_hi] < -lam_tol) or np.any(lam[near_lo] > lam_tol):
        return None
    return zz, float(0.5 * zz @ prob.H @ zz + f @ zz)


def improve_references(prob: Problem, ins: Instances, plans: list[np.ndarray]) -> list[int]:
    """Where a solver's first move (of ``plans``) differs from the reference, and the
    reference is not an exact KKT point of its own active set (the interior-point solution
    can end a hair inside a row the optimum holds, and on this ill-conditioned QP that hair
    moves the first move) while the exact solution on the solver's active set is one
    (:func:`exact_on_active_set`), that solution becomes the reference (the cheapest of those,
    H being positive definite they agree up to its conditioning). Returns the instances
    changed."""
    changed = []
    for i in range(ins.n):
        z0 = ins.plans[i]
        differ = [s for s in plans if abs(s[i, 0] - z0[0]) > 1e-9 * (1.0 + abs(z0[0]))]
        if not differ:
            continue
        own = exact_on_active_set(prob, ins.p[i], z0)
        if own is not None and abs(own[0][0] - z0[0]) <= 1e-9 * (1.0 + abs(z0[0])):
            continue  # the reference is exact: the solvers are off
        cands = [r for r in (exact_on_active_set(prob, ins.p[i], s[i]) for s in differ) if r]
        if cands:
            ins.plans[i] = min(cands, key=lambda r: r[1])[0]
            changed.append(i)
    return changed


ACCURACY = 1e-6  # the tuned settings' target: first move within this of the reference


def accuracy(sol: np.ndarray, ins: Instances, nu: int) -> dict:
    """The first moves of ``sol`` against the instances' reference plans: the max, 99th
    percentile and median error, and whether the max is within ACCURACY."""
    err = np.abs(sol[:, :nu] - ins.plans[:, :nu]).max(axis=1)
    err = np.where(np.isfinite(err), err, np.inf)
    return {"max": float(err.max()), "p99": float(np.percentile(err, 99)),
            "median": float(np.median(err)), "within": bool(err.max() <= ACCURACY)}


def tuned(make, ladder, ins: Instances, io_dir: Path, nu: int):
    """The driver of the loosest tolerance of ``ladder`` (``make(tol) -> (driver, info)``)
    whose first moves are all within ACCURACY of the reference (else the tightest)."""
    tried = []
    for tol in ladder:
        drv, info = make(tol)
        r = run_timing(drv, ins.n, 1, io_dir)
        acc = accuracy(r["solution"], ins, nu)
        log(f"{drv.solver} at tolerance {tol:g}: first moves within {acc['max']:.1e}")
        tried.append({"tol": tol, "max_error": acc["max"]})
        if acc["within"]:
            break
    info = dict(info, ladder=tried, timed="the ladder's run (one repetition)")
    if not acc["within"]:
        info["note"] = f"no tolerance of the ladder reached {ACCURACY:g}"
    return drv, dict(info, timing=r)
