"""Closed-loop instance sequences ``(x, w̃, u^d)`` of each controller, in solve order.

Instances come from a closed-loop simulation of the controller's discrete linear model
(``x⁺ = A x + B (u + d) + c``) driven by the compiled C QP law, with piecewise-constant and
sinusoidal references previewed over the horizon and small input disturbances ``d``; the
reference amplitude is calibrated (bisection, same random draws) so that a chosen fraction
of the instances (by default about 40 %) have a bound active at the optimum. Beside that
closed loop (``kind="closed_loop"``) there are set-point steps (``"setpoint"``: the same
loop with step references only) and random initial states (``"random_initial"``: episodes
of N samples from states drawn uniformly over a box, regulated to the origin; the default
box is the one the closed loop's states span, :func:`visited_region`). The generator is
seeded and deterministic. A recorded sequence (a SIL flight) can be given instead: any
``.npz`` with, per controller NAME, arrays ``NAME.x`` (n, nx), ``NAME.w`` (n, N·ny) and
``NAME.ud`` (n, nu) in the order the solves happened (see :func:`save_sequences`).
"""

from __future__ import annotations

import hashlib
import json
import os
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mpcgen.config.types import Config
from mpcgen.laws import LawData, all_law_data
from mpcgen.runtime import CController, compile_config

GENERATOR_VERSION = 2
TARGET_ACTIVE = 0.4


@dataclass
class Sequence:
    """The instances of one controller, in solve order: ``x`` (n, nx), ``w`` (n, N·ny),
    ``ud`` (n, nu)."""

    x: np.ndarray
    w: np.ndarray
    ud: np.ndarray
    source: str = "generated"
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        self.x = np.atleast_2d(np.asarray(self.x, dtype=float))
        self.w = np.atleast_2d(np.asarray(self.w, dtype=float))
        self.ud = np.atleast_2d(np.asarray(self.ud, dtype=float))
        if not (len(self.x) == len(self.w) == len(self.ud)):
            raise ValueError("x, w and ud must have one row per instance")

    @property
    def n(self) -> int:
        """Number of instances."""
        return len(self.x)

    def params(self) -> np.ndarray:
        """(n, n_param): p = [x; w̃; u^d] per instance, as the generated C reads it."""
        return np.hstack([self.x, self.w, self.ud])

    def head(self, n: int) -> Sequence:
        """The first ``n`` instances."""
        return Sequence(self.x[:n], self.w[:n], self.ud[:n], self.source, dict(self.meta))


def save_sequences(path: Path, seqs: dict[str, Sequence], meta: dict | None = None) -> Path:
    """Write sequences to an ``.npz``: ``NAME.x``, ``NAME.w``, ``NAME.ud`` per controller
    and a JSON ``__meta__`` string. This is also the format of a recorded (SIL) sequence."""
    arrays = {}
    info = {"sources": {}, "meta": meta or {}, "controllers": {}}
    for name, s in seqs.items():
        arrays[f"{name}.x"], arrays[f"{name}.w"], arrays[f"{name}.ud"] = s.x, s.w, s.ud
        info["sources"][name] = s.source
        info["controllers"][name] = s.meta
    arrays["__meta__"] = np.array(json.dumps(info, sort_keys=True))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez(tmp, **arrays)
    os.replace(tmp, path)
    return path


def load_sequences(path: Path) -> dict[str, Sequence]:
    """Read an ``.npz`` written by :func:`save_sequences` (or a recording in that format)."""
    with np.load(path, allow_pickle=False) as z:
        info = json.loads(str(z["__meta__"])) if "__meta__" in z.files else {}
        names = sorted({k.rsplit(".", 1)[0] for k in z.files if k.endswith(".x")})
        out = {}
        for n in names:
            out[n] = Sequence(
                z[f"{n}.x"], z[f"{n}.w"], z[f"{n}.ud"],
                source=info.get("sources", {}).get(n, f"recorded ({Path(path).name})"),
                meta=info.get("controllers", {}).get(n, {}),
            )
    return out


