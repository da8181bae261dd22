"""HandTracker: the temporal state of the hands (velocity gate, stable left/right)."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from agent.perception.hands import ARMS, Hand
from agent.perception.params import PerceptionParams
from agent.perception.tree_kernels import LEFT, RIGHT


class HandTracker:
    """Per arm, the last reported hand and its velocity; the previous frame's left/right.

    :meth:`gate` runs before :meth:`update` in each frame; :meth:`forget` when nobody is there.
    """

    def __init__(self, p: PerceptionParams):
        self.p = p
        self.forget()

    def forget(self) -> None:
        self._prev: dict[int, np.ndarray | None] = {LEFT: None, RIGHT: None}
        # per arm: (point (3,), velocity (3,), t) of the last reported hand, and how many frames
        # in a row the gate has kept it against the frame's own choice
        self._motion: dict[int, tuple[np.ndarray, np.ndarray, float] | None] = {LEFT: None, RIGHT: None}
        self._n_gated = {LEFT: 0, RIGHT: 0}

    def gate(
        self, hands: dict[int, Hand], t: float, search_near: Callable[[int, np.ndarray], Hand | None]
    ) -> tuple[dict[int, Hand], bool]:
        """Replace a hand that jumps away from where its arm's hand was heading.

        Per arm, the hand is predicted at constant velocity from the last reported one; when the
        frame's choice lies more than ``hand_gate_m`` (horizontally) from the prediction,
        ``search_near(arm, prediction)`` searches the frame again near it. The override lasts at
        most ``hand_gate_max_frames`` frames in a row; then the frame's choice is taken (a real
        fast move, or a track that went wrong). Returns (hands, replaced any).
        """
        out = dict(hands)
        replaced = False
        for s in ARMS:
            mo = self._motion[s]
            if mo is None:
                continue
            point, vel, t0 = mo
            pred = point + vel * (t - t0)
            cur = hands.get(s)
            if cur is not None and math.hypot(*(cur.point_m[:2] - pred[:2])) <= self.p.hand_gate_m:
                self._n_gated[s] = 0
                continue
            if self._n_gated[s] >= self.p.hand_gate_max_frames:
                self._n_gated[s] = 0
                continue
            found = search_near(s, pred)
            if found is None:
                continue
            out[s] = found
            self._n_gated[s] += 1
            replaced = True
        return out, replaced

    def update(self, hands: dict[int, Hand], t: float) -> dict[int, Hand]:
        """The frame's hands with left/right kept stable; remembers them for the next frame."""
        hands = self._keep_sides(hands)
        self._remember_motion(hands, t)
        return hands

    def _keep_sides(self, hands: dict[int, Hand]) -> dict[int, Hand]:
        """Swap when the previous frame's hands say so by a clear margin (not when the arms'
        labels decide)."""
        pl, pr = self._prev[LEFT], self._prev[RIGHT]
        track_may_swap = not self.p.arm_labels_decide
        if track_may_swap and LEFT in hands and RIGHT in hands and pl is not None and pr is not None:
            left, right = hands[LEFT].point_m, hands[RIGHT].point_m
            straight = np.linalg.norm(left - pl) + np.linalg.norm(right - pr)
            swapped = np.linalg.norm(left - pr) + np.linalg.norm(right - pl)
            if swapped + self.p.swap_margin_m < straight:
                hands = {LEFT: hands[RIGHT].relabel(LEFT), RIGHT: hands[LEFT].relabel(RIGHT)}
        self._prev = {s: (hands[s].point_m if s in hands else None) for s in ARMS}
        return hands

    def _remember_motion(self, hands: dict[int, Hand], t: float) -> None:
        """Each arm's last hand and its smoothed velocity; a hand not found ends its track."""
        a = self.p.hand_velocity_smoothing
        for s in ARMS:
            hd = hands.get(s)
            mo = self._motion[s]
            if hd is None:
                self._motion[s] = None
                self._n_gated[s] = 0
                continue
            if mo is None or t <= mo[2]:
                self._motion[s] = (hd.point_m, np.zeros(3), t)
                continue
            vel = (hd.point_m - mo[0]) / (t - mo[2])
            self._motion[s] = (hd.point_m, a * mo[1] + (1.0 - a) * vel, t)
