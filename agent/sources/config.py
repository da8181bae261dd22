"""The ``source:`` section of the cell config: where the frames come from.

::

    source:
      kind: realsense     # virtual | recording | realsense | orbbec | openni
      serial: ""          # the device (RealSense/Orbbec serial, OpenNI URI); "" = the first found
      width: 0            # depth stream to ask for; 0 = the camera section's
      height: 0
      fps: 0              # 0 = the camera section's
      path: ""            # kind recording: the .garec file
      timeout_s: 0.5      # no frame for this long: the source reports a stall

Validated with the rest of the config (:func:`agent.config._build`), errors naming the key.
"""

from __future__ import annotations

from dataclasses import dataclass, field

# agent.config imports this module for CellConfig's ``source:`` section, so nothing here may
# import agent.config while the module loads: the field helper below writes the metadata that
# agent.config._build reads (as its own ``_f`` does), and the checks look the bounds up when
# they run

KINDS = ("virtual", "recording", "realsense", "orbbec", "openni")
LIVE_KINDS = ("realsense", "orbbec", "openni")


def _f(default, check=None, doc: str = ""):
    return field(default=default, metadata={"check": check, "doc": doc})


def _kind(v: str) -> str | None:
    return None if v in KINDS else f"must be one of {', '.join(KINDS)}, got {v!r}"


def _pixels_or_zero(v: int) -> str | None:
    from agent.config import CAMERA_PIXELS_MAX, CAMERA_PIXELS_MIN

    ok = v == 0 or CAMERA_PIXELS_MIN <= v <= CAMERA_PIXELS_MAX
    bounds = f"[{CAMERA_PIXELS_MIN}, {CAMERA_PIXELS_MAX}]"
    return None if ok else f"must be 0 (the camera section's) or within {bounds} pixels, got {v!r}"


def _fps_or_zero(v: float) -> str | None:
    from agent.config import CAMERA_FPS_MAX

    ok = v == 0 or 1.0 <= v <= CAMERA_FPS_MAX
    return None if ok else f"must be 0 (the camera section's) or within [1.0, {CAMERA_FPS_MAX}], got {v!r}"


def _timeout(v: float) -> str | None:
    return None if 0.05 <= v <= 10.0 else f"must be within [0.05, 10.0] s, got {v!r}"


@dataclass(frozen=True)
class SourceConfig:
    kind: str = _f("virtual", _kind, "where frames come from")
    serial: str = _f("", None, "the device: RealSense/Orbbec serial number, OpenNI URI; empty = the first found")
    width: int = _f(0, _pixels_or_zero, "depth stream width; 0 = camera.width")
    height: int = _f(0, _pixels_or_zero, "depth stream height; 0 = camera.height")
    fps: float = _f(0.0, _fps_or_zero, "depth stream rate; 0 = camera.fps")
    path: str = _f("", None, "kind recording: the .garec file")
    # the frame loop's own stall bound (agent.online.loop.STALL_S): a silent camera closes the
    # claws no later than a late one would
    timeout_s: float = _f(0.5, _timeout, "no frame for this long is a stall")

    def __post_init__(self) -> None:
        if (self.width == 0) != (self.height == 0):
            raise ValueError(f"width, height: give both or neither, got {self.width}x{self.height}")
        if self.kind == "recording" and not self.path:
            raise ValueError("path: kind recording needs the recording's path")


def source_config_from_dict(data, prefix: str = "source") -> SourceConfig:
    """Validate a parsed ``source:`` mapping; raises :class:`agent.config.ConfigError` naming the key."""
    from agent.config import _build

    return _build(SourceConfig, data, prefix)
