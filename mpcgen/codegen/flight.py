"""Render the flight software of a cascade config: ``NAME_flight.h`` and ``NAME_flight.c``.

The header comes from ``templates/flight.h``; the source is the configuration of
``templates/flight.c`` (``FC_`` macros and ``fc_`` data from :func:`mpcgen.flight_design.flight_design`:
periods, delays, the latency estimator's constants, the feed-forward's ``A``, ``B^+``, ``c``,
the PWM map), the ``#define`` block that gives the template's names the config's
(:mod:`mpcgen.template_names`: ``fl_X`` is ``NAME_flight_X``, ``alt_X`` / ``pos_X`` / ``att_X`` the
controllers'), then the template verbatim (``templates/flight_latency.c``, the latency
estimator, inserted at its marker).
"""

from __future__ import annotations

import math
import string

import numpy as np

from mpcgen.codegen.text import banner, vector
from mpcgen.config.readers import ConfigError
from mpcgen.config.types import Config
from mpcgen.flight_design import LATENCY, POLICIES, ROLES, FlightDesign, flight_design
from mpcgen.precision import Precision
from mpcgen.template_names import TEMPLATES, define_block, macros_defined, template_names

ROLE_PREFIX = (("alt", "alt"), ("pos", "xy"), ("att", "att"))  # template prefix, design field


def has_flight(cfg: Config) -> bool:
    """Whether ``cfg``'s controllers form the quadrotor cascade the flight C flies."""
    return cfg.vehicle is not None and all(cfg.controller_for(m) is not None for m in ROLES) \
        and all(isinstance(s.model, str) for s in cfg.controllers.values())


def _d(v) -> str:
    """A double literal (time and the target's timing stay double in every precision)."""
    return f"{float(v):.17g}"


def _y_sources(spec) -> list[int]:
    """Per measured value of a position observer: the mocap axis (0..2) or 3 + the axis of the
    world acceleration (the derivative of a velocity state)."""
    lab = spec.labels
    out = ["xyz".index(o) for o in lab["outputs"]]
    return out + [3 + "xyz".index(lab["states"][k][0]) for k in spec.observer.derivative_of]


