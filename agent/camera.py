"""The camera error every frame source raises, and an OpenNI2 camera by device index.

:class:`CameraError` lives here, free of imports, so that the command line can recognise it
(``agent.cli._camera_error``) and the sources (:mod:`agent.sources`) can raise it without an
import cycle. ``DepthCamera(config, N)`` is :class:`agent.sources.openni.OpenNISource` opened
by position (``gesture-agent run --camera N``), with the config's resolution.
"""

from __future__ import annotations

__all__ = ["CameraError", "DepthCamera"]  # noqa: F822 - DepthCamera comes from __getattr__


class CameraError(RuntimeError):
    """A camera that cannot deliver frames (missing SDK, no device, fault, stall); one line."""


def _depth_camera():
    from agent.sources.openni import OpenNISource

    class DepthCamera(OpenNISource):
        def __init__(self, config, device: int = 0, **kw):
            super().__init__(config, index=int(device), **kw)

    DepthCamera.__module__ = __name__
    return DepthCamera


def __getattr__(name: str):
    # the OpenNI2 source (and numpy, threads, the SDK's import) only once someone asks for it
    if name == "DepthCamera":
        cls = globals()["DepthCamera"] = _depth_camera()
        return cls
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
