"""The window spotter: each frame, the last ``window_s`` seconds scored against every model.

The best length-normalised log-likelihood (plus the assembly prior) names the frame; runs are
built as for the network spotter (:class:`agent.spotting.runs.RunTracker`).
"""

from __future__ import annotations

from collections import deque

import numpy as np

from agent.spotting.interface import SpotterParams, SpotterStep, belief_over_labels, prior_index
from agent.spotting.runs import RunTracker


class WindowSpotter:
    """Sliding-window classification of the last ``window_s`` seconds (see module doc).

    A window's label describes its middle frame, so runs are built half a window late, from the
    frame at the middle of each window (the belief of the newest frame still goes out at once).
    """

    def __init__(self, bank, classes, thresholds, fps: float, params: SpotterParams = SpotterParams()):
        self.classes = np.asarray(classes).astype(int)
        self.bank = bank
        self.n = max(2, int(params.window_s * fps))
        self.buf: deque[int] = deque(maxlen=self.n)
        self._times: deque[float] = deque(maxlen=self.n)
        self.runs = RunTracker(bank, self.classes, thresholds, params, fps)

    @property
    def current(self) -> int:
        """The label of the run in progress (0: none)."""
        return self.runs.current

    def reset(self) -> None:
        self.buf.clear()
        self._times.clear()
        self.runs.reset()

    def step(self, symbol: int, t: float, log_prior6=None) -> SpotterStep:
        self.buf.append(int(symbol))
        self._times.append(float(t))
        # the window's posterior over models (raw log-likelihoods, plus the assembly prior)
        ll = self.bank.score(np.fromiter(self.buf, dtype=np.int64))
        if log_prior6 is not None:
            ll = ll + np.asarray(log_prior6, float)[prior_index(self.classes)]
        z = np.exp(ll - ll.max())
        belief = belief_over_labels(self.classes, z / z.sum())
        events = []
        if len(self.buf) == self.n:
            mid = self.n // 2
            events = self.runs.push(self.buf[mid], self._times[mid], belief)
        return SpotterStep(belief, self.runs.current, events)

    def flush(self) -> list:
        # the frames after the last full window's middle keep its label
        events = []
        if len(self.buf) == self.n:
            belief = np.zeros(6)
            belief[self.runs.current] = 1.0
            for k in range(self.n // 2 + 1, self.n):
                events += self.runs.push(self.buf[k], self._times[k], belief)
        return events + self.runs.flush()
