"""Running a campaign into its directory: the settings check (``DIR/campaign.json``: a rerun with
other settings is refused), the lock, the flights not yet in the table (resume), the progress
bar, and the record of each run that flew something."""

from __future__ import annotations

import contextlib
import json
import math
import os
import time
from pathlib import Path
from typing import Iterable, Sequence

from firmware_sim.campaign.executors import run_dask, run_serial
from firmware_sim.campaign.flight import CampaignJob
from firmware_sim.campaign.params import CampaignError
from firmware_sim.campaign.spec import CampaignSpec
from firmware_sim.campaign.table import RESULTS, ResultsTable, is_error, latest, read_rows
from mpcgen.progress import bar

META = "campaign.json"


class CampaignProgress:
    """Flights done / failed and the running worst case (a :func:`mpcgen.progress.bar`)."""

    def __init__(self, total: int, done: int = 0, quiet: bool = False):
        self.total, self.done, self.start_done, self.failed = total, done, done, 0
        self.worst: tuple[float, int, str] | None = None
        self.bar = bar(total, "campaign", unit="flight", quiet=quiet, initial=done)

    def __call__(self, row: dict) -> None:
        """Count one finished flight (a results row)."""
        self.done += 1
        if row.get("status") != "ok":
            self.failed += 1
        r = row.get("rmse_xyz")
        if r is not None and (self.worst is None or r > self.worst[0] or
                              (math.isnan(self.worst[0]) and not math.isnan(r))):
            self.worst = (r, row["flight"], row["controller"])
        worst = "-" if self.worst is None else f"{self.worst[0]:.3f} m (#{self.worst[1]} {self.worst[2]})"
        self.bar.set_postfix_str(f"failed {self.failed}, worst RMSE {worst}", refresh=False)
        self.bar.update(1)
        if self.done >= self.total:
            self.bar.close()


def _check_meta(spec: CampaignSpec, out: Path) -> None:
    meta = out / META
    ident = spec.identity()
    if meta.exists():
        try:
            old = json.loads(meta.read_text())
            if not isinstance(old, dict):
                raise ValueError("not a JSON object")
        except (ValueError, UnicodeDecodeError) as e:
            raise CampaignError(f"{meta} is damaged ({e}): it is not the settings of a campaign; "
                                "move it away, or use another --out") from None
        old_ident = old.get("identity", {})
        diff = sorted(k for k in set(ident) | set(old_ident) if ident.get(k) != old_ident.get(k))
        if diff:
            shown = ", ".join(f"{k}: {old_ident.get(k)!r} there, {ident.get(k)!r} now" for k in diff)
            raise CampaignError(f"{out} holds a campaign with other settings ({shown}); "
                                "use another --out to start a new one")
    else:
        tmp = meta.with_name(f".{META}.tmp")  # written whole, then renamed: never torn
        tmp.write_text(json.dumps({"identity": ident, "columns": spec.columns,
                                   "config": spec.config_arg}, indent=2) + "\n")
        os.replace(tmp, meta)


def run_campaign(spec: CampaignSpec, out: str | Path, flights: Iterable[int] | int,
                 controllers: Sequence[str] = ("mpc", "piv_stock"), *, workers: int = 0,
                 scheduler: str | None = None, retries: int = 3, retry_errors: bool = False,
                 quiet: bool = True, batch: int = 1, job: type[CampaignJob] = CampaignJob
                 ) -> list[dict]:
    """Fly the flights not yet in ``out/flights.csv`` and return the rows of the selection
    (flights x controllers), read back from the table, in flight then controller order.

    ``workers=0`` (and no ``scheduler``) flies in this process, without Dask; otherwise each
    Dask task flies ``batch`` consecutive (flight, controller) pairs (the rows are the same).
    ``job`` flies them (a :class:`~.flight.CampaignJob` of ``spec``; tests give a subclass)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    flights = list(range(flights)) if isinstance(flights, int) else list(flights)
    with exclusive(out):
        _check_meta(spec, out)
        _fly_missing(job(spec), out, flights, controllers, workers, scheduler, retries,
                     retry_errors, quiet, batch)
    have = latest(read_rows(out / RESULTS))
    return [have[(i, c)] for i in flights for c in controllers if (i, c) in have]


@contextlib.contextmanager
def exclusive(out: Path):
    """Hold ``out/.lock``: two campaigns appending to one table would interleave rows."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX: no lock
        yield
        return
    with open(out / ".lock", "w") as f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise CampaignError(f"another campaign is running in {out}") from None
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def _fly_missing(job: CampaignJob, out, flights, controllers, workers, scheduler, retries,
                 retry_errors, quiet, batch=1) -> None:
    table = ResultsTable(out / RESULTS, job.spec.columns)
    t0, started = time.monotonic(), time.strftime("%Y-%m-%d %H:%M:%S")
    todo: list = []
    try:
        have = latest(read_rows(table.path))
        todo = [(i, c) for i in flights for c in controllers
                if (i, c) not in have or (retry_errors and is_error(have[(i, c)]))]
        total = len(flights) * len(controllers)
        progress = CampaignProgress(total, total - len(todo), quiet)

        def on_row(row: dict) -> None:
            table.append(row)
            progress(row)

        if todo:
            if workers == 0 and not scheduler:
                run_serial(job, todo, on_row)
            else:
                run_dask(job, todo, on_row, workers, scheduler, retries, batch)
    finally:
        table.close()
        if todo:  # the runs that flew something, for the report
            meta = json.loads((out / META).read_text())
            meta.setdefault("runs", []).append({
                "started": started, "elapsed_s": round(time.monotonic() - t0, 2),
                "flights_flown": progress.done - progress.start_done, "of": len(todo),
                "workers": None if scheduler else workers, "scheduler": scheduler})
            (out / META).write_text(json.dumps(meta, indent=2) + "\n")