def _config(cfg: Config, d: FlightDesign, prec: Precision) -> list[str]:
    lit, real = prec.literal, "mpcgen_real"
    f = "f" if prec.name == "float" else ""
    sim, veh = cfg.sim, cfg.vehicle
    obs = d.observers
    xy_h = obs[d.xy.name].period_s if d.xy.name in obs else 0.0
    att_h = obs[d.att.name].period_s if d.att.name in obs else 0.0
    alt_h = obs[d.alt.name].period_s if d.alt.name in obs else 0.0
    lat_h = xy_h if d.latency else 1.0
    inputs = list(d.xy.labels["inputs"])
    T_m = np.array(veh.pwm_map, float)
    n_ff = max(d.alt.nx_model, d.xy.nx_model)
    lines = [
        "/* The configuration of templates/flight.c for this config. */",
        f"#define FC_ZERO {lit(0.0)}", f"#define FC_ONE {lit(1.0)}", f"#define FC_TWO {lit(2.0)}",
        f"#define FC_THREE {lit(3.0)}", f"#define FC_HALF {lit(0.5)}",
        f"#define FC_TINY {lit(1e-300)}",
        f"#define FC_TWO_PI {lit(2.0 * math.pi)}",
        f"#define FC_COS cos{f}", f"#define FC_SIN sin{f}", f"#define FC_POW pow{f}",
        f"#define FC_FABS {prec.fabs}", f"#define FC_RINT rint{f}",
        f"#define FC_REMAINDER remainder{f}",
        "#define FC_FLOOR_D floor", "#define FC_CEIL_D ceil",
        f"#define FC_G {lit(veh.g)} /* vehicle.g */",
        f"#define FC_ALT_OBS {int(d.alt.name in obs)}",
        f"#define FC_POS_OBS {int(d.xy.name in obs)}",
        f"#define FC_ATT_OBS {int(d.att.name in obs)}",
        f"#define FC_POS_OBS_H {_d(xy_h)} /* the x-y observer's period, s (0: none) */",
        f"#define FC_ATT_OBS_H {_d(att_h)} /* the attitude observer's period, s */",
        f"#define FC_ALT_OBS_H {_d(alt_h)} /* the altitude observer's period, s (0: none) */",
        *(f"#define FC_{p.upper()}_OBS_PERIOD {obs[getattr(d, r).name].period if getattr(d, r).name in obs else 1} "
          f"/* ticks */" for p, r in ROLE_PREFIX),
        *(f"#define FC_{p.upper()}_PERIOD {n} /* ticks */" for (p, _), n in zip(ROLE_PREFIX, d.periods)),
        *(f"#define FC_{p.upper()}_BUDGET_US {_d(b)}" for (p, _), b in zip(ROLE_PREFIX, d.budgets_us)),
        f"#define FC_SOLVE_BASE_US {_d(cfg.target.solve_base_us)} /* target.solve_base_us */",
        f"#define FC_ITERATION_US {_d(cfg.target.iteration_us)} /* target.iteration_us */",
        f"#define FC_POLICY {POLICIES.index(sim.deadline_policy)} /* sim.deadline_policy: "
        "0 late, 1 hold, 2 count */",
        f"#define FC_LATENCY {int(d.latency)} /* sim.estimate_latency */",
        f"#define FC_HALF_H {lit(0.5 * lat_h)}",
        f"#define FC_LAT_POLE {lit(math.exp(-LATENCY['corner'] * lat_h))} /* the high-passes' pole */",
        f"#define FC_LAT_MIX {lit(1.0 - math.exp(-lat_h / LATENCY['window']))} /* the running means' step */",
        f"#define FC_LAT_WARM {int(round(LATENCY['warm_up'] / lat_h))} /* frames */",
        f"#define FC_LAT_HOLD {int(round(LATENCY['window'] / lat_h))} /* frames */",
        f"#define FC_LAT_CLIP {lit(LATENCY['clip'])}",
        f"#define FC_LAT_ACCEPT {lit(LATENCY['accept'])}",
        f"#define FC_LAT_EXPLAIN {lit(LATENCY['explain'])}",
        f"#define FC_POS_THETA {inputs.index('theta_d')} /* the x-y MPC's input theta_d */",
        f"#define FC_POS_PHI {inputs.index('phi_d')}",
        f"#define FC_REJOIN {_d(max(sim.rejoin_time, 1e-9))} /* sim.rejoin_time, s */",
        f"#define FC_REJOIN_TIME {_d(sim.rejoin_time)}",
        f"#define FC_PREVIEW {int(sim.preview)} /* sim.preview */",
        f"#define FC_FEEDFORWARD {int(bool(d.feedforward))} /* sim.input_feedforward */",
        f"#define FC_FF_MAX {n_ff}",
        f"#define FC_ALT_NXM {d.alt.nx_model}", f"#define FC_POS_NXM {d.xy.nx_model}",
        f"#define FC_NXM_MAX {max(d.alt.nx_model, d.xy.nx_model, d.att.nx_model)}",
        f"#define FC_NU_MAX {max(d.alt.nu, d.xy.nu, d.att.nu)}",
        f"#define FC_PLANNED {int(sim.attitude_reference == 'planned')} /* sim.attitude_reference */",
        f"#define FC_TO_BODY {int(bool(obs))} /* the x-y moves are world-frame tilts */",
        f"#define FC_LAG {int(d.lag_decay is not None)} /* quadrotor.attitude_lag */",
        f"#define FC_LAG_DECAY {lit(d.lag_decay if d.lag_decay is not None else 0.0)}",
        f"#define FC_TILT {int(sim.tilt_compensation)} /* sim.tilt_compensation */",
        f"#define FC_INVERSION {int(d.inversion)} /* sim.tilt_inversion */",
        f"#define FC_TILT_LEAD {lit(d.tilt_lead)} /* s: the tilt compensation's lead (vehicle.motor_tau) */",
        f"#define FC_MASS {_d(veh.mass)} /* vehicle.mass, kg */",
        f"#define FC_LOAD_INDEX {d.load_index} /* the altitude observer's load on U1 (-1: none) */",
        f"#define FC_ATAN2 atan2{f}", f"#define FC_SQRT sqrt{f}", f"#define FC_TAN tan{f}",
        f"#define FC_BATTERY {int(sim.battery_compensation)} /* sim.battery_compensation */",
        f"#define FC_V_NOM {_d(veh.pwm_map_voltage)} /* vehicle.pwm_map_voltage, V */",
        f"#define FC_BATTERY_EXPONENT {_d(sim.battery_thrust_exponent)}",
        f"#define FC_THRUST_PER_PWM {_d(1.0 / (4.0 * T_m[0, 0]))} /* N per unit of duty cycle */",
        f"/* input j of {d.xy.name} is the reference of output fc_into[j] of {d.att.name} "
        "([[cascade]], default [1, 0]) */",
        f"static const int fc_into[{len(d.into)}] = {{{', '.join(map(str, d.into))}}};",
        "",
        f"/* vehicle.pwm_map T_m (4 x 4), row-major: PWM = T_m U */\n"
        f"const {real} {cfg.name}_flight_pwm_map[16] = {vector(prec, T_m)};",
        "/* the observers' delays at reset, observer steps */\n"
        "static const int fc_obs_delay[3] = {"
        + ", ".join(str(obs[getattr(d, r).name].delay if getattr(d, r).name in obs else 0)
                    for _, r in ROLE_PREFIX) + "};",
    ]
    for p, r in ROLE_PREFIX[:2]:
        spec = getattr(d, r)
        if spec.name in obs:
            src = _y_sources(spec)
            lines.append(f"/* {spec.name} observer: mocap axis, or 3 + world-acceleration axis */\n"
                         f"static const int fc_{p}_ysrc[{len(src)}] = {{{', '.join(map(str, src))}}};")
        pairs = d.latency_shift.get(spec.name, ())
        flat = [i for pair in pairs for i in pair] or [0, 0]
        lines.append(f"/* {spec.name}: (position, velocity) state pairs moved by the latency's "
                     f"fraction of a frame */\n#define FC_{p.upper()}_SHIFT_N {len(pairs)}\n"
                     f"#if FC_{p.upper()}_OBS && FC_LATENCY /* read only there */\n"
                     f"static const int fc_{p}_shift[{len(flat)}] = "
                     f"{{{', '.join(map(str, flat))}}};\n#endif")
        ff = d.feedforward.get(spec.name)
        n, nu = spec.nx_model, spec.nu
        A, Bp, c = (ff.A, ff.Bp, ff.c) if ff else (np.zeros((n, n)), np.zeros((nu, n)), np.zeros(n))
        axis = ff.axis if ff else tuple(0 for _ in range(n))
        rate = ff.rate if ff else tuple(False for _ in range(n))
        lines += [
            f"/* {spec.name} feed-forward: A ({n} x {n}), B^+ ({nu} x {n}), c; per state its axis "
            "and 1 for a rate */",
            f"static const {real} fc_{p}_A[{n * n}] = {vector(prec, A)};",
            f"static const {real} fc_{p}_Bp[{nu * n}] = {vector(prec, Bp)};",
            f"static const {real} fc_{p}_c[{n}] = {vector(prec, c)};",
            f"static const int fc_{p}_axis[{n}] = {{{', '.join(map(str, axis))}}};",
            f"static const int fc_{p}_rate[{n}] = {{{', '.join(str(int(x)) for x in rate)}}};",
        ]
    return lines


