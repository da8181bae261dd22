"""The few records that flow between stages.

Shapes are in the field comments; positions are metres in the cell frame (see agent.config),
times are seconds on the camera/host clock unless the name says ``board_``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: Label value meaning "no gesture" (idle, fidget, between gestures).
NO_GESTURE = 0
N_GESTURES = 5
#: the highest label a recording, a labels file or a model may carry: the assembly's G1..G5 and
#: up to three gestures added to a model (agent.recognition.add_class), outside the assembly
MAX_LABEL = 8


def gesture_name(label) -> str:
    """The cell's name of gesture ``label``: "none", G1..G5, then G6..G{MAX_LABEL} for gestures
    added to a model; "?" for anything that is no label."""
    from agent import GESTURES

    if isinstance(label, bool) or not isinstance(label, (int, np.integer)):
        return "?"
    label = int(label)
    if 0 <= label < len(GESTURES):
        return GESTURES[label]
    return f"G{label}" if len(GESTURES) <= label <= MAX_LABEL else "?"


#: The robot's claws, named from the worker's side: the right claw is taken with the right hand (G1).
CLAWS = ("right", "left")


@dataclass(frozen=True)
class DepthFrame:
    """One depth image as delivered by a frame source."""

    index: int  # the source's frame counter (gaps = dropped frames)
    t: float  # capture time, camera/host clock, seconds
    depth_mm: np.ndarray  # (H, W) uint16 millimetres, 0 = no reading


@dataclass(frozen=True)
class ImuBatch:
    """Screwgun IMU samples (possibly none) that arrived since the previous frame."""

    board_t: np.ndarray  # (n,) float64, board clock, seconds
    host_t: np.ndarray  # (n,) float64, host receive time, seconds
    counter: np.ndarray  # (n,) int64, the board's sample counter
    accel_mps2: np.ndarray  # (n, 3) float32, specific force in the sensor frame
    gyro_rps: np.ndarray  # (n, 3) float32, angular rate in the sensor frame

    @classmethod
    def empty(cls) -> ImuBatch:
        z = np.zeros(0)
        return cls(
            z, z.copy(), np.zeros(0, np.int64), np.zeros((0, 3), np.float32), np.zeros((0, 3), np.float32)
        )

    def __len__(self) -> int:
        return int(self.board_t.shape[0])

    def received_between(self, t0: float, t1: float) -> ImuBatch:
        """The samples whose host receive time is in (t0, t1] (``host_t`` must be sorted)."""
        a, b = np.searchsorted(self.host_t, [t0, t1], side="right")
        return ImuBatch(
            self.board_t[a:b], self.host_t[a:b], self.counter[a:b], self.accel_mps2[a:b], self.gyro_rps[a:b]
        )

    @classmethod
    def concat(cls, batches: list[ImuBatch]) -> ImuBatch:
        if not batches:
            return cls.empty()
        return cls(
            np.concatenate([b.board_t for b in batches]),
            np.concatenate([b.host_t for b in batches]),
            np.concatenate([b.counter for b in batches]),
            np.concatenate([b.accel_mps2 for b in batches]),
            np.concatenate([b.gyro_rps for b in batches]),
        )


#: Order of the tracked parts in the truth arrays.
PARTS = ("head_top", "left_hand", "right_hand")


@dataclass(frozen=True)
class FrameTruth:
    """Ground truth of one frame (virtual cell, or a labelled recording)."""

    label: int  # 0 = no gesture, 1..5 = G1..G5
    segment: int  # index of the gesture segment in the session, -1 outside any
    points_m: np.ndarray  # (3, 3) head_top, left_hand, right_hand (visible surface points)
    pixels: np.ndarray  # (3, 2) their (u, v) pixel coordinates
    visible: np.ndarray  # (3,) bool, the part is seen by the camera (not occluded, in view)
    torso_angle_rad: float  # shoulder-line angle, see docs/perception.md for the sign
    gun_moving: bool  # the screwgun is being moved (carried, positioned or screwing)
    hand_at_right_claw: bool = False  # right hand within the interlock radius of the right claw
    hand_at_left_claw: bool = False


@dataclass(frozen=True)
class SourceItem:
    """What every FrameSource yields per camera frame."""

    frame: DepthFrame
    imu: ImuBatch = field(default_factory=ImuBatch.empty)
    truth: FrameTruth | None = None


@dataclass(frozen=True)
class Posture:
    """Perception's answer for one frame (see agent.perception)."""

    t: float
    present: bool  # a worker was found in the workspace
    head_m: np.ndarray  # (3,) head-top centre; NaN when not found
    left_hand_m: np.ndarray  # (3,) NaN when not found
    right_hand_m: np.ndarray  # (3,) NaN when not found
    torso_angle_rad: float  # NaN when not found
    head_found: bool = False
    left_found: bool = False
    right_found: bool = False
    hands_merged: bool = False  # both hands in one blob (join / screw): both report its point
    confidence: np.ndarray = field(default_factory=lambda: np.zeros(3))  # (3,) head, left, right in [0, 1]
    shoulders_m: np.ndarray = field(default_factory=lambda: np.full((2, 3), np.nan))  # (2, 3) left, right
