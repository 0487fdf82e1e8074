"""The cascade's part of ``mpcgen check``: stability, margins and time-scale separation.

From the lifted cascade (:mod:`mpcgen.analysis.cascade`), with its observers in the loop when
the controllers have them (:mod:`mpcgen.analysis.observed_cascade`): the spectral radius of
its monodromy matrix, the loop owning the slowest mode, each loop's delay and gain margins and
the latency margin, and what ``--strict`` fails on.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from mpcgen.analysis.cascade import LATENCY_CAP, MAX_MARGIN_WORK, LiftedCascade, loop_time_constant
from mpcgen.analysis.observed_cascade import ObservedCascade, latency_margin
from mpcgen.config.types import Config
from mpcgen.laws import LawData, all_law_data
from mpcgen.models import STATES
from mpcgen.observer import observer_designs


@dataclass
class CascadeReport:
    h: float
    period: float
    rho: float
    stable: bool
    loops: dict = field(default_factory=dict)  # name -> dict(tau, bandwidth, delay margin, gains)
    separation: dict = field(default_factory=dict)  # "outer->inner" -> ratio of time constants
    notes: list = field(default_factory=list)
    dominant: tuple | None = None  # (|eigenvalue|, plant states, loops owning them)
    observers: list = field(default_factory=list)  # controllers with an observer in the loop
    dominant_observers: list = field(default_factory=list)  # observers carrying that mode
    latency_margin: float | None = None  # s, extra unknown latency of every position frame


def _bisect(f, lo, hi, iters=30):
    """Largest x in [lo, hi] with f(x) true, f(lo) true, f monotone."""
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        if f(mid):
            lo = mid
        else:
            hi = mid
    return lo


def analyse(cfg: Config, margins: bool = True, datas: dict[str, LawData] | None = None) -> CascadeReport:
    """Spectral radius, stability, time-scale separation and margins of the cascade (see
    :func:`not_analysable` for the configs it can analyse); with observers, of the output-
    feedback cascade (:mod:`mpcgen.analysis.observed_cascade`)."""
    datas = datas or all_law_data(cfg)
    designs = {}
    if cfg.vehicle is not None and all(isinstance(s.model, str) for s in cfg.controllers.values()):
        designs = observer_designs(cfg)
    if designs:  # output feedback: the observers in the loop
        def make(**kw):
            return ObservedCascade(cfg, datas, designs=designs, **kw)
    else:
        def make(**kw):
            return LiftedCascade(cfg, datas, **kw)
    base = make()
    Mono = base.monodromy()
    lam, vecs = np.linalg.eig(Mono)
    k = int(np.argmax(np.abs(lam)))
    rho = float(np.abs(lam[k]))
    rep = CascadeReport(h=base.h, period=base.n_period * base.h, rho=rho, stable=rho < 1)
    # the slowest (or unstable) mode: which plant states, and so which loops, carry it
    v = np.abs(vecs[:12, k])
    if v.max() > 0:
        big = [i for i in np.argsort(-v) if v[i] >= 0.25 * v.max()][:4]
        owners = [p.name for p in base.parts if set(big) & set(p.states)]
        rep.dominant = (abs(lam[k]), [STATES[i] for i in big], owners)
    if designs:
        rep.observers = list(designs)
        blocks = {n: np.abs(vecs[a:b, k]).max() for n, (a, b) in
                  ((n, op.xd) for n, op in base.obs.items())}
        top = max([v.max(initial=0.0)] + list(blocks.values()))
        rep.dominant_observers = [n for n, b in blocks.items() if b >= 0.25 * top]
    for p in base.parts:
        tau = loop_time_constant(p.data)
        rep.loops[p.name] = {"tau": tau, "bandwidth_hz": (1 / (2 * math.pi * tau)) if tau > 0 else math.inf,
                             "delay": p.delay * base.h}
    for l in cfg.cascade:
        to, ti = rep.loops[l.source]["tau"], rep.loops[l.target]["tau"]
        rep.separation[f"{l.source}->{l.target}"] = to / ti if ti > 0 else math.inf
    trials = sum(p.period for p in base.parts) + 40 * len(base.parts)
    if margins and trials * base.work() > MAX_MARGIN_WORK:
        rep.notes.append(f"margins not computed: about {trials * base.work():.2g} operations, "
                         f"more than {MAX_MARGIN_WORK:g}")
        margins = False
    if not margins:
        return rep

    def stable_with(**kw) -> bool:
        return make(**kw).rho() < 1

    if designs and rep.stable:  # an unknown extra latency of every position frame
        h_o = min(d.h for d in designs.values())
        rep.latency_margin = latency_margin(lambda e: make(extra_latency={"all": e}), h_o,
                                            LATENCY_CAP, base.h)

    for p in base.parts:
        if not rep.stable:
            rep.loops[p.name].update(delay_margin=0.0, gain_low=math.nan, gain_high=math.nan)
            continue
        op = getattr(base, "obs", {}).get(p.name)
        if op is not None and op.mocap:
            # an unknown extra latency of this observer's position frames
            rep.loops[p.name]["delay_margin"] = latency_margin(
                lambda e, n=p.name: make(extra_latency={n: e}), op.d.h, LATENCY_CAP, base.h)
            rep.loops[p.name]["margin_kind"] = "latency"
            d0 = None
        else:  # delay margin on the grid, up to one period of the loop
            d0 = p.delay
        extra = 0
        while d0 is not None and extra + d0 + 1 < p.period:
            trial = {p.name: (d0 + extra + 1) * base.h}
            if not stable_with(delays=trial):
                break
            extra += 1
        if d0 is not None:
            rep.loops[p.name]["delay_margin"] = extra * base.h

        def with_gain(g, name=p.name):
            c = make()
            for q in c.parts:
                if q.name == name:
                    q.gain = g
            return c.rho() < 1

        hi = 1.0
        while hi < 64 and with_gain(hi * 2):
            hi *= 2
        gain_high = _bisect(with_gain, hi, hi * 2, 12) if hi < 64 else math.inf
        lo = 1.0
        while lo > 1 / 64 and with_gain(lo / 2):
            lo /= 2
        gain_low = (1 / _bisect(lambda g: with_gain(1 / g), 1 / lo, 2 / lo, 12)) if lo > 1 / 64 else 0.0
        rep.loops[p.name].update(gain_low=gain_low, gain_high=gain_high)
    return rep


def strict_failures(cfg: Config, rep: CascadeReport) -> list[str]:
    """What ``mpcgen check --strict`` fails on, one sentence each."""
    out = []
    an = cfg.analysis
    if not rep.stable:
        out.append(f"the cascade is unstable (spectral radius {rep.rho:.4f} >= 1)")
        return out
    for name, r in rep.loops.items():
        if "delay_margin" not in r:  # margins not computed (see the report's notes)
            continue
        if r["delay_margin"] < an.min_delay_margin - 1e-12:
            out.append(f"{name}: delay margin {r['delay_margin'] * 1e3:g} ms is below "
                       f"analysis.min_delay_margin = {an.min_delay_margin * 1e3:g} ms")
        g = an.min_gain_margin
        if r["gain_high"] < g or r["gain_low"] > 1 / g:
            out.append(f"{name}: gain range [{r['gain_low']:.3g}, {r['gain_high']:.3g}] does not "
                       f"contain [1/{g:g}, {g:g}] (analysis.min_gain_margin)")
    return out


def format_report(rep: CascadeReport) -> str:
    """The cascade analysis as the text ``mpcgen check`` prints."""
    fb = (f"output feedback (observers: {', '.join(rep.observers)})" if rep.observers
          else "state feedback")
    lines = [
        f"cascade closed loop (linearised plant with motor lag, explicit laws, {fb}, "
        f"grid {rep.h * 1e3:.4g} ms, lifted over {rep.period:g} s):",
        f"  spectral radius {rep.rho:.4f}: {'STABLE' if rep.stable else 'UNSTABLE'}",
    ]
    if rep.dominant:
        mag, states, owners = rep.dominant
        lines.append(f"  slowest mode |lambda| {mag:.4f} per period, in {', '.join(states)}"
                     f" (loops: {', '.join(owners) or 'none'})"
                     + (f"; mostly the estimation error of the {', '.join(rep.dominant_observers)}"
                        " observer" if rep.dominant_observers else ""))
    if rep.latency_margin is not None:
        lines.append(f"  extra unknown latency of every motion-capture frame tolerated: "
                     f"{rep.latency_margin * 1e3:.3g} ms")
    for name, r in rep.loops.items():
        s = f"  {name:<10} closed-loop time constant {r['tau']:.3g} s"
        if "delay_margin" in r:
            gh = "inf" if math.isinf(r["gain_high"]) else f"{r['gain_high']:.3g}"
            gl = "<1/64" if r["gain_low"] == 0 else f"{r['gain_low']:.3g}"
            if r.get("margin_kind") == "latency":
                s += f", extra position latency margin {r['delay_margin'] * 1e3:.3g} ms,"
            else:
                s += f", delay {r['delay'] * 1e3:.3g} ms + margin {r['delay_margin'] * 1e3:.3g} ms,"
            s += f" gain range [{gl}, {gh}]"
        lines.append(s)
    for k, v in rep.separation.items():
        lines.append(f"  time-scale separation {k}: {v:.3g}x")
    lines += [f"  note: {n}" for n in rep.notes]
    return "\n".join(lines)
