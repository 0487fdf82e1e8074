"""The QP work bound of `mpcgen check` holds on a fresh, larger sample of the stated region."""

import numpy as np

from mpcgen.analysis.work_bound import qp_work_bounds
from mpcgen.config.region import region_of_spec, sample
from mpcgen.runtime import CController


def test_no_qp_call_exceeds_the_sampled_bound(shipped_cfg, shipped_module):
    bounds = qp_work_bounds(shipped_cfg, shipped_module, samples=1000, seed=0)
    rng = np.random.default_rng(12345)  # a different sample than the one the bound saw
    for name, spec in shipped_cfg.controllers.items():
        ctl = CController(shipped_module, name)
        X, W, UD, _ = sample(spec, region_of_spec(spec), rng, 10000)
        worst = 0
        for k in range(10000):
            if rng.random() < 0.5:
                ctl.init()  # cold start; otherwise warm from the previous random instance
            u, st = ctl.qp(X[k], W[k], UD[k])
            assert st in (0, 1), f"{name}: status {st} inside the region"
            worst = max(worst, ctl.iterations)
        assert worst <= bounds[name].bound, f"{name}: {worst} iterations > bound {bounds[name].bound}"
        assert bounds[name].bound <= spec.qp_max_iter
