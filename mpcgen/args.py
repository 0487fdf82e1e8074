"""The argument types and usage errors of the command line.

Every subcommand (``mpcgen sim``, ``bench``, ``campaign``, ``faults``, ``targets``) parses its
options with these, without importing :mod:`mpcgen.cli`.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path


class UsageError(Exception):
    """A bad argument or path on the command line: printed as one line, exit 2."""


def out_dir(path: str | Path, option: str) -> Path:
    """``path`` as an output directory, created if missing; a path that is a file, or under
    one, or cannot be created is a :class:`UsageError`."""
    p = Path(path)
    for q in [p, *p.parents]:
        if q.exists() and not q.is_dir():
            raise UsageError(f"{option} {path}: {q} is a file, not a directory")
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UsageError(f"{option} {path}: {e.strerror or e}") from None
    return p


def _int_at_least(text: str, minimum: int, what: str) -> int:
    """``text`` as an integer >= ``minimum``, else an argparse type error naming ``what``."""
    try:
        v = int(text)
    except ValueError:
        v = minimum - 1
    if v < minimum:
        raise argparse.ArgumentTypeError(f"{text!r}: expected {what}")
    return v


def seed_arg(text: str) -> int:
    """An argparse type: a seed >= 0 (numpy's generators take no negative seed)."""
    return _int_at_least(text, 0, "an integer seed >= 0")


MAX_FLIGHTS = 100_000  # campaign --flights; faults: seeds times faults (the rows are kept in memory)
MAX_SEEDS = 10_000  # faults --seeds (per fault)


def max_workers() -> int:
    """The most local worker processes a campaign starts: twice the cores of this host
    (999 workers on 2 cores hung the host)."""
    return 2 * (os.cpu_count() or 1)


def count_arg(text: str) -> int:
    """An argparse type: a whole number >= 1."""
    return _int_at_least(text, 1, "a whole number >= 1")


MAX_SAMPLES = 1_000_000  # check --samples: the instances are drawn at once (tens of MB at this bound)
MAX_CERTIFY = 10_000_000  # check --max-regions, --certify-seconds (115 days)


def bounded_count(limit: int):
    """An argparse type: a whole number in [1, ``limit``]."""
    def parse(text: str) -> int:
        v = count_arg(text)
        if v > limit:
            raise argparse.ArgumentTypeError(f"{text!r}: expected a whole number in [1, {limit}]")
        return v
    return parse
