"""Tunables of the screwgun IMU stage: clock mapping, stream checks and the gun motion detector.

They are meant to move into the cell config (``agent/config.py``, ``models/cell.yaml``) as an
``imu_motion`` section; until then :class:`MotionDetectorConfig` is their single home and every
default is explained in ``docs/fusion.md``. Units are in the names; sample counts derived from
the seconds use the sample rate of :class:`agent.config.ImuConfig`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass


@dataclass(frozen=True)
class MotionDetectorConfig:
    """Every tunable of :mod:`agent.fusion` (learned fusion thresholds live in the model manifest).

    Defaults are for an MPU-6050 at 100 Hz (accel noise ~0.04 m/s^2, gyro noise ~0.0015 rad/s,
    gyro bias up to ~0.1 rad/s, accel bias ~0.25 m/s^2, ranges +-4 g and +-500 deg/s).
    """

    # --- clock mapping (board clock -> host/camera clock) ---
    clock_window_s: float = 600.0  # receive times older than this (board clock) leave the fit
    clock_bucket_s: float = 1.0  # one lower-envelope point (the least-delayed sample) per bucket
    clock_latency_s: float = 0.002  # least board-to-host delay: one ~20-byte frame at 115200 baud

    # --- stream checks ---
    reorder_limit_samples: int = 200  # a counter step back larger than this is a board restart
    max_gap_s: float = 0.1  # missing runs longer than this are `unknown`, shorter ones bridged
    board_period_tolerance: float = 0.5  # board-time step per counter step: nominal period +- this share

    # --- per-sample validity ---
    saturation_fraction: float = 0.98  # |value| >= this share of the range counts as saturated
    stuck_samples: int = 10  # a channel repeating the exact same value this often is stuck

    # --- gyro bias tracking (bias-free stillness test on blocks) ---
    bias_block_s: float = 0.5  # block length of the stillness test and the bias update
    bias_quiet_gyro_std_rps: float = 0.01  # per-axis gyro std of a still block (noise ~0.0015)
    bias_quiet_accel_std_mps2: float = 0.15  # per-axis accel std of a still block (noise ~0.04)
    bias_time_constant_s: float = 20.0  # the bias follows temperature drift this slowly
    gyro_bias_max_rps: float = 0.15  # largest bias to expect before it has been measured

    # --- per-sample evidence ---
    gyro_threshold_rps: float = 0.05  # bias-free |rate| above this is motion (noise ~0.0026)
    accel_threshold_mps2: float = 0.3  # |accel - running median| above this is motion
    accel_median_window_s: float = 0.25  # running median of the accel vector (gravity + bias)

    # --- decision ---
    decision_window_s: float = 0.4  # centred window of the active-sample fraction
    on_fraction: float = 0.6  # fraction of active samples that switches to moving
    off_fraction: float = 0.4  # fraction at or below which it switches back to still
    min_coverage: float = 0.5  # below this share of decidable samples the window is unknown
    min_moving_s: float = 0.25  # shorter moving runs are dropped (knocks, twitches)

    # --- queries ---
    frame_tolerance_s: float = 0.05  # a frame further than this from any sample is unknown
    segment_min_moving_s: float = 0.3  # a segment moved if it holds at least this much motion
    history_s: float = 300.0  # decided states kept for queries

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"MotionDetectorConfig.{f.name}: must be a finite number, got {v!r}")
            if f.type in ("int", int) and not isinstance(v, int):
                raise ValueError(f"MotionDetectorConfig.{f.name}: must be an integer, got {v!r}")
            if f.name in _FRACTIONS:
                if not 0.0 < v <= 1.0:
                    raise ValueError(f"MotionDetectorConfig.{f.name}: must be within (0, 1], got {v!r}")
            elif v <= 0 and f.name not in _NON_NEGATIVE:
                raise ValueError(f"MotionDetectorConfig.{f.name}: must be > 0, got {v!r}")
            elif v < 0:
                raise ValueError(f"MotionDetectorConfig.{f.name}: must be >= 0, got {v!r}")
        if self.off_fraction >= self.on_fraction:
            raise ValueError(
                f"MotionDetectorConfig.off_fraction: must be below on_fraction ({self.on_fraction}), "
                f"got {self.off_fraction}"
            )
        if self.stuck_samples < 2:
            raise ValueError(f"MotionDetectorConfig.stuck_samples: must be >= 2, got {self.stuck_samples}")

    def samples(self, seconds: float, rate_hz: float) -> int:
        """``seconds`` as a whole number of samples at ``rate_hz`` (at least 1)."""
        return max(1, int(round(seconds * rate_hz)))


_FRACTIONS = {"board_period_tolerance", "saturation_fraction", "on_fraction", "off_fraction", "min_coverage"}
_NON_NEGATIVE = {"clock_latency_s"}
