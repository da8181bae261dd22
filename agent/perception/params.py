"""Every tunable of the perceiver, in one frozen dataclass.

:class:`PerceptionParams` holds them with their units in their names; the comment above each
field says why it has its value. ``PerceptionParams.from_config(cfg)`` takes the values the cell
config (``cfg.perception``) sets and the defaults below for the rest. A variant (an ablation of
tools/bench_perception.py, a test) is ``dataclasses.replace(params, field=value)``; the result
is validated like the original.

The corrective rules have a boolean switch each (``hand_core``, ``hand_core_step_edges``,
``behind_head_limit``, ``bent_over_step``, ``short_arm_rule``, ``velocity_gate``,
``penalised_jumps``): the benchmark's ablation rows turn them off one at a time. Three
candidates, ``upright_step``, ``hand_band`` and ``climb_sides``, are off; their rows turn them
on. Values were chosen on the virtual cell with tools/bench_perception.py;
docs/decisions/perception-*.md say why.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

HAND_STRATEGIES = ("per_side", "paper")
#: The lengths of the body (m, and max_jump_mm) that scale with the worker's stature; the rest
#: are the cell's (parts, the gun, the bench) or the camera's and do not.
BODY_LENGTHS = (
    "head_to_shoulder_drop_m",
    "shoulder_radius_m",
    "jump_zone_radius_m",
    "max_jump_mm",
    "bent_head_drop_m",
    "side_below_shoulder_m",
    "side_radius_m",
    "side_dead_zone_m",
    "hand_max_behind_head_m",
    "hand_core_edge_mm",
    "hand_band_m",
    "hand_band_radius_m",
)


def _f(
    default: Any,
    lo: float | None = None,
    hi: float | None = None,
    *,
    lo_open: bool = False,
    hi_open: bool = False,
):
    """A field with its bounds (None = unbounded on that side); checked in ``__post_init__``."""
    return field(default=default, metadata={"lo": lo, "hi": hi, "lo_open": lo_open, "hi_open": hi_open})


@dataclass(frozen=True)
class PerceptionParams:
    """The perceiver's tunables (lengths in m or mm, areas in m^2 as named); see docs/perception.md."""

    # ---- upper body (segmentation)
    #: A depth step larger than this (mm) between neighbours is no body surface (the paper's cut).
    jump_limit_mm: int = _f(60, 1)
    #: A body pixel needs this many of its 8 neighbours in the mask within the jump limit: drops
    #: flying pixels and speckle but keeps 2-pixel-wide fingers and edges.
    support_min_neighbours: int = _f(2, 0, 8)
    #: The body ends this far beyond the claws' take points (towards the robot): beyond are the
    #: claws and the robot's arm, which, touching a hand, would extend its geodesic.
    reach_beyond_claws_m: float = _f(0.0, 0.0)
    #: The parts box's walls, widened and raised by this, are no body (a hand putting a part in
    #: the box would otherwise continue geodesically into the walls).
    box_wall_margin_m: float = _f(0.02, 0.0)
    #: ... nor its bottom up to this height above it.
    box_floor_margin_m: float = _f(0.03, 0.0)
    #: Less upper body than this (summed pixel footprints) is nobody.
    body_min_area_m2: float = _f(0.02, 0.0)

    # ---- head top (paper IV-A 1)
    #: Share of the highest upper-body pixels the head-top blob is searched in (the paper's 10 %).
    head_top_fraction: float = _f(0.10, 0.0, 1.0, lo_open=True)
    #: A head top from above covers at least this; speckle and claw tips are smaller.
    head_min_area_m2: float = _f(0.0015, 0.0)
    #: ... and at most this; a wider top is a flat object (a board, a box lid) at head height.
    head_max_area_m2: float = _f(0.05, 0.0)
    #: A bent-over worker's head top still clears the bench by this.
    head_min_above_bench_m: float = _f(0.25)
    #: The head is searched only this far beyond the bench's worker-side edge: the robot's claws
    #: and arm, which can stand higher than a bent head, are farther.
    head_max_over_bench_m: float = _f(0.36)
    #: The surface reached from the head top must cover this: head and shoulders are ~0.12 m^2,
    #: a robot arm reaching in ~0.03 m^2.
    worker_min_area_m2: float = _f(0.06, 0.0)

    # ---- shoulders and torso angle (paper IV-A 1)
    #: Anatomical drop from the head top to the shoulder level.
    head_to_shoulder_drop_m: float = _f(0.25, 0.0, lo_open=True)
    #: The shoulder band is this thick on either side of the shoulder level ...
    shoulder_band_half_m: float = _f(0.035, 0.0, lo_open=True)
    #: ... and within this horizontal radius of the head top.
    shoulder_radius_m: float = _f(0.32, 0.0, lo_open=True)
    #: A smaller band than this gives no torso angle.
    shoulder_min_area_m2: float = _f(0.004, 0.0)

    # ---- geodesics from the head top (paper IV-A 2-3)
    #: In-plane cost per pixel step added to |delta depth| (0 = the paper's weights): makes flat
    #: regions cost their length.
    step_weight_mm_per_px: int = _f(0, 0)
    #: Depth steps above the jump limit up to max_jump_mm stay in the graph, jump_penalty_mm
    #: dearer: an arm hanging under the shoulder is seen only as a forearm far below it, and cut
    #: it would leave the hand unreachable.
    penalised_jumps: bool = _f(True)
    max_jump_mm: int = _f(400, 0)
    jump_penalty_mm: int = _f(500, 0)
    #: ... only within this radius of the head top, where the body's own depth edges are; farther
    #: out a jump leads to a tool, a part or the box.
    jump_zone_radius_m: float = _f(0.30, 0.0)
    #: When bent over (head top bent_head_drop_m below his upright height), the geodesics get an
    #: in-plane step (bent_step_px_footprints): the flat arms then are no plateau and the
    #: far end of the arm is the hand again.
    bent_over_step: bool = _f(True)
    #: The same step upright: a forearm level with its elbow, or a hand raised to a claw, is
    #: otherwise a plateau whose settling order is noise, and the far blob lands on the elbow
    #: sticking out. The far blob is then the hand's far end, so the hand point needs hand_band.
    #: Off until the models are trained on it (docs/decisions/perception-upright-step.md).
    upright_step: bool = _f(False)
    #: With path length counted (either step), which arm a pixel hangs from is taken from the
    #: geodesics of the paper's |delta depth| weights, the torso's depth jumps at their depth
    #: step alone (no penalty), and the distances from the stepped ones. Where the hands touch,
    #: the stepped geodesics of the arm with the shorter way there run on over the other hand
    #: and what it holds (the gun in G4), which then pass for that arm's hand; the other arm
    #: gets there with less climbing. With the penalty an upper arm seen across the shoulder's
    #: depth edge is reached more cheaply over the other arm's hand, and the whole arm changes
    #: sides. Off: the stepped geodesics' sides (docs/decisions/perception-upright-step.md).
    climb_sides: bool = _f(False)
    #: The bent-over step is this many pixel footprints (mm), taken at the arms' height
    #: bent_arm_above_bench_m over the bench from the camera model: one footprint weighs a pixel
    #: step like a depth step of its own length, at any camera height, pose and resolution.
    bent_step_px_footprints: float = _f(1.0, 0.0, lo_open=True)
    bent_arm_above_bench_m: float = _f(0.15, 0.0)
    bent_head_drop_m: float = _f(0.04, 0.0)
    #: The upright height is this percentile of the head-top heights of the last
    #: head_ref_window_frames frames (as agent/features.py measures the stature) ...
    head_ref_percentile: float = _f(90.0, 0.0, 100.0)
    head_ref_window_frames: int = _f(300, 1)
    #: ... and there is none before head_ref_min_frames frames.
    head_ref_min_frames: int = _f(30, 1)

    # ---- body scale: the body's lengths follow the worker's stature
    #: The body's lengths (BODY_LENGTHS) are set for a worker whose upright head top is at
    #: reference_head_height_m; each frame they are scaled by his own upright head-top height
    #: (his stature, as agent/features.py measures it) over it: the body's segment lengths are
    #: close to fixed fractions of stature (docs/perception.md, "Body scale"). The reference is
    #: the mean upright head-top height of workcell-7's workers (1.56-1.78 m), the lengths'
    #: tuning set.
    body_scale: bool = _f(True)
    reference_head_height_m: float = _f(1.63, 0.0, lo_open=True)
    #: The scale is clipped to this range (head tops 1.30-2.04 m): beyond it is a bent-over
    #: first frame or no worker.
    body_scale_min: float = _f(0.8, 0.0, 1.0, lo_open=True)
    body_scale_max: float = _f(1.25, 1.0)

    # ---- arm sides (which arm each geodesic came down)
    #: A geodesic belongs to an arm once it is this far below the shoulder level ...
    side_below_shoulder_m: float = _f(0.06)
    #: ... or this far horizontally from the shoulders' centre (bent over the bench) ...
    side_radius_m: float = _f(0.22, 0.0)
    #: ... and this far to the side of the torso's mid-plane.
    side_dead_zone_m: float = _f(0.07, 0.0)

    # ---- hand search region
    #: Hands are searched only where a disc of hand_core_radius_m fits in the body (an
    #: opening): what a hand holds or touches is thinner than a hand and joins it without a depth
    #: jump; unopened, its far end would be the arm's farthest pixel.
    hand_core: bool = _f(True)
    hand_core_radius_m: float = _f(0.034, 0.0, lo_open=True)
    #: For the opening, beyond the image border is body, not its edge: a hand the field of view
    #: cuts is as wide as it is, and would otherwise lose its core at the border.
    hand_core_border_inside: bool = _f(True)
    #: For the opening, a step up of more than hand_core_edge_mm from a pixel lower than
    #: hand_core_edge_low_m above the bench is an edge: the gun on the bench beside a forearm
    #: would otherwise widen the forearm enough for the disc.
    #: The step must be larger than the one from a hand resting on the bench up to its own
    #: wrist and forearm, a body length: a tall worker's thicker forearm otherwise makes his
    #: resting hand the low side of an edge, and the hand loses its core.
    hand_core_step_edges: bool = _f(True)
    hand_core_edge_mm: float = _f(60.0, 0.0, lo_open=True)
    hand_core_edge_low_m: float = _f(0.09)
    #: Hands are not searched more than hand_max_behind_head_m behind the head top along the
    #: torso's forward axis: the low end of a leaning back is as far geodesically as a hand.
    behind_head_limit: bool = _f(True)
    hand_max_behind_head_m: float = _f(0.15)

    # ---- hand candidates (paper IV-A 3)
    #: Share of the search region, the geodesically farthest, that hands are taken from.
    hand_far_fraction: float = _f(0.06, 0.0, 1.0, lo_open=True)
    #: "per_side": the largest far blob of each arm; "paper": the two largest far blobs.
    hand_strategy: str = _f("per_side")
    #: "paper": one blob with this share of its pixels on each arm is both hands touching.
    merged_side_share: float = _f(0.25, 0.0, 1.0)
    #: Hand point = the mean of this farthest share of the blob (1 = its centroid, like the truth).
    hand_tip_fraction: float = _f(1.0, 0.0, 1.0, lo_open=True)
    #: Hand point = the centroid of the arm's pixels in the search region that are within
    #: hand_band_m along the body of the blob's farthest pixel and within hand_band_radius_m of
    #: the blob's centre: with in-plane steps the far blob is the end of the hand, and the hand
    #: is the last hand length of the arm (0.108 x stature, docs/perception.md "Body scale").
    hand_band: bool = _f(False)
    hand_band_m: float = _f(0.12, 0.0, lo_open=True)
    hand_band_radius_m: float = _f(0.15, 0.0, lo_open=True)
    #: A hand blob covers at least this (a hand from above is ~0.008 m^2) ...
    hand_min_area_m2: float = _f(0.001, 0.0)
    #: ... and gets confidence 1 at this.
    hand_full_area_m2: float = _f(0.004, 0.0, lo_open=True)

    # ---- plausibility of the hands
    #: A hand geodesically nearer the head than hand_min_geodesic_share of the other hand is no
    #: arm's end (an arm crossing under the head) and is reported not found.
    short_arm_rule: bool = _f(True)
    hand_min_geodesic_share: float = _f(0.75, 0.0, 1.0, lo_open=True, hi_open=True)

    # ---- hand tracks
    #: A hand farther than hand_gate_m from its track's constant-velocity prediction is searched
    #: again near the prediction (hands move up to ~0.1 m per frame at 15 fps) ...
    velocity_gate: bool = _f(True)
    hand_gate_m: float = _f(0.12, 0.0, lo_open=True)
    #: ... for at most this many frames in a row, then the frame's own choice is taken.
    hand_gate_max_frames: int = _f(5, 0)
    #: A track's velocity = this share of the previous one + the rest of the last step's.
    hand_velocity_smoothing: float = _f(0.5, 0.0, 1.0)
    #: The arms' labels decide left and right: the track never swaps them. Off, left and right
    #: are swapped when that matches the previous frame better by swap_margin_m; out of
    #: workcell-7 (a tilted camera, a random cell) such a swap, made while the hands touch, was
    #: then kept by every later frame (docs/decisions/perception-body-scale.md).
    arm_labels_decide: bool = _f(True)
    swap_margin_m: float = _f(0.05, 0.0)
    #: Tracks (and the upright height) older than this are forgotten: a new session.
    track_max_gap_s: float = _f(0.5, 0.0, lo_open=True)

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            _check(f, getattr(self, f.name))
        if self.hand_strategy not in HAND_STRATEGIES:
            raise ValueError(
                f"perception.hand_strategy: must be one of {', '.join(HAND_STRATEGIES)}, got {self.hand_strategy!r}"
            )

    @classmethod
    def from_config(cls, cfg) -> PerceptionParams:
        """The cell config's perception values (a ``CellConfig`` or its ``PerceptionConfig``),
        the defaults above for the rest; a config key that is no parameter is an error."""
        pc = getattr(cfg, "perception", cfg)
        if not dataclasses.is_dataclass(pc):
            raise ValueError(
                f"perception: must be a CellConfig or a PerceptionConfig, got {type(pc).__name__}"
            )
        names = {f.name for f in dataclasses.fields(cls)}
        values = {}
        for f in dataclasses.fields(pc):
            if f.name not in names:
                raise ValueError(f"perception.{f.name}: not a perception parameter")
            values[f.name] = getattr(pc, f.name)
        return cls(**values)

    def body_scale_of(self, head_height_m: float) -> float:
        """The scale of the body's lengths for a worker whose upright head top is at ``head_height_m``
        (1 with body_scale off)."""
        if not self.body_scale or not math.isfinite(head_height_m):
            return 1.0
        return min(
            self.body_scale_max, max(self.body_scale_min, head_height_m / self.reference_head_height_m)
        )

    def scaled(self, scale: float) -> PerceptionParams:
        """These parameters with the BODY_LENGTHS times ``scale`` (a worker ``scale`` times the
        reference stature)."""
        if scale == 1.0:
            return self
        values: dict[str, Any] = {}
        for name in BODY_LENGTHS:
            v = getattr(self, name)
            values[name] = int(round(v * scale)) if isinstance(v, int) else v * scale
        return dataclasses.replace(self, **values)

    @property
    def geodesic_jumps_mm(self) -> tuple[int, int]:
        """(max_jump_mm, jump_penalty_mm) as the geodesic kernel takes them: (0, 0) = jumps cut."""
        return (self.max_jump_mm, self.jump_penalty_mm) if self.penalised_jumps else (0, 0)


