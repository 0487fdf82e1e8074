"""The bytes of ``mpcgen build`` depend on the config alone, not on the BLAS kernel: every
config of the repository is generated under two OpenBLAS kernels (``OPENBLAS_CORETYPE``, which
numpy's and scipy's OpenBLAS read at load time; ``OPENBLAS_VERBOSE=2`` makes them say which
kernel they loaded) and the outputs are compared byte for byte. Without mpcgen.exact these
kernels disagree in the last digits of hundreds of literals (tools/kernel_bytes.py)."""

from __future__ import annotations

import os
import re
import subprocess
import sys

import pytest

# x86-64 kernels every host that runs the SSE4.2 / AVX code of numpy's wheels can run, and
# whose sums disagree in the last digit (the default on an AVX2 host is Haswell or Zen)
KERNELS = ("Nehalem", "Sandybridge")


def _build(root, cfg, out, kernel):
    env = dict(os.environ, OPENBLAS_CORETYPE=kernel, OPENBLAS_VERBOSE="2")
    r = subprocess.run([sys.executable, "-m", "mpcgen", "build", str(cfg), "--no-compile", "--out", str(out)],
                       cwd=root, env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    return set(re.findall(r"Core: (\w+)", r.stdout + r.stderr))


def _configs(root):
    return [root / "config.toml", *sorted((root / "configs").glob("*.toml"))]


@pytest.mark.slow
def test_every_config_builds_the_same_bytes_under_two_openblas_kernels(root, tmp_path):
    # Given every config of the repository, when built under each kernel, then the kernel
    # asked for is the one OpenBLAS loaded, and every file is the same, byte for byte
    for cfg in _configs(root):
        outs = []
        for kernel in KERNELS:
            out = tmp_path / kernel / cfg.stem
            cores = _build(root, cfg, out, kernel)
            if not cores:
                pytest.skip("numpy's BLAS is not OpenBLAS with dynamic kernels (no 'Core:' line)")
            assert cores == {kernel}, f"OpenBLAS loaded {cores}, not {kernel}"
            outs.append(out)
        names = sorted(p.name for p in outs[0].iterdir())
        assert names == sorted(p.name for p in outs[1].iterdir())
        for name in names:
            assert (outs[0] / name).read_bytes() == (outs[1] / name).read_bytes(), f"{cfg.name}: {name}"