def _reference_signal(rng: np.random.Generator, steps: int, ny: int, Ts: float,
                      steps_only: bool = False) -> np.ndarray:
    """(steps, ny) unit-amplitude references: segments of 1-5 s, each output either a step
    to a random level in [-1, 1] or a sinusoid (period 1.5-8 s, amplitude 0.2-1) about half
    such a level (``steps_only``: always the step, the set-point distribution). Durations
    are in seconds, so every controller sees the same manoeuvres."""
    r = np.zeros((steps, ny))
    t = 0
    while t < steps:
        length = max(4, int(round(rng.uniform(1.0, 5.0) / Ts)))
        k = np.arange(min(length, steps - t))
        for j in range(ny):
            level = rng.uniform(-1.0, 1.0)
            if steps_only or rng.random() < 0.5:
                r[t : t + k.size, j] = level
            else:
                amp, period = rng.uniform(0.2, 1.0), rng.uniform(1.5, 8.0) / Ts
                phase = rng.uniform(0, 2 * np.pi)
                r[t : t + k.size, j] = 0.5 * level + amp * np.sin(2 * np.pi * k / period + phase)
        t += length
    return r


def closed_loop(data: LawData, qp_law, n: int, seed: int, scale: float,
                disturbance: float = 0.02, kind: str = "closed_loop",
                region: np.ndarray | None = None) -> tuple[Sequence, np.ndarray]:
    """Fly ``n`` samples of the controller's discrete linear model with ``qp_law``.

    ``qp_law`` is a :class:`mpcgen.runtime.CController` (its ``init`` and ``qp`` are used).
    References are :func:`_reference_signal` times ``scale`` (previewed over the horizon);
    the input disturbance is white, ``disturbance`` × (u_max - u_min) standard deviation.
    ``kind`` (:data:`KINDS`): ``"closed_loop"`` steps and sinusoids, ``"setpoint"`` steps
    only, ``"random_initial"`` episodes of N samples, each from a state drawn uniformly in
    the box ``scale`` × ``region`` (half-widths per state) and regulated to the origin.
    Returns the sequence and the status of each solve."""
    s, m = data.spec, data.model
    rng = np.random.default_rng([seed, zlib.crc32(s.name.encode())])
    if kind == "random_initial":
        return _episodes(data, qp_law, n, rng, scale * np.asarray(region, float))
    r = scale * _reference_signal(rng, n + s.N + 1, s.ny, s.Ts, steps_only=kind == "setpoint")
    d = rng.standard_normal((n, s.nu)) * disturbance * (s.u_max - s.u_min)
    xs, ws, uds = np.zeros((n, s.nx)), np.zeros((n, s.N * s.ny)), np.tile(s.u_ref, (n, 1))
    status = np.zeros(n, dtype=int)
    x = np.zeros(s.nx)
    qp_law.init()
    for k in range(n):
        w = r[k + 1 : k + 1 + s.N].ravel()
        u, st = qp_law.qp(x, w, s.u_ref)
        xs[k], ws[k], status[k] = x, w, st
        x = m.A @ x + m.B @ (u + d[k]) + m.c
    return Sequence(xs, ws, uds, "generated"), status


def _episodes(data: LawData, qp_law, n: int, rng: np.random.Generator,
              half: np.ndarray) -> tuple[Sequence, np.ndarray]:
    """The ``random_initial`` distribution: closed-loop episodes of N samples (the
    controller's horizon), each from ``x0 ~ U(-half, half)`` with the origin as reference and
    ``u^d`` the desired input; the solver's warm start runs on across episodes."""
    s, m = data.spec, data.model
    xs, ws = np.zeros((n, s.nx)), np.zeros((n, s.N * s.ny))
    uds, status = np.tile(s.u_ref, (n, 1)), np.zeros(n, dtype=int)
    qp_law.init()
    x = np.zeros(s.nx)
    for k in range(n):
        if k % s.N == 0:
            x = rng.uniform(-1.0, 1.0, s.nx) * half
        u, st = qp_law.qp(x, ws[k], s.u_ref)
        xs[k], status[k] = x, st
        x = m.A @ x + m.B @ u + m.c
    return Sequence(xs, ws, uds, "generated"), status


