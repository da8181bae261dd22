"""Perception tunables that the cell config (``PerceptionConfig``) does not have (yet).

Kept here, in one place, with units in their names, until they move into ``agent/config.py``
(see docs/perception.md, "Tunables not in the config"). Values were chosen on the virtual cell
(tools/bench_perception.py) and anatomical considerations; the reasons sit next to each.
"""

#: A pixel of the upper body needs this many of its 8 neighbours in the mask within the jump
#: limit of its own depth; drops flying pixels and speckle but keeps 2-pixel-wide fingers/edges.
SUPPORT_MIN_NEIGHBOURS = 2

#: The upper body ends this far (m) beyond the claws' take points along y (towards the robot):
#: beyond is the claws' body and the robot's arm, which reach into the workspace box and, touching
#: a hand, would extend its geodesic. 0 did better than 0.02 and 0.05 on the virtual cell (the
#: claw's body joined the hand blob).
REACH_BEYOND_CLAWS_M = 0.0

#: Fewer upper-body pixels than this area (m^2, summed pixel footprints) = nobody there.
BODY_MIN_AREA_M2 = 0.02

#: The surface reached from the head top (geodesically) must cover at least this area (m^2):
#: head and shoulders from above are ~0.12 m^2; a robot arm reaching in is ~0.03 m^2.
WORKER_MIN_AREA_M2 = 0.06

#: The head-top blob must cover at least this area (m^2): a head seen from above is ~0.03 m^2,
#: its top 10 % of the upper body a few 0.001 m^2; speckle and claw tips are smaller.
HEAD_MIN_AREA_M2 = 0.0015
#: ... and at most this area (m^2): a whole head from above is ~0.03 m^2; a wider top is a flat
#: object (a board, a box lid) at head height.
HEAD_MAX_AREA_M2 = 0.05

#: The head top must be at least this far above the bench (a bent-over worker still clears it).
HEAD_MIN_ABOVE_BENCH_M = 0.25

#: The head is searched only up to this far beyond the bench's worker-side edge (towards the
#: robot): a worker leaning over the bench (G5 into the box) reaches ~0.26 m in the virtual cell;
#: the robot's claws and arm, which can stand higher than a bent head, are farther.
HEAD_MAX_OVER_BENCH_M = 0.36

#: Shoulder band: pixels within this half-thickness (m) of the shoulder level ...
SHOULDER_BAND_HALF_M = 0.035
#: ... and within this horizontal radius (m) of the head top.
SHOULDER_RADIUS_M = 0.32
#: Fewer band pixels than this area (m^2) = torso angle not measured.
SHOULDER_MIN_AREA_M2 = 0.004

#: A geodesic is attributed to an arm once it is this far below the shoulder level (m) ...
SIDE_BELOW_SHOULDER_M = 0.06
#: ... or this far (m) horizontally from the shoulders' centre (a worker bent over the bench) ...
SIDE_RADIUS_M = 0.22
#: ... and this far (m) to the side of the torso's mid-plane.
SIDE_DEAD_ZONE_M = 0.07

#: A hand blob must cover at least this area (m^2); a hand from above is ~0.008 m^2.
HAND_MIN_AREA_M2 = 0.001
#: Area (m^2) at which a hand blob gets confidence 1.
HAND_FULL_AREA_M2 = 0.004

#: Hands are searched only among the upper-body pixels that a disc of this radius (m), lying in
#: the body (pixels without a reading count as body), covers: a morphological opening. What a
#: hand holds or touches joins its blob without a depth jump and is thinner than a hand or a
#: forearm (virtual cell: held parts 4 cm across, the assembly 5.6 cm, the gun 5.2 cm; a hand
#: 8.6 cm, a forearm 7.2 cm), so the opening drops it and the farthest pixels stay on the hand.
#: Sharp optimum on the virtual cell at 320x240 (6-7 mm per pixel at arm depth): 0.030 keeps the
#: assembly's centre line, 0.038 loses hands seen foreshortened (docs/perception.md). 0 disables.
HAND_CORE_RADIUS_M = 0.034

#: For that opening, a step of more than this (mm) up from a body pixel to a 4-neighbour is an
#: edge of the body too: the gun lying on the bench touches a forearm reaching over it to the
#: right claw, 6-10 cm higher, and together they are wide enough for the disc where the forearm
#: alone is not; the hand was then found at their junction (virtual cell: 21-38 % of the frames
#: with a hand at the right claw more than 8 cm off). 30-45 mm also cut a resting hand from its
#: higher wrist; 50-70 mm were alike, 60 best (docs/perception.md). 0 disables.
HAND_CORE_EDGE_MM = 60.0
#: ... only from pixels less than this (m) above the bench: what lies on it (the gun's top is
#: 0.072 m up); a hand holding the gun in the air has the gun's body above it and would lose its
#: core (G4: 10 % of right hands off at any height, 4 % with this limit).
HAND_CORE_EDGE_LOW_M = 0.09

#: Hands are searched only up to this far (m) behind the head top along the torso's forward
#: axis: the back of a leaning torso slopes down away from the head, and its low end is
#: geodesically as far as a hand. In the virtual cell a hand is never more than 0.10 m behind.
HAND_MAX_BEHIND_HEAD_M = 0.15

