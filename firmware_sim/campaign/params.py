"""The plant and world parameters a campaign varies (``--vary NAME=RANGE,...``) and their
ranges: parsing, the canonical text, and a draw's value (see :mod:`firmware_sim.campaign`)."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, replace
from typing import Callable, Iterable, Sequence

from mpcgen.config.types import Config


class CampaignError(ValueError):
    """Invalid campaign settings (the command line prints it and exits 2)."""


@dataclass(frozen=True)
class Param:
    """A plant or world parameter a campaign can vary."""

    name: str
    unit: str
    doc: str
    nominal: Callable[[Config, str], float]  # (config, scenario name) -> nominal value
    apply: Callable[[Config, float], Config]  # plant config with the value
    minimum: float = 0.0
    strict: bool = True  # value must be > minimum (else >=)
    maximum: float = math.inf


def _veh(cfg: Config, **kw) -> Config:
    return replace(cfg, vehicle=replace(cfg.vehicle, **kw))


def _sim(cfg: Config, **kw) -> Config:
    return replace(cfg, sim=replace(cfg.sim, **kw))


def _scaled(t, f: float) -> tuple:
    return tuple(float(e) * f for e in t)


PARAMS: dict[str, Param] = {p.name: p for p in (
    Param("mass", "kg", "vehicle.mass", lambda c, s: c.vehicle.mass,
          lambda c, v: _veh(c, mass=v)),
    Param("inertia", "x", "vehicle.inertia (all axes)", lambda c, s: 1.0,
          lambda c, v: _veh(c, inertia=_scaled(c.vehicle.inertia, v))),
    Param("wind", "N", "peak gust force (sim.gust_force)",
          lambda c, s: c.sim.gust_force if s == "wind" else 0.0,
          lambda c, v: _sim(c, gust_force=v), strict=False),
    Param("wind_dir", "deg", "gust direction (sim.gust_direction_deg)",
          lambda c, s: c.sim.gust_direction_deg,
          lambda c, v: _sim(c, gust_direction_deg=v), minimum=-math.inf),
    Param("latency", "s", "motion-capture latency (sim.mocap_latency)",
          lambda c, s: c.sim.mocap_latency, lambda c, v: _sim(c, mocap_latency=v), strict=False),
    Param("noise", "x", "sensor noise levels", lambda c, s: 1.0,
          lambda c, v: _sim(c, mocap_noise=c.sim.mocap_noise * v,
                            imu_angle_noise=c.sim.imu_angle_noise * v,
                            imu_rate_noise=c.sim.imu_rate_noise * v), strict=False),
    Param("battery", "soc", "state of charge at take-off (sim.battery_soc0)",
          lambda c, s: c.sim.battery_soc0, lambda c, v: _sim(c, battery_soc0=v), maximum=1.0),
    Param("motor_tau", "s", "rotor time constant (vehicle.motor_tau)",
          lambda c, s: c.vehicle.motor_tau, lambda c, v: _veh(c, motor_tau=v)),
    Param("drag", "x", "translational and rotational drag",
          lambda c, s: 1.0,
          lambda c, v: _veh(c, drag_linear=_scaled(c.vehicle.drag_linear, v),
                            drag_angular=_scaled(c.vehicle.drag_angular, v)), strict=False),
)}

_NUM = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_REL = re.compile(rf"(?:±|\+-|\+/-)\s*({_NUM})\s*%")
_RANGE = re.compile(rf"({_NUM})\s*(%?)\s*([A-Za-z]*)\s*\.\.\s*({_NUM})\s*(%?)\s*([A-Za-z]*)")
_ONE = re.compile(rf"({_NUM})\s*(%?)\s*([A-Za-z]*)")


def num(v: float) -> str:
    """Shortest text that reads back as ``v``."""
    s = repr(float(v))
    return s[:-2] if s.endswith(".0") else s


@dataclass(frozen=True)
class Variation:
    """One varied parameter: uniform in [lo, hi], a factor of the nominal when ``relative``."""

    name: str
    lo: float
    hi: float
    relative: bool

    @property
    def param(self) -> Param:
        return PARAMS[self.name]

    def text(self) -> str:
        """Canonical ``NAME=RANGE`` (parses back to the same variation)."""
        p = self.param
        if self.relative:
            if math.isclose(self.lo + self.hi, 2.0) and self.hi >= 1.0:
                return f"{self.name}=±{num(round((self.hi - 1) * 100, 12))}%"
            a, b = (num(round(x * 100, 12)) for x in (self.lo, self.hi))
            return f"{self.name}={a}%..{b}%"
        unit = "" if p.unit in ("x", "soc") else p.unit
        if self.lo == self.hi:
            return f"{self.name}={num(self.lo)}{unit}"
        return f"{self.name}={num(self.lo)}..{num(self.hi)}{unit}"

    def value(self, nominal: float, u: float) -> float:
        v = self.lo + (self.hi - self.lo) * u
        return nominal * v if self.relative else v


def parse_vary(texts: str | Iterable[str] | None) -> tuple[Variation, ...]:
    """``"mass=±20%,inertia=±30%,wind=0..4N"`` (one string or several) -> variations."""
    if texts is None:
        return ()
    if isinstance(texts, str):
        texts = [texts]
    out: list[Variation] = []
    for text in texts:
        for item in (s.strip() for s in text.split(",")):
            if not item:
                continue
            name, eq, rng = (s.strip() for s in item.partition("="))
            if not eq or not rng:
                raise CampaignError(f"--vary: {item!r}: expected NAME=RANGE, e.g. mass=±20%")
            if name not in PARAMS:
                raise CampaignError(f"--vary: unknown parameter {name!r}, expected one of "
                                    f"{', '.join(PARAMS)}")
            if any(v.name == name for v in out):
                raise CampaignError(f"--vary: {name} is given twice")
            unit = PARAMS[name].unit

            def unit_ok(u: str) -> None:
                if u and u != unit:
                    raise CampaignError(f"--vary: {item!r}: unit {u!r}, expected {unit!r} or none")

            if m := _REL.fullmatch(rng):
                p = float(m.group(1))
                if not 0 <= p:
                    raise CampaignError(f"--vary: {item!r}: a percentage >= 0")
                out.append(Variation(name, 1 - p / 100, 1 + p / 100, True))
            elif m := _RANGE.fullmatch(rng):
                a, pa, ua, b, pb, ub = m.groups()
                if bool(pa) != bool(pb):
                    raise CampaignError(f"--vary: {item!r}: both ends in % or neither")
                unit_ok(ua)
                unit_ok(ub)
                lo, hi = float(a), float(b)
                if hi < lo:
                    raise CampaignError(f"--vary: {item!r}: the range's low end is above its high end")
                out.append(Variation(name, lo / 100 if pa else lo, hi / 100 if pa else hi,
                                     bool(pa)))
            elif m := _ONE.fullmatch(rng):
                a, pa, ua = m.groups()
                unit_ok(ua)
                v = float(a) / 100 if pa else float(a)
                out.append(Variation(name, v, v, bool(pa)))
            else:
                raise CampaignError(f"--vary: {item!r}: expected ±P%, A..B[unit], A%..B% or a value")
    return tuple(out)


def vary_text(vary: Sequence[Variation]) -> str:
    """The canonical ``--vary`` text of ``vary`` (parses back to it)."""
    return ",".join(v.text() for v in vary)