def _check(f: dataclasses.Field, v: Any) -> None:
    name = f"perception.{f.name}"
    default = f.default
    if isinstance(default, bool):
        if not isinstance(v, bool):
            raise ValueError(f"{name}: must be true or false, got {v!r}")
        return
    if isinstance(default, str):
        if not isinstance(v, str):
            raise ValueError(f"{name}: must be a string, got {v!r}")
        return
    if isinstance(default, int):
        if isinstance(v, bool) or not isinstance(v, int):
            raise ValueError(f"{name}: must be an integer, got {v!r}")
    elif isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ValueError(f"{name}: must be a number, got {v!r}")
    elif not math.isfinite(v):
        raise ValueError(f"{name}: must be finite, got {v!r}")
    m = f.metadata
    lo, hi = m["lo"], m["hi"]
    below = lo is not None and (v <= lo if m["lo_open"] else v < lo)
    above = hi is not None and (v >= hi if m["hi_open"] else v > hi)
    if below or above:
        left = "(" if m["lo_open"] else "["
        right = ")" if m["hi_open"] else "]"
        lo_s = "-inf" if lo is None else f"{lo:g}"
        hi_s = "inf" if hi is None else f"{hi:g}"
        raise ValueError(f"{name}: must be within {left}{lo_s}, {hi_s}{right}, got {v!r}")
