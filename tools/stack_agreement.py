"""The generated flight C against the Python stack (its reference) over whole flights.

    python tools/stack_agreement.py [config.toml] [--seeds 0-3]

Flies each paper scenario with both stacks (the same plant, noise and compiled laws) and
prints, per scenario and seed, the worst relative command difference, the worst position
difference and the two 3-D RMSEs (#23's evidence; tests/test_flight_c.py asserts seed 1).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))

from firmware_sim.metrics import summarize  # noqa: E402 - after the tests folder joins sys.path
from firmware_sim.run import flight_module  # noqa: E402 - after the tests folder joins sys.path
from mpcgen.config import load  # noqa: E402 - after the tests folder joins sys.path
from test_flight_c import agreement, fly_both  # noqa: E402 - after the tests folder joins sys.path


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("config", nargs="?", default=str(ROOT / "config.toml"))
    ap.add_argument("--seeds", default="0-3", help="first-last (default 0-3)")
    a = ap.parse_args()
    lo, hi = (int(v) for v in a.seeds.split("-"))
    cfg = load(a.config)
    module = flight_module(cfg, Path(tempfile.mkdtemp(prefix="mpcgen-agree-")))
    print("| scenario | seed | commands (rel) | position (m) | RMSE Python | RMSE C |")
    print("|---|---|---|---|---|---|")
    worst = 0.0
    for sc in ("helix", "lemniscate", "wind"):
        for seed in range(lo, hi + 1):
            p, c = fly_both(cfg, module, sc, None, seed=seed)
            du, dp = agreement(p, c)
            rp, rc = summarize(p)["rmse"]["xyz"], summarize(c)["rmse"]["xyz"]
            worst = max(worst, du, dp, abs(rp - rc))
            print(f"| {sc} | {seed} | {du:.2g} | {dp:.2g} | {rp:.6f} | {rc:.6f} |", flush=True)
    print(f"worst difference {worst:.2g}")
    return 0 if worst < 1e-9 else 1


if __name__ == "__main__":
    sys.exit(main())
