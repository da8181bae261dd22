"""The calibrated config and its report: residuals per quantity, what was taught, what is missing.

:func:`calibrated_config` builds a new config mapping from the prior one and the fits; it never
touches a file. A fixture neither located nor taught is refused by name (a stale take point moves
the interlock's target: the issue's 3 cm), unless the caller explicitly keeps the prior's.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from agent.commissioning.errors import CommissioningError
from agent.commissioning.fixtures import FIXTURES, FixtureFit, locate_fixtures
from agent.commissioning.pose import PoseFit, calibrate_pose
from agent.commissioning.view import HEAD_ZONE_HALF_WIDTH_M, STATURES_M, tallest_worker_in_view
from agent.config import CameraConfig, CellConfig, ConfigError, config_from_dict


@dataclass(frozen=True)
class CalibrationResult:
    pose: PoseFit
    fixtures: FixtureFit
    #: fixtures neither located nor taught, with the reason they were not located
    to_teach: dict = field(default_factory=dict)
    #: the tallest worker (m) whose head the camera sees over the bench edge (agent.commissioning.view)
    tallest_worker_m: float | None = None

    def report_lines(self) -> list[str]:
        """One line per quantity: its value and its residual (for the CLI's report)."""
        p, c = self.pose, self.pose.camera
        r = p.residuals
        lines = [
            (
                f"camera height {c.position_m[2]:.3f} m (floor plane RMS {r['floor_plane_rms_mm']} mm, "
                f"{r['floor_inlier_px']} px)"
            ),
            (
                f"camera tilt {c.tilt_deg:+.2f} deg, roll {c.roll_deg:+.2f} deg (floor/bench normals "
                f"{r['floor_bench_angle_deg']} deg apart)"
            ),
            (
                f"camera yaw {c.yaw_deg:+.2f} deg, x {c.position_m[0]:+.3f} m, y {c.position_m[1]:+.3f} m "
                f"(bench edges RMS {r['edge_rms_mm']} mm, {r['edge_angle_spread_deg']} deg from a rectangle)"
            ),
            (
                f"bench top {p.bench_top_m:.3f} m (plane RMS {r['bench_plane_rms_mm']} mm), x {p.bench_x_range_m[0]:+.3f}"
                f"..{p.bench_x_range_m[1]:+.3f} m, y {p.bench_y_range_m[0]:.3f}..{p.bench_y_range_m[1]:.3f} m"
            ),
        ]
        lines += [f"{key}: from the prior config (not in view)" for key in p.from_prior]
        if self.tallest_worker_m is not None:
            tallest = f"workers {STATURES_M[0]:.2f}-{self.tallest_worker_m:.2f} m tall in view"
            if self.tallest_worker_m < STATURES_M[1]:
                tallest += (
                    " (a taller worker's head leaves the image or comes inside the camera's minimum range)"
                )
            lines.append(tallest)
        for name in FIXTURES:
            if name in self.fixtures.points:
                x, y, z = self.fixtures.points[name]
                lines.append(f"{name} located at [{x:+.3f}, {y:+.3f}, {z:.3f}] m")
            elif name in self.to_teach:
                lines.append(f"{name}: not located ({self.to_teach[name]}): run `gesture-agent teach {name}`")
        return lines


def calibrate_cell(
    frames, camera: CameraConfig, prior: CellConfig, taught: dict | None = None, seed: int = 0
) -> CalibrationResult:
    """Pose and fixtures from frames of the empty cell; ``taught`` (name -> point) fills the rest."""
    pose = calibrate_pose(frames, camera, prior, seed)
    tallest = tallest_worker_in_view(pose.camera, pose.bench_x_range_m, pose.bench_y_range_m[0])
    if tallest is None:
        c = pose.camera
        raise CommissioningError(
            f"the camera does not see a {STATURES_M[0]:.2f} m worker's head over the bench's worker-side "
            f"edge ({HEAD_ZONE_HALF_WIDTH_M:.2f} m either side of its middle): at {c.position_m[2]:.2f} m, "
            f"tilted {c.tilt_deg:+.1f} deg towards the robot, it must be raised or tipped towards the worker"
        )
    fixtures = locate_fixtures(pose, prior)
    taught = taught or {}
    to_teach = {k: v for k, v in fixtures.to_teach.items() if k not in taught}
    return CalibrationResult(pose, fixtures, to_teach, tallest)


def calibrated_config(
    prior: CellConfig,
    pose: PoseFit,
    fixtures: FixtureFit | None = None,
    taught: dict | None = None,
    keep_prior: tuple[str, ...] = (),
) -> dict:
    """A new config mapping (for :func:`agent.config.config_from_dict`) with the fitted geometry.

    The camera is the recording's (its intrinsics and resolution) at the fitted pose; the bench's
    height and outline are the fitted ones; each fixture is the taught point if taught, else the
    located one; one that is neither raises :class:`CommissioningError` unless named in
    ``keep_prior``. Taught box and gun-rest points are put on the bench top (the hand lies on it).
    """
    taught = {k: np.asarray(v, float) for k, v in (taught or {}).items()}
    unknown = sorted(set(taught) - set(FIXTURES))
    if unknown:
        raise CommissioningError(f"taught: unknown fixture {unknown[0]!r} (one of {', '.join(FIXTURES)})")
    located = fixtures.points if fixtures is not None else {}
    d = prior.to_dict()
    cam = pose.camera
    d["camera"] = {
        **d["camera"],
        **{
            k: getattr(cam, k)
            for k in (
                "width",
                "height",
                "fx",
                "fy",
                "cx",
                "cy",
                "tilt_deg",
                "yaw_deg",
                "roll_deg",
                "fps",
                "min_range_m",
                "max_range_m",
            )
        },
    }
    d["camera"]["position_m"] = [round(float(v), 4) for v in cam.position_m]
    for k in ("tilt_deg", "yaw_deg", "roll_deg"):
        d["camera"][k] = round(float(d["camera"][k]), 3)
    top = round(float(pose.bench_top_m), 4)
    d["bench"] = {
        "top_height_m": top,
        "x_range_m": [round(float(v), 4) for v in pose.bench_x_range_m],
        "y_range_m": [round(float(v), 4) for v in pose.bench_y_range_m],
    }
    missing = []
    for name in FIXTURES:
        if name in taught:
            p = taught[name].copy()
            if name in ("box", "gun_rest"):
                p[2] = top
        elif name in located:
            p = np.asarray(located[name], float)
        elif name in keep_prior:
            continue
        else:
            missing.append(name)
            continue
        value = [round(float(v), 4) for v in p]
        if name == "right_claw":
            d["robot"]["right_claw_m"] = value
        elif name == "left_claw":
            d["robot"]["left_claw_m"] = value
        elif name == "box":
            d["box"]["centre_m"] = value
        else:
            d["gun_rest_m"] = value
    if missing:
        raise CommissioningError(
            f"{', '.join(missing)}: not located in the empty cell and not taught "
            f"(gesture-agent teach {missing[0]})"
        )
    try:
        config_from_dict(d)
    except ConfigError as exc:
        raise CommissioningError(f"the calibrated geometry is outside the config's bounds: {exc}") from None
    return d
