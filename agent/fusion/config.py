"""Tunables of the screwgun IMU stage: clock mapping, stream checks and the gun motion detector.

They live in the cell config (section ``gun_motion`` of ``models/cell.yaml``, class
:class:`agent.config.MotionDetectorConfig`); every default is explained in ``docs/fusion.md``.
This module re-exports the class for the fusion package.
"""

from agent.config import MotionDetectorConfig

__all__ = ["MotionDetectorConfig"]
