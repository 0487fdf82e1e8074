"""A worst-case bound on the work of ``NAME_qp``, beside each loop's time budget.

Method (stated plainly, because it is not a proof): a **sampled worst case**. The dual
active-set method terminates finitely, but the only a-priori bound on its iterations is
combinatorial (the number of active sets), useless for a time budget. So ``NAME_qp`` of the
compiled controller is run on ``samples`` instances drawn uniformly from a stated region of
states and references, each once from a cold start and once warm-started from the previous
(unrelated, so pessimistic) instance's active set; the largest iteration count seen is the
sampled worst case, and the certified figure is that count times a safety factor of 2.
The time estimate is the host time of the worst instance (median of repeated runs) times
the target scale factor of ``[target]``.

The region: for the quadrotor models, states and references within flight envelopes
(below); for matrix models, every state and reference within ±1. ``u^d`` is ``u_ref``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from .config import Config, ControllerSpec

SAFETY = 2

# Flight envelopes (low, high) per state and per output reference of the named models.
REGIONS = {
    "quadrotor.altitude": {"x": [(0.0, 3.0), (-2.0, 2.0)], "w": [(0.0, 3.0)]},
    "quadrotor.xy": {"x": [(-2.0, 2.0), (-2.0, 2.0), (-2.0, 2.0), (-2.0, 2.0)],
                     "w": [(-2.0, 2.0), (-2.0, 2.0)]},
    "quadrotor.attitude": {"x": [(-0.785, 0.785), (-3.0, 3.0)] * 2 + [(-np.pi, np.pi), (-3.0, 3.0)],
                           "w": [(-0.785, 0.785), (-0.785, 0.785), (-np.pi, np.pi)]},
}
REGIONS["quadrotor.attitude_lag"] = {  # the delivered torques within the stock limits
    "x": REGIONS["quadrotor.attitude"]["x"] + [(-1.09, 1.09), (-0.90, 0.90), (-0.098, 0.098)],
    "w": REGIONS["quadrotor.attitude"]["w"]}


@dataclass
class WorkBound:
    name: str
    samples: int
    region: str
    max_iter_cold: int
    max_iter_warm: int
    bound: int
    cap: int
    worst_host_us: float
    target_us: float
    budget_us: float
    method: str = "sampled worst case x2 (not a proof)"


def region_of(spec: ControllerSpec) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, str]:
    """Lower and upper corners for x and for one step of w, and a description."""
    if isinstance(spec.model, str) and spec.model in REGIONS:
        r = REGIONS[spec.model]
        xl, xh = np.array(r["x"]).T
        wl, wh = np.array(r["w"]).T
        lab = spec.labels
        desc = ", ".join(f"{n} in [{a:g}, {b:g}]" for n, a, b in zip(lab["states"], xl, xh))
        desc += "; references " + ", ".join(f"{n} in [{a:g}, {b:g}]" for n, a, b in zip(lab["outputs"], wl, wh))
        if spec.nd:  # disturbance estimates: a tenth of each input's range either way
            span = 0.1 * (spec.u_max - spec.u_min) if spec.observer.disturbance == "input" else np.ones(spec.nd)
            xl, xh = np.concatenate([xl, -span]), np.concatenate([xh, span])
            desc += "; disturbance estimates " + ", ".join(
                f"{n} in [{-a:g}, {a:g}]" for n, a in zip(lab["states"][spec.nx_model:], span))
        return xl, xh, wl, wh, desc
    return (-np.ones(spec.nx), np.ones(spec.nx), -np.ones(spec.ny), np.ones(spec.ny),
            "every state and reference in [-1, 1]")


def budget_of(cfg: Config, spec: ControllerSpec) -> float:
    """The time budget of one controller's solve in microseconds: ``target.budget_us.NAME``,
    else ``target.default_budget_fraction`` of its sample time."""
    return cfg.target.budget_us.get(spec.name, cfg.target.default_budget_fraction * spec.Ts * 1e6)


def qp_work_bounds(cfg: Config, module, samples: int = 5000, seed: int = 0) -> dict[str, WorkBound]:
    """The sampled worst case of every controller's ``NAME_qp`` (see the module docstring)."""
    from .runtime import CController

    out = {}
    for name, spec in cfg.controllers.items():
        ctl = CController(module, name)
        rng = np.random.default_rng(seed)
        xl, xh, wl, wh, desc = region_of(spec)
        X = rng.uniform(xl, xh, size=(samples, spec.nx))
        W = rng.uniform(np.tile(wl, spec.N), np.tile(wh, spec.N), size=(samples, spec.N * spec.ny))
        cold = warm = 0
        worst = (0, None)
        for k in range(samples):
            ctl.init()
            ctl.qp(X[k], W[k], spec.u_ref)
            cold = max(cold, ctl.iterations)
            if ctl.iterations >= worst[0]:
                worst = (ctl.iterations, k)
            if k > 0:  # warm start from the previous, unrelated instance
                ctl.init()
                ctl.qp(X[k - 1], W[k - 1], spec.u_ref)
                ctl.qp(X[k], W[k], spec.u_ref)
                warm = max(warm, ctl.iterations)
        k = worst[1]
        reps = []
        for _ in range(200):
            ctl.init()
            t0 = time.perf_counter_ns()
            ctl.qp(X[k], W[k], spec.u_ref)
            reps.append((time.perf_counter_ns() - t0) / 1e3)
        host = float(np.median(reps))
        out[name] = WorkBound(
            name=name, samples=samples, region=desc, max_iter_cold=cold, max_iter_warm=warm,
            bound=SAFETY * max(cold, warm, 1), cap=spec.qp_max_iter, worst_host_us=host,
            target_us=host * cfg.target.scale, budget_us=budget_of(cfg, spec),
        )
    return out


def format_bounds(bounds: dict[str, WorkBound]) -> str:
    """The QP work bounds as the text ``mpcgen check`` prints (unless --no-certify)."""
    lines = ["QP work bound (sampled worst case x2, not a proof; host time includes the Python call):"]
    for b in bounds.values():
        flag = "" if b.bound <= b.cap else "  (above the iteration cap qp_max_iter!)"
        over = "" if b.target_us <= b.budget_us else "  OVER BUDGET"
        lines.append(
            f"  {b.name:<10} {b.samples} samples: worst {max(b.max_iter_cold, b.max_iter_warm)} iterations "
            f"(cold {b.max_iter_cold}, warm {b.max_iter_warm}) -> bound {b.bound}, cap {b.cap}{flag}; "
            f"worst solve {b.worst_host_us:.1f} us here, ~{b.target_us:.0f} us on target vs budget "
            f"{b.budget_us:.0f} us{over}"
        )
        lines.append(f"             region: {b.region}")
    return "\n".join(lines)
