"""Validators of what a recording holds: metadata, camera, frames, IMU and segments arrays."""

from __future__ import annotations

import math

import numpy as np
import yaml

from agent import safe_yaml
from agent.config import CameraConfig, ConfigError
from agent.config_fields import build_section
from agent.recording.format import (
    CAMERA_PIXELS,
    FORMAT_VERSION,
    MAX_CHUNK_DEPTH_BYTES,
    MAX_CHUNK_FRAMES,
    MAX_FOCAL_PX,
    MAX_FPS,
    MAX_META_BYTES,
    MAX_META_DEPTH,
    MAX_META_NODES,
    MAX_POSITION_M,
    MAX_RANGE_M,
    REQUIRED_META,
    TRUTH_KEYS,
    _Bad,
    _one_line,
)
from agent.records import MAX_LABEL


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_num(v) -> bool:
    return (
        isinstance(v, (int, float))
        and not isinstance(v, bool)
        and (not isinstance(v, float) or math.isfinite(v))
    )


def _int_in(where: str, v, lo: int, hi: int) -> int:
    if not _is_int(v) or not lo <= v <= hi:
        raise _Bad(where, f"must be an integer in [{lo}, {hi}]", v)
    return v


def _num_in(where: str, v, lo: float, hi: float, lo_open: bool = False) -> float:
    if not _is_num(v) or not (lo < v if lo_open else lo <= v) or not v <= hi:
        raise _Bad(where, f"must be a finite number in {'(' if lo_open else '['}{lo:g}, {hi:g}]", v)
    return float(v)


def _text(where: str, v, max_len: int = 256) -> str:
    if not isinstance(v, str) or not v or len(v) > max_len:
        raise _Bad(where, f"must be a non-empty string of at most {max_len} characters", v)
    return v


def _parse_meta(text_bytes: bytes) -> dict:
    # agent.safe_yaml: depth, size, duplicate and plain-key checks before anything is built;
    # a recording's metadata holds plain values, so no alias at all
    try:
        meta = safe_yaml.load(
            text_bytes,
            max_bytes=MAX_META_BYTES,
            aliases=False,
            max_nodes=MAX_META_NODES,
            max_depth=MAX_META_DEPTH,
        )
    except safe_yaml.YamlLimitError as exc:
        raise _Bad("", str(exc)) from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        at = f" at line {mark.line + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or (str(exc).splitlines() or [type(exc).__name__])[0]
        raise _Bad("", f"not valid YAML ({_one_line(problem)}{at})") from None
    if not isinstance(meta, dict):
        raise _Bad("", "must be a mapping", meta)
    for key in meta:
        if not isinstance(key, str):
            raise _Bad("", "keys must be strings", key)
    return meta


_CAMERA_NUMBERS = {  # key: (low, high, low open); the config's own checks run after these
    "fx": (0.0, MAX_FOCAL_PX, True),
    "fy": (0.0, MAX_FOCAL_PX, True),
    "tilt_deg": (-180.0, 180.0, False),
    "yaw_deg": (-180.0, 180.0, False),
    "fps": (0.0, MAX_FPS, True),
    "min_range_m": (0.0, MAX_RANGE_M, True),
    "max_range_m": (0.0, MAX_RANGE_M, True),
}


def _check_camera(cam) -> CameraConfig:
    if not isinstance(cam, dict):
        raise _Bad("camera", "must be a mapping", cam)
    for key in cam:
        if not isinstance(key, str):
            raise _Bad("camera", "keys must be strings", key)
    for key in ("width", "height"):
        if key in cam:
            _int_in(f"camera.{key}", cam[key], *CAMERA_PIXELS)
    for key, (lo, hi, lo_open) in _CAMERA_NUMBERS.items():
        if key in cam:
            _num_in(f"camera.{key}", cam[key], lo, hi, lo_open)
    for key in ("cx", "cy"):  # inside the image: checked once the size is known
        if key in cam and not _is_num(cam[key]):
            raise _Bad(f"camera.{key}", "must be a finite number", cam[key])
    if "position_m" in cam:
        pos = cam["position_m"]
        if not isinstance(pos, list) or len(pos) != 3:
            raise _Bad("camera.position_m", "must be a list of 3 numbers", pos)
        for i, v in enumerate(pos):
            _num_in(f"camera.position_m[{i}]", v, -MAX_POSITION_M, MAX_POSITION_M)
    try:
        c = build_section(CameraConfig, cam, "camera")
    except (ConfigError, TypeError) as exc:
        raise _Bad("", _one_line(exc)) from None
    if not -0.5 <= c.cx <= c.width - 0.5:
        raise _Bad("camera.cx", f"must be inside the image [-0.5, {c.width - 0.5:g}]", c.cx)
    if not -0.5 <= c.cy <= c.height - 0.5:
        raise _Bad("camera.cy", f"must be inside the image [-0.5, {c.height - 0.5:g}]", c.cy)
    return c


