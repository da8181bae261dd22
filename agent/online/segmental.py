"""Segmental spotting: the stream decoded as a chain of whole segments (hidden semi-Markov model).

Why: at the cell, gestures follow each other with gaps of 0.2-0.5 s and last a very regular
time (a take about 1.9 s, a screwing about 3.8 s). A frame-level network of HMMs has geometric
durations: it cuts a gesture in two, or merges two, whenever a few frames look alike. Here
every hypothesis is a whole segment with its class's duration distribution, scored by that
class's HMM from the segment's first frame, so a boundary is placed where both neighbouring
segments explain their frames best (agent.online.segmental_kernels).

Online decoding: the best segmentation is back-tracked every frame; a segment is committed
(and a gesture event emitted) once it ended ``commit_lag_frames`` ago, and the decoder then
restarts from that boundary. The filtered belief of the current frame (no lag) feeds the
interlock's early G1/G2 decision. The assembly state machine's log-prior weights each segment
class as it ends; unexpected gestures keep a floor weight, so they are still decoded.

The screwgun's motion, as the IMU detector decides it (up to a second and a half late), is a
second observation of every screwing segment (:class:`GunModel`): decisions that arrive late
re-decode the uncommitted frames, and a segment is committed only once the gun's states through
its end are decided, or :attr:`SegmentalSpotter.gun_wait` frames later (a dead IMU).

The hands' speed is a third observation, of every segment (:class:`MotionModel`): a pause is
still, a gesture moves, each in its own way in its lead, middle and tail. It tells where a
join begins, with the hands moving a few centimetres from where the take left them, which the
symbols (one frame each, quantised) do not.

The worker's pace (how much faster or slower than the training average), learned online from
the committed takes and screwings, shifts and narrows every gesture's duration distribution
(:data:`PACE_FROM`, :meth:`SegmentModel.paced`).

Training-side helper :func:`fit_segment_model` turns the training sessions' segment spans into
the manifest's ``extras.spotting.segmental`` entry.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from agent.fusion.late import G4
from agent.online.segmental_kernels import advance_segments, decode_frame
from agent.online.spotting import GestureEvent, SpotterStep, _belief6
from agent.records import NO_GESTURE

#: the filler class of the pauses after a take (the hand holds the part near the work point,
#: much like a join begins), a pseudo-label beside the null class 0
NULL_HOLD = -1
#: gestures after which the pause is a hold
HOLD_AFTER = (1, 2)
#: transition weight into the hold from any class but a take or the hold itself (next to none:
#: the hold is the pause right after a take; floored like null, it was entered after joins and
#: took the pause before a screwing and its first 0.4-0.7 s. Decoder alone, 7 folds: event F1
#: 0.870 -> 0.883; 0 instead: 0.877)
HOLD_ENTRY_FLOOR = 1e-6
#: the last state of a gesture HMM emits at least this many frames on average (see last_state_stay)
LAST_STATE_MIN_DWELL = 1.5
#: pieces of a long idle gap, in seconds (a long idle is a chain of null segments)
NULL_PIECE_MAX_S = 3.0
#: transition weight floor into and out of the null class (an order never seen stays possible:
#: the null class forgets which gesture came before, the assembly prior knows)
TRANSITION_FLOOR = 0.02
#: ... and straight from one gesture into the next with no null frame between (never at the cell:
#: a worker's hand always pauses or turns between two gestures)
DIRECT_TRANSITION_FLOOR = 1e-4
#: a duration pmf is a discretised log-normal with the training std times this (1.5 was tried
#: for unseen workers' own pace: it lets gestures swallow the gaps around them, F1 -0.05)
DURATION_STD_WIDEN = 1.0
#: ... with at least this std in log-duration (a class seen with nearly one duration; also the
#: floor of the within-worker spread the paced durations narrow to: the decoded durations the
#: pace comes from carry boundary errors)
DURATION_MIN_LOG_STD = 0.08
#: the worker's pace: a worker is faster or slower than the training average in every gesture
#: alike (about +-15 %), while one worker's takes and screwings last nearly the same each time.
#: Online, the log-ratio of each committed gesture of these classes to its training mean ...
PACE_FROM = (1, 2, 4)
#: ... over the last this many of them, median, shrunk towards 0 as if this many more events had
#: ratio 0 (the prior: an average worker) ...
PACE_WINDOW = 8
PACE_PRIOR_EVENTS = 1.0
#: ... within this factor of the training mean either way (the decoder's rings are sized for it)
PACE_STRETCH_MAX = 1.3
#: ... shifts every gesture's log-duration mean, and its spread narrows to the within-worker one
#: learned at training (``within_log_std``; the pooled spread keeps the between-worker part).
#: Decoder alone, 7 folds: event F1 0.883 -> 0.892; shifting the means only 0.886; narrowing
#: every spread by 0.3 instead collapsed (0.80)
#: the hands' speed: each hand's horizontal displacement over this many frames (a third of a
#: second at 15 frames/s: one frame's perception noise is 1-2 cm) ...
MOTION_WINDOW_FRAMES = 5
#: ... in these bins (m/s): resting, slow (a fidget, a join's pushes), moving, reaching ...
MOTION_EDGES_M_S = (0.03, 0.08, 0.2)
#: ... a state per pair of bins (left, right: which hand moves tells a fidget or a take from a
#: join's start) or, False, the faster hand's bin ...
MOTION_PER_HAND = True
#: ... dated to the window's middle (a trailing window dates a move's onset late by half its
#: length; the spotter re-decodes the frames since) ...
MOTION_DELAY_FRAMES = 2
#: ... scored in a lead, a middle and a tail of these fractions of every segment
MOTION_ZONE_FRAC = (0.2, 0.2)
#: ... with the log-ratios scaled by this (the symbols carry part of the same motion)
MOTION_WEIGHT = 1.0
#: ... and every state's probability in a zone at least this (a glitch costs, never forbids)
MOTION_RATE_MIN = 0.01
#: a zone's probability of a gun state is kept within this of 0 and 1 (a detector's dropout or
#: a false alarm inside a screwing costs a few nats, it does not forbid the segment)
GUN_RATE_CLIP = 0.02
#: ... and the other classes' rate of "moving" (the detector's false alarms) at least this
GUN_FALSE_MOVING_MIN = 1e-3


@dataclass(frozen=True)
class GunModel:
    """The screwgun's decided states through a screwing, against any other class.

    A screwing fetches the gun (the first ``lead_frac`` of its length), runs it, and puts it
    down (the last ``tail_frac``); ``log_ratio`` (3, 2): log P(state | that zone of a
    screwing) - log P(state | any other class), rows lead, middle, tail, columns moving, still.
    Learned from the detector run over the training sessions (:func:`fit_gun_model`).
    """

    lead_frac: float
    tail_frac: float
    log_ratio: tuple

    def to_manifest(self) -> dict:
        return {"lead_frac": float(self.lead_frac), "tail_frac": float(self.tail_frac),
                "log_ratio": [[float(x) for x in row] for row in self.log_ratio]}

    @classmethod
    def from_manifest(cls, d) -> "GunModel":
        where = "spotting.segmental.gun"
        if not isinstance(d, dict) or any(k not in d for k in ("lead_frac", "tail_frac", "log_ratio")):
            raise ValueError(f"{where}: needs lead_frac, tail_frac and log_ratio")
        try:
            lead, tail = float(d["lead_frac"]), float(d["tail_frac"])
            lr = np.asarray(d["log_ratio"], float)
        except (TypeError, ValueError):
            raise ValueError(f"{where}: lead_frac, tail_frac must be numbers and log_ratio a 3 x 2 table of numbers") from None
        if not (0.0 <= lead < 0.5 and 0.0 <= tail < 0.5):
            raise ValueError(f"{where}: lead_frac and tail_frac must be within [0, 0.5), got {lead!r}, {tail!r}")
        if lr.shape != (3, 2) or not np.all(np.isfinite(lr)):
            raise ValueError(f"{where}.log_ratio: must be 3 x 2 finite numbers (lead, middle, tail x moving, still)")
        return cls(lead, tail, tuple(tuple(float(x) for x in row) for row in lr))


def _zones(d: int, lead_frac: float, tail_frac: float) -> tuple[int, int]:
    """Frames of the lead and the tail of a segment ``d`` frames long (the kernel's rounding)."""
    a = min(int(lead_frac * d + 0.5), d)
    return a, min(int(tail_frac * d + 0.5), d - a)


def fit_gun_model(sessions) -> GunModel:
    """Learn :class:`GunModel` from ``(segments (n, 3), frame times (T,), gun states (T,))`` per
    training session (states: -1 unknown, 0 still, 1 moving, as the detector decided them)."""
    leads, tails = [], []
    spans = []
    other = np.zeros(2)  # the other classes' frames: (moving, still)
    for segs, t, st in sessions:
        t, st = np.asarray(t, float), np.asarray(st)
        screw = np.zeros(t.size, bool)
        for label, a, b in np.asarray(segs, float):
            if int(label) != G4:
                continue
            inside = (t >= a) & (t <= b)
            screw |= inside
            k = np.nonzero(inside)[0]
            if k.size < 3:
                continue
            spans.append(st[k])
            mov = np.nonzero(st[k] == 1)[0]
            if mov.size:
                leads.append(mov[0] / k.size)
                tails.append((k.size - 1 - mov[-1]) / k.size)
        other += (np.count_nonzero(st[~screw] == 1), np.count_nonzero(st[~screw] == 0))
    if not leads:
        raise ValueError("no training screwing with the gun decided moving: cannot learn the gun model")
    lead, tail = float(np.median(leads)), float(np.median(tails))
    n = np.zeros((3, 2))  # zone x (moving, still)
    for st in spans:
        a, b = _zones(st.size, lead, tail)
        for z, part in enumerate((st[:a], st[a:st.size - b], st[st.size - b:])):
            n[z] += (np.count_nonzero(part == 1), np.count_nonzero(part == 0))
    q = np.clip((n[:, 0] + 1.0) / (n.sum(axis=1) + 2.0), GUN_RATE_CLIP, 1.0 - GUN_RATE_CLIP)
    eps = max((other[0] + 1.0) / (other.sum() + 2.0), GUN_FALSE_MOVING_MIN)
    lr = np.stack([np.log(q / eps), np.log((1.0 - q) / (1.0 - eps))], axis=1)
    return GunModel(lead, tail, tuple(tuple(float(x) for x in row) for row in lr))


@dataclass(frozen=True)
class MotionModel:
    """The hands' speed through every class's segments, against all frames alike.

    A frame's state is the bin (``edges_m_s``) of the faster hand's horizontal speed over the
    last ``window_frames`` frames, or with ``per_hand`` the pair of both hands' bins
    (:func:`hand_motion_states`, :attr:`n_bins` states). ``log_ratio`` (M, 3, n_bins), classes
    in the segment model's order, zones lead, middle, tail (``zone_frac`` of the length):
    log P(state | that zone of that class) - log P(state | any frame).
    """

    window_frames: int
    edges_m_s: tuple
    zone_frac: tuple
    log_ratio: tuple
    per_hand: bool = False  # a state per pair of bins (left, right) instead of the faster hand's
    #: the state pushed at frame e is the motion around frame e - delay_frames (the window's
    #: middle: a trailing window dates a move's onset late by half its length)
    delay_frames: int = 0

    @property
    def n_bins(self) -> int:
        return motion_n_bins(self.edges_m_s, self.per_hand)

    def to_manifest(self) -> dict:
        return {"window_frames": int(self.window_frames), "edges_m_s": [float(x) for x in self.edges_m_s],
                "zone_frac": [float(x) for x in self.zone_frac], "per_hand": bool(self.per_hand),
                "delay_frames": int(self.delay_frames),
                "log_ratio": [[[float(x) for x in row] for row in zone] for zone in self.log_ratio]}

    @classmethod
    def from_manifest(cls, d, n_classes: int) -> "MotionModel":
        where = "spotting.segmental.motion"
        keys = ("window_frames", "edges_m_s", "zone_frac", "log_ratio")
        if not isinstance(d, dict) or any(k not in d for k in keys):
            raise ValueError(f"{where}: needs {', '.join(keys)}")
        try:
            window = d["window_frames"]
            edges = np.asarray(d["edges_m_s"], float)
            frac = np.asarray(d["zone_frac"], float)
            lr = np.asarray(d["log_ratio"], float)
        except (TypeError, ValueError):
            raise ValueError(f"{where}: edges_m_s, zone_frac and log_ratio must be numbers") from None
        if isinstance(window, bool) or not isinstance(window, int) or not 1 <= window <= 60:
            raise ValueError(f"{where}.window_frames: must be an integer within 1..60, got {window!r}")
        if edges.ndim != 1 or edges.size < 1 or not np.all(np.isfinite(edges)) or np.any(edges <= 0) or np.any(np.diff(edges) <= 0):
            raise ValueError(f"{where}.edges_m_s: must be increasing speeds > 0")
        if frac.shape != (2,) or not np.all((frac >= 0.0) & (frac < 0.5)):
            raise ValueError(f"{where}.zone_frac: must be two fractions within [0, 0.5)")
        per_hand = d.get("per_hand", False)
        if not isinstance(per_hand, bool):
            raise ValueError(f"{where}.per_hand: must be true or false, got {per_hand!r}")
        delay = d.get("delay_frames", 0)
        if isinstance(delay, bool) or not isinstance(delay, int) or not 0 <= delay <= window:
            raise ValueError(f"{where}.delay_frames: must be an integer within 0..window_frames, got {delay!r}")
        nb = motion_n_bins(edges, per_hand)
        if lr.shape != (n_classes, 3, nb) or not np.all(np.isfinite(lr)):
            raise ValueError(f"{where}.log_ratio: must be {n_classes} x 3 x {nb} finite numbers "
                             f"(classes x lead, middle, tail x speed states)")
        return cls(int(window), tuple(float(x) for x in edges), tuple(float(x) for x in frac),
                   tuple(tuple(tuple(float(x) for x in row) for row in zone) for zone in lr), per_hand, int(delay))


def motion_n_bins(edges_m_s, per_hand: bool) -> int:
    n = len(edges_m_s) + 1
    return n * n if per_hand else n


def hand_motion_states(left_m, right_m, fps: float, window_frames: int | None = None, edges_m_s=None,
                       per_hand: bool | None = None) -> np.ndarray:
    """(T,) speed bin of the faster hand per frame (``per_hand``: left bin * n + right bin), -1
    until both hands were seen and the window is full. A hand not found keeps its last position
    (as the features do). Unset arguments take the ``MOTION_*`` defaults, as
    :func:`fit_motion_model` does."""
    window_frames = MOTION_WINDOW_FRAMES if window_frames is None else window_frames
    edges_m_s = MOTION_EDGES_M_S if edges_m_s is None else edges_m_s
    per_hand = MOTION_PER_HAND if per_hand is None else per_hand
    out = []
    hm = HandMotion(window_frames, edges_m_s, fps, per_hand)
    for l, r in zip(np.asarray(left_m, float), np.asarray(right_m, float)):
        out.append(hm.push(l, r))
    return np.array(out, np.int64)


class HandMotion:
    """Online: ``push(left (3,), right (3,)) -> speed bin or -1`` (see :func:`hand_motion_states`)."""

    def __init__(self, window_frames: int, edges_m_s, fps: float, per_hand: bool = False):
        self.per_hand = bool(per_hand)
        self.window = int(window_frames)
        self.edges = np.asarray(edges_m_s, float)
        self.fps = float(fps)
        self.reset()

    def reset(self) -> None:
        self._last = np.full((2, 2), np.nan)
        self._hist: deque = deque(maxlen=self.window + 1)

    def push(self, left_m, right_m) -> int:
        for i, p in enumerate((left_m, right_m)):
            p = np.asarray(p, float)
            if np.all(np.isfinite(p[:2])):
                self._last[i] = p[:2]
        if not np.all(np.isfinite(self._last)):
            return -1
        self._hist.append(self._last.copy())
        if len(self._hist) <= self.window:
            return -1
        d = self._hist[-1] - self._hist[0]
        speed = np.sqrt((d * d).sum(axis=1)) * (self.fps / self.window)
        if self.per_hand:
            b = np.searchsorted(self.edges, speed, side="right")
            return int(b[0] * (self.edges.size + 1) + b[1])
        return int(np.searchsorted(self.edges, float(speed.max()), side="right"))


def _frame_classes(segments, t: np.ndarray, classes) -> list:
    """Spans (class, first frame, last frame) covering a session: its segments and the gaps
    between them (the hold after a take, if ``classes`` has it, else null)."""
    t = np.asarray(t, float)
    hold = NULL_HOLD in classes
    spans, prev_end, prev_label = [], 0, NO_GESTURE
    for label, a, b in np.asarray(segments, float):
        i0, i1 = int(np.searchsorted(t, a)), int(np.searchsorted(t, b, side="right")) - 1
        if i0 > prev_end:
            spans.append((_gap_label(prev_label, hold), prev_end, i0 - 1))
        if i1 >= i0:
            spans.append((int(label), i0, i1))
        prev_end, prev_label = max(prev_end, i1 + 1), int(label)
    if prev_end < t.size:
        spans.append((_gap_label(prev_label, hold), prev_end, t.size - 1))
    return spans


def fit_motion_model(sessions, classes, window_frames: int | None = None, edges_m_s=None, zone_frac=None,
                     weight: float | None = None, per_hand: bool | None = None, delay: int | None = None) -> MotionModel:
    """Learn :class:`MotionModel` from ``(segments (n, 3), frame times (T,), states (T,))`` per
    training session (states from :func:`hand_motion_states` with ``window_frames`` and
    ``edges_m_s``, -1 undecided); ``classes``: the segment model's, in its order (gaps are null,
    or the hold after a take). Unset arguments take the ``MOTION_*`` defaults."""
    window_frames = MOTION_WINDOW_FRAMES if window_frames is None else window_frames
    edges_m_s = MOTION_EDGES_M_S if edges_m_s is None else edges_m_s
    per_hand = MOTION_PER_HAND if per_hand is None else per_hand
    zone_frac = MOTION_ZONE_FRAC if zone_frac is None else zone_frac
    weight = MOTION_WEIGHT if weight is None else weight
    delay = MOTION_DELAY_FRAMES if delay is None else delay
    classes = [int(c) for c in classes]
    nb = motion_n_bins(edges_m_s, per_hand)
    n = np.zeros((len(classes), 3, nb))
    allf = np.zeros(nb)
    for segs, t, st in sessions:
        st = np.asarray(st)
        # the state pushed at frame k is frame k - delay's
        st = np.concatenate([st[delay:], np.full(min(delay, st.size), -1, st.dtype)])
        for label, i0, i1 in _frame_classes(segs, t, classes):
            if label not in classes:
                continue
            part = st[i0:i1 + 1]
            a, b = _zones(part.size, *zone_frac)
            for z, x in enumerate((part[:a], part[a:part.size - b], part[part.size - b:])):
                n[classes.index(label), z] += np.bincount(x[x >= 0], minlength=nb)[:nb]
        allf += np.bincount(st[st >= 0], minlength=nb)[:nb]
    if allf.sum() == 0:
        raise ValueError("no training frame with both hands seen: cannot learn the hand-motion model")
    q = np.maximum((n + 1.0) / (n.sum(axis=2, keepdims=True) + nb), MOTION_RATE_MIN)
    q /= q.sum(axis=2, keepdims=True)
    ref = (allf + 1.0) / (allf.sum() + nb)
    lr = weight * np.log(q / ref)
    return MotionModel(int(window_frames), tuple(float(x) for x in edges_m_s), tuple(float(x) for x in zone_frac),
                       tuple(tuple(tuple(float(x) for x in row) for row in zone) for zone in lr), bool(per_hand),
                       int(delay))


@dataclass(frozen=True)
class SegmentModel:
    """Durations (frames) and between-segment transitions of each class, in ``classes`` order."""

    classes: tuple  # labels, 0 = null
    log_mean: tuple  # mean of log(duration in frames)
    log_std: tuple
    min_frames: tuple  # support of the duration pmf
    max_frames: tuple
    transitions: tuple  # (M, M) rows: from class, columns: to class; rows sum to 1
    #: per class, the self-loop of its left-right HMM's last state in the stream (0: keep the
    #: HMM's own), see :func:`last_state_stay`
    last_state_stay: tuple = ()
    #: per class, the spread of log(duration) within one worker (0: not paced, the fillers), see
    #: :data:`PACE_FROM`
    within_log_std: tuple = ()

    def to_manifest(self) -> dict:
        d = {"classes": [int(c) for c in self.classes], "log_mean": [float(x) for x in self.log_mean],
             "log_std": [float(x) for x in self.log_std], "min_frames": [int(x) for x in self.min_frames],
             "max_frames": [int(x) for x in self.max_frames],
             "transitions": [[float(x) for x in row] for row in self.transitions]}
        if self.last_state_stay:
            d["last_state_stay"] = [float(x) for x in self.last_state_stay]
        if self.within_log_std:
            d["within_log_std"] = [float(x) for x in self.within_log_std]
        return d

    @classmethod
    def from_manifest(cls, d: dict) -> "SegmentModel":
        keys = ("classes", "log_mean", "log_std", "min_frames", "max_frames", "transitions")
        missing = [k for k in keys if k not in d]
        if missing:
            raise ValueError(f"spotting.segmental: missing {', '.join(missing)}")
        m = len(d["classes"])
        for k in keys[1:5]:
            if len(d[k]) != m:
                raise ValueError(f"spotting.segmental.{k}: must have {m} values (one per class), got {len(d[k])}")
        tr = np.asarray(d["transitions"], float)
        if tr.shape != (m, m) or not np.all(np.isfinite(tr)) or np.any(tr < 0) or not np.allclose(tr.sum(axis=1), 1.0, atol=1e-6):
            raise ValueError(f"spotting.segmental.transitions: must be a ({m}, {m}) matrix of probabilities with rows summing to 1")
        lo, hi = np.asarray(d["min_frames"]), np.asarray(d["max_frames"])
        if np.any(lo < 1) or np.any(hi < lo):
            raise ValueError("spotting.segmental: need 1 <= min_frames <= max_frames for every class")
        if np.any(np.asarray(d["log_std"], float) <= 0):
            raise ValueError("spotting.segmental.log_std: must be > 0 for every class")
        stay = ()
        if "last_state_stay" in d:
            st = np.asarray(d["last_state_stay"], float)
            if st.shape != (m,) or not np.all(np.isfinite(st)) or np.any(st < 0) or np.any(st >= 1):
                raise ValueError(f"spotting.segmental.last_state_stay: must be {m} values within [0, 1)")
            stay = tuple(float(x) for x in st)
        within = ()
        if "within_log_std" in d:
            wl = np.asarray(d["within_log_std"], float)
            if wl.shape != (m,) or not np.all(np.isfinite(wl)) or np.any(wl < 0):
                raise ValueError(f"spotting.segmental.within_log_std: must be {m} finite values >= 0")
            within = tuple(float(x) for x in wl)
        return cls(tuple(int(c) for c in d["classes"]), tuple(float(x) for x in d["log_mean"]),
                   tuple(float(x) for x in d["log_std"]), tuple(int(x) for x in lo), tuple(int(x) for x in hi),
                   tuple(tuple(float(x) for x in row) for row in tr), stay, within)

    def paced(self, pace: float, n_events: int) -> "SegmentModel":
        """The durations of a worker ``pace`` (log-ratio) faster or slower than the training mean:
        every paced class's (``within_log_std`` > 0) mean shifted by it, its support stretched
        with it, and, once ``n_events`` > 0, its spread narrowed to the within-worker one."""
        if not self.within_log_std:
            return self
        f = math.exp(pace)
        lm, sd, lo, hi = list(self.log_mean), list(self.log_std), list(self.min_frames), list(self.max_frames)
        for i, w in enumerate(self.within_log_std):
            if w > 0:
                lm[i] += pace
                if n_events > 0:
                    sd[i] = min(sd[i], max(w, DURATION_MIN_LOG_STD))
                lo[i] = max(1, int(math.floor(lo[i] * min(f, 1.0))))
                hi[i] = int(math.ceil(hi[i] * max(f, 1.0)))
        return dataclasses.replace(self, log_mean=tuple(lm), log_std=tuple(sd), min_frames=tuple(lo), max_frames=tuple(hi))

    def duration_tables(self, max_frames: int) -> tuple[np.ndarray, np.ndarray]:
        """log pmf and log survival (M, max_frames + 1) over d = 0..max_frames."""
        m = len(self.classes)
        d = np.arange(max_frames + 1, dtype=float)
        pmf = np.zeros((m, max_frames + 1))
        for i in range(m):
            mu, sd = self.log_mean[i], self.log_std[i]
            ok = (d >= self.min_frames[i]) & (d <= min(self.max_frames[i], max_frames))
            z = (np.log(np.maximum(d, 1.0)) - mu) / sd
            w = np.where(ok, np.exp(-0.5 * z * z) / np.maximum(d, 1.0), 0.0)
            pmf[i] = w / w.sum()
        surv = np.cumsum(pmf[:, ::-1], axis=1)[:, ::-1]  # P(D >= d)
        with np.errstate(divide="ignore"):
            return np.log(pmf), np.log(np.clip(surv, 0.0, 1.0))


def null_hmm_to_manifest(hmm) -> dict:
    return {"startprob": [float(x) for x in hmm.startprob],
            "transmat": [[float(x) for x in row] for row in hmm.transmat],
            "emissionprob": [[float(x) for x in row] for row in hmm.emissionprob]}


def null_hmm_from_manifest(d, n_symbols: int, key: str = "null_hmm"):
    """A filler model of the spotter from ``spotting.segmental.<key>`` (validated)."""
    from agent.recognition.hmm import DiscreteHMM

    where = f"spotting.segmental.{key}"
    if not isinstance(d, dict) or any(k not in d for k in ("startprob", "transmat", "emissionprob")):
        raise ValueError(f"{where}: needs startprob, transmat and emissionprob")
    try:
        hmm = DiscreteHMM(np.asarray(d["startprob"], float), np.asarray(d["transmat"], float),
                          np.asarray(d["emissionprob"], float))
    except (ValueError, TypeError) as exc:
        raise ValueError(f"{where}: {exc}") from None
    if hmm.n_symbols != n_symbols:
        raise ValueError(f"{where}: has {hmm.n_symbols} symbols, the model's codebook {n_symbols}")
    return hmm


def last_state_stay(bank, classes, sequences_by_class, topology: str) -> tuple:
    """Self-loop of each gesture HMM's last state for the stream, from training gestures.

    A left-right HMM fitted on isolated gestures has nothing after its last state, so that state
    keeps itself with probability 1: in the stream the rest pose after a gesture is then free to
    extend it. Here the last state keeps itself with 1 - 1/d, d = the expected number of frames
    it emits per training gesture (posterior counts), so staying longer than the gesture did costs.
    The null class and ergodic models keep their own (0).
    """
    from agent.recognition.hmm import pack_sequences
    from agent.recognition.hmm_kernels import accumulate_statistics

    out = []
    for i, c in enumerate(classes):
        seqs = sequences_by_class.get(int(c), [])
        if int(c) == NO_GESTURE or topology != "left-right" or not seqs:
            out.append(0.0)
            continue
        h = bank.hmms[i]
        symbols, offsets = pack_sequences(seqs, h.n_symbols)
        k = h.n_states
        start, trans, obs = np.zeros(k), np.zeros((k, k)), np.zeros((k, h.n_symbols))
        accumulate_statistics(h.startprob, h.transmat, h.emissionprob, symbols, offsets, start, trans, obs)
        dwell = max(float(obs[k - 1].sum()) / len(seqs), LAST_STATE_MIN_DWELL)
        out.append(1.0 - 1.0 / dwell)
    return tuple(out)


def _gap_label(prev_label: int, hold: bool) -> int:
    """The filler class of a gap after a gesture of ``prev_label``: the hold after a take (if
    the spotter has one), else null."""
    return NULL_HOLD if hold and prev_label in HOLD_AFTER else NO_GESTURE


def _class_pieces(segments: np.ndarray, t_end: float, fps: float, hold: bool = False):
    """(label, n_frames) of one session's segments with the null gaps between them; with
    ``hold`` the gaps after a take are :data:`NULL_HOLD`."""
    out = []
    prev_end, prev_label = 0.0, NO_GESTURE
    piece = NULL_PIECE_MAX_S * fps

    def gap_pieces(gap):
        n = int(math.ceil(gap / piece))
        return [(_gap_label(prev_label, hold), gap / n)] * n

    for label, a, b in segments:
        gap = (a - prev_end) * fps
        if gap >= 1.0:
            out += gap_pieces(gap)
        out.append((int(label), (b - a) * fps))
        prev_end, prev_label = b, int(label)
    gap = (t_end - prev_end) * fps
    if gap >= 1.0:
        out += gap_pieces(gap)
    return out


def is_hold_gap(segments, t: float) -> bool:
    """Does time ``t`` (s) fall in a pause after a take? (training: which filler a piece trains)"""
    segments = np.asarray(segments, float)
    before = segments[segments[:, 2] <= t + 1e-9]
    return bool(before.size) and int(before[np.argmax(before[:, 2]), 0]) in HOLD_AFTER


def fit_segment_model(sessions_segments, classes, fps: float) -> SegmentModel:
    """Learn durations and transitions from training sessions.

    sessions_segments : list of (segments (n, 3) label/t_start/t_end, session end time)
    classes : the classifier's labels (0 = null first or anywhere), and :data:`NULL_HOLD` for a
        filler of its own for the pauses after a take
    """
    classes = [int(c) for c in classes]
    index = {c: i for i, c in enumerate(classes)}
    m = len(classes)
    lengths = {c: [] for c in classes}
    within = {c: [] for c in classes}  # log-durations less their session's mean
    counts = np.zeros((m, m))
    for segs, t_end in sessions_segments:
        pieces = _class_pieces(np.asarray(segs, float), float(t_end), fps, hold=NULL_HOLD in index)
        for lab, n in pieces:
            if lab in lengths:
                lengths[lab].append(n)
        for c in classes:
            x = np.log(np.maximum([n for lab, n in pieces if lab == c], 1.0))
            if c > 0 and x.size > 1:
                within[c] += list(x - x.mean())
        for (a, _), (b, _) in zip(pieces, pieces[1:]):
            if a in index and b in index:
                counts[index[a], index[b]] += 1
    log_mean, log_std, lo, hi = [], [], [], []
    for c in classes:
        x = np.log(np.maximum(np.asarray(lengths[c], float), 1.0))
        if x.size == 0:
            raise ValueError(f"no training segment of class {c}: cannot learn its duration")
        sd = max(float(x.std()) * DURATION_STD_WIDEN, DURATION_MIN_LOG_STD)
        log_mean.append(float(x.mean()))
        log_std.append(sd)
        lo.append(max(1, int(math.floor(math.exp(x.min() - 2 * sd)))))
        hi.append(int(math.ceil(math.exp(x.max() + 2 * sd))))
    tr = counts / np.maximum(counts.sum(axis=1, keepdims=True), 1.0)
    floor = np.full((m, m), DIRECT_TRANSITION_FLOOR)
    for c in (NO_GESTURE, NULL_HOLD):
        if c in index:
            floor[index[c], :] = floor[:, index[c]] = TRANSITION_FLOOR
    if NULL_HOLD in index:
        # the hold follows a take, or itself (a long pause in pieces), nothing else
        into = [i for i, c in enumerate(classes) if c not in HOLD_AFTER + (NULL_HOLD,)]
        h = index[NULL_HOLD]
        floor[into, h] = HOLD_ENTRY_FLOOR
        tr[into, h] = np.minimum(tr[into, h], HOLD_ENTRY_FLOOR)
    tr = np.maximum(tr, floor)
    tr /= tr.sum(axis=1, keepdims=True)
    # gestures are paced (a filler is not: a pause is as long as the worker idles)
    within_sd = tuple(float(np.std(within[c])) if within[c] else 0.0 for c in classes)
    return SegmentModel(tuple(classes), tuple(log_mean), tuple(log_std), tuple(lo), tuple(hi),
                        tuple(tuple(float(x) for x in row) for row in tr), within_log_std=within_sd)


class SegmentalSpotter:
    """Online semi-Markov decoding of the gesture and null HMMs (see module doc).

    Parameters
    ----------
    bank : agent.recognition.hmm.HMMBank, one model per class in ``classes``
    classes : (n_models,) labels, must include 0 (the null model)
    segment_model : durations and transitions (:class:`SegmentModel`, same classes order)
    thresholds : dict label -> per-frame log-likelihood floor of a committed gesture (null rejection)
    fps : frame rate the durations are in
    commit_lag_frames : a segment is final once it ended this many frames ago
    start_shift_s, end_shift_s : added to every event's start and end: the decoder's median bias
        on the training sessions (a gesture's first and last frames, slow as a movement starts
        and settles, look like the rest pose around it), see :func:`boundary_bias`
    hold_hmm : agent.recognition.hmm.DiscreteHMM, a filler of its own for the pauses after a take
        (segment model class :data:`NULL_HOLD`), or None
    null_hmm : agent.recognition.hmm.DiscreteHMM, the filler model of the stream in place of the
        bank's null model (an ergodic one: a rest pose has no order; the bank's has the
        gestures' left-right topology), at most ``bank.n_states`` states
    gun : :class:`GunModel`, the screwgun's states as an observation of screwings, or None
    motion : :class:`MotionModel`, the hands' speed as an observation of every segment, or None
    gun_wait_frames : a segment waits at most this many frames beyond ``commit_lag_frames`` for
        the gun's states through its end to be decided (the detector's lag and how often the
        agent feeds it); 0 without a gun model
    end_in_last_state : segments of left-right models must end in their last state. Off by
        default: the HMMs are trained on isolated gestures, so their last state absorbs (self-
        loop 1) and forcing it makes the rest pose after a gesture part of it (event F1 0.50 vs
        0.78 on one fold with perfect hands)
    """

    def __init__(self, bank, classes, segment_model: SegmentModel, thresholds, fps: float,
                 commit_lag_frames: int = 15, start_shift_s: float = 0.0, end_shift_s: float = 0.0,
                 end_in_last_state: bool = False, topology: str = "left-right", null_hmm=None, hold_hmm=None,
                 gun: GunModel | None = None, gun_wait_frames: int = 0, motion: MotionModel | None = None):
        self.bank_classes = np.asarray(classes).astype(int)
        # the decoder's classes: the bank's, and the hold filler's pseudo-label after them
        self.classes = self.bank_classes if hold_hmm is None else np.append(self.bank_classes, NULL_HOLD)
        if NO_GESTURE not in self.classes:
            raise ValueError("classes must include 0: segmental spotting needs a null model")
        if tuple(int(c) for c in segment_model.classes) != tuple(self.classes.tolist()):
            raise ValueError(f"segment model classes {segment_model.classes} differ from the bank's {tuple(self.classes)}")
        if int(commit_lag_frames) < 1:
            raise ValueError(f"commit_lag_frames: must be >= 1, got {commit_lag_frames!r}")
        self.bank = bank
        self.fps = float(fps)
        self.thresholds = thresholds
        self.lag = int(commit_lag_frames)
        if int(gun_wait_frames) < 0:
            raise ValueError(f"gun_wait_frames: must be >= 0, got {gun_wait_frames!r}")
        self.gun_wait = int(gun_wait_frames) if gun is not None else 0
        self.start_shift_s, self.end_shift_s = float(start_shift_s), float(end_shift_s)
        if not (math.isfinite(self.start_shift_s) and math.isfinite(self.end_shift_s)
                and abs(self.start_shift_s) < 1.0 and abs(self.end_shift_s) < 1.0):
            raise ValueError(f"start_shift_s, end_shift_s: must be finite and within 1 s, got {start_shift_s!r}, {end_shift_s!r}")
        m = len(self.classes)
        self.segment_model = segment_model
        # the ring holds the longest segment of the slowest pace the support allows
        self.max_frames = d = int(max(segment_model.paced(math.log(PACE_STRETCH_MAX), 0).max_frames))
        # filled by reset() (the durations of an average worker), then paced as the worker goes
        self.log_pmf, self.log_surv = np.empty((m, d + 1)), np.empty((m, d + 1))
        self.pace_from = {int(c) for c, w in zip(segment_model.classes, segment_model.within_log_std)
                          if w > 0 and int(c) in PACE_FROM}
        with np.errstate(divide="ignore"):
            self.log_trans = np.log(np.asarray(segment_model.transitions, float))
        self.log_start = np.full(m, -math.log(m))
        # the kernels' models: the bank's, with the stream's last-state self-loops and fillers
        n_states = bank.n_states

        def padded(hmm, name):
            k = hmm.n_states
            if k > n_states or hmm.n_symbols != bank.n_symbols:
                raise ValueError(f"{name}: must have at most {n_states} states and {bank.n_symbols} symbols, "
                                 f"got {k} and {hmm.n_symbols}")
            sp, tm, em = np.zeros(n_states), np.eye(n_states), np.full((n_states, bank.n_symbols), 1.0 / bank.n_symbols)
            sp[:k], tm[:k, :k], em[:k] = hmm.startprob, hmm.transmat, hmm.emissionprob  # like HMMBank pads
            return sp, tm, em

        models = [(bank.startprobs[i], np.array(bank.transmats[i]), bank.emissionprobs[i]) for i in range(bank.n_models)]
        for i, p in enumerate(segment_model.last_state_stay):
            if p > 0.0 and i < bank.n_models:
                k = bank.hmms[i].n_states - 1
                models[i][1][k, k] = p  # the rest of the row: leaving the gesture
        if null_hmm is not None:
            models[int(np.nonzero(self.bank_classes == NO_GESTURE)[0][0])] = padded(null_hmm, "null_hmm")
        if hold_hmm is not None:
            models.append(padded(hold_hmm, "hold_hmm"))
        self.startprobs = np.stack([x[0] for x in models])
        self.transmats = np.stack([x[1] for x in models])
        self.emissionprobs = np.stack([x[2] for x in models])
        self.end_state = np.full(m, -1, np.int64)
        if end_in_last_state and topology == "left-right":
            for i, h in enumerate(bank.hmms):
                self.end_state[i] = h.n_states - 1
        # labels as the rest of the agent knows them (both fillers are "no gesture")
        self.labels = np.where(self.classes == NULL_HOLD, NO_GESTURE, self.classes)
        self.gesture_idx = [i for i, c in enumerate(self.bank_classes) if int(c) != NO_GESTURE]
        # every segment of the best path that ended lag frames ago is committed, so the
        # uncommitted window lo..e is at most one segment plus the lag
        self.ring = r = d + self.lag + self.gun_wait + 8
        self.screw = int(np.nonzero(self.classes == G4)[0][0]) if gun is not None and G4 in self.classes else -1
        self.gun_frac = np.array([gun.lead_frac, gun.tail_frac] if gun is not None else [0.0, 0.0])
        self.gun_lr = np.asarray(gun.log_ratio, float) if gun is not None else np.zeros((3, 2))
        self.gun_one = np.zeros((r, 2))  # per frame: decided moving, decided still (one-hot or 0)
        self.gun_val = np.zeros((r, 1, 3))  # ... its log-ratio in each zone of a screwing
        self.gun_cum = np.zeros((r, 1, 3))
        self.motion = motion
        if motion is not None and len(motion.log_ratio) != m:
            raise ValueError(f"motion: has {len(motion.log_ratio)} classes, the segment model {m}")
        self.mot_frac = np.array(motion.zone_frac if motion is not None else (0.0, 0.0))
        self.mot_lr = np.asarray(motion.log_ratio, float) if motion is not None else np.zeros((0, 3, 1))
        self.mot_expect = np.zeros(m)
        self.mot_delay = motion.delay_frames if motion is not None else 0
        mm = m if motion is not None else 0
        self.mot_val = np.zeros((r, mm, 3))  # per frame, each class's log-ratio per zone
        self.mot_cum = np.zeros((r, mm, 3))
        self.fwd = np.zeros((m, d, bank.n_states))
        self.fwd_log = np.full((m, d), -np.inf)
        self.seg_end = np.full((r, m, d + 1), -np.inf)
        self.seg_any = np.full((r, m, d + 1), -np.inf)
        self.v = np.full((r, m), -np.inf)
        self.v_len = np.zeros((r, m), np.int64)
        self.f = np.full((r, m), -np.inf)
        self.v_in = np.full((r, m), -np.inf)
        self.v_in_arg = np.full((r, m), -1, np.int64)
        self.f_in = np.full((r, m), -np.inf)
        self.prior = np.zeros((r, m))
        self.belief = np.full(m, 1.0 / m)
        self.open_v = np.full(m, -np.inf)
        self.open_len = np.zeros(m, np.int64)
        self.symbols = np.zeros(r, np.int64)
        self.times = np.zeros(r)
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        self.e = -1  # last frame index
        self.lo = 0  # first frame not yet committed
        self.root_in = self.log_start.copy()
        self.current = NO_GESTURE
        self.fwd_log[:] = -np.inf
        self.gun_one[:] = 0.0
        self.gun_val[:] = 0.0
        self.gun_cum[:] = 0.0
        self.mot_val[:] = 0.0
        self.mot_cum[:] = 0.0
        self.gun_final = -1  # last frame whose gun state is final (decided or never to be)
        self.pace_ratios = deque(maxlen=PACE_WINDOW)  # log-ratios of the last committed PACE_FROM gestures to their means
        self.pace = 0.0
        self._set_durations(self.segment_model)

    def _set_durations(self, model: SegmentModel) -> None:
        self.log_pmf[:], self.log_surv[:] = model.duration_tables(self.max_frames)
        # a segment going on is expected to last its class's mean length (the worker's pace included)
        self.mot_expect[:] = np.exp(self.log_pmf) @ np.arange(self.max_frames + 1)
        self.gun_expect = float(self.mot_expect[self.screw]) if self.screw >= 0 else 0.0

    def _update_pace(self, label: int, n_frames: float) -> None:
        i = int(np.nonzero(self.classes == label)[0][0])
        self.pace_ratios.append(math.log(max(n_frames, 1.0)) - self.segment_model.log_mean[i])
        r = self.pace_ratios
        self.pace = len(r) / (len(r) + PACE_PRIOR_EVENTS) * float(np.median(r))
        p = float(np.clip(self.pace, -math.log(PACE_STRETCH_MAX), math.log(PACE_STRETCH_MAX)))
        self._set_durations(self.segment_model.paced(p, len(r)))

    @property
    def runs(self):  # the runtime reads ``spotter.runs.current`` of every spotter
        return self

    # ------------------------------------------------------------------ decoding
    def _decode(self, k: int) -> None:
        decode_frame(k, self.lo, self.seg_end, self.seg_any, self.log_pmf, self.log_surv, self.log_trans,
                     self.prior[k % self.ring], self.root_in, self.v, self.v_len, self.f, self.v_in,
                     self.v_in_arg, self.f_in, self.belief, self.open_v, self.open_len,
                     self.screw, self.gun_expect, self.gun_val, self.gun_cum, self.gun_frac,
                     self.mot_expect, self.mot_val, self.mot_cum, self.mot_frac)

    def _sums(self, val: np.ndarray, cum: np.ndarray, first: int) -> None:
        """Running sums of an observation's per-frame zone values from frame ``first`` to the last one."""
        r = self.ring
        for k in range(first, self.e + 1):
            cum[k % r] = (cum[(k - 1) % r] if k > 0 else 0.0) + val[k % r]

    def observe_gun(self, states_at, decided_until_t: float) -> None:
        """Take the gun states decided since the last call (the IMU detector decides late).

        ``states_at(times)``: the detector's state (-1 unknown, 0 still, 1 moving) at frame
        times; ``decided_until_t``: the time up to which those states are final. The frames
        not yet committed are re-decoded from the first one that changed.
        """
        if self.screw < 0 or self.e < 0:
            return
        r = self.ring
        first = max(self.gun_final + 1, self.lo - 1, self.e - r + 2, 0)
        if first > self.e:
            return
        frames = np.arange(first, self.e + 1)
        times = self.times[frames % r]
        n = int(np.searchsorted(times, decided_until_t, side="right"))
        if n == 0:
            return
        states = np.asarray(states_at(times[:n]))
        self.gun_final = first + n - 1
        known = states >= 0
        if not np.any(known):
            return
        rows = frames[:n] % r
        self.gun_one[rows, 0] = states == 1
        self.gun_one[rows, 1] = states == 0
        self.gun_val[rows, 0] = self.gun_one[rows] @ self.gun_lr.T
        changed = first + int(np.argmax(known))
        self._sums(self.gun_val, self.gun_cum, changed)
        for k in range(max(changed, self.lo), self.e + 1):
            self._decode(k)

    def _best_path(self, e: int, final: bool = False) -> list:
        """Segments (class index, first frame, last frame) of the best segmentation of lo..e.

        The last segment may go on after e (``final``: the stream ends at e, so it ends too).
        """
        out = []
        end = e
        if final:
            m = int(np.argmax(self.v[e % self.ring]))
            d_last = int(self.v_len[e % self.ring, m])
        else:
            m = int(np.argmax(self.open_v))
            d_last = int(self.open_len[m])
        while end >= self.lo:
            d = d_last if end == e else int(self.v_len[end % self.ring, m])
            if d <= 0:
                break
            start = end - d + 1
            out.append((m, start, end))
            if start <= self.lo:
                break
            m = int(self.v_in_arg[(start - 1) % self.ring, m])
            if m < 0:
                break
            end = start - 1
        out.reverse()
        return out

    def _event(self, m: int, start: int, end: int) -> list:
        label = int(self.labels[m])
        if label == NO_GESTURE:
            return []
        seg = self.symbols[np.arange(start, end + 1) % self.ring]
        ll = self.bank.score(seg) / seg.size  # the bank's classes, as every spotter reports
        li = int(np.nonzero(self.bank_classes == label)[0][0])
        score = float(ll[li])
        others = [ll[i] for i in self.gesture_idx if i != li]
        margin = score - (max(others) if others else -np.inf)
        if score < self.thresholds.get(label, -np.inf):
            return []  # null rejection on the raw per-frame log-likelihood
        half = 0.5 / self.fps
        t0 = float(self.times[start % self.ring]) - half + self.start_shift_s
        t1 = max(float(self.times[end % self.ring]) + half + self.end_shift_s, t0 + half)
        if label in self.pace_from:
            self._update_pace(label, (t1 - t0) * self.fps)
        return [GestureEvent(label, t0, t1, score, margin, ll, int(seg.size))]

    def step(self, symbol: int, t: float, log_prior6=None, gun_state: int | None = None,
             motion_state: int | None = None) -> SpotterStep:
        """One frame. ``gun_state``: the gun's decided state at this frame when already known
        (offline decoding); online the states come late through :meth:`observe_gun`.
        ``motion_state``: the hands' speed bin (:class:`HandMotion`; None or -1: unknown)."""
        self.e += 1
        e = self.e
        row = e % self.ring
        self.symbols[row] = int(symbol)
        self.times[row] = float(t)
        self.gun_one[row] = 0.0
        if gun_state is not None and self.screw >= 0:
            self.gun_one[row] = (gun_state == 1, gun_state == 0)
            self.gun_final = e
        self.gun_val[row, 0] = self.gun_one[row] @ self.gun_lr.T
        self._sums(self.gun_val, self.gun_cum, e)
        redo = e
        if self.motion is not None:
            # the state pushed now is the motion around frame e - delay (the window is centred
            # there): written in, and the frames since re-decoded
            self.mot_val[row] = 0.0
            k = e - self.mot_delay
            if motion_state is not None and 0 <= motion_state < self.mot_lr.shape[2] and k >= max(0, e - self.ring + 2):
                self.mot_val[k % self.ring] = self.mot_lr[:, :, int(motion_state)]
                redo = k
            self._sums(self.mot_val, self.mot_cum, redo)
            redo = max(redo, self.lo)
        self.prior[row] = 0.0 if log_prior6 is None else np.asarray(log_prior6, float)[self.labels]
        advance_segments(self.startprobs, self.transmats, self.emissionprobs, self.end_state,
                         int(symbol), e, self.fwd, self.fwd_log, self.seg_end, self.seg_any)
        for k in range(redo, e + 1):
            self._decode(k)
        events = []
        path = self._best_path(e)
        committed = False
        for m, start, end in path:
            # final once it ended lag frames ago and the gun's states through its end are in
            if end > e - self.lag or (end > self.gun_final and end > e - self.lag - self.gun_wait):
                break
            events += self._event(m, start, end)
            # restart from the boundary: what follows a committed segment of class m
            self.lo, self.root_in = end + 1, self.log_trans[m].copy()
            committed = True
        if committed:
            for k in range(self.lo, e + 1):
                self._decode(k)
            path = self._best_path(e)
        elif (not path and e - self.lo >= self.max_frames) or e - self.lo >= self.ring - 2:
            # nothing explains the frames since lo, or the rings would wrap (neither happens
            # with floored emissions): restart from the next frame
            self.lo, self.root_in = e + 1, self.log_start.copy()
        self.current = int(self.labels[path[-1][0]]) if path else NO_GESTURE
        return SpotterStep(_belief6(self.labels, self.belief), self.current, events)

    def flush(self) -> list:
        events = []
        if self.e >= self.lo:
            for m, start, end in self._best_path(self.e, final=True):
                events += self._event(m, start, end)
            self.lo = self.e + 1
        self.current = NO_GESTURE
        return events


def spotter_from_manifest(clf, seg: dict, thresholds: dict, fps: float, gun_wait_frames: int = 0) -> "SegmentalSpotter":
    """The spotter of a manifest's ``extras.spotting.segmental`` section, over ``clf``'s HMMs."""
    n_symbols = clf.bank_.n_symbols
    return SegmentalSpotter(clf.bank_, clf.classes_.astype(int), SegmentModel.from_manifest(seg), thresholds, fps,
                            commit_lag_frames=int(seg.get("commit_lag_frames", 15)),
                            start_shift_s=float(seg.get("start_shift_s", 0.0)),
                            end_shift_s=float(seg.get("end_shift_s", 0.0)),
                            end_in_last_state=bool(seg.get("end_in_last_state", False)),
                            null_hmm=null_hmm_from_manifest(seg["null_hmm"], n_symbols) if "null_hmm" in seg else None,
                            hold_hmm=(null_hmm_from_manifest(seg["hold_hmm"], n_symbols, "hold_hmm")
                                      if "hold_hmm" in seg else None),
                            topology=clf.topology,
                            gun=GunModel.from_manifest(seg["gun"]) if "gun" in seg else None,
                            gun_wait_frames=gun_wait_frames,
                            motion=(MotionModel.from_manifest(seg["motion"], len(seg.get("classes", ())))
                                    if "motion" in seg else None))


def boundary_bias(events, segments) -> tuple[float, float, int]:
    """Median (start, end) offset in seconds of decoded events from the true segments they match
    (same label, overlapping by more than half of the shorter), and how many matched."""
    segments = np.asarray(segments, float)
    d_start, d_end = [], []
    for ev in events:
        if segments.size == 0:
            break
        ov = np.minimum(segments[:, 2], ev.t_end) - np.maximum(segments[:, 1], ev.t_start)
        i = int(np.argmax(ov))
        shorter = min(ev.t_end - ev.t_start, segments[i, 2] - segments[i, 1])
        if int(segments[i, 0]) == ev.label and ov[i] > 0.5 * shorter:
            d_start.append(ev.t_start - segments[i, 1])
            d_end.append(ev.t_end - segments[i, 2])
    if not d_start:
        return 0.0, 0.0, 0
    return float(np.median(d_start)), float(np.median(d_end)), len(d_start)


def decode_symbols(spotter: "SegmentalSpotter", symbols, times, gun_states=None, motion_states=None) -> list:
    """Every event of a whole stream of symbols (training-side: calibration, benchmarks), with
    the gun's decided state per frame if given (known at once, as offline) and the hands' speed
    bins if given."""
    spotter.reset()
    events = []
    for k, (s, t) in enumerate(zip(symbols, times)):
        g = None if gun_states is None else int(gun_states[k])
        mo = None if motion_states is None else int(motion_states[k])
        events += spotter.step(int(s), float(t), gun_state=g, motion_state=mo).events
    return events + spotter.flush()
