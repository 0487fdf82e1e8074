"""The input feed-forward of the flight stack (``sim.input_feedforward``).

The input target of the altitude and x-y MPCs is the input that holds the controller's
continuous model on the reference at the first predicted step,
``u_ff = B^+ (xdot_ref - A x_ref - c)``, from the trajectory's position, velocity and
acceleration at ``t + Ts``. ``B^+`` (the pseudo-inverse) is computed once, here and at
generation time for the flight C; while the governor holds, the target is ``u_ref``, and while
it rejoins, the blend ``u_ref + weight (u_ff - u_ref)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mpcgen.config import Vehicle
from mpcgen.models import continuous_model


@dataclass(frozen=True)
class Feedforward:
    """``A``, ``B^+``, ``c`` of a controller's continuous model and, per model state, the
    axis (0 x, 1 y, 2 z) and whether it is a rate (``xdot``) or a position."""

    A: np.ndarray
    Bp: np.ndarray
    c: np.ndarray
    axis: tuple[int, ...]
    rate: tuple[bool, ...]

    @classmethod
    def of(cls, spec, vehicle: Vehicle) -> "Feedforward":
        lin = continuous_model(spec, vehicle)
        states = spec.labels["states"][: spec.nx_model]
        return cls(np.asarray(lin.A, float), np.linalg.pinv(np.asarray(lin.B, float)),
                   np.asarray(lin.c, float).ravel(), tuple("xyz".index(s[0]) for s in states),
                   tuple(s.endswith("dot") for s in states))

    def input(self, p, v, a) -> np.ndarray:
        """``B^+ (xdot_ref - A x_ref - c)`` for the reference's position, velocity and
        acceleration ``p, v, a`` (3,) at the first predicted step, summed as the flight C does."""
        n = len(self.axis)
        x_ref = [(v if r else p)[k] for k, r in zip(self.axis, self.rate)]
        xdot_ref = [(a if r else v)[k] for k, r in zip(self.axis, self.rate)]
        e = np.empty(n)
        for i in range(n):
            acc = xdot_ref[i] - self.c[i]
            for j in range(n):
                acc -= self.A[i, j] * x_ref[j]
            e[i] = acc
        u = np.empty(self.Bp.shape[0])
        for i in range(u.size):
            acc = 0.0
            for j in range(n):
                acc += self.Bp[i, j] * e[j]
            u[i] = acc
        return u

    def target(self, u_ref, weight: float, p, v, a) -> np.ndarray:
        """The input target: ``u_ref`` at ``weight`` 0, else ``u_ref + weight (u_ff - u_ref)``."""
        u_ref = np.ravel(u_ref).astype(float)
        if weight == 0.0:
            return u_ref
        return u_ref + weight * (self.input(p, v, a) - u_ref)
