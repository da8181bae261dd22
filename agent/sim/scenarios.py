"""The generalisation scenarios: workers the bundled model never saw, in cells unlike workcell-7's.

Each scenario is a whole virtual cell (its :class:`~agent.config.CellConfig`): the scene's true
geometry, which is also the correct config for the agent that runs in it. Camera, bench and
fixtures move together as a real installation would (the claws, box and gun rest keep their
place relative to the bench top). The workers and their session seeds live here and nowhere
else, so the benchmark (``tools/bench_generalization.py``) and its tests draw the same people:
``scenario_workers`` returns the same workers in every scenario (scaled in the stature ones),
with the same session seeds, so that two scenarios differ by the cell, not by who works in it.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from agent.config import CellConfig, config_from_dict
from agent.sim.cells import moved_camera, random_cell_config
from agent.sim.workers import WorkerProfile, make_workers, scaled_to_stature

#: Seed of the scenario workers (``make_workers(n, seed=WORKERS_SEED)``); no other benchmark,
#: dataset or test uses it (workcell-7 is seed 7, commissioning 1601, the demo 20261213, the
#: development set of docs/training.md 4343).
WORKERS_SEED = 1717
#: Session seed of scenario worker ``i``: SESSION_SEED_BASE + i (workcell-7's sessions are 700+).
SESSION_SEED_BASE = 171_700
#: Seed of the random cell scenario's geometry draw.
RANDOM_CELL_SEED = 1717
#: Workers per scenario in the benchmark.
N_WORKERS = 2
#: How much noisier than the Kinect noise model the noisy scenario's camera is, and how many of
#: its frames never arrive.
NOISE_FACTOR = 2.0
NOISY_DROPPED_FRAME_PROB = 0.05


@dataclass(frozen=True)
class Scenario:
    """One cell to measure in: its name, what differs from the default cell, its geometry."""

    name: str
    what: str
    cell: CellConfig
    stature_m: float | None = None  # the workers scaled to this stature (None: as drawn)


def session_seed(worker_index: int) -> int:
    """The session seed of scenario worker ``worker_index`` (the same in every scenario)."""
    return SESSION_SEED_BASE + int(worker_index)


def scenario_workers(n: int = N_WORKERS, stature_m: float | None = None) -> list[WorkerProfile]:
    """The scenario workers (alternating sexes, as :func:`make_workers`), scaled to ``stature_m``."""
    # drawn as the benchmark's N_WORKERS always, so that fewer are the same people
    workers = make_workers(max(n, N_WORKERS), seed=WORKERS_SEED)[:n]
    if stature_m is None:
        return workers
    return [scaled_to_stature(w, stature_m) for w in workers]


def _checked(cfg: CellConfig) -> CellConfig:
    """``cfg`` through the config's own validation: every scenario is a config the agent accepts."""
    return config_from_dict(cfg.to_dict())


def moved_bench(cfg: CellConfig, top_height_m: float) -> CellConfig:
    """``cfg`` with the bench top at ``top_height_m`` and the claw take points, box and gun rest
    moved up or down with it."""
    dz = top_height_m - cfg.bench.top_height_m
    d = cfg.to_dict()
    d["bench"]["top_height_m"] = float(top_height_m)
    for key in ("right_claw_m", "left_claw_m"):
        d["robot"][key][2] = float(d["robot"][key][2] + dz)
    d["box"]["centre_m"][2] = float(d["box"]["centre_m"][2] + dz)
    d["gun_rest_m"][2] = float(d["gun_rest_m"][2] + dz)
    return config_from_dict(d)


def noisier(cfg: CellConfig, factor: float, dropped_frame_prob: float) -> CellConfig:
    """``cfg``'s virtual camera with ``factor`` times the axial noise and random dropouts, and
    ``dropped_frame_prob`` of its frames lost."""
    n = cfg.virtual_cell.depth_noise
    noise = dataclasses.replace(
        n,
        axial_a_m=n.axial_a_m * factor,
        axial_b_per_m=n.axial_b_per_m * factor,
        random_dropout_prob=n.random_dropout_prob * factor,
        dropped_frame_prob=dropped_frame_prob,
    )
    vc = dataclasses.replace(cfg.virtual_cell, depth_noise=noise)
    return _checked(dataclasses.replace(cfg, virtual_cell=vc))


def camera_at_height(cfg: CellConfig, height_m: float) -> CellConfig:
    """``cfg`` with its camera raised or lowered to ``height_m`` above the floor."""
    return _checked(moved_camera(cfg, (0.0, 0.0, height_m - cfg.camera.position_m[2])))


def generalization_scenarios(base: CellConfig) -> list[Scenario]:
    """The scenarios of the generalisation benchmark, the default cell first."""
    at640 = base.with_camera(base.camera.at_resolution(640, 480))
    rng = np.random.default_rng(RANDOM_CELL_SEED)
    return [
        Scenario("default", "the default cell", _checked(base)),
        Scenario("camera_2.4m", "camera 2.4 m above the floor", camera_at_height(base, 2.4)),
        Scenario("camera_3.2m", "camera 3.2 m above the floor", camera_at_height(base, 3.2)),
        Scenario(
            "tilt8_yaw12",
            "camera tilted 8 deg towards the robot and turned 12 deg about its axis",
            _checked(moved_camera(base, tilt_deg=8.0, yaw_deg=12.0)),
        ),
        Scenario("bench_0.83m", "bench top 0.83 m, fixtures moved with it", moved_bench(base, 0.83)),
        Scenario("bench_1.03m", "bench top 1.03 m, fixtures moved with it", moved_bench(base, 1.03)),
        Scenario(
            "noise_x2_drop5",
            f"{NOISE_FACTOR:g} x the axial noise and random dropouts, "
            f"{100 * NOISY_DROPPED_FRAME_PROB:g} % of frames dropped",
            noisier(base, NOISE_FACTOR, NOISY_DROPPED_FRAME_PROB),
        ),
        Scenario("640x480", "the camera at 640x480", _checked(at640)),
        Scenario("stature_1.50m", "workers scaled to 1.50 m", _checked(base), stature_m=1.50),
        Scenario("stature_2.00m", "workers scaled to 2.00 m", _checked(base), stature_m=2.00),
        Scenario(
            "random_cell",
            "camera pose, bench height and fixtures drawn at random (agent.sim.cells)",
            random_cell_config(base, rng, name="random-cell"),
        ),
    ]
