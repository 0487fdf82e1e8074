"""The explicit law's worst case (mpcgen/analysis/pwa_cost.py): a witness on every path of its tree,
each in the critical region it claims (checked against the reference QP's active set), and
their instructions through the compiled NAME_solve."""

import shutil

import numpy as np
import pytest

from mpcgen.analysis.pwa_cost import static_count, witness_instructions, witnesses
from mpcgen.config import load
from mpcgen.config.region import region_of_spec, sample
from mpcgen.laws import PythonLaw, law_data
from mpcgen.pwa import explicit_law


def _dint(root, tmp_path, n=2):
    text = (root / "configs" / "double_integrator.toml").read_text().replace("N = 5 ", f"N = {n} ")
    path = tmp_path / "d.toml"
    path.write_text(text.replace("\nN = ", '\nlaw = "pwa"\nN = ', 1))
    cfg = load(path)
    spec = cfg.controllers["dint"]
    data = law_data(spec, None)
    return cfg, spec, data, explicit_law(data, region_of_spec(spec))


def _active(ref, prm):
    """The active set of the reference QP (OSQP, polished) at a parameter."""
    ref.solve(*prm)
    z, lb, ub = ref.plan.ravel(), ref._lb, ref._ub
    tol = 1e-7 * (1 + np.abs(ub))
    return tuple(int(v) for v in np.where(z >= ub - tol, 1, np.where(z <= lb + tol, -1, 0)))


def test_every_leaf_has_a_witness_in_the_region_it_claims(root, tmp_path):
    # Given the double integrator's explicit law (N = 2) over its region
    cfg, spec, data, ex = _dint(root, tmp_path)
    # When a witness is found per (leaf, region of the leaf)
    wit = witnesses(ex, data, region_of_spec(spec))
    # Then every leaf has one, and at each the reference QP's optimal active set is the claimed
    # region's (so the path the witness takes is the one it stands for)
    assert {leaf for leaf, _, _ in wit} == set(range(len(ex.leaves)))
    ref = PythonLaw(data)
    for leaf, k, prm in wit:
        assert _active(ref, prm) == ex.regions[k].active, (leaf, k)
    # and the static count covers the longest path's nodes and its leaf's rows
    assert static_count(ex) >= ex.depth + data.nz


@pytest.mark.slow
@pytest.mark.skipif(not shutil.which("valgrind"), reason="valgrind not found")
def test_the_witnesses_bound_sampled_instructions(root, tmp_path):
    # Given the double integrator's explicit law (N = 5: 47 regions)
    cfg, spec, data, ex = _dint(root, tmp_path, n=5)
    wit = witnesses(ex, data, region_of_spec(spec))
    # When its witnesses and 300 instances of the region go through dint_solve under callgrind
    worst = witness_instructions(cfg, "dint", [p for _, _, p in wit], tmp_path).max()
    X, W, UD, _ = sample(spec, region_of_spec(spec), np.random.default_rng(2), 300)
    got = witness_instructions(cfg, "dint", list(zip(X, W, UD)), tmp_path)
    # Then no sampled instance costs more than the witnesses' maximum but for the plan fill's
    # data-dependent branches (a few instructions)
    assert got.max() <= worst + 16
