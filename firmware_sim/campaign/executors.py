"""The campaigns' one executor: the items of a job (a campaign's (flight, controller) pairs, the
fault catalogue's (fault, seed) pairs) flown in this process (:func:`run_serial`) or as Dask
tasks (:func:`run_dask`), each result handed to ``on_row`` as it arrives.

A job (:class:`Job`) is a picklable object that flies one item into a row (a dict) and never
raises for a failing flight, names the row of an item whose task was lost, and can build its
C laws in this process for local workers (:meth:`Job.prepared`).

Dask: by default a ``LocalCluster`` of ``workers`` processes with one thread each; ``scheduler``
uses an existing cluster instead (its workers need mpcgen installed and a C compiler). For a
local cluster this process builds the C laws once, while the workers start, and the workers
load that build. Dask's statistical profiler is off and its periodic checks are slowed
(:data:`DASK_QUIET`): with as many workers as cores, their cycles are taken from the flights.
A worker that dies (a crash in C, the OOM killer) is restarted by its nanny and the task
retried up to ``retries`` times; a batch that still fails is flown again one item per task,
and a single item that still fails is the job's error row.
"""

from __future__ import annotations

import argparse
import re
import threading
from typing import Callable, Protocol, Sequence

from firmware_sim.campaign.params import CampaignError


class Job(Protocol):
    """What the executors fly."""

    def fly(self, item) -> dict:
        """The row of one item (a failing flight is a row, never an exception)."""

    def error_row(self, item, e: BaseException) -> dict:
        """The row of an item whose task failed with ``e`` (its worker died)."""

    def task_name(self, item) -> str:
        """A readable name of the item's task."""

    def prepared(self, items: Sequence) -> "Job":
        """The job with its C laws built in this process for local workers (or itself)."""


def fly_items(job: Job, items: Sequence) -> list[dict]:
    """The Dask task: the rows of several items, in order."""
    return [job.fly(item) for item in items]


def batches(todo: Sequence, size: int) -> list[list]:
    """``todo`` in consecutive batches of ``size`` (the last one shorter)."""
    if size < 1:
        raise CampaignError(f"--batch: {size}, expected a number of flights >= 1")
    return [list(todo[k:k + size]) for k in range(0, len(todo), size)]


def run_serial(job: Job, todo: Sequence, on_row: Callable[[dict], None]) -> None:
    """Fly ``todo`` in this process, in order."""
    for item in todo:
        on_row(job.fly(item))


# Dask's own periodic work, slowed down: on a machine with as many cores as workers, every
# cycle the scheduler, the nannies and the workers' event loops spend is taken from a flight
# (measured: docs/campaigns.md, "Scaling"). The statistical profiler samples the flight's
# thread every 10 ms by default, the event-loop health check ticks every 20 ms, the system
# monitor every 500 ms.
DASK_QUIET = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.tick.interval": "1s",
    "distributed.admin.tick.limit": "30s",
    "distributed.admin.system-monitor.interval": "5s",
    "distributed.admin.system-monitor.disk": False,
    "distributed.worker.memory.monitor-interval": "1s",
}


class _Background:
    """``fn(*args)`` in a thread; :meth:`result` is its value, or None if it raised."""

    def __init__(self, fn, *args):
        self._value = None
        self._thread = threading.Thread(target=self._run, args=(fn, args), daemon=True)
        self._thread.start()

    def _run(self, fn, args) -> None:
        try:
            self._value = fn(*args)
        except Exception:  # the workers build again and report the error
            self._value = None

    def result(self):
        self._thread.join()
        return self._value


SCHEDULER_TIMEOUT_S = 10


def _connect(Client, scheduler: str):
    """A client of the Dask scheduler at ``scheduler``; nothing answering like one within
    SCHEDULER_TIMEOUT_S (a closed port, another server) is a :class:`CampaignError`. The
    client is made in a thread with a deadline: against a server that accepts the connection
    and never answers, distributed's own timeout does not end the handshake."""
    import dask

    got: dict = {}

    def attempt():
        try:
            with dask.config.set({"distributed.comm.timeouts.connect": f"{SCHEDULER_TIMEOUT_S}s"}):
                got["client"] = Client(scheduler, timeout=f"{SCHEDULER_TIMEOUT_S}s")
        except Exception as e:  # reported below, in one line
            got["error"] = e

    t = threading.Thread(target=attempt, name="dask-connect", daemon=True)
    t.start()
    t.join(SCHEDULER_TIMEOUT_S + 2)
    if "client" in got:
        return got["client"]
    why = type(got["error"]).__name__ if "error" in got else "no answer"
    raise CampaignError(f"--scheduler {scheduler}: no Dask scheduler answered within "
                        f"{SCHEDULER_TIMEOUT_S} s ({why})")


def scheduler_address(text: str) -> str:
    """An argparse type: a Dask scheduler address, ``[PROTOCOL://]HOST:PORT``."""
    m = re.fullmatch(r"(?:(?:tcp|tls|ws|wss|ucx)://)?([^\s:/\[\]]+|\[[0-9a-fA-F:]+\]):(\d{1,5})", text)
    if not m or not 0 < int(m.group(2)) < 65536:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a Dask scheduler address, "
                                         "e.g. tcp://scheduler-host:8786")
    return text


def run_dask(job: Job, todo: Sequence, on_row: Callable[[dict], None], workers: int,
             scheduler: str | None = None, retries: int = 3, batch: int = 1,
             hint: str = "fly in this process with --workers 0") -> None:
    """Fly ``todo`` as Dask tasks of ``batch`` items each, on a local cluster of ``workers``
    processes or on the cluster of ``scheduler``; ``hint`` says how to do without Dask."""
    try:
        import dask
        from distributed import Client, LocalCluster, as_completed
    except ImportError as e:  # pragma: no cover - depends on the install
        raise CampaignError(f"the campaign needs Dask ({e}): pip install 'mpcgen[campaign]', "
                            f"or {hint}") from None
    import logging
    import uuid

    cluster = client = None
    settings = {"distributed.scheduler.allowed-failures": int(retries),
                # one task at a time per worker thread: a dying worker takes only its own
                # flight with it, and flights spread evenly
                "distributed.scheduler.worker-saturation": 1.0,
                **DASK_QUIET}
    build = None
    try:
        if not scheduler:  # build the laws once, here, while the workers start
            build = _Background(job.prepared, todo)
        with dask.config.set(settings):
            if scheduler:
                client = _connect(Client, scheduler)
            else:
                # dashboard on a free port (None means distributed's default :8787, which a
                # second campaign or a test worker on the same host already holds)
                cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                       dashboard_address=":0", silence_logs=logging.ERROR)
                client = Client(cluster)
        if build is not None:
            job = build.result() or job  # else the workers build (and report) it themselves
        tag = uuid.uuid4().hex[:8]
        futures = {}

        def submit(items: list) -> None:
            n = len(items)
            name = job.task_name(items[0])
            key = f"{name}-{tag}" if n == 1 else f"{name}-x{n}-{tag}"
            f = client.submit(fly_items, job, items, key=key, pure=False)
            futures[f] = items
            pending.add(f)

        pending = as_completed()
        for items in batches(todo, batch):
            submit(items)
        for f in pending:
            items = futures.pop(f)
            try:
                rows = f.result()
            except Exception as e:  # the worker died (KilledWorker) or the task was lost
                if len(items) > 1:  # fly them one by one: lose only the one that kills
                    for item in items:
                        submit([item])
                    f.release()
                    continue
                rows = [job.error_row(items[0], e)]
            for row in rows:
                on_row(row)
            f.release()
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
