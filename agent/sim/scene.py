"""The cell's solids as primitive rows for the ray caster (agent.sim.render_kernels).

Builders take cell-frame geometry; :func:`to_camera` moves a whole list into the camera frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agent.config import CellConfig
from agent.safety import HAND_UNDER_CLAW_M
from agent.sim.body import PART_IDS, Skeleton, hand_radii, head_radii, rot_z
from agent.sim.render_kernels import BOX, CAPSULE, ELLIPSOID, PRIM_WIDTH
from agent.sim.workers import WorkerProfile

GUN_HALF_M = np.array([0.10, 0.026, 0.036])  # body: along the barrel, across, up
PART_RADIUS_M = 0.02
ASSEMBLY_RADIUS_M = 0.028
#: The scene's own answer to "is the hand under the claw": the true hand within this of the
#: claw's take point. The truth never reads the interlock's radius from the config under test,
#: so a config that widens or moves the interlock is scored as wrong opens.
HAND_AT_CLAW_RADIUS_M = HAND_UNDER_CLAW_M


class Prims:
    """Primitive rows in the cell frame: (kind, part id, geometry)."""

    def __init__(self):
        self.rows: list[tuple] = []

    def capsule(self, p0, p1, radius, part):
        self.rows.append(
            (CAPSULE, PART_IDS[part], np.asarray(p0, float), np.asarray(p1, float), float(radius))
        )

    def ellipsoid(self, centre, rot, radii, part):
        self.rows.append(
            (
                ELLIPSOID,
                PART_IDS[part],
                np.asarray(centre, float),
                np.asarray(rot, float),
                np.asarray(radii, float),
            )
        )

    def box(self, centre, rot, half, part):
        self.rows.append(
            (BOX, PART_IDS[part], np.asarray(centre, float), np.asarray(rot, float), np.asarray(half, float))
        )

    def to_camera(self, rotation: np.ndarray, position: np.ndarray) -> np.ndarray:
        """(n, PRIM_WIDTH) rows in the camera frame whose rotation/position are given."""
        out = np.zeros((len(self.rows), PRIM_WIDTH))
        rt = rotation.T
        for i, row in enumerate(self.rows):
            kind, pid = row[0], row[1]
            out[i, 0], out[i, 1] = kind, pid
            if kind == CAPSULE:
                a = rt @ (row[2] - position)
                b = rt @ (row[3] - position)
                out[i, 2:5] = 0.5 * (a + b)
                out[i, 5] = 0.5 * np.linalg.norm(b - a) + row[4]
                out[i, 6:9], out[i, 9:12], out[i, 12] = a, b, row[4]
            elif kind == ELLIPSOID:
                c = rt @ (row[2] - position)
                m = np.diag(1.0 / row[4]) @ row[3].T @ rotation
                out[i, 2:5], out[i, 5] = c, row[4].max()
                out[i, 6:9], out[i, 9:18] = c, m.ravel()
            else:
                c = rt @ (row[2] - position)
                axes_c = (rt @ row[3]).T  # rows: box axes in the camera frame
                out[i, 2:5], out[i, 5] = c, np.linalg.norm(row[4])
                out[i, 6:9], out[i, 9:18], out[i, 18:21] = c, axes_c.ravel(), row[4]
        return out


def static_scene(cfg: CellConfig) -> Prims:
    """Bench, box, robot body: what never moves."""
    p = Prims()
    eye = np.eye(3)
    b = cfg.bench
    h = b.top_height_m
    p.box(
        [np.mean(b.x_range_m), np.mean(b.y_range_m), h / 2],
        eye,
        [0.5 * np.diff(b.x_range_m)[0], 0.5 * np.diff(b.y_range_m)[0], h / 2],
        "bench",
    )
    c = np.array(cfg.box.centre_m)
    sx, sy, sz = cfg.box.size_m
    wall = 0.01
    base = c[2]
    p.box([c[0], c[1], base + wall / 2], eye, [sx / 2, sy / 2, wall / 2], "box")
    for dx, dy, hx, hy in (
        (sx / 2, 0, wall / 2, sy / 2),
        (-sx / 2, 0, wall / 2, sy / 2),
        (0, sy / 2, sx / 2, wall / 2),
        (0, -sy / 2, sx / 2, wall / 2),
    ):
        p.box([c[0] + dx, c[1] + dy, base + sz / 2], eye, [hx, hy, sz / 2], "box")
    bx, by = cfg.robot.base_xy_m
    p.box([bx, by + 0.1, 0.8], eye, [0.28, 0.22, 0.8], "robot")
    p.ellipsoid([bx, by + 0.05, 1.72], eye, [0.2, 0.16, 0.14], "robot")
    return p


def claw_offset(empty_spans, t: float) -> float:
    """How far (m, along +y) the robot has pulled a claw back to reload it at time ``t``."""
    for t0, t1 in empty_spans:
        if t0 <= t < t1:
            s = (t - t0) / (t1 - t0)
            return 0.28 * np.sin(np.pi * s)
    return 0.0


def add_robot_arm(p: Prims, cfg: CellConfig, claw_point: np.ndarray, back_m: float, loaded: bool) -> None:
    c = claw_point + np.array([0.0, back_m, 0.0])
    bx, by = cfg.robot.base_xy_m
    claw_box = c + np.array([0.0, 0.045, 0.095])
    p.box(claw_box, np.eye(3), [0.04, 0.045, 0.03], "claw")
    shoulder = np.array([bx + 0.6 * (c[0] - bx), by - 0.1, 1.42])
    elbow = 0.5 * (shoulder + claw_box) + np.array([0.0, 0.05, 0.14])
    p.capsule(claw_box + np.array([0, 0.04, 0.02]), elbow, 0.045, "robot")
    p.capsule(elbow, shoulder, 0.055, "robot")
    if loaded:
        p.capsule(c + np.array([0.0, 0.03, -0.035]), c + np.array([0.0, 0.03, 0.06]), PART_RADIUS_M, "part")


UPPER_ARM_RADIUS_M = 0.047
FOREARM_RADIUS_M = 0.036


@dataclass(frozen=True)
class Clothing:
    """Loose sleeves and jacket (agent.sim.realism draws them): extra radius and folds.

    ``fold_*`` arrays are (arm: left, right; segment: upper arm, forearm; fold).
    """

    sleeve_ease_m: float
    torso_ease_m: float
    fold_m: np.ndarray
    fold_at: np.ndarray
    fold_angle: np.ndarray


def _perpendicular_basis(axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    ref = np.array([0.0, 0.0, 1.0]) if abs(axis[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    e1 = np.cross(axis, ref)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(axis, e1)


def _add_sleeve(p: Prims, c: Clothing, arm: int, sk: Skeleton, side: str) -> None:
    ease = c.sleeve_ease_m
    s, e, w = sk.shoulders[arm], sk.elbows[arm], sk.wrists[arm]
    upper, fore = e - s, w - e
    cos = float(upper @ fore / max(np.linalg.norm(upper) * np.linalg.norm(fore), 1e-9))
    bend = 0.5 * (1.0 - cos)  # 0 straight, 1 folded: cloth bunches in the crook of the arm
    mid = 0.5 * (e + w)
    p.capsule(s, e, UPPER_ARM_RADIUS_M + ease, f"{side}_upper_arm")
    p.capsule(e, mid, FOREARM_RADIUS_M + ease, f"{side}_forearm")
    p.capsule(mid, w, FOREARM_RADIUS_M + 0.6 * ease, f"{side}_forearm")
    for seg, (a, b, r, part) in enumerate(
        ((s, e, UPPER_ARM_RADIUS_M, "upper_arm"), (e, w, FOREARM_RADIUS_M, "forearm"))
    ):
        axis = (b - a) / max(float(np.linalg.norm(b - a)), 1e-9)
        e1, e2 = _perpendicular_basis(axis)
        for f in range(c.fold_m.shape[2]):
            at = a + (b - a) * c.fold_at[arm, seg, f]
            ang = c.fold_angle[arm, seg, f]
            off = (np.cos(ang) * e1 + np.sin(ang) * e2) * c.fold_m[arm, seg, f] * (0.4 + 0.6 * bend)
            p.capsule(at + off - axis * 0.015, at + off + axis * 0.015, r + 0.8 * ease, f"{side}_{part}")


def add_worker(
    p: Prims, w: WorkerProfile, sk: Skeleton, clothing: Clothing | None = None, part: str | None = None
) -> None:
    """The worker's body; ``part`` draws every solid under that one id (another person)."""
    start = len(p.rows)
    ease = 0.0 if clothing is None else clothing.torso_ease_m
    p.ellipsoid(sk.head_centre, sk.head_rot, head_radii(w), "head")
    neck_top = sk.head_centre - sk.head_rot @ np.array([0.0, 0.0, 0.45 * w.head_height_m])
    p.capsule(sk.neck_base, neck_top, 0.055, "neck")
    r = sk.torso_rot
    spine = np.linalg.norm(sk.neck_base - sk.pelvis)
    centre = sk.pelvis + r @ np.array([0.0, 0.01, 0.55 * spine])
    p.ellipsoid(
        centre, r, [0.41 * w.shoulder_breadth_m + ease, 0.5 * w.chest_depth_m + ease, 0.55 * spine], "torso"
    )
    p.capsule(sk.shoulders[0], sk.shoulders[1], 0.058 + 0.5 * ease, "shoulders")
    for i, side in enumerate(("left", "right")):
        if clothing is None:
            p.capsule(sk.shoulders[i], sk.elbows[i], UPPER_ARM_RADIUS_M, f"{side}_upper_arm")
            p.capsule(sk.elbows[i], sk.wrists[i], FOREARM_RADIUS_M, f"{side}_forearm")
        else:
            _add_sleeve(p, clothing, i, sk, side)
        p.ellipsoid(sk.hands[i], sk.hand_rots[i], hand_radii(w), f"{side}_hand")
    if part is not None:
        pid = PART_IDS[part]
        p.rows[start:] = [(row[0], pid, *row[2:]) for row in p.rows[start:]]


def gun_rest_rotation(yaw: float) -> np.ndarray:
    """Gun lying on the bench: barrel along the rotated +y, its 'up' axis up."""
    r = rot_z(yaw)
    return np.stack([r[:, 0], r[:, 1], np.array([0.0, 0.0, 1.0])], axis=1)


def gun_in_hand(sk: Skeleton) -> tuple[np.ndarray, np.ndarray]:
    """Gun body centre and rotation (columns: across, barrel, up) when held in the right hand."""
    hr = sk.hand_rots[1]
    return sk.hands[1] + hr[:, 2] * 0.05 + hr[:, 1] * 0.02, hr[:, [0, 1, 2]]


def add_gun(p: Prims, centre: np.ndarray, rot: np.ndarray) -> None:
    # box rows are the axes: barrel first
    axes = np.stack([rot[:, 1], rot[:, 0], rot[:, 2]], axis=1)
    p.box(centre, axes, GUN_HALF_M, "gun")
    p.capsule(
        centre - rot[:, 2] * 0.02 - rot[:, 1] * 0.05,
        centre - rot[:, 2] * 0.02 - rot[:, 1] * 0.05 - rot[:, 2] * 0.02,
        0.022,
        "gun",
    )
