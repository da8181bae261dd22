"""Posture features (paper IV-B): the 10-D vector, and a morphology-normalised variant.

``paper_features``: head xyz, left hand xyz, right hand xyz (cell frame, metres), torso angle
(radians) -- exactly the paper's vector. ``NormalisedFeatures``: the same ten numbers made
independent of where the worker stands and how tall he is (see its docstring), for the
recognition stage to compare; given the claw points, its hands are measured from the claws
instead (the cell's fixtures are where the work is, whatever the worker's stature). A part not
found is NaN in both: what to do about gaps (hold the last value, drop the frame) is the
recogniser's decision, not invented here.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from agent.records import Posture

N_FEATURES = 10
FEATURE_NAMES = (
    "head_x",
    "head_y",
    "head_z",
    "left_x",
    "left_y",
    "left_z",
    "right_x",
    "right_y",
    "right_z",
    "torso_angle",
)

#: Frames over which the normalised variant's morphology (stature, home position) is estimated:
#: 20 s at 15 frames/s, long enough to span a whole cycle's postures.
MORPHOLOGY_WINDOW = 300
#: Stature proxy = this percentile of the head-top height over the window (upright moments).
STATURE_PERCENTILE = 90.0
#: Reference stature (m, head-top height above the floor) the normalised lengths are scaled to.
REFERENCE_STATURE_M = 1.75


def paper_features(posture: Posture) -> np.ndarray:
    """(10,) float64: head xyz, left hand xyz, right hand xyz (m, cell frame), torso angle (rad).

    NaN where perception did not find the part.
    """
    if not isinstance(posture, Posture):
        raise ValueError(f"posture: must be an agent.records.Posture, got {type(posture).__name__}")
    out = np.empty(N_FEATURES)
    out[0:3] = posture.head_m
    out[3:6] = posture.left_hand_m
    out[6:9] = posture.right_hand_m
    out[9] = posture.torso_angle_rad
    return out


def paper_features_batch(postures) -> np.ndarray:
    """(n_frames, 10) stack of :func:`paper_features`."""
    rows = [paper_features(p) for p in postures]
    return np.stack(rows) if rows else np.zeros((0, N_FEATURES))


class NormalisedFeatures:
    """Morphology-normalised 10-D features, estimated online (stateful; one per worker/session).

    Per frame, with ``s = REFERENCE_STATURE_M / stature`` (stature = a high percentile of the
    head-top height over the last :data:`MORPHOLOGY_WINDOW` frames) and ``home`` = the median
    head-top xy over the same window:

    - head: ``(x - home_x, y - home_y) * s`` and ``z * s`` (how far the worker leans or bends);
    - each hand: its offset from the head top, rotated into the torso frame (x along the shoulder
      line towards the right shoulder, y forwards) and scaled by ``s`` -- independent of where
      the worker stands, how he is turned and how long his arms are;
    - torso angle: unchanged (already an angle).

    With ``claws_m`` (the left and the right claw's take points, cell frame, m), each hand's
    three numbers are instead its offset from its own side's claw point, in the cell frame and
    unscaled: the claws, the work point and the box are where the cell puts them, not at
    fractions of the worker's stature, so a tall worker's hands at work are out of a shorter
    training population's range measured from his head, but not measured from the claws.

    NaN where the part is missing; without ``claws_m`` hands are also NaN while the torso angle
    is unknown; everything is NaN until a head has been seen.
    """

    def __init__(self, window: int = MORPHOLOGY_WINDOW, claws_m=None):
        if int(window) < 1:
            raise ValueError(f"window: must be >= 1, got {window!r}")
        self.window = int(window)
        self.claws_m = None
        if claws_m is not None:
            c = np.asarray(claws_m, dtype=float)
            if c.shape != (2, 3) or not np.all(np.isfinite(c)):
                raise ValueError(
                    f"claws_m: must be the left and right claw points, (2, 3) finite m, got {claws_m!r}"
                )
            self.claws_m = c
        self.reset()

    def reset(self) -> None:
        self._heads: deque = deque(maxlen=self.window)

    @property
    def stature_m(self) -> float:
        if not self._heads:
            return math.nan
        return float(np.percentile(np.array(self._heads)[:, 2], STATURE_PERCENTILE))

    def __call__(self, posture: Posture) -> np.ndarray:
        f = paper_features(posture)
        if np.all(np.isfinite(f[0:3])):
            self._heads.append(f[0:3].copy())
        out = np.full(N_FEATURES, np.nan)
        if not self._heads:
            return out
        heads = np.array(self._heads)
        s = REFERENCE_STATURE_M / float(np.percentile(heads[:, 2], STATURE_PERCENTILE))
        home = np.median(heads[:, :2], axis=0)
        out[0:2] = (f[0:2] - home) * s
        out[2] = f[2] * s
        a = f[9]
        out[9] = a
        if self.claws_m is not None:
            out[3:6] = f[3:6] - self.claws_m[0]
            out[6:9] = f[6:9] - self.claws_m[1]
        elif math.isfinite(a):
            c, sn = math.cos(a), math.sin(a)
            # torso frame: x = left->right shoulder direction (cos a, sin a), y = forwards (-sin a, cos a)
            rot = np.array([[c, sn, 0.0], [-sn, c, 0.0], [0.0, 0.0, 1.0]])
            for k in (3, 6):
                out[k : k + 3] = rot @ (f[k : k + 3] - f[0:3]) * s
        return out
