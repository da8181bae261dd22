"""ELAN review: labels -> eaf -> labels identical, and hostile projects refused with one line."""

from __future__ import annotations

import pytest

from agent.labels import Labels, LabelSegment, LabelsError
from agent.labels.elan import read_eaf, write_eaf
from agent.labels.prelabel import Interval

SPAN = (0.0, 10.0)


def labels(times=((0.5, 1.75, "G1"), (2.0, 3.1, "G2"), (3.1, 5.25, "G3"), (8.0, 9.999, "G5"))):
    return Labels(tuple(LabelSegment(a, b, g, "w9", "ana") for a, b, g in times))


def test_round_trip_is_identical(tmp_path):
    p = tmp_path / "r.eaf"
    original = labels()
    write_eaf(p, original, tiers={"gun IMU motion": [Interval(2.5, 3.0, "moving")]}, span=SPAN)
    assert read_eaf(p, SPAN) == original


def test_round_trip_with_a_clock_far_from_zero(tmp_path):
    # a live camera's host clock: the project counts from the first frame, the file keeps the origin
    span = (1_734_000_000.1234, 1_734_000_010.5)
    shifted = labels(((1_734_000_001.25, 1_734_000_002.5, "G4"), (1_734_000_003.001, 1_734_000_004.0, "G1")))
    p = tmp_path / "r.eaf"
    write_eaf(p, shifted, span=span)
    assert read_eaf(p, span) == shifted
    assert "1734000001" not in p.read_text()  # ELAN's timeline starts with the video


def test_overrides_and_sub_millisecond_times_are_rounded(tmp_path):
    p = tmp_path / "r.eaf"
    write_eaf(p, labels(((0.50049, 1.0, "G1"),)), span=SPAN)
    back = read_eaf(p, SPAN, labeller="bob", worker="w2")
    assert back.segments == (LabelSegment(0.5, 1.0, "G1", "w2", "bob"),)


def edited(tmp_path, old: str, new: str, count: int = 1):
    p = tmp_path / "r.eaf"
    write_eaf(p, labels(), span=SPAN)
    text = p.read_text()
    assert old in text, old
    p.write_text(text.replace(old, new, count))
    return p


@pytest.mark.parametrize(
    "old, new, words",
    [
        (
            ">G2<",
            ">G9<",
            "gestures[1] at 2.000 s: unknown gesture 'G9' (known: G1, G2, G3, G4, G5, G6, G7, G8)",
        ),
        (">G2<", "><", "unknown gesture ''"),
        ('TIME_VALUE="2000"', 'TIME_VALUE="1500"', "gestures[1]: G2 at 1.500-3.100 s overlaps gestures[0]"),
        ('TIME_VALUE="9999"', 'TIME_VALUE="10500"', "G5 at 8.000-10.500 s is outside the recording"),
        ('TIME_VALUE="3100"', 'TIME_VALUE="1900"', "ends before it starts"),
        ('TIER_ID="gestures"', 'TIER_ID="gesture"', "no tier named 'gestures' (tiers: 'gesture'"),
        ('PARTICIPANT="w9"', 'PARTICIPANT=""', "PARTICIPANT (the worker) must be set"),
        ("<TIME_ORDER>", "<TIME_ORDER", "not a readable ELAN project"),
        ("<?xml", '<?xml version="1.0"?><!DOCTYPE x [<!ENTITY a "aaaa">]><?x', "declares a DTD or entities"),
        (
            'NAME="gesture-agent:clock_origin_ms">0<',
            'NAME="gesture-agent:clock_origin_ms">soon<',
            "not an integer",
        ),
    ],
)
def test_hostile_projects_are_refused_with_one_line(tmp_path, old, new, words):
    p = edited(tmp_path, old, new)
    with pytest.raises(LabelsError) as e:
        read_eaf(p, SPAN)
    assert "\n" not in str(e.value)
    assert str(e.value).startswith(str(p))
    assert words in str(e.value)


@pytest.mark.parametrize(
    "content",
    [
        b"",
        b"\x00\x01\x02 not xml",
        b"<ANNOTATION_DOCUMENT>",
        b"<a>" * 10000,
        "<x>\u00e9</x>".encode("latin-1"),
    ],
)
def test_garbage_is_refused(tmp_path, content):
    p = tmp_path / "g.eaf"
    p.write_bytes(content)
    with pytest.raises(LabelsError) as e:
        read_eaf(p, SPAN)
    assert "\n" not in str(e.value)


def test_missing_and_huge(tmp_path):
    with pytest.raises(LabelsError, match="cannot read"):
        read_eaf(tmp_path / "none.eaf", SPAN)
    p = tmp_path / "big.eaf"
    p.write_bytes(b" " * (16 * 1024 * 1024 + 1))
    with pytest.raises(LabelsError, match="more than the"):
        read_eaf(p, SPAN)


def test_one_review_holds_one_worker_and_labeller(tmp_path):
    two = Labels((LabelSegment(1.0, 2.0, "G1", "w1", "ana"), LabelSegment(3.0, 4.0, "G1", "w2", "ana")))
    with pytest.raises(LabelsError, match="2 worker/labeller pairs"):
        write_eaf(tmp_path / "x.eaf", two)


def test_without_pympi_the_error_names_the_extra(tmp_path, monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "pympi", None)  # import pympi now raises ImportError
    with pytest.raises(LabelsError, match=r"pip install 'gesture-agent\[label\]'"):
        write_eaf(tmp_path / "x.eaf", labels(), span=SPAN)
