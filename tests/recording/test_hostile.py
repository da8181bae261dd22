"""Hand-made damaged and hostile recordings: each ends in a one-line RecordingError, or in a
warning that names the damaged chunk's offset and the frames still readable, never in another
exception."""

from __future__ import annotations

import bz2
import io
import re
import struct
import warnings
import zipfile
import zlib

import numpy as np
import pytest

from agent.recording import MAX_CHUNK_BYTES, RecordingError, RecordingReader

HUGE = 0xFFFFFFFF


def _npy(arr: np.ndarray, shape=None, descr=None) -> bytes:
    """An .npy member whose header may lie about the shape or dtype."""
    buf = io.BytesIO()
    d = np.lib.format.header_data_from_array_1_0(arr)
    if shape is not None:
        d["shape"] = shape
    if descr is not None:
        d["descr"] = descr
    np.lib.format.write_array_header_1_0(buf, d)
    buf.write(arr.tobytes())
    return buf.getvalue()


def _zip(members: dict, compression=zipfile.ZIP_STORED) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression) as z:
        for name, data in members.items():
            z.writestr(name, data)
    return buf.getvalue()


def _shared(member: bytes, names: list[str]) -> bytes:
    """A stored zip whose central directory lists one member's bytes under every name."""
    crc, n = zlib.crc32(member), len(member)
    local = struct.pack("<4sHHHHHIIIHH", b"PK\x03\x04", 20, 0, 0, 0, 0, crc, n, n, len(names[0]), 0)
    local += names[0].encode() + member
    cd = b"".join(
        struct.pack(
            "<4sHHHHHHIIIHHHHHII", b"PK\x01\x02", 20, 20, 0, 0, 0, 0, crc, n, n, len(name), 0, 0, 0, 0, 0, 0
        )
        + name.encode()
        for name in names
    )
    return (
        local
        + cd
        + struct.pack("<4sHHHHIIH", b"PK\x05\x06", 0, 0, len(names), len(names), len(cd), len(local), 0)
    )


def _members(arrays: dict) -> dict:
    return {k + ".npy": _npy(v) for k, v in arrays.items()}


# ---- metadata: every one is refused with RecordingError naming the key, value and bound ----


