"""The toolchain of the cross builds: the tools and the Debian packages that provide them, the
compiler flags, running a tool (:class:`TargetError` with its output when it fails), the C
files of a generated directory, and generating quietly."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

from mpcgen.build import run_tool
from mpcgen.codegen import generate
from mpcgen.config.types import Config

# Tool -> Debian package (the Makefile's system-deps installs the same).
DEBIAN_PACKAGES = {
    "aarch64-linux-gnu-gcc": "gcc-aarch64-linux-gnu",
    "qemu-aarch64": "qemu-user",
    "arm-none-eabi-gcc": "gcc-arm-none-eabi",
    "arm-none-eabi-size": "binutils-arm-none-eabi",
    "arm-none-eabi-nm": "binutils-arm-none-eabi",
}
AARCH64_TOOLS = ("aarch64-linux-gnu-gcc", "qemu-aarch64")
CORTEX_M4_TOOLS = ("arm-none-eabi-gcc", "arm-none-eabi-size", "arm-none-eabi-nm")

WARNINGS = ("-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Wvla", "-Wshadow", "-Wconversion")
AARCH64_CFLAGS = ("-O2", "-static", *WARNINGS)
CORTEX_M4_CFLAGS = (
    "-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard", "-Os",
    "-fstack-usage", "-fcallgraph-info=su", *WARNINGS, "-Wdouble-promotion",
)
ENTRY_POINTS = ("init", "explicit", "qp", "solve")


class TargetError(RuntimeError):
    """A cross build or run failed; the message carries the tool's output."""


def missing_tools(tools) -> list[str]:
    """The tools of ``tools`` not on PATH, each with the Debian package that provides it."""
    return [f"{t} (Debian package {DEBIAN_PACKAGES.get(t, '?')})" for t in tools
            if shutil.which(t) is None]


def require_tools(tools) -> None:
    """A :class:`TargetError` of one line naming the missing tools and how to install them."""
    miss = [t for t in tools if shutil.which(t) is None]
    if miss:
        pkgs = sorted({DEBIAN_PACKAGES[t] for t in miss if t in DEBIAN_PACKAGES})
        how = f"install them with apt-get install {' '.join(pkgs)}" if pkgs else "put them on PATH"
        raise TargetError(f"missing {', '.join(missing_tools(miss))}: {how}")


def one_line(e: TargetError) -> str:
    """A target error as one line: its first line, and the tool's first error line."""
    lines = [ln.strip() for ln in str(e).splitlines() if ln.strip()]
    errors = [ln for ln in lines[1:] if "error" in ln.lower()]
    return " | ".join(lines[:1] + errors[:1])[:400]


def c_sources(src_dir: Path) -> list[Path]:
    """Every C file of a generated directory, in a stable order."""
    return sorted(Path(src_dir).glob("*.c"))


def run(cmd, **kw) -> subprocess.CompletedProcess:
    """Run a tool (:func:`mpcgen.build.run_tool`); a failure is a :class:`TargetError` with its output."""
    return run_tool(cmd, error=TargetError, **kw)


def generate_quiet(cfg: Config, outdir: Path, precision: str) -> Path:
    """``generate`` without the float build's PrecisionWarning (callers check float_ok)."""
    generate(cfg, Path(outdir), precision=precision, warn=False)
    return Path(outdir)


