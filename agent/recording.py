"""Recordings: depth frames, IMU samples and optional ground truth in one chunked file.

Layout (docs/recording-format.md): a header (magic, format version, YAML metadata, CRC-32),
then self-delimiting chunks (magic, kind, length, CRC-32, payload). A payload is an ``.npz``
archive read with ``allow_pickle=False``; depth is delta-coded along rows and deflated. Chunks
are appended and flushed one by one, so a crash loses at most the chunk being written; the
reader stops at the first incomplete or corrupt chunk and warns.
"""

from __future__ import annotations

import bz2
import io
import struct
import warnings
import zlib
from pathlib import Path
from typing import Iterator

import numpy as np
import yaml

from agent.config import CameraConfig, ConfigError, _build
from agent.errors import InputError
from agent.geometry import Camera
from agent.records import DepthFrame, FrameTruth, ImuBatch, SourceItem

MAGIC = b"GAREC\x00"
CHUNK_MAGIC = b"CHNK"
FORMAT_VERSION = 1
KIND_FRAMES, KIND_IMU, KIND_SEGMENTS = 1, 2, 3
_HEADER = struct.Struct("<6sHI")  # magic, version, meta length
_CHUNK = struct.Struct("<4sBII")  # magic, kind, payload length, crc32
REQUIRED_META = ("format_version", "camera", "fps", "worker_id", "seed")
TRUTH_KEYS = ("label", "segment", "points_m", "pixels", "visible", "torso_angle_rad", "gun_moving",
              "hand_at_right_claw", "hand_at_left_claw")


class RecordingError(InputError):
    """A recording that cannot be read; the message says what is wrong."""


def _encode_depth(depth: np.ndarray) -> np.ndarray:
    """(n, H, W) uint16 -> bytes: row deltas, zig-zag, low/high byte planes, bzip2.

    Neighbouring pixels differ little, so the high-byte plane is nearly all zeros; with the
    sensor's noise this reaches about 6:1 on virtual-cell frames (docs/recording-format.md).
    """
    delta = np.diff(depth.astype(np.int32), axis=-1, prepend=0)
    zig = ((delta << 1) ^ (delta >> 31)).astype(np.uint32)
    planes = np.concatenate([(zig & 0xFF).astype(np.uint8).ravel(), (zig >> 8).astype(np.uint8).ravel()])
    return np.frombuffer(bz2.compress(planes.tobytes(), 9), dtype=np.uint8)


def _decode_depth(data: np.ndarray, shape) -> np.ndarray:
    shape = tuple(int(s) for s in shape)
    n = int(np.prod(shape))
    planes = np.frombuffer(bz2.decompress(data.tobytes()), dtype=np.uint8)
    if planes.size != 2 * n:
        raise RecordingError(f"depth data of {planes.size} bytes does not match shape {shape}")
    # frame by frame: a whole chunk's int32/int64 temporaries would cost the agent ~60 MB of
    # peak memory each time it crosses into the next chunk
    low, high = planes[:n].reshape(shape), planes[n:].reshape(shape)
    out = np.empty(shape, np.uint16)
    frames = range(shape[0]) if len(shape) == 3 else [Ellipsis]
    for i in frames:
        zig = low[i].astype(np.int32) | (high[i].astype(np.int32) << 8)
        delta = (zig >> 1) ^ -(zig & 1)
        out[i] = np.cumsum(delta, axis=-1, dtype=np.int32)
    return out


def _npz_bytes(arrays: dict) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


