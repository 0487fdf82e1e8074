"""``mpcgen bench``: per-solve time, instructions, accuracy and code size, beside peer solvers.

Everything runs on one sequence of closed-loop instances ``(x, w̃, u^d)`` per controller
(:mod:`.sequences`). The solvers, each on the same instances in the same order: mpcgen's
``NAME_explicit`` and ``NAME_qp`` (warm started along the sequence) on both storage routes, a
plain C loop over the same first-move gain (the baseline of the explicit law), DAQP on the
same blocks as mpcgen and on the whole QP, OSQP's generated C (:mod:`.peers`) and the Python
reference law. The like-for-like comparison with DAQP is repeated on sequences at several
active fractions and seeds (:mod:`.compare`). The C drivers (``c/driver_*.c``,
:mod:`.drivers`) time each solve with ``clock_gettime``; callgrind counts the instructions of
each solve (``--toggle-collect`` on the solve function and ``--dump-after`` it, one profile
dump per solve; :mod:`.measure`). Accuracy is measured against a high-accuracy solution
(:mod:`.reference`); code size of every generated object (:mod:`.sizes`); tables and targets
(:mod:`.report`); the command line and ``bench.json`` (:mod:`.cli`).

Modules by job:

=============  ===========================================================================
sequences      closed-loop instance sequences, saved and loaded as ``.npz``
reference      high-accuracy reference plans, accuracy of first moves
drivers        the C drivers of mpcgen's own code and the plain-loop baseline
peers          DAQP and OSQP, fetched or generated, and their drivers
measure        running the drivers: times, callgrind counts, profiles; the Python law
sizes          section sizes of the generated objects and of the peers
compare        mpcgen's QP against DAQP over several active fractions and seeds
report         statistics, ratios, targets, the printed tables
cli            ``mpcgen bench`` arguments and the run of every step
toolchain      running commands and the C compiler
=============  ===========================================================================
"""

from mpcgen.bench.cli import add_arguments, main, run_bench
from mpcgen.bench.drivers import DRIVER_CFLAGS, Driver, generate_sources, render_plain_loop, size_route
from mpcgen.bench.peers import DAQP_SPEC, fetch_daqp
from mpcgen.bench.reference import OFF_TOL, accuracy, gradients, reference_plans
from mpcgen.bench.report import format_tables
from mpcgen.bench.sequences import (
    TARGET_ACTIVE,
    Sequence,
    generate_sequence,
    load_sequences,
    save_sequences,
    sequences_for,
)
from mpcgen.bench.toolchain import BenchError

__all__ = [
    "BenchError", "DAQP_SPEC", "DRIVER_CFLAGS", "Driver", "OFF_TOL", "Sequence", "TARGET_ACTIVE",
    "accuracy", "add_arguments", "fetch_daqp", "format_tables", "generate_sequence",
    "generate_sources", "gradients", "load_sequences", "main", "reference_plans",
    "render_plain_loop", "run_bench", "save_sequences", "sequences_for", "size_route",
]
