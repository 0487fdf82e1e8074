"""Online estimate of the motion capture's latency, from the accelerometer (``sim.estimate_latency``).

The observers compensate a *known* latency exactly (their delay ring buffer); an unknown one
they see as a delay in the feedback. A firmware can learn it in flight: the accelerometer is
not late, the motion capture is. Both give the vehicle's horizontal position once band-passed:

- motion capture: ``m = H(q) p(t - L)`` with the position frames as they arrive;
- inertial: ``i = H(q) P`` with ``P`` the accelerometer's world-frame acceleration integrated
  twice by the trapezoid rule (no phase lag of its own), not late;

``H`` two identical first-order high-passes (corner ``corner`` rad/s), which remove what double
integration cannot know (the initial position and velocity, a bias's ramp). Then
``m(t) = i(t - L)`` up to noise, and the latency is the lag ``k`` (in frames) that minimises
the running mean of ``|m(t) - i(t - k)|^2`` (an exponential mean over ``window`` s, one value
per lag ``0..max_lag``), refined between frames by a parabola through the minimum and its
neighbours. The estimate moves only when it is a frame or more away from the one in use and
that lag fits clearly better (its mean below ``accept`` times the current lag's); samples far
outside the fit (a glitch frame) are clipped, and after a gap of three frames or more both chains restart
and the means hold for one window.

In hover with nothing but noise there is little to see, and little to lose: the estimate stays
where it is. Motion (a trajectory, or the slow oscillation an unknown delay itself causes)
shows the lag within a few seconds.
"""

from __future__ import annotations

import math

import numpy as np


class LatencyEstimator:
    """Latency of a position source in frames of period ``h``, from ``step`` once per frame.

    ``lag`` is the estimate in use (an integer number of frames, starting at ``initial``);
    ``fit`` the refined (fractional) minimiser of the running means, ``None`` until warm."""

    def __init__(self, h: float, initial: int, max_lag: int, *, corner: float = 2.0,
                 window: float = 10.0, warm_up: float = 1.0, accept: float = 0.5,
                 explain: float = 0.25):
        self.h, self.max_lag = float(h), int(max_lag)
        self.a = math.exp(-corner * h)  # the high-pass's pole
        self.mix = 1.0 - math.exp(-h / window)
        self.warm_frames = int(round(warm_up / h))
        self.hold_frames = int(round(window / h))
        self.accept, self.explain = float(accept), float(explain)
        self.power = 0.0  # running mean of the frames' band-passed |m|^2
        self.lag = int(initial)
        self.fit: float | None = None
        self.S = np.zeros(self.max_lag + 1)
        self._restart()
        self._frames = 0
        self._a_prev = None
        self._gap = 0  # frames missed in a row

    def _restart(self) -> None:
        self._v = np.zeros(2)  # inertial velocity
        self._m_prev = None  # last frame's position
        self._hm = np.zeros((2, 2))  # high-pass states of the frames: stage 1, stage 2
        self._hi = np.zeros((2, 2))  # ... of the inertial position
        self._i_hist = np.zeros((self.max_lag + 1, 2))  # band-passed inertial, newest first
        self._hold = 0

    def _hp2(self, state: np.ndarray, increment: np.ndarray) -> np.ndarray:
        """Two high-passes in series fed with the input's increment; returns the output."""
        s1 = self.a * (state[0] + increment)
        state[1] = self.a * (state[1] + s1 - state[0])
        state[0] = s1
        return state[1]

    def step(self, accel_world: np.ndarray, position: np.ndarray, fresh: bool) -> int:
        """One frame period: the world-frame acceleration now (x, y), the latest position frame
        (x, y) and whether it is new. Returns the latency in use, in frames."""
        a = np.asarray(accel_world, float)[:2]
        if not np.all(np.isfinite(a)):
            a = np.zeros(2) if self._a_prev is None else self._a_prev
        a_prev = a if self._a_prev is None else self._a_prev
        self._a_prev = a
        v_new = self._v + 0.5 * self.h * (a_prev + a)
        dP = 0.5 * self.h * (self._v + v_new)
        self._v = v_new
        i_now = self._hp2(self._hi, dP).copy()
        self._i_hist = np.vstack([i_now[None, :], self._i_hist[:-1]])
        p = np.asarray(position, float)[:2]
        if not fresh or not np.all(np.isfinite(p)):
            self._gap += self._m_prev is not None
            return self.lag
        if self._gap >= 3:  # frames resume after a gap: restart both chains together
            self._gap = 0
            self._restart()
            self._hold = self.hold_frames
        self._gap = 0
        if self._m_prev is None:
            self._m_prev = p
            return self.lag
        m_now = self._hp2(self._hm, p - self._m_prev).copy()
        self._m_prev = p
        self._frames += 1
        if self._hold > 0:
            self._hold -= 1
            return self.lag
        if self._frames <= self.max_lag:  # the inertial history is not full yet
            return self.lag
        e = np.sum((m_now[None, :] - self._i_hist) ** 2, axis=1)
        warm = self._frames > self.max_lag + self.warm_frames
        # once warm, a sample beyond 25x the running means (a glitch) counts as 25x
        e_max = 25.0 * float(np.min(self.S)) if warm else math.inf
        p_max = 25.0 * self.power + 1e-300 if warm else math.inf
        self.S += self.mix * (np.minimum(e, e_max) - self.S)
        self.power += self.mix * (min(float(m_now @ m_now), p_max) - self.power)
        if not warm:
            return self.lag
        k = int(np.argmin(self.S))
        self.fit = float(k)
        if 0 < k < self.max_lag:  # parabola through the minimum and its neighbours
            s0, s1, s2 = self.S[k - 1], self.S[k], self.S[k + 1]
            den = s0 - 2.0 * s1 + s2
            if den > 0:
                self.fit = k + 0.5 * (s0 - s2) / den
        new = int(round(self.fit))
        # move only on clear evidence: the lag fits clearly better than the one in use, and it
        # explains most of the frames' band-passed motion (in a noise-only hover it cannot)
        if (abs(self.fit - self.lag) >= 1.0 and self.S[k] < self.accept * self.S[self.lag]
                and self.S[k] < self.explain * self.power):
            self.lag = min(max(new, 0), self.max_lag)
        return self.lag
