"""numba kernel: which arm (worker's left or right) each pixel's geodesic from the head runs down.

No I/O, no validation: call through :func:`agent.perception.arms.arm_sides`.
"""

from __future__ import annotations

from numba import njit

UNDECIDED = 0
LEFT = 1
RIGHT = 2


@njit(cache=True)
def propagate_sides(order, parent, x_mm, y_mm, h_mm, level_mm, r2_mm, ox, oy, ax, ay, dead_mm, side):
    """Label each reached pixel with the side of the torso where its shortest path left it.

    Walking the shortest-path tree from the source in settling order, a pixel inherits its
    parent's side; a pixel whose parent is undecided decides itself once it is below
    ``level_mm`` or farther than ``sqrt(r2_mm)`` horizontally from ``(ox, oy)`` (a worker bent
    over the bench has his shoulders as high as his head), and more than ``dead_mm`` from the
    torso mid-plane: ``LEFT`` if its lateral
    coordinate ``(x - ox) * ax + (y - oy) * ay`` is negative, else ``RIGHT`` (``(ax, ay)`` is the
    unit vector from the left to the right shoulder). Because the path to a hand runs over that
    hand's shoulder and arm, the label follows the arm even when the hands cross or touch.

    Parameters
    ----------
    order : (n,) int32 flat indices in settling order (parents come before children).
    parent : (H * W,) int32 predecessor flat index, -1 at the source.
    x_mm, y_mm, h_mm : (H * W,) int32 cell coordinates.
    level_mm, r2_mm, ox, oy, ax, ay, dead_mm : float, see above.
    side : (H * W,) int8 out, written only at ``order`` pixels.
    """
    n = order.shape[0]
    for i in range(n):
        node = order[i]
        p = parent[node]
        s = UNDECIDED
        if p >= 0:
            s = side[p]
        if s == UNDECIDED:
            dx = x_mm[node] - ox
            dy = y_mm[node] - oy
            if h_mm[node] >= level_mm and dx * dx + dy * dy <= r2_mm:
                side[node] = s
                continue
            lat = dx * ax + dy * ay
            if lat < -dead_mm:
                s = LEFT
            elif lat > dead_mm:
                s = RIGHT
        side[node] = s
