"""PNG figures of ``mpcgen sim``, like the paper's Figures 5-8 (matplotlib's object API).

Per scenario, all controllers of the scenario in each figure:

- ``SCENARIO.png``: the 3-D trajectory and its top (x-y) view against the reference, and x, y,
  z against the reference over time, the controllers overlaid on one scale;
- ``SCENARIO_pwm.png``: the rotor PWMs per controller, the band of the four rotors and their
  mean (smoothed over 0.1 s, so that the effort can be compared; the raw band behind);
- ``SCENARIO_inputs.png``: U1..U4 against the MPC's input bounds;
- ``SCENARIO_solve.png``: per MPC loop, the solve time on the target against its budget and
  the solver statuses over time.

and ``rmse.png`` over the scenarios. A crashed flight is drawn up to its crash, marked with a
cross and "crashed at T s", and is left out of the RMSE bars (its RMSE would mean nothing).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

PAPER_XYZ = {"helix": {"mpc": 0.17, "piv": 0.495}, "lemniscate": {"mpc": 0.095, "piv": 0.315}}
COLORS = {"mpc": "tab:blue", "piv": "tab:red", "piv_stock": "tab:green", "se3": "tab:purple",
          "se3i": "tab:pink", "px4": "tab:orange"}
STATUS_NAMES = {0: "solved", 1: "bounds active", 2: "iteration cap", 3: "out of bounds",
                -1: "bad input", -2: "numerical error"}
DPI = 100
# Period of the scenarios whose reference is a closed curve longer than the flight, s.
CLOSED_PERIOD = {"lemniscate": 2 * np.pi * 45.0}


def _color(name: str, k: int) -> str:
    return COLORS.get(name, f"C{k % 10}")


def _label(name: str, log) -> str:
    return name + (f" (crashed at {log.crashed_t:.2f} s)" if log.crashed else "")


def _flown(log) -> np.ndarray:
    """Samples up to the crash (all when the flight did not crash)."""
    t = log.columns["t"]
    return t <= log.crashed_t if log.crashed else np.ones(t.shape, bool)


def _save(fig: Figure, path: Path) -> Path:
    fig.savefig(path, dpi=DPI)
    return path


def _limits(values, ref, margin: float = 0.25, keep_all: bool = False) -> tuple[float, float]:
    """Axis limits around the reference and the flights that stay near it: a flight that
    leaves by far (a crash, a divergence) is drawn until it leaves the axes (``keep_all``:
    every flight within the axes)."""
    lo, hi = float(np.nanmin(ref)), float(np.nanmax(ref))
    span = max(hi - lo, 0.5)
    for v in values:
        v = v[np.isfinite(v)]
        if v.size and (keep_all or (v.min() >= lo - span and v.max() <= hi + span)):
            lo, hi = min(lo, float(v.min())), max(hi, float(v.max()))
    pad = margin * max(hi - lo, 0.5)
    return lo - pad, hi + pad


def plot_scenario(scenario: str, logs: dict, out: Path, sc=None) -> Path:
    """``SCENARIO.png``: 3-D and top views of the trajectories, the distance to the reference,
    and x, y, z over time. With the :class:`~firmware_sim.scenarios.Scenario` ``sc``, the
    whole closed reference curve is drawn too (the flight covers a sixth of the lemniscate)."""
    names = list(logs)
    fig = Figure(figsize=(15, 9.5), layout="constrained")
    grid = fig.add_gridspec(3, 3, width_ratios=[1.35, 1.05, 1.5])
    axt = fig.add_subplot(grid[:2, 0])
    ax3 = fig.add_subplot(grid[:2, 1], projection="3d")
    axe = fig.add_subplot(grid[2, :2])
    axes = [fig.add_subplot(grid[i, 2]) for i in range(3)]
    first = logs[names[0]].columns
    if sc is not None and sc.kind in CLOSED_PERIOD:
        whole = sc.position(np.linspace(0.0, CLOSED_PERIOD[sc.kind], 2000))
        ax3.plot(whole[:, 0], whole[:, 1], whole[:, 2], color="0.75", lw=1, label="whole reference curve")
        axt.plot(whole[:, 0], whole[:, 1], color="0.75", lw=1, label="whole reference curve")
    ax3.plot(first["x_ref"], first["y_ref"], first["z_ref"], "k--", lw=1.2, label="reference")
    axt.plot(first["x_ref"], first["y_ref"], "k--", lw=1.2, label="reference")
    for k, n in enumerate(names):
        log, c = logs[n], _color(n, k)
        C, m = log.columns, _flown(log)
        ax3.plot(C["x"][m], C["y"][m], C["z"][m], color=c, lw=1, label=_label(n, log))
        axt.plot(C["x"][m], C["y"][m], color=c, lw=1, label=_label(n, log))
        err = np.sqrt(sum((C[a] - C[f"{a}_ref"]) ** 2 for a in "xyz"))
        axe.plot(C["t"][m], err[m], color=c, lw=1, label=_label(n, log))
        if log.crashed:
            i = int(np.flatnonzero(m)[-1])
            ax3.scatter([C["x"][i]], [C["y"][i]], [C["z"][i]], color=c, marker="x", s=80)
            axt.plot(C["x"][i], C["y"][i], "x", color=c, ms=10, mew=2)
            axe.plot(C["t"][i], err[i], "x", color=c, ms=10, mew=2)
    refs = {a: first[f"{a}_ref"] for a in "xyz"}
    if sc is not None and sc.kind in CLOSED_PERIOD:
        refs = {a: np.concatenate([refs[a], whole[:, i]]) for i, a in enumerate("xyz")}
    wide = {a: _limits([logs[n].columns[a][_flown(logs[n])] for n in names], refs[a], keep_all=True)
            for a in "xyz"}
    ax3.set(xlim=wide["x"], ylim=wide["y"], zlim=wide["z"], title="trajectory")
    ax3.set_box_aspect(None, zoom=0.85)  # room for the axis labels
    ax3.set_xlabel("x [m]", labelpad=8)
    ax3.set_ylabel("y [m]", labelpad=8)
    ax3.set_zlabel("z [m]", labelpad=8)
    axt.set(xlim=wide["x"], ylim=wide["y"], xlabel="x [m]", ylabel="y [m]", title="top view (x-y)")
    axt.set_aspect("equal", adjustable="box")
    axt.grid(True, alpha=0.3)
    handles, labels = axt.get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower left", fontsize=9, ncol=len(labels))
    axe.set(yscale="log", ylim=(1e-3, None), xlabel="t [s]", ylabel="|p - p_ref| [m]",
            title="distance to the reference (x: a crash)")
    axe.grid(True, which="both", alpha=0.3)
    gust = np.hypot(first["wind_fx"], first["wind_fy"]) > 0 if "wind_fx" in first else None
    for i, a in enumerate("xyz"):
        ax = axes[i]
        if gust is not None and gust.any():
            ax.fill_between(first["t"], 0, 1, where=gust, transform=ax.get_xaxis_transform(),
                            color="0.9", lw=0, label="wind gust")
        ax.plot(first["t"], first[f"{a}_ref"], "k--", lw=1.2, label="reference")
        for k, n in enumerate(names):
            C, m, c = logs[n].columns, _flown(logs[n]), _color(n, k)
            ax.plot(C["t"][m], C[a][m], color=c, lw=1, label=n)
            if logs[n].crashed:
                ax.axvline(logs[n].crashed_t, color=c, lw=0.8, ls=":")
        ax.set(ylim=_limits([logs[n].columns[a][_flown(logs[n])] for n in names],
                            first[f"{a}_ref"]), ylabel=f"{a} [m]")
        ax.grid(True, alpha=0.3)
    axes[0].set_title("position against the reference (dotted: a crash)")
    axes[0].legend(loc="upper right", fontsize=8, ncol=len(names) + 2)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(f"{scenario}: trajectories")
    return _save(fig, Path(out) / f"{scenario}.png")


def _smooth(v: np.ndarray, n: int) -> np.ndarray:
    """Centred moving average over n samples (edges averaged over what there is)."""
    if n <= 1 or v.size == 0:
        return v
    k = np.ones(n)
    return np.convolve(v, k, "same") / np.convolve(np.ones_like(v), k, "same")


def plot_pwm(scenario: str, logs: dict, out: Path, window_s: float = 0.1) -> Path:
    """``SCENARIO_pwm.png``: per controller the four rotors' PWM band and mean."""
    names = list(logs)
    fig = Figure(figsize=(12, 2.6 * len(names) + 0.6), layout="constrained")
    axes = fig.subplots(len(names), 1, sharex=True, sharey=True, squeeze=False)[:, 0]
    for k, (ax, n) in enumerate(zip(axes, names)):
        C, m, c = logs[n].columns, _flown(logs[n]), _color(n, k)
        t = C["t"][m]
        P = np.column_stack([C[f"pwm{i}"][m] for i in range(1, 5)])
        dt = float(np.median(np.diff(t))) if t.size > 1 else 1.0
        w = max(1, int(round(window_s / dt)))
        ax.fill_between(t, P.min(axis=1), P.max(axis=1), color=c, alpha=0.12, lw=0,
                        label="four rotors, raw (min to max)")
        S = np.column_stack([_smooth(P[:, i], w) for i in range(4)])
        ax.fill_between(t, S.min(axis=1), S.max(axis=1), color=c, alpha=0.35, lw=0,
                        label=f"four rotors, {window_s:g} s mean (min to max)")
        ax.plot(t, S.mean(axis=1), color=c, lw=1.2, label="mean of the rotors")
        if logs[n].crashed:
            ax.axvline(logs[n].crashed_t, color="k", lw=0.8, ls=":")
        ax.set(ylabel="PWM", ylim=(0, 1), title=_label(n, logs[n]))
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper right", fontsize=8, ncol=3)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(f"{scenario}: rotor PWM (1.0 = full duty)")
    return _save(fig, Path(out) / f"{scenario}_pwm.png")


