"""A campaign's report: per-controller statistics (success rate, RMSE and deviation
percentiles), the summary table, the worst flights with the command that replays each alone,
and ``DIR/report.md`` / ``DIR/summary.json`` (with the plots of :mod:`.plots`)."""

from __future__ import annotations

import json
import math
import shlex
from pathlib import Path
from typing import Sequence

import numpy as np

from firmware_sim.campaign.params import num, vary_text
from firmware_sim.campaign.plots import plot_campaign
from firmware_sim.campaign.runner import META
from firmware_sim.campaign.spec import CampaignSpec
from firmware_sim.campaign.table import is_error, latest
from firmware_sim.scenarios import scenario as make_scenario

PERCENTILES = (50, 90, 95, 99)


def _pct(values: np.ndarray, q: float) -> float:
    """Empirical percentile (no interpolation, so a diverged flight's inf stays inf)."""
    if values.size == 0:
        return float("nan")
    return float(np.percentile(values, q, method="inverted_cdf"))


def stats(rows: Sequence[dict], controllers: Sequence[str]) -> dict:
    """Per controller: counts, success rate and RMSE / deviation percentiles.

    Percentiles are over the flights that flew (ok and diverged; errors excluded), with a
    non-finite flight's RMSE as inf."""
    out = {}
    for c in controllers:
        rs = [r for r in rows if r["controller"] == c]
        flown = [r for r in rs if not is_error(r)]
        ok = sum(r["status"] == "ok" for r in rs)
        e = np.array([r["rmse_xyz"] for r in flown], float)
        e_ok = np.array([r["rmse_xyz"] for r in rs if r["status"] == "ok"], float)
        d = np.array([r["max_dev_m"] for r in flown], float)
        ax = {a: np.array([r[f"rmse_{a}"] for r in flown], float) for a in "xyz"}
        out[c] = {
            "flights": len(rs), "ok": ok, "diverged": sum(r["status"] == "diverged" for r in rs),
            "error": sum(is_error(r) for r in rs),
            "success_rate": ok / len(rs) if rs else float("nan"),
            "rmse_xyz": {f"p{q}": _pct(e, q) for q in PERCENTILES} | {"max": _pct(e, 100)},
            "rmse_xyz_ok": {f"p{q}": _pct(e_ok, q) for q in (50, 95)} | {"max": _pct(e_ok, 100)},
            "rmse_axis_p50": {a: _pct(v, 50) for a, v in ax.items()},
            "max_dev_m": {f"p{q}": _pct(d, q) for q in PERCENTILES} | {"max": _pct(d, 100)},
            "sat_time_s_mean": float(np.mean([r["sat_time_s"] for r in flown])) if flown else float("nan"),
            "deadline_misses": int(sum(r["deadline_misses"] or 0 for r in flown)),
        }
    return out


def fmt(v, digits: int = 3) -> str:
    """A number for a table: "-" for none or NaN, "inf", else ``digits`` decimals."""
    if v is None:
        return "-"
    v = float(v)
    if math.isnan(v):
        return "-"
    if math.isinf(v):
        return "inf"
    return f"{v:.{digits}f}"


def summary_table(st: dict) -> str:
    """The summary table of a campaign (docs/campaigns.md): one column per controller."""
    cs = list(st)
    lines = ["| | " + " | ".join(f"`{c}`" for c in cs) + " |",
             "|---|" + "---:|" * len(cs)]

    def row(label, fn):
        lines.append(f"| {label} | " + " | ".join(fn(st[c]) for c in cs) + " |")

    row("flights", lambda s: str(s["flights"]))
    row("success rate", lambda s: f"{100 * s['success_rate']:.1f} %")
    row("diverged / error", lambda s: f"{s['diverged']} / {s['error']}")
    for q in PERCENTILES:
        row(f"3-D RMSE p{q} [m]", lambda s, q=q: fmt(s["rmse_xyz"][f"p{q}"]))
    row("3-D RMSE max [m]", lambda s: fmt(s["rmse_xyz"]["max"]))
    row("3-D RMSE of the successful flights p50 / p95 / max [m]",
        lambda s: " / ".join(fmt(s["rmse_xyz_ok"][k]) for k in ("p50", "p95", "max")))
    row("worst deviation p95 [m]", lambda s: fmt(s["max_dev_m"]["p95"]))
    row("RMSE x / y / z p50 [m]",
        lambda s: " / ".join(fmt(s["rmse_axis_p50"][a]) for a in "xyz"))
    row("PWM saturation, mean [s]", lambda s: fmt(s["sat_time_s_mean"], 2))
    return "\n".join(lines)


