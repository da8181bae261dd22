"""A worker's session as a script: assembly cycles -> gestures -> key poses on smooth tracks.

Each gesture is a short sequence of hand targets (claws, work point, gun, box) reached with
minimum-jerk motion; the torso leans as far as the reach needs and turns towards where the
hands go, the head looks at them. Style (speed, amplitude, offsets, swivel, sloppiness) comes
from the worker, variability from the session's random generator. The script also records the
world's discrete events: parts in claws and hands, the gun at rest or in the hand, the motor
running, knocks on the bench, robot reloads. Ground-truth segments are the gestures' spans.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from agent.config import CellConfig
from agent.sim.body import BodyPose, arm_reach, rot_x, rot_z, spine_length
from agent.sim.tracks import SmoothNoise, Track
from agent.sim.variation import GestureVariation
from agent.sim.workers import WorkerProfile

NOMINAL = "nominal"
SCREW_LATER = "screw-later"

#: the label of the scripted inspection, a gesture outside the assembly's five (off by default)
INSPECTION = 6

# the cycle's gesture orders (docs/assembly.md); the first two are swapped in "swapped" cycles
ORDERS = {
    NOMINAL: (1, 2, 3, 4, 2, 3, 4, 5),
    SCREW_LATER: (1, 2, 3, 2, 3, 4, 4, 5),
}


@dataclass(frozen=True)
class Segment:
    label: int
    t_start: float
    t_end: float
    cycle: int
    gun_moved: bool = False  # the gun moved during this segment (screwing, or case 2)


@dataclass
class GunState:
    """Where the gun is: a list of (t_start, pose) 'rest' spans and 'held' spans."""

    rest: list = field(default_factory=list)  # (t_from, position (3,), yaw)
    held: list = field(default_factory=list)  # (t_from, t_to)
    motor: list = field(default_factory=list)  # (t_from, t_to) screwing
    knocks: list = field(default_factory=list)  # (t, amplitude m/s^2)

    def held_at(self, t: float) -> bool:
        return any(a <= t < b for a, b in self.held)

    def rest_pose(self, t: float):
        pose = self.rest[0]
        for entry in self.rest:
            if entry[0] <= t:
                pose = entry
        return pose[1], pose[2]


@dataclass
class Carried:
    """A part or the assembly: where it is over time, as (t_from, place) entries."""

    kind: str  # "part" or "assembly"
    places: list = field(default_factory=list)  # (t_from, place, position or None)

    def place_at(self, t: float):
        cur = None
        for entry in self.places:
            if entry[0] <= t:
                cur = entry
        return cur


class SessionScript:
    """Build the whole session's tracks and events for one worker."""

    def __init__(
        self,
        cfg: CellConfig,
        worker: WorkerProfile,
        n_cycles: int,
        rng: np.random.Generator,
        *,
        inspection_share: float = 0.0,
        variation: GestureVariation | None = None,
    ):
        self.variation = variation  # per-repetition speed, amplitude and path (agent.sim.variation)
        if n_cycles < 1:
            raise ValueError(f"n_cycles must be >= 1, got {n_cycles}")
        if not 0.0 <= inspection_share <= 1.0:
            raise ValueError(f"inspection_share must be within 0..1, got {inspection_share}")
        self.cfg, self.w, self.rng = cfg, worker, rng
        # 0 draws nothing from rng, so sessions without inspections stay bit-identical
        self.inspection_share = float(inspection_share)
        self.var = worker.variability
        h_b = cfg.bench.top_height_m
        bench_cx = 0.5 * (cfg.bench.x_range_m[0] + cfg.bench.x_range_m[1])
        ox, oy = worker.work_offset_m
        self.work = np.array([bench_cx + ox, 0.22 + oy, h_b + 0.10])
        self.home = {
            "left": self.work + np.array([-0.15, -0.07, -0.05]),
            "right": self.work + np.array([0.15, -0.07, -0.05]),
        }
        sx, sy = worker.stance_offset_m
        self.stance = np.array([bench_cx + sx, -0.17 + sy])
        self.claw = {"right": np.array(cfg.robot.right_claw_m), "left": np.array(cfg.robot.left_claw_m)}
        self.t = 0.0
        self.hand = {"left": Track(self.home["left"]), "right": Track(self.home["right"])}
        self.pelvis = Track(self.stance)
        self.yaw = Track(0.0)
        self.lean = Track(np.radians(worker.base_lean_deg))
        self.head_yaw = Track(0.0)
        self.head_pitch = Track(np.radians(25.0))
        sw = np.radians(worker.elbow_swivel_deg)
        self.swivel = {"left": Track(sw), "right": Track(sw)}
        self.noise_hand = {k: SmoothNoise(rng, 3, 0.006 * worker.fidget + 0.002) for k in ("left", "right")}
        self.noise_torso = SmoothNoise(rng, 4, 1.0)
        self.segments: list[Segment] = []
        self.gun = GunState()
        gun_rest = np.array(cfg.gun_rest_m)
        self.gun_pos = gun_rest + np.array([0.0, 0.0, 0.0])
        self.gun_yaw = float(rng.uniform(-0.3, 0.3))
        self.gun.rest.append((-1e9, self.gun_pos.copy(), self.gun_yaw))
        self.objects: list[Carried] = []
        self.held: dict[str, Carried | None] = {"left": None, "right": None}
        self.assembly: Carried | None = None
        self.claw_part = {
            "right": self._new_part_in_claw("right", -1e9),
            "left": self._new_part_in_claw("left", -1e9),
        }
        self.claw_empty: dict[str, list] = {"right": [], "left": []}  # (t_taken, t_reloaded)
        self.variants: list[str] = []
        self._build(n_cycles)
        for tr in (
            self.pelvis,
            self.yaw,
            self.lean,
            self.head_yaw,
            self.head_pitch,
            *self.hand.values(),
            *self.swivel.values(),
        ):
            tr.freeze()
        self.duration = self.t

    # ---------------------------------------------------------------- helpers
    def _dur(self, base: float) -> float:
        return base / self.w.speed * float(self.rng.uniform(1 - 0.12 * self.var, 1 + 0.12 * self.var))

    def _jit(self, sigma: float) -> np.ndarray:
        return self.rng.normal(0.0, sigma * self.var, 3)

    def _new_part_in_claw(self, side: str, t: float) -> Carried:
        part = Carried("part", [(t, f"claw_{side}", None)])
        self.objects.append(part)
        return part

    def _shoulders(self, yaw: float, lean: float) -> np.ndarray:
        w = self.w
        r = rot_z(yaw) @ rot_x(-lean)
        pelvis = np.array([self.pelvis.last[0], self.pelvis.last[1], w.hip_height_m])
        neck = pelvis + r @ np.array([0.0, 0.0, spine_length(w)])
        half = 0.5 * w.shoulder_breadth_m
        return np.stack([neck + r @ np.array([-half, 0, -0.035]), neck + r @ np.array([half, 0, -0.035])])

    def _yaw_towards(self, points: list[np.ndarray]) -> float:
        c = np.mean(points, axis=0)
        d = c[:2] - self.pelvis.last
        ang = np.arctan2(-d[0], max(d[1], 0.05))
        return float(np.clip(self.w.twist_gain * ang, -0.9, 0.9))

    def _lean_for(self, left: np.ndarray, right: np.ndarray, yaw: float) -> float:
        base = np.radians(self.w.base_lean_deg)
        reach = 0.93 * arm_reach(self.w)
        for lean in np.linspace(base, np.radians(50.0), 24):
            sh = self._shoulders(yaw, lean)
            if np.linalg.norm(left - sh[0]) <= reach and np.linalg.norm(right - sh[1]) <= reach:
                return float(lean)
        return float(np.radians(50.0))

    def pose_to(self, duration: float, left=None, right=None, look=None, extra_yaw: float = 0.0) -> float:
        """Move hands (None = stay) to targets over ``duration`` from now; torso and head follow."""
        if self.variation is not None:
            left, right, duration = self.variation.adjust(self, left, right, duration)
        t0 = self.t
        t1 = t0 + duration
        lt = self.hand["left"].last if left is None else np.asarray(left, float)
        rt = self.hand["right"].last if right is None else np.asarray(right, float)
        active = [p for p, moved in ((lt, left is not None), (rt, right is not None)) if moved] or [lt, rt]
        yaw = self._yaw_towards(active) + extra_yaw
        lean = self._lean_for(lt, rt, yaw)
        for side, target in (("left", left), ("right", right)):
            if target is not None:
                lag = float(self.rng.uniform(0.0, 0.08))
                self.hand[side].move(t0 + lag, t1 + lag * 0.5, target)
        self.yaw.move(t0, t1, yaw)
        self.lean.move(t0, t1, lean)
        if look is None:
            look = np.mean(active, axis=0)
        d = np.asarray(look)[:2] - self.pelvis.last
        self.head_yaw.move(
            t0, t0 + 0.7 * duration, float(np.clip(np.arctan2(-d[0], max(d[1], 0.05)) - yaw, -0.6, 0.6))
        )
        self.head_pitch.move(t0, t0 + 0.7 * duration, float(np.radians(self.rng.uniform(25, 45))))
        self.t = t1 + 0.04
        return t1

    def hold(self, duration: float) -> None:
        self.t += max(duration, 0.0)

    def _hold_at(self, side: str, t: float, place: str) -> None:
        obj = self.held[side]
        if obj is not None:
            obj.places.append((t, place, None))

    # ---------------------------------------------------------------- gestures
    def take(self, side: str) -> tuple[float, float]:
        """G1 (right claw) or G2 (left claw): reach, grasp the hanging part, bring it back."""
        start = self.t
        claw = self.claw[side]
        sign = 1.0 if side == "right" else -1.0
        pre = claw + np.array([0.0, -0.07, -0.03]) + self._jit(0.015)
        self.pose_to(self._dur(0.6), **{side: pre}, look=claw)
        grasp = claw + self._jit(0.008)
        self.pose_to(self._dur(0.25), **{side: grasp}, look=claw)
        self.hold(self._dur(0.35))
        t_take = self.t
        part = self.claw_part[side]
        part.places.append((t_take, f"{side}_hand", None))
        self.held[side] = part
        self.claw_empty[side].append((t_take, t_take + self.cfg.robot.reload_s))
        self.claw_part[side] = self._new_part_in_claw(side, t_take + self.cfg.robot.reload_s)
        back = self.work + np.array([sign * 0.08, -0.03, 0.02]) * self.w.amplitude + self._jit(0.02)
        self.pose_to(self._dur(0.7), **{side: back})
        return start, self.t

    def _move_gun(self, to: np.ndarray, yaw: float) -> None:
        """Right hand fetches the gun where it lies and sets it down at ``to`` (case 2 or screwing)."""
        self.pose_to(self._dur(0.45), right=self.gun_pos + np.array([0.0, 0.0, 0.06]) + self._jit(0.01))
        self.hold(self._dur(0.12))
        t_pick = self.t
        self.pose_to(self._dur(0.5), right=to + np.array([0.0, 0.0, 0.07]))
        self.hold(self._dur(0.1))
        t_put = self.t
        self.gun.held.append((t_pick, t_put))
        self.gun_pos, self.gun_yaw = to.copy(), yaw
        self.gun.rest.append((t_put, self.gun_pos.copy(), self.gun_yaw))

    def _gun_aside(self) -> None:
        x0, x1 = self.cfg.bench.x_range_m
        to = np.array(self.cfg.gun_rest_m) + np.array(
            [self.rng.uniform(-0.05, 0.15), self.rng.uniform(-0.05, 0.12), 0.0]
        )
        to[0] = min(to[0], x1 - 0.1)
        self._move_gun(to, float(self.rng.uniform(-0.5, 0.5)))

    def join(self, knock: bool, move_gun: bool) -> tuple[float, float, bool]:
        """G3: both hands meet at the work point and press/twist the parts together."""
        start = self.t
        for side in ("left", "right"):
            self._hold_at(side, start, f"{side}_hand")
        if move_gun:
            self._gun_aside()
        if self.rng.random() < 0.35 + 0.6 * self.w.sloppiness:
            # the right hand reaches to the side, next to where the gun lies (the clamp, the
            # second hose end): from above much like fetching the gun, as on the real bench
            side = 0.6 * self.gun_pos + 0.4 * (self.work + np.array([0.17, 0.0, -0.1]))
            self.pose_to(self._dur(0.45), right=side + np.array([0.0, 0.0, 0.06]) + self._jit(0.02))
            self.hold(self._dur(0.12))
        meet = self.work + self._jit(0.015)
        self.pose_to(
            self._dur(0.5), left=meet + np.array([-0.045, 0, 0]), right=meet + np.array([0.045, 0, 0])
        )
        n_push = int(self.rng.integers(2, 5))
        knock_at = int(self.rng.integers(0, n_push)) if knock else -1
        for k in range(n_push):
            d = self._dur(0.22)
            off = np.array(
                [self.rng.uniform(-0.01, 0.01), self.rng.uniform(0.0, 0.02), self.rng.uniform(-0.025, -0.01)]
            )
            self.pose_to(
                d, left=meet + np.array([-0.035, 0, 0]) + off, right=meet + np.array([0.035, 0, 0]) + off
            )
            if k == knock_at and not self.gun.held_at(self.t):
                self.gun.knocks.append((self.t, float(self.rng.uniform(4.0, 14.0))))
            self.pose_to(d, left=meet + np.array([-0.045, 0, 0]), right=meet + np.array([0.045, 0, 0]))
        t_place = self.t
        if self.assembly is None:
            self.assembly = Carried("assembly")
            self.objects.append(self.assembly)
        for side in ("left", "right"):
            obj = self.held[side]
            if obj is not None:
                obj.places.append((t_place, "gone", None))
                self.held[side] = None
        self.assembly.places.append((t_place, "bench", self.work.copy()))
        self.pose_to(
            self._dur(0.5),
            left=self.home["left"] + self._jit(0.015),
            right=self.home["right"] + self._jit(0.015),
        )
        return start, self.t, move_gun

    def screw(self) -> tuple[float, float]:
        """G4: fetch the gun, screw at the work point (left hand steadies the part), put it down."""
        start = self.t
        self.pose_to(self._dur(0.45), right=self.gun_pos + np.array([0.0, 0.0, 0.06]) + self._jit(0.01))
        self.hold(self._dur(0.12))
        t_pick = self.t
        at = self.work + np.array([0.03, -0.01, 0.08]) + self._jit(0.012)
        self.pose_to(
            self._dur(0.5), left=self.work + np.array([-0.06, 0.0, -0.01]) + self._jit(0.01), right=at
        )
        t_motor = self.t
        screw_s = self._dur(1.5)
        n = max(2, int(screw_s / 0.3))
        for _ in range(n):
            self.pose_to(screw_s / n, right=at + self._jit(0.004))
        self.gun.motor.append((t_motor, self.t))
        if self.rng.random() < 0.5 * self.w.sloppiness:
            to = self.work + np.array([self.rng.uniform(0.12, 0.2), self.rng.uniform(-0.06, 0.04), 0.0])
        else:
            to = np.array(self.cfg.gun_rest_m) + self._jit(0.02) * np.array([1, 1, 0])
        to[2] = self.cfg.bench.top_height_m
        self.pose_to(self._dur(0.5), right=to + np.array([0.0, 0.0, 0.07]))
        self.hold(self._dur(0.1))
        t_put = self.t
        self.gun.held.append((t_pick, t_put))
        self.gun_pos, self.gun_yaw = to.copy(), float(self.rng.uniform(-0.4, 0.4))
        self.gun.rest.append((t_put, self.gun_pos.copy(), self.gun_yaw))
        self.pose_to(
            self._dur(0.45),
            left=self.home["left"] + self._jit(0.015),
            right=self.home["right"] + self._jit(0.015),
        )
        return start, self.t

    def box(self, move_gun: bool) -> tuple[float, float, bool]:
        """G5: pick up the finished hose and put it in the box on the worker's left."""
        start = self.t
        if move_gun:
            self._gun_aside()
        grab = self.work + self._jit(0.01)
        self.pose_to(
            self._dur(0.45), left=grab + np.array([-0.06, 0, 0.02]), right=grab + np.array([0.06, 0, 0.02])
        )
        self.hold(self._dur(0.15))
        t_lift = self.t
        if self.assembly is not None:
            self.assembly.places.append((t_lift, "both_hands", None))
        bc = np.array(self.cfg.box.centre_m)
        top = bc[2] + self.cfg.box.size_m[2] + 0.10
        drop = np.array([bc[0], bc[1], top]) + self._jit(0.03)
        self.pose_to(
            self._dur(0.9),
            left=drop + np.array([-0.05, 0, 0]),
            right=drop + np.array([0.06, 0, 0]),
            look=drop,
        )
        self.hold(self._dur(0.15))
        if self.assembly is not None:
            self.assembly.places.append((self.t, "box", None))
            self.assembly = None
        self.pose_to(
            self._dur(0.7),
            left=self.home["left"] + self._jit(0.015),
            right=self.home["right"] + self._jit(0.015),
        )
        return start, self.t, move_gun

    def inspect(self) -> tuple[float, float]:
        """The inspection (label INSPECTION): lift the joined hose off the work point, turn it in
        front of the eyes, put it back."""
        start = self.t
        grab = self.work + self._jit(0.01)
        self.pose_to(
            self._dur(0.4), left=grab + np.array([-0.06, 0, 0.02]), right=grab + np.array([0.06, 0, 0.02])
        )
        self.hold(self._dur(0.1))
        if self.assembly is not None:
            self.assembly.places.append((self.t, "both_hands", None))
        # chest height a hand's breadth in front of the face: where a person brings a part to look at it
        eyes = np.array([self.stance[0], self.stance[1] + 0.32, self.w.stature_m - 0.38]) + self._jit(0.02)
        self.pose_to(
            self._dur(0.5),
            left=eyes + np.array([-0.07, 0, 0]),
            right=eyes + np.array([0.07, 0, 0]),
            look=eyes,
        )
        n_turns = int(self.rng.integers(3, 6))
        for k in range(n_turns):
            tilt = 0.045 if k % 2 == 0 else -0.045
            self.pose_to(
                self._dur(0.3),
                left=eyes + np.array([-0.07, -0.5 * tilt, tilt]),
                right=eyes + np.array([0.07, 0.5 * tilt, -tilt]),
                look=eyes,
            )
        put = self.work + self._jit(0.01)
        self.pose_to(
            self._dur(0.5), left=put + np.array([-0.06, 0, 0.02]), right=put + np.array([0.06, 0, 0.02])
        )
        if self.assembly is not None:
            self.assembly.places.append((self.t, "bench", self.work.copy()))
        self.pose_to(
            self._dur(0.45),
            left=self.home["left"] + self._jit(0.015),
            right=self.home["right"] + self._jit(0.015),
        )
        return start, self.t

    def idle(self, mean_s: float) -> None:
        """A pause between gestures, with small fidgets of hands, head and trunk."""
        pause = mean_s * float(self.rng.uniform(0.5, 1.8))
        end = self.t + pause
        if self.rng.random() < self.w.fidget and pause > 0.4:
            side = "left" if self.rng.random() < 0.5 else "right"
            p = self.hand[side].last + self.rng.normal(0, 0.03, 3) * np.array([1, 1, 0.5])
            self.pose_to(min(0.5, pause * 0.5), **{side: p})
        if self.rng.random() < 0.4:
            tt = self.t
            self.head_yaw.move(tt, tt + 0.4, float(self.rng.uniform(-0.3, 0.3)))
        self.t = max(self.t, end)

    # ---------------------------------------------------------------- session
    def _build(self, n_cycles: int) -> None:
        sc = self.cfg.virtual_cell.session
        self.idle(1.0)
        for cycle in range(n_cycles):
            variant = NOMINAL if self.rng.random() < sc.nominal_share else SCREW_LATER
            order = list(ORDERS[variant])
            if self.rng.random() < sc.swapped_share_of_nominal:
                order[0], order[1] = order[1], order[0]
            self.variants.append(variant + ("/swapped" if order[0] == 2 else ""))
            # case 2: the gun moved without screwing; most often between gestures (tidying the
            # bench), else while joining or before boxing
            case2 = self.rng.random() < sc.case2_gun_move_share
            case2_idle = case2 and self.rng.random() < 0.5
            case2_at = int(self.rng.choice([i for i, g in enumerate(order) if g in (3, 5)])) if case2 else -1
            knock = self.rng.random() < sc.knock_share
            knock_at = int(self.rng.choice([i for i, g in enumerate(order) if g == 3])) if knock else -1
            inspect_after = -1
            if self.inspection_share > 0 and self.rng.random() < self.inspection_share:
                # after a join (the assembly on the bench) or just before boxing
                after = [i for i, g in enumerate(order) if g == 3] + [len(order) - 2]
                inspect_after = int(self.rng.choice(sorted(set(after))))
            for i, g in enumerate(order):
                moved = False
                if g == 1:
                    a, b = self.take("right")
                elif g == 2:
                    a, b = self.take("left")
                elif g == 3:
                    a, b, moved = self.join(knock=i == knock_at, move_gun=i == case2_at and not case2_idle)
                elif g == 4:
                    a, b = self.screw()
                    moved = True
                else:
                    a, b, moved = self.box(move_gun=i == case2_at and not case2_idle)
                self.segments.append(Segment(g, a, b, cycle, moved))
                self.idle(self.w.pause_s)
                if case2_idle and i == case2_at:
                    self._gun_aside()
                    self.idle(self.w.pause_s)
                if i == inspect_after:
                    a, b = self.inspect()
                    self.segments.append(Segment(INSPECTION, a, b, cycle))
                    self.idle(self.w.pause_s)
            self.idle(1.2)
        self.idle(0.8)

    # ---------------------------------------------------------------- evaluation
    def pose_at(self, t: float) -> BodyPose:
        nt = self.noise_torso(t)
        p = self.pelvis(t) + 0.01 * nt[:2]
        return BodyPose(
            pelvis_xy=p,
            yaw=float(self.yaw(t)[0] + 0.02 * nt[2]),
            lean=float(self.lean(t)[0] + 0.015 * nt[3]),
            head_yaw=float(self.head_yaw(t)[0]),
            head_pitch=float(self.head_pitch(t)[0]),
            left_hand=self.hand["left"](t) + self.noise_hand["left"](t),
            right_hand=self.hand["right"](t) + self.noise_hand["right"](t),
            left_swivel=float(self.swivel["left"](t)[0]),
            right_swivel=float(self.swivel["right"](t)[0]),
        )

    def label_at(self, t: float) -> tuple[int, int]:
        """(label, segment index) at time t; (0, -1) between gestures."""
        for i, s in enumerate(self.segments):
            if s.t_start <= t < s.t_end:
                return s.label, i
        return 0, -1
