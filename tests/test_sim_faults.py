"""SIL faults: the cascade (compiled C laws) flown through the faults of
:mod:`firmware_sim.faults`, a few seeds each (the 20-seed campaign is
``python -m firmware_sim.faults config.toml``).

Every fault test checks that the flight raised nothing and logged no NaN. Recovery (back within
0.1 m of the reference and staying there, at least 2 s before the end) is asserted where it
is physically possible; where it is not, the test asserts what is true and says why; where it
is physically possible but the stack does not recover today, the recovery test is an
``xfail(strict=True)`` naming the cause, so a fix turns it into an XPASS failure that asks
for the marker to go.

Flights: the campaign's own (12 s of the helix, or of the hover; mid-flight faults at
4 +- 0.5 s, seeded), so a test's seeds are rows of the campaign's table. Seeds 0-2, plus, in an
xfail test, a seed that fails today when 0-2 happen not to.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from firmware_sim import faults as F, harness
from firmware_sim.faults import campaign as FC
from firmware_sim.world.plant import Plant
from firmware_sim.world.sensors import Sensors

SEEDS = (0, 1, 2)
DURATION = 12.0
ALL = {**F.FAULTS, **F.EXTRA}


@pytest.fixture(scope="module")
def laws(shipped_cfg, shipped_module):
    """The shipped config's C laws (compiled once per session by conftest)."""
    from mpcgen.runtime import laws_of_module
    return laws_of_module(shipped_module, shipped_cfg)


@pytest.fixture(scope="module")
def flights(shipped_cfg, laws):
    """``flights(name, scenario="helix", seeds=SEEDS, **fault changes)`` -> run records
    (cached, so a soundness test and a recovery test share their flights)."""
    cache: dict = {}

    def get(name, scenario="helix", seeds=SEEDS, **changes):
        key = (name, scenario, tuple(seeds), tuple(sorted(changes.items())))
        if key not in cache:
            f = dataclasses.replace(ALL[name], **changes)
            cache[key] = [F.run_one(shipped_cfg, f, laws, s, scenario=scenario,
                                    duration=DURATION) for s in seeds]
        return cache[key]

    return get


def sound(runs):
    """No exception, no NaN: the software survived, whatever the drone did."""
    for r in runs:
        assert r["exception"] is None, r.get("traceback")
        assert not r["nan"], f"{r['fault']} seed {r['seed']}: NaN in the log"
        assert r["status_rejected"] == 0 and r["status_max_iter"] == 0, r["statuses"]


def recovered(runs, worst=None):
    for r in runs:
        assert r["recovered"], (f"{r['fault']} seed {r['seed']}: not back within "
                                f"{F.RECOVERY_TOL} m (worst {r['worst_dev_m']:.3f} m, final "
                                f"{r['final_err_m']:.3f} m, crashed {r['crashed']})")
        if worst is not None:
            assert r["worst_dev_m"] < worst, (r["seed"], r["worst_dev_m"])


# ---------------------------------------------------------------------------------------------
# The injection itself
def test_skipping_law_applies_the_previous_plan():
    class Law:
        def __init__(self):
            self.k = 0

        def solve(self, x, w, ud):
            self.k += 1
            return np.array([100.0 * self.k]), 0

        @property
        def plan(self):
            return 100.0 * self.k + np.arange(4.0).reshape(4, 1)

    law = F.SkippingLaw(Law(), N=4, nu=1, first=2, count=5)
    got = [law.solve(None, None, None) for _ in range(8)]
    assert [float(u[0]) for u, _ in got] == [100, 200, 201, 202, 203, 203, 203, 300]
    assert [st for _, st in got] == [0, 0] + [F.SKIPPED] * 5 + [0]
    law2 = F.SkippingLaw(Law(), N=4, nu=1, first=1, count=2)
    law2.solve(None, None, None)
    law2.solve(None, None, None)  # skipped: move 1 of plan [100..103]
    assert law2.plan.ravel().tolist() == [101, 102, 103, 103]


