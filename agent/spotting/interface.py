"""What every spotter gives the runtime: a per-frame step, a flush at the end of the stream."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from agent.records import N_GESTURES, NO_GESTURE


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
    #: the decoder scored the span with the gun's decided states through its end (the segmental
    #: spotter's gun model): the IMU's word is already in the label
    gun_decoded: bool = False

    def to_dict(self) -> dict:
        return {
            "label": self.label,
            "t_start": round(self.t_start, 3),
            "t_end": round(self.t_end, 3),
            "score": round(float(self.score), 4),
            "margin": round(float(self.margin), 4),
            "n_frames": self.n_frames,
        }


@dataclass
class SpotterStep:
    """One frame's answer of a spotter."""

    posterior: np.ndarray  # (6,) belief over none, G1..G5 at this frame
    label: int  # the gesture the spotter is in at this frame (0 = none)
    events: list  # GestureEvents finished at this frame


@dataclass(frozen=True)
class SpotterParams:
    """Tunables of the frame-level spotters (stored in the model manifest, set at training)."""

    switch_posterior: float = 0.5  # a new label must reach this belief ...
    confirm_frames: int = 2  # ... for this many consecutive frames
    min_gesture_s: float = 0.5  # shorter runs are dropped
    window_s: float = 1.6  # WindowSpotter's window
    lag_frames: int = (
        12  # NetworkSpotter: runs use beliefs smoothed over this many later frames (0.8 s at 15 fps)
    )
    null_after_gesture: float = 0.5  # NetworkSpotter: share of gesture exits that enter the null model
    buffer_s: float = 12.0  # longest gesture kept for scoring


@runtime_checkable
class Spotter(Protocol):
    """A continuous recogniser of the symbol stream (segmental, network or window).

    ``step`` takes one frame's symbol, time and the assembly machine's (6,) log-prior over
    none, G1..G5 (None: flat) and returns that frame's belief and the gestures finished;
    ``flush`` ends the stream and returns the gestures still open; ``current`` is the label of
    the gesture in progress (0: none), which the runtime reports per frame.
    """

    @property
    def current(self) -> int: ...

    def step(self, symbol: int, t: float, log_prior6=None) -> SpotterStep: ...

    def flush(self) -> list[GestureEvent]: ...

    def reset(self) -> None: ...


def belief_over_labels(classes, post_models: np.ndarray) -> np.ndarray:
    """(6,) belief over none, G1..G5 from a belief over the spotter's models (fillers: none; a
    gesture added to the model, outside the assembly, is none of G1..G5 either)."""
    out = np.zeros(N_GESTURES + 1)
    for i, c in enumerate(classes):
        out[int(c) if int(c) <= N_GESTURES else NO_GESTURE] += post_models[i]
    return out


def prior_index(classes) -> np.ndarray:
    """Where each model's label reads the assembly's (6,) prior over none, G1..G5: a gesture
    added to the model, outside the assembly, reads none's."""
    c = np.asarray(classes, int)
    return np.where(c > N_GESTURES, NO_GESTURE, c)


__all__ = ["GestureEvent", "Spotter", "SpotterParams", "SpotterStep", "belief_over_labels", "prior_index"]
