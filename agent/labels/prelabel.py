"""Pre-labels: the agent run over a recording, its gestures as labels, its other sources as tiers.

The agent runs without a board (``CellAgent(board=None)``): nothing can open a claw while a
recording is being labelled. Besides the gestures it keeps what a person checks them against:
the gun IMU's motion (runs of ``moving`` and ``unknown``) and the assembly's anomalies.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from agent import __version__
from agent.labels.format import LABEL_NAMES, Labels, LabelSegment, check_segments, label_name
from agent.labels.recordings import recording_span, sha256_of, worker_of
from agent.stop import check_stop

#: an anomaly is a point event; on a tier it is an interval this long (ELAN needs end > start)
ANOMALY_MARK_S = 0.2


@dataclass(frozen=True)
class Interval:
    start: float
    end: float
    value: str


@dataclass
class PreLabels:
    """What one run of the agent over a recording gives a person to correct."""

    labels: Labels
    gun: list[Interval] = field(default_factory=list)
    anomalies: list[Interval] = field(default_factory=list)
    span: tuple[float, float] = (0.0, 0.0)
    n_frames: int = 0
    worker: str = ""
    labeller: str = ""


def runs(t: np.ndarray, values: np.ndarray, names: dict[int, str], end: float) -> list[Interval]:
    """Maximal runs of equal ``values`` at frame times ``t`` named by ``names`` (others dropped);
    a run lasts until the next frame's time (the last one until ``end``)."""
    out: list[Interval] = []
    n = len(t)
    k = 0
    while k < n:
        j = k
        while j + 1 < n and values[j + 1] == values[k]:
            j += 1
        name = names.get(int(values[k]))
        stop = float(t[j + 1]) if j + 1 < n else end
        if name is not None and stop > t[k]:
            out.append(Interval(float(t[k]), stop, name))
        k = j + 1
    return out


def gestures_to_labels(gestures: list[dict], span, worker: str, labeller: str) -> tuple[LabelSegment, ...]:
    """The agent's accepted gestures as label segments, clipped to ``span``; where two overlap
    (the spotter's segments touch within rounding) the later one starts at the earlier's end."""
    lo, hi = span
    segs: list[LabelSegment] = []
    for g in sorted(gestures, key=lambda d: (d["t_start"], d["t_end"])):
        label = int(g["label"])
        if not 1 <= label <= len(LABEL_NAMES):
            continue
        a, b = max(lo, float(g["t_start"])), min(hi, float(g["t_end"]))
        if segs and a < segs[-1].end:
            a = segs[-1].end
        if b <= a:
            continue
        segs.append(LabelSegment(a, b, label_name(label), worker, labeller))
    return check_segments(segs, "pre-labels", span)


def prelabel(rec, cfg, model, on_frame: Callable | None = None, spotter: str | None = None) -> PreLabels:
    """Run the agent over the open recording ``rec``; ``on_frame(item, report)`` sees every frame
    (the video writer draws from it)."""
    from agent.online import DEFAULT_SPOTTER
    from agent.online.runtime import CellAgent

    cfg = cfg.with_camera(rec.camera_config)
    agent = CellAgent(cfg, model, None, spotter=spotter or DEFAULT_SPOTTER)
    span = recording_span(rec)
    anomalies: list[Interval] = []
    times: list[float] = []
    last_t = span[0]

    def take(report) -> None:
        for ev in report.events:
            if ev.get("kind") in ("anomaly", "cycle_timeout"):
                t0 = min(max(float(ev["t"]), span[0]), span[1] - ANOMALY_MARK_S)
                what = ev.get("code") or ev["kind"]
                gesture = ev.get("gesture")
                anomalies.append(
                    Interval(t0, t0 + ANOMALY_MARK_S, f"{what} ({gesture})" if gesture else what)
                )

    for item in rec:
        check_stop()
        report = agent.process(item)
        if not report.dropped:
            times.append(float(item.frame.t))
            last_t = float(item.frame.t)
        take(report)
        if on_frame is not None:
            on_frame(item, report)
    take(agent.finish(last_t))
    t = np.array(times)
    states = agent.motion.states_at(t) if len(t) else np.zeros(0, np.int8)
    gun = runs(t, states, {1: "moving", -1: "unknown"}, span[1])
    worker = worker_of(rec)
    model_name = getattr(model, "path", None)
    labeller = f"gesture-agent {__version__} pre-labels" + (f" ({model_name.name})" if model_name else "")
    segs = gestures_to_labels(agent.gestures, span, worker, labeller)
    labels = Labels(segs, rec.path.name, sha256_of(rec.path))
    return PreLabels(labels, gun, anomalies, span, len(times), worker, labeller)


#: a boundary within this of the truth needs no correction (the online scorer's match tolerance)
BOUNDARY_TOLERANCE_S = 0.3


@dataclass(frozen=True)
class Corrections:
    """What a person changes to turn pre-labels into the truth, counted edit by edit."""

    boundaries: int  # a matched segment's start or end moved (off by more than the tolerance)
    labels: int  # a matched segment's gesture changed
    missing: int  # a true gesture with no pre-label: drawn from scratch (2 boundaries + 1 label)
    extra: int  # a pre-label with no true gesture: deleted (1 edit)
    n_true: int

    @property
    def total(self) -> int:
        return self.boundaries + self.labels + 3 * self.missing + self.extra

    @property
    def from_scratch(self) -> int:
        """Every true segment drawn by hand: its two boundaries and its label."""
        return 3 * self.n_true


def count_corrections(pre: np.ndarray, truth: np.ndarray, tol: float = BOUNDARY_TOLERANCE_S) -> Corrections:
    """Match pre-labels to true segments one-to-one by overlap (largest overlap first), then
    count the edits. Both arrays are ``(n, 3)``: label, t_start, t_end."""
    pre = np.asarray(pre, dtype=float).reshape(-1, 3)
    truth = np.asarray(truth, dtype=float).reshape(-1, 3)
    pairs = []
    for i, (_, a, b) in enumerate(pre):
        for j, (_, c, d) in enumerate(truth):
            ov = min(b, d) - max(a, c)
            if ov > 0:
                pairs.append((-ov, i, j))
    pairs.sort()
    used_p: set[int] = set()
    used_t: set[int] = set()
    boundaries = labels = 0
    for _, i, j in pairs:
        if i in used_p or j in used_t:
            continue
        used_p.add(i)
        used_t.add(j)
        boundaries += int(abs(pre[i, 1] - truth[j, 1]) > tol) + int(abs(pre[i, 2] - truth[j, 2]) > tol)
        labels += int(pre[i, 0] != truth[j, 0])
    return Corrections(boundaries, labels, len(truth) - len(used_t), len(pre) - len(used_p), len(truth))
