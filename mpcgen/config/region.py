"""The ``[controllers.NAME.region]`` table: the operating region of one controller's QP, the
ranges of its state, reference, desired input and previous input over which ``mpcgen check``
bounds the solver's iterations (sampled) and ``mpcgen check --certify`` certifies them.

Each key is a list with one entry per component: ``[lo, hi]`` (a range) or a number (held
fixed). Absent keys take the default of :func:`default_region`::

    [controllers.altitude.region]
    state = [[0.0, 3.0], [-2.0, 2.0], [-1.5, 1.5]]   # z, zdot, d_U1 (the observer's load)
    reference = [[0.0, 3.0]]          # z: the reference's value at the first step
    reference_profile = "ramp"        # w_i = w + i Ts v over the horizon (default of the flown loops)
    reference_rate = [[-2.0, 2.0]]    # v, per output, in units per second ("ramp" only)
    desired = [14.75424]              # u^d (default: u_ref)
    previous_input = [[0.0, 34.0]]    # u(k-1), read by controllers with rate terms or rows
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from mpcgen.config.readers import ConfigError, check_keys, finite_number

REGION_KEYS = {"state", "reference", "reference_profile", "reference_rate", "desired", "previous_input"}
PROFILES = ("constant", "ramp", "any")

# Flight envelopes (low, high) per state and per output reference of the named models, and
# the reference the flight stack feeds each loop over its horizon: the altitude and x-y loops
# read the trajectory's preview (a ramp: its value and rate over the 1 s horizon, the rate
# within the velocity envelope), the attitude loop the x-y loop's current command, held.
NAMED_REGIONS = {
    "quadrotor.altitude": {"x": [(0.0, 3.0), (-2.0, 2.0)], "w": [(0.0, 3.0)],
                           "profile": "ramp", "rate": [(-2.0, 2.0)]},
    "quadrotor.xy": {"x": [(-2.0, 2.0), (-2.0, 2.0), (-2.0, 2.0), (-2.0, 2.0)],
                     "w": [(-2.0, 2.0), (-2.0, 2.0)], "profile": "ramp",
                     "rate": [(-2.0, 2.0), (-2.0, 2.0)]},
    "quadrotor.attitude": {"x": [(-0.785, 0.785), (-3.0, 3.0)] * 2 + [(-np.pi, np.pi), (-3.0, 3.0)],
                           "w": [(-0.785, 0.785), (-0.785, 0.785), (-np.pi, np.pi)],
                           "profile": "constant"},
}
NAMED_REGIONS["quadrotor.attitude_lag"] = {  # the delivered torques within the stock limits
    "x": NAMED_REGIONS["quadrotor.attitude"]["x"] + [(-1.09, 1.09), (-0.90, 0.90), (-0.098, 0.098)],
    "w": NAMED_REGIONS["quadrotor.attitude"]["w"], "profile": "constant"}


@dataclass(frozen=True)
class RegionSpec:
    """Lower and upper corners of the region (``lo == hi``: a fixed component).

    ``reference_profile`` "constant": one set point ``w`` in ``[w_lo, w_hi]`` held over the
    horizon (``ny`` parameters); "ramp": ``w_i = w + i Ts v`` at step ``i = 0 .. N-1`` of the
    horizon, ``v`` in ``[v_lo, v_hi]`` (``2 ny`` parameters); "any": the reference of each step
    ranges over ``[w_lo, w_hi]`` on its own (``N ny`` parameters). ``given``: the keys the
    config set (the others are the defaults)."""

    x_lo: np.ndarray
    x_hi: np.ndarray
    w_lo: np.ndarray
    w_hi: np.ndarray
    ud_lo: np.ndarray
    ud_hi: np.ndarray
    up_lo: np.ndarray
    up_hi: np.ndarray
    reference_profile: str = "constant"
    given: tuple[str, ...] = ()
    v_lo: np.ndarray | None = None  # "ramp": the reference's rate per output, units per second
    v_hi: np.ndarray | None = None


def _ranges(key: str, v: Any, n: int) -> tuple[np.ndarray, np.ndarray]:
    if not isinstance(v, list) or len(v) != n:
        raise ConfigError(key, v, f"a list of {n} entries, each [lo, hi] or a number")
    lo, hi = np.zeros(n), np.zeros(n)
    for i, e in enumerate(v):
        k = f"{key}[{i}]"
        if isinstance(e, list):
            if len(e) != 2:
                raise ConfigError(k, e, "[lo, hi] or a number")
            lo[i], hi[i] = finite_number(f"{k}[0]", e[0]), finite_number(f"{k}[1]", e[1])
            if lo[i] > hi[i]:
                raise ConfigError(k, e, "lo <= hi")
        else:
            lo[i] = hi[i] = finite_number(k, e)
    return lo, hi


def region_table(key: str, t: Any, nx: int, nu: int, ny: int) -> dict:
    """The keys of a ``[controllers.NAME.region]`` table, read and checked (sizes: ``nx``
    with the observer's disturbance states), for :func:`default_region` to complete."""
    check_keys(key, t, REGION_KEYS)
    out: dict[str, Any] = {}
    for k, n in (("state", nx), ("reference", ny), ("reference_rate", ny), ("desired", nu),
                 ("previous_input", nu)):
        if k in t:
            out[k] = _ranges(f"{key}.{k}", t[k], n)
    if "reference_profile" in t:
        if t["reference_profile"] not in PROFILES:
            raise ConfigError(f"{key}.reference_profile", t["reference_profile"],
                              '"constant", "ramp" or "any"')
        out["reference_profile"] = t["reference_profile"]
    if "reference_rate" in t and out.get("reference_profile", "ramp") != "ramp":
        raise ConfigError(f"{key}.reference_rate", t["reference_rate"],
                          'absent unless reference_profile = "ramp"')
    return out


def default_region(spec, given: dict | None = None) -> RegionSpec:
    """The region of ``spec``: the keys ``given`` (from :func:`region_table`), the others
    by default:

    - state and reference: for the named quadrotor models their flight envelopes
      (:data:`NAMED_REGIONS`), for matrix models every state and reference in [-1, 1];
      disturbance estimates of an observer: a tenth of each input's range either way (input
      disturbances), [-1, 1] (output disturbances);
    - reference profile: what the flight stack feeds the loop (:data:`NAMED_REGIONS`: a ramp
      for the altitude and x-y loops, their rate in [-2, 2] m/s; one held set point for the
      attitude loop), for matrix models "constant"; a "ramp" without ``reference_rate``: the
      rate in [-1, 1] units per second;
    - desired input: ``u_ref``; previous input: ``u_ref``.
    """
    given = dict(given or {})
    named = NAMED_REGIONS.get(spec.model) if isinstance(spec.model, str) else None
    if named is not None:
        xl, xh = (np.array(a, float) for a in zip(*named["x"]))
        wl, wh = (np.array(a, float) for a in zip(*named["w"]))
        profile = named["profile"]
    else:
        xl, xh = -np.ones(spec.nx_model), np.ones(spec.nx_model)
        wl, wh = -np.ones(spec.ny), np.ones(spec.ny)
        profile = "constant"
    profile = given.get("reference_profile", profile)
    if named is not None and "rate" in named:
        vl, vh = (np.array(a, float) for a in zip(*named["rate"]))
    else:
        vl, vh = -np.ones(spec.ny), np.ones(spec.ny)
    vl, vh = given.get("reference_rate", (vl, vh))
    if profile != "ramp":
        vl = vh = None
    if spec.nd:
        span = 0.1 * (spec.u_max - spec.u_min) if spec.observer.disturbance == "input" else np.ones(spec.nd)
        xl, xh = np.concatenate([xl, -span]), np.concatenate([xh, span])
    ur = np.asarray(spec.u_ref, float)
    xl, xh = given.get("state", (xl, xh))
    wl, wh = given.get("reference", (wl, wh))
    dl, dh = given.get("desired", (ur, ur))
    pl, ph = given.get("previous_input", (ur, ur))
    return RegionSpec(x_lo=xl, x_hi=xh, w_lo=wl, w_hi=wh, ud_lo=dl, ud_hi=dh, up_lo=pl, up_hi=ph,
                      reference_profile=profile, given=tuple(sorted(given)), v_lo=vl, v_hi=vh)


def region_of_spec(spec) -> RegionSpec:
    """The region ``mpcgen check`` uses for ``spec``: its table completed by the defaults."""
    return default_region(spec, getattr(spec, "region", None))


def describe(spec, r: RegionSpec) -> str:
    """The region in one line, with the state and output labels."""
    lab = spec.labels

    def rng(names, lo, hi):
        return ", ".join(f"{n} {a:g}" if a == b else f"{n} in [{a:g}, {b:g}]"
                         for n, a, b in zip(names, lo, hi))

    out = rng(lab["states"], r.x_lo, r.x_hi)
    out += "; references " + rng(lab["outputs"], r.w_lo, r.w_hi)
    if r.reference_profile == "ramp":
        out += " at the first step, rising at " + rng([f"d{o}/dt" for o in lab["outputs"]],
                                                      r.v_lo, r.v_hi) + " per second (a ramp)"
    else:
        out += " (one set point)" if r.reference_profile == "constant" else " (each step)"
    out += "; u^d " + rng(lab["inputs"], r.ud_lo, r.ud_hi)
    if spec.general:
        out += "; u(k-1) " + rng(lab["inputs"], r.up_lo, r.up_hi)
    src = "config" if r.given else "default"
    return out + f" [{src}]"


def sample(spec, r: RegionSpec, rng: np.random.Generator, n: int):
    """``n`` instances drawn uniformly from the region: arrays x (n, nx), w (n, N ny),
    ud (n, nu), u_prev (n, nu)."""
    X = rng.uniform(r.x_lo, r.x_hi, size=(n, spec.nx))
    if r.reference_profile == "constant":
        W = np.tile(rng.uniform(r.w_lo, r.w_hi, size=(n, spec.ny)), spec.N)
    elif r.reference_profile == "ramp":
        w0 = rng.uniform(r.w_lo, r.w_hi, size=(n, spec.ny))
        v = rng.uniform(r.v_lo, r.v_hi, size=(n, spec.ny))
        W = np.hstack([w0 + i * spec.Ts * v for i in range(spec.N)])
    else:
        W = rng.uniform(np.tile(r.w_lo, spec.N), np.tile(r.w_hi, spec.N), size=(n, spec.N * spec.ny))
    UD = rng.uniform(r.ud_lo, r.ud_hi, size=(n, spec.nu))
    UP = rng.uniform(r.up_lo, r.up_hi, size=(n, spec.nu))
    return X, W, UD, UP


def parameter_map(spec, r: RegionSpec) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The region as an affine image of a box: ``[x; w; ud; u_prev] = P th + p0`` with ``th``
    in ``[lo, hi]`` (the free components only; fixed ones are in ``p0``). Returns P, p0, lo,
    hi."""
    nx, ny, nu, N = spec.nx, spec.ny, spec.nu, spec.N
    n_p = nx + N * ny + 2 * nu
    cols, p0, lo, hi = [], np.zeros(n_p), [], []

    def add(rows, a, b, weights=None):
        wts = np.ones(len(rows)) if weights is None else np.asarray(weights, float)
        if a == b:
            p0[rows] += a * wts
        else:
            c = np.zeros(n_p)
            c[rows] = wts
            cols.append(c)
            lo.append(a)
            hi.append(b)

    for i in range(nx):
        add([i], r.x_lo[i], r.x_hi[i])
    for j in range(ny):
        if r.reference_profile in ("constant", "ramp"):
            add([nx + m * ny + j for m in range(N)], r.w_lo[j], r.w_hi[j])
        if r.reference_profile == "ramp":
            add([nx + m * ny + j for m in range(N)], r.v_lo[j], r.v_hi[j],
                [m * spec.Ts for m in range(N)])
    if r.reference_profile == "any":
        for m in range(N):
            for j in range(ny):
                add([nx + m * ny + j], r.w_lo[j], r.w_hi[j])
    for a in range(nu):
        add([nx + N * ny + a], r.ud_lo[a], r.ud_hi[a])
    for a in range(nu):
        add([nx + N * ny + nu + a], r.up_lo[a], r.up_hi[a])
    P = np.array(cols).T if cols else np.zeros((n_p, 0))
    return P, p0, np.array(lo), np.array(hi)