def test_a_fault_flies_in_its_own_world(shipped_cfg):
    """The faulty plant and sensors are built by the world the flight is given: nothing of
    the harness changes, and the log says which PWM clip it flew with."""
    _, inj = F.realize(shipped_cfg, F.FAULTS["motor_70"], 0)
    world = F.fault_world(inj, pwm_max=7.0)
    plant = world.plant(shipped_cfg)
    sensors = world.sensors(shipped_cfg.sim, np.random.default_rng(0), noise=False)
    assert isinstance(plant, F.FaultyPlant) and plant.injection is inj
    assert isinstance(sensors, F.FaultySensors) and sensors.injection is inj
    assert world.pwm_max == 7.0 and F.fault_world(inj).pwm_max == harness.PWM_MAX == 1.0
    before = dict(vars(harness))
    log, _, _ = F.fly_fault(shipped_cfg, F.FAULTS["motor_70"], {}, seed=0, duration=0.5,
                            controller="piv_stock", pwm_max=float("inf"))
    assert log.pwm_max == float("inf") and np.max(log.columns["pwm1"]) > 0
    assert vars(harness) == before
    assert harness.fly.__kwdefaults__["world"] is harness.WORLD
    assert (harness.WORLD.plant, harness.WORLD.sensors) == (Plant.from_config, Sensors)


def test_mocap_loss_freezes_the_measurement(shipped_cfg):
    sim = shipped_cfg.sim
    for mode in ("stale", "drop"):
        f = F.Fault("loss", "mocap_loss", 0.1, at=0.051, jitter=0.0, mode=mode)
        _, inj = F.realize(shipped_cfg, f, 0)
        s = F.FaultySensors(sim, np.random.default_rng(0), noise=False, injection=inj)
        x = np.zeros(17)
        s.reset(x, 16.0)
        every = s.mocap_every
        seen = []
        for k in s.mocap_ticks(0, int(round(0.3 / sim.physics_dt))):
            x = x.copy()
            x[0] = 1.0 * k * sim.physics_dt  # flying at 1 m/s in x
            s.mocap(x, k)
            seen.append((k * sim.physics_dt, s.pos[0], s.vel[0]))
        t, px, vx = map(np.array, zip(*seen))
        lost = (t >= inj.loss[0]) & (t < inj.loss[1])
        assert inj.lost == lost.sum() == 12  # 0.1 s at 120 Hz
        assert s.missed == (12 if mode == "drop" else 0)  # a dropped frame is missed
        assert np.all(px[lost] == px[np.flatnonzero(lost)[0] - 1])  # frozen at the last sample
        if mode == "stale":
            assert vx[lost][-1] < 0.01  # zero differences: the estimate decays
        else:
            assert np.all(vx[lost] == vx[np.flatnonzero(lost)[0] - 1])  # estimate holds
        assert px[-1] == pytest.approx(t[-1]) and every == 5


def test_realized_faults_are_what_they_say(shipped_cfg):
    cfg = shipped_cfg
    plant = Plant.from_config(cfg)
    _, inj = F.realize(cfg, F.FAULTS["battery_14.4"], 0)
    x = plant.hover_state(np.zeros(3), soc=inj.soc_sag)
    assert plant.battery(x)[1] == pytest.approx(14.4, abs=1e-6)
    for seed in range(5):
        _, inj = F.realize(cfg, F.FAULTS["tilt_30"], seed)
        phi, theta, _ = inj.tilt
        assert math.degrees(math.acos(math.cos(phi) * math.cos(theta))) == pytest.approx(30.0)
    c2, _ = F.realize(cfg, F.FAULTS["delay_50"], 0)
    assert c2.sim.mocap_latency == pytest.approx(cfg.sim.mocap_latency + 0.05)
    assert c2.sim.deadline_policy == "count"
    c2, _ = F.realize(cfg, F.FAULTS["imu_noise_10"], 0)
    assert c2.sim.imu_rate_noise == pytest.approx(10 * cfg.sim.imu_rate_noise)
    _, inj = F.realize(cfg, F.FAULTS["skip_3"], 0)
    assert inj.skip_first == {n: math.ceil(inj.onset / s.Ts - 1e-9)
                              for n, s in cfg.controllers.items()}
    motors = {F.realize(cfg, F.FAULTS["motor_70"], s)[1].motor for s in range(20)}
    assert motors == {0, 1, 2, 3}


