"""Head top (paper IV-A 1) and the worker's upright head height (is he bent over?)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from agent.perception.blobs import label_pixels, top_threshold_values
from agent.perception.params import PerceptionParams
from agent.perception.scene import BodyPixels, CellFrame
from agent.perception.segment import UpperBody


@dataclass(frozen=True)
class HeadTop:
    """The head-top blob and its point."""

    area_m2: float
    src: int  # flat index of the head pixel: the blob's pixel nearest its centroid
    point_m: np.ndarray  # (3,) cell point of that pixel

    def px(self, width: int) -> tuple[int, int]:
        return (self.src % width, self.src // width)

    def confidence(self, p: PerceptionParams) -> float:
        return float(min(1.0, self.area_m2 / (2 * p.head_min_area_m2)))


def head_top(body: UpperBody, px: BodyPixels, cell: CellFrame, p: PerceptionParams) -> HeadTop | str:
    """The largest blob among the highest body pixels on the worker's side, or why there is none.

    Only the worker's side of the cell is searched: the robot's claws and arms reach into the
    workspace and may stand higher than a bent-over worker's head. Whether the blob can be a
    head is for :data:`plausibility.HEAD_CHECKS`.
    """
    h, w = cell.shape
    on_worker_side = px.y_mm <= cell.head_max_y_mm
    if not on_worker_side.any():
        return "no upper-body pixels on the worker's side"
    # the same histogram threshold as on an image of these candidates, from their heights alone
    h_lo, h_hi = cell.height_range_mm
    thr, _ = top_threshold_values(px.z_mm[on_worker_side], h_lo, h_hi, p.head_top_fraction)
    is_top = on_worker_side & (px.z_mm >= thr)
    top_idx = px.index[is_top]
    top_lab, n_top = label_pixels(top_idx, (h, w))
    head_area = np.bincount(top_lab, weights=px.area_m2[is_top], minlength=n_top + 1)
    k = int(np.argmax(head_area))
    hpix = top_idx[top_lab == k]
    if k == 0 or hpix.size == 0:
        return "no head-sized blob among the highest pixels"
    hu, hv = hpix % w, hpix // w
    cu, cv = hu.mean(), hv.mean()
    src = int(hpix[np.argmin((hu - cu) ** 2 + (hv - cv) ** 2)])
    point = np.array([body.x_mm.flat[src], body.y_mm.flat[src], body.h_mm.flat[src]], np.float64) / 1000.0
    return HeadTop(float(head_area[k]), src, point)


class UprightHeight:
    """The worker's head-top heights over the last frames, to tell bent over from upright.

    His upright height is a high percentile of them (as agent/features.py measures the stature),
    so a minority of bent frames does not lower it.
    """

    def __init__(self, p: PerceptionParams):
        self.p = p
        self._z = np.full(p.head_ref_window_frames, math.nan)
        self.reset()

    def reset(self) -> None:
        self._n = 0
        self._i = 0

    def is_bent_over(self, z_m: float) -> bool:
        return is_bent_over(self._z[: self._n], z_m, self.p)

    def stature_m(self, z_m: float) -> float:
        """His stature: the upright height, or, before there is one, the head top ``z_m`` now."""
        ref = self.reference_m()
        return z_m if ref is None else ref

    def reference_m(self) -> float | None:
        """His upright height, or None before ``head_ref_min_frames`` frames (no reference yet):
        the frame loop computes it once and asks both questions of it."""
        n = self._n
        if n < self.p.head_ref_min_frames:
            return None
        return upright_height(self._z[:n], self.p)

    def add(self, z_m: float) -> None:
        self._z[self._i] = z_m
        self._i = (self._i + 1) % self._z.size
        self._n = min(self._n + 1, self._z.size)


def is_bent_over(head_z_m: np.ndarray, z_m: float, p: PerceptionParams) -> bool:
    """True if a head top at height ``z_m`` (m) is more than ``p.bent_head_drop_m`` below the
    ``p.head_ref_percentile`` percentile of ``head_z_m`` (the worker's last head-top heights, any
    order); False with fewer than ``p.head_ref_min_frames`` of them (no reference yet)."""
    if head_z_m.shape[0] < p.head_ref_min_frames:
        return False
    return bool(z_m < upright_height(head_z_m, p) - p.bent_head_drop_m)


def upright_height(head_z_m: np.ndarray, p: PerceptionParams) -> float:
    """The ``p.head_ref_percentile`` percentile of the head-top heights ``head_z_m`` (non-empty)."""
    n = head_z_m.shape[0]
    # the nearest-rank order statistic: np.percentile costs ~40 us per call, this ~3 us
    k = int(round(p.head_ref_percentile / 100.0 * (n - 1)))
    return float(np.partition(head_z_m, k)[k])
