"""Labels beside recordings and datasets: the segment arrays training reads, from truth or labels.

``segments_for(recording, labels)`` gives the ``(n, 3)`` float array ``label, t_start, t_end``
that the training code builds from a recording's ground truth, so training switches from truth
to a labels file with one call. ``dataset.yaml`` names each recording's labels file under the
key ``labels`` (``docs/labels.md``).
"""

from __future__ import annotations

import hashlib
from pathlib import Path, PurePosixPath

import numpy as np

from agent.labels.format import Labels, LabelSegment, LabelsError, check_segments, label_name, read_labels
from agent.safe_yaml import short

#: the labeller named in labels exported from a recording's ground truth
TRUTH_LABELLER = "ground truth"
#: the worker named when a recording's metadata has no ``worker_id``
UNKNOWN_WORKER = "unknown"


def recording_span(rec) -> tuple[float, float]:
    """The recording's clock from its first frame to the end of its last frame's period (s)."""
    t = np.asarray(rec.frame_times, dtype=float)
    if t.size == 0:
        raise LabelsError(f"{rec.path.name}: the recording has no frames to label")
    fps = float(rec.fps) if rec.fps else 0.0
    period = 1.0 / fps if fps > 0 else 0.0
    return float(t[0]), float(t[-1]) + period


def sha256_of(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def worker_of(rec) -> str:
    w = rec.meta.get("worker_id") if isinstance(rec.meta, dict) else None
    return str(w) if isinstance(w, str | int) and str(w).strip() else UNKNOWN_WORKER


def labels_from_truth(recording, labeller: str = TRUTH_LABELLER) -> Labels:
    """The ground-truth segments of a recording (a path or an open ``RecordingReader``) as labels.

    Times are kept exactly, so :func:`segments_for` on the written file gives the truth's
    array bit for bit.
    """
    rec, close = _open(recording)
    try:
        seg = rec.segments
        if seg is None:
            raise LabelsError(f"{rec.path.name}: the recording has no ground-truth segments")
        worker = worker_of(rec)
        items = [
            LabelSegment(float(a), float(b), label_name(int(g)), worker, labeller)
            for g, a, b in zip(seg["label"], seg["t_start"], seg["t_end"])
        ]
        segs = check_segments(items, rec.path.name, recording_span(rec), what="truth segments")
        return Labels(segs, rec.path.name, sha256_of(rec.path))
    finally:
        if close:
            rec.close()


def segments_array(labels: Labels) -> np.ndarray:
    """``(n, 3)`` float64: label, t_start, t_end, in time order (the training layout)."""
    if not labels.segments:
        return np.zeros((0, 3))
    return np.array([[float(s.label), s.start, s.end] for s in labels.segments], dtype=float)


def truth_array(rec) -> np.ndarray:
    """The recording's ground-truth segments in the training layout (zero rows when none)."""
    seg = rec.segments
    if seg is None:
        return np.zeros((0, 3))
    return np.stack([seg["label"].astype(float), seg["t_start"], seg["t_end"]], axis=1)


def load_labels_for(rec, labels_path: str | Path) -> Labels:
    """A labels file checked against the open recording ``rec`` (its span and checksum)."""
    labels = read_labels(labels_path, recording_span(rec))
    if labels.recording_sha256 is not None and labels.recording_sha256 != sha256_of(rec.path):
        raise LabelsError(
            f"{' '.join(str(labels_path).split())}: recording_sha256: the labels were made for another "
            f"recording than {rec.path.name} (its checksum differs)"
        )
    return labels


def segments_for(recording_path: str | Path, labels_path: str | Path | None = None) -> np.ndarray:
    """The segments training reads: the labels file's when given, else the recording's truth.

    Raises :class:`LabelsError` when ``labels_path`` is None and the recording has no truth.
    """
    rec, close = _open(recording_path)
    try:
        if labels_path is None:
            if rec.segments is None:
                raise LabelsError(
                    f"{rec.path.name}: no ground-truth segments and no labels file "
                    f"(make one with gesture-agent label {rec.path.name})"
                )
            return truth_array(rec)
        return segments_array(load_labels_for(rec, labels_path))
    finally:
        if close:
            rec.close()


def dataset_labels_path(data_dir: str | Path, entry: dict) -> Path | None:
    """The labels file a ``dataset.yaml`` recording entry names (key ``labels``), or None.

    The path is relative to the dataset directory and must stay inside it.
    """
    where = f"{Path(data_dir).name}/dataset.yaml"
    if not isinstance(entry, dict):
        raise LabelsError(f"{where}: recordings: an entry must be a mapping, got {short(entry)}")
    name = entry.get("file", "?")
    if "labels" not in entry or entry["labels"] is None:
        return None
    rel = entry["labels"]
    if not isinstance(rel, str) or not rel.strip():
        raise LabelsError(f"{where}: {short(name)}: labels must be a file name, got {short(rel)}")
    p = PurePosixPath(rel)
    if p.is_absolute() or ".." in p.parts:
        raise LabelsError(f"{where}: {short(name)}: labels {short(rel)} must be a path inside the dataset")
    return Path(data_dir) / p


def dataset_segments(data_dir: str | Path, entry: dict) -> np.ndarray:
    """The training segments of one ``dataset.yaml`` recording entry: labels when named, else truth."""
    file = entry.get("file") if isinstance(entry, dict) else None
    if not isinstance(file, str):
        raise LabelsError(f"{Path(data_dir).name}/dataset.yaml: a recording entry has no file name")
    return segments_for(Path(data_dir) / file, dataset_labels_path(data_dir, entry))


def _open(recording):
    from agent.recording import RecordingReader

    if isinstance(recording, str | Path):
        return RecordingReader(recording, warn=False), True
    return recording, False


__all__ = [
    "TRUTH_LABELLER",
    "Labels",
    "dataset_labels_path",
    "dataset_segments",
    "labels_from_truth",
    "load_labels_for",
    "recording_span",
    "segments_array",
    "segments_for",
    "truth_array",
]
