"""Exact zero-order-hold discretisation, affine term included.

For ``xdot = A x + B u + c`` held over one sample ``Ts``,

    x(k+1) = Ad x(k) + Bd u(k) + cd,   Ad = e^{A Ts},  [Bd cd] = ∫_0^Ts e^{A τ} dτ [B c].

All three come from one matrix exponential of the augmented matrix [[A, B, c], [0, 0, 0]]
(Van Loan), so the affine term is discretised exactly -- the paper's (35)/(39) adds the
continuous g to the discrete model, an erratum (docs/paper.md). The exponential is FLINT's,
rounded once (:func:`mpcgen.exact.expm`), so the model's bytes do not depend on the BLAS kernel.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mpcgen import exact
from mpcgen.config.types import ControllerSpec, MatrixModel, Vehicle
from mpcgen.models import LinearModel, augment, continuous_model


@dataclass(frozen=True)
class DiscreteModel:
    """``x(k+1) = A x(k) + B u(k) + c``, ``y(k) = C x(k) + D u(k) + e``, sample time ``Ts``.

    ``D`` and ``e`` are zero unless given (see :attr:`Dm`, :attr:`em`)."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    c: np.ndarray
    Ts: float
    D: np.ndarray | None = None
    e: np.ndarray | None = None

    @property
    def Dm(self) -> np.ndarray:
        """The feedthrough D, zeros when the model has none."""
        return self.D if self.D is not None else np.zeros((self.ny, self.nu))

    @property
    def em(self) -> np.ndarray:
        """The output offset e, zeros when the model has none."""
        return self.e if self.e is not None else np.zeros(self.ny)

    @property
    def nx(self) -> int:
        """Number of states."""
        return self.A.shape[0]

    @property
    def nu(self) -> int:
        """Number of inputs."""
        return self.B.shape[1]

    @property
    def ny(self) -> int:
        """Number of outputs."""
        return self.C.shape[0]


def zoh(model: LinearModel, Ts: float) -> DiscreteModel:
    """Discretise ``model`` with a zero-order hold of period ``Ts``.

    Examples
    --------
    The double integrator with constant acceleration -g:

    >>> import numpy as np
    >>> from mpcgen.models import LinearModel
    >>> m = LinearModel(np.array([[0., 1.], [0., 0.]]), np.array([[0.], [1.]]),
    ...                 np.array([[1., 0.]]), np.array([0., -9.81]))
    >>> d = zoh(m, 0.1)
    >>> np.allclose(d.c, [-9.81 * 0.1**2 / 2, -9.81 * 0.1])
    True
    """
    n, m = model.B.shape
    M = np.zeros((n + m + 1, n + m + 1))
    M[:n, :n] = model.A
    M[:n, n : n + m] = model.B
    M[:n, n + m] = model.c
    E = exact.expm(M * Ts)  # kernel-independent (mpcgen/exact.py)
    return DiscreteModel(
        A=E[:n, :n], B=E[:n, n : n + m], C=model.C.copy(), c=E[:n, n + m].copy(), Ts=Ts,
        D=None if model.D is None else model.D.copy(), e=None if model.e is None else model.e.copy(),
    )


def discrete_model(spec: ControllerSpec, vehicle: Vehicle | None) -> DiscreteModel:
    """The prediction model of one controller at its Ts: the ZOH of its continuous model, or
    the matrices as given for a model with ``discrete = true``."""
    m = spec.model
    if isinstance(m, MatrixModel) and m.discrete:
        return DiscreteModel(A=m.A.copy(), B=m.B.copy(), C=m.C.copy(), c=m.affine.copy(), Ts=spec.Ts,
                             D=None if m.D is None else m.D.copy(),
                             e=None if m.y_offset is None else m.y_offset.copy())
    return zoh(augment(continuous_model(spec, vehicle), spec.observer), spec.Ts)
