"""What decides a campaign's rows: :class:`CampaignSpec` (the config's text, the scenario, the
varied parameters, the seed, ...), its validation (:func:`make_spec`), and what a flight
derives from it alone: its noise seed, its sampled parameters, its plant's config and its
scenario."""

from __future__ import annotations

import hashlib
import math
import re
import tomllib
import zlib
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from firmware_sim.campaign.params import PARAMS, CampaignError, Variation, parse_vary, vary_text
from firmware_sim.harness import POLICIES
from firmware_sim.scenarios import NAMES as SCENARIOS, flight_scenario as _flight_scenario
from mpcgen.config.limits import MAX_SIM_DURATION
from mpcgen.config.loader import parse, read_config_bytes
from mpcgen.config.readers import ConfigError
from mpcgen.config.types import Config

METRIC_COLUMNS = ("status", "rmse_x", "rmse_y", "rmse_z", "rmse_xyz", "max_dev_m",
                  "sat_time_s", "crash_t", "deadline_misses", "wall_s")
TIMING_COLUMNS = ("deadline_misses", "wall_s")  # host timing: not reproducible

_CONFIGS: dict[str, Config] = {}


def _config(text: str, name: str) -> Config:
    key = hashlib.sha256(text.encode()).hexdigest() + name
    cfg = _CONFIGS.get(key)
    if cfg is None:
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as e:
            raise ConfigError(name, str(e), "valid TOML") from None
        except RecursionError:
            raise ConfigError(name, "nesting too deep to read", "valid TOML of a config") from None
        cfg = _CONFIGS[key] = parse(data, name=name, raw=text.encode())
    return cfg


@dataclass(frozen=True)
class CampaignSpec:
    """Everything that decides the flights' rows (and is sent to the workers).

    The config travels as its TOML text, so a remote worker needs no copy of the file.
    """

    config_text: str
    config_name: str = "config"
    config_arg: str = "config.toml"  # the path as given, for replay commands
    scenario: str = "helix"
    vary: tuple[Variation, ...] = ()
    seed: int = 0
    duration: float | None = None
    law: str = "c"
    stack: str = "c"  # the MPC cascade: the generated flight C, or the Python stack around law
    deadline_policy: str = "count"
    diverge_m: float = 1.0
    # the config's C module as built by the parent process, for workers on this host (not
    # part of the identity: it decides where the laws are loaded from, not what they compute)
    c_module: str | None = None

    @property
    def sha256(self) -> str:
        return hashlib.sha256(self.config_text.encode()).hexdigest()

    def config(self) -> Config:
        return _config(self.config_text, self.config_name)

    def identity(self) -> dict:
        """The settings a resumed campaign must share (``campaign.json``)."""
        return {"config_sha256": self.sha256, "config_name": self.config_name,
                "scenario": self.scenario, "vary": vary_text(self.vary), "seed": self.seed,
                "duration": self.duration, "law": self.law, "stack": self.stack,
                "deadline_policy": self.deadline_policy, "diverge_m": self.diverge_m}

    @property
    def columns(self) -> list[str]:
        return ["flight", "controller", "seed", *(v.name for v in self.vary), *METRIC_COLUMNS]


