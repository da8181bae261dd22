"""The labels file of a recording: what a person (or the virtual cell's truth) says happened when.

A labels file is plain YAML (JSON is YAML too) read through :mod:`agent.safe_yaml`; every value
is checked against the recording it describes, and anything wrong is refused with one line
naming the file and the key (``docs/labels.md``).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from agent.errors import InputError
from agent.records import MAX_LABEL, gesture_name
from agent.safe_yaml import YamlLimitError, short
from agent.safe_yaml import load as safe_load

LABELS_FORMAT = "gesture-agent/labels"
LABELS_FORMAT_VERSION = 1
#: the gesture names a segment may carry: the assembly's (``agent.GESTURES`` without the null
#: class), then the gestures a model may have added (G6 .. G{MAX_LABEL})
LABEL_NAMES = tuple(gesture_name(i) for i in range(1, MAX_LABEL + 1))


def label_name(label: int) -> str:
    """The name of gesture ``label`` (1..MAX_LABEL) in labels files: G1, G2, ..."""
    return LABEL_NAMES[int(label) - 1]


#: far above any session (a day of cycles is a few thousand gestures); bounds the work per file
MAX_SEGMENTS = 100_000
#: a labels file larger than this is refused unread
MAX_LABELS_BYTES = 4 * 1024 * 1024
#: names of workers and labellers are short identifiers, not documents
MAX_NAME_CHARS = 120

_TOP_KEYS = ("format", "format_version", "recording", "recording_sha256", "segments")
_REQUIRED_TOP = ("format", "format_version", "segments")
_SEGMENT_KEYS = ("start", "end", "gesture", "worker", "labeller", "confidence")
_REQUIRED_SEGMENT = ("start", "end", "gesture", "worker", "labeller")


class LabelsError(InputError):
    """A labels file (or ELAN tier) the agent cannot use; one line naming the file and the key."""


@dataclass(frozen=True)
class LabelSegment:
    """One gesture: ``start`` and ``end`` in seconds on the recording's clock, ``end > start``."""

    start: float
    end: float
    gesture: str  # one of LABEL_NAMES
    worker: str
    labeller: str
    confidence: float | None = None

    @property
    def label(self) -> int:
        """The gesture's label number (1..5 = G1..G5, above: gestures added to a model)."""
        return LABEL_NAMES.index(self.gesture) + 1

    def to_dict(self) -> dict:
        d: dict = {
            "start": self.start,
            "end": self.end,
            "gesture": self.gesture,
            "worker": self.worker,
            "labeller": self.labeller,
        }
        if self.confidence is not None:
            d["confidence"] = self.confidence
        return d


@dataclass(frozen=True)
class Labels:
    """The segments of one recording, sorted by start, none overlapping."""

    segments: tuple[LabelSegment, ...]
    recording: str | None = None  # the recording's file name, for a person reading the file
    recording_sha256: str | None = None  # when given, the recording must have this checksum
    extra: dict = field(default_factory=dict, compare=False, repr=False)

    def to_dict(self) -> dict:
        d: dict = {"format": LABELS_FORMAT, "format_version": LABELS_FORMAT_VERSION}
        if self.recording is not None:
            d["recording"] = self.recording
        if self.recording_sha256 is not None:
            d["recording_sha256"] = self.recording_sha256
        d["segments"] = [s.to_dict() for s in self.segments]
        return d


def _key(k) -> str:
    return " ".join(k.split())[:30] if isinstance(k, str) else short(k, 30)


def _bad(where: str, key: str, problem: str) -> LabelsError:
    return LabelsError(f"{where}: {key}: {problem}" if key else f"{where}: {problem}")


def _number(where: str, key: str, v) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise _bad(where, key, f"must be a number, got {short(v)}")
    try:
        x = float(v)
    except OverflowError:
        raise _bad(where, key, "is too large a number") from None
    if not math.isfinite(x):
        raise _bad(where, key, f"must be finite, got {x}")
    return x


def _name(where: str, key: str, v) -> str:
    if not isinstance(v, str) or not v.strip():
        raise _bad(where, key, f"must be a non-empty string, got {short(v)}")
    if len(v) > MAX_NAME_CHARS or any(c in v for c in "\n\r\x00"):
        raise _bad(where, key, f"must be one line of at most {MAX_NAME_CHARS} characters")
    return v


def check_segments(
    segments: list[LabelSegment], where: str, span: tuple[float, float] | None, what: str = "segments"
) -> tuple[LabelSegment, ...]:
    """Sort by start, then refuse overlaps and times outside ``span`` (the recording's clock)."""
    order = sorted(range(len(segments)), key=lambda i: (segments[i].start, segments[i].end))
    out = tuple(segments[i] for i in order)
    for k in range(1, len(out)):
        a, b = out[k - 1], out[k]
        if b.start < a.end:
            i, j = order[k - 1], order[k]
            raise _bad(
                where,
                f"{what}[{j}]",
                f"{b.gesture} at {b.start:.3f}-{b.end:.3f} s overlaps {what}[{i}] "
                f"({a.gesture} at {a.start:.3f}-{a.end:.3f} s)",
            )
    if span is not None:
        lo, hi = span
        for i in order:
            s = segments[i]
            if s.start < lo or s.end > hi:
                raise _bad(
                    where,
                    f"{what}[{i}]",
                    f"{s.gesture} at {s.start:.3f}-{s.end:.3f} s is outside the recording "
                    f"({lo:.3f}-{hi:.3f} s)",
                )
    return out


