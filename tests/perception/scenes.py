"""Depth scenes built from primitives: a worker's head, shoulders, arms and hands as height fields.

Each primitive is the top surface of a solid seen from above, z(x, y) over its footprint; the
scene is their maximum over a background at the bench's height. It is rendered by projecting
a dense grid of its surface points into the camera and keeping the nearest per pixel, so the
tests know exactly where the head top and the hands are, whatever the simulator draws.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from agent.geometry import Camera, bench_plane_depth_mm

#: Spacing (m) of the rendered surface points at 320 px across: well under a pixel's footprint
#: (~4 mm at 1 m); finer in proportion for wider images.
GRID_M = 0.0025
#: The highest a scene's head top reaches (m), for the grid of a camera nearer than 2.8 m.
HEAD_HEIGHT_M = 1.9


@dataclass(frozen=True)
class Capsule:
    """The upper half of a capsule from ``a`` to ``b`` (cell points, m) of radius ``r``."""

    a: tuple[float, float, float]
    b: tuple[float, float, float]
    r: float

    def bounds(self):
        a, b = np.array(self.a), np.array(self.b)
        return np.minimum(a, b)[:2] - self.r, np.maximum(a, b)[:2] + self.r

    def height(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        a, b = np.array(self.a), np.array(self.b)
        z = np.full(x.shape, -np.inf)
        for t in np.linspace(0.0, 1.0, 40):
            c = a + t * (b - a)
            d2 = (x - c[0]) ** 2 + (y - c[1]) ** 2
            inside = d2 < self.r**2
            z = np.where(inside, np.maximum(z, c[2] + np.sqrt(np.where(inside, self.r**2 - d2, 0.0))), z)
        return z


@dataclass(frozen=True)
class Head:
    """A head: a dome of radius ``r`` with its apex at ``top``, and a steep skirt down to
    ``skirt_to_z`` (the side of the head and the neck, seen from above)."""

    top: tuple[float, float, float]
    r: float = 0.09
    skirt_to_z: float = 1.38
    skirt_slope: float = 2.5  # m of height per m outwards

    def bounds(self):
        reach = self.r + (self.top[2] - self.r - self.skirt_to_z) / self.skirt_slope
        c = np.array(self.top[:2])
        return c - reach, c + reach

    def height(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        cx, cy, top = self.top
        d = np.hypot(x - cx, y - cy)
        dome = top - self.r + np.sqrt(np.clip(self.r**2 - d**2, 0.0, None))
        skirt = top - self.r - (d - self.r) * self.skirt_slope
        z = np.where(d <= self.r, dome, skirt)
        return np.where(z >= self.skirt_to_z, z, -np.inf)


@dataclass(frozen=True)
class Slab:
    """A flat-topped block: its top at ``z`` over ``x0..x1`` by ``y0..y1`` (m)."""

    x0: float
    x1: float
    y0: float
    y1: float
    z: float

    def bounds(self):
        return np.array([self.x0, self.y0]), np.array([self.x1, self.y1])

    def height(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        inside = (x >= self.x0) & (x <= self.x1) & (y >= self.y0) & (y <= self.y1)
        return np.where(inside, self.z, -np.inf)


@dataclass
class Scene:
    parts: list = field(default_factory=list)

    def add(self, *parts) -> Scene:
        self.parts.extend(parts)
        return self

    def render(self, cfg) -> np.ndarray:
        """(H, W) uint16 depth (mm) of the scene in ``cfg``'s camera, the bench plane elsewhere."""
        cam = Camera.from_config(cfg.camera)
        # under a pixel's footprint at head height too when the camera is nearer than 2.8 m
        grid_m = min(GRID_M * 320 / cam.width, 0.8 * (cam.position[2] - HEAD_HEIGHT_M) / cam.fx)
        depth = np.nan_to_num(bench_plane_depth_mm(cam, cfg.bench.top_height_m), nan=0.0, posinf=0.0)
        for part in self.parts:
            lo, hi = part.bounds()
            xs = np.arange(lo[0], hi[0] + grid_m, grid_m)
            ys = np.arange(lo[1], hi[1] + grid_m, grid_m)
            x, y = np.meshgrid(xs, ys)
            z = part.height(x, y)
            keep = np.isfinite(z)
            pts = np.stack([x[keep], y[keep], z[keep]], 1)
            uv, dz = cam.project(pts)
            u, v = np.round(uv[:, 0]).astype(int), np.round(uv[:, 1]).astype(int)
            ok = (u >= 0) & (u < cam.width) & (v >= 0) & (v < cam.height) & (dz > 0)
            np.minimum.at(depth, (v[ok], u[ok]), dz[ok] * 1000.0)
        return np.round(depth).astype(np.uint16)


