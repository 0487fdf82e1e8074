"""The exact certification of the box QP's iterations (mpcgen/partition/certificate.py) against the
compiled C: no instance of the region takes more iterations than certified, the witness
takes exactly that many, and every region's point takes exactly its region's count."""

import dataclasses

import numpy as np
import pytest

from mpcgen.cli import main
from mpcgen.config import load
from mpcgen.config.region import region_of_spec, sample
from mpcgen.laws import law_data
from mpcgen.partition.certificate import block_problems, certify_controller, certify_warm, replay
from mpcgen.runtime import CController, compile_config


@pytest.fixture(scope="module")
def dint(root, tmp_path_factory):
    """The double integrator (10 bounds), compiled."""
    cfg = load(root / "configs" / "double_integrator.toml")
    return cfg, compile_config(cfg, tmp_path_factory.mktemp("dint"))


def _leaves_replay(ctl, data, region, cert):
    """Every final region's point through the C: its own iteration count (one group)."""
    _, d, to_param = block_problems(data, region)
    (grp, cols, leaves), = cert.leaves
    for lf in leaves:
        u = np.zeros(d)
        u[cols] = lf.point
        ctl.init()
        ctl.qp(*to_param(u))
        assert ctl.iterations == lf.iterations


def test_double_integrator_certificate_is_the_brute_force_maximum(dint):
    # Given the double integrator over position [-5, 5], velocity [-2, 2]
    cfg, mod = dint
    spec = cfg.controllers["dint"]
    data, region = law_data(spec, None), region_of_spec(spec)
    ctl = CController(mod, "dint")
    # When it is certified from a cold start
    cert = certify_controller(data, region)
    assert cert.complete
    # Then a 201 x 201 grid of the region through the C never exceeds it
    grid = 0
    for p in np.linspace(-5, 5, 201):
        for v in np.linspace(-2, 2, 201):
            ctl.init()
            ctl.qp([p, v], np.zeros(spec.N), [0.0])
            grid = max(grid, ctl.iterations)
    assert grid <= cert.worst
    # and the witness attains it, and each region's point its region's count: the
    # certificate is the maximum over every instance of the region
    assert replay(ctl, cert) == cert.worst
    _leaves_replay(ctl, data, region, cert)


def test_altitude_certificate_holds_on_10000_instances(shipped_cfg, shipped_module):
    # Given the shipped altitude loop over its default region, one set point over the horizon
    spec = shipped_cfg.controllers["altitude"]
    data = law_data(spec, shipped_cfg.vehicle)
    region = dataclasses.replace(region_of_spec(spec), reference_profile="constant")
    ctl = CController(shipped_module, "altitude")
    cert = certify_controller(data, region)
    assert cert.complete
    # When 10,000 instances of the region are solved by the C from a cold start
    X, W, UD, _ = sample(spec, region, np.random.default_rng(7), 10000)
    worst = 0
    for k in range(len(X)):
        ctl.init()
        ctl.qp(X[k], W[k], UD[k])
        worst = max(worst, ctl.iterations)
    # Then none exceeds the certificate, and the witness reaches it exactly
    assert worst <= cert.worst
    assert replay(ctl, cert) == cert.worst
    _leaves_replay(ctl, data, region, cert)


@pytest.mark.slow
def test_two_block_certificate_is_the_sum_of_its_groups(shipped_cfg, shipped_module):
    # Given the x-y loop: two blocks that read disjoint parameters
    spec = shipped_cfg.controllers["xy"]
    data = law_data(spec, shipped_cfg.vehicle)
    region = dataclasses.replace(region_of_spec(spec), reference_profile="constant")
    cert = certify_controller(data, region)
    assert cert.complete and len(cert.leaves) == 2
    # Then the witness (each group's worst together) reaches the certified sum in the C
    ctl = CController(shipped_module, "xy")
    assert replay(ctl, cert) == cert.worst
    X, W, UD, _ = sample(spec, region, np.random.default_rng(8), 3000)
    for k in range(len(X)):
        ctl.init()
        ctl.qp(X[k], W[k], UD[k])
        assert ctl.iterations <= cert.worst


@pytest.mark.slow
def test_warm_certificate_holds_on_warm_sequences(root, tmp_path):
    # Given the double integrator with N = 3 (6 bounds)
    text = (root / "configs" / "double_integrator.toml").read_text().replace("N = 5 ", "N = 3 ")
    path = tmp_path / "dint3.toml"
    path.write_text(text)
    cfg = load(path)
    spec = cfg.controllers["dint"]
    data, region = law_data(spec, None), region_of_spec(spec)
    mod = compile_config(cfg, tmp_path / "build")
    ctl = CController(mod, "dint")
    cold = certify_controller(data, region)
    warm = certify_warm(data, region, cold)
    assert warm.complete and warm.worst >= cold.worst
    # When the C solves random sequences of instances (warm from the one before, whose
    # shift rule sees the one before that)
    X, W, UD, _ = sample(spec, region, np.random.default_rng(9), 6000)
    worst = 0
    ctl.init()
    for k in range(len(X)):
        if k % 3 == 0:
            ctl.init()
        ctl.qp(X[k], W[k], UD[k])
        worst = max(worst, ctl.iterations)
    # Then none exceeds the warm certificate, and its witness reaches it from its start
    assert worst <= warm.worst
    assert replay(ctl, warm) == warm.worst


@pytest.mark.slow
def test_check_certify_reports_and_stops_honestly(root, capsys):
    # Given the double integrator's config
    cfg = str(root / "configs" / "double_integrator.toml")
    # When check certifies it, Then it prints the worst case and the C's replay of the witness
    assert main(["check", cfg, "--certify", "--samples", "200"]) == 0
    out = capsys.readouterr().out
    line = next(ln for ln in out.splitlines() if "cold start: worst" in ln)
    worst = int(line.split("worst ")[1].split()[0])
    assert line.endswith(f"replayed through the C: {worst}")
    # and with too small a partition limit it claims nothing, and --strict fails
    assert main(["check", cfg, "--certify", "--max-regions", "5", "--strict", "--samples", "200"]) == 1
    out = capsys.readouterr().out
    assert "NOT CERTIFIED: stopped, group of blocks [0]: the partition passed 5 regions" in out
    assert "cold start: worst" not in out


@pytest.mark.slow
@pytest.mark.parametrize("name", ["altitude", "xy"])
def test_default_region_certificate_holds_on_100000_instances(shipped_cfg, shipped_module, name):
    # Given a shipped loop over its default region: the reference a ramp over the horizon (the
    # trajectory's preview the stack feeds it), its value and rate both free
    spec = shipped_cfg.controllers[name]
    region = region_of_spec(spec)
    assert region.reference_profile == "ramp"
    cert = certify_controller(law_data(spec, shipped_cfg.vehicle), region)
    assert cert.complete
    # When 100,000 instances of that region are solved by the C from a cold start
    ctl = CController(shipped_module, name)
    X, W, UD, _ = sample(spec, region, np.random.default_rng(2027), 100_000)
    worst = 0
    for k in range(len(X)):
        ctl.init()
        ctl.qp(X[k], W[k], UD[k])
        worst = max(worst, ctl.iterations)
    # Then none exceeds the certificate, and its witness reaches it exactly
    assert worst <= cert.worst
    assert replay(ctl, cert) == cert.worst
