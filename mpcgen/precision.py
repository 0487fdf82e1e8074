"""The precisions of the generated C, and the policy of a build in each.

:class:`Precision` writes a real number as a C literal that round-trips in its precision and
holds the QP's tolerances; :func:`precision_warning` and :func:`check_float_range` decide
whether a controller's data suits a precision (from κ(H) and the float range).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from mpcgen.config.readers import ConfigError

if TYPE_CHECKING:  # annotations only: the laws are computed downstream of this module
    from mpcgen.laws import LawData

PRECISIONS = ("double", "float")


@dataclass(frozen=True)
class Precision:
    """A precision of the generated C: its real type, math functions and the QP's tolerances."""

    name: str
    real: str
    fabs: str
    sqrt: str
    tol: float  # bound tolerance of the QP, relative to 1 + |bound|
    pivot_tol: float  # smallest accepted Schur complement, relative to the diagonal
    eps: float  # machine epsilon of the real type

    def literal(self, v: float, inward: int = 0) -> str:
        """A C literal that round-trips (``%.17g`` in double, ``%.9g`` + ``f`` in float).

        In float, values beyond the float range saturate at ±FLT_MAX, and ``inward`` = +1
        (-1) rounds a value that float cannot hold up (down), so that a lower (upper) bound
        never widens the configured box.
        """
        v = float(v)
        if v == 0.0:
            v = 0.0  # no "-0" in the output
        if self.name == "float":
            fmax = float(np.finfo(np.float32).max)
            v = min(max(v, -fmax), fmax)
            f = np.float32(v)
            if inward > 0 and float(f) < v:
                f = np.nextafter(f, np.float32(np.inf))
            elif inward < 0 and float(f) > v:
                f = np.nextafter(f, np.float32(-np.inf))
            v = float(f)
        s = f"{v:.17g}" if self.name == "double" else f"{np.float32(v):.9g}"
        if not any(ch in s for ch in ".en"):
            s += ".0"
        return s + ("f" if self.name == "float" else "")


PRECISION = {
    "double": Precision("double", "double", "fabs", "sqrt", 1e-10, 1e-14, 2.0**-52),
    "float": Precision("float", "float", "fabsf", "sqrtf", 1e-6, 1e-7, 2.0**-23),
}


class PrecisionWarning(UserWarning):
    """A build of a controller whose H is too ill-conditioned for its precision."""


def float_ok(data: LawData) -> bool:
    """Single precision is adequate where κ(H)·2⁻²⁴ <= 1e-5."""
    return data.cond_H <= FLOAT_KAPPA_LIMIT


FLOAT_KAPPA_LIMIT = 1e-5 * 2.0**24  # κ(H) of a float build: κ·2⁻²⁴ <= 1e-5
# κ(H) above which the double solver's result may be inaccurate, per route: from the error
# of the generated solver against planted optima (docs/reliability.md), the κ where its worst
# relative error passes 1e-6 (the size route forms the gradient from the Toeplitz data and
# loses about κ² eps) or the end of the measured range (the speed route).
DOUBLE_KAPPA_WARN = {"speed": 1e11, "size": 1e7}
FLOAT_MAX = float(np.finfo(np.float32).max)


def precision_warning(data: LawData, precision: str) -> str | None:
    """The warning a build of ``data`` in ``precision`` deserves, or None."""
    k, s = data.cond_H, data.spec
    if precision == "float" and not float_ok(data):
        return (f"controller {s.name!r}: kappa(H) = {k:.4g} is above {FLOAT_KAPPA_LIMIT:.4g}, the "
                f"limit of a float build (kappa * 2^-24 <= 1e-5); expect errors near "
                f"{k * 2**-24:.1g} relative, or build it in double")
    if precision == "double" and k > DOUBLE_KAPPA_WARN[s.optimize]:
        return (f"controller {s.name!r}: kappa(H) = {k:.3g} is above {DOUBLE_KAPPA_WARN[s.optimize]:g}, "
                f"where the solver's results on the {s.optimize!r} route may be inaccurate "
                "(relative errors above 1e-6); scale the weights or shorten the horizon"
                + (', or use optimize = "speed"' if s.optimize == "size" else ""))
    return None


def check_float_range(data: LawData) -> None:
    """Refuse a float build whose constant data is beyond the float range (it would saturate)."""
    arrays = [data.qp.H] + [v for b in getattr(data, "blocks", ()) for v in vars(b).values()
                            if isinstance(v, np.ndarray) and v.dtype.kind == "f" and v.size]
    worst = float(max(np.abs(a).max() for a in arrays))
    if not worst <= FLOAT_MAX / 1e3:
        raise ConfigError(f"controllers.{data.spec.name}", f"data up to {worst:.3g}",
                          f"values within the float range (<= {FLOAT_MAX / 1e3:.3g}) for a float "
                          "build; build it in double or scale the weights")
