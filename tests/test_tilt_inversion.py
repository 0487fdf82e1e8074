"""``sim.tilt_inversion`` (:func:`firmware_sim.flight.frames.tilt_command` and its inverse)
against scipy's rotations, and the flight design's latency shift pairs."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from firmware_sim.flight.frames import tilt_command, tilt_measured, to_body, to_world
from mpcgen.config import load
from mpcgen.flight_design import flight_design

G = 9.81


def _thrust_acceleration(theta, phi, yaw, fz):
    """The horizontal acceleration of a thrust along the body z axis (ZYX Euler angles, by
    scipy) whose vertical component per unit mass is fz."""
    b3 = Rotation.from_euler("ZYX", [yaw, theta, phi]).apply([0.0, 0.0, 1.0])
    return fz * b3[:2] / b3[2]


@pytest.mark.parametrize("seed", range(5))
def test_the_command_points_the_thrust_along_the_moves(seed):
    rng = np.random.default_rng(seed)
    for _ in range(50):
        th_w, ph_w = rng.uniform(-0.9, 0.9, 2)
        yaw = rng.uniform(-math.pi, math.pi)
        fz = rng.uniform(0.5 * G, 2.0 * G)
        theta, phi = tilt_command(th_w, ph_w, yaw, fz, G)
        a = _thrust_acceleration(theta, phi, yaw, fz)
        assert a == pytest.approx([G * th_w, -G * ph_w], abs=1e-9)
        back = tilt_measured(theta, phi, yaw, fz, G)
        assert back == pytest.approx((th_w, ph_w), abs=1e-12)


def test_to_first_order_it_is_the_small_angle_rotation():
    for yaw in (0.0, 0.7, -2.5):
        th, ph = 1e-5, -2e-5
        assert tilt_command(th, ph, yaw, G, G) == pytest.approx(to_body(th, ph, yaw), rel=1e-8)
        assert tilt_measured(th, ph, yaw, G, G) == pytest.approx(to_world(th, ph, yaw), rel=1e-8)


def test_a_heavier_climb_needs_less_tilt_for_the_same_acceleration():
    level, _ = tilt_command(0.5, 0.0, 0.0, G, G)
    climbing, _ = tilt_command(0.5, 0.0, 0.0, 1.5 * G, G)
    assert climbing < level
    assert math.tan(level) == pytest.approx(0.5)  # a = g tan(theta) at fz = g


def test_the_design_moves_positions_by_their_velocities():
    cfg = load("config.toml")
    d = flight_design(cfg)
    assert d.inversion == cfg.sim.tilt_inversion
    assert d.latency_shift == {"altitude": ((0, 1),), "xy": ((0, 1), (2, 3))}
    assert d.load_index == 2  # states z, zdot, d_U1, b_az
