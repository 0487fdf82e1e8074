"""The results table ``DIR/flights.csv``: one row per (flight, controller), appended and flushed
as each result arrives; read back typed, a torn last line (an interrupted write) ignored."""

from __future__ import annotations

import csv
import os
from pathlib import Path
from typing import Iterable

import numpy as np

from firmware_sim.campaign.params import CampaignError

INT_COLUMNS = ("flight", "seed", "deadline_misses")
STR_COLUMNS = ("controller", "status")
RESULTS = "flights.csv"


def cell(v) -> str:
    """The CSV text of a value (floats as their repr: they read back exactly)."""
    if v is None:
        return ""
    if isinstance(v, (bool, np.bool_)):
        return str(bool(v))
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        return repr(float(v))
    return str(v)


def _parse_cell(col: str, s: str):
    if s == "":
        return None
    if col in STR_COLUMNS:
        return s
    if col in INT_COLUMNS:
        return int(s)
    return float(s)


def read_rows(path: Path) -> list[dict]:
    """Rows of a results CSV (typed); a torn last line (an interrupted write) is ignored."""
    path = Path(path)
    if not path.exists():
        return []
    with open(path, newline="", encoding="utf-8") as f:
        text = f.read()
    if not text.endswith("\n"):
        text = text[: text.rfind("\n") + 1]
    lines = list(csv.reader(text.splitlines()))
    if not lines:
        return []
    header, out = lines[0], []
    for n, r in enumerate(lines[1:], start=2):
        if len(r) != len(header):
            continue
        try:
            out.append({c: _parse_cell(c, s) for c, s in zip(header, r)})
        except ValueError:
            bad = next(c for c, s in zip(header, r) if not _parses(c, s))
            raise CampaignError(f"{path}: line {n}: {bad} = {r[header.index(bad)]!r} is not a "
                                "number: the table is damaged (fix or remove that line)") from None
    return out


def _parses(col: str, s: str) -> bool:
    try:
        _parse_cell(col, s)
        return True
    except ValueError:
        return False


class ResultsTable:
    """``DIR/flights.csv``, appended one flushed row at a time."""

    def __init__(self, path: Path, columns: list[str]):
        self.path, self.columns = Path(path), columns
        if self.path.exists():
            with open(self.path, "rb+") as f:  # cut a torn last line left by an interruption
                data = f.read()
                if data and not data.endswith(b"\n"):
                    f.truncate(data.rfind(b"\n") + 1)
            with open(self.path, newline="", encoding="utf-8") as f:
                header = next(csv.reader(f), None)
            if header is None:
                self.path.unlink()
            elif header != columns:
                raise CampaignError(f"{self.path}: its columns {header} are not this campaign's "
                                    f"{columns}; use another --out")
        new = not self.path.exists()
        self.f = open(self.path, "a", newline="", encoding="utf-8")
        self.w = csv.writer(self.f)
        if new:
            self.w.writerow(columns)
            self._flush()

    def _flush(self) -> None:
        self.f.flush()
        os.fsync(self.f.fileno())

    def append(self, row: dict) -> None:
        self.w.writerow([cell(row.get(c)) for c in self.columns])
        self._flush()

    def close(self) -> None:
        self.f.close()


def latest(rows: Iterable[dict]) -> dict[tuple[int, str], dict]:
    """Rows by (flight, controller); a later row (a retried flight) replaces an earlier one."""
    out = {}
    for r in rows:
        out[(r["flight"], r["controller"])] = r
    return out


def is_error(row: dict) -> bool:
    """Whether a row is an error (a flight that raised, or whose worker died)."""
    return str(row.get("status") or "").startswith("error")


