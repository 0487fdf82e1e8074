"""``mpcgen campaign``: robustness campaigns of SIL flights over uncertain plant parameters.

A campaign flies K flights of one scenario. Flight ``i`` has its own noise seed and its own
sampled plant parameters, both derived from ``(campaign seed, i)`` alone, so the same flight
gets the same numbers whatever the scheduling, the number of workers or the order the flights
finish in. Each selected controller flies every flight (a paired comparison: same parameters,
same seed). **The plant varies; the controllers keep their nominal model**: the flight
controller is built from the config as written, the plant (and the world around it: sensing
latency, wind, sensor noise) from a copy with the sampled values.

Parameters (``--vary NAME=RANGE,...``; unvaried ones stay nominal):

========== ========= ================================================================
name       unit      what it changes
========== ========= ================================================================
mass       kg        ``vehicle.mass`` of the plant
inertia    x nominal all three axes of ``vehicle.inertia``, one common factor
wind       N         peak of the gust (``sim.gust_force``); any wind > 0 turns the gust
                     on for any scenario. The gust blows over ``sim.gust_intervals``
                     (7.005-23 s), so a flight shorter than 7 s sees none
wind_dir   deg       direction of the gust in the x-y plane (``sim.gust_direction_deg``)
latency    s         motion-capture latency (``sim.mocap_latency``, rounded to physics ticks)
noise      x nominal all sensor noise levels (mocap, IMU angles and rates)
battery    soc       state of charge at take-off (``sim.battery_soc0``)
motor_tau  s         rotor time constant (``vehicle.motor_tau``)
drag       x nominal translational and rotational drag
========== ========= ================================================================

RANGE is ``±P%`` (or ``+-P%``: nominal times a factor uniform in [1-P/100, 1+P/100]),
``A..B`` with an optional unit (uniform in [A, B], e.g. ``0..4N``, ``0..0.1s``), ``A%..B%``
(a factor of the nominal) or one value (fixed). Each parameter has its own random stream,
seeded from ``(seed, flight, name)``: adding a parameter does not move the others.

Execution (:mod:`.executors`, the one executor the fault campaign flies by too): Dask tasks,
one per (flight, controller), or ``--batch B`` consecutive pairs per task, on a
``LocalCluster`` of ``--workers`` processes or the cluster of ``--scheduler ADDRESS``;
``--workers 0`` flies in this process without Dask. A process keeps its laws for all its
flights and re-initialises them before every flight (:mod:`.laws`), so a row does not depend
on the batch it was flown in. A worker that dies is restarted and its task retried up to
``--retries`` times; a flight that still fails is an error row. How the campaign scales on a
host: ``tools/campaign_scaling.py``.

Results (``DIR/flights.csv``): one row per (flight, controller), appended and flushed as each
result arrives. A flight that raises is a row whose status is ``"error: ..."``; one that
leaves the finite range, touches the ground or strays more than ``--diverge-m`` from the
reference is ``"diverged"``; otherwise ``"ok"``. Rerunning with the same DIR skips the
flights it already holds (resume; ``--retry-errors`` flies error rows again);
``DIR/campaign.json`` records the settings and a rerun with other settings is refused.

Reproducibility: the deadline policy defaults to ``"count"`` here (misses are counted, every
command applied on time), so that a flight's trajectory does not depend on how loaded the
host is; ``--deadline-policy late`` folds host timing in (as ``mpcgen sim`` does) at the
price of exactly reproducible rows. ``deadline_misses`` and ``wall_s`` are host timing
either way (:data:`TIMING_COLUMNS`).

Report (``DIR/report.md``, ``DIR/summary.json``, ``DIR/hist.png``,
``DIR/rmse_vs_params.png``): success rate, RMSE percentiles, the worst flights with the
command that replays each alone (``--only I``: flies flight I in this process and writes its
row to ``replay.csv``, its time series and a plot).

Modules by job: :mod:`.params` (the parameters and ``--vary``), :mod:`.spec` (the settings and
what a flight derives from them), :mod:`.laws` (the per-process laws), :mod:`.flight` (one
flight's row), :mod:`.executors`, :mod:`.table` (``flights.csv``), :mod:`.runner` (resume,
lock, progress), :mod:`.report` and :mod:`.plots`, :mod:`.cli`.
"""

from firmware_sim.campaign.cli import CONTROLLER_CHOICES, add_arguments, main
from firmware_sim.campaign.executors import DASK_QUIET, batches, run_dask, run_serial, scheduler_address
from firmware_sim.campaign.flight import CampaignJob, base_row, error_row, flight_metrics, fly_flight, fly_one
from firmware_sim.campaign.params import PARAMS, CampaignError, Param, Variation, parse_vary, vary_text
from firmware_sim.campaign.report import (
    PERCENTILES,
    campaign_command,
    replay_command,
    stats,
    summary_table,
    worst_flights,
    write_report,
)
from firmware_sim.campaign.runner import META, CampaignProgress, run_campaign
from firmware_sim.campaign.spec import (
    METRIC_COLUMNS,
    TIMING_COLUMNS,
    CampaignSpec,
    flight_scenario,
    flight_seed,
    make_spec,
    plant_config,
    sample,
)
from firmware_sim.campaign.table import INT_COLUMNS, RESULTS, STR_COLUMNS, ResultsTable, is_error, latest, read_rows

__all__ = [
    "CONTROLLER_CHOICES", "DASK_QUIET", "INT_COLUMNS", "META", "METRIC_COLUMNS", "PARAMS",
    "PERCENTILES", "RESULTS", "STR_COLUMNS", "TIMING_COLUMNS", "CampaignError", "CampaignJob",
    "CampaignProgress", "CampaignSpec", "Param", "ResultsTable", "Variation", "add_arguments",
    "base_row", "batches", "campaign_command", "error_row", "flight_metrics", "flight_scenario",
    "flight_seed", "fly_flight", "fly_one", "is_error", "latest", "main", "make_spec",
    "parse_vary", "plant_config", "read_rows", "replay_command", "run_campaign", "run_dask",
    "run_serial", "sample", "scheduler_address", "stats", "summary_table", "vary_text",
    "worst_flights", "write_report",
]
