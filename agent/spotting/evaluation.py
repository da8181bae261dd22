"""Offline decoding of whole sessions with the segmental spotter (training and benchmarks)."""

from __future__ import annotations

import numpy as np

from agent.spotting.segmental import SegmentalSpotter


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


def decode_symbols(spotter: SegmentalSpotter, symbols, times, gun_states=None, motion_states=None) -> list:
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
