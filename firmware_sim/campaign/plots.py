"""The plots of a campaign's report: ``hist.png`` (3-D RMSE and worst deviation per controller)
and ``rmse_vs_params.png`` (RMSE against each varied parameter)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Sequence

import numpy as np

from firmware_sim.campaign.spec import CampaignSpec
from firmware_sim.campaign.table import is_error


def plot_campaign(spec: CampaignSpec, rows: Sequence[dict], controllers: Sequence[str],
                  out: Path) -> list[Path]:
    """``hist.png`` (3-D RMSE and worst deviation) and ``rmse_vs_params.png``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import NullFormatter

    out = Path(out)
    paths = []
    flown = [r for r in rows if not is_error(r)]
    fin = [r["rmse_xyz"] for r in flown if r["rmse_xyz"] is not None and np.isfinite(r["rmse_xyz"])
           and r["rmse_xyz"] > 0]
    top = max(fin) if fin else 1.0
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for k, (col, label) in enumerate((("rmse_xyz", "3-D RMSE [m]"),
                                      ("max_dev_m", "worst deviation [m]"))):
        ax = axes[k]
        vals_all = [r[col] for r in flown if r[col] is not None and np.isfinite(r[col]) and r[col] > 0]
        if vals_all:
            lo, hi = min(vals_all), max(vals_all)
            bins = np.geomspace(lo * 0.95, hi * 1.05 if hi > lo else lo * 1.5, 40)
            for c in controllers:
                v = [r[col] for r in flown if r["controller"] == c and r[col] is not None
                     and np.isfinite(r[col]) and r[col] > 0]
                if v:
                    ax.hist(v, bins=bins, alpha=0.55, label=f"{c} ({len(v)})")
            ax.set_xscale("log")
            ax.xaxis.set_minor_formatter(NullFormatter())
            ax.legend(fontsize=8)
        if col == "max_dev_m":
            ax.axvline(spec.diverge_m, color="k", ls=":", lw=1)
        ax.set_xlabel(label)
        ax.set_ylabel("flights")
        ax.grid(True, alpha=0.3)
    fig.suptitle(f"{spec.config().name} {spec.scenario}: {len(flown)} flights")
    fig.tight_layout()
    paths.append(out / "hist.png")
    fig.savefig(paths[-1], dpi=90)
    plt.close(fig)

    if spec.vary:
        n = len(spec.vary)
        ncol = min(3, n)
        nrow = math.ceil(n / ncol)
        fig, axes = plt.subplots(nrow, ncol, figsize=(4.5 * ncol, 3.6 * nrow), squeeze=False)
        clip = top * 1.5
        for k, v in enumerate(spec.vary):
            ax = axes[k // ncol][k % ncol]
            for j, c in enumerate(controllers):
                rs = [r for r in flown if r["controller"] == c]
                okr = [r for r in rs if r["status"] == "ok"]
                bad = [r for r in rs if r["status"] != "ok"]
                color = f"C{j}"
                ax.scatter([r[v.name] for r in okr], [r["rmse_xyz"] for r in okr], s=8,
                           alpha=0.6, color=color, label=c)
                if bad:
                    ys = [min(r["rmse_xyz"], clip) if r["rmse_xyz"] is not None
                          and np.isfinite(r["rmse_xyz"]) else clip for r in bad]
                    ax.scatter([r[v.name] for r in bad], ys, s=24, marker="x", color=color,
                               label=f"{c} diverged")
            ax.set_yscale("log")
            unit = v.param.unit
            ax.set_xlabel(f"{v.name} [{'x nominal' if unit == 'x' else unit}]")
            ax.set_ylabel("3-D RMSE [m]")
            ax.grid(True, alpha=0.3)
            if k == 0:
                ax.legend(fontsize=7)
        for k in range(n, nrow * ncol):
            axes[k // ncol][k % ncol].set_visible(False)
        fig.tight_layout()
        paths.append(out / "rmse_vs_params.png")
        fig.savefig(paths[-1], dpi=90)
        plt.close(fig)
    return paths
