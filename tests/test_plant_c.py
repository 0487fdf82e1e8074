"""The compiled SIL plant (firmware_sim/world/plant_c.py) against its references: CasADi's own
evaluation of the same functions, the RK4 built with the plant's numbers folded in
(``rk4_step``), and the sensed quantities' numpy formulas."""

from __future__ import annotations

import functools
import shutil

import numpy as np
import pytest

from firmware_sim.flight.piv import PIV
from firmware_sim.harness import World, fly
from firmware_sim.scenarios import scenario as make_scenario
from firmware_sim.world.plant import NP, NX, Plant, rk4_step
from firmware_sim.world.plant_c import CompiledPlant, build, c_source, default_build_dir, module_name
from mpcgen.build import c_compiler, load_extension
from mpcgen.config import SimSettings, Vehicle, load

pytestmark = pytest.mark.skipif(shutil.which(c_compiler()[0]) is None, reason="needs a C compiler")


@pytest.fixture(scope="module")
def reference():
    return Plant(Vehicle(), SimSettings(), backend="casadi")


@pytest.fixture(scope="module")
def compiled(reference, tmp_path_factory):
    """The compiled plant, built (or found) in the session's plant cache (tests/conftest.py:
    a temporary directory), where the flights' plants find it."""
    so = build(c_source(reference.step_fn, reference.sense_fn), default_build_dir())
    plant = CompiledPlant(load_extension(so), NX, NP)
    plant.so = so
    return plant


def random_states(plant, rng, n):
    X = np.array([plant.hover_state(rng.uniform(-2, 2, 3), soc=rng.uniform(0.2, 1.0),
                                    yaw=rng.uniform(-3, 3)) for _ in range(n)])
    X[:, 3:6] = rng.normal(0, 2.0, (n, 3))  # velocities
    X[:, 6:8] = rng.uniform(-0.6, 0.6, (n, 2))  # roll, pitch
    X[:, 9:12] = rng.normal(0, 3.0, (n, 3))  # body rates
    X[:, 12:16] = rng.uniform(0.0, 5.0, (n, 4))  # rotor thrusts
    return X


@pytest.mark.parametrize("vehicle", [Vehicle(), Vehicle(mass=0.9, inertia=(0.004, 0.005, 0.009))])
def test_one_step_equals_casadis_on_random_states(reference, compiled, vehicle):
    """Against the RK4 with the numbers folded in (built for this vehicle: the compiled plant
    reads them from p) and CasADi's evaluation of the parametric step."""
    plant = Plant(vehicle, SimSettings(), backend="casadi")
    folded = rk4_step(plant.params, plant.dt)
    rng = np.random.default_rng(0)
    worst = 0.0
    for x in random_states(plant, rng, 200):
        pwm = rng.uniform(-0.1, 1.2, 4)  # both clips of the thrust command are exercised
        fext = rng.normal(0, 1.0, 3)
        u = np.concatenate([pwm, fext])
        got = compiled.run(x, pwm, fext.reshape(1, 3), plant.p)[0]
        for want in (np.asarray(folded(x, u)).ravel(), np.asarray(plant.step_fn(x, u, plant.p)).ravel()):
            worst = max(worst, float(np.max(np.abs(got - want) / (1e-300 + np.abs(want)))))
    assert worst <= 1e-12, worst


def test_many_steps_equal_casadis_mapaccum(reference, compiled):
    rng = np.random.default_rng(1)
    x0 = random_states(reference, rng, 1)[0]
    pwm = np.array([0.55, 0.6, 0.5, 0.58])
    fext = rng.normal(0, 0.5, (300, 3))
    reference.x = x0.copy()
    want = reference.run(pwm, fext)  # CasADi's mapaccum: the backend the compiled one replaces
    got = compiled.run(x0, pwm, fext, reference.p)
    assert got.shape == want.shape == (300, NX)
    assert np.max(np.abs(got - want) / (1.0 + np.abs(want))) <= 1e-12


def test_sensed_quantities_equal_the_numpy_formulas(reference, compiled):
    rng = np.random.default_rng(2)
    for x in random_states(reference, rng, 100):
        fext = rng.normal(0, 1.0, 3)
        out = compiled.sense(x, fext, reference.p)
        force, (current, volt) = reference.specific_force(x, fext), reference.battery(x)
        assert np.allclose(out[0:3], force, rtol=1e-12, atol=1e-12)
        assert out[3] == pytest.approx(current, rel=1e-12)
        assert out[4] == pytest.approx(volt, rel=1e-12)


def test_wrong_shapes_are_refused(compiled):
    p = np.zeros(NP)
    with pytest.raises(ValueError, match="pwm"):
        compiled.run(np.zeros(NX), np.zeros(3), np.zeros((2, 3)), p)
    with pytest.raises(ValueError, match="p "):
        compiled.run(np.zeros(NX), np.zeros(4), np.zeros((2, 3)), np.zeros(NP - 1))
    with pytest.raises(ValueError, match="fext"):
        compiled.sense(np.zeros(NX), np.zeros(2), p)
    with pytest.raises(ValueError, match="backend"):
        Plant(Vehicle(), SimSettings(), backend="fortran")


def test_one_module_serves_every_vehicle_and_is_cached_by_content(reference, compiled):
    heavier = Plant(Vehicle(mass=0.9), SimSettings(), backend="casadi")
    src = c_source(reference.step_fn, reference.sense_fn)
    assert c_source(heavier.step_fn, heavier.sense_fn) == src  # the numbers are inputs
    assert not np.array_equal(heavier.p, reference.p)
    assert compiled.so.name.startswith(module_name(src) + ".")
    stamp = compiled.so.stat().st_mtime_ns
    assert build(src, compiled.so.parent) == compiled.so  # found, not rebuilt
    assert compiled.so.stat().st_mtime_ns == stamp
    assert len(list(compiled.so.parent.glob(module_name(src) + ".*so"))) == 1


def test_a_flight_with_the_compiled_plant_equals_casadis():
    """A closed loop (the PIV: no compiled controller) flown on both backends."""
    cfg = load("config.toml")
    logs = {}
    for backend in ("c", "casadi"):
        sc = make_scenario("helix", cfg.sim, 2.0)
        world = World(plant=functools.partial(Plant.from_config, backend=backend))
        logs[backend] = fly(cfg, sc, PIV(cfg, sc, "paper"), world=world, seed=3)
    a, b = logs["c"].columns, logs["casadi"].columns
    for k in ("x", "y", "z", "vx", "phi", "q", "f1", "vbat", "pwm1"):
        assert np.max(np.abs(a[k] - b[k])) <= 1e-9 * (1.0 + np.max(np.abs(b[k]))), k
