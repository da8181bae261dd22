"""The segmental spotter: the stream decoded as a chain of whole segments (hidden semi-Markov model).

At the cell, gestures follow each other with gaps of 0.2-0.5 s and last a very regular time (a
take about 1.9 s, a screwing about 3.8 s). Every hypothesis here is a whole segment with its
class's duration distribution, scored by that class's HMM from the segment's first frame, so a
boundary is placed where both neighbouring segments explain their frames best
(agent.spotting.segmental_kernels).

Online: the best segmentation is back-tracked every frame; a segment is committed (and a
gesture event emitted) once it ended ``commit_lag_frames`` ago, and the decoder then restarts
from that boundary. The filtered belief of the current frame (no lag) feeds the interlock's
early G1/G2 decision. The assembly state machine's log-prior weights each segment class as it
ends; unexpected gestures keep a floor weight, so they are still decoded.

Two further observations score segments beside the symbols:

- the screwgun's motion, as the IMU detector decides it (up to a second and a half late), of
  every screwing (:class:`agent.spotting.models.GunModel`): decisions that arrive late
  re-decode the uncommitted frames, and a segment is committed only once the gun's states
  through its end are decided, or ``gun_wait_frames`` later (a dead IMU);
- the hands' speed, of every segment (:class:`agent.spotting.models.MotionModel`): a pause is
  still, a gesture moves, each in its own way in its lead, middle and tail. It tells where a
  join begins, with the hands moving a few centimetres from where the take left them, which
  the symbols (one frame each, quantised) do not.

The worker's pace (how much faster or slower than the training average), learned online from
the committed takes and screwings, shifts and narrows every gesture's duration distribution
(:class:`agent.spotting.segmental_pace.WorkerPace`).

This module holds the decoder itself (:class:`SegmentalSpotter`: frames in, committed segments
out) and its construction from a model manifest (:func:`spotter_from_manifest`); the arrays it
keeps between frames are in :mod:`agent.spotting.segmental_state`, the numba kernels that fill
them in :mod:`agent.spotting.segmental_kernels`.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from agent.fusion.late import G4
from agent.records import NO_GESTURE
from agent.spotting.interface import GestureEvent, SpotterStep, belief_over_labels, prior_index
from agent.spotting.models import NULL_HOLD, GunModel, MotionModel, SegmentModel, null_hmm_from_manifest
from agent.spotting.segmental_kernels import advance_segments, decode_frame
from agent.spotting.segmental_pace import (
    PACE_FROM,
    PACE_PRIOR_EVENTS,
    PACE_STRETCH_MAX,
    PACE_WINDOW,
    WorkerPace,
)
from agent.spotting.segmental_state import (
    GUN,
    MOTION,
    Lattice,
    Observations,
    SegmentScores,
    stream_hmms,
)

__all__ = [
    "COMMIT_LAG_FRAMES",
    "GUN",
    "MOTION",
    "PACE_FROM",
    "PACE_PRIOR_EVENTS",
    "PACE_STRETCH_MAX",
    "PACE_WINDOW",
    "SegmentalSpotter",
    "spotter_from_manifest",
]

#: the default commit lag (frames; 1 s at 15 frames/s)
COMMIT_LAG_FRAMES = 15


class SegmentalSpotter:
    """Online semi-Markov decoding of the gesture and filler HMMs (see the module doc).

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
        and settles, look like the rest pose around it), see
        :func:`agent.spotting.evaluation.boundary_bias`
    end_in_last_state : segments of left-right models must end in their last state (off by
        default: docs/decisions/spotting-segment-ends.md)
    topology : the bank's HMM topology ("left-right" or "ergodic")
    null_hmm : agent.recognition.hmm.DiscreteHMM, the filler model of the stream in place of the
        bank's null model (an ergodic one: a rest pose has no order; the bank's has the
        gestures' left-right topology), at most ``bank.n_states`` states
    hold_hmm : agent.recognition.hmm.DiscreteHMM, a filler of its own for the pauses after a take
        (segment model class :data:`agent.spotting.models.NULL_HOLD`), or None
    gun : :class:`GunModel`, the screwgun's states as an observation of screwings, or None
    gun_wait_frames : a segment waits at most this many frames beyond ``commit_lag_frames`` for
        the gun's states through its end to be decided (the detector's lag and how often the
        agent feeds it); 0 without a gun model
    motion : :class:`MotionModel`, the hands' speed as an observation of every segment, or None
    """

    def __init__(
        self,
        bank,
        classes,
        segment_model: SegmentModel,
        thresholds,
        fps: float,
        commit_lag_frames: int = COMMIT_LAG_FRAMES,
        start_shift_s: float = 0.0,
        end_shift_s: float = 0.0,
        end_in_last_state: bool = False,
        topology: str = "left-right",
        null_hmm=None,
        hold_hmm=None,
        gun: GunModel | None = None,
        gun_wait_frames: int = 0,
        motion: MotionModel | None = None,
    ):
        self.bank_classes = np.asarray(classes).astype(int)
        # the decoder's classes: the bank's, and the hold filler's pseudo-label after them
        self.classes = self.bank_classes if hold_hmm is None else np.append(self.bank_classes, NULL_HOLD)
        if NO_GESTURE not in self.classes:
            raise ValueError("classes must include 0: segmental spotting needs a null model")
        if tuple(int(c) for c in segment_model.classes) != tuple(self.classes.tolist()):
            raise ValueError(
                f"segment model classes {segment_model.classes} differ from the bank's {tuple(self.classes)}"
            )
        if int(commit_lag_frames) < 1:
            raise ValueError(f"commit_lag_frames: must be >= 1, got {commit_lag_frames!r}")
        self.bank = bank
        self.fps = float(fps)
        self.thresholds = thresholds
        self.lag = int(commit_lag_frames)
        if int(gun_wait_frames) < 0:
            raise ValueError(f"gun_wait_frames: must be >= 0, got {gun_wait_frames!r}")
        self.gun = gun
        self.gun_wait = int(gun_wait_frames) if gun is not None else 0
        self.start_shift_s, self.end_shift_s = float(start_shift_s), float(end_shift_s)
        if not (
            math.isfinite(self.start_shift_s)
            and math.isfinite(self.end_shift_s)
            and abs(self.start_shift_s) < 1.0
            and abs(self.end_shift_s) < 1.0
        ):
            raise ValueError(
                f"start_shift_s, end_shift_s: must be finite and within 1 s, got {start_shift_s!r}, {end_shift_s!r}"
            )
        m = len(self.classes)
        self.segment_model = segment_model
        self.worker_pace = WorkerPace(segment_model)
        # the ring holds the longest segment of the slowest pace the support allows
        self.max_frames = d = self.worker_pace.max_frames
        self.durations = self.worker_pace.durations
        with np.errstate(divide="ignore"):
            self.log_trans = np.log(np.asarray(segment_model.transitions, float))
        self.log_start = np.full(m, -math.log(m))
        self.hmms = stream_hmms(bank, segment_model, null_hmm, hold_hmm, end_in_last_state, topology)
        # labels as the rest of the agent knows them (both fillers are "no gesture")
        self.labels = np.where(self.classes == NULL_HOLD, NO_GESTURE, self.classes)
        self._prior_index = prior_index(self.labels)
        self.gesture_idx = [i for i, c in enumerate(self.bank_classes) if int(c) != NO_GESTURE]
        # every segment of the best path that ended lag frames ago is committed, so the
        # uncommitted window lo..e is at most one segment plus the lag
        self.ring = r = d + self.lag + self.gun_wait + 8
        self.screw_index = (
            int(np.nonzero(self.classes == G4)[0][0]) if gun is not None and G4 in self.classes else -1
        )
        self.motion = motion
        if motion is not None and len(motion.log_ratio) != m:
            raise ValueError(f"motion: has {len(motion.log_ratio)} classes, the segment model {m}")
        self.obs = Observations.empty(m, r)
        if gun is not None and self.screw_index >= 0:
            self.obs.applies[GUN, self.screw_index] = True
            self.obs.zone_frac[GUN] = (gun.lead_frac, gun.tail_frac)
        if motion is not None:
            self.obs.applies[MOTION] = True
            self.obs.zone_frac[MOTION] = motion.zone_frac
        # zone x (moving, still)
        self._gun_lr = np.asarray(gun.log_ratio, float) if gun is not None else np.zeros((3, 2))
        self._motion_lr = np.asarray(motion.log_ratio, float) if motion is not None else np.zeros((0, 3, 1))
        self._motion_delay = motion.delay_frames if motion is not None else 0
        self.gun_decided = np.zeros((r, 2))  # per frame: decided moving, decided still (one-hot, or 0)
        self.scores = SegmentScores.empty(m, d, bank.n_states, r)
        self.lattice = Lattice.empty(m, r)
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        self.last_frame = -1
        self.lo = 0  # first frame not yet committed
        self.root_in = self.log_start.copy()
        self.current = NO_GESTURE
        self.scores.forward_log_scale[:] = -np.inf
        self.gun_decided[:] = 0.0
        self.obs.value[:] = 0.0
        self.obs.running_sum[:] = 0.0
        self.gun_final = -1  # last frame whose gun state is final (decided or never to be)
        self.worker_pace.reset()

    @property
    def pace(self) -> float:
        """The worker's pace learned so far (:class:`agent.spotting.segmental_pace.WorkerPace`)."""
        return self.worker_pace.value

    @property
    def pace_ratios(self) -> deque:
        """The log-ratios of the last committed :data:`PACE_FROM` gestures to their means."""
        return self.worker_pace.ratios

    # ------------------------------------------------------------------ decoding
    def _decode(self, k: int) -> None:
        s, la, du, ob = self.scores, self.lattice, self.durations, self.obs
        decode_frame(
            k,
            self.lo,
            s.finished,
            s.in_progress,
            du.log_pmf,
            du.log_survival,
            du.expected_frames,
            self.log_trans,
            la.prior[k % self.ring],
            self.root_in,
            la.best,
            la.best_len,
            la.summed,
            la.best_into,
            la.best_into_from,
            la.summed_into,
            la.belief,
            la.open_best,
            la.open_len,
            ob.applies,
            ob.value,
            ob.running_sum,
            ob.zone_frac,
        )

    def _sums(self, o: int, first: int) -> None:
        """Running sums of observation ``o``'s per-frame zone values from frame ``first`` to the last one."""
        r = self.ring
        val, cum = self.obs.value[o], self.obs.running_sum[o]
        for k in range(first, self.last_frame + 1):
            cum[k % r] = (cum[(k - 1) % r] if k > 0 else 0.0) + val[k % r]

    def _write_gun(self, rows) -> None:
        self.obs.value[GUN, rows, self.screw_index] = self.gun_decided[rows] @ self._gun_lr.T

    def observe_gun(self, states_at, decided_until_t: float) -> None:
        """Take the gun states decided since the last call (the IMU detector decides late).

        ``states_at(times)``: the detector's state (-1 unknown, 0 still, 1 moving) at frame
        times; ``decided_until_t``: the time up to which those states are final. The frames
        not yet committed are re-decoded from the first one that changed.
        """
        e = self.last_frame
        if self.screw_index < 0 or e < 0:
            return
        r = self.ring
        first = max(self.gun_final + 1, self.lo - 1, e - r + 2, 0)
        if first > e:
            return
        frames = np.arange(first, e + 1)
        times = self.lattice.times[frames % r]
        n = int(np.searchsorted(times, decided_until_t, side="right"))
        if n == 0:
            return
        states = np.asarray(states_at(times[:n]))
        self.gun_final = first + n - 1
        known = states >= 0
        if not np.any(known):
            return
        rows = frames[:n] % r
        self.gun_decided[rows, 0] = states == 1
        self.gun_decided[rows, 1] = states == 0
        self._write_gun(rows)
        changed = first + int(np.argmax(known))
        self._sums(GUN, changed)
        for k in range(max(changed, self.lo), e + 1):
            self._decode(k)

    def _best_path(self, e: int, final: bool = False) -> list:
        """Segments (class index, first frame, last frame) of the best segmentation of lo..e.

        The last segment may go on after e (``final``: the stream ends at e, so it ends too).
        """
        la, r = self.lattice, self.ring
        out = []
        end = e
        if final:
            m = int(np.argmax(la.best[e % r]))
            d_last = int(la.best_len[e % r, m])
        else:
            m = int(np.argmax(la.open_best))
            d_last = int(la.open_len[m])
        while end >= self.lo:
            d = d_last if end == e else int(la.best_len[end % r, m])
            if d <= 0:
                break
            start = end - d + 1
            out.append((m, start, end))
            if start <= self.lo:
                break
            m = int(la.best_into_from[(start - 1) % r, m])
            if m < 0:
                break
            end = start - 1
        out.reverse()
        return out

    def _event(self, m: int, start: int, end: int) -> list:
        label = int(self.labels[m])
        if label == NO_GESTURE:
            return []
        la, r = self.lattice, self.ring
        seg = la.symbols[np.arange(start, end + 1) % r]
        ll = self.bank.score(seg) / seg.size  # the bank's classes, as every spotter reports
        li = int(np.nonzero(self.bank_classes == label)[0][0])
        score = float(ll[li])
        others = [ll[i] for i in self.gesture_idx if i != li]
        margin = score - (max(others) if others else -np.inf)
        if score < self.thresholds.get(label, -np.inf):
            return []  # null rejection on the raw per-frame log-likelihood
        half = 0.5 / self.fps
        t0 = float(la.times[start % r]) - half + self.start_shift_s
        t1 = max(float(la.times[end % r]) + half + self.end_shift_s, t0 + half)
        if label in self.worker_pace.learns_from:
            self.worker_pace.observe(label, (t1 - t0) * self.fps)
        gun_decoded = (
            self.screw_index >= 0
            and end <= self.gun_final
            and bool(np.any(self.gun_decided[np.arange(start, end + 1) % r]))
        )
        return [GestureEvent(label, t0, t1, score, margin, ll, int(seg.size), gun_decoded)]

    def step(
        self,
        symbol: int,
        t: float,
        log_prior6=None,
        gun_state: int | None = None,
        motion_state: int | None = None,
    ) -> SpotterStep:
        """One frame. ``gun_state``: the gun's decided state at this frame when already known
        (offline decoding); online the states come late through :meth:`observe_gun`.
        ``motion_state``: the hands' speed bin (:class:`agent.spotting.hand_motion.HandMotion`;
        None or -1: unknown)."""
        self.last_frame += 1
        e = self.last_frame
        r = self.ring
        row = e % r
        la = self.lattice
        la.symbols[row] = int(symbol)
        la.times[row] = float(t)
        if self.screw_index >= 0:
            self.gun_decided[row] = 0.0
            if gun_state is not None:
                self.gun_decided[row] = (gun_state == 1, gun_state == 0)
                self.gun_final = e
            self._write_gun(row)
            self._sums(GUN, e)
        redo = e
        if self.motion is not None:
            # the state pushed now is the motion around frame e - delay (the window is centred
            # there): written in, and the frames since re-decoded
            value = self.obs.value[MOTION]
            value[row] = 0.0
            k = e - self._motion_delay
            if (
                motion_state is not None
                and 0 <= motion_state < self._motion_lr.shape[2]
                and k >= max(0, e - r + 2)
            ):
                value[k % r] = self._motion_lr[:, :, int(motion_state)]
                redo = k
            self._sums(MOTION, redo)
            redo = max(redo, self.lo)
        la.prior[row] = 0.0 if log_prior6 is None else np.asarray(log_prior6, float)[self._prior_index]
        h, s = self.hmms, self.scores
        advance_segments(
            h.startprobs,
            h.transmats,
            h.emissionprobs,
            h.end_state,
            int(symbol),
            e,
            s.forward,
            s.forward_log_scale,
            s.finished,
            s.in_progress,
        )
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
        elif (not path and e - self.lo >= self.max_frames) or e - self.lo >= r - 2:
            # nothing explains the frames since lo, or the rings would wrap (neither happens
            # with floored emissions): restart from the next frame
            self.lo, self.root_in = e + 1, self.log_start.copy()
        self.current = int(self.labels[path[-1][0]]) if path else NO_GESTURE
        return SpotterStep(belief_over_labels(self.labels, la.belief), self.current, events)

    def flush(self) -> list[GestureEvent]:
        events = []
        if self.last_frame >= self.lo:
            for m, start, end in self._best_path(self.last_frame, final=True):
                events += self._event(m, start, end)
            self.lo = self.last_frame + 1
        self.current = NO_GESTURE
        return events