def test_faulty_plant_weakens_a_motor_and_sags_the_battery(shipped_cfg):
    cfg = shipped_cfg
    ref = Plant.from_config(cfg)
    for name in ("motor_70", "battery_14.4"):
        _, inj = F.realize(cfg, F.FAULTS[name], 3)
        p = F.FaultyPlant.from_config(cfg, inj)
        x0 = p.hover_state(np.zeros(3))
        p.x, ref.x = x0.copy(), x0.copy()
        pwm = np.full(4, 0.7)
        # the faults act from the first run() that starts at or after the onset, and the sag
        # moves at each run(): as in the harness, which integrates one loop period (<= 25 ms)
        # per call
        for n in [math.ceil(inj.onset / p.dt)] + [15] * 80:
            p.run(pwm, np.zeros((n, 3)))
            ref.run(pwm, np.zeros((n, 3)))
        f, f_ref = p.x[12:16], ref.x[12:16]
        if name == "motor_70":
            others = np.delete(f, inj.motor)  # (a weak motor draws less: V and all f rise a bit)
            assert f[inj.motor] == pytest.approx(0.7 * others[0], rel=1e-6)
            assert others == pytest.approx(others[0]) and others[0] > f_ref[0]
        else:
            assert p.x[16] <= inj.soc_sag + 1e-12 and ref.x[16] > 0.97
            assert p.battery()[1] < 14.6 < ref.battery()[1]


@pytest.mark.slow
def test_cli_writes_the_table(tmp_path, shipped_cfg, root):
    out = tmp_path / "out"
    rc = FC.main([str(root / "config.toml"), "--seeds", "2", "--faults", "none,skip_3",
                 "--out", str(out), "--build-dir", str(tmp_path / "build"), "--quiet"])
    assert rc == 0
    md = (out / "faults.md").read_text()
    assert "| none |" in md and "| skip_3 |" in md
    import json
    res = json.loads((out / "faults.json").read_text())
    assert res["faults"]["skip_3"]["summary"]["runs"] == 2
    assert res["faults"]["skip_3"]["summary"]["status_skipped"] == 2 * 3 * 3
    assert res["settings"]["workers"] == 2  # the default: Dask tasks on 2 local workers
    # the same flights flown in this process give the same records (host timing aside)
    here = FC.run_campaign(shipped_cfg, [F.FAULTS["none"], F.FAULTS["skip_3"]], range(2),
                           workers=1, build_dir=tmp_path / "build-here")
    timing = ("wall_s", "deadline_misses")

    def untimed(runs):
        return [{k: v for k, v in r.items() if k not in timing} for r in runs]

    for name in ("none", "skip_3"):
        assert untimed(res["faults"][name]["runs"]) == json.loads(json.dumps(
            untimed(here["faults"][name]["runs"]), default=FC._json_default))
    assert FC.main([str(root / "config.toml"), "--faults", "nope"]) == 2


# ---------------------------------------------------------------------------------------------
# One test per fault
@pytest.mark.slow
def test_no_fault(flights):
    runs = flights("none")
    sound(runs)
    recovered(runs, worst=0.15)  # the helix starts at rest behind a moving reference: ~0.12 m


@pytest.mark.slow
def test_mocap_loss_in_hover_recovers(flights):
    runs = flights("mocap_loss_0.5", scenario="hover")
    sound(runs)
    for r in runs:
        assert r["mocap_lost"] == 60  # 0.5 s at 120 Hz
    # the stale position makes the x-y MPC lean against a drift it does not see: up to ~0.35 m
    recovered(runs, worst=0.5)


@pytest.mark.slow
def test_long_mocap_loss_in_hover_is_sound(flights):
    runs = flights("mocap_loss_2", scenario="hover", seeds=SEEDS + (4,))
    sound(runs)
    for r in runs:
        assert r["mocap_lost"] == 240


@pytest.mark.slow
def test_long_mocap_loss_in_hover_recovers(flights):
    recovered(flights("mocap_loss_2", scenario="hover", seeds=SEEDS + (4,)))


@pytest.mark.parametrize("name", ["mocap_loss_0.5", "mocap_loss_2"])
@pytest.mark.slow
def test_mocap_loss_on_the_helix_is_sound(flights, name):
    sound(flights(name))