def make_segment(where: str, key: str, d: dict) -> LabelSegment:
    """One segment from a mapping, every field checked."""
    if not isinstance(d, dict):
        raise _bad(where, key, f"must be a mapping, got {short(d)}")
    for k in d:
        if k not in _SEGMENT_KEYS:
            raise _bad(where, f"{key}.{_key(k)}", f"unknown key (known: {', '.join(_SEGMENT_KEYS)})")
    for k in _REQUIRED_SEGMENT:
        if k not in d:
            raise _bad(where, f"{key}.{k}", "missing")
    start = _number(where, f"{key}.start", d["start"])
    end = _number(where, f"{key}.end", d["end"])
    if not end > start:
        raise _bad(where, f"{key}.end", f"{end} s must be after the start ({start} s)")
    g = d["gesture"]
    if g not in LABEL_NAMES:
        raise _bad(where, f"{key}.gesture", f"unknown gesture {short(g)} (known: {', '.join(LABEL_NAMES)})")
    conf = d.get("confidence")
    if conf is not None:
        conf = _number(where, f"{key}.confidence", conf)
        if not 0.0 <= conf <= 1.0:
            raise _bad(where, f"{key}.confidence", f"{conf} is not within 0..1")
    return LabelSegment(
        start,
        end,
        g,
        _name(where, f"{key}.worker", d["worker"]),
        _name(where, f"{key}.labeller", d["labeller"]),
        conf,
    )


def labels_from_dict(doc, where: str, span: tuple[float, float] | None = None) -> Labels:
    """Validate a parsed labels document; ``span``: the recording's (first, last) time in s."""
    if not isinstance(doc, dict):
        raise _bad(where, "", f"must be a mapping with keys {', '.join(_REQUIRED_TOP)}, got {short(doc)}")
    for k in doc:
        if k not in _TOP_KEYS:
            raise _bad(where, _key(k), f"unknown key (known: {', '.join(_TOP_KEYS)})")
    for k in _REQUIRED_TOP:
        if k not in doc:
            raise _bad(where, k, "missing")
    if doc["format"] != LABELS_FORMAT:
        raise _bad(where, "format", f"is {short(doc['format'])}, expected {LABELS_FORMAT!r}")
    v = doc["format_version"]
    if isinstance(v, bool) or v != LABELS_FORMAT_VERSION:
        raise _bad(
            where,
            "format_version",
            f"is {short(v)}; this agent reads version {LABELS_FORMAT_VERSION} (a newer file needs a newer agent)",
        )
    rec = doc.get("recording")
    if rec is not None:
        rec = _name(where, "recording", rec)
    sha = doc.get("recording_sha256")
    if sha is not None and (
        not isinstance(sha, str) or len(sha) != 64 or any(c not in "0123456789abcdef" for c in sha)
    ):
        raise _bad(where, "recording_sha256", f"must be 64 lower-case hex digits, got {short(sha)}")
    segs = doc["segments"]
    if segs is None:
        segs = []
    if not isinstance(segs, list):
        raise _bad(where, "segments", f"must be a list, got {short(segs)}")
    if len(segs) > MAX_SEGMENTS:
        raise _bad(where, "segments", f"{len(segs)} segments, more than {MAX_SEGMENTS}")
    parsed = [make_segment(where, f"segments[{i}]", d) for i, d in enumerate(segs)]
    return Labels(check_segments(parsed, where, span), rec, sha)


def read_labels(path: str | Path, span: tuple[float, float] | None = None) -> Labels:
    """Read and validate a labels file (``span``: the recording's time span, when known)."""
    path = Path(path)
    where = " ".join(str(path).split())
    try:
        size = os.stat(path).st_size
        if size > MAX_LABELS_BYTES:
            raise _bad(where, "", f"{size} bytes, more than the {MAX_LABELS_BYTES} a labels file may have")
        data = path.read_bytes()
    except OSError as exc:
        raise _bad(where, "", f"cannot read ({exc.strerror or type(exc).__name__})") from None
    try:
        doc = safe_load(data, max_bytes=MAX_LABELS_BYTES, aliases=False)
    except YamlLimitError as exc:
        raise _bad(where, "", str(exc)) from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = f"line {mark.line + 1}: " if mark is not None else ""
        problem = getattr(exc, "problem", None) or type(exc).__name__
        raise _bad(where, "", f"not valid YAML ({line}{short(str(problem), 80)})") from None
    return labels_from_dict(doc, where, span)


def write_labels(path: str | Path, labels: Labels) -> None:
    """Write ``labels`` (times as Python's shortest round-trip repr: reading back is exact)."""
    path = Path(path)
    text = yaml.safe_dump(labels.to_dict(), sort_keys=False, allow_unicode=True, width=1000)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)
