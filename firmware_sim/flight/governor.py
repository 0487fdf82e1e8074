"""The reference governor of the flight stack: the position references the loops see.

While every observer is healthy the references are the trajectory's. When one is not (an
output's std above its ``max_std``, as when motion capture is lost long enough) the position
references of every loop hold the estimated position at that moment; once healthy again they
blend back onto the trajectory over ``sim.rejoin_time`` (a smoothstep from the hold point), so
the commands do not jump. The generated flight C runs the same state machine.
"""

from __future__ import annotations

import numpy as np

TRACK, HOLD, REJOIN = "track", "hold", "rejoin"


def smoothstep(a: np.ndarray) -> np.ndarray:
    """0 below 0, 1 above 1, 3a^2 - 2a^3 between (zero slope at both ends)."""
    a = np.clip(a, 0.0, 1.0)
    return a * a * (3.0 - 2.0 * a)


class ReferenceGovernor:
    """Mode ``track`` / ``hold`` / ``rejoin``, the hold point and the rejoin's start time.

    :meth:`update` takes the health and the estimated position at ``t`` and the trajectory's
    position at ``t`` (needed when a hold starts during a rejoin: the hold point is then the
    blended reference); :meth:`blend` maps trajectory samples at given times to the
    references the loops see; :meth:`weight` is the trajectory's share at ``t``."""

    def __init__(self, rejoin: float):
        self.rejoin = rejoin
        self.mode = TRACK
        self.hold = np.zeros(3)
        self.t_rejoin = 0.0
        self.holds = 0  # times the stack entered a hold

    def _a(self, times) -> np.ndarray:
        return smoothstep((np.asarray(times, float) - self.t_rejoin) / max(self.rejoin, 1e-9))

    def update(self, t: float, healthy: bool, position: np.ndarray, reference_now) -> None:
        if not healthy and self.mode != HOLD:
            self.hold = (self.blend(np.array([t]), np.asarray(reference_now, float)[None, :])[0]
                         if self.mode == REJOIN else np.array(position, float))
            self.mode = HOLD
            self.holds += 1
        elif healthy and self.mode == HOLD:
            self.mode, self.t_rejoin = REJOIN, t
        elif self.mode == REJOIN and t >= self.t_rejoin + self.rejoin:
            self.mode = TRACK

    def weight(self, t: float) -> float:
        """How much of the trajectory the references follow at ``t``: 1 tracking, 0 holding,
        the blend's smoothstep while rejoining."""
        if self.mode == TRACK:
            return 1.0
        if self.mode == HOLD:
            return 0.0
        return float(self._a(t))

    def blend(self, times, trajectory: np.ndarray, axes: slice = slice(0, 3)) -> np.ndarray:
        """The references at ``times`` (n,) from the trajectory's samples there (n, k) of the
        position's ``axes`` (x, y, z: 0, 1, 2)."""
        traj = np.asarray(trajectory, float)
        if self.mode == TRACK:
            return traj
        hold = self.hold[axes]
        if self.mode == HOLD:
            return np.tile(hold, (traj.shape[0], 1))
        a = self._a(times)[:, None]
        return (1.0 - a) * hold + a * traj