def spotter_from_manifest(
    clf, seg: dict, thresholds: dict, fps: float, gun_wait_frames: int = 0
) -> SegmentalSpotter:
    """The spotter of a manifest's ``extras.spotting.segmental`` section, over ``clf``'s HMMs."""
    n_symbols = clf.bank_.n_symbols
    return SegmentalSpotter(
        clf.bank_,
        clf.classes_.astype(int),
        SegmentModel.from_manifest(seg),
        thresholds,
        fps,
        commit_lag_frames=int(seg.get("commit_lag_frames", COMMIT_LAG_FRAMES)),
        start_shift_s=float(seg.get("start_shift_s", 0.0)),
        end_shift_s=float(seg.get("end_shift_s", 0.0)),
        end_in_last_state=bool(seg.get("end_in_last_state", False)),
        null_hmm=null_hmm_from_manifest(seg["null_hmm"], n_symbols) if "null_hmm" in seg else None,
        hold_hmm=(
            null_hmm_from_manifest(seg["hold_hmm"], n_symbols, "hold_hmm") if "hold_hmm" in seg else None
        ),
        topology=clf.topology,
        gun=GunModel.from_manifest(seg["gun"]) if "gun" in seg else None,
        gun_wait_frames=gun_wait_frames,
        motion=(
            MotionModel.from_manifest(seg["motion"], len(seg.get("classes", ()))) if "motion" in seg else None
        ),
    )