def _spec_args(spec: CampaignSpec, controllers: Sequence[str]) -> list[str]:
    """The options that reproduce ``spec``'s rows for ``controllers``."""
    parts = [spec.config_arg, "--scenario", spec.scenario,
             "--controller", ",".join(controllers), "--seed", str(spec.seed)]
    if spec.vary:
        parts += ["--vary", vary_text(spec.vary)]
    if spec.duration is not None:
        parts += ["--duration", num(spec.duration)]
    if spec.stack != "c":
        parts += ["--stack", spec.stack]
    if spec.law != "c":
        parts += ["--law", spec.law]
    if spec.deadline_policy != "count":
        parts += ["--deadline-policy", spec.deadline_policy]
    if spec.diverge_m != 1.0:
        parts += ["--diverge-m", num(spec.diverge_m)]
    return parts


def _shell(parts: Sequence[str]) -> str:
    return " ".join(shlex.quote(p) for p in parts)


def campaign_command(spec: CampaignSpec, controllers: Sequence[str], flights: int,
                     out: str | Path, workers: int | None = None,
                     scheduler: str | None = None) -> str:
    """The command that runs (or resumes) this campaign."""
    parts = ["mpcgen", "campaign", *_spec_args(spec, controllers), "--flights", str(flights)]
    if scheduler:
        parts += ["--scheduler", scheduler]
    elif workers is not None:
        parts += ["--workers", str(workers)]
    return _shell(parts + ["--out", str(out)])


def replay_command(spec: CampaignSpec, index: int, controller: str, out: str | Path) -> str:
    """The command that flies flight ``index`` alone with ``controller``."""
    return _shell(["mpcgen", "campaign", *_spec_args(spec, [controller]), "--only", str(index),
                   "--out", str(Path(out) / f"replay-{index}")])


def worst_flights(rows: Sequence[dict], controller: str, n: int = 5) -> list[dict]:
    """The ``n`` worst flights of ``controller``: errors, then diverged, then by RMSE."""
    rs = [r for r in rows if r["controller"] == controller]

    def key(r):
        if is_error(r):
            return (0, 0.0)
        v = r["rmse_xyz"]
        v = math.inf if v is None or math.isnan(v) else v
        return (1 if r["status"] == "diverged" else 2, -v)

    return sorted(rs, key=key)[:n]