class RecordingWriter:
    """Append frames (and their IMU samples and truth) to a new recording file."""

    def __init__(self, path: str | Path, camera: CameraConfig, meta: dict, chunk_frames: int = 32):
        if chunk_frames < 1:
            raise ValueError(f"chunk_frames must be >= 1, got {chunk_frames}")
        self.path = Path(path)
        self.camera = camera
        self.chunk_frames = chunk_frames
        full = dict(meta)
        full.update(format_version=FORMAT_VERSION, camera=_camera_dict(camera), chunk_frames=chunk_frames)
        full.setdefault("fps", camera.fps)
        for key in REQUIRED_META:
            if key not in full:
                raise RecordingError(f"metadata: missing key {key!r}")
        text = yaml.safe_dump(_plain(full), sort_keys=True).encode("utf-8")
        self._f = open(self.path, "wb")
        self._f.write(_HEADER.pack(MAGIC, FORMAT_VERSION, len(text)) + text + struct.pack("<I", zlib.crc32(text)))
        self._f.flush()
        self._frames: list[SourceItem] = []
        self._imu: list[ImuBatch] = []
        self.n_frames = 0

    def add(self, item: SourceItem) -> None:
        d = item.frame.depth_mm
        if d.dtype != np.uint16 or d.shape != (self.camera.height, self.camera.width):
            raise RecordingError(
                f"frame {item.frame.index}: depth must be uint16 of shape {(self.camera.height, self.camera.width)}, "
                f"got {d.dtype} {d.shape}")
        self._frames.append(item)
        if len(item.imu):
            self._imu.append(item.imu)
        if len(self._frames) >= self.chunk_frames:
            self._flush_frames()

    def add_segments(self, label: np.ndarray, t_start: np.ndarray, t_end: np.ndarray) -> None:
        """Ground-truth gesture segments (label 1..5, start and end times)."""
        self._chunk(KIND_SEGMENTS, {"label": np.asarray(label, np.int8), "t_start": np.asarray(t_start, np.float64),
                                    "t_end": np.asarray(t_end, np.float64)})

    def _chunk(self, kind: int, arrays: dict) -> None:
        payload = _npz_bytes(arrays)
        self._f.write(_CHUNK.pack(CHUNK_MAGIC, kind, len(payload), zlib.crc32(payload)) + payload)
        self._f.flush()

    def _flush_frames(self) -> None:
        if self._imu:
            b = ImuBatch.concat(self._imu)
            self._chunk(KIND_IMU, {"board_t": b.board_t, "host_t": b.host_t, "counter": b.counter,
                                   "accel_mps2": b.accel_mps2, "gyro_rps": b.gyro_rps})
            self._imu = []
        if not self._frames:
            return
        items = self._frames
        depth = np.stack([i.frame.depth_mm for i in items])
        arrays = {
            "index": np.array([i.frame.index for i in items], np.int64),
            "t": np.array([i.frame.t for i in items], np.float64),
            "depth_shape": np.array(depth.shape, np.int64),
            "depth_data": _encode_depth(depth),
        }
        if all(i.truth is not None for i in items):
            for key in TRUTH_KEYS:
                arrays["truth_" + key] = np.array([getattr(i.truth, key) for i in items])
        self._chunk(KIND_FRAMES, arrays)
        self.n_frames += len(items)
        self._frames = []

    def close(self) -> None:
        if not self._f.closed:
            self._flush_frames()
            self._f.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _camera_dict(camera: CameraConfig) -> dict:
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in camera.__dict__.items()}


def _plain(x):
    """Make metadata YAML-safe (numpy scalars and tuples become plain Python)."""
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    return x


