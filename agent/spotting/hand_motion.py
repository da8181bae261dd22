"""The hands' speed per frame, as the segmental spotter's motion model observes it.

Each hand's horizontal displacement over ``window_frames`` frames gives its speed; the state
of a frame is the pair of both hands' speed bins (which hand moves tells a fidget or a take
from a join's start) or the faster hand's bin. The same class runs at training
(:func:`hand_motion_states` over a session) and online (:class:`HandMotion`, one frame at a
time), so both see the same states.
"""

from __future__ import annotations

from collections import deque

import numpy as np

#: the speed window: about half a second at 15 frames/s. One frame's perception noise is 1-2 cm,
#: which over a third of a second reads 0.05-0.09 m/s, at the slow bin's edge: a still hand
#: in a pause looked like a join's start (docs/decisions/spotting-hand-speed.md)
MOTION_WINDOW_FRAMES = 7
#: speed bins (m/s): resting, slow (a fidget, a join's pushes), moving, reaching
MOTION_EDGES_M_S = (0.03, 0.08, 0.2)
#: a state per pair of bins (left, right) rather than the faster hand's bin
MOTION_PER_HAND = True
#: the state pushed at frame e is the motion around frame e - this (the window's middle: a
#: trailing window dates a move's onset late by half its length; the spotter re-decodes the
#: frames since)
MOTION_DELAY_FRAMES = 3


def motion_n_bins(edges_m_s, per_hand: bool) -> int:
    """Number of motion states for these speed bins."""
    n = len(edges_m_s) + 1
    return n * n if per_hand else n


def hand_motion_states(
    left_m,
    right_m,
    fps: float,
    window_frames: int | None = None,
    edges_m_s=None,
    per_hand: bool | None = None,
) -> np.ndarray:
    """(T,) speed bin of the faster hand per frame (``per_hand``: left bin * n + right bin), -1
    until both hands were seen and the window is full. A hand not found keeps its last position
    (as the features do). Unset arguments take the ``MOTION_*`` defaults, as
    :func:`agent.spotting.fitting.fit_motion_model` does."""
    window_frames = MOTION_WINDOW_FRAMES if window_frames is None else window_frames
    edges_m_s = MOTION_EDGES_M_S if edges_m_s is None else edges_m_s
    per_hand = MOTION_PER_HAND if per_hand is None else per_hand
    out = []
    hm = HandMotion(window_frames, edges_m_s, fps, per_hand)
    for l, r in zip(np.asarray(left_m, float), np.asarray(right_m, float)):
        out.append(hm.push(l, r))
    return np.array(out, np.int64)


class HandMotion:
    """Online: ``push(left (3,), right (3,)) -> speed bin or -1`` (see :func:`hand_motion_states`)."""

    def __init__(self, window_frames: int, edges_m_s, fps: float, per_hand: bool = False):
        self.per_hand = bool(per_hand)
        self.window = int(window_frames)
        self.edges = np.asarray(edges_m_s, float)
        self.fps = float(fps)
        self.reset()

    def reset(self) -> None:
        self._last = np.full((2, 2), np.nan)
        self._hist: deque = deque(maxlen=self.window + 1)

    def push(self, left_m, right_m) -> int:
        for i, p in enumerate((left_m, right_m)):
            p = np.asarray(p, float)
            if np.all(np.isfinite(p[:2])):
                self._last[i] = p[:2]
        if not np.all(np.isfinite(self._last)):
            return -1
        self._hist.append(self._last.copy())
        if len(self._hist) <= self.window:
            return -1
        d = self._hist[-1] - self._hist[0]
        speed = np.sqrt((d * d).sum(axis=1)) * (self.fps / self.window)
        if self.per_hand:
            b = np.searchsorted(self.edges, speed, side="right")
            return int(b[0] * (self.edges.size + 1) + b[1])
        return int(np.searchsorted(self.edges, float(speed.max()), side="right"))