# The instance distributions (``kind`` of :func:`generate_sequence`)
KINDS = ("closed_loop", "setpoint", "random_initial")


def generate_sequence(data: LawData, qp_law, n: int = 1000, seed: int = 0,
                      target: float | None = TARGET_ACTIVE, kind: str = "closed_loop",
                      region: np.ndarray | None = None) -> Sequence:
    """A sequence of distribution ``kind`` whose fraction of instances with an active bound
    is close to ``target``: the scale (of the references, or of the initial-state region)
    is found by bisection on its logarithm; ``target=None`` takes the scale 1 as it is."""
    def frac(log_s):
        seq, st = closed_loop(data, qp_law, n, seed, 10.0**log_s, kind=kind, region=region)
        return seq, float(np.mean(st == 1))

    if target is None:
        seq, f = frac(0.0)
        seq.meta = {"generator": GENERATOR_VERSION, "seed": seed, "kind": kind, "scale": 1.0,
                    "active_fraction_c": f, "target": None, "n": n}
        return seq

    lo, hi = -4.0, 4.0
    best = None
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        seq, f = frac(mid)
        if best is None or abs(f - target) < abs(best[1] - target):
            best = (seq, f, mid)
        if abs(f - target) <= 0.01:
            break
        lo, hi = (mid, hi) if f < target else (lo, mid)
    seq, f, log_s = best
    seq.meta = {"generator": GENERATOR_VERSION, "seed": seed, "reference_scale": 10.0**log_s,
                "active_fraction_c": f, "target": target, "n": n}
    if kind != "closed_loop":
        seq.meta["kind"] = kind
    return seq


def visited_region(seq: Sequence) -> np.ndarray:
    """The default region of the ``random_initial`` distribution: per state, the largest
    magnitude a closed-loop sequence visits (the box the controller's states span there)."""
    return np.abs(seq.x).max(axis=0)


def sequences_for(cfg: Config, n: int = 1000, seed: int = 0, build_dir: Path | None = None,
                  mod=None, target: float | None = TARGET_ACTIVE,
                  kind: str = "closed_loop") -> dict[str, Sequence]:
    """The generated sequences of every controller of ``cfg`` (about ``target`` of the
    instances with a bound active; distribution ``kind``, :data:`KINDS`), cached in
    ``build_dir`` by config hash, count, seed, target, kind and generator version. The
    region of ``"random_initial"`` is :func:`visited_region` of the default closed-loop
    sequence of the same seed (about 40 % active)."""
    build_dir = Path(build_dir) if build_dir else Path("build") / "bench" / cfg.name
    tag = f"{cfg.sha256}/{n}/{seed}/{GENERATOR_VERSION}" + (
        f"/{target!r}" if target != TARGET_ACTIVE else "") + (
        f"/{kind}" if kind != "closed_loop" else "")
    key = hashlib.sha256(tag.encode()).hexdigest()[:16]
    cache = build_dir / f"sequences-{key}.npz"
    if cache.exists():
        seqs = load_sequences(cache)
        if set(seqs) == set(cfg.controllers):
            return seqs
    if mod is None:
        mod = compile_config(cfg, build_dir / "sim")
    datas = all_law_data(cfg)
    regions = {}
    if kind == "random_initial":
        base = sequences_for(cfg, n, seed, build_dir, mod)
        regions = {name: visited_region(base[name]) for name in cfg.controllers}
    seqs = {name: generate_sequence(datas[name], CController(mod, name), n, seed, target,
                                    kind, regions.get(name))
            for name in cfg.controllers}
    save_sequences(cache, seqs, {"config": cfg.name, "config_sha256": cfg.sha256})
    return seqs