def _meta_cases(g):
    cam = g.meta()["camera"]
    nest = b"camera: " + b"[" * 5000 + b"]" * 5000 + b"\n"
    bomb = b"a: &a [x, x, x, x, x, x, x, x, x]\n" + b"".join(
        f"{c}: &{c} [*{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}]\n".encode()
        for p, c in zip("abcdefgh", "bcdefghi")
    )
    return {
        "fps is a string": (
            g.meta(fps="15"),
            r"metadata: fps: must be a finite number in \(0, 1000\], got '15'$",
        ),
        "fps is a list": (g.meta(fps=[15]), r"fps: must be a finite number .*, got \[15\]$"),
        "fps is zero": (g.meta(fps=0), r"fps: must be a finite number in \(0, 1000\], got 0$"),
        "fps is negative": (g.meta(fps=-15.0), r"fps: .*got -15.0$"),
        "fps is infinite": (g.meta(fps=float("inf")), r"fps: .*got inf$"),
        "fps is nan": (g.meta(fps=float("nan")), r"fps: .*got nan$"),
        "fps is true": (g.meta(fps=True), r"fps: .*got True$"),
        "200000x200000 camera": (
            g.meta(camera=dict(cam, width=200000, height=200000)),
            r"camera.width: must be an integer in \[16, 4096\], got 200000$",
        ),
        "8-pixel camera": (
            g.meta(camera=dict(cam, height=8)),
            r"camera.height: must be an integer in \[16, 4096\], got 8$",
        ),
        "width is a float": (g.meta(camera=dict(cam, width=32.0)), r"camera.width: .*got 32.0$"),
        "fx is zero": (
            g.meta(camera=dict(cam, fx=0.0)),
            r"camera.fx: must be a finite number in \(0, 100000\], got 0.0$",
        ),
        "fy is infinite": (g.meta(camera=dict(cam, fy=float("inf"))), r"camera.fy: .*got inf$"),
        "cx outside the image": (
            g.meta(camera=dict(cam, cx=40.0)),
            r"camera.cx: must be inside the image \[-0.5, 31.5\], got 40.0$",
        ),
        "cy negative": (
            g.meta(camera=dict(cam, cy=-3.0)),
            r"camera.cy: must be inside the image .*, got -3.0$",
        ),
        "min_range above max_range": (
            g.meta(camera=dict(cam, min_range_m=5.0, max_range_m=4.0)),
            r"camera.min_range_m: must be below camera.max_range_m \(4\), got 5.0$",
        ),
        "max_range beyond uint16 mm": (
            g.meta(camera=dict(cam, max_range_m=70.0)),
            r"camera.max_range_m: .*65.535\], got 70.0$",
        ),
        "position has 2 numbers": (
            g.meta(camera=dict(cam, position_m=[0, 0])),
            r"camera.position_m: must be a list of 3 numbers, got \[0, 0\]$",
        ),
        "position is nan": (
            g.meta(camera=dict(cam, position_m=[0, float("nan"), 2.8])),
            r"camera.position_m\[1\]: .*got nan$",
        ),
        "tilt out of the config's range": (g.meta(camera=dict(cam, tilt_deg=45.0)), r"camera.tilt_deg: "),
        "unknown camera key": (g.meta(camera=dict(cam, zoom=2)), r"camera.zoom: unknown key"),
        "camera is a string": (
            g.meta(camera="kinect"),
            r"metadata: camera: must be a mapping, got 'kinect'$",
        ),
        "camera key not a string": (
            g.meta(camera={**cam, 1: 2}),
            r"metadata: camera: keys must be strings, got 1$",
        ),
        "camera key missing": (
            g.meta(camera={k: v for k, v in cam.items() if k != "fx"}),
            r"camera.fx: missing",
        ),
        "format_version is a string": (g.meta(format_version="1"), r"format_version: must be 1, got '1'$"),
        "worker_id is a list": (g.meta(worker_id=["w", 1]), r"worker_id: must be a non-empty string"),
        "seed is a float": (g.meta(seed=1.5), r"seed: must be an integer .*got 1.5$"),
        "chunk_frames is zero": (
            g.meta(chunk_frames=0),
            r"chunk_frames: must be an integer in \[1, 1024\], got 0$",
        ),
        "n_cycles negative": (g.meta(n_cycles=-1), r"n_cycles: .*got -1$"),
        "a 1 MiB fps value": (g.meta(fps="9" * (1 << 19)), r"fps: .*got '9+\.\.\.9+'$"),
        "not UTF-8": (b"fps: \xff\xfe 15\n", r"metadata: not UTF-8 text \(byte 5\)$"),
        "UTF-16": ("fps: 15\n".encode("utf-16"), r"metadata: not UTF-8 text \(byte 0"),
        "alias bomb": (
            bomb,
            r"metadata: line \d+: a YAML alias \(\*\w+\); this file holds plain values only$",
        ),
        "nested 5000 levels": (nest, r"metadata: line \d+: nested more than 32 levels deep$"),
        "duplicate key": (b"fps: 15\nfps: 30\n", r"metadata: line 2: duplicate key 'fps'$"),
        "python tag": (b"fps: !!python/object/apply:os.system ['true']\n", r"metadata: not valid YAML"),
        "syntax error": (b"fps: [15\n", r"metadata: not valid YAML \(.* at line \d+\)$"),
        "a list, not a mapping": (b"- 1\n- 2\n", r"metadata: must be a mapping, got \[1, 2\]$"),
        "integer keys": (b"1: 2\n", r"metadata: keys must be strings, got 1$"),
    }


def _header_cases(g):
    return {
        "empty file": (b"", "bad magic"),
        "not a recording": (b"PK\x03\x04" + bytes(100), "bad magic"),
        "unknown version": (g.header(g.meta(), version=9), "unknown recording format version 9"),
        "4 GiB metadata claimed": (
            g.header(g.meta(), length=HUGE),
            r"metadata: length must be at most 1048576 bytes, got 4294967295$",
        ),
        "metadata cut short": (
            g.header(g.meta(), length=1_000_000),
            r"metadata: incomplete \(\d+ bytes announced, \d+ in the file\)$",
        ),
        "metadata checksum wrong": (g.header(g.meta(), crc=1), "metadata is damaged"),
    }