def rotate(p, angle_rad: float, about=(0.0, -0.25)):
    """``p`` (x, y, z) turned by ``angle_rad`` counter-clockwise seen from above, about ``about``."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    dx, dy = p[0] - about[0], p[1] - about[1]
    return (about[0] + c * dx - s * dy, about[1] + s * dx + c * dy, p[2])


@dataclass(frozen=True)
class Worker:
    """An upright worker at the bench, facing +y, both hands resting on it; ``turn_rad`` turns him
    (counter-clockwise seen from above = towards his left). Hand centres are the truth."""

    x: float = 0.0
    y: float = -0.25
    height_m: float = 1.62
    left_hand: tuple[float, float] = (-0.22, 0.16)
    right_hand: tuple[float, float] = (0.22, 0.16)
    turn_rad: float = 0.0
    bench_top_m: float = 0.92
    #: False: the upper arms hang straight down, hidden under the shoulders; from above each
    #: forearm starts far below the shoulder surface (a depth jump the paper's graph cuts)
    upper_arms: bool = True
    #: The body's lengths and widths times this (1: a 1.62 m head top); the hands stay where
    #: they are on the bench
    scale: float = 1.0

    def _at(self, p):
        return rotate((p[0] + self.x, p[1] + self.y, p[2]), self.turn_rad, about=(self.x, self.y))

    @property
    def head_top_m(self) -> np.ndarray:
        return np.array(self._at((0.0, 0.0, self.height_m)))

    def hand_m(self, which: str) -> np.ndarray:
        hx, hy = self.left_hand if which == "left" else self.right_hand
        return np.array(rotate((hx, hy, self.bench_top_m + 0.04), self.turn_rad, about=(self.x, self.y)))

    def parts(self) -> list:
        k = self.scale
        sh_z = self.height_m - 0.25 * k
        a = self._at
        parts = [
            Head(a((0.0, 0.0, self.height_m)), r=0.09 * k, skirt_to_z=sh_z - 0.02 * k),
            Capsule(a((-0.17 * k, 0.0, sh_z - 0.06 * k)), a((0.17 * k, 0.0, sh_z - 0.06 * k)), 0.07 * k),
        ]
        for sx, (hx, hy) in ((-1.0, self.left_hand), (1.0, self.right_hand)):
            shoulder = a((sx * 0.19 * k, 0.0, sh_z - 0.07 * k))
            if self.upper_arms:
                elbow = a((sx * 0.24 * k, 0.02 * k, sh_z - 0.30 * k))
            else:
                elbow = a((sx * 0.19 * k, 0.0, sh_z - 0.32 * k))
            # the hand lies on the bench, its centre line just above the top
            wrist = rotate((hx, hy - 0.07, self.bench_top_m + 0.035), self.turn_rad, about=(self.x, self.y))
            tip = rotate((hx, hy + 0.03, self.bench_top_m + 0.01), self.turn_rad, about=(self.x, self.y))
            if self.upper_arms:
                parts.append(Capsule(shoulder, elbow, 0.05 * k))
            parts += [
                Capsule(elbow, wrist, 0.04 * k),
                Capsule(wrist, tip, 0.045),
            ]
        return parts

    def scene(self) -> Scene:
        return Scene(self.parts())


@dataclass(frozen=True)
class Arm:
    """One arm as joint positions (cell points, m): upper arm, forearm, and the hand from the
    wrist to the finger tips. The hand point is the fingers' half of the hand, where the
    perceiver puts it (the arm's farthest pixels)."""

    shoulder: tuple[float, float, float]
    elbow: tuple[float, float, float]
    wrist: tuple[float, float, float]
    tip: tuple[float, float, float]
    upper_r: float = 0.05
    fore_r: float = 0.04
    hand_r: float = 0.045

    @property
    def hand_m(self) -> np.ndarray:
        w, t = np.array(self.wrist), np.array(self.tip)
        return w + 0.7 * (t - w) + np.array([0.0, 0.0, self.hand_r])

    def parts(self) -> list:
        return [
            Capsule(self.shoulder, self.elbow, self.upper_r),
            Capsule(self.elbow, self.wrist, self.fore_r),
            Capsule(self.wrist, self.tip, self.hand_r),
        ]


@dataclass(frozen=True)
class Figure:
    """A worker in any posture: a head, a shoulder bar between the arms' shoulders, two arms.
    The head top and the hand points are the truth."""

    head_top: tuple[float, float, float]
    left: Arm
    right: Arm
    head_skirt_to_z: float = 1.35
    shoulder_r: float = 0.07

    @property
    def head_top_m(self) -> np.ndarray:
        return np.array(self.head_top)

    def hand_m(self, which: str) -> np.ndarray:
        return (self.left if which == "left" else self.right).hand_m

    def towards(self, other: Figure, s: float) -> Figure:
        """The posture ``s`` (0..1) of the way from this one to ``other``, every joint moved
        along a straight line: a worker moving between two postures, frame by frame."""

        def mix(a, b):
            return tuple(float(x + s * (y - x)) for x, y in zip(a, b))

        def arm(a: Arm, b: Arm) -> Arm:
            joints = (
                mix(a.shoulder, b.shoulder),
                mix(a.elbow, b.elbow),
                mix(a.wrist, b.wrist),
                mix(a.tip, b.tip),
            )
            return Arm(*joints, upper_r=a.upper_r, fore_r=a.fore_r, hand_r=a.hand_r)

        return Figure(
            mix(self.head_top, other.head_top),
            arm(self.left, other.left),
            arm(self.right, other.right),
            float(self.head_skirt_to_z + s * (other.head_skirt_to_z - self.head_skirt_to_z)),
            self.shoulder_r,
        )

    def parts(self) -> list:
        return [
            Head(self.head_top, skirt_to_z=self.head_skirt_to_z),
            Capsule(self.left.shoulder, self.right.shoulder, self.shoulder_r),
            *self.left.parts(),
            *self.right.parts(),
        ]

    def scene(self) -> Scene:
        return Scene(self.parts())


#: Standing upright at the bench, both hands resting on it (as :class:`Worker` stands).
UPRIGHT = Figure(
    head_top=(0.0, -0.25, 1.62),
    left=Arm((-0.19, -0.25, 1.30), (-0.24, -0.23, 1.07), (-0.22, 0.09, 0.955), (-0.22, 0.19, 0.93)),
    right=Arm((0.19, -0.25, 1.30), (0.24, -0.23, 1.07), (0.22, 0.09, 0.955), (0.22, 0.19, 0.93)),
)


def bent_over_the_box(arm_z: float = 1.19) -> Figure:
    """Bent over towards the parts box on the left, the head 26 cm below its upright height,
    both arms stretched out level at ``arm_z`` (1.19: the shoulders' height, one flat plateau
    from the shoulders to the finger tips)."""
    return Figure(
        head_top=(-0.20, 0.05, 1.36),
        left=Arm((-0.36, -0.05, 1.19), (-0.52, 0.06, arm_z), (-0.60, 0.20, arm_z), (-0.64, 0.30, arm_z)),
        right=Arm((-0.02, -0.05, 1.19), (0.12, 0.06, arm_z), (0.08, 0.22, arm_z), (0.04, 0.32, arm_z)),
        head_skirt_to_z=1.17,
    )


def right_arm_crossing_under_the_head() -> Figure:
    """Bent over the parts box on the left, the left hand above the box and the right forearm
    reaching across under the head towards it, a few centimetres below the head's edge: from
    above the forearm continues the head, not the right shoulder."""
    return Figure(
        head_top=(-0.20, 0.10, 1.36),
        left=Arm((-0.36, -0.05, 1.19), (-0.55, 0.05, 1.08), (-0.62, 0.20, 1.15), (-0.66, 0.30, 1.15)),
        right=Arm((0.0, -0.05, 1.19), (-0.02, 0.10, 1.12), (-0.40, 0.18, 1.16), (-0.50, 0.26, 1.16)),
        head_skirt_to_z=1.17,
    )


def settled_posture(cfg, depth, n: int = 35, fps: float = 15.0, **overrides):
    """The posture of the ``n``-th frame of one depth image repeated (tracks and head heights
    settled), perceived with ``cfg``'s parameters and ``overrides``."""
    from agent.perception import Perceiver, PerceptionParams
    from agent.records import DepthFrame

    per = Perceiver(cfg, dataclasses.replace(PerceptionParams.from_config(cfg), **overrides))
    for k in range(n):
        post = per.process(DepthFrame(k, k / fps, depth))
    return post
