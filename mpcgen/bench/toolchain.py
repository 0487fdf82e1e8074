"""The C toolchain as the benchmark uses it: run a command, find the compiler, compile in
parallel, and log progress to stderr."""

from __future__ import annotations

import concurrent.futures as cf
import os
import shutil
import sys
import time
from pathlib import Path

from mpcgen.build import run_tool
from mpcgen.progress import bar


class BenchError(RuntimeError):
    """A step of the benchmark that could not be done (a peer that cannot be built, ...)."""


def log(msg: str) -> None:
    """One timestamped progress line on stderr."""
    print(f"[bench {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


def bar_over(items, desc: str, unit: str, total: int | None = None):
    """``items`` with a progress bar on a terminal (:func:`mpcgen.progress.bar`)."""
    items = list(items) if total is None else items
    with bar(len(items) if total is None else total, f"bench {desc}", unit=unit, leave=False) as pb:
        for it in items:
            yield it
            pb.update(1)


def run(cmd: list, cwd: Path | None = None, env: dict | None = None, timeout: float = 900):
    """Run ``cmd`` (:func:`mpcgen.build.run_tool`); a failure (exit status, timeout, missing
    program) is a :class:`BenchError` quoting the last error lines of its output."""
    return run_tool(cmd, error=BenchError, cwd=cwd, env=env, timeout=timeout, tail=4)


def cc() -> str:
    """The C compiler: $CC, else gcc, else cc."""
    found = os.environ.get("CC") or shutil.which("gcc") or shutil.which("cc")
    if not found:
        raise BenchError("no C compiler (gcc) on PATH")
    return found


def compile_many(jobs: list[list], workers: int = 2) -> None:
    """Run compiler command lines in parallel; the first failure is raised."""
    with cf.ThreadPoolExecutor(max_workers=workers) as ex:
        for fut in [ex.submit(run, j) for j in jobs]:
            fut.result()


def cc_version() -> str:
    """First line of ``cc --version`` (or why it could not be had)."""
    try:
        return run([cc(), "--version"]).stdout.splitlines()[0]
    except BenchError as e:
        return str(e)