def _one_line(msg: str, name: str) -> None:
    assert "\n" not in msg and len(msg) < 300 and msg.startswith(name + ": "), msg


def test_bad_metadata_is_refused_naming_key_value_and_bound(garec):
    cases = {
        **{
            k: (garec.header(m) if isinstance(m, (dict, bytes)) else m, rx)
            for k, (m, rx) in _meta_cases(garec).items()
        },
        **_header_cases(garec),
    }
    frames = garec.chunk("frames", garec.frame_arrays(8))
    for what, (head, rx) in cases.items():
        p = garec.path("meta")
        p.write_bytes(head + frames)
        with pytest.raises(RecordingError) as info:
            RecordingReader(p)
        msg = str(info.value)
        _one_line(msg, p.name)
        assert re.search(rx, msg), f"{what}: {msg}"


def test_not_a_file_is_refused(garec, tmp_path):
    for p in (tmp_path, tmp_path / "missing.garec"):
        with pytest.raises(RecordingError, match="not a regular file|cannot open"):
            RecordingReader(p)


# ---- chunks: a bad chunk between two good ones is skipped, located and counted ----


def _chunk_cases(g):
    fa = g.frame_arrays(8, first=8)  # the bad chunk stands where frames 8..15 would be
    ia = g.imu_arrays(8, first=8)
    zeros_bomb = bz2.compress(bytes(20_000_000), 9)

    def frames(**change):
        a = dict(fa)
        for k, v in change.items():
            if v is None:
                a.pop(k)
            else:
                a[k] = v
        return g.chunk("frames", a)

    def imu(**change):
        a = dict(ia)
        for k, v in change.items():
            if v is None:
                a.pop(k)
            else:
                a[k] = v
        return g.chunk("imu", a)

    t_inf = fa["t"].copy()
    t_inf[3] = np.inf
    gyro_nan = ia["gyro_rps"].copy()
    gyro_nan[5, 1] = np.nan
    back = ia["host_t"].copy()
    back[10] = back[0]
    members = _members(fa)
    huge_npy = dict(members, **{"depth_data.npy": _npy(fa["depth_data"], shape=(200000, 200000))})
    pickled = dict(members, **{"index.npy": _npy(np.zeros(8, np.int64), descr="|O")})
    return {
        "4 GiB chunk claimed": (g.chunk("frames", fa, length=HUGE), r"payload length must be at most"),
        "length beyond the file": (g.chunk("frames", fa, length=MAX_CHUNK_BYTES - 1), r"incomplete chunk \("),
        "checksum wrong": (g.chunk("frames", fa, crc=7), "chunk checksum mismatch"),
        "no chunk magic": (b"JUNK" + g.chunk("frames", fa)[4:], r"no chunk magic, got b'JUNK'"),
        "payload not a zip": (
            g.chunk("frames", b"this is no zip archive" * 10),
            r"payload: not a valid npz archive",
        ),
        "empty payload": (g.chunk("frames", b""), r"payload: not a valid npz archive"),
        "zip of deflated members": (
            g.chunk("frames", _zip(members, zipfile.ZIP_DEFLATED)),
            r"depth_data|index|t.*compressed or encrypted",
        ),
        "npy header claims 200000x200000": (
            g.chunk("frames", _zip(huge_npy)),
            r"depth_data: shape does not fit the member's \d+ data bytes, got \(200000, 200000\)",
        ),
        "object dtype (pickle)": (
            g.chunk("frames", _zip(pickled)),
            r"index: (dtype is not a plain|unreadable array)",
        ),
        "members sharing their bytes": (
            g.chunk("frames", _shared(members["depth_data.npy"], [f"a{k}.npy" for k in range(20)])),
            r"payload: members hold more bytes than the payload's",
        ),
        "member not .npy": (
            g.chunk("frames", _zip(dict(members, **{"evil.txt": b"x"}))),
            r"member is not a named .npy array, got 'evil.txt'",
        ),
        "missing t": (frames(t=None), r"t: missing array;"),
        "t is infinite": (frames(t=t_inf), r"t: must be finite, got inf"),
        "t goes backwards": (frames(t=fa["t"][::-1].copy()), r"t: frame times must increase"),
        "t before the previous chunk": (frames(t=fa["t"] - 100), r"t: first frame time must follow"),
        "index is float": (
            frames(index=fa["index"].astype(np.float64)),
            r"index: dtype must be int64, got 'float64'",
        ),
        "index of another length": (frames(t=fa["t"][:5]), r"t: shape must be \(8,\), got \(5,\)"),
        "depth_shape not the camera's": (
            frames(depth_shape=np.array([8, 48, 64], np.int64)),
            r"depth_shape: must be \(8, 24, 32\).*got \(8, 48, 64\)",
        ),
        "depth_shape of 2 numbers": (
            frames(depth_shape=np.array([8, 24], np.int64)),
            r"depth_shape: shape must be \(3,\), got \(2,\)",
        ),
        "depth_data missing": (frames(depth_data=None), r"depth_data: missing array"),
        "depth_data no bzip2": (
            frames(depth_data=np.arange(64, dtype=np.uint8)),
            r"depth_data: does not start like a bzip2 stream, got b'\\x00\\x01",
        ),
        "truth partly missing": (
            frames(truth_pixels=None),
            r"truth_pixels: missing array \(truth arrays come all or none\)",
        ),
        "truth label 9": (frames(truth_label=np.full(8, 9)), r"truth_label: labels must be 0..8"),
        "truth points of wrong shape": (
            frames(truth_points_m=np.zeros((8, 3))),
            r"truth_points_m: must be float of shape \(8, 3, 3\)",
        ),
        "unexpected array": (frames(extra=np.zeros(3)), r"extra: unexpected array"),
        "IMU accel (n, 2)": (
            imu(accel_mps2=ia["accel_mps2"][:, :2].copy()),
            r"accel_mps2: shape must be \(56, 3\), got \(56, 2\)",
        ),
        "IMU host_t missing": (imu(host_t=None), r"host_t: missing array"),
        "IMU gyro nan": (imu(gyro_rps=gyro_nan), r"gyro_rps: must be finite, got nan"),
        "IMU host_t backwards": (imu(host_t=back), r"host_t: receive times must not go backwards"),
        "IMU counter float": (imu(counter=ia["counter"].astype(np.float32)), r"counter: dtype must be int64"),
        "segment label 9": (
            g.chunk(
                "segments", {"label": np.array([9], np.int8), "t_start": np.zeros(1), "t_end": np.ones(1)}
            ),
            r"label: segment labels must be 1..8",
        ),
        "segment ends before it starts": (
            g.chunk(
                "segments", {"label": np.array([1], np.int8), "t_start": np.ones(1), "t_end": np.zeros(1)}
            ),
            r"t_end: a segment must not end before it starts",
        ),
        "unknown chunk kind": (g.chunk(7, fa), r"kind: unknown chunk kind, got 7"),
        "bzip2 bomb, verified": (
            frames(depth_data=np.frombuffer(zeros_bomb, np.uint8)),
            r"depth_data: decompresses to more than the 12288 bytes the depth shape needs",
        ),
        "depth too short, verified": (
            frames(depth_data=np.frombuffer(bz2.compress(bytes(100)), np.uint8)),
            r"depth_data: decompresses to 100 bytes, the depth shape needs 12288",
        ),
        "stray bytes after the depth, verified": (
            frames(depth_data=np.concatenate([fa["depth_data"], np.ones(2, np.uint8)])),
            r"depth_data: 2 stray bytes after the bzip2 stream",
        ),
        "garbage between chunks": (bytes(range(256)) * 3, r"no chunk magic"),
    }


