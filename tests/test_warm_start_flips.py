"""The box solver's warm start when the last active set is wrong on many bounds at once (a
saturation that changes sides, a new episode far from the last state): the solver drops every
bound whose multiplier has the wrong sign together and refactors the rest, and the plans are
still the independent QP's."""

from __future__ import annotations

import numpy as np

from helpers import sample_instance
from mpcgen.laws import all_law_data
from mpcgen.reference import BoxQP
from mpcgen.runtime import c_controllers


def test_saturation_changing_sides_gives_the_independent_plans(shipped_cfg, shipped_module):
    """Given far-off instances whose sign alternates (every saturated move changes bound from
    one solve to the next), when the C QP solves them warm started, then each plan is within
    1e-9 of the independent box QP's and most flips have several bounds to drop."""
    rng = np.random.default_rng(3)
    datas = all_law_data(shipped_cfg)
    for name, ctl in c_controllers(shipped_module, shipped_cfg).items():
        d = datas[name]
        ref = BoxQP(d.qp.H, d.lb, d.ub)
        tol = 1e-9 * (1 + np.maximum(np.abs(d.lb), np.abs(d.ub)))
        worst, flipped, last = 0.0, 0, None
        for i in range(60):
            if i % 2 == 0:
                x, w, ud = sample_instance(rng, d.spec, 3.0)
            else:  # the same instance mirrored about the input range's centre
                x, w = -x, -w
            _, st = ctl.qp(x, w, ud)
            z_ref = ref.solve(np.asarray(d.qp.gradient(x, w, ud)))
            assert st in (0, 1)
            worst = max(worst, float(np.abs(ctl.plan.ravel() - z_ref).max()
                                     / (1.0 + np.abs(z_ref).max())))
            side = np.where(z_ref >= d.ub - tol, 1, np.where(z_ref <= d.lb + tol, -1, 0))
            if last is not None:
                flipped += int(np.sum(side * last < 0) >= 2)
            last = side
        assert worst <= 1e-9, f"{name}: QP differs by {worst:.3g}"
        assert flipped >= 10, f"{name}: only {flipped} solves changed sides on 2+ bounds"