def _input_bounds(cfg) -> dict[str, tuple[float, float]]:
    """U1..U4 bounds of the MPC cascade (the altitude and attitude controllers' u_min, u_max)."""
    out = {}
    alt, att = cfg.controller_for("quadrotor.altitude"), cfg.controller_for("quadrotor.attitude")
    if alt is not None:
        out["U1"] = (float(alt.u_min[0]), float(alt.u_max[0]))
    if att is not None:  # quadrotor.attitude or its lag variant
        for j in range(3):
            out[f"U{j + 2}"] = (float(att.u_min[j]), float(att.u_max[j]))
    return out


def plot_inputs(scenario: str, logs: dict, cfg, out: Path) -> Path:
    """``SCENARIO_inputs.png``: U1 (N) and U2..U4 (N m) against the MPC's bounds."""
    names = list(logs)
    bounds = _input_bounds(cfg)
    fig = Figure(figsize=(12, 9), layout="constrained")
    axes = fig.subplots(4, 1, sharex=True)
    units = {"U1": "thrust U1 [N]", "U2": "roll torque U2 [N m]", "U3": "pitch torque U3 [N m]",
             "U4": "yaw torque U4 [N m]"}
    for i, ax in enumerate(axes):
        u = f"U{i + 1}"
        for k, n in enumerate(names):
            C, m = logs[n].columns, _flown(logs[n])
            ax.plot(C["t"][m], C[u][m], color=_color(n, k), lw=0.8, label=_label(n, logs[n]),
                    zorder=3 if n == "mpc" else 2)
        if u in bounds:
            lo, hi = bounds[u]
            for b in (lo, hi):
                ax.axhline(b, color="k", ls="--", lw=1)
            span = hi - lo
            ax.set_ylim(lo - 0.1 * span, hi + 0.1 * span)
        ax.set_ylabel(units[u])
        ax.grid(True, alpha=0.3)
    axes[0].set_title("inputs against the MPC's bounds (dashed)")
    axes[0].legend(loc="upper right", fontsize=8, ncol=len(names))
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(f"{scenario}: inputs")
    return _save(fig, Path(out) / f"{scenario}_inputs.png")


