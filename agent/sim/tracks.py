"""Keyframed minimum-jerk tracks: the smooth trajectories every moving thing of the cell follows.

A point-to-point human reach follows the minimum-jerk profile (Flash & Hogan, 1985):
x(s) = x0 + (x1 - x0) (10 s^3 - 15 s^4 + 6 s^5), s = (t - t0) / (t1 - t0).
"""

from __future__ import annotations

import numpy as np


def min_jerk(s: np.ndarray) -> np.ndarray:
    s = np.clip(s, 0.0, 1.0)
    return s * s * s * (10.0 + s * (-15.0 + 6.0 * s))


class Track:
    """A vector quantity defined by keyframes; holds its value between and after them."""

    def __init__(self, value, t0: float = 0.0):
        v = np.atleast_1d(np.asarray(value, dtype=np.float64))
        self.times: list[float] = [t0]
        self.values: list[np.ndarray] = [v]

    @property
    def last(self) -> np.ndarray:
        return self.values[-1]

    @property
    def end(self) -> float:
        return self.times[-1]

    def move(self, t_start: float, t_end: float, value) -> None:
        """Stay at the current value until ``t_start``, then reach ``value`` at ``t_end``.

        A move asked to start before the previous one ended starts when that one ends.
        """
        v = np.atleast_1d(np.asarray(value, dtype=np.float64))
        if t_start < self.end:
            t_end = max(t_end, self.end + 0.5 * (t_end - t_start))
            t_start = self.end
        if t_start > self.end + 1e-9:
            self.times.append(t_start)
            self.values.append(self.last)
        self.times.append(max(t_end, t_start + 1e-3))
        self.values.append(v)

    def freeze(self) -> None:
        self._t = np.asarray(self.times)
        self._v = np.stack(self.values)

    def __call__(self, t) -> np.ndarray:
        """Values at times ``t`` (scalar or (n,)) -> (dim,) or (n, dim)."""
        if not hasattr(self, "_t"):
            self.freeze()
        tt = np.atleast_1d(np.asarray(t, dtype=np.float64))
        i = np.clip(np.searchsorted(self._t, tt, side="right") - 1, 0, len(self._t) - 1)
        j = np.minimum(i + 1, len(self._t) - 1)
        t0, t1 = self._t[i], self._t[j]
        span = np.where(t1 > t0, t1 - t0, 1.0)
        s = min_jerk(np.where(j > i, (tt - t0) / span, 0.0))
        out = self._v[i] + (self._v[j] - self._v[i]) * s[:, None]
        return out[0] if np.ndim(t) == 0 else out


class SmoothNoise:
    """Band-limited wander (a few random sinusoids) so nothing is ever perfectly still."""

    def __init__(self, rng: np.random.Generator, dim: int, amplitude: float, max_hz: float = 0.8):
        n = 4
        self.freq = rng.uniform(0.1, max_hz, (n, dim))
        self.phase = rng.uniform(0.0, 2 * np.pi, (n, dim))
        self.amp = amplitude * rng.uniform(0.3, 1.0, (n, dim)) / np.sqrt(n)

    def __call__(self, t) -> np.ndarray:
        tt = np.atleast_1d(np.asarray(t, dtype=np.float64))
        x = np.sin(2 * np.pi * self.freq[None] * tt[:, None, None] + self.phase[None])
        out = (self.amp[None] * x).sum(axis=1)
        return out[0] if np.ndim(t) == 0 else out
