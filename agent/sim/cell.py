"""The virtual work cell: a FrameSource rendering a worker's session with exact ground truth."""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator

import numpy as np

from agent.config import CellConfig
from agent.geometry import Camera
from agent.records import DepthFrame, FrameTruth, ImuBatch, SourceItem
from agent.sim.body import N_PART_IDS, PART_IDS, Skeleton, solve_skeleton, torso_angle
from agent.sim.depth_kernels import NORMAL_TABLE, apply_depth_noise
from agent.sim.imu import gun_pose, synthesize_imu
from agent.sim.realism import STREAM, CellRealism, Realism
from agent.sim.render_kernels import part_statistics, render_plane, render_primitives
from agent.sim.scene import (
    ASSEMBLY_RADIUS_M,
    HAND_AT_CLAW_RADIUS_M,
    PART_RADIUS_M,
    Prims,
    add_gun,
    add_robot_arm,
    add_worker,
    claw_offset,
    static_scene,
)
from agent.sim.script import SessionScript
from agent.sim.variation import GestureVariation
from agent.sim.workers import WorkerProfile

#: fewer visible pixels than this (at 320x240; scaled with the image area) = "not visible"
MIN_VISIBLE_PX_320 = 8


class VirtualCell:
    """Renders ``n_cycles`` assembly cycles of ``worker`` as a camera and a screwgun IMU would.

    Iterating yields :class:`agent.records.SourceItem` with ground truth. Same config, worker
    and seed give identical bytes. ``realism`` turns on what real cells add (agent.sim.realism);
    off by default, and off it changes no byte.
    """

    realism: CellRealism | None = None

    def __init__(
        self,
        cfg: CellConfig,
        worker: WorkerProfile,
        n_cycles: int = 2,
        seed: int = 0,
        resolution: tuple[int, int] | None = None,
        inspection_share: float = 0.0,
        realism: Realism | None = None,
    ):
        cam_cfg = cfg.camera if resolution is None else cfg.camera.at_resolution(*resolution)
        self.cfg = cfg.with_camera(cam_cfg)
        self.camera_config = cam_cfg
        self.camera = Camera.from_config(cam_cfg)
        self.worker = worker
        self.seed = int(seed)
        self.n_cycles = n_cycles
        variation = None
        if realism is not None and realism.variation > 0:
            variation = GestureVariation(realism.variation, np.random.default_rng([self.seed, STREAM + 6]))
        self.script = SessionScript(
            self.cfg,
            worker,
            n_cycles,
            np.random.default_rng([self.seed, 1]),
            inspection_share=inspection_share,
            variation=variation,
        )
        self.fps = cam_cfg.fps
        self.n_frames = int(self.script.duration * self.fps)
        self.imu = synthesize_imu(self.cfg, self.script, worker, np.random.default_rng([self.seed, 2]))
        s = self.imu
        self._imu_received = ImuBatch(s.board_t, s.host_t, s.counter, s.accel_mps2, s.gyro_rps)
        drop_rng = np.random.default_rng([self.seed, 3])
        self._dropped = drop_rng.random(self.n_frames) < self.cfg.virtual_cell.depth_noise.dropped_frame_prob
        self._bg_depth, self._bg_id = self._render_static()
        self.min_visible_px = max(
            3, int(round(MIN_VISIBLE_PX_320 * cam_cfg.width * cam_cfg.height / (320 * 240)))
        )
        self.meta = {
            "source": "virtual-cell",
            "worker_id": worker.worker_id,
            "worker": dataclasses.asdict(worker),
            "seed": self.seed,
            "n_cycles": n_cycles,
            "variants": list(self.script.variants),
            "fps": self.fps,
            "imu_board_offset_s": self.imu.board_offset_s,
            "imu_board_drift_ppm": self.imu.board_drift_ppm,
            "imu_sensor": self.imu.sensor,
        }
        if inspection_share > 0:  # absent by default: existing recordings keep their bytes
            self.meta["inspection_share"] = float(inspection_share)
        if realism is not None and realism.enabled:
            self.realism = CellRealism(
                realism,
                self.cfg,
                self.camera,
                worker,
                self.script.stance,
                self.n_frames,
                self.script.duration,
                self.seed,
            )
            self.meta["realism"] = realism.to_dict()

    @property
    def segments(self):
        """Ground-truth gesture segments (label, t_start, t_end, cycle, gun_moved)."""
        return self.script.segments

    # ------------------------------------------------------------------ rendering
    def _render_static(self):
        cam = self.camera
        depth = np.full((cam.height, cam.width), np.inf)
        pid = np.full((cam.height, cam.width), -1, np.int16)
        n = cam.rotation.T @ np.array([0.0, 0.0, 1.0])
        render_plane(
            n[0], n[1], n[2], -cam.position[2], cam.fx, cam.fy, cam.cx, cam.cy, depth, pid, PART_IDS["floor"]
        )
        rows = static_scene(self.cfg).to_camera(cam.rotation, cam.position)
        render_primitives(rows, cam.fx, cam.fy, cam.cx, cam.cy, depth, pid)
        return depth, pid

    def dynamic_prims(self, t: float, skeleton: Skeleton | None) -> Prims:
        s = self.script
        p = Prims()
        robot = self.cfg.robot
        for side, point in (("right", robot.right_claw_m), ("left", robot.left_claw_m)):
            back = claw_offset(s.claw_empty[side], t)
            loaded = not any(a <= t < b for a, b in s.claw_empty[side])
            add_robot_arm(p, self.cfg, np.array(point), back, loaded)
        extra = self.realism
        if skeleton is not None:
            add_worker(p, self.worker, skeleton, clothing=None if extra is None else extra.clothing)
            centre, rot, _ = gun_pose(s, self.worker, t)
            add_gun(p, centre, rot)
            if extra is not None:
                extra.add_hose(p, centre, rot)
                extra.add_passers(p, t)
            for index, obj in enumerate(s.objects):
                entry = obj.place_at(t)
                if entry is None:
                    continue
                place, where = entry[1], entry[2]
                if place in ("left_hand", "right_hand"):
                    i = 0 if place == "left_hand" else 1
                    if extra is not None and extra.add_held_part(p, index, skeleton, i):
                        continue
                    hr = skeleton.hand_rots[i]
                    c = skeleton.hands[i] - hr[:, 2] * 0.025
                    p.capsule(c - hr[:, 0] * 0.06, c + hr[:, 0] * 0.06, PART_RADIUS_M, "part")
                elif place == "both_hands":
                    a, b = skeleton.hands[0], skeleton.hands[1]
                    dz = -0.03
                    if extra is not None and extra.assembly_over_hands(index):
                        dz = 0.017 + ASSEMBLY_RADIUS_M
                    p.capsule(a + np.array([0, 0, dz]), b + np.array([0, 0, dz]), ASSEMBLY_RADIUS_M, "part")
                elif place == "bench" and where is not None:
                    z = self.cfg.bench.top_height_m + ASSEMBLY_RADIUS_M
                    p.capsule(
                        [where[0] - 0.11, where[1], z],
                        [where[0] + 0.11, where[1], z],
                        ASSEMBLY_RADIUS_M,
                        "part",
                    )
        return p

    def render_clean(self, t: float, with_worker: bool = True):
        """Noise-free (depth metres (H, W), part id (H, W), skeleton or None) at time t."""
        cam = self.camera
        sk = solve_skeleton(self.worker, self.script.pose_at(t)) if with_worker else None
        depth = self._bg_depth.copy()
        pid = self._bg_id.copy()
        rows = self.dynamic_prims(t, sk).to_camera(cam.rotation, cam.position)
        render_primitives(rows, cam.fx, cam.fy, cam.cx, cam.cy, depth, pid)
        return depth, pid, sk

    def _noisy(self, depth_m: np.ndarray, frame_seed: int, k: int = 0) -> np.ndarray:
        """The sensor's frame ``k`` of noise-free ``depth_m``: the noise model, and the realism
        additions of the sensor when they are on."""
        n = self.cfg.virtual_cell.depth_noise
        c = self.cfg.camera
        sensor = None if self.realism is None else self.realism.sensor
        if sensor is not None:
            depth_m = sensor.before_noise(depth_m, k, self.camera)
        out = apply_depth_noise(
            depth_m,
            frame_seed,
            n.axial_a_m,
            n.axial_b_per_m,
            n.axial_c_m,
            n.disparity_step_m_per_m2,
            n.edge_dropout_prob,
            n.edge_jump_mm / 1000.0,
            n.random_dropout_prob,
            n.flying_pixel_prob,
            c.min_range_m,
            c.max_range_m,
            NORMAL_TABLE,
        )
        return out if sensor is None else sensor.after_noise(out, k)

    def empty_frame(self, index: int = 0) -> np.ndarray:
        """(H, W) uint16 depth of the cell with nobody in it (for calibration)."""
        depth, _, _ = self.render_clean(0.0, with_worker=False)
        return self._noisy(depth, self._frame_seed(index) ^ 0x5A5A, index)

    def _frame_seed(self, k: int) -> int:
        return int((self.seed * 1_000_003 + k * 7919 + 17) % (2**31 - 1))

    # ------------------------------------------------------------------ truth
    def truth(self, t: float, depth: np.ndarray, pid: np.ndarray, sk: Skeleton) -> FrameTruth:
        cam = self.camera
        counts, sums = part_statistics(depth, pid, cam.fx, cam.fy, cam.cx, cam.cy, N_PART_IDS)
        points = np.empty((3, 3))
        visible = np.zeros(3, bool)
        # head top: the highest point of the head; visible if the head is seen at all
        points[0] = sk.head_top
        visible[0] = counts[PART_IDS["head"]] >= self.min_visible_px
        for row, (part, centre) in enumerate(
            ((PART_IDS["left_hand"], sk.hands[0]), (PART_IDS["right_hand"], sk.hands[1])), 1
        ):
            if counts[part] >= self.min_visible_px:
                pc = sums[part] / counts[part]
                points[row] = cam.rotation @ pc + cam.position
                visible[row] = True
            else:
                points[row] = centre
        uv, _ = cam.project(points)
        inside = (uv[:, 0] >= 0) & (uv[:, 0] < cam.width) & (uv[:, 1] >= 0) & (uv[:, 1] < cam.height)
        visible &= inside
        label, seg = self.script.label_at(t)
        r = HAND_AT_CLAW_RADIUS_M
        return FrameTruth(
            label=label,
            segment=seg,
            points_m=points,
            pixels=uv,
            visible=visible,
            torso_angle_rad=torso_angle(sk),
            gun_moving=bool(self.script.gun.held_at(t)),
            hand_at_right_claw=bool(np.linalg.norm(points[2] - np.array(self.cfg.robot.right_claw_m)) <= r),
            hand_at_left_claw=bool(np.linalg.norm(points[1] - np.array(self.cfg.robot.left_claw_m)) <= r),
        )

    # ------------------------------------------------------------------ FrameSource
    def __len__(self) -> int:
        return self.n_frames

    def frame_time(self, k: int) -> float:
        return k / self.fps

    def item(self, k: int) -> SourceItem:
        """Frame ``k`` with the IMU samples received since frame k-1 and its ground truth."""
        if not 0 <= k < self.n_frames:
            raise IndexError(f"frame {k} out of range 0..{self.n_frames - 1}")
        t = self.frame_time(k)
        depth, pid, sk = self.render_clean(t)
        frame = DepthFrame(k, t, self._noisy(depth, self._frame_seed(k), k))
        return SourceItem(frame, self.imu_between(t - 1.0 / self.fps, t), self.truth(t, depth, pid, sk))

    def imu_between(self, t0: float, t1: float) -> ImuBatch:
        """IMU samples whose host receive time is in (t0, t1]."""
        return self._imu_received.received_between(t0, t1)

    def __iter__(self) -> Iterator[SourceItem]:
        pending = []
        for k in range(self.n_frames):
            item = self.item(k)
            if self._dropped[k]:
                pending.append(item.imu)  # the frame is lost, its IMU samples are not
                continue
            if pending:
                pending.append(item.imu)
                item = SourceItem(item.frame, ImuBatch.concat(pending), item.truth)
                pending = []
            yield item