def make_spec(config: str | Path, *, scenario: str = "helix", vary=None, seed: int | None = None,
              duration: float | None = None, law: str = "c", deadline_policy: str = "count",
              diverge_m: float = 1.0, stack: str = "c") -> CampaignSpec:
    """A validated :class:`CampaignSpec` for the config file ``config``."""
    p = Path(config)
    try:
        text = read_config_bytes(p).decode("utf-8")  # bytes as load() hashes them
    except UnicodeDecodeError as e:
        raise ConfigError(str(p), str(e), "valid TOML") from None
    name = re.sub(r"\W", "_", p.stem) or "config"
    cfg = _config(text, name)
    if cfg.vehicle is None:
        raise CampaignError("vehicle: the simulation needs a [vehicle] table")
    if scenario not in SCENARIOS:
        raise CampaignError(f"--scenario: {scenario!r}, expected one of {SCENARIOS}")
    if law not in ("c", "python"):
        raise CampaignError(f'--law: {law!r}, expected "c" or "python"')
    if stack not in ("c", "python"):
        raise CampaignError(f'--stack: {stack!r}, expected "c" or "python"')
    if deadline_policy not in POLICIES:
        raise CampaignError(f"--deadline-policy: {deadline_policy!r}, expected one of {POLICIES}")
    shortest = 4 * max(s.Ts for s in cfg.controllers.values())  # 4 samples of the slowest loop
    if duration is not None and not shortest <= duration <= MAX_SIM_DURATION:
        raise CampaignError(f"--duration: {duration}, expected a time in [{shortest:g}, "
                            f"{MAX_SIM_DURATION:g}] s (at least 4 samples of the slowest loop)")
    if seed is not None and seed < 0:
        raise CampaignError(f"--seed: {seed}, expected an integer seed >= 0")
    if not diverge_m > 0:
        raise CampaignError(f"--diverge-m: {diverge_m}, expected a distance > 0 m")
    if not (isinstance(vary, tuple) and all(isinstance(v, Variation) for v in vary)):
        vary = parse_vary(vary)
    for v in vary:
        p_ = v.param
        nom = p_.nominal(cfg, scenario)
        if v.relative and nom == 0:
            raise CampaignError(f"--vary: {v.name} is 0 nominally here: give a range A..B")
        for end in (v.value(nom, 0.0), v.value(nom, 1.0)):
            low_ok = end > p_.minimum if p_.strict else end >= p_.minimum
            if not (low_ok and end <= p_.maximum and math.isfinite(end)):
                rel = ">" if p_.strict else ">="
                raise CampaignError(f"--vary: {v.text()}: {v.name} would be {end:g} {p_.unit}, "
                                    f"expected {rel} {p_.minimum:g}"
                                    + (f" and <= {p_.maximum:g}" if p_.maximum < math.inf else ""))
    return CampaignSpec(
        config_text=text, config_name=name, config_arg=str(config), scenario=scenario,
        vary=tuple(vary), seed=int(cfg.sim.seed if seed is None else seed),
        duration=None if duration is None else float(duration), law=law, stack=stack,
        deadline_policy=deadline_policy, diverge_m=float(diverge_m))


def flight_seed(seed: int, index: int) -> int:
    """The noise seed of flight ``index`` (shared by all controllers of that flight)."""
    return int(np.random.SeedSequence([seed, index]).generate_state(1, np.uint32)[0])


def sample(spec: CampaignSpec, index: int, cfg: Config | None = None) -> dict[str, float]:
    """The sampled parameters of flight ``index`` (depends on (seed, index, name) only)."""
    cfg = spec.config() if cfg is None else cfg
    out = {}
    for v in spec.vary:
        ss = np.random.SeedSequence([spec.seed, index, zlib.crc32(v.name.encode())])
        u = float(np.random.default_rng(ss).random())
        out[v.name] = v.value(v.param.nominal(cfg, spec.scenario), u)
    return out


def plant_config(spec: CampaignSpec, cfg: Config, params: dict[str, float]) -> Config:
    """The config the plant (and world) of a flight is built from; the controller keeps
    ``cfg``. The deadline policy (a harness setting) is the campaign's."""
    pcfg = replace(cfg, sim=replace(cfg.sim, deadline_policy=spec.deadline_policy))
    for name, value in params.items():
        pcfg = PARAMS[name].apply(pcfg, value)
    return pcfg


def flight_scenario(spec: CampaignSpec, cfg: Config, params: dict[str, float]):
    """The scenario of a flight with ``params``: any wind > 0 turns the gust on."""
    return _flight_scenario(spec.scenario, cfg.sim, spec.duration, wind=params.get("wind", 0.0) > 0)