def _check_meta(meta: dict) -> tuple[CameraConfig, float]:
    """Type and bound every field this reader or the agent uses; other keys are provenance
    (free-form, limited only by the YAML limits)."""
    for key in REQUIRED_META:
        if key not in meta:
            raise _Bad("", f"missing key {key!r}")
    if meta["format_version"] != FORMAT_VERSION or not _is_int(meta["format_version"]):
        raise _Bad("format_version", f"must be {FORMAT_VERSION}", meta["format_version"])
    cam = _check_camera(meta["camera"])
    fps = _num_in("fps", meta["fps"], 0.0, MAX_FPS, lo_open=True)
    wid = meta["worker_id"]
    if not _is_int(wid):
        _text("worker_id", wid)
    seed = meta["seed"]
    if seed is not None and (not _is_int(seed) or seed.bit_length() > 128):
        raise _Bad("seed", "must be an integer (at most 128 bits) or null", seed)
    if "chunk_frames" in meta:
        _int_in("chunk_frames", meta["chunk_frames"], 1, MAX_CHUNK_FRAMES)
    if "source" in meta:
        _text("source", meta["source"])
    if "n_cycles" in meta:
        _int_in("n_cycles", meta["n_cycles"], 0, 1_000_000)
    if "variants" in meta:
        v = meta["variants"]
        if not isinstance(v, list) or not all(isinstance(x, str) and len(x) <= 256 for x in v):
            raise _Bad("variants", "must be a list of strings", v)
    for key in ("imu_board_offset_s", "imu_board_drift_ppm"):
        if key in meta:
            _num_in(key, meta[key], -1e9, 1e9)
    if "worker" in meta and not isinstance(meta["worker"], dict):
        raise _Bad("worker", "must be a mapping", meta["worker"])
    return cam, fps


def _array(arrays: dict, key: str, dtype, shape: tuple) -> np.ndarray:
    """``arrays[key]`` with exactly this dtype and shape (None in ``shape``: any length)."""
    if key not in arrays:
        raise _Bad(key, "missing array")
    a = arrays[key]
    if a.dtype != np.dtype(dtype):
        raise _Bad(key, f"dtype must be {np.dtype(dtype)}", str(a.dtype))
    if a.ndim != len(shape) or any(s is not None and s != d for s, d in zip(shape, a.shape)):
        want = (
            "("
            + ", ".join("n" if s is None else str(s) for s in shape)
            + ("," if len(shape) == 1 else "")
            + ")"
        )
        raise _Bad(key, f"shape must be {want}", a.shape)
    return a


def _finite(key: str, a: np.ndarray) -> None:
    bad = ~np.isfinite(a)
    if bad.any():
        raise _Bad(key, "must be finite", a.ravel()[np.flatnonzero(bad.ravel())[0]].item())


def _only(arrays: dict, allowed) -> None:
    extra = sorted(set(arrays) - set(allowed))
    if extra:
        raise _Bad(extra[0], "unexpected array")


_FRAME_KEYS = ("index", "t", "depth_shape", "depth_data")
_TRUTH_SPEC = {  # key: (dtype kind, trailing shape)
    "label": ("i", ()),
    "segment": ("i", ()),
    "points_m": ("f", (3, 3)),
    "pixels": ("f", (3, 2)),
    "visible": ("b", (3,)),
    "torso_angle_rad": ("f", ()),
    "gun_moving": ("b", ()),
    "hand_at_right_claw": ("b", ()),
    "hand_at_left_claw": ("b", ()),
}