def test_a_bad_chunk_between_good_ones_is_skipped_located_and_counted(garec):
    good_a = garec.chunk("frames", garec.frame_arrays(8))
    good_c = garec.chunk("frames", garec.frame_arrays(8, first=16))
    cases = _chunk_cases(garec)
    assert len(cases) + len(_meta_cases(garec)) + len(_header_cases(garec)) >= 60
    for what, (bad, rx) in cases.items():
        p = garec.assemble(good_a, bad, good_c)
        offset = len(garec.header(garec.meta())) + len(good_a)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            r = RecordingReader(p, verify_depth="verified" in what)
        with r:
            msgs = [str(w.message) for w in caught]
            assert len(msgs) == 1 and caught[0].category is RuntimeWarning, (what, msgs)
            _one_line(msgs[0], p.name)
            assert msgs[0].startswith(f"{p.name}: chunk 1 at byte {offset}: "), (what, msgs[0])
            assert re.search(rx, msgs[0]), f"{what}: {msgs[0]}"
            assert "reading the 16 frames of the whole chunks (8 before the first damage)" in msgs[0], msgs[0]
            assert len(r) == 16 and [(d.chunk, d.offset, d.frames_before) for d in r.damage] == [
                (1, offset, 8)
            ]
            assert r.damage[0].resumed_at == offset + len(bad)
            assert [item.frame.index for item in r] == list(range(8)) + list(range(16, 24))


