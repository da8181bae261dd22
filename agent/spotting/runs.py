"""Runs of the frame-level spotters: per-frame beliefs into gestures, with null rejection.

A new label takes over once its belief reaches ``switch_posterior`` for ``confirm_frames``
frames in a row (hysteresis: one frame's flicker does not cut a gesture). A finished run becomes
a :class:`GestureEvent` only if it lasts ``min_gesture_s`` and its raw, length-normalised
log-likelihood under its own model passes that class's threshold (null rejection on
likelihoods, never on normalised posteriors, which say only which model is least bad).
"""

from __future__ import annotations

from collections import deque

import numpy as np

from agent.records import NO_GESTURE
from agent.spotting.interface import GestureEvent, SpotterParams


class RunTracker:
    """Per-frame labels -> runs with hysteresis; scores finished runs and applies null rejection."""

    def __init__(self, bank, classes, thresholds, params: SpotterParams, fps: float):
        self.bank = bank
        self.classes = np.asarray(classes)
        self.gesture_idx = [i for i, c in enumerate(self.classes) if int(c) != NO_GESTURE]
        self.thresholds = thresholds  # dict label -> per-frame log-likelihood floor
        self.p = params
        self.fps = fps
        n = int(params.buffer_s * fps) + 1
        self.symbols: deque[int] = deque(maxlen=n)
        self.times: deque[float] = deque(maxlen=n)
        self.current = NO_GESTURE
        self.run_start_t: float | None = None
        self.run_start_k = 0
        self.k = 0
        self.streak_label: int | None = None  # the label a switch is being confirmed for (None: no streak)
        self.streak = 0
        self.streak_start: tuple[float, int] = (0.0, 0)  # time and index of the streak's first frame

    def reset(self) -> None:
        self.symbols.clear()
        self.times.clear()
        self.current = NO_GESTURE
        self.run_start_t = None
        self.streak, self.streak_label = 0, None

    def push(self, symbol: int, t: float, belief: np.ndarray) -> list:
        """``belief`` (6,) over none, G1..G5; returns finished events."""
        self.symbols.append(symbol)
        self.times.append(t)
        self.k += 1
        cand = int(np.argmax(belief))
        events = []
        if cand != self.current and belief[cand] >= self.p.switch_posterior:
            if cand == self.streak_label:
                self.streak += 1
            else:
                self.streak_label, self.streak, self.streak_start = cand, 1, (t, self.k - 1)
            if self.streak >= self.p.confirm_frames:
                start_t, start_k = self.streak_start
                events += self._finish(start_t, start_k)
                self.current = cand
                self.run_start_t, self.run_start_k = start_t, start_k
                self.streak, self.streak_label = 0, None
        else:
            self.streak, self.streak_label = 0, None
        return events

    def flush(self) -> list:
        """End of stream: finish the run in progress."""
        ev = self._finish(self.times[-1] + 1.0 / self.fps if self.times else 0.0, self.k)
        self.current = NO_GESTURE
        return ev

    def _finish(self, end_t: float, end_k: int) -> list:
        label = self.current
        if label == NO_GESTURE or self.run_start_t is None:
            return []
        n = end_k - self.run_start_k
        if n < max(1, int(self.p.min_gesture_s * self.fps)):
            return []
        n = min(n, len(self.symbols))
        window = np.fromiter(self.symbols, dtype=np.int64)
        stop = len(window) - (self.k - end_k)
        seg = window[max(0, stop - n) : stop]
        if seg.size == 0:
            return []
        ll = self.bank.score(seg) / seg.size
        li = int(np.nonzero(self.classes == label)[0][0])
        others = [ll[i] for i in self.gesture_idx if i != li]
        score = float(ll[li])
        margin = score - (max(others) if others else -np.inf)
        if score < self.thresholds.get(label, -np.inf):
            return []  # null rejection: the span does not look enough like the gesture
        return [GestureEvent(label, self.run_start_t, end_t, score, margin, ll, int(seg.size))]