#: Hand point = mean 3-D point of the geodesically farthest share of the hand blob:
#: 1.0 = the blob's centroid, -> 0 = its single farthest pixel (see docs/perception.md).
HAND_TIP_FRACTION = 1.0

#: "per_side": farthest pixels of each arm separately (default, see docs/perception.md);
#: "paper": the two largest blobs among the farthest pixels of the whole body.
HAND_STRATEGY = "per_side"

#: "paper" strategy: a single far blob with at least this share of its arm-labelled pixels on
#: each arm is both hands touching (reported for both, each from its own arm's pixels).
MERGED_SIDE_SHARE = 0.25

#: Gate on each hand's track: a hand found farther than this (m, horizontally) from where the
#: arm's previous hand, moved at its velocity, should be is searched again within this radius of
#: the prediction. Hands move up to ~1.5 m/s in the virtual cell (0.1 m per frame at 15 fps).
HAND_GATE_M = 0.12
#: ... for at most this many frames in a row; then the frame's own choice is taken.
HAND_GATE_MAX_FRAMES = 5
#: Velocity of a track = this share of the previous velocity + the rest of the last step's.
HAND_VELOCITY_SMOOTHING = 0.5

#: Bent over: a head top more than BENT_HEAD_DROP_M (m) below the worker's upright head height
#: (the HEAD_REF_PERCENTILE percentile of the head-top heights of the last HEAD_REF_WINDOW_FRAMES
#: frames, as agent/features.py measures the stature; at least HEAD_REF_MIN_FRAMES of them) gets
#: its geodesics with an in-plane step of BENT_STEP_WEIGHT_MM_PER_PX mm per pixel (0 disables).
#: Bent over the parts box (G5) the arms lie nearly flat and cross under the head: with
#: |delta depth| weights the arms and hands are one plateau and the "farthest" pixels are a low
#: elbow or the end of the arm that disappears under the head; the step makes the path length
#: count, so the far end of the arm is the hand again. Only there: upright, the step costs the
#: median (with_step_weight in the benchmark: 1.87 -> 2.16 cm). Virtual cell (7 bench sessions):
#: hands more than 8 cm off in G5 40 -> 28 %, overall p95 9.56 -> 8.67 cm; drops of 0.03-0.05 m,
#: steps of 5-7 mm/px, percentiles 75-97 and windows of 150-300 frames gave 8.62-8.70 cm.
BENT_HEAD_DROP_M = 0.04
BENT_STEP_WEIGHT_MM_PER_PX = 6
HEAD_REF_WINDOW_FRAMES = 300
HEAD_REF_PERCENTILE = 90.0
HEAD_REF_MIN_FRAMES = 30

#: A hand whose blob is geodesically nearer the head top than this share of the other hand's
#: (mean distances of the blobs) is no arm's end and is reported not found (0 disables; see
#: perceiver.shorter_arm); the gate may still find it again near its track's prediction.
#: Bent over the box with the part in both hands (G5), the right forearm crosses under the head
#: and is reached from the head's edge as if it were the left arm; the right arm's farthest
#: pixels are then its start on the shoulder, 20-60 cm from the hand. Virtual cell (7 bench
#: sessions): hands less than 6 cm off have a share of 0.76 or more (0.84 at the 1st
#: percentile), those more than 20 cm off a median of 0.55. At 0.75 the rule fires on 216 hands
#: (181 in G5); the gate finds 79 again (26 right, 53 still wrong); of the 137 left not found,
#: 136 were more than 8 cm off. Overall p95 8.68 -> 7.85 cm, missed 0.08 -> 1.11 %; 0.65 / 0.70
#: / 0.80 / 0.85 gave 8.09 / 7.94 / 7.84 / 7.76 cm with 0.7 / 0.9 / 1.2 / 1.6 % missed (0.85
#: drops correct hands in G2 and G3). Searching a dropped hand again among the other arm's far
#: pixels found 80 of 114 but unsettled the tracks (p95 7.9-10 cm by setting): not kept.
HAND_MIN_GEODESIC_SHARE = 0.75

#: Relabel left/right only when swapping matches the previous frame better by this much (m).
SWAP_MARGIN_M = 0.05
#: Tracks older than this (s) are forgotten.
TRACK_MAX_GAP_S = 0.5

#: Depth steps above the jump limit but at most MAX_JUMP_MM stay in the graph, JUMP_PENALTY_MM
#: dearer: from above, an arm whose upper arm hangs under the shoulder is seen only as a forearm
#: starting ~0.2 m below the shoulder surface; cut, the hand is unreachable (paper's rule: set
#: MAX_JUMP_MM <= jump_limit_mm).
MAX_JUMP_MM = 400
JUMP_PENALTY_MM = 500
#: ... and only within this horizontal radius (m) of the head top: the body's own depth edges
#: (shoulder over forearm) are near the torso; farther out a jump leads to a tool or part in the
#: hand, the box or the gun at rest, which must not become the "farthest" pixels.
JUMP_ZONE_RADIUS_M = 0.30

#: The parts box (cfg.box) is a fixture, not the worker: its walls, widened and raised by
#: BOX_WALL_MARGIN_M, and its bottom up to BOX_FLOOR_MARGIN_M are left out of the upper body
#: (a hand putting the hose in the box would otherwise continue geodesically into the walls).
BOX_WALL_MARGIN_M = 0.02
BOX_FLOOR_MARGIN_M = 0.03
