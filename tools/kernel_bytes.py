"""Build every config of the repository under each OpenBLAS kernel this host runs and compare.

    python tools/kernel_bytes.py [--out DIR] [KERNEL ...]

For each kernel (default: Prescott Nehalem Sandybridge Haswell Zen SkylakeX), a subprocess
with ``OPENBLAS_CORETYPE`` set reports the kernel numpy's OpenBLAS loaded (threadpoolctl when
installed, else OpenBLAS's own ``OPENBLAS_VERBOSE=2`` line) or that it cannot run here (an
AVX-512 kernel on a host without AVX-512 dies of SIGILL), then ``mpcgen build --no-compile``
writes every config into DIR/KERNEL/CONFIG; the table says, per config, which kernels wrote
bytes identical to the first kernel's. Exit status 1 if any differ.
"""

from __future__ import annotations

import argparse
import filecmp
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
KERNELS = ("Prescott", "Nehalem", "Sandybridge", "Haswell", "Zen", "SkylakeX")
PROBE = """
import numpy as np
np.ones((64, 64)) @ np.ones((64, 64))
try:
    import threadpoolctl
    print(" ".join(f"{i['internal_api']}:{i.get('architecture')}" for i in threadpoolctl.threadpool_info()
                   if i["user_api"] == "blas"))
except ImportError:
    pass
"""


def probe(kernel: str) -> str | None:
    """What OpenBLAS loaded for ``kernel``, or None when it cannot run on this host."""
    env = dict(os.environ, OPENBLAS_CORETYPE=kernel, OPENBLAS_VERBOSE="2")
    r = subprocess.run([sys.executable, "-c", PROBE], env=env, capture_output=True, text=True)
    if r.returncode != 0:
        return None
    cores = sorted(set(re.findall(r"Core: (\w+)", r.stderr + r.stdout)))
    return (r.stdout.strip() + " " + "/".join(cores)).strip()


def same(a: Path, b: Path) -> bool:
    """Whether two output directories hold the same files with the same bytes."""
    names = sorted(p.name for p in a.iterdir())
    return names == sorted(p.name for p in b.iterdir()) and all(
        filecmp.cmp(a / n, b / n, shallow=False) for n in names)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("kernels", nargs="*", default=list(KERNELS))
    p.add_argument("--out", default=None, help="where the outputs go (default: a temporary directory)")
    a = p.parse_args()
    out = Path(a.out) if a.out else Path(tempfile.mkdtemp(prefix="kernel-bytes-"))
    configs = [ROOT / "config.toml", *sorted((ROOT / "configs").glob("*.toml"))]
    ran = []
    for k in a.kernels:
        loaded = probe(k)
        print(f"{k:12s} {'cannot run on this host' if loaded is None else 'loaded ' + loaded}")
        if loaded is None:
            continue
        env = dict(os.environ, OPENBLAS_CORETYPE=k)
        for cfg in configs:
            r = subprocess.run([sys.executable, "-m", "mpcgen", "build", str(cfg), "--no-compile",
                                "--out", str(out / k / cfg.stem)], cwd=ROOT, env=env, capture_output=True, text=True)
            if r.returncode != 0:
                print(r.stderr, file=sys.stderr)
                return 2
        ran.append(k)
    bad = 0
    for cfg in configs:
        ref = out / ran[0] / cfg.stem
        agree = [k for k in ran if same(ref, out / k / cfg.stem)]
        bad += len(agree) != len(ran)
        print(f"{cfg.relative_to(ROOT)}: identical under {len(agree)} of {len(ran)} kernels ({', '.join(agree)})")
    print(f"outputs in {out}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
