"""Gesture spotting on the unsegmented stream: where gestures start and end, and which they are.

Two methods share one interface (``step(symbol, t, log_prior) -> SpotterStep``):

- :class:`NetworkSpotter`: the gesture HMMs and a null (filler) HMM, trained on the frames
  between gestures, joined into one network and filtered forward frame by frame
  (agent.online.decoder_kernels). The posterior mass of each model is the current belief, so
  a take (G1/G2) is believed while the hand is still on its way; the assembly state machine's
  prior weights the model entries.
- :class:`WindowSpotter`: each frame, the last ``window_s`` seconds are scored against every
  model; the best length-normalised log-likelihood names the frame.

Both turn the per-frame belief into runs with hysteresis, and each finished run into a
:class:`GestureEvent` only if its raw, length-normalised log-likelihood under its own model
passes that class's threshold (null rejection on likelihoods, never on normalised posteriors).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np

from agent.online.decoder_kernels import model_posterior, network_step
from agent.records import NO_GESTURE


@dataclass(frozen=True)
class GestureEvent:
    """A spotted gesture: label 1..5, its span, and how sure the recogniser is."""

    label: int
    t_start: float
    t_end: float
    score: float  # raw log-likelihood per frame of the span under its own model
    margin: float  # score minus the best other gesture's score on the same span
    log_likelihoods: np.ndarray = field(repr=False)  # (n_classes,) raw, per frame, classes order
    n_frames: int = 0

    def to_dict(self) -> dict:
        return {"label": self.label, "t_start": round(self.t_start, 3), "t_end": round(self.t_end, 3),
                "score": round(float(self.score), 4), "margin": round(float(self.margin), 4),
                "n_frames": self.n_frames}


@dataclass
class SpotterStep:
    posterior: np.ndarray  # (6,) belief over none, G1..G5 at this frame
    label: int  # current run's label (0 = none)
    events: list  # GestureEvents finished at this frame


@dataclass(frozen=True)
class SpotterParams:
    """Tunables of spotting (stored in the model manifest, learned or set at training)."""

    switch_posterior: float = 0.5  # a new label must reach this belief ...
    confirm_frames: int = 2  # ... for this many consecutive frames
    min_gesture_s: float = 0.5  # shorter runs are dropped
    window_s: float = 1.6  # WindowSpotter's window
    lag_frames: int = 12  # NetworkSpotter: runs use beliefs smoothed over this many later frames (0.8 s at 15 fps)
    null_after_gesture: float = 0.5  # NetworkSpotter: share of gesture exits that enter the null model
    buffer_s: float = 12.0  # longest gesture kept for scoring


class _RunTracker:
    """Per-frame labels -> runs with hysteresis; scores finished runs and applies null rejection."""

    def __init__(self, bank, classes, thresholds, params: SpotterParams, fps: float):
        self.bank = bank
        self.classes = np.asarray(classes)
        self.gesture_idx = [i for i, c in enumerate(self.classes) if int(c) != NO_GESTURE]
        self.thresholds = thresholds  # dict label -> per-frame log-likelihood floor
        self.p = params
        self.fps = fps
        n = int(params.buffer_s * fps) + 1
        self.symbols = deque(maxlen=n)
        self.times = deque(maxlen=n)
        self.current = NO_GESTURE
        self.run_start_t = None
        self.run_start_k = 0
        self.k = 0
        self.streak_label = None  # the label a switch is being confirmed for (None: no streak)
        self.streak = 0
        self.streak_start = (None, 0)

    def reset(self) -> None:
        self.symbols.clear()
        self.times.clear()
        self.current = NO_GESTURE
        self.run_start_t = None
        self.streak, self.streak_label = 0, None

    def push(self, symbol: int, t: float, belief: np.ndarray) -> list:
        """``belief`` (6,) over none, G1..G5; returns finished events."""
        self.symbols.append(symbol)
        self.times.append(t)
        self.k += 1
        cand = int(np.argmax(belief))
        events = []
        if cand != self.current and belief[cand] >= self.p.switch_posterior:
            if cand == self.streak_label:
                self.streak += 1
            else:
                self.streak_label, self.streak, self.streak_start = cand, 1, (t, self.k - 1)
            if self.streak >= self.p.confirm_frames:
                start_t, start_k = self.streak_start
                events += self._finish(start_t, start_k)
                self.current = cand
                self.run_start_t, self.run_start_k = start_t, start_k
                self.streak, self.streak_label = 0, None
        else:
            self.streak, self.streak_label = 0, None
        return events

    def flush(self) -> list:
        """End of stream: finish the run in progress."""
        ev = self._finish(self.times[-1] + 1.0 / self.fps if self.times else 0.0, self.k)
        self.current = NO_GESTURE
        return ev

    def _finish(self, end_t: float, end_k: int) -> list:
        label = self.current
        if label == NO_GESTURE or self.run_start_t is None:
            return []
        n = end_k - self.run_start_k
        if n < max(1, int(self.p.min_gesture_s * self.fps)):
            return []
        n = min(n, len(self.symbols))
        window = np.fromiter(self.symbols, dtype=np.int64)
        stop = len(window) - (self.k - end_k)
        seg = window[max(0, stop - n) : stop]
        if seg.size == 0:
            return []
        ll = self.bank.score(seg) / seg.size
        li = int(np.nonzero(self.classes == label)[0][0])
        others = [ll[i] for i in self.gesture_idx if i != li]
        score = float(ll[li])
        margin = score - (max(others) if others else -np.inf)
        if score < self.thresholds.get(label, -np.inf):
            return []  # null rejection: the span does not look enough like the gesture
        return [GestureEvent(label, self.run_start_t, end_t, score, margin, ll, int(seg.size))]


def _belief6(classes, post_models: np.ndarray) -> np.ndarray:
    out = np.zeros(6)
    for i, c in enumerate(classes):
        out[int(c)] += post_models[i]
    return out


class NetworkSpotter:
    """Online forward filtering of the gesture+null HMM network (see module doc).

    Parameters
    ----------
    bank : agent.recognition.hmm.HMMBank with one model per class in ``classes``
    classes : (n_models,) labels, must include 0 (the null model)
    mean_frames : (n_models,) mean span of each class in frames (sets the exit probabilities)
    thresholds : dict label -> per-frame log-likelihood floor for null rejection
    """

    def __init__(self, bank, classes, mean_frames, thresholds, fps: float, params: SpotterParams = SpotterParams()):
        self.classes = np.asarray(classes).astype(int)
        if NO_GESTURE not in self.classes:
            raise ValueError("classes must include 0: the network needs a null (filler) model")
        mean_frames = np.asarray(mean_frames, float)
        if mean_frames.shape != self.classes.shape or np.any(mean_frames < 1):
            raise ValueError(f"mean_frames must be (n_models,) >= 1, got {mean_frames!r}")
        self.bank = bank
        self.exit_prob = 1.0 / mean_frames
        self.n_models = len(self.classes)
        self.alpha = np.zeros((self.n_models, bank.n_states))
        self._new = np.zeros_like(self.alpha)
        self._post = np.zeros(self.n_models)
        self.entry = np.full((self.n_models, self.n_models), 1.0 / self.n_models)
        self.null_index = int(np.nonzero(self.classes == NO_GESTURE)[0][0])
        self.null_after_gesture = float(params.null_after_gesture)
        if not 0.0 < self.null_after_gesture < 1.0:
            raise ValueError(f"null_after_gesture: must be within (0, 1), got {self.null_after_gesture!r}")
        self.first = True
        self.runs = _RunTracker(bank, self.classes, thresholds, params, fps)
        self.lag = int(params.lag_frames)
        self._recent: deque = deque(maxlen=self.lag + 1)  # (flat alpha, symbol, t) of the last frames
        self._prior_key = None
        self.set_prior(None)

    def set_prior(self, log_prior6) -> None:
        """Entry weights from a (6,) log-prior over none, G1..G5 (None = flat).

        A gesture ends into the null model or straight into another gesture; the prior only
        weights which gesture comes next, never forbids one.
        """
        w = np.ones(self.n_models)
        if log_prior6 is not None:
            lp = np.asarray(log_prior6, float)
            w = np.exp(lp[self.classes] - lp.max())
        gest = np.ones(self.n_models, bool)
        gest[self.null_index] = False
        entry = np.zeros((self.n_models, self.n_models))
        for m in range(self.n_models):
            row = w.copy()
            row[m] = 0.0 if m != self.null_index else row[m]  # a gesture does not re-enter itself
            if m != self.null_index:
                # after a gesture: the null model with probability null_after_gesture, else
                # straight into the next gesture (weighted by the prior)
                g = row.copy()
                g[self.null_index] = 0.0
                g = g / g.sum() * (1.0 - self.null_after_gesture)
                g[self.null_index] = self.null_after_gesture
                entry[m] = g
                continue
            entry[m] = row / row.sum()
        self.entry = entry
        self._T = self._transition_matrix()

    def _transition_matrix(self) -> np.ndarray:
        """(n_models * n_states,)^2 transition matrix of the network (for the smoothing pass)."""
        b = self.bank
        n, k = self.n_models, b.n_states
        T = np.zeros((n * k, n * k))
        for m2 in range(n):
            for m in range(n):
                block = self.exit_prob[m2] * self.entry[m2, m] * np.broadcast_to(b.startprobs[m], (k, k))
                if m == m2:
                    block = block + (1.0 - self.exit_prob[m]) * b.transmats[m]
                T[m2 * k : (m2 + 1) * k, m * k : (m + 1) * k] = block
        return T

    def reset(self) -> None:
        self.first = True
        self._recent.clear()
        self.runs.reset()

    def _smoothed(self, i: int) -> np.ndarray:
        """Belief (6,) at ``self._recent[i]`` given every later frame kept (fixed-lag smoothing)."""
        em = self.bank.emissionprobs
        beta = np.ones(self.alpha.size)
        for j in range(len(self._recent) - 1, i, -1):
            beta = self._T @ (em[:, :, self._recent[j][1]].ravel() * beta)
            beta /= beta.sum()
        g = self._recent[i][0] * beta
        total = g.sum()
        post = (g / total if total > 0 else self._recent[i][0]).reshape(self.alpha.shape).sum(axis=1)
        return _belief6(self.classes, post)

    def step(self, symbol: int, t: float, log_prior6=None) -> SpotterStep:
        if log_prior6 is not None:
            key = tuple(np.round(np.asarray(log_prior6, float), 9))
            if key != self._prior_key:
                self._prior_key = key
                self.set_prior(log_prior6)
        network_step(self.bank.startprobs, self.bank.transmats, self.bank.emissionprobs, self.exit_prob,
                     self.entry, self.alpha, self._new, int(symbol), self.first)
        self.first = False
        self.alpha, self._new = self._new, self.alpha
        model_posterior(self.alpha, self._post)
        belief = _belief6(self.classes, self._post)  # filtered: what is believed now (the interlock)
        self._recent.append((self.alpha.ravel().copy(), int(symbol), t))
        events = []
        if len(self._recent) == self._recent.maxlen:
            _, sym0, t0 = self._recent[0]
            events = self.runs.push(sym0, t0, self._smoothed(0))
        return SpotterStep(belief, self.runs.current, events)

    def flush(self) -> list:
        events = []
        start = 1 if len(self._recent) == self._recent.maxlen else 0
        for i in range(start, len(self._recent)):
            _, sym, t = self._recent[i]
            events += self.runs.push(sym, t, self._smoothed(i))
        self._recent.clear()
        return events + self.runs.flush()


class WindowSpotter:
    """Sliding-window classification of the last ``window_s`` seconds (see module doc).

    A window's label describes its middle frame, so runs are built half a window late, from the
    frame at the middle of each window (the belief of the newest frame still goes out at once).
    """

    def __init__(self, bank, classes, thresholds, fps: float, params: SpotterParams = SpotterParams()):
        self.classes = np.asarray(classes).astype(int)
        self.bank = bank
        self.n = max(2, int(params.window_s * fps))
        self.buf = deque(maxlen=self.n)
        self._times = deque(maxlen=self.n)
        self.runs = _RunTracker(bank, self.classes, thresholds, params, fps)

    def reset(self) -> None:
        self.buf.clear()
        self._times.clear()
        self.runs.reset()

    def step(self, symbol: int, t: float, log_prior6=None) -> SpotterStep:
        self.buf.append(int(symbol))
        self._times.append(float(t))
        # the window's posterior over models (raw log-likelihoods, plus the assembly prior)
        ll = self.bank.score(np.fromiter(self.buf, dtype=np.int64))
        if log_prior6 is not None:
            ll = ll + np.asarray(log_prior6, float)[self.classes]
        z = np.exp(ll - ll.max())
        belief = _belief6(self.classes, z / z.sum())
        events = []
        if len(self.buf) == self.n:
            mid = self.n // 2
            events = self.runs.push(self.buf[mid], self._times[mid], belief)
        return SpotterStep(belief, self.runs.current, events)

    def flush(self) -> list:
        # the frames after the last full window's middle keep its label
        events = []
        if len(self.buf) == self.n:
            belief = np.zeros(6)
            belief[self.runs.current] = 1.0
            for k in range(self.n // 2 + 1, self.n):
                events += self.runs.push(self.buf[k], self._times[k], belief)
        return events + self.runs.flush()
