"""Posture stream -> feature vectors, identically at training time and on the cell PC.

A feature set is named in the model manifest (``extras.features``), so the agent computes
exactly what the model was trained on:

- ``paper``: the paper's 10-D vector (agent.features.paper_features);
- ``normalised``: the morphology-normalised 10-D variant (agent.features.NormalisedFeatures);
- ``claws``: the same with each hand measured from its own side's claw point (the cell config's
  ``robot.left_claw_m`` / ``right_claw_m``, given to the stream): holds across statures;
- either with ``+velocity``: the vector's rate of change (per second, over ``velocity_frames``)
  appended, 20-D.

A part perception did not find keeps its last value (the HMMs need one symbol per frame); until
every part has been seen once there is no feature vector (``None``).
"""

from __future__ import annotations

from collections import deque

import numpy as np

from agent.features import N_FEATURES, NormalisedFeatures, paper_features
from agent.records import Posture

FEATURE_SETS = ("paper", "normalised", "claws", "paper+velocity", "normalised+velocity", "claws+velocity")


def claw_points(cfg) -> tuple:
    """(left, right) claw take points of the cell config ``cfg`` (cell frame, m): what the
    ``claws`` feature sets measure the hands from."""
    return (tuple(cfg.robot.left_claw_m), tuple(cfg.robot.right_claw_m))


def check_feature_set(name: str) -> str:
    if name not in FEATURE_SETS:
        raise ValueError(f"feature set must be one of {', '.join(FEATURE_SETS)}, got {name!r}")
    return name


def n_features(name: str) -> int:
    return 2 * N_FEATURES if check_feature_set(name).endswith("+velocity") else N_FEATURES


class FeatureStream:
    """Stateful per session: ``push(posture) -> (D,) float64 or None``.

    ``claws_m``: the left and the right claw's take points (cell frame, m) of the cell the
    postures come from; the ``claws`` feature sets need them, the others ignore them.
    """

    def __init__(self, feature_set: str = "paper", fps: float = 15.0, velocity_frames: int = 2, claws_m=None):
        self.feature_set = check_feature_set(feature_set)
        self.base = feature_set.split("+")[0]
        if self.base == "claws" and claws_m is None:
            raise ValueError(f"feature set {feature_set!r}: needs the claw points (claws_m)")
        self.claws_m = claws_m if self.base == "claws" else None
        self.velocity = feature_set.endswith("+velocity")
        self.fps = float(fps)
        self.velocity_frames = int(velocity_frames)
        self.reset()

    def reset(self) -> None:
        self._norm = (
            NormalisedFeatures(claws_m=self.claws_m) if self.base in ("normalised", "claws") else None
        )
        self._last = np.full(N_FEATURES, np.nan)
        self._hist: deque = deque(maxlen=self.velocity_frames + 1)

    def push(self, posture: Posture) -> np.ndarray | None:
        f = paper_features(posture) if self._norm is None else self._norm(posture)
        ok = np.isfinite(f)
        self._last[ok] = f[ok]
        if not np.all(np.isfinite(self._last)):
            return None
        x = self._last.copy()
        if not self.velocity:
            return x
        self._hist.append(x)
        v = (x - self._hist[0]) * (self.fps / max(len(self._hist) - 1, 1))
        return np.concatenate([x, v])


def posture_arrays(postures) -> dict:
    """Postures -> plain arrays (for caching without pickle)."""
    ps = list(postures)
    return {
        "t": np.array([p.t for p in ps], np.float64),
        "present": np.array([p.present for p in ps], bool),
        "head_m": np.array([p.head_m for p in ps], np.float64).reshape(-1, 3),
        "left_hand_m": np.array([p.left_hand_m for p in ps], np.float64).reshape(-1, 3),
        "right_hand_m": np.array([p.right_hand_m for p in ps], np.float64).reshape(-1, 3),
        "torso_angle_rad": np.array([p.torso_angle_rad for p in ps], np.float64),
        "flags": np.array(
            [[p.head_found, p.left_found, p.right_found, p.hands_merged] for p in ps], bool
        ).reshape(-1, 4),
    }


def postures_from_arrays(a: dict) -> list[Posture]:
    out = []
    for i in range(a["t"].shape[0]):
        f = a["flags"][i]
        out.append(
            Posture(
                float(a["t"][i]),
                bool(a["present"][i]),
                a["head_m"][i],
                a["left_hand_m"][i],
                a["right_hand_m"][i],
                float(a["torso_angle_rad"][i]),
                bool(f[0]),
                bool(f[1]),
                bool(f[2]),
                bool(f[3]),
            )
        )
    return out


def features_from_postures(postures, feature_set: str, fps: float, claws_m=None) -> np.ndarray:
    """(T, D) features for a session, NaN rows where there is no vector yet."""
    fs = FeatureStream(feature_set, fps, claws_m=claws_m)
    d = n_features(feature_set)
    out = np.full((len(postures), d), np.nan)
    for i, p in enumerate(postures):
        x = fs.push(p)
        if x is not None:
            out[i] = x
    return out
