"""Read ``config.toml`` into a typed, validated specification (:mod:`mpcgen.config.types`).

This is the first stage of the pipeline (config -> model -> discretise -> condense -> law ->
codegen -> build). Every invalid input raises :class:`~mpcgen.config.readers.ConfigError`,
which names the key path, the value seen and what was expected, so the command line can
print one line and exit 2.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import re
import tomllib
from pathlib import Path
from typing import Any

from mpcgen import user_code
from mpcgen.config import limits
from mpcgen.config.controller import controller_spec
from mpcgen.config.readers import ConfigError, check_keys, dataclass_table, integer
from mpcgen.config.types import (
    C_IDENT,
    SIM_CHOICES,
    TIMINGS,
    Analysis,
    CascadeLink,
    Config,
    ControllerSpec,
    MatrixModel,
    SimSettings,
    Target,
    Vehicle,
)


def _cascade(v: Any, controllers: dict[str, ControllerSpec]) -> tuple[CascadeLink, ...]:
    if not isinstance(v, list):
        raise ConfigError("cascade", v, "an array of tables [[cascade]]")
    links = []
    for i, t in enumerate(v):
        key = f"cascade[{i}]"
        check_keys(key, t, {"from", "to", "into"}, {"from", "to", "into"})
        src, dst = t["from"], t["to"]
        for k, c in (("from", src), ("to", dst)):
            if not isinstance(c, str) or c not in controllers:
                raise ConfigError(f"{key}.{k}", c, f"a controller name, one of {sorted(controllers)}")
        if src == dst:
            raise ConfigError(f"{key}.to", dst, f"a controller other than {src!r} (an outer loop feeds an inner one)")
        into = t["into"]
        nu, ny = controllers[src].nu, controllers[dst].ny
        if not isinstance(into, list) or len(into) != nu:
            raise ConfigError(f"{key}.into", into, f"a list of {nu} output indices of {dst!r}")
        for j, e in enumerate(into):
            integer(f"{key}.into[{j}]", e, 0)
            if e >= ny:
                raise ConfigError(f"{key}.into[{j}]", e, f"an output index of {dst!r} below {ny}")
        if len(set(into)) != len(into):
            raise ConfigError(f"{key}.into", into, "distinct output indices")
        links.append(CascadeLink(src, dst, tuple(into)))
    return tuple(links)


def parse(data: dict, name: str = "config", path: Path | None = None, raw: bytes = b"",
          base: Path | None = None, allow_code: bool | None = None) -> Config:
    """Validate an already-parsed TOML document.

    Files a model names (``casadi = "PATH"``, ``python = "module:function"``) are found
    relative to ``base``, by default the folder of ``path``, else the working directory.
    Their code runs only with an opt-in (:mod:`mpcgen.user_code`): ``allow_code`` (None: the
    environment's ``MPCGEN_ALLOW_CODE=1``, what ``--allow-code`` sets) or the document's
    ``allow_code = true``.
    """
    check_keys("", data, {"name", "vehicle", "controllers", "cascade", "target", "sim", "analysis",
                           "allow_code"}, {"controllers"})
    own = data.get("allow_code", False)
    if not isinstance(own, bool):
        raise ConfigError("allow_code", own, "true or false (true: the config's models may run code)")
    token = user_code.ALLOWED.set(own or user_code.code_allowed(allow_code))
    try:
        return _parse(data, name, path, raw, base)
    finally:
        user_code.ALLOWED.reset(token)


def _parse(data: dict, name: str, path: Path | None, raw: bytes, base: Path | None) -> Config:
    base = Path(base) if base is not None else (Path(path).parent if path is not None else Path.cwd())
    cname = data.get("name", name)
    if not isinstance(cname, str) or not C_IDENT.fullmatch(cname):
        raise ConfigError("name", cname, "a name made of letters, digits and _ (a C identifier)")
    vehicle = dataclass_table("vehicle", data["vehicle"], Vehicle) if "vehicle" in data else None
    if vehicle is not None:
        limits.check_vehicle(vehicle)
    ctl = data["controllers"]
    if not isinstance(ctl, dict) or not ctl:
        raise ConfigError("controllers", ctl, "at least one [controllers.NAME] table")
    if len(ctl) > limits.MAX_CONTROLLERS:
        raise ConfigError("controllers", f"{len(ctl)} controllers", f"at most {limits.MAX_CONTROLLERS}")
    controllers = {n: controller_spec(n, t, vehicle is not None, base) for n, t in ctl.items()}
    total = sum(c.N * c.nu for c in controllers.values())
    if total > limits.MAX_TOTAL_QP_SIZE:
        raise ConfigError("controllers", f"{total} QP variables in all",
                          f"at most {limits.MAX_TOTAL_QP_SIZE} (sum of N * nu over the controllers)")
    prefixes = {}
    for n in controllers:  # C macros are upper-cased: names must stay distinct
        if n.upper() in prefixes:
            raise ConfigError(f"controllers.{n}", n,
                              f"a name distinct from {prefixes[n.upper()]!r} when upper-cased")
        prefixes[n.upper()] = n
    limits.check_names(cname, list(controllers))
    cascade = _cascade(data.get("cascade", []), controllers)
    target = dataclass_table("target", data.get("target", {}), Target)
    for k in target.budget_us:
        if k not in controllers:
            raise ConfigError(f"target.budget_us.{k}", k, f"a controller name, one of {sorted(controllers)}")
    if target.scale <= 0:
        raise ConfigError("target.scale", target.scale, "a number > 0")
    if target.timing not in TIMINGS:
        raise ConfigError("target.timing", target.timing, f"one of {list(TIMINGS)}")
    if not 0 < target.default_budget_fraction <= 1:
        raise ConfigError("target.default_budget_fraction", target.default_budget_fraction,
                          "a fraction of the sample period in (0, 1]")
    for key in ("clock_mhz", "ipc"):
        v = getattr(target, key)
        if not (math.isfinite(v) and 0 < v <= 1e5):
            raise ConfigError(f"target.{key}", v, "a number > 0 (MHz; instructions per cycle)")
    for key in ("solve_base_us", "iteration_us"):
        v = getattr(target, key)
        if not (math.isfinite(v) and 0 <= v <= 1e6):
            raise ConfigError(f"target.{key}", v, "a number of microseconds in [0, 1e6]")
    sim_t = data.get("sim", {})
    scen = sim_t.get("scenario", []) if isinstance(sim_t, dict) else []
    if not isinstance(scen, list) or not all(isinstance(e, dict) for e in scen):
        raise ConfigError("sim.scenario", scen, "an array of tables [[sim.scenario]]")
    if isinstance(sim_t, dict):
        sim_t = {k: v for k, v in sim_t.items() if k != "scenario"}
    sim = dataclass_table("sim", sim_t, SimSettings)
    sim = dataclasses.replace(sim, scenario=tuple(scen))
    for fname, choices in SIM_CHOICES.items():
        v = getattr(sim, fname)
        if v not in choices:
            raise ConfigError(f"sim.{fname}", v, " or ".join(f'"{c}"' for c in choices))
    limits.check_sim(sim)
    if vehicle is not None:
        limits.check_vehicle_sim(vehicle, sim)
    analysis = dataclass_table("analysis", data.get("analysis", {}), Analysis)
    for k in analysis.delay:
        if k not in controllers:
            raise ConfigError(f"analysis.delay.{k}", k, f"a controller name, one of {sorted(controllers)}")
    if analysis.resolution <= 0:
        raise ConfigError("analysis.resolution", analysis.resolution, "a step > 0 s")
    if analysis.min_gain_margin < 1:
        raise ConfigError("analysis.min_gain_margin", analysis.min_gain_margin, "a factor >= 1")
    return Config(
        name=cname, path=path, sha256=_digest(raw, controllers), vehicle=vehicle,
        controllers=controllers, cascade=cascade, target=target, sim=sim, analysis=analysis,
    )


def _digest(raw: bytes, controllers: dict[str, ControllerSpec]) -> str:
    """sha256 of the config's bytes and of the CasADi functions its models come from."""
    h = hashlib.sha256(raw)
    for s in controllers.values():
        if isinstance(s.model, MatrixModel) and s.model.function is not None:
            h.update(s.model.function.serialize().encode())
    return h.hexdigest()


MAX_CONFIG_BYTES = 10_000_000  # far beyond any config (the largest accepted is ~1 MB of matrices)


def read_config_bytes(p: Path) -> bytes:
    """The bytes of the config file ``p``: a regular file (a FIFO or a device would block or
    never end) of at most MAX_CONFIG_BYTES."""
    try:
        if p.exists() and not p.is_file():
            what = "Is a directory" if p.is_dir() else "not a regular file"
            raise ConfigError(str(p), what, "a readable TOML file")
        with open(p, "rb") as f:
            raw = f.read(MAX_CONFIG_BYTES + 1)
    except OSError as e:
        raise ConfigError(str(p), e.strerror or str(e), "a readable TOML file") from None
    if len(raw) > MAX_CONFIG_BYTES:
        raise ConfigError(str(p), f"more than {MAX_CONFIG_BYTES} bytes", "a TOML config file")
    return raw


def load(path: str | Path, allow_code: bool | None = None) -> Config:
    """Read and validate a configuration file (``allow_code``: as for :func:`parse`).

    Raises
    ------
    ConfigError
        On an unreadable file, a file that is not TOML, or any invalid value.
    """
    p = Path(path)
    raw = read_config_bytes(p)
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise ConfigError(str(p), str(e), "valid TOML") from None
    except RecursionError:  # arrays or tables nested thousands deep
        raise ConfigError(str(p), "nesting too deep to read", "valid TOML of a config") from None
    return parse(data, name=re.sub(r"\W", "_", p.stem) or "config", path=p, raw=raw,
                 allow_code=allow_code)