@pytest.mark.slow
def test_mocap_loss_on_the_helix_recovers(flights):
    # 0.5 s: flown through on the accelerometer-fused estimate, no hold
    runs = flights("mocap_loss_0.5")
    recovered(runs, worst=0.1)
    for r in runs:
        assert r["frames_rejected"] == 0


@pytest.mark.slow
def test_long_mocap_loss_on_the_helix_holds_and_rejoins(flights):
    # 2 s: the estimate's std passes max_std, the stack holds the estimated position while the
    # trajectory moves on (so the distance to it grows, to ~0.7 m), then blends back on
    recovered(flights("mocap_loss_2"), worst=1.0)


@pytest.mark.parametrize("name", ["delay_20", "delay_50"])
@pytest.mark.slow
def test_mocap_delay_recovers(flights, name):
    runs = flights(name)
    sound(runs)
    recovered(runs, worst=0.15)


@pytest.mark.parametrize("name", ["delay_100", "delay_150"])
@pytest.mark.slow
def test_known_mocap_delay_is_compensated(flights, name):
    # the observers predict the delayed frames forward over the inputs applied since (the
    # latency is known: the stack sets it from sim.mocap_latency), and the yaw is carried over
    # it by the gyro; without that, 150 ms is far beyond the loops' delay margin and crashes
    runs = flights(name)
    sound(runs)
    recovered(runs, worst=0.5)


@pytest.mark.parametrize("name", ["mocap_glitch", "mocap_nan", "accel_bias"])
@pytest.mark.slow
def test_sensor_faults_recover(flights, name):
    runs = flights(name)
    sound(runs)
    # the helix starts ~0.12 m behind its reference; an accelerometer bias adds a few cm until
    # the observers have learnt it
    recovered(runs, worst=0.15 if name != "accel_bias" else 0.25)
    if name == "mocap_glitch":  # every 1 m jump is gated out
        assert all(r["frames_gated"] >= 1 for r in runs)
    if name == "mocap_nan":  # every NaN frame is rejected by the C and predicted through
        assert all(r["frames_rejected"] >= r["mocap_lost"] > 0 for r in runs)


@pytest.mark.parametrize("n", [1, 3, 10])
@pytest.mark.slow
def test_skipped_solves_recover(flights, n):
    runs = flights(f"skip_{n}")
    sound(runs)
    for r in runs:
        assert r["status_skipped"] == 3 * n  # every loop skipped n solves in a row
    recovered(runs, worst=0.3)


@pytest.mark.slow
def test_motor_at_70_percent(flights):
    # PWM 1.0 gives thrust_max (8.5 N) at full charge, so a 70 % motor still has ~5.9 N, above
    # its hover share m g / 4 = 3.69 N: the drone keeps flying, and the observers estimate the
    # constant torque and thrust deficit as input loads, so no offset is left.
    runs = flights("motor_70")
    sound(runs)
    recovered(runs, worst=0.4)


@pytest.mark.slow
def test_motor_at_90_percent_recovers(flights):
    # ... while a 90 % motor (4.3 N available) is recoverable, and recovers
    runs = flights("motor_90")
    sound(runs)
    recovered(runs, worst=0.15)


@pytest.mark.slow
def test_battery_sag_is_sound(flights):
    runs = flights("battery_14.4")
    sound(runs)
    for r in runs:  # 14.4 V at hover: the compensation raises PWM, which stays below the clip
        assert r["pwm_max"] < 1.0, r["pwm_max"]


@pytest.mark.slow
def test_battery_sag_recovers(flights):
    recovered(flights("battery_14.4"))


@pytest.mark.slow
def test_initial_tilt_is_sound(flights):
    sound(flights("tilt_30"))


@pytest.mark.slow
def test_initial_tilt_recovers(flights):
    recovered(flights("tilt_30"))


@pytest.mark.slow
def test_imu_noise_recovers(flights):
    runs = flights("imu_noise_5")
    sound(runs)
    recovered(runs, worst=0.15)


@pytest.mark.slow
def test_heavy_imu_noise_is_sound(flights):
    sound(flights("imu_noise_10"))


@pytest.mark.slow
def test_heavy_imu_noise_recovers(flights):
    recovered(flights("imu_noise_10"))


@pytest.mark.slow
def test_imu_bias_recovers(flights):
    runs = flights("imu_bias")
    sound(runs)
    recovered(runs, worst=0.15)
