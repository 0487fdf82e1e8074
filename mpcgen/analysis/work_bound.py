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

The region: ``[controllers.NAME.region]``, completed by the defaults of
:func:`mpcgen.config.region.default_region` (for the quadrotor models flight envelopes and
the reference the cascade feeds the loop, a ramp or a held set point; for matrix models every
state and a constant reference within ±1; ``u^d`` and ``u(k-1)`` at ``u_ref``).
``mpcgen check --certify`` proves the exact worst case over the same region
(:mod:`mpcgen.partition.certificate`, :mod:`mpcgen.partition.regions`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from mpcgen.analysis.pwa_cost import format_pwa_cost, pwa_cost
from mpcgen.config.region import describe, region_of_spec, sample
from mpcgen.config.types import Config, ControllerSpec
from mpcgen.laws import law_data
from mpcgen.partition.certificate import certify_controller, certify_warm, replay
from mpcgen.runtime import CController

SAFETY = 2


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


def region_of(spec: ControllerSpec):
    """The region of ``spec`` (:class:`~mpcgen.config.region.RegionSpec`) and its description."""
    r = region_of_spec(spec)
    return r, describe(spec, r)


def budget_of(cfg: Config, spec: ControllerSpec) -> float:
    """The time budget of one controller's solve in microseconds: ``target.budget_us.NAME``,
    else ``target.default_budget_fraction`` of its sample time."""
    return cfg.target.budget_us.get(spec.name, cfg.target.default_budget_fraction * spec.Ts * 1e6)


def qp_work_bounds(cfg: Config, module, samples: int = 5000, seed: int = 0) -> dict[str, WorkBound]:
    """The sampled worst case of every controller's ``NAME_qp`` (see the module docstring)."""
    out = {}
    for name, spec in cfg.controllers.items():
        ctl = CController(module, name)
        rng = np.random.default_rng(seed)
        r, desc = region_of(spec)
        X, W, UD, UP = sample(spec, r, rng, samples)

        def solve(k):
            if spec.general:
                ctl.set_u_prev(UP[k])
            ctl.qp(X[k], W[k], UD[k])

        cold = warm = 0
        worst = (0, None)
        for k in range(samples):
            ctl.init()
            solve(k)
            cold = max(cold, ctl.iterations)
            if ctl.iterations >= worst[0]:
                worst = (ctl.iterations, k)
            if k > 0:  # warm start from the previous, unrelated instance
                ctl.init()
                solve(k - 1)
                solve(k)
                warm = max(warm, ctl.iterations)
        k = worst[1]
        reps = []
        for _ in range(200):
            ctl.init()
            t0 = time.perf_counter_ns()
            solve(k)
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


@dataclass
class CertifiedBound:
    """The certified worst case of one controller (``mpcgen check --certify``)."""

    name: str
    status: str  # "certified", "stopped" (partition limit) or "not covered"
    cold: object | None  # mpcgen.partition.certificate.ControllerCertificate
    warm: object | None
    replay_cold: int | None  # iterations of the compiled C at the cold witness
    replay_warm: int | None
    cap: int
    target_us: float
    budget_us: float
    region: str
    why: str = ""
    pwa: object | None = None  # law "pwa": its mpcgen.analysis.pwa_cost.PwaCost

    @property
    def worst(self) -> int:
        """The certified worst case over the starts certified."""
        return max(c.worst for c in (self.cold, self.warm) if c is not None)


def _partitions(d, r, warm: bool, max_regions: int, max_seconds, progress=None):
    """The cold start's certificate of one controller and, when ``warm`` (and the cold one is
    complete), the warm start's (a process of its own in :func:`certified_bounds`)."""
    cold = certify_controller(d, r, max_regions=max_regions, progress=progress,
                              max_seconds=max_seconds)
    w = certify_warm(d, r, cold, max_regions=max_regions, progress=progress,
                     max_seconds=max_seconds) if warm and cold.complete else None
    return cold, w


def certified_bounds(cfg: Config, module, warm: bool = False, max_regions: int = 20000,
                     progress=None, max_seconds: float | None = None,
                     workers: int | None = None) -> dict[str, CertifiedBound]:
    """The exact worst-case iterations of every QP controller's ``NAME_qp`` over its region
    (:mod:`mpcgen.partition.certificate`, :mod:`mpcgen.partition.regions`), each witness replayed
    through the compiled C of ``module``. The partitions run in parallel: the largest
    controller's here (reporting ``progress``), the others in ``workers - 1`` processes
    (default: one per further core, at most one per controller)."""
    import concurrent.futures as cf
    import os

    out, jobs = {}, {}
    for name, spec in cfg.controllers.items():
        r, desc = region_of(spec)
        base = dict(cap=spec.qp_max_iter, budget_us=budget_of(cfg, spec), region=desc)
        if spec.law.value not in ("qp", "pwa") or spec.general:
            why = ("the explicit law solves no QP" if spec.law.value == "explicit" else
                   "the general-inequality solver (templates/solver_general.c) is not certified")
            out[name] = CertifiedBound(name, "not covered", None, None, None, None, target_us=0.0,
                                       why=why, **base)
            continue
        jobs[name] = (spec, law_data(spec, cfg.vehicle), r, base)
    if not jobs:
        return out
    main = max(jobs, key=lambda n: (jobs[n][1].nz, n))  # the largest partition, with progress
    rest = [n for n in jobs if n != main]
    workers = (os.cpu_count() or 1) if workers is None else workers
    parts = {}
    pool = cf.ProcessPoolExecutor(min(workers - 1, len(rest))) if rest and workers > 1 else None
    try:
        futs = {n: pool.submit(_partitions, jobs[n][1], jobs[n][2], warm, max_regions,
                               max_seconds) for n in rest} if pool else {}
        parts[main] = _partitions(jobs[main][1], jobs[main][2], warm, max_regions, max_seconds,
                                  progress)
        for n in rest:
            parts[n] = futs[n].result() if pool else _partitions(
                jobs[n][1], jobs[n][2], warm, max_regions, max_seconds, progress)
    finally:
        if pool is not None:
            pool.shutdown(cancel_futures=True)
    for name in jobs:  # in the config's order
        spec, d, r, base = jobs[name]
        cold, w = parts[name]
        if not cold.complete or (w is not None and not w.complete):
            why = cold.why if not cold.complete else w.why
            out[name] = CertifiedBound(name, "stopped", cold, w, None, None, target_us=0.0,
                                       why=why, **base)
            continue
        ctl = CController(module, name)
        rc = replay(ctl, cold)
        rw = replay(ctl, w) if w is not None else None
        worst = w if w is not None and w.worst > cold.worst else cold
        reps = []
        for _ in range(200):
            t0 = time.perf_counter_ns()
            replay(ctl, worst)
            reps.append((time.perf_counter_ns() - t0) / 1e3)
        out[name] = CertifiedBound(name, "certified", cold, w, rc, rw,
                                   target_us=float(np.median(reps)) * cfg.target.scale, **base)
        if spec.law.value == "pwa":  # what NAME_solve runs: the explicit law's worst path
            out[name].pwa = pwa_cost(cfg, spec, d, r, certificate=cold)
    return {n: out[n] for n in cfg.controllers if n in out}


def _vec(v) -> str:
    return "[" + ", ".join(f"{a:.6g}" for a in np.ravel(v)) + "]"


def format_certified(bounds: dict[str, CertifiedBound]) -> str:
    """The certified bounds as ``mpcgen check --certify`` prints them."""
    lines = ["QP iterations certified over each region (exact: the solver's own decisions "
             "over a polyhedral partition, mpcgen/partition/regions.py):"]
    for b in bounds.values():
        if b.status == "not covered":
            lines.append(f"  {b.name:<10} not certified: {b.why}")
            continue
        if b.status == "stopped":
            lines.append(f"  {b.name:<10} NOT CERTIFIED: stopped, {b.why} (raise --max-regions or "
                         "--certify-seconds, or shrink the region); no bound is claimed")
            lines.append(f"             region: {b.region}")
            continue
        c = b.cold
        text = (f"  {b.name:<10} cold start: worst {c.worst} iterations over {c.regions} regions "
                f"({c.lps} LPs, {c.seconds:.1f} s), replayed through the C: {b.replay_cold}")
        lines.append(text)
        if b.warm is not None:
            w = b.warm
            lines.append(f"             warm start (any final set of the region, shifted or not): "
                         f"worst {w.worst} iterations over {w.regions} regions ({w.seconds:.1f} s), "
                         f"replayed through the C: {b.replay_warm}")
        top = b.warm if b.warm is not None and b.warm.worst > c.worst else c
        x, wr, ud = top.witness
        lines.append(f"             witness: x = {_vec(x)}, w = {_vec(wr)}, ud = {_vec(ud)}")
        for i, (px, pw, pu) in enumerate(top.before or ()):
            lines.append(f"             (warm: after NAME_init, solve first #{i + 1}: x = {_vec(px)}, "
                         f"w = {_vec(pw)}, ud = {_vec(pu)})")
        flag = "" if b.worst <= b.cap else "  (the cap qp_max_iter is reached!)"
        over = "" if b.target_us <= b.budget_us else "  OVER BUDGET"
        lines.append(f"             cap {b.cap}{flag}; the witness's solve ~{b.target_us:.0f} us on "
                     f"target vs budget {b.budget_us:.0f} us{over}")
        lines.append(f"             region: {b.region}")
        if b.pwa is not None:
            lines += format_pwa_cost(b.name, b.pwa)
    return "\n".join(lines)