def _check_frames(arrays: dict, camera: CameraConfig, t_last: float) -> int:
    """A frames chunk's arrays; returns its frame count. ``t_last``: the previous frame's time."""
    _only(arrays, _FRAME_KEYS + tuple("truth_" + k for k in TRUTH_KEYS))
    index = _array(arrays, "index", np.int64, (None,))
    n = index.shape[0]
    if not 1 <= n <= MAX_CHUNK_FRAMES:
        raise _Bad("index", f"a chunk holds 1 to {MAX_CHUNK_FRAMES} frames", n)
    t = _array(arrays, "t", np.float64, (n,))
    _finite("t", t)
    if n > 1 and not (np.diff(t) > 0).all():
        raise _Bad("t", "frame times must increase", t)
    if not t[0] > t_last:
        raise _Bad("t", f"first frame time must follow the previous chunk's last ({t_last!r})", float(t[0]))
    if (index < 0).any() or (n > 1 and not (np.diff(index) > 0).all()):
        raise _Bad("index", "frame counters must be >= 0 and increase", index)
    shape = tuple(int(s) for s in _array(arrays, "depth_shape", np.int64, (3,)))
    if shape != (n, camera.height, camera.width):
        raise _Bad(
            "depth_shape",
            f"must be ({n}, {camera.height}, {camera.width}) (frames, camera height, width)",
            shape,
        )
    if 2 * math.prod(shape) > MAX_CHUNK_DEPTH_BYTES:
        raise _Bad("depth_shape", f"more than {MAX_CHUNK_DEPTH_BYTES} bytes of depth in one chunk", shape)
    data = _array(arrays, "depth_data", np.uint8, (None,))
    # a bzip2 stream header and first block magic: free to check, and catches a payload that
    # is no bzip2 at all without decompressing it
    if not (
        data.size > 10
        and bytes(data[:3]) == b"BZh"
        and 0x31 <= data[3] <= 0x39
        and bytes(data[4:10]) == b"1AY&SY"
    ):
        raise _Bad("depth_data", "does not start like a bzip2 stream", bytes(data[:10]))
    present = [k for k in TRUTH_KEYS if "truth_" + k in arrays]
    if present and len(present) != len(TRUTH_KEYS):
        missing = next(k for k in TRUTH_KEYS if k not in present)
        raise _Bad("truth_" + missing, "missing array (truth arrays come all or none)")
    for key in present:
        kind, tail = _TRUTH_SPEC[key]
        a = arrays["truth_" + key]
        if a.dtype.kind != kind or a.shape != (n,) + tail:
            raise _Bad(
                "truth_" + key,
                f"must be {'bool' if kind == 'b' else 'int' if kind == 'i' else 'float'} "
                f"of shape {(n,) + tail}",
                f"{a.dtype} {a.shape}",
            )
    if present:
        label = arrays["truth_label"]
        if ((label < 0) | (label > MAX_LABEL)).any():
            raise _Bad("truth_label", f"labels must be 0..{MAX_LABEL}", label)
    return n


_IMU_SPEC = (
    ("board_t", np.float64, ()),
    ("host_t", np.float64, ()),
    ("counter", np.int64, ()),
    ("accel_mps2", np.float32, (3,)),
    ("gyro_rps", np.float32, (3,)),
)


def _check_imu(arrays: dict, host_t_last: float) -> None:
    _only(arrays, [k for k, _, _ in _IMU_SPEC])
    n = None
    for key, dtype, tail in _IMU_SPEC:
        a = _array(arrays, key, dtype, ((n,) if n is not None else (None,)) + tail)
        n = a.shape[0]
        if a.dtype.kind == "f":
            _finite(key, a)
    host_t = arrays["host_t"]
    if n and (host_t[0] < host_t_last or (n > 1 and (np.diff(host_t) < 0).any())):
        raise _Bad("host_t", "receive times must not go backwards", host_t)


def _check_segments(arrays: dict) -> None:
    _only(arrays, ("label", "t_start", "t_end"))
    label = _array(arrays, "label", np.int8, (None,))
    n = label.shape[0]
    t0 = _array(arrays, "t_start", np.float64, (n,))
    t1 = _array(arrays, "t_end", np.float64, (n,))
    _finite("t_start", t0)
    _finite("t_end", t1)
    if ((label < 1) | (label > MAX_LABEL)).any():
        raise _Bad("label", f"segment labels must be 1..{MAX_LABEL}", label)
    if (t1 < t0).any():
        raise _Bad("t_end", "a segment must not end before it starts", t1)