def plot_solve(scenario: str, logs: dict, cfg, out: Path) -> Path | None:
    """``SCENARIO_solve.png``: per timed loop, the solve time on the target (host time times
    ``target.scale``) against its budget, and the statuses over time. None when no flight
    has a timed loop."""
    timed = [(n, ln, lp) for n, log in logs.items() for ln, lp in log.loops.items()
             if lp["solves"] and lp["budget_us"] is not None]
    if not timed:
        return None
    scale = cfg.target.scale
    fig = Figure(figsize=(13, 2.7 * len(timed) + 0.6), layout="constrained")
    axes = fig.subplots(len(timed), 2, squeeze=False, gridspec_kw={"width_ratios": [2, 1]})
    for row, (n, ln, lp) in enumerate(timed):
        log = logs[n]
        us = np.asarray(lp["solve_ns"], float) * 1e-3 * scale
        t = np.arange(us.size) * lp["period_s"]
        ax = axes[row][0]
        ax.plot(t, us, ".", ms=2, color=_color(n, 0), label="solve time")
        ax.axhline(lp["budget_us"], color="r", lw=1.2, label=f"budget {lp['budget_us']:g} us")
        ax.set_yscale("log")
        ax.set(ylabel="us on the target", title=f"{n} / {ln}: {lp['solves']} solves, "
               f"{lp['deadline_misses']} over budget, p99 {np.percentile(us, 99):.0f} us")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
        ax = axes[row][1]
        C, m = log.columns, _flown(log)
        st = np.asarray(C[f"status_{ln}"], float)[m]
        codes = sorted(set(STATUS_NAMES) | {int(v) for v in np.unique(st[np.isfinite(st)])})
        pos = {c: i for i, c in enumerate(codes)}
        ax.plot(C["t"][m], [pos.get(int(v), np.nan) if np.isfinite(v) else np.nan for v in st],
                drawstyle="steps-post", color=_color(n, 0), lw=1)
        ax.set_yticks(range(len(codes)), [f"{c}: {STATUS_NAMES.get(c, '?')}" for c in codes],
                      fontsize=8)
        counts = ", ".join(f"{c}: {v}" for c, v in sorted(lp["statuses"].items()))
        ax.set(ylim=(-0.5, len(codes) - 0.5), title=f"status ({counts})")
        ax.grid(True, alpha=0.3)
        if log.crashed:
            for a in axes[row]:
                a.axvline(log.crashed_t, color="k", lw=0.8, ls=":")
    axes[-1][0].set_xlabel("t [s]")
    axes[-1][1].set_xlabel("t [s]")
    fig.suptitle(f"{scenario}: solve time against the budget (target = host x {scale:g}) and status")
    return _save(fig, Path(out) / f"{scenario}_solve.png")


