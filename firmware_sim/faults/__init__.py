"""Fault injection for the SIL harness: does the cascade survive real faults?

Each fault is a :class:`Fault` (a scenario option) flown on a short segment of a scenario
(default: the first 12 s of the helix) with many seeds. The faults of the campaign
(:data:`FAULTS`):

- ``mocap_loss_0.5`` / ``mocap_loss_2``: the motion-capture link fails for 0.5 s / 2 s
  mid-flight (the paper had a link error at 35 s). Mode ``"stale"`` (default): the stack keeps
  receiving the last sample (position and yaw frozen; the filtered-difference velocity sees
  zero differences and decays to 0); mode ``"drop"``: no samples arrive at all (position, yaw
  and velocity estimate all hold). Either way the first sample after the link returns is
  differenced against the last one before the loss over one mocap period, as the stack's
  estimator does; ``estimator="gap-aware"`` is a prototype fix that differences it over the
  true gap instead (a frame counter would tell the stack how many frames it missed).
- ``delay_20`` ... ``delay_150``: extra motion-capture latency (20 to 150 ms on top of
  ``sim.mocap_latency``) for the whole flight: position, yaw and the velocity estimate are late.
- ``skip_1`` / ``skip_3`` / ``skip_10``: 1, 3 or 10 consecutive solves of every loop are skipped
  mid-flight (all three loops from the same instant). A skipped solve applies the next move of
  the loop's previous plan (``law.plan``): the j-th skipped solve applies move j (the last
  move once past the horizon), and for the x-y loop the plan the attitude loop follows is the
  previous plan shifted by j moves. The status of a skipped solve is :data:`SKIPPED`.
- ``motor_70``: from mid-flight one motor (chosen by the seed) gives 70 % of its thrust at
  every PWM, including full PWM (a damaged propeller or a weak ESC).
- ``battery_14.4``: from mid-flight the battery sags over ``ramp`` (1 s) until its terminal
  voltage at hover is 14.4 V (3.6 V per cell; the charge is pulled down to match).
- ``tilt_30``: the flight starts tilted by 30 deg about a horizontal axis whose direction the
  seed chooses, at rest, rotors at hover thrust.
- ``imu_noise_5`` / ``imu_noise_10``: 5x / 10x the IMU's angle and rate noise, whole flight.
- ``imu_bias``: constant IMU biases for the whole flight: 1 deg on roll and on pitch and
  0.02 rad/s on each body rate, signs chosen by the seed.
- ``none``: the unfaulted flight, the baseline for the others.

:data:`EXTRA` holds variants that locate the limits (delay 75/90 ms, motor 80/90 %, tilt
20/25 deg) and separate causes (mocap loss with ``drop`` and with the gap-aware estimator).

Mid-flight faults start at ``at`` (4 s) plus a seeded offset in ``[-jitter, +jitter]`` (0.5 s),
so the seeds also spread the helix phase the fault hits. Everything random about a fault
(onset, motor, tilt axis, bias signs) comes from :func:`fault_rng`, apart from the harness's
sensor and wind noise: same seed, same flight.

How they are injected, without changing the harness, the plant, the sensors or the stack:
the control laws are wrapped (:class:`SkippingLaw`); settings go through a copy of the config
(latency, IMU noise, ``sim.deadline_policy``); the plant and the sensors are subclasses
(:class:`FaultyPlant`, :class:`FaultySensors`) built for one flight by the world the harness
flies it in (:func:`fault_world`, a :class:`~firmware_sim.harness.World`), so a flight here is
the harness's own ``fly()`` and nothing global changes (flights in threads do not interfere).
The faulty sensors are written in the sensors' public API (measure, deliver, repeat, miss).
The plant's faults act from the first ``run()`` call that starts at or after the onset (the
harness integrates one event, at most 25 ms, per call). With ``pwm_max`` (CLI ``--pwm-max``)
the world clips the PWM there instead: ``inf`` flies without the PWM clip, a diagnosis.

Metrics of a flight (:func:`flight_metrics`), with the error ``e(t)`` the 3-D distance between
the position and the reference: the worst ``e`` from the fault's onset (from the start for
faults present from t = 0; the helix starts at rest behind a moving reference, ~0.12 m); NaN
anywhere in the log; a ground contact (the harness ends the flight there: a crash); and
*recovery*: the flight is recovered when it is finite, did not crash, and from some time on
``e <= RECOVERY_TOL`` (0.1 m) until the end, that time being at least ``RECOVERY_HOLD`` (2 s)
before the end, and the onset too (a fault whose onset falls after the flight, or within its
last 2 s, is not recovered; ``mpcgen faults`` refuses a ``--duration`` that short).
The recovery time is that time minus the end of the fault (0 if ``e`` never
left the band after it).

CLI (:mod:`firmware_sim.faults.campaign`): ``mpcgen faults CONFIG [--seeds 20] [--out DIR]``
(or ``python -m firmware_sim.faults``) flies the campaign
with the compiled C laws (built once into a temporary directory), on ``--workers`` processes
(default 2), prints the markdown table and writes ``DIR/faults.md`` and ``DIR/faults.json``
(every run's numbers and the per-fault summaries). By default the flights use
``sim.deadline_policy = "count"`` (solve-time overruns are counted, not applied) so that a run
is reproducible and host load does not mix into the faults.

Modules: :mod:`.catalogue` (the faults), :mod:`.injection` (a fault realised for a seed),
:mod:`.wrappers` (the faulty plant, sensors and laws), :mod:`.flight` (flying and measuring).
"""

from firmware_sim.faults.catalogue import EXTRA, FAULTS, FROM_START, KINDS, SCENARIOS, SKIPPED, Fault
from firmware_sim.faults.flight import RECOVERY_HOLD, RECOVERY_TOL, flight_metrics, fly_fault, reset_laws, run_one
from firmware_sim.faults.injection import Injection, fault_rng, realize
from firmware_sim.faults.wrappers import FaultyPlant, FaultySensors, SkippingLaw, fault_world

__all__ = ["EXTRA", "FAULTS", "FROM_START", "KINDS", "RECOVERY_HOLD", "RECOVERY_TOL", "SCENARIOS",
           "SKIPPED", "Fault", "FaultyPlant", "FaultySensors", "Injection", "SkippingLaw",
           "fault_rng", "fault_world", "flight_metrics", "fly_fault", "realize", "reset_laws",
           "run_one"]
