"""Workers who do a gesture differently from one repetition to the next.

Each repetition (a gesture and the pause before it) draws its own speed, amplitude and path:
how fast the moves go, how far the hands travel around the work point, and whether a reach
bends through a via point instead of going straight. Only the moves change: what the hands
reach (claws, gun, box) stays where it is, the gesture order and its ground-truth span come
from the script as before. Between-repetition spread of a practised movement: movement time
varies by about 10 % and path amplitude by 10-20 % within a person (R. A. Schmidt et al.,
"Motor-output variability: a theory for the accuracy of rapid motor acts", Psychological
Review 86 (1979); K. M. Newell, D. E. Vaillancourt, "Dimensions of change in motor learning and
development", Human Movement Science 20 (2001)). Hooked into
:meth:`agent.sim.script.SessionScript.pose_to`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from agent.sim.script import SessionScript

#: log-sd of the movement time between repetitions, at level 1
SPEED_LOG_SD = 0.10
#: sd of the amplitude factor of moves around the work point, at level 1 (clipped)
AMPLITUDE_SD = 0.15
AMPLITUDE_RANGE = (0.7, 1.4)
#: moves around the work point are those within this of it (joining, screwing, bringing a part
#: back); farther targets are kept, so hands still reach the claws, the gun where it lies, the box
NEAR_WORK_M = 0.12
#: share of reaches (longer than VIA_MIN_M) that bend through a via point, and its offset sd
VIA_SHARE = 0.3
VIA_MIN_M = 0.15
VIA_SD_M = 0.04


@dataclass(frozen=True)
class Repetition:
    speed: float  # duration factor of this repetition's moves
    amplitude: float
    via_offset: np.ndarray  # (3,) direction and size of this repetition's detours


class GestureVariation:
    """Per-repetition speed, amplitude and path; deterministic in ``rng``."""

    def __init__(self, level: float, rng: np.random.Generator):
        self.level = float(level)
        self.rng = rng
        self._reps: dict[int, Repetition] = {}

    def repetition(self, index: int) -> Repetition:
        while len(self._reps) <= index:
            g, lv = self.rng, self.level
            self._reps[len(self._reps)] = Repetition(
                speed=float(np.exp(g.normal(0.0, SPEED_LOG_SD * lv))),
                amplitude=float(np.clip(g.normal(1.0, AMPLITUDE_SD * lv), *AMPLITUDE_RANGE)),
                via_offset=g.normal(0.0, VIA_SD_M * lv, 3) * np.array([1.0, 0.5, 1.0]),
            )
        return self._reps[index]

    def adjust(self, script: SessionScript, left, right, duration: float):
        """The move ``pose_to`` is asked for, as this repetition does it: (left, right, duration)."""
        rep = self.repetition(len(script.segments))
        duration = duration * rep.speed
        out: list[np.ndarray | None] = []
        for side, target in (("left", left), ("right", right)):
            if target is None:
                out.append(None)
                continue
            target = np.asarray(target, float)
            if np.linalg.norm(target - script.work) <= NEAR_WORK_M:
                target = script.work + (target - script.work) * rep.amplitude
            start = script.hand[side].last
            if np.linalg.norm(target - start) > VIA_MIN_M and self.rng.random() < VIA_SHARE * min(
                1.0, self.level
            ):
                via = 0.5 * (start + target) + rep.via_offset
                script.hand[side].move(script.t, script.t + 0.5 * duration, via)
            out.append(target)
        return out[0], out[1], duration