def render_flight_header(cfg: Config, d: FlightDesign) -> str:
    """``NAME_flight.h``: the measurement, reference, output and workspace structs."""
    obs, sim = d.observers, cfg.sim
    names = {"alt": d.alt.name, "pos": d.xy.name, "att": d.att.name}
    includes = "".join(f'#include "{names[p]}_observer.h"\n' for p, r in ROLE_PREFIX
                       if getattr(d, r).name in obs)
    fields = "\n".join(f"    {names[p]}_observer obs_{p};" for p, r in ROLE_PREFIX
                       if getattr(d, r).name in obs)
    hz = [f"{1.0 / s.Ts:g}" for s in (d.alt, d.xy, d.att)]
    policy_doc = {"late": "its command takes effect that many ticks later (dropped if a full "
                          "period or more)",
                  "hold": "its command is dropped", "count": "its command is applied on time"}
    tmpl = string.Template((TEMPLATES / "flight.h").read_text())
    return tmpl.substitute(
        banner=banner(cfg), name=cfg.name, p=cfg.name, P=cfg.name.upper(),
        alt=names["alt"], pos=names["pos"], att=names["att"],
        ALT=names["alt"].upper(), POS=names["pos"].upper(), ATT=names["att"].upper(),
        alt_hz=hz[0], pos_hz=hz[1], att_hz=hz[2],
        observers=", ".join(f"{n} every {o.period_s * 1e3:g} ms" for n, o in obs.items()) or "none",
        latency=("learnt from the accelerometer and the frames (sim.estimate_latency); a change "
                 "becomes every mocap observer's delay" if d.latency
                 else "the configured delays (sim.mocap_latency, observer.delay)"),
        rejoin=f"{sim.rejoin_time:g}",
        feedforward=("the altitude and x-y input targets hold the model on the reference's "
                     "p, v, a at t + Ts (u = B^+ (xdot_ref - A x_ref - c))" if d.feedforward
                     else "off (u_ref)"),
        att_reference=("the x-y plan resampled at the attitude rate"
                       if sim.attitude_reference == "planned" else "the x-y command held"),
        tilt=("U1 / (cos phi cos theta) at the IMU's attitude predicted vehicle.motor_tau ahead "
              "by the gyro (at most 60 deg compensated)"
              if sim.tilt_compensation else "U1 as the altitude MPC gives it"),
        battery=(", times (V_nom / V)^exponent (battery compensation)"
                 if sim.battery_compensation else ""),
        base_us=f"{cfg.target.solve_base_us:g}", iter_us=f"{cfg.target.iteration_us:g}",
        budgets=", ".join(f"{s.name} {b:g} us" for s, b in zip((d.alt, d.xy, d.att), d.budgets_us)),
        policy=sim.deadline_policy, policy_doc=policy_doc[sim.deadline_policy],
        dt=repr(d.dt), horizon="t + (i + 1)" if sim.preview else "t (held: no preview; (i + 1)",
        observer_includes=includes, observer_fields=fields,
        lags=d.max_lag + 1, history=d.history,
        NU_MAX=max(d.alt.nu, d.xy.nu, d.att.nu),
        **{f"{p}_obs": int(getattr(d, r).name in obs) for p, r in ROLE_PREFIX},
    )


