"""The network spotter: the gesture HMMs and a null (filler) HMM joined into one network.

The network is filtered forward frame by frame (agent.spotting.network_kernels). The posterior
mass of each model is the current belief, so a take (G1/G2) is believed while the hand is still
on its way; the assembly state machine's prior weights the model entries. Runs are built from
beliefs smoothed over ``lag_frames`` later frames (fixed-lag smoothing), see
:class:`agent.spotting.runs.RunTracker`.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from agent.records import NO_GESTURE
from agent.spotting.interface import SpotterParams, SpotterStep, belief_over_labels, prior_index
from agent.spotting.network_kernels import model_posterior, network_step
from agent.spotting.runs import RunTracker


class NetworkSpotter:
    """Online forward filtering of the gesture+null HMM network (agent.spotting.network).

    Parameters
    ----------
    bank : agent.recognition.hmm.HMMBank with one model per class in ``classes``
    classes : (n_models,) labels, must include 0 (the null model)
    mean_frames : (n_models,) mean span of each class in frames (sets the exit probabilities)
    thresholds : dict label -> per-frame log-likelihood floor for null rejection
    """

    def __init__(
        self, bank, classes, mean_frames, thresholds, fps: float, params: SpotterParams = SpotterParams()
    ):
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
        self.runs = RunTracker(bank, self.classes, thresholds, params, fps)
        self.lag = int(params.lag_frames)
        self._recent: deque = deque(maxlen=self.lag + 1)  # (flat alpha, symbol, t) of the last frames
        self._prior_key: tuple | None = None
        self.set_prior(None)

    def set_prior(self, log_prior6) -> None:
        """Entry weights from a (6,) log-prior over none, G1..G5 (None = flat).

        A gesture ends into the null model or straight into another gesture; the prior only
        weights which gesture comes next, never forbids one.
        """
        w = np.ones(self.n_models)
        if log_prior6 is not None:
            lp = np.asarray(log_prior6, float)
            w = np.exp(lp[prior_index(self.classes)] - lp.max())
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

    @property
    def current(self) -> int:
        """The label of the run in progress (0: none)."""
        return self.runs.current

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
        return belief_over_labels(self.classes, post)

    def step(self, symbol: int, t: float, log_prior6=None) -> SpotterStep:
        if log_prior6 is not None:
            key = tuple(np.round(np.asarray(log_prior6, float), 9))
            if key != self._prior_key:
                self._prior_key = key
                self.set_prior(log_prior6)
        network_step(
            self.bank.startprobs,
            self.bank.transmats,
            self.bank.emissionprobs,
            self.exit_prob,
            self.entry,
            self.alpha,
            self._new,
            int(symbol),
            self.first,
        )
        self.first = False
        self.alpha, self._new = self._new, self.alpha
        model_posterior(self.alpha, self._post)
        belief = belief_over_labels(
            self.classes, self._post
        )  # filtered: what is believed now (the interlock)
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
