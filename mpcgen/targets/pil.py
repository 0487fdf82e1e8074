"""Processor in the loop: the generated flight software on the target's ISA, in lockstep with
the SIL's plant on the host.

:func:`build_pil` cross-compiles a config's generated C with the pipe driver ``pil.c``
(``aarch64-linux-gnu-gcc -static -O2``, the Jetson's ISA; or the host's ``gcc`` for the same
driver on x86-64). :class:`PilProcess` runs it (under ``qemu-aarch64``) and speaks its line
protocol; ``firmware_sim.flight.c_stack.PilFlightStack`` flies it in the SIL.

:func:`count_instructions` replays a recorded command stream through the driver under
``qemu-aarch64 -d exec,nochain,in_asm`` and counts, per step, the aarch64 instructions
executed between two calls of ``pil_mark`` (from the trace of the translation blocks and
their sizes), and per step the share of each part: the MPCs (``NAME_*`` of each controller,
its solver ``CONFIG_*``), the observers (``NAME_observer_*``), the rest of the stack
(``CONFIG_flight_*`` and the C library's functions it calls).
"""

from __future__ import annotations

import re
import subprocess
from dataclasses import dataclass
from pathlib import Path

from mpcgen.config.types import Config
from mpcgen.flight_design import flight_design
from mpcgen.targets.toolchain import AARCH64_TOOLS, TargetError, c_sources, generate_quiet, missing_tools, run

DRIVER = Path(__file__).with_name("pil.c")


def build_pil(cfg: Config, work_dir: Path, cc: str = "aarch64-linux-gnu-gcc",
              precision: str = "double") -> Path:
    """The PIL driver of ``cfg`` built with ``cc`` (static for the cross compiler)."""
    if cc.startswith("aarch64"):
        miss = missing_tools(AARCH64_TOOLS)
        if miss:
            raise TargetError("missing " + ", ".join(miss))
    work_dir = Path(work_dir)
    src = generate_quiet(cfg, work_dir / f"src_{precision}", precision)
    d = flight_design(cfg)
    exe = work_dir / f"pil_{cc.split('-')[0]}_{precision}"
    flags = ["-O2", "-std=gnu99", "-ffp-contract=off", f"-DPIL(x)={cfg.name}_##x",
             f'-DPIL_FLIGHT_HEADER="{cfg.name}_flight.h"', f"-DPIL_ALT_N={d.alt.N}",
             f"-DPIL_POS_N={d.xy.N}"]
    if cc.startswith("aarch64"):
        flags.append("-static")
    run([cc, *flags, "-I", src, DRIVER, *c_sources(src), "-lm", "-o", exe])
    return exe


class PilProcess:
    """The PIL driver running (under ``emulator``, or natively with None)."""

    def __init__(self, exe: Path, emulator: str | None = "qemu-aarch64"):
        cmd = ([emulator] if emulator else []) + [str(exe)]
        self.p = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                                  bufsize=1)
        self.sent: list[str] = []  # the command stream, for count_instructions

    def ask(self, line: str) -> list[str]:
        """Send one command line; the answer's fields."""
        self.sent.append(line)
        self.p.stdin.write(line + "\n")
        self.p.stdin.flush()
        got = self.p.stdout.readline()
        if not got:
            raise TargetError(f"the PIL driver stopped (exit {self.p.poll()})")
        return got.split()

    def close(self) -> None:
        """Quit the driver and close the pipes."""
        if self.p.poll() is None:
            self.p.stdin.write("Q\n")
            self.p.stdin.flush()
        for f in (self.p.stdin, self.p.stdout):
            f.close()
        self.p.wait(timeout=30)


@dataclass
class StepCount:
    """The aarch64 instructions of one step, in all and by part."""

    total: int
    parts: dict  # part name -> instructions


def _part(symbol: str, cfg: Config) -> str:
    """The part of the stack a function belongs to."""
    s = symbol
    if s.startswith(f"{cfg.name}_flight"):
        return "stack"
    for n in cfg.controllers:
        if s.startswith(f"{n}_obs"):  # NAME_observer_* and its helpers NAME_obs_*
            return "observers"
    for n in cfg.controllers:
        if s.startswith(f"{n}_"):
            return n
    if s.startswith(f"{cfg.name}_"):  # the shared solver: attributed below to its caller
        return "solver"
    return "libc"


_TB = re.compile(r"^IN:\s*(\S*)")
_INSN = re.compile(r"^0x([0-9a-f]+):")
_EXEC = re.compile(r"^Trace \d+: 0x[0-9a-f]+ \[[0-9a-f]+/([0-9a-f]+)/")


def replay_records(commands: list[str]) -> bytes:
    """The recorded command stream as the driver's binary replay records."""
    import numpy as np

    rows = []
    width = None
    for c in commands:
        f = c.split()
        if f[0] == "R":
            vals = [0.0, 0.0] + [float(x) for x in f[1:]]
        elif f[0] == "S":
            vals = [1.0] + [float(x) for x in f[1:]]
        else:
            continue
        rows.append(vals)
        width = max(width or 0, len(vals))
    out = np.zeros((len(rows), width))
    for i, v in enumerate(rows):
        out[i, : len(v)] = v
    return out.astype("<f8").tobytes()


def count_instructions(exe: Path, commands: list[str], cfg: Config, log: Path,
                       emulator: str = "qemu-aarch64") -> list[StepCount]:
    """The instructions of every step of ``commands`` (a recorded stream), replayed through
    the driver ``exe`` (binary records, no parsing traced) under ``emulator -d
    exec,nochain,in_asm``; one :class:`StepCount` per ``S`` command."""
    nm = run(["aarch64-linux-gnu-nm", exe]).stdout
    mark = None
    for line in nm.splitlines():
        f = line.split()
        if len(f) == 3 and f[2] == "pil_mark":
            mark = int(f[0], 16)
    if mark is None:
        raise TargetError("pil_mark not found in the PIL driver")
    records = Path(log).with_suffix(".bin")
    records.write_bytes(replay_records(commands))
    subprocess.run([emulator, "-d", "exec,nochain,in_asm", "-D", str(log), str(exe), "replay",
                    str(records)], text=True, capture_output=True, check=True)
    size: dict[int, int] = {}  # translation block start -> instructions
    name: dict[int, str] = {}
    counts: list[StepCount] = []
    current: dict | None = None
    start, tb_name, owner = None, "", "solver"
    with open(log, errors="replace") as f:
        for line in f:
            m = _EXEC.match(line)
            if m:
                pc = int(m.group(1), 16)
                if pc == mark:  # marks pair up around each step
                    if current is None:
                        current = {}
                    else:
                        counts.append(StepCount(sum(current.values()), current))
                        current = None
                    continue
                if current is not None:
                    part = _part(name.get(pc, ""), cfg)
                    if part in cfg.controllers:
                        owner = part
                    elif part == "solver":  # the shared solver works for its caller
                        part = owner
                    current[part] = current.get(part, 0) + size.get(pc, 0)
                continue
            m = _TB.match(line)
            if m:
                start, tb_name = None, m.group(1)
                continue
            m = _INSN.match(line)
            if m:
                pc = int(m.group(1), 16)
                if start is None:
                    start = pc
                    size[start] = 0
                    name[start] = tb_name
                size[start] += 1
    return counts
