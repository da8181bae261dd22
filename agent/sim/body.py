"""Articulated upper body: pose parameters -> joint positions -> solid primitives.

Pure numpy. The worker faces +y; torso yaw is positive counter-clockwise seen from above (the
worker turning to the left), lean is forward tilt from the hips.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agent.sim.workers import WorkerProfile

# part ids in the rendered id buffer (0 = static scene, -1 = nothing)
PART_IDS = {
    "scene": 0,
    "head": 1,
    "neck": 2,
    "torso": 3,
    "shoulders": 4,
    "left_upper_arm": 5,
    "left_forearm": 6,
    "left_hand": 7,
    "right_upper_arm": 8,
    "right_forearm": 9,
    "right_hand": 10,
    "gun": 11,
    "part": 12,
    "claw": 13,
    "robot": 14,
    "bench": 15,
    "box": 16,
    "floor": 17,
    "hose": 18,
    "passer_by": 19,
}
N_PART_IDS = 20

UP = np.array([0.0, 0.0, 1.0])


def rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rot_x(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v)
    return v / n if n > 1e-12 else v


@dataclass
class BodyPose:
    """Pose parameters of one instant."""

    pelvis_xy: np.ndarray  # (2,)
    yaw: float
    lean: float
    head_yaw: float
    head_pitch: float
    left_hand: np.ndarray  # (3,) target of the hand centre
    right_hand: np.ndarray  # (3,)
    left_swivel: float
    right_swivel: float


@dataclass
class Skeleton:
    torso_rot: np.ndarray
    pelvis: np.ndarray
    neck_base: np.ndarray
    shoulders: np.ndarray  # (2, 3) left, right
    head_centre: np.ndarray
    head_rot: np.ndarray
    head_top: np.ndarray
    elbows: np.ndarray  # (2, 3)
    wrists: np.ndarray  # (2, 3)
    hands: np.ndarray  # (2, 3) hand centres
    hand_rots: np.ndarray  # (2, 3, 3) columns: width, length, thickness axes


def spine_length(w: WorkerProfile) -> float:
    return w.shoulder_height_m - w.hip_height_m + 0.02


def arm_reach(w: WorkerProfile) -> float:
    return w.upper_arm_m + w.forearm_m + 0.45 * w.hand_m


def two_link_ik(shoulder, target, l1, l2, swivel, side):
    """Elbow and end point of a 2-link arm reaching ``target``; clamps unreachable targets.

    ``swivel`` (radians) turns the elbow about the shoulder-target axis away from hanging
    straight down; positive swings the elbow outwards (``side`` = -1 left arm, +1 right arm).
    """
    d_vec = target - shoulder
    d = float(np.linalg.norm(d_vec))
    d_max = (l1 + l2) * 0.999
    d_min = abs(l1 - l2) + 1e-3
    n = _unit(d_vec) if d > 1e-9 else np.array([0.0, 1.0, 0.0])
    d = float(np.clip(d, d_min, d_max))
    end = shoulder + n * d
    a = (l1 * l1 - l2 * l2 + d * d) / (2.0 * d)
    r = np.sqrt(max(l1 * l1 - a * a, 0.0))
    centre = shoulder + n * a
    # Relaxed elbows hang down, a little out and back; that is swivel 0. Projected on the plane
    # normal to the shoulder-target axis it stays defined even when the axis is vertical.
    ref = np.array([0.7 * side, -0.12, -0.7])
    down = ref - np.dot(ref, n) * n
    if np.linalg.norm(down) < 1e-6:
        down = np.array([side, 0.0, 0.0]) - np.dot([side, 0.0, 0.0], n) * n
    u = _unit(down)
    v = np.cross(n, u)
    # orient v so positive swivel points outwards (towards the arm's own side, +x for right)
    if v[0] * side < 0:
        v = -v
    elbow = centre + r * (np.cos(swivel) * u + np.sin(swivel) * v)
    return elbow, end


def solve_skeleton(w: WorkerProfile, pose: BodyPose) -> Skeleton:
    r_torso = rot_z(pose.yaw) @ rot_x(-pose.lean)
    pelvis = np.array([pose.pelvis_xy[0], pose.pelvis_xy[1], w.hip_height_m])
    neck_base = pelvis + r_torso @ np.array([0.0, 0.0, spine_length(w)])
    half = 0.5 * w.shoulder_breadth_m
    shoulders = np.stack(
        [
            neck_base + r_torso @ np.array([-half, 0.0, -0.035]),
            neck_base + r_torso @ np.array([half, 0.0, -0.035]),
        ]
    )
    neck_len = max(w.stature_m - (w.shoulder_height_m + 0.02) - w.head_height_m, 0.03)
    neck_top = neck_base + r_torso @ np.array([0.0, 0.0, neck_len])
    head_rot = r_torso @ rot_z(pose.head_yaw) @ rot_x(-pose.head_pitch)
    head_centre = neck_top + head_rot @ np.array([0.0, 0.015, 0.5 * w.head_height_m])
    radii = head_radii(w)
    m = head_rot @ np.diag(radii**2) @ head_rot.T
    head_top = head_centre + m @ UP / np.sqrt(UP @ m @ UP)

    l1 = w.upper_arm_m
    l2 = w.forearm_m + 0.45 * w.hand_m
    elbows, wrists, hands, hand_rots = [], [], [], []
    for i, (side, target, swivel) in enumerate(
        ((-1.0, pose.left_hand, pose.left_swivel), (1.0, pose.right_hand, pose.right_swivel))
    ):
        elbow, end = two_link_ik(shoulders[i], np.asarray(target, float), l1, l2, swivel, side)
        f = _unit(end - elbow)
        wrist = elbow + f * w.forearm_m
        a = _unit(f + np.array([0.0, 0.0, -0.3]))
        width_axis = _unit(np.cross(a, UP)) if abs(a[2]) < 0.98 else np.array([1.0, 0.0, 0.0])
        thick = np.cross(width_axis, a)
        elbows.append(elbow)
        wrists.append(wrist)
        hands.append(wrist + a * 0.45 * w.hand_m)
        hand_rots.append(np.stack([width_axis, a, thick], axis=1))
    return Skeleton(
        r_torso,
        pelvis,
        neck_base,
        shoulders,
        head_centre,
        head_rot,
        head_top,
        np.array(elbows),
        np.array(wrists),
        np.array(hands),
        np.array(hand_rots),
    )


def head_radii(w: WorkerProfile) -> np.ndarray:
    return np.array([0.5 * w.head_breadth_m, 0.5 * w.head_length_m, 0.5 * w.head_height_m])


def hand_radii(w: WorkerProfile) -> np.ndarray:
    return np.array([0.043, 0.42 * w.hand_m, 0.017])


def torso_angle(skeleton: Skeleton) -> float:
    """Horizontal angle of the shoulder line, left -> right shoulder, counter-clockwise from +x."""
    d = skeleton.shoulders[1] - skeleton.shoulders[0]
    return float(np.arctan2(d[1], d[0]))
