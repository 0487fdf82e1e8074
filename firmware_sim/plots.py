"""PNG plots like the paper's Figures 5-8 (matplotlib, Agg backend)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

PAPER_XYZ = {"helix": {"mpc": 0.17, "piv": 0.495}, "lemniscate": {"mpc": 0.095, "piv": 0.315}}


def plot_scenario(scenario: str, logs: dict, out: Path) -> Path:
    """Reference vs flown position per axis and motor PWM, one column per controller."""
    names = list(logs)
    fig, axes = plt.subplots(4, len(names), figsize=(5 * len(names), 10), squeeze=False,
                             sharex=True)
    for j, name in enumerate(names):
        C = logs[name].columns
        t = C["t"]
        crash = getattr(logs[name], "crashed_t", None)
        for i, a in enumerate("xyz"):
            ax = axes[i][j]
            ax.plot(t, C[f"{a}_ref"], "k--", lw=1, label="reference")
            ax.plot(t, C[a], lw=1, label=name)
            ax.set_ylabel(f"{a} [m]")
            ax.grid(True, alpha=0.3)
            if crash is not None:
                ax.axvline(crash, color="r", lw=0.8, ls=":")
            if i == 0:
                ax.set_title(f"{scenario}: {name}" + (f" (crashed at {crash:.2f} s)"
                                                      if crash is not None else ""))
                ax.legend(loc="upper right", fontsize=8)
        ax = axes[3][j]
        for m in range(1, 5):
            ax.plot(t, C[f"pwm{m}"], lw=0.6, label=f"m{m}")
        ax.set_ylabel("PWM")
        ax.set_xlabel("t [s]")
        ax.legend(loc="upper right", fontsize=8, ncol=4)
        ax.grid(True, alpha=0.3)
    fig.tight_layout()
    path = Path(out) / f"{scenario}.png"
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def plot_rmse(summary: dict, out: Path) -> Path:
    """RMSE bars per scenario and controller (x, y, z, 3-D), with the paper's 3-D figures."""
    scen = list(summary)
    fig, axes = plt.subplots(1, len(scen), figsize=(5 * len(scen), 4), squeeze=False)
    for k, s in enumerate(scen):
        ax = axes[0][k]
        ctrls = list(summary[s])
        width = 0.8 / max(1, len(ctrls))
        for j, c in enumerate(ctrls):
            r = summary[s][c]["rmse"]
            vals = [min(r[a], 5.0) for a in ("x", "y", "z", "xyz")]
            ax.bar([i + j * width for i in range(4)], vals, width, label=c)
        for c, v in PAPER_XYZ.get(s, {}).items():
            ax.axhline(v, ls=":", lw=1, color="k" if c == "mpc" else "r")
            ax.text(3.5, v, f"paper {c}", fontsize=7, va="bottom")
        ax.set_xticks([i + 0.4 - width / 2 for i in range(4)], ["x", "y", "z", "3-D"])
        ax.set_ylabel("RMSE [m]")
        ax.set_title(s)
        ax.legend(fontsize=8)
        ax.grid(True, axis="y", alpha=0.3)
    fig.tight_layout()
    path = Path(out) / "rmse.png"
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
