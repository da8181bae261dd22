"""An OpenNI2 depth camera by device index: ``gesture-agent run --camera N``.

The live sources are in :mod:`agent.sources` (RealSense, Orbbec, OpenNI2); this is
:class:`agent.sources.openni.OpenNISource` opened by position, with the config's resolution.
"""

from __future__ import annotations

from agent.config import CameraConfig
from agent.sources.base import CameraError
from agent.sources.openni import OpenNISource

__all__ = ["CameraError", "DepthCamera"]


class DepthCamera(OpenNISource):
    def __init__(self, config: CameraConfig, device: int = 0, **kw):
        super().__init__(config, index=int(device), **kw)
