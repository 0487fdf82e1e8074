"""The progress bars of the long commands (``mpcgen sim``, ``faults``, ``campaign``,
``bench``): tqdm bars on stderr, drawn only when stderr is a terminal (and not ``--quiet``),
so that logs and pipes get no redraws; and the closing line saying what a command wrote."""

from __future__ import annotations

import sys
from pathlib import Path

from tqdm import tqdm


def bar(total: float, desc: str, unit: str = "it", quiet: bool = False, initial: float = 0,
        **kw) -> tqdm:
    """A progress bar of ``total`` units; off with ``quiet`` or when stderr is no terminal."""
    return tqdm(total=total, desc=desc, unit=unit, initial=initial, file=sys.stderr,
                disable=True if quiet else None, dynamic_ncols=True, **kw)


class Fraction:
    """Forwards a flight's ``progress(fraction)`` callbacks to ``bar``, where the flight
    counts for ``weight`` units starting at ``bar``'s current count."""

    def __init__(self, bar_: tqdm, weight: float):
        self.bar, self.weight, self.base, self.done = bar_, float(weight), bar_.n, 0.0

    def __call__(self, frac: float) -> None:
        """Advance the bar to ``frac`` (0..1) of this flight."""
        target = min(max(float(frac), 0.0), 1.0) * self.weight
        if target > self.done:
            self.bar.update(target - self.done)
            self.done = target


def wrote(out: Path, files) -> str:
    """The closing line of a command: what it wrote, by kind, and where."""
    kinds: dict[str, list[str]] = {}
    for f in files:
        kinds.setdefault(Path(f).suffix.lstrip(".") or "file", []).append(Path(f).name)
    parts = [f"{len(v)} {k.upper()}" + (f" ({', '.join(v)})" if len(v) <= 3 else "")
             for k, v in sorted(kinds.items())]
    return f"wrote {', '.join(parts)} to {out}/"
