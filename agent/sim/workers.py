"""Virtual workers: morphology from adult anthropometric ranges, and a personal working style.

Segment lengths are fractions of stature after Drillis & Contini (1966) as tabulated in
D. A. Winter, *Biomechanics and Motor Control of Human Movement*, 4th ed. (2009), Fig. 4.1;
stature, biacromial breadth and head sizes follow the ANSUR II survey (Gordon et al., 2014).
See docs/virtual-cell.md for the table and the per-worker spread applied around it.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

# ANSUR II (2012) means and standard deviations, metres.
_STATURE = {"female": (1.628, 0.064), "male": (1.756, 0.069)}
_BIACROMIAL = {"female": (0.362, 0.018), "male": (0.408, 0.019)}
_HEAD_BREADTH = {"female": (0.147, 0.005), "male": (0.155, 0.006)}
_HEAD_LENGTH = {"female": (0.187, 0.007), "male": (0.197, 0.007)}
_CHEST_DEPTH = {"female": (0.238, 0.020), "male": (0.255, 0.022)}
#: ANSUR II stature by sex, (mean, sd) in metres: the population's source (agent.sim.population)
ANSUR_II_STATURE_M = _STATURE

# Winter (2009) fractions of stature H.
_FRAC = {
    "hip_height": 0.530,
    "shoulder_height": 0.818,
    "upper_arm": 0.186,
    "forearm": 0.146,
    "hand": 0.108,
    "head_height": 0.130,
}

STATURE_RANGE_M = (1.55, 1.95)
#: physiological tremor between people: its frequency band and the log-normal spread of its
#: amplitude (Raethjen et al., 2000: a few-fold between healthy adults)
TREMOR_HZ_RANGE = (8.0, 12.0)
TREMOR_GAIN_LOG_SD = 0.5
TREMOR_GAIN_RANGE = (0.35, 3.0)


@dataclass(frozen=True)
class WorkerProfile:
    """One virtual worker: body sizes (metres) and how they work."""

    worker_id: str
    sex: str
    stature_m: float
    hip_height_m: float
    shoulder_height_m: float
    shoulder_breadth_m: float
    upper_arm_m: float
    forearm_m: float
    hand_m: float
    head_height_m: float
    head_breadth_m: float
    head_length_m: float
    chest_depth_m: float
    # style
    speed: float  # > 1 works faster
    amplitude: float  # scales how far hands travel from the work point
    work_offset_m: tuple[float, float]  # where this worker assembles, relative to the bench centre
    stance_offset_m: tuple[float, float]  # where they stand, relative to the nominal place
    base_lean_deg: float
    twist_gain: float  # how much the torso turns towards where the hands go
    elbow_swivel_deg: float  # elbows out (positive) or tucked
    pause_s: float  # mean pause between gestures
    fidget: float  # 0..1, how much they move while idle
    variability: float  # per-repetition spread (1 = typical)
    sloppiness: float  # 0..1: joins with a sideways re-grip, screws without a clear fetch
    # physiological tremor of the hand holding the gun (agent/sim/imu_sources.py)
    tremor_hz: float = 10.0  # centre of the 8-12 Hz band
    tremor_gain: float = 1.0  # amplitude against the median worker's: log-normal between people


def _clip_normal(rng, mean, sd, lo=-np.inf, hi=np.inf):
    return float(np.clip(rng.normal(mean, sd), lo, hi))


def make_worker(rng: np.random.Generator, worker_id: str, sex: str) -> WorkerProfile:
    """Draw one worker of the given sex from the anthropometric ranges."""
    if sex not in _STATURE:
        raise ValueError(f"sex must be 'female' or 'male', got {sex!r}")
    h = _clip_normal(rng, *_STATURE[sex], *STATURE_RANGE_M)

    def seg(name, spread=0.03):
        return h * _FRAC[name] * float(rng.normal(1.0, spread))

    scale = h / _STATURE[sex][0]
    return WorkerProfile(
        worker_id=worker_id,
        sex=sex,
        stature_m=h,
        hip_height_m=seg("hip_height", 0.02),
        shoulder_height_m=seg("shoulder_height", 0.01),
        shoulder_breadth_m=_clip_normal(rng, *_BIACROMIAL[sex]) * scale**0.5,
        upper_arm_m=seg("upper_arm"),
        forearm_m=seg("forearm"),
        hand_m=seg("hand"),
        head_height_m=seg("head_height", 0.03),
        head_breadth_m=_clip_normal(rng, *_HEAD_BREADTH[sex]),
        head_length_m=_clip_normal(rng, *_HEAD_LENGTH[sex]),
        chest_depth_m=_clip_normal(rng, *_CHEST_DEPTH[sex], 0.19, 0.32),
        speed=float(rng.uniform(0.8, 1.25)),
        amplitude=float(rng.uniform(0.85, 1.15)),
        work_offset_m=(float(rng.normal(0.0, 0.04)), float(rng.normal(0.0, 0.03))),
        stance_offset_m=(float(rng.normal(0.0, 0.05)), float(rng.normal(0.0, 0.03))),
        base_lean_deg=float(rng.uniform(4.0, 14.0)),
        twist_gain=float(rng.uniform(0.25, 0.6)),
        elbow_swivel_deg=float(rng.uniform(-10.0, 25.0)),
        pause_s=float(rng.uniform(0.3, 1.0)),
        fidget=float(rng.uniform(0.2, 1.0)),
        variability=float(rng.uniform(0.7, 1.4)),
        sloppiness=float(rng.uniform(0.2, 0.7)),
    )


def with_tremor(workers: list[WorkerProfile], seed: int) -> list[WorkerProfile]:
    """``workers`` with their hand tremor drawn from a stream of their own, so that the bodies
    and styles (and so the depth frames) stay those of the same seed without it."""
    trng = np.random.default_rng([seed, 0x7E])
    return [
        dataclasses.replace(
            w,
            tremor_hz=float(trng.uniform(*TREMOR_HZ_RANGE)),
            tremor_gain=float(np.clip(np.exp(trng.normal(0.0, TREMOR_GAIN_LOG_SD)), *TREMOR_GAIN_RANGE)),
        )
        for w in workers
    ]


def make_workers(n: int, seed: int = 7) -> list[WorkerProfile]:
    """``n`` distinct workers (alternating sexes, shuffled), reproducible from ``seed``."""
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    rng = np.random.default_rng(seed)
    sexes = ["female" if i % 2 == 0 else "male" for i in range(n)]
    rng.shuffle(sexes)
    return with_tremor([make_worker(rng, f"w{i + 1}", sex) for i, sex in enumerate(sexes)], seed)


#: Statures a worker can be scaled to: beyond the adult range the segment fractions stop holding.
SCALED_STATURE_RANGE_M = (1.40, 2.10)


def scaled_to_stature(worker: WorkerProfile, stature_m: float) -> WorkerProfile:
    """``worker`` with the body of someone ``stature_m`` tall, proportions kept.

    Lengths that :func:`make_worker` takes as fractions of stature scale with it, the shoulder
    breadth with its square root (the same rule as there); head and chest sizes, which
    :func:`make_worker` draws independently of stature, and the working style stay as they are.
    """
    lo, hi = SCALED_STATURE_RANGE_M
    if not lo <= stature_m <= hi:
        raise ValueError(f"stature_m must be within [{lo}, {hi}] m, got {stature_m}")
    from dataclasses import replace

    r = stature_m / worker.stature_m
    return replace(
        worker,
        stature_m=float(stature_m),
        hip_height_m=worker.hip_height_m * r,
        shoulder_height_m=worker.shoulder_height_m * r,
        shoulder_breadth_m=worker.shoulder_breadth_m * r**0.5,
        upper_arm_m=worker.upper_arm_m * r,
        forearm_m=worker.forearm_m * r,
        hand_m=worker.hand_m * r,
        head_height_m=worker.head_height_m * r,
    )


def make_worker_of_stature(
    rng: np.random.Generator, worker_id: str, sex: str, stature_m: float
) -> WorkerProfile:
    """A worker of the given sex drawn as :func:`make_worker` does, then scaled to ``stature_m``."""
    return scaled_to_stature(make_worker(rng, worker_id, sex), stature_m)
