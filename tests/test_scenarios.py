"""The aggressive scenarios: their velocities and accelerations against finite differences of
their positions, their stated peaks and room, and the minimum-snap path's optimality."""

import math

import numpy as np
import pytest
from scipy.integrate import trapezoid

from firmware_sim.scenarios import AGGRESSIVE, GATES, minsnap_spline, scenario

H = 1e-4  # s, central-difference step: error ~ H^2 / 6 * jerk (< 1e-6 m/s here)


@pytest.fixture(scope="module")
def sim(shipped_cfg):
    return shipped_cfg.sim


def _profile(sc, dt=0.002):
    t = np.arange(0.0, sc.duration, dt)
    return t, *sc.reference(t)


@pytest.mark.parametrize("name", AGGRESSIVE)
def test_velocity_and_acceleration_are_the_derivatives_of_the_position(sim, name):
    sc = scenario(name, sim)
    t = np.linspace(0.01, sc.duration - 0.01, 997)
    p0, v0, a0 = sc.reference(t)
    pp, vp, _ = sc.reference(t + H)
    pm, vm, _ = sc.reference(t - H)
    assert np.allclose((pp - pm) / (2 * H), v0, atol=1e-5)
    assert np.allclose((vp - vm) / (2 * H), a0, atol=1e-4)
    assert np.allclose((pp - 2 * p0 + pm) / H**2, a0, atol=2e-2)  # 2nd difference: rounding


@pytest.mark.parametrize("name", AGGRESSIVE)
def test_starts_at_rest_and_stays_in_the_room_above_the_floor(sim, name):
    sc = scenario(name, sim)
    t, p, v, a = _profile(sc)
    if name != "helix_gust":  # the paper's helix starts moving (the drone at rest behind it)
        assert np.allclose(v[0], 0.0, atol=1e-12) and np.allclose(a[0], 0.0, atol=1e-9)
    lo, hi = p.min(0), p.max(0)
    assert lo[2] >= 0.5  # never near the ground
    if name != "helix_gust":  # the helix is the paper's; the others fit 4.2 x 3 x 2 m
        assert np.all(hi - lo <= [4.2, 3.0, 2.0])


def test_fast_figure_eight_peaks(sim):
    t, p, v, a = _profile(scenario("figure8_fast", sim))
    speed = np.linalg.norm(v, axis=1)
    assert speed.max() >= 2.5
    ah = np.linalg.norm(a[:, :2], axis=1)
    # near the x-y MPC's per-axis tilt bound of 0.45 rad: g tan(0.45) = 4.7 m/s^2
    assert 0.85 * 9.81 * math.tan(0.45) < ah.max() < 9.81 * math.tan(0.45)


def test_step_climb_moves_2_m_sideways_and_1_5_m_up_in_1_5_s(sim):
    sc = scenario("step_climb", sim)
    p0, _, _ = sc.reference(np.array([0.0, 2.0]))
    p1, v1, _ = sc.reference(np.array([3.5, 8.0]))
    d = p1[0] - p0[0]
    assert math.isclose(math.hypot(d[0], d[1]), 2.0, rel_tol=1e-12)
    assert math.isclose(d[2], 1.5, rel_tol=1e-12)
    assert np.allclose(p0[0], p0[1]) and np.allclose(p1[0], p1[1]) and np.allclose(v1, 0.0)
    t, p, v, a = _profile(sc)
    tilt = np.degrees(np.arctan2(np.linalg.norm(a[:, :2], axis=1), 9.81 + a[:, 2]))
    assert tilt.max() > 40.0  # beyond the MPC's per-axis 26 deg, below 45 deg


def test_helix_gust_is_the_helix_in_the_gust(sim):
    sc, helix = scenario("helix_gust", sim), scenario("helix", sim)
    t = np.linspace(0, 30, 50)
    assert sc.wind and np.allclose(sc.reference(t)[0], helix.reference(t)[0])


def test_minimum_snap_path_passes_the_gates_at_3_m_s_peak(sim):
    spl, T = minsnap_spline(sim.takeoff_altitude)
    gates = np.array(GATES) + [0.0, 0.0, sim.takeoff_altitude]
    knots = spl.t[7:-7]  # the interpolation sites
    assert np.allclose(spl(knots), gates, atol=1e-9)
    t = np.linspace(0, T, 20001)
    assert math.isclose(np.linalg.norm(spl(t, 1), axis=1).max(), 3.0, rel_tol=1e-3)
    for k in (1, 2, 3):  # at rest at both ends
        assert np.allclose(spl(np.array([0.0, T]), k), 0.0, atol=1e-9)


def test_minimum_snap_path_has_less_snap_than_any_admissible_perturbation(sim):
    # a perturbation vanishing with its first three derivatives at every gate keeps the gates,
    # the rest at the ends and the continuity; the snap integral can only grow
    spl, T = minsnap_spline(sim.takeoff_altitude)
    knots = spl.t[7:-7]
    t = np.linspace(0, T, 40001)

    def snap_cost(extra):
        return trapezoid(np.sum((spl(t, 4) + extra) ** 2, axis=1), t)

    base = snap_cost(0.0)
    rng = np.random.default_rng(0)
    seg = np.clip(np.searchsorted(knots, t, side="right") - 1, 0, len(knots) - 2)

    for _ in range(5):
        c = rng.normal(size=(len(knots) - 1, 3)) * 1e-2
        # bump (t - a)^4 (b - t)^4 per segment, its 4th derivative by numpy's polynomials
        d4 = np.empty((t.size, 3))
        for i in range(len(knots) - 1):
            m = seg == i
            poly = np.polynomial.Polynomial.fromroots([knots[i]] * 4 + [knots[i + 1]] * 4)
            d4[m] = poly.deriv(4)(t[m])[:, None] * c[i]
        assert snap_cost(d4) > base