def write_report(spec: CampaignSpec, rows: Sequence[dict], controllers: Sequence[str],
                 out: str | Path, command: str | None = None, elapsed_s: float | None = None) -> Path:
    """``report.md``, ``summary.json`` and the plots in ``out``; returns the report's path."""
    out = Path(out)
    st = stats(rows, controllers)
    plots = plot_campaign(spec, rows, controllers, out)
    cfg = spec.config()
    n_flights = len({r["flight"] for r in rows})
    lines = [f"# Robustness campaign: {cfg.name}, {spec.scenario}", ""]
    if command:
        lines += [f"Command: `{command}`", ""]
    dur = spec.duration if spec.duration is not None else make_scenario(spec.scenario, cfg.sim).duration
    lines += [
        f"- config: `{spec.config_arg}` (sha256 {spec.sha256[:12]})",
        f"- scenario: {spec.scenario}, {dur:g} s per flight; campaign seed {spec.seed}; "
        f"{n_flights} flights x {len(controllers)} controller(s)",
        f"- deadline policy: {spec.deadline_policy}; diverged: non-finite, ground contact or "
        f"worst deviation > {spec.diverge_m:g} m",
        "- the plant varies, the controllers keep their nominal model",
    ]
    if elapsed_s is not None:
        lines.append(f"- wall time of this command: {elapsed_s:.1f} s")
    meta = out / META
    runs = json.loads(meta.read_text()).get("runs", []) if meta.exists() else []
    for r in runs:
        where = f"scheduler {r['scheduler']}" if r.get("scheduler") else \
            (f"{r['workers']} local worker(s)" if r.get("workers") else "in process")
        lines.append(f"- run started {r['started']}: {r['flights_flown']} of {r['of']} flights "
                     f"flown in {r['elapsed_s']:.1f} s ({where})")
    lines += ["", "Varied parameters:", ""]
    if spec.vary:
        lines += ["| parameter | range | nominal | sampled range |", "|---|---|---|---|"]
        for v in spec.vary:
            nom = v.param.nominal(cfg, spec.scenario)
            vals = [r[v.name] for r in rows if r.get(v.name) is not None]
            sampled = f"{min(vals):.4g} .. {max(vals):.4g}" if vals else "-"
            unit = v.param.unit
            lines.append(f"| {v.name} ({unit}) | `{v.text()}` | {nom:.4g} | {sampled} |")
    else:
        lines.append("none (nominal plant; flights differ by their noise seed only)")
    lines += ["", "## Summary", "",
              "Success: status ok. Percentiles over the flights that flew (ok and diverged; "
              "errors excluded) unless said otherwise, empirical (no interpolation; a "
              "non-finite flight counts as inf).",
              "", summary_table(st), ""]
    if "mpc" in controllers and len(controllers) > 1:
        by = latest(rows)
        for other in controllers:
            if other == "mpc":
                continue
            pairs = [(by[(i, "mpc")], by[(i, other)]) for i in sorted({r["flight"] for r in rows})
                     if (i, "mpc") in by and (i, other) in by
                     and not is_error(by[(i, "mpc")]) and not is_error(by[(i, other)])]
            better = sum(a["rmse_xyz"] < b["rmse_xyz"] for a, b in pairs)
            lines.append(f"Paired: `mpc` has the lower 3-D RMSE in {better} of {len(pairs)} "
                         f"flights flown by both `mpc` and `{other}`.")
        lines.append("")
    lines += ["## Worst flights", ""]
    pnames = [v.name for v in spec.vary]
    for c in controllers:
        lines += [f"### `{c}`", "",
                  "| flight | status | 3-D RMSE [m] | worst dev [m] | "
                  + "".join(f"{p} | " for p in pnames) + "replay |",
                  "|---:|---|---:|---:|" + "---:|" * len(pnames) + "---|"]
        for r in worst_flights(rows, c):
            lines.append(f"| {r['flight']} | {r['status']} | {fmt(r['rmse_xyz'])} | "
                         f"{fmt(r['max_dev_m'])} | "
                         + "".join(f"{r[p]:.4g} | " for p in pnames)
                         + f"`{replay_command(spec, r['flight'], c, out)}` |")
        lines.append("")
    lines += ["## Plots", ""] + [f"![{p.stem}]({p.name})" for p in plots] + [""]
    lines += ["Rows: `flights.csv` (one per flight and controller; "
              "`deadline_misses` and `wall_s` are host timing).", ""]
    path = out / "report.md"
    path.write_text("\n".join(lines))
    with open(out / "summary.json", "w") as f:
        json.dump({"identity": spec.identity(), "controllers": list(controllers),
                   "stats": st}, f, indent=2, allow_nan=True)
    return path