def render_flight_source(cfg: Config, d: FlightDesign, prec: Precision) -> str:
    """``NAME_flight.c``: the configuration, the name map, then ``templates/flight.c``."""
    config = _config(cfg, d, prec)
    template = (TEMPLATES / "flight.c").read_text().replace(
        "/* FLIGHT_LATENCY */\n", (TEMPLATES / "flight_latency.c").read_text())
    defined = macros_defined("\n".join(config))
    block = []
    for prefix, new in (("fl", f"{cfg.name}_flight"), ("alt", d.alt.name), ("pos", d.xy.name),
                        ("att", d.att.name)):
        block += define_block(template_names(template, prefix, defined), prefix, new)
    return "\n".join([
        f"/* {banner(cfg)} */",
        "#include <math.h>",
        f'#include "{cfg.name}_flight.h"',
        "",
        *config,
        "",
        "/* templates/flight.c follows verbatim; its names as this config's: */",
        *block,
        "",
        template,
    ])


def flight_or_reason(cfg: Config) -> tuple[FlightDesign | None, str | None]:
    """The flight design of ``cfg``, or None and why not: not the quadrotor cascade, or rates
    that are not whole numbers of ``sim.physics_dt`` (the flight C's base tick)."""
    if not has_flight(cfg):
        return None, "not the quadrotor cascade"
    try:
        return flight_design(cfg), None
    except ConfigError as e:
        return None, str(e)


def render_flight(cfg: Config, prec: Precision) -> dict[str, str]:
    """The flight files of ``cfg`` (none for a config that is not the quadrotor cascade, or
    whose rates do not fit the base tick: :func:`flight_or_reason`)."""
    d, _ = flight_or_reason(cfg)
    if d is None:
        return {}
    return {f"{cfg.name}_flight.h": render_flight_header(cfg, d),
            f"{cfg.name}_flight.c": render_flight_source(cfg, d, prec)}