def plot_all(scenario: str, logs: dict, cfg, out: Path, sc=None) -> list[Path]:
    """Every figure of one scenario (``sc``: its Scenario, see :func:`plot_scenario`);
    returns the paths written."""
    paths = [plot_scenario(scenario, logs, out, sc), plot_pwm(scenario, logs, out),
             plot_inputs(scenario, logs, cfg, out), plot_solve(scenario, logs, cfg, out)]
    return [p for p in paths if p is not None]


def rmse_bars(summary: dict) -> dict[str, dict[str, list[float] | None]]:
    """The RMSE bars (x, y, z, 3-D) by scenario and controller: None for a crashed flight."""
    return {s: {c: None if r["crashed"] else [r["rmse"][a] for a in ("x", "y", "z", "xyz")]
                for c, r in d.items()} for s, d in summary.items()}


def plot_rmse(summary: dict, out: Path) -> Path:
    """``rmse.png``: RMSE bars per scenario and controller (x, y, z, 3-D) with the paper's
    3-D figures; a crashed flight gets no bar, only "crashed at T s"."""
    scen = list(summary)
    fig = Figure(figsize=(5 * len(scen), 4.2), layout="constrained")
    axes = fig.subplots(1, len(scen), squeeze=False)[0]
    bars = rmse_bars(summary)
    for ax, s in zip(axes, scen):
        ctrls = list(summary[s])
        width = 0.8 / max(1, len(ctrls))
        top = max([v[3] for v in bars[s].values() if v is not None]
                  + list(PAPER_XYZ.get(s, {}).values()) + [0.05])
        for j, c in enumerate(ctrls):
            xs, vals = [i + j * width for i in range(4)], bars[s][c]
            if vals is None:
                ax.plot(xs, [0] * 4, "x", color=_color(c, j), ms=9, mew=2, clip_on=False,
                        label=f"{c}: crashed at {summary[s][c]['crash_t']:.2f} s (no RMSE)")
                continue
            ax.bar(xs, vals, width, color=_color(c, j), label=c)
            for x, v in zip(xs, vals):
                ax.text(x, v, f"{v:.3f}", ha="center", va="bottom", fontsize=7)
        for c, v in PAPER_XYZ.get(s, {}).items():
            ax.axhline(v, ls=":", lw=1, color=_color(c, 0))
            ax.text(3.45, v, f"paper {c} 3-D", fontsize=7, va="bottom", ha="right")
        ax.set_xticks([i + 0.4 - width / 2 for i in range(4)], ["x", "y", "z", "3-D"])
        ax.set(ylabel="RMSE [m]", title=s, ylim=(0, top * 1.25))
        ax.legend(fontsize=7, loc="upper left")
        ax.grid(True, axis="y", alpha=0.3)
    fig.suptitle("tracking error (RMSE) of the flights that did not crash")
    return _save(fig, Path(out) / "rmse.png")