class RecordingReader:
    """A recording as a FrameSource with random access by frame position."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        try:
            self._f = open(self.path, "rb")
        except OSError as exc:
            raise RecordingError(f"{self.path}: cannot open ({exc.strerror or exc})") from None
        self.truncated = False
        self._chunks: list[tuple[int, int, int]] = []  # (offset, first frame, n frames)
        self._chunk_t: list[np.ndarray] = []  # frame times of each chunk
        self._imu_parts: list[dict] = []
        self._segments = None
        self._cache: tuple[int, dict] | None = None
        try:
            self._read_header()
            self._scan()
        except Exception:
            self._f.close()
            raise
        self.n_frames = sum(c[2] for c in self._chunks)
        imu = [ImuBatch(p["board_t"], p["host_t"], p["counter"], p["accel_mps2"], p["gyro_rps"]) for p in self._imu_parts]
        self.imu = ImuBatch.concat(imu)
        self._frame_t = np.concatenate(self._chunk_t) if self._chunk_t else np.zeros(0)

    def _read_header(self) -> None:
        head = self._f.read(_HEADER.size)
        if len(head) < _HEADER.size or head[:6] != MAGIC:
            raise RecordingError(f"{self.path.name}: not a gesture-agent recording (bad magic)")
        _, version, n = _HEADER.unpack(head)
        if version != FORMAT_VERSION:
            raise RecordingError(f"{self.path.name}: unknown recording format version {version} (this reader knows {FORMAT_VERSION})")
        text = self._f.read(n)
        crc = self._f.read(4)
        if len(text) < n or len(crc) < 4 or struct.unpack("<I", crc)[0] != zlib.crc32(text):
            raise RecordingError(f"{self.path.name}: metadata is damaged (checksum mismatch)")
        try:
            meta = yaml.safe_load(text.decode("utf-8"))
        except (yaml.YAMLError, UnicodeDecodeError):
            raise RecordingError(f"{self.path.name}: metadata is not valid YAML") from None
        if not isinstance(meta, dict):
            raise RecordingError(f"{self.path.name}: metadata must be a mapping")
        for key in REQUIRED_META:
            if key not in meta:
                raise RecordingError(f"{self.path.name}: metadata: missing key {key!r}")
        if meta["format_version"] != FORMAT_VERSION:
            raise RecordingError(f"{self.path.name}: metadata: format_version {meta['format_version']!r} is not {FORMAT_VERSION}")
        try:
            cam = _build(CameraConfig, meta["camera"], "camera")
        except ConfigError as exc:
            raise RecordingError(f"{self.path.name}: metadata: {exc}") from None
        self.meta = meta
        self.camera_config = cam
        self.camera = Camera.from_config(cam)
        self.fps = float(meta["fps"])

    def _scan(self) -> None:
        first = 0
        while True:
            offset = self._f.tell()
            head = self._f.read(_CHUNK.size)
            if not head:
                return
            if len(head) < _CHUNK.size or head[:4] != CHUNK_MAGIC:
                return self._truncated(offset, "incomplete chunk header")
            _, kind, n, crc = _CHUNK.unpack(head)
            payload = self._f.read(n)
            if len(payload) < n:
                return self._truncated(offset, "incomplete chunk")
            if zlib.crc32(payload) != crc:
                return self._truncated(offset, "chunk checksum mismatch")
            if kind == KIND_FRAMES:
                arrays = self._parse(payload, offset, ("index", "depth_shape", "t"))
                count = int(arrays["index"].shape[0])
                self._chunk_t.append(arrays["t"])
                shape = tuple(int(s) for s in arrays["depth_shape"])
                if shape[1:] != (self.camera.height, self.camera.width):
                    raise RecordingError(f"{self.path.name}: chunk at byte {offset}: depth shape {shape[1:]} does not match the camera")
                self._chunks.append((offset, first, count))
                first += count
            elif kind == KIND_IMU:
                self._imu_parts.append(self._parse(payload, offset))
            elif kind == KIND_SEGMENTS:
                self._segments = self._parse(payload, offset)
            else:
                raise RecordingError(f"{self.path.name}: chunk at byte {offset}: unknown chunk kind {kind}")

    def _truncated(self, offset: int, why: str) -> None:
        self.truncated = True
        warnings.warn(f"{self.path.name}: {why} at byte {offset}; reading the {sum(c[2] for c in self._chunks)} frames before it",
                      RuntimeWarning, stacklevel=3)

    def _parse(self, payload: bytes, offset: int, keys=None) -> dict:
        """The chunk's arrays (only ``keys`` if given: the scan needs no depth or truth)."""
        try:
            with np.load(io.BytesIO(payload), allow_pickle=False) as z:
                return {k: z[k] for k in (z.files if keys is None else keys)}
        except (ValueError, OSError) as exc:
            raise RecordingError(f"{self.path.name}: chunk at byte {offset}: unreadable ({exc})") from None

    def _load(self, chunk: int) -> dict:
        if self._cache is not None and self._cache[0] == chunk:
            return self._cache[1]
        offset = self._chunks[chunk][0]
        self._f.seek(offset)
        _, _, n, _ = _CHUNK.unpack(self._f.read(_CHUNK.size))
        arrays = self._parse(self._f.read(n), offset)
        self._cache = (chunk, arrays)
        return arrays

    @property
    def segments(self) -> dict | None:
        """Ground-truth segments {'label', 't_start', 't_end'} if the recording has them."""
        return self._segments

    def __len__(self) -> int:
        return self.n_frames

    def __getitem__(self, k: int) -> SourceItem:
        if k < 0:
            k += self.n_frames
        if not 0 <= k < self.n_frames:
            raise IndexError(f"frame {k} out of range (recording has {self.n_frames})")
        starts = [c[1] for c in self._chunks]
        ci = int(np.searchsorted(starts, k, side="right") - 1)
        arrays = self._load(ci)
        j = k - self._chunks[ci][1]
        if "depth" not in arrays:
            arrays["depth"] = _decode_depth(arrays["depth_data"], arrays["depth_shape"])
        depth = arrays["depth"][j]
        t = float(arrays["t"][j])
        frame = DepthFrame(int(arrays["index"][j]), t, depth)
        truth = None
        if "truth_label" in arrays:
            truth = FrameTruth(**{key: _scalar(arrays["truth_" + key][j]) for key in TRUTH_KEYS})
        t_prev = self._frame_t[k - 1] if k > 0 else -np.inf
        return SourceItem(frame, self.imu.received_between(t_prev, t), truth)

    def __iter__(self) -> Iterator[SourceItem]:
        for k in range(self.n_frames):
            yield self[k]

    def close(self) -> None:
        self._f.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _scalar(x):
    if isinstance(x, np.ndarray) and x.ndim == 0:
        return x.item()
    if isinstance(x, np.generic):
        return x.item()
    return x


def record(source, path: str | Path, chunk_frames: int = 32, progress=None) -> int:
    """Write every item of a FrameSource (with ``camera_config`` and ``meta``) to ``path``.

    Ground-truth segments are written too when the source has a ``segments`` attribute of
    (label, t_start, t_end) records. Returns the number of frames written.
    """
    with RecordingWriter(path, source.camera_config, dict(source.meta), chunk_frames) as w:
        for item in source:
            w.add(item)
            if progress is not None:
                progress(1)
        segs = getattr(source, "segments", None)
        if segs:
            w.add_segments([s.label for s in segs], [s.t_start for s in segs], [s.t_end for s in segs])
        w._flush_frames()
        return w.n_frames
