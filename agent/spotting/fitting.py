"""Training-side fits of the segmental spotter's models from labelled training sessions.

:func:`fit_segment_model` (durations, transitions), :func:`fit_gun_model` (the gun's states in
a screwing), :func:`fit_motion_model` (the hands' speed per class and zone) and
:func:`last_state_stay` (the gesture HMMs' last-state self-loops in the stream). Each turns
the sessions' ground-truth segments into one of :mod:`agent.spotting.models`; the decisions
behind the constants are in ``docs/decisions/spotting-*.md``.
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from agent.fusion.late import G4
from agent.records import NO_GESTURE
from agent.spotting.hand_motion import (
    MOTION_DELAY_FRAMES,
    MOTION_EDGES_M_S,
    MOTION_PER_HAND,
    MOTION_WINDOW_FRAMES,
    motion_n_bins,
)
from agent.spotting.models import (
    DURATION_MIN_LOG_STD,
    HOLD_AFTER,
    NULL_HOLD,
    GunModel,
    MotionModel,
    SegmentModel,
    zone_lengths,
)

#: transition weight into the hold from any class but a take or the hold itself: the hold is the
#: pause right after a take (docs/decisions/spotting-fillers.md)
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
#: a duration pmf is a discretised log-normal with the training std times this (a wider one
#: lets gestures swallow the gaps around them: docs/decisions/spotting-durations.md)
DURATION_STD_WIDEN = 1.0
#: the hand-motion model scores a lead, a middle and a tail of these fractions of every segment
#: (a gesture starts and ends slow, its middle moves)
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
        a, b = zone_lengths(st.size, lead, tail)
        for z, part in enumerate((st[:a], st[a : st.size - b], st[st.size - b :])):
            n[z] += (np.count_nonzero(part == 1), np.count_nonzero(part == 0))
    q = np.clip((n[:, 0] + 1.0) / (n.sum(axis=1) + 2.0), GUN_RATE_CLIP, 1.0 - GUN_RATE_CLIP)
    eps = max((other[0] + 1.0) / (other.sum() + 2.0), GUN_FALSE_MOVING_MIN)
    lr = np.stack([np.log(q / eps), np.log((1.0 - q) / (1.0 - eps))], axis=1)
    return GunModel(lead, tail, tuple(tuple(float(x) for x in row) for row in lr))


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


def motion_counts(sessions, classes, zone_frac, delay: int, n_bins: int) -> tuple[np.ndarray, np.ndarray]:
    """Frames of each hand-speed state in each (class, zone) (M, 3, n_bins), and in all frames
    (n_bins,), of ``(segments, frame times, states)`` per session (-1: undecided, not counted)."""
    classes = [int(c) for c in classes]
    n = np.zeros((len(classes), 3, n_bins))
    allf = np.zeros(n_bins)
    for segs, t, st in sessions:
        st = np.asarray(st)
        # the state pushed at frame k is frame k - delay's
        st = np.concatenate([st[delay:], np.full(min(delay, st.size), -1, st.dtype)])
        for label, i0, i1 in _frame_classes(segs, t, classes):
            if label not in classes:
                continue
            part = st[i0 : i1 + 1]
            a, b = zone_lengths(part.size, *zone_frac)
            for z, x in enumerate((part[:a], part[a : part.size - b], part[part.size - b :])):
                n[classes.index(label), z] += np.bincount(x[x >= 0], minlength=n_bins)[:n_bins]
        allf += np.bincount(st[st >= 0], minlength=n_bins)[:n_bins]
    return n, allf


def fit_motion_model(
    sessions,
    classes,
    window_frames: int | None = None,
    edges_m_s=None,
    zone_frac=None,
    weight: float | None = None,
    per_hand: bool | None = None,
    delay: int | None = None,
) -> MotionModel:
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
    n, allf = motion_counts(sessions, classes, zone_frac, delay, nb)
    if allf.sum() == 0:
        raise ValueError("no training frame with both hands seen: cannot learn the hand-motion model")
    q = np.maximum((n + 1.0) / (n.sum(axis=2, keepdims=True) + nb), MOTION_RATE_MIN)
    q /= q.sum(axis=2, keepdims=True)
    ref = (allf + 1.0) / (allf.sum() + nb)
    lr = weight * np.log(q / ref)
    return MotionModel(
        int(window_frames),
        tuple(float(x) for x in edges_m_s),
        tuple(float(x) for x in zone_frac),
        tuple(tuple(tuple(float(x) for x in row) for row in zone) for zone in lr),
        bool(per_hand),
        int(delay),
    )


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


def filler_pieces(segments, t_end: float, fps: float, hold: bool = False) -> list:
    """(label, n_frames) of the filler pieces of one recording's gestures ``segments`` (n, 3)
    up to ``t_end``: the gaps, cut and labelled as :func:`fit_segment_model` counts them."""
    segs = np.asarray(segments, float).reshape(-1, 3)
    return [(lab, n) for lab, n in _class_pieces(segs, float(t_end), fps, hold) if lab <= NO_GESTURE]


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
    lengths: dict[int, list[float]] = {c: [] for c in classes}
    within: dict[int, list[float]] = {c: [] for c in classes}  # log-durations less their session's mean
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
        for (a, _), (b, _) in itertools.pairwise(pieces):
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
    return SegmentModel(
        tuple(classes),
        tuple(log_mean),
        tuple(log_std),
        tuple(lo),
        tuple(hi),
        tuple(tuple(float(x) for x in row) for row in tr),
        within_log_std=within_sd,
    )
