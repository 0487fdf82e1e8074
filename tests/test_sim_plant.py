"""Plant, mixer, battery and sensors of the SIL harness, against independent computations."""

import dataclasses

import numpy as np
import pytest

from firmware_sim.harness import actuator_chain
from firmware_sim.world.plant import Plant, dynamics
from firmware_sim.world.sensors import Sensors
from mpcgen.config import SimSettings, Vehicle

V = Vehicle()


@pytest.fixture(scope="module")
def plant():
    return Plant(V, SimSettings())


def test_mixer_round_trip_against_pwm_map(plant):
    P = plant.params
    T_m = np.array(V.pwm_map)
    rng = np.random.default_rng(1)
    for _ in range(5):
        U = np.array([14.7, 0.1, -0.2, 0.02]) + rng.normal(0, 0.1, 4)
        f = P.F1 * (T_m @ U)  # thrusts T_m asks for
        assert np.allclose(P.mixer @ f, U, atol=1e-12)
    # independent geometry: arms and layout of the X frame the PWM map implies
    assert P.F1 == pytest.approx(5.112, abs=1e-3)  # PWM 1.0 ~ 5.11 N per motor
    f = np.array([1.0, 2.0, 3.0, 4.0])  # M1 rear-right, M2 front-right, M3 rear-left, M4 front-left
    U = P.mixer @ f
    assert U[0] == pytest.approx(10.0)
    assert U[1] == pytest.approx(0.1068 * (f[2] + f[3] - f[0] - f[1]), rel=1e-3)
    assert U[2] == pytest.approx(0.0879 * (f[0] + f[2] - f[1] - f[3]), rel=1e-3)


def test_hover_equilibrium(plant):
    P = plant.params
    x = plant.hover_state([0.3, -0.2, 1.0])
    # independent check: each rotor carries m g / 4
    assert np.sum(x[12:16]) == pytest.approx(V.mass * V.g)
    _, volt = plant.battery(x)
    U = np.array([V.mass * V.g, 0, 0, 0])
    pwm = actuator_chain(np.array(V.pwm_map), U, volt, P.v_nom, P.thrust_exponent, True)
    xdot = np.asarray(dynamics(P)(x, np.r_[pwm, 0, 0, 0])).ravel()
    assert np.allclose(xdot[:16], 0.0, atol=1e-9)
    assert xdot[16] < 0  # the battery drains
    plant.x = x.copy()
    X = plant.run(pwm, np.zeros((600, 3)))  # 1 s
    assert np.abs(X[-1, 0:3] - x[0:3]).max() < 2e-3
    assert np.abs(X[-1, 6:12]).max() < 1e-9


def test_free_fall_motors_off(plant):
    x = plant.hover_state([0, 0, 10.0])
    x[12:16] = 0.0
    plant.x = x
    n = 300  # 0.5 s
    X = plant.run(np.zeros(4), np.zeros((n, 3)))
    t = n * plant.dt
    # drag 0.3 N s/m: exact z(t) = z0 - (g m/k) (t - m/k (1 - exp(-k t / m)))
    m, k, g = V.mass, V.drag_linear[2], V.g
    z_exact = 10.0 - g * m / k * (t - m / k * (1 - np.exp(-k * t / m)))
    assert X[-1, 2] == pytest.approx(z_exact, abs=1e-7)
    acc0 = np.asarray(dynamics(plant.params)(x, np.zeros(7))).ravel()[5]
    assert acc0 == pytest.approx(-g, abs=1e-12)


def test_battery_sag_lowers_thrust_and_compensation_restores_it(plant):
    P = plant.params
    U = np.array([V.mass * V.g, 0, 0, 0])
    T_m = np.array(V.pwm_map)
    full, drained = plant.hover_state([0, 0, 1], soc=1.0), plant.hover_state([0, 0, 1], soc=0.3)
    v_full, v_low = plant.battery(full)[1], plant.battery(drained)[1]
    assert v_low < v_full < V.battery_v_full  # sag with charge and with current (22 A * R)
    assert v_full == pytest.approx(V.battery_v_full - 22.0 * V.battery_r_internal, rel=1e-6)
    pwm = T_m @ U
    assert plant.thrust_command(pwm, v_low).sum() < plant.thrust_command(pwm, v_full).sum() - 0.5
    for v in (v_full, v_low):
        pwm_c = actuator_chain(T_m, U, v, P.v_nom, P.thrust_exponent, True)
        assert plant.thrust_command(pwm_c, v).sum() == pytest.approx(V.mass * V.g, rel=1e-9)


def test_sensors_reproducible_and_noise_free_option():
    sim = SimSettings()
    x = np.zeros(17)
    x[0:3] = [1, 2, 3]
    out = []
    for seed in (5, 5, 6):
        s = Sensors(sim, np.random.default_rng(seed))
        s.reset(x, 16.0)
        s.mocap(x)
        s.imu(x)
        out.append(np.r_[s.pos, s.att, s.rates])
    assert np.array_equal(out[0], out[1]) and not np.array_equal(out[0], out[2])
    s = Sensors(sim, np.random.default_rng(0), noise=False)
    s.reset(x, 16.0)
    x2 = x.copy()
    x2[0] += 0.01  # moved 1 cm in one mocap period
    s.mocap(x2)
    assert np.array_equal(s.pos, x2[0:3])
    raw = 0.01 * sim.mocap_rate
    assert 0 < s.vel[0] < raw  # filtered difference
    assert s.mocap_every == 5 and s.latency_ticks == 3


def test_rmse_by_hand():
    from firmware_sim.metrics import pwm_fluctuation, rmse, rmse_xyz
    ref = np.array([[0, 0, 0], [1, 1, 1], [2, 2, 2.0]])
    act = np.array([[0, 0, 1], [1, 2, 1], [5, 2, 2.0]])
    r = rmse_xyz(ref, act)
    assert r["x"] == pytest.approx(np.sqrt(9 / 3))
    assert r["y"] == pytest.approx(np.sqrt(1 / 3))
    assert r["z"] == pytest.approx(np.sqrt(1 / 3))
    assert r["xyz"] == pytest.approx(np.sqrt((1 + 1 + 9) / 3))
    assert rmse([1, 2], [1, 4]) == pytest.approx(np.sqrt(2))
    assert pwm_fluctuation(np.array([[0, 0, 0, 0], [1, 0, 0, 2], [1, 0, 0, 0.0]]))[0] == \
        pytest.approx(np.sqrt(0.5))


def test_gust_shape():
    from firmware_sim.world.disturbances import gust_force
    sim = dataclasses.replace(SimSettings(), gust_force=2.0)
    F = gust_force(sim, 600 * 10, (2.0, 8.0), np.random.default_rng(0))
    t = np.arange(F.shape[0]) * sim.physics_dt
    mag = np.hypot(F[:, 0], F[:, 1])
    assert np.all(mag[t < 2.0] == 0) and np.all(mag[t > 8.0] == 0)
    mid = mag[(t > 2.5) & (t < 7.5)]
    assert 1.5 - 1e-12 <= mid.min() and mid.max() <= 2.5 + 1e-12  # +-25 %
    assert np.allclose(F[:, 0], F[:, 1])  # 45 degrees
