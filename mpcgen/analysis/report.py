"""What ``mpcgen check`` reports about each controller, before any code is generated."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mpcgen.analysis.work_bound import region_of
from mpcgen.laws import LawData
from mpcgen.precision import precision_warning


@dataclass(frozen=True)
class ControllerReport:
    name: str
    nx: int
    nu: int
    ny: int
    N: int
    Ts: float
    nz: int
    cond_H: float
    controllable: bool
    stabilizable: bool
    Kx: np.ndarray  # first-move gain on the state, (nu, nx)
    Kw: np.ndarray  # first-move gain on the references summed over the horizon, (nu, ny)
    Kud: np.ndarray  # on u^d, (nu, nu)
    k0: np.ndarray  # constant term (from the affine model term), (nu,)


def controllability_rank(A: np.ndarray, B: np.ndarray) -> int:
    """Rank of the controllability matrix [B, AB, ..., A^(n-1) B]."""
    n = A.shape[0]
    blocks, M = [], B
    for _ in range(n):
        blocks.append(M)
        M = A @ M
    return int(np.linalg.matrix_rank(np.hstack(blocks)))


def is_stabilizable(A: np.ndarray, B: np.ndarray, tol: float = 1e-9) -> bool:
    """Discrete-time PBH test: rank [A - λI, B] = n for every eigenvalue |λ| >= 1."""
    n = A.shape[0]
    for lam in np.linalg.eigvals(A):
        if abs(lam) >= 1 - tol:
            if np.linalg.matrix_rank(np.hstack([A - lam * np.eye(n), B]), tol=1e-8) < n:
                return False
    return True


def controller_report(d: LawData) -> ControllerReport:
    """The structural facts and first-move gains of one controller (``mpcgen check``)."""
    s, m = d.spec, d.model
    K = d.G[: s.nu]
    Kx = K[:, : s.nx]
    Kw = K[:, s.nx : s.nx + s.N * s.ny].reshape(s.nu, s.N, s.ny).sum(axis=1)
    Kud = K[:, s.nx + s.N * s.ny :]
    n = s.nx_model
    return ControllerReport(
        name=s.name, nx=s.nx, nu=s.nu, ny=s.ny, N=s.N, Ts=s.Ts, nz=d.nz, cond_H=d.cond_H,
        # of the model's own states: the disturbance states are constant by design
        controllable=controllability_rank(m.A[:n, :n], m.B[:n]) == n,
        stabilizable=is_stabilizable(m.A[:n, :n], m.B[:n]), Kx=Kx, Kw=Kw, Kud=Kud, k0=d.g0[: s.nu],
    )


def _fmt_matrix(M: np.ndarray, rows, cols, indent: str = "      ") -> list[str]:
    w = max(10, max(len(c) for c in cols) + 1)
    out = [indent + " " * 10 + "".join(f"{c:>{w}}" for c in cols)]
    for r, row in zip(rows, M + 0.0):  # + 0.0 turns -0 into 0
        out.append(indent + f"{r:<10}" + "".join(f"{v:>{w}.4g}" for v in row))
    return out


def _model_lines(s) -> list[str]:
    """The operating point of a CasADi model and the terminal cost, when there are any."""
    out = []
    m = s.model
    if not isinstance(m, str) and m.x_op is not None:
        lab = s.labels
        xs = ", ".join(f"{n} {v:.6g}" for n, v in zip(lab["states"], m.x_op))
        us = ", ".join(f"{n} {v:.6g}" for n, v in zip(lab["inputs"], m.u_op))
        out.append(f"  linearised at x_op ({xs}), u_op ({us})")
    if s.terminal is not None:
        out.append("  terminal cost " + ("from the discrete Riccati equation (dare)"
                                         if isinstance(s.terminal, str) else "P (given)"))
    return out


def _precision_notes(d: LawData) -> str:
    """What cond(H) means for the builds: too large for float, or for an accurate double."""
    notes = [what for what, prec in (("too large for a float build", "float"),
                                      ("results in double may be inaccurate", "double"))
             if precision_warning(d, prec)]
    return f"  ({'; '.join(notes)})" if notes else ""


def format_report(d: LawData, r: ControllerReport) -> str:
    """``controller_report`` as the text ``mpcgen check`` prints."""
    s = d.spec
    lab = s.labels
    model = s.model if isinstance(s.model, str) else s.model.source
    if not isinstance(s.model, str) and s.model.discrete:
        model += ", discrete time"
    lines = [
        f"controller {r.name}  ({model}, law {s.law.value})",
        f"  states {r.nx} ({', '.join(lab['states'])}), inputs {r.nu} ({', '.join(lab['inputs'])}),"
        f" outputs {r.ny} ({', '.join(lab['outputs'])})",
        f"  Ts {r.Ts:g} s ({1 / r.Ts:g} Hz), horizon N {r.N} ({r.N * r.Ts:g} s), QP size {r.nz}",
        f"  Q diag {np.diag(s.Q).tolist()}, R diag {np.diag(s.R).tolist()}",
        f"  bounds u_min {s.u_min.tolist()}, u_max {s.u_max.tolist()}, u_ref {s.u_ref.tolist()}",
        *_model_lines(s),
        f"  cond(H) {r.cond_H:.3g}" + _precision_notes(d)
        + (f"; with the slack weights {d.cond_H_slack:.3g}" if d.cond_H_slack != d.cond_H else ""),
        f"  controllable {'yes' if r.controllable else 'no'}, stabilizable {'yes' if r.stabilizable else 'NO'}",
        "  first-move gains u = Kx x + Kw w + Kud ud + k0 (Kw summed over the horizon):",
    ]
    lines += _fmt_matrix(r.Kx, lab["inputs"], [f"Kx.{c}" for c in lab["states"]])
    lines += _fmt_matrix(r.Kw, lab["inputs"], [f"Kw.{c}" for c in lab["outputs"]])
    lines.append(f"      k0 {np.array2string(r.k0 + 0.0, precision=4)}")
    return "\n".join(lines)


def contradictory_rows(d: LawData) -> str | None:
    """Why the hard rows of a general controller can never be met together over the region
    ``check`` samples (mpcgen.analysis.work_bound.region_of): the feasibility LP (scipy's HiGHS) over the
    moves, the slacks, the state and the previous input in the region is infeasible. None
    when some point meets them, or without rows."""
    import scipy.optimize

    rows = d.rows
    if rows is None:
        return None
    s = d.spec
    r, desc = region_of(s)
    nzv = rows.G.shape[1]
    A = np.hstack([rows.G, -rows.E])  # G z - E q within [lo0, hi0]
    up, dn = np.isfinite(rows.hi0), np.isfinite(rows.lo0)
    A_ub = np.vstack([A[up], -A[dn]])
    b_ub = np.concatenate([rows.hi0[up], -rows.lo0[dn]])
    bounds = [(None, None)] * nzv + list(zip(r.x_lo, r.x_hi)) + list(zip(r.up_lo, r.up_hi))
    with np.errstate(all="ignore"):
        res = scipy.optimize.linprog(np.zeros(A.shape[1]), A_ub=A_ub, b_ub=b_ub, bounds=bounds,
                                     method="highs")
    if res.status == 2:
        return (f"its hard rows are contradictory: no input sequence meets them for any state of "
                f"the region ({desc}; feasibility LP)")
    return None

