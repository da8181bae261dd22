"""The labels file: exact round trip, and every kind of bad file refused with one line."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml

from agent.errors import InputError
from agent.labels import (
    LABELS_FORMAT,
    Labels,
    LabelSegment,
    LabelsError,
    labels_from_dict,
    read_labels,
    write_labels,
)

SPAN = (0.0, 10.0)


def doc(*segments, **top):
    d = {"format": LABELS_FORMAT, "format_version": 1, "segments": list(segments)}
    d.update(top)
    return d


def seg(start=1.0, end=2.0, gesture="G1", **kw):
    return {"start": start, "end": end, "gesture": gesture, "worker": "w1", "labeller": "ana", **kw}


def test_round_trip_keeps_times_exactly(tmp_path):
    rng = np.random.default_rng(3)
    edges = np.sort(rng.uniform(0, 10, 40))
    segs = tuple(
        LabelSegment(float(a), float(b), f"G{1 + k % 5}", "w1", "ana", None if k % 2 else float(rng.random()))
        for k, (a, b) in enumerate(zip(edges[::2], edges[1::2]))
    )
    labels = Labels(segs, "w1.garec", "a" * 64)
    p = tmp_path / "w1.labels.yaml"
    write_labels(p, labels)
    back = read_labels(p, SPAN)
    assert back == labels
    assert [s.start for s in back.segments] == [s.start for s in segs]


def test_json_is_read_too(tmp_path):
    p = tmp_path / "l.json"
    p.write_text(json.dumps(doc(seg(3.0, 4.0, "G4"), seg(1.0, 2.0, "G2", confidence=0.5))))
    labels = read_labels(p, SPAN)
    # sorted by start
    assert [(s.gesture, s.start, s.label) for s in labels.segments] == [("G2", 1.0, 2), ("G4", 3.0, 4)]
    assert labels.segments[0].confidence == 0.5


def test_touching_segments_are_allowed():
    labels = labels_from_dict(doc(seg(1.0, 2.0), seg(2.0, 3.0, "G2")), "f", SPAN)
    assert len(labels.segments) == 2


@pytest.mark.parametrize(
    "d, words",
    [
        (doc(seg(1.0, 2.5), seg(2.0, 3.0, "G2")), "segments[1]: G2 at 2.000-3.000 s overlaps segments[0]"),
        (doc(seg(2.0, 3.0, "G2"), seg(1.0, 2.5)), "segments[0]: G2 at 2.000-3.000 s overlaps segments[1]"),
        (doc(seg(1.0, 1.0)), "segments[0].end: 1.0 s must be after the start"),
        (doc(seg(2.0, 1.0)), "must be after the start"),
        (
            doc(seg(gesture="G9")),
            "segments[0].gesture: unknown gesture 'G9' (known: G1, G2, G3, G4, G5, G6, G7, G8)",
        ),
        (doc(seg(gesture="none")), "unknown gesture 'none'"),
        (doc(seg(gesture=1)), "unknown gesture 1"),
        (doc(seg(-0.5, 1.0)), "segments[0]: G1 at -0.500-1.000 s is outside the recording (0.000-10.000 s)"),
        (doc(seg(9.0, 10.5)), "is outside the recording"),
        (doc(seg(start=float("nan"))), "segments[0].start: must be finite, got nan"),
        (doc(seg(end=float("inf"))), "segments[0].end: must be finite, got inf"),
        (doc(seg(start="1.0")), "segments[0].start: must be a number, got '1.0'"),
        (doc(seg(start=True)), "must be a number, got True"),
        (doc(seg(start=10**400)), "too large"),
        (doc(seg(confidence=1.5)), "segments[0].confidence: 1.5 is not within 0..1"),
        (doc(seg(confidence=float("nan"))), "confidence: must be finite"),
        (doc(seg(worker="")), "segments[0].worker: must be a non-empty string"),
        (doc(seg(labeller="a\nb")), "segments[0].labeller: must be one line"),
        (doc({"start": 1.0, "end": 2.0, "gesture": "G1", "worker": "w"}), "segments[0].labeller: missing"),
        (doc(seg(colour="red")), "segments[0].colour: unknown key"),
        (doc([1, 2]), "segments[0]: must be a mapping"),
        (doc(seg(), extra=1), "f: extra: unknown key"),
        ({"format": LABELS_FORMAT, "segments": []}, "format_version: missing"),
        (doc(format="gesture-agent/recognition-model"), "format: is 'gesture-agent/recognition-model'"),
        (doc(format_version=2), "format_version: is 2; this agent reads version 1"),
        (doc(format_version=True), "format_version: is True"),
        (doc(recording_sha256="xyz"), "recording_sha256: must be 64 lower-case hex digits"),
        ({"format": LABELS_FORMAT, "format_version": 1, "segments": {"a": 1}}, "segments: must be a list"),
        ([1, 2, 3], "f: must be a mapping"),
    ],
)
def test_bad_documents_are_refused_with_one_line(d, words):
    with pytest.raises(LabelsError) as e:
        labels_from_dict(d, "f", SPAN)
    msg = str(e.value)
    assert isinstance(e.value, InputError)
    assert "\n" not in msg
    assert msg.startswith("f: ")
    assert words in msg


@pytest.mark.parametrize(
    "text, words",
    [
        (b"format: [unclosed\n", "not valid YAML (line"),
        (b"a: &x [1]\nb: *x\n", "alias"),
        (b"format: 1\nformat: 2\n", "duplicate"),
        (b"!!python/object:os.system {}\n", "not valid YAML"),
        (b"\xff\xfe\x00junk", "not UTF-8"),
        (b"[" * 100 + b"]" * 100, "nested more than"),
    ],
)
def test_hostile_files_are_refused_with_one_line(tmp_path, text, words):
    p = tmp_path / "bad.yaml"
    p.write_bytes(text)
    with pytest.raises(LabelsError) as e:
        read_labels(p, SPAN)
    assert "\n" not in str(e.value)
    assert str(e.value).startswith(str(p))
    assert words in str(e.value)


def test_too_large_and_missing_files(tmp_path):
    p = tmp_path / "huge.yaml"
    p.write_bytes(b"#" * (4 * 1024 * 1024 + 1))
    with pytest.raises(LabelsError, match="more than the 4194304 a labels file may have"):
        read_labels(p)
    with pytest.raises(LabelsError, match="cannot read"):
        read_labels(tmp_path / "absent.yaml")


def test_writer_output_is_plain_yaml(tmp_path):
    p = tmp_path / "l.yaml"
    write_labels(p, Labels((LabelSegment(1.0, 2.0, "G3", "w1", "ana", 0.75),)))
    d = yaml.safe_load(p.read_text())
    assert d == doc(seg(1.0, 2.0, "G3", confidence=0.75))
    assert not (tmp_path / "l.yaml.tmp").exists()


def test_added_gestures_are_labels_too():
    from agent.labels.format import LABEL_NAMES, LabelSegment, label_name

    assert LABEL_NAMES[:5] == ("G1", "G2", "G3", "G4", "G5") and LABEL_NAMES[5:] == ("G6", "G7", "G8")
    for label in range(1, 9):
        assert LabelSegment(0.0, 1.0, label_name(label), "w1", "me").label == label