def test_nothing_readable_is_an_error_naming_the_first_damage(garec):
    head = len(garec.header(garec.meta()))
    for bad in (
        garec.chunk("frames", garec.frame_arrays(8), crc=1),
        garec.chunk("frames", garec.frame_arrays(8))[:40],
    ):
        p = garec.assemble(bad)
        with pytest.raises(
            RecordingError, match=rf"^{p.name}: no readable frame: chunk 0 at byte {head}: "
        ) as info:
            RecordingReader(p)
        assert info.value.offset == head and info.value.frames_readable == 0


def test_depth_that_fails_to_decode_on_reading_raises_with_its_offset(garec):
    """A checksum-valid chunk whose depth is no bzip2 stream passes the (cheap) open; reading
    its frames raises RecordingError naming the chunk, and the damage is recorded."""
    a = garec.frame_arrays(8, first=8)
    cut = a["depth_data"][: len(a["depth_data"]) // 2]  # a whole stream header, the rest cut short
    bad = garec.chunk("frames", dict(a, depth_data=cut))
    good = garec.chunk("frames", garec.frame_arrays(8))
    p = garec.assemble(good, bad)
    offset = len(garec.header(garec.meta())) + len(good)
    with RecordingReader(p) as r:
        assert len(r) == 16 and not r.damage
        seen = []
        with pytest.raises(
            RecordingError,
            match=rf"^{p.name}: chunk 1 at byte {offset}: depth_data: the bzip2 stream ends early, "
            r"after \d+ of the 12288 bytes the depth shape needs; frames 8 to 15 cannot be read \(the 8 before them can\)$",
        ) as info:
            for item in r:
                seen.append(item.frame.index)
        assert seen == list(range(8)) and info.value.offset == offset and info.value.frames_readable == 8
        assert [(d.chunk, d.offset) for d in r.damage] == [(1, offset)]
        assert r.damage_report().endswith("; reading the 8 frames before it")
    with (
        pytest.warns(
            RuntimeWarning,
            match=r"the bzip2 stream ends early, after \d+ of the 12288 bytes the depth shape needs; reading the 8 frames before it$",
        ),
        RecordingReader(p, verify_depth=True) as r,
    ):
        assert len(r) == 8


def test_a_header_only_recording_opens_empty_without_a_warning(garec):
    p = garec.assemble()
    with RecordingReader(p) as r:
        assert len(r) == 0 and not r.damage and list(r) == []


def test_warn_false_leaves_the_report_to_the_caller(garec):
    good = garec.chunk("frames", garec.frame_arrays(8))
    p = garec.assemble(good, good[:-10])
    with RecordingReader(p, warn=False) as r:  # filterwarnings=error: any warning would fail here
        assert len(r) == 8 and r.damage_report() == (
            f"chunk 1 at byte {len(garec.header(garec.meta())) + len(good)}: incomplete chunk "
            f"({len(good) - 13} bytes announced, {len(good) - 23} in the file); reading the 8 frames before it"
        )


def test_frame_times_are_the_readable_frames_and_read_only(garec):
    good = garec.chunk("frames", garec.frame_arrays(8))
    later = garec.chunk("frames", garec.frame_arrays(8, first=40))
    p = garec.assemble(good, b"\0" * 100, later)
    with pytest.warns(RuntimeWarning, match="no chunk magic"):
        r = RecordingReader(p)
    with r:
        t = r.frame_times
        np.testing.assert_array_equal(t, [item.frame.t for item in r])
        assert np.diff(t).max() == pytest.approx(33 / 15)  # the jump over the lost frames is there to see
        with pytest.raises(ValueError):
            t[0] = 1.0


def test_the_writer_refuses_what_the_reader_would(garec):
    from agent.recording import RecordingWriter
    from agent.records import DepthFrame, SourceItem

    for bad, rx in (
        (0, r"chunk_frames: must be an integer in \[1, 1024\], got 0$"),
        (2.5, r"got 2.5$"),
        (5000, r"got 5000$"),
    ):
        with pytest.raises(RecordingError, match=rx):
            RecordingWriter(garec.path(), garec.camera, garec.meta(), bad)
    with pytest.raises(
        RecordingError, match=r"^metadata: fps: must be a finite number in \(0, 1000\], got 'fast'$"
    ):
        RecordingWriter(garec.path(), garec.camera, garec.meta(fps="fast"))
    p = garec.path()
    items = garec.items(3)
    with RecordingWriter(p, garec.camera, garec.meta(), np.int64(2)) as w:
        w.add(items[0])
        for t in (items[0].frame.t, float("nan")):  # not after the previous frame, not finite
            with pytest.raises(RecordingError, match=r"time must be finite and after the previous frame's"):
                w.add(SourceItem(DepthFrame(1, t, items[1].frame.depth_mm)))
        w.add(items[1])
        w.add(items[2])
    with RecordingReader(p) as r:
        assert [i.frame.index for i in r] == [0, 1, 2] and not r.damage


@pytest.mark.timeout(120)  # an unbounded search would checksum ~150 GB: a hang bound, not a timing
def test_resynchronising_over_hostile_bytes_is_bounded(garec):
    """Garbage full of chunk magics whose lengths reach far: the search checksums at most about
    twice the file's size, then gives up, keeping what it read."""
    good = garec.chunk("frames", garec.frame_arrays(8))
    fake = struct.pack("<4sBII", b"CHNK", 1, 1 << 20, 0)
    p = garec.assemble(good, b"\0" + fake * 150_000)  # ~2 MB, 150 000 candidates
    with pytest.warns(RuntimeWarning, match="chunk 1 at byte .*; reading the 8 frames before it$"):
        r = RecordingReader(p)
    with r:
        assert len(r) == 8 and r.damage[0].resumed_at is None
    many = garec.assemble(good, *([good] * 200))  # 200 copies repeating the first frame times: each refused
    with (
        pytest.warns(
            RuntimeWarning, match=r"first frame time must follow .*; skipped it, 64 damaged chunks in all"
        ),
        RecordingReader(many) as r,
    ):
        assert (
            len(r) == 8
            and len(r.damage) == 64
            and r.damage[-1].reason.endswith("(too much damage: stopped reading)")
        )


@pytest.mark.timeout(120)  # scanning the 64 GiB tail would take far longer: a hang bound, not a timing
def test_a_huge_sparse_tail_is_searched_only_so_far(garec):
    good = garec.chunk("frames", garec.frame_arrays(8))
    p = garec.assemble(good, b"JUNK")
    with open(p, "r+b") as f:
        f.truncate(64 << 30)  # 64 GiB of holes: no disk used
    with (
        pytest.warns(RuntimeWarning, match=r"no chunk magic, got b'JUNK'; reading the 8 frames before it$"),
        RecordingReader(p) as r,
    ):
        assert len(r) == 8
    p.unlink()
    with pytest.raises(RecordingError, match="cannot open"):
        RecordingReader(str(p) + "\0x")


def test_a_file_name_with_a_newline_still_gives_one_line(garec, tmp_path):
    p = tmp_path / "two\nlines.garec"
    p.write_bytes(b"garbage")
    with pytest.raises(
        RecordingError, match=r"^two lines.garec: not a gesture-agent recording \(bad magic\)$"
    ):
        RecordingReader(p)
