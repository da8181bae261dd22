"""What real cells have and the plain virtual cell lacks, each behind a seeded level.

:class:`Realism` is a frozen record of levels (0 = off, 1 = a typical real cell, up to
:data:`MAX_LEVEL`); the default is all off, so every existing dataset stays bit-identical.
:class:`CellRealism` is one session's draws: the worker's clothes, the gun's hose, the people who
pass behind, the IR bursts, and the depth effects of the sensor. Each addition draws from its
own random stream ``[seed, STREAM + i]``, so turning one on changes nothing of another and
nothing of the plain cell's streams. Sources for every constant: docs/virtual-cell.md, "Realism".
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from agent.config import CellConfig
from agent.errors import InputError
from agent.geometry import Camera
from agent.sim.body import BodyPose, Skeleton, solve_skeleton
from agent.sim.scene import GUN_HALF_M, PART_RADIUS_M, Clothing, Prims, add_worker
from agent.sim.sensor_realism import SensorRealism
from agent.sim.workers import WorkerProfile, make_worker

MAX_LEVEL = 2.0
#: the first of the random streams of the additions (the plain cell uses [seed, 1..3])
STREAM = 10

# --- loose sleeves and clothing. Ease (garment girth minus body girth) of a loose work jacket:
# 8-14 cm at the upper arm, 12-20 cm at the chest (W. Aldrich, Metric Pattern Cutting for
# Menswear, jacket and casual blocks); radius = girth / 2 pi.
SLEEVE_EASE_RADIUS_M = (0.013, 0.022)
TORSO_EASE_M = (0.019, 0.032)
#: folds standing off the sleeve, more when the elbow is bent (cloth bunches in the crook)
SLEEVE_FOLD_M = (0.006, 0.014)
SLEEVE_FOLDS = 4

# --- the gun's air hose: 8 x 12 mm polyurethane tube, the usual size for assembly screwdrivers
# (bores 6-10 mm: ISO 2398 hose sizes), hung from a balancer above the far side of the bench
HOSE_RADIUS_M = 0.006
HOSE_ANCHOR_FROM_GUN_REST_M = (0.10, 0.40, 1.05)  # x, y (away from the worker), z above the rest
HOSE_SLACK_M = (0.15, 0.40)
HOSE_SEGMENTS = 10

# --- held parts between hands and camera: the hose part (PART_RADIUS_M) draped over the back
# of the hand instead of lying in the palm
DRAPE_SHARE = 0.6  # of grasps at level 1
DRAPE_HALF_LENGTH_M = (0.07, 0.12)
DRAPE_DROOP_M = 0.05

# --- a second person walking behind the worker. Comfortable gait 1.27-1.46 m/s for adults
# under 60: R. W. Bohannon, "Comfortable and maximum walking speed of adults aged 20-79 years",
# Age and Ageing 26 (1997); arms swing at the stride frequency, about 0.9 Hz at that speed.
PASS_INTERVAL_S = 30.0  # mean time between two passes at level 1 (an assumption: a busy aisle)
WALK_SPEED_MPS = (1.2, 1.5)
ARM_SWING_HZ = 0.9
ARM_SWING_M = 0.15
#: the passer's path: this far behind the worker's stance (pelvis to pelvis), from x0 to x1
PASS_BEHIND_M = (0.50, 0.80)
PASS_X_M = 2.2


class RealismError(InputError):
    """A --realism string that names no addition or gives a level out of range."""


@dataclass(frozen=True)
class Realism:
    """Levels of each addition: 0 off (the default), 1 a typical real cell, up to MAX_LEVEL."""

    sleeves: float = 0.0  # loose sleeves and jacket: the arm's silhouette widened and wrinkled
    hose: float = 0.0  # the gun's air hose to a balancer above the far side of the bench
    occlusion: float = 0.0  # held parts draped over the hands, between hands and camera
    flicker: float = 0.0  # temporal depth flicker (zero-mean over time)
    multipath: float = 0.0  # depth pushed back near the bench's front edge
    ir_interference: float = 0.0  # bursts of holes and speckle from another sensor's pattern
    passer_by: float = 0.0  # a second person walking behind the worker
    variation: float = 0.0  # gestures done differently from one repetition to the next

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if not isinstance(v, (int, float)) or not 0.0 <= float(v) <= MAX_LEVEL:
                raise RealismError(f"realism.{f.name}: must be a level in [0, {MAX_LEVEL:g}], got {v!r}")

    @classmethod
    def names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(cls))

    @classmethod
    def rough(cls) -> Realism:
        """Every addition at level 1."""
        return cls(**{n: 1.0 for n in cls.names()})

    @classmethod
    def only(cls, name: str, level: float = 1.0) -> Realism:
        """One addition alone."""
        return cls.parse(f"{name}={level}")

    @classmethod
    def parse(cls, text: str) -> Realism:
        """``rough``, ``off`` or ``name=level,name=level`` (a bare name means level 1)."""
        text = text.strip()
        if text == "rough":
            return cls.rough()
        if text in ("", "off"):
            return cls()
        levels: dict[str, float] = {}
        for item in text.split(","):
            name, _, value = item.strip().partition("=")
            name = name.strip()
            if name not in cls.names():
                raise RealismError(
                    f"realism: {name!r} is no addition (one of {', '.join(cls.names())}, or 'rough')"
                )
            try:
                levels[name] = float(value) if value.strip() else 1.0
            except ValueError:
                raise RealismError(f"realism.{name}: level must be a number, got {value!r}") from None
        return cls(**levels)

    @property
    def enabled(self) -> bool:
        return any(getattr(self, n) > 0 for n in self.names())

    def label(self) -> str:
        """``rough`` when every addition is at 1, else the levels that are on."""
        if self == Realism.rough():
            return "rough"
        return ",".join(f"{n}={getattr(self, n):g}" for n in self.names() if getattr(self, n) > 0) or "off"

    def to_dict(self) -> dict:
        return {n: float(getattr(self, n)) for n in self.names()}


@dataclass(frozen=True)
class Pass:
    t0: float
    t1: float
    x0: float
    direction: float  # +1 walks towards +x
    y: float
    speed: float
    phase: float


class CellRealism:
    """One session's draws of every addition that is on; hooks for the cell's renderer."""

    def __init__(
        self,
        realism: Realism,
        cfg: CellConfig,
        camera: Camera,
        worker: WorkerProfile,
        stance_xy: np.ndarray,
        n_frames: int,
        duration: float,
        seed: int,
    ):
        self.r = realism
        self.cfg = cfg

        def rng(i: int) -> np.random.Generator:
            return np.random.default_rng([seed, STREAM + i])

        self.clothing: Clothing | None = None
        if realism.sleeves > 0:
            g = rng(0)
            lv = realism.sleeves
            self.clothing = Clothing(
                sleeve_ease_m=lv * float(g.uniform(*SLEEVE_EASE_RADIUS_M)),
                torso_ease_m=lv * float(g.uniform(*TORSO_EASE_M)),
                fold_m=lv * g.uniform(*SLEEVE_FOLD_M, (2, 2, SLEEVE_FOLDS)),
                fold_at=g.uniform(0.15, 0.85, (2, 2, SLEEVE_FOLDS)),
                fold_angle=g.uniform(0.0, 2 * np.pi, (2, 2, SLEEVE_FOLDS)),
            )
        if realism.hose > 0:
            g = rng(1)
            rest = np.array(cfg.gun_rest_m)
            self.hose_anchor = rest + np.array(HOSE_ANCHOR_FROM_GUN_REST_M) + g.normal(0.0, 0.05, 3)
            slack = realism.hose * float(g.uniform(*HOSE_SLACK_M))
            self.hose_length = float(np.linalg.norm(self.hose_anchor - rest)) + slack
        # per held object: draped over the hand or not, and how; drawn lazily in object order
        self._drape_rng = rng(2)
        self._drapes: dict[int, tuple[bool, float, float]] = {}
        self.passes: list[Pass] = []
        if realism.passer_by > 0:
            g = rng(5)
            sex = "female" if g.random() < 0.5 else "male"
            self.passer = make_worker(g, "passer", sex)
            t = float(g.exponential(PASS_INTERVAL_S / realism.passer_by))
            while t < duration:
                speed = float(g.uniform(*WALK_SPEED_MPS))
                direction = 1.0 if g.random() < 0.5 else -1.0
                y = float(stance_xy[1] - g.uniform(*PASS_BEHIND_M))
                t1 = t + 2 * PASS_X_M / speed
                self.passes.append(Pass(t, t1, -direction * PASS_X_M, direction, y, speed, g.uniform(0, 6.3)))
                t = t1 + float(g.exponential(PASS_INTERVAL_S / realism.passer_by))
        self.sensor = SensorRealism(realism, cfg, camera, n_frames, rng(4), seed)

    # ------------------------------------------------------------------ scene
    def drape(self, obj_index: int) -> tuple[bool, float, float]:
        """(draped, half length, sag side) of held object ``obj_index``; the same every frame."""
        while len(self._drapes) <= obj_index:
            g = self._drape_rng
            draped = bool(g.random() < min(1.0, DRAPE_SHARE * self.r.occlusion))
            self._drapes[len(self._drapes)] = (
                draped,
                float(g.uniform(*DRAPE_HALF_LENGTH_M)),
                float(g.uniform(-1.0, 1.0)),
            )
        return self._drapes[obj_index]

    def add_held_part(self, p: Prims, obj_index: int, sk: Skeleton, hand: int) -> bool:
        """Draw a held part over the back of the hand if it is draped; False: draw it as usual."""
        if self.r.occlusion <= 0:
            return False
        draped, half, side = self.drape(obj_index)
        if not draped:
            return False
        hr = sk.hand_rots[hand]
        # the hand's thickness axis points up and away from the palm: the drape lies on the back
        c = sk.hands[hand] + hr[:, 2] * (0.017 + PART_RADIUS_M)
        a = c - hr[:, 0] * half + hr[:, 1] * 0.02 * side
        b = c + hr[:, 0] * half - hr[:, 1] * 0.02 * side
        down = np.array([0.0, 0.0, -DRAPE_DROOP_M])
        p.capsule(a, b, PART_RADIUS_M, "part")
        p.capsule(a, a + down - hr[:, 0] * 0.03, PART_RADIUS_M, "part")
        p.capsule(b, b + down + hr[:, 0] * 0.03, PART_RADIUS_M, "part")
        return True

    def assembly_over_hands(self, obj_index: int) -> bool:
        """The lifted assembly passes over the hands (between them and the camera)."""
        return self.r.occlusion > 0 and self.drape(obj_index)[0]

    def add_hose(self, p: Prims, gun_centre: np.ndarray, gun_rot: np.ndarray) -> None:
        """A sagging tube from the gun's tail to the balancer: a parabola of the hose's length."""
        if self.r.hose <= 0:
            return
        start = gun_centre - gun_rot[:, 1] * GUN_HALF_M[0] + gun_rot[:, 2] * 0.01
        end = self.hose_anchor
        chord = float(np.linalg.norm(end - start))
        # parabola of sag s over a chord d has length ~ d + 8 s^2 / (3 d)
        sag = np.sqrt(max(3.0 * chord * (self.hose_length - chord) / 8.0, 0.0))
        s = np.linspace(0.0, 1.0, HOSE_SEGMENTS + 1)
        pts = start[None] + s[:, None] * (end - start)[None]
        pts[:, 2] -= 4.0 * sag * s * (1.0 - s)
        floor = self.cfg.bench.top_height_m + HOSE_RADIUS_M
        pts[:, 2] = np.maximum(pts[:, 2], np.minimum(floor, start[2]))
        for i in range(HOSE_SEGMENTS):
            p.capsule(pts[i], pts[i + 1], HOSE_RADIUS_M, "hose")

    def add_passers(self, p: Prims, t: float) -> None:
        for ps in self.passes:
            if ps.t0 <= t < ps.t1:
                p_x = ps.x0 + ps.direction * ps.speed * (t - ps.t0)
                swing = ARM_SWING_M * np.sin(2 * np.pi * ARM_SWING_HZ * (t - ps.t0) + ps.phase)
                w = self.passer
                hang = w.shoulder_height_m - 0.9 * (w.upper_arm_m + w.forearm_m + 0.45 * w.hand_m)
                half = 0.5 * w.shoulder_breadth_m
                pose = BodyPose(
                    pelvis_xy=np.array([p_x, ps.y]),
                    yaw=float(-ps.direction * np.pi / 2),
                    lean=0.05,
                    head_yaw=0.0,
                    head_pitch=0.0,
                    # hands hang by the sides, swinging in opposition along the walk
                    left_hand=np.array([p_x + ps.direction * swing, ps.y + ps.direction * half, hang]),
                    right_hand=np.array([p_x - ps.direction * swing, ps.y - ps.direction * half, hang]),
                    left_swivel=0.0,
                    right_swivel=0.0,
                )
                add_worker(p, w, solve_skeleton(w, pose), part="passer_by")
