"""``[controllers.NAME.observer]``: the observer table of a controller, read into an
:class:`~mpcgen.config.ObserverSpec` (detectability is checked with the model, in
:mod:`mpcgen.observer`)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from mpcgen.config.limits import MAX_OBSERVER_RATE, MIN_OBSERVER_RATE
from mpcgen.config.readers import ConfigError, check_keys, finite_number, integer, positive, weight
from mpcgen.config.types import DISTURBANCE_MODELS, ObserverSpec

_OBSERVER_KEYS = {
    "disturbance", "rate", "delay", "derivative_of", "derivative_bias", "process_noise",
    "measurement_noise", "gate", "max_std", "gate_reset", "max_delay", "initial_std",
}


def observer_spec(key: str, t: Any, nx: int, nu: int, ny: int) -> ObserverSpec:
    """The observer table ``t`` at ``key`` of a model with ``nx`` states, ``nu`` inputs and
    ``ny`` outputs."""
    check_keys(key, t, _OBSERVER_KEYS)
    dist = t.get("disturbance", "input")
    if dist not in DISTURBANCE_MODELS:
        raise ConfigError(f"{key}.disturbance", dist, " or ".join(f'"{c}"' for c in DISTURBANCE_MODELS))
    nd = {"input": nu, "output": ny, "none": 0}[dist]
    rate = positive(f"{key}.rate", t["rate"]) if "rate" in t else None
    if rate is not None and not MIN_OBSERVER_RATE <= rate <= MAX_OBSERVER_RATE:
        raise ConfigError(f"{key}.rate", rate, f"an observer rate in [{MIN_OBSERVER_RATE:g}, "
                          f"{MAX_OBSERVER_RATE:g}] Hz")
    delay = None
    if "delay" in t:
        delay = finite_number(f"{key}.delay", t["delay"])
        if not 0 <= delay <= 1.0:
            raise ConfigError(f"{key}.delay", delay, "a delay in [0, 1] s")
    der = t.get("derivative_of", [])
    if not isinstance(der, list):
        raise ConfigError(f"{key}.derivative_of", der, "a list of state indices")
    for i, k in enumerate(der):
        integer(f"{key}.derivative_of[{i}]", k, 0, nx - 1)
    if len(set(der)) != len(der):
        raise ConfigError(f"{key}.derivative_of", der, "distinct state indices")
    bias = t.get("derivative_bias", bool(der))
    if not isinstance(bias, bool):
        raise ConfigError(f"{key}.derivative_bias", bias, "true or false")
    ns = nx + nd + (len(der) if bias else 0)
    nm = ny + len(der)
    Qw = (weight(f"{key}.process_noise", t["process_noise"], ns, definite=False)
          if "process_noise" in t else np.eye(ns))
    Rv = (weight(f"{key}.measurement_noise", t["measurement_noise"], nm, definite=True)
          if "measurement_noise" in t else np.eye(nm))
    gate = finite_number(f"{key}.gate", t.get("gate", 6.0))
    if gate < 0:
        raise ConfigError(f"{key}.gate", gate, "a number of sigmas >= 0 (0: no gate)")
    max_std = t.get("max_std", math.inf)
    if max_std != math.inf:
        max_std = positive(f"{key}.max_std", max_std)
    gate_reset = integer(f"{key}.gate_reset", t.get("gate_reset", 12), 1, 1_000_000)
    max_delay = finite_number(f"{key}.max_delay", t.get("max_delay", 0.25))
    if not 0 <= max_delay <= 1.0:
        raise ConfigError(f"{key}.max_delay", max_delay, "a delay in [0, 1] s")
    init = None
    if "initial_std" in t:
        v = t["initial_std"]
        if not isinstance(v, list) or len(v) != ns:
            raise ConfigError(f"{key}.initial_std", v, f"a list of {ns} standard deviations (one per "
                              "observer state: the model's, the disturbances, the biases)")
        init = np.array([finite_number(f"{key}.initial_std[{i}]", x) for i, x in enumerate(v)])
        if np.any(init < 0):
            raise ConfigError(f"{key}.initial_std", v, "standard deviations >= 0")
    return ObserverSpec(dist, nd, rate, delay, tuple(der), bias, Qw, Rv, gate, max_std, gate_reset,
                        max_delay, init)
