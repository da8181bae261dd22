"""Perception benchmark on the workcell-7 virtual cell: accuracy, ablations and speed.

Writes ``docs/benchmarks/perception.json`` and the "Perception" section of
``docs/benchmarks.md`` (between ``<!-- perception -->`` and ``<!-- /perception -->``), and with
``--figure`` the geodesic-field picture ``docs/figures/perception_geodesics.png``.

    python tools/bench_perception.py            # full run: workcell-7's 7 workers (agent.sim.workcell7())
    python tools/bench_perception.py --quick    # a few seconds: 2 workers, a few frames
    python tools/bench_perception.py --variants paper --json /tmp/p.json   # chosen and paper only
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from bench_report import write_section

from agent import GESTURES
from agent.config import CellConfig, load_config
from agent.records import DepthFrame
from agent.sim import workcell7

REPO = Path(__file__).resolve().parent.parent

#: the benchmark's workers and sessions: workcell-7's, as tools/make_dataset.py records them
WORKCELL = workcell7()
#: Two truth hands closer than this (m) are "touching": left/right is not scored there.
SWAP_EVAL_MIN_SEPARATION_M = 0.15


@dataclasses.dataclass
class FrameSet:
    """Truth of the frames of one or more sessions, in session order."""

    t: np.ndarray  # (n,)
    session: np.ndarray  # (n,) int, index of the session
    label: np.ndarray  # (n,)
    points: np.ndarray  # (n, 3, 3) head_top, left_hand, right_hand
    visible: np.ndarray  # (n, 3) bool
    torso: np.ndarray  # (n,)

    def __len__(self) -> int:
        return int(self.t.shape[0])


def stream(
    cfg: CellConfig,
    worker_ids,
    n_cycles: int,
    stride: int = 1,
    resolution=None,
    max_frames=None,
    realism=None,
):
    """Yield (session index, SourceItem) for the sessions of ``worker_ids`` of workcell-7 (with
    ``realism``: what real cells add, :class:`agent.sim.realism.Realism`)."""
    from agent.sim import VirtualCell

    workers = WORKCELL.workers()
    extra = {} if realism is None else {"realism": realism}
    for s, wi in enumerate(worker_ids):
        cell = VirtualCell(
            cfg,
            workers[wi],
            n_cycles=n_cycles,
            seed=WORKCELL.session_seed(wi),
            resolution=resolution,
            **extra,
        )
        ks = range(0, len(cell), stride)
        if max_frames is not None:
            ks = ks[:max_frames]
        for k in ks:
            yield s, cell.item(k)


def _new_truth() -> dict[str, list]:
    """Empty per-frame lists, one per :class:`FrameSet` field."""
    return {f.name: [] for f in dataclasses.fields(FrameSet)}


def _frame_set(truth: dict[str, list]) -> FrameSet:
    return FrameSet(**{k: np.array(v) for k, v in truth.items()})


def _append_truth(truth: dict[str, list], session: int, item) -> None:
    """One frame's truth (what :class:`FrameSet` holds) appended to ``truth``."""
    tr = item.truth
    for key, val in (
        ("t", item.frame.t),
        ("session", session),
        ("label", tr.label),
        ("points", tr.points_m),
        ("visible", tr.visible),
        ("torso", tr.torso_angle_rad),
    ):
        truth[key].append(val)


class Run:
    """One perceiver variant fed a stream; collects its estimates."""

    def __init__(self, cfg: CellConfig, params=None):
        from agent.perception import Perceiver

        self.perceiver = Perceiver(cfg, params)
        self.est, self.ang, self.merged = [], [], []
        self._session = None

    def feed(self, session: int, frame: DepthFrame):
        if session != self._session:
            self.perceiver.reset()
            self._session = session
        po = self.perceiver.process(frame)
        self.est.append(np.stack([po.head_m, po.left_hand_m, po.right_hand_m]))
        self.ang.append(po.torso_angle_rad)
        self.merged.append(po.hands_merged)
        return po

    def arrays(self):
        return np.array(self.est), np.array(self.ang), np.array(self.merged)


def _stats(err: np.ndarray) -> dict:
    err = err[np.isfinite(err)]
    if err.size == 0:
        return {"n": 0, "median_m": None, "p95_m": None}
    return {"n": int(err.size), "median_m": float(np.median(err)), "p95_m": float(np.percentile(err, 95))}


def score(frames: FrameSet, est: np.ndarray, ang: np.ndarray, sel=None) -> dict:
    """Accuracy figures over the frames ``sel`` (all by default); see docs/perception.md."""
    sel = np.ones(len(frames), bool) if sel is None else sel
    vis = frames.visible[sel]
    truth = frames.points[sel]
    e = est[sel]
    found = np.all(np.isfinite(e), axis=2)  # (n, 3)
    err = np.linalg.norm(e - truth, axis=2)  # NaN where not found
    head = err[:, 0][vis[:, 0] & found[:, 0]]
    hv = vis[:, 1:]
    hand = err[:, 1:][hv & found[:, 1:]]
    n_vis = int(hv.sum())
    n_miss = int((hv & ~found[:, 1:]).sum())
    # left/right swaps: both hands seen, found and apart, and the crossed assignment fits better
    both = hv.all(1) & found[:, 1:].all(1)
    apart = np.linalg.norm(truth[:, 1] - truth[:, 2], axis=1) >= SWAP_EVAL_MIN_SEPARATION_M
    scored = both & apart
    straight = np.linalg.norm(e[:, 1] - truth[:, 1], axis=1) + np.linalg.norm(e[:, 2] - truth[:, 2], axis=1)
    crossed = np.linalg.norm(e[:, 1] - truth[:, 2], axis=1) + np.linalg.norm(e[:, 2] - truth[:, 1], axis=1)
    n_swap = int((scored & (crossed < straight)).sum())
    a_err = np.abs(np.angle(np.exp(1j * (ang[sel] - frames.torso[sel]))))
    hs, hd = _stats(head), _stats(hand)
    return {
        "n_frames": int(sel.sum()),
        "head_err_median_m": hs["median_m"],
        "head_err_p95_m": hs["p95_m"],
        "head_miss_rate": float((vis[:, 0] & ~found[:, 0]).sum() / max(1, vis[:, 0].sum())),
        "hand_err_median_m": hd["median_m"],
        "hand_err_p95_m": hd["p95_m"],
        "hand_miss_rate": n_miss / max(1, n_vis),
        "lr_swap_rate": n_swap / max(1, int(sel.sum())),
        "n_lr_scored": int(scored.sum()),
        "torso_err_median_rad": float(np.nanmedian(a_err)) if np.isfinite(a_err).any() else None,
        "torso_miss_rate": float(np.mean(~np.isfinite(ang[sel]))),
    }


def score_by_gesture(frames: FrameSet, est, ang) -> dict:
    return {
        GESTURES[g]: score(frames, est, ang, frames.label == g)
        for g in range(len(GESTURES))
        if np.any(frames.label == g)
    }


# ---------------------------------------------------------------------------- variants
def chosen_config(cfg: CellConfig) -> tuple[CellConfig, dict]:
    """The configuration benchmarked as "chosen": the cell config itself (models/cell.yaml), and
    its values of :data:`DECIDED_KEYS`, reported beside the figures."""
    decided = {
        section: {k: getattr(getattr(cfg, section), k) for k in keys}
        for section, keys in DECIDED_KEYS.items()
    }
    return cfg, decided


#: Cell-config keys the "chosen" rows' choices were made on (docs/decisions/perception-workspace-cut.md);
#: their values come from the cell config. The perception tunables themselves are PerceptionParams
#: (agent/perception/params.py).
DECIDED_KEYS = {"workspace": ("min_height_above_bench_m",), "perception": ("step_weight_mm_per_px",)}


def variants(cfg: CellConfig) -> dict:
    """name -> (config, PerceptionParams, description): the chosen method and its ablations.

    An ablation is the chosen parameters with fields replaced (``dataclasses.replace``); the
    config differs only where the row is about the config (``paper``, ``as_configured``).
    """
    from agent.perception import PerceptionParams

    chosen_cfg, _ = chosen_config(cfg)
    chosen = PerceptionParams.from_config(chosen_cfg)
    configured = PerceptionParams.from_config(cfg)
    r = dataclasses.replace
    # the corrective rules added on top of the per-arm farthest blobs
    previous = {
        "hand_core": False,
        "behind_head_limit": False,
        "velocity_gate": False,
        "short_arm_rule": False,
        "body_scale": False,
        "hand_core_border_inside": False,
        "arm_labels_decide": False,
        "upright_step": False,
        "hand_band": False,
    }
    return {
        "chosen": (
            chosen_cfg,
            chosen,
            "per-arm farthest blobs in the hand search region (3.4 cm opening, not behind the head), "
            "|d depth| weights (a 6 mm/px step when bent over), penalised jumps near the torso, blob centroid, "
            "velocity gate",
        ),
        "paper": (
            cfg,
            r(
                configured,
                hand_strategy="paper",
                step_weight_mm_per_px=0,
                penalised_jumps=False,
                bent_over_step=False,
                **previous,
            ),
            "the paper as written, on models/cell.yaml: |d depth| weights, jumps cut, two largest far blobs",
        ),
        "as_configured": (cfg, configured, "chosen method on models/cell.yaml as it is"),
        "previous": (
            chosen_cfg,
            r(chosen, **previous),
            "chosen without the hand search region, the gate and the short-arm rule (the method before them)",
        ),
        "no_hand_core": (
            chosen_cfg,
            r(chosen, hand_core=False),
            "chosen, hands searched in the whole body (no opening)",
        ),
        "no_core_steps": (
            chosen_cfg,
            r(chosen, hand_core_step_edges=False),
            "chosen, steps up from low pixels no edge for the opening",
        ),
        "no_behind_head_limit": (
            chosen_cfg,
            r(chosen, behind_head_limit=False),
            "chosen, hands searched behind the head too",
        ),
        "no_gate": (chosen_cfg, r(chosen, velocity_gate=False), "chosen, without the constant-velocity gate"),
        "no_bent_step": (
            chosen_cfg,
            r(chosen, bent_over_step=False, upright_step=False),
            "chosen, |d depth| weights upright and bent over",
        ),
        "upright_step_band": (
            chosen_cfg,
            r(chosen, upright_step=True, hand_band=True),
            "chosen, the in-plane step upright too, hand point = centroid of the arm's last 12 cm",
        ),
        "upright_step_band_climb": (
            chosen_cfg,
            r(chosen, upright_step=True, hand_band=True, climb_sides=True),
            "chosen, the in-plane step upright, the arm's last 12 cm, arms' sides by the climb",
        ),
        "upright_step": (
            chosen_cfg,
            r(chosen, upright_step=True),
            "chosen, the in-plane step upright too (hand point = the far blob's centroid)",
        ),
        "no_body_scale": (
            chosen_cfg,
            r(chosen, body_scale=False),
            "chosen, the body's lengths fixed (not scaled by the worker's upright head height)",
        ),
        "no_core_border_inside": (
            chosen_cfg,
            r(chosen, hand_core_border_inside=False),
            "chosen, the image border an edge of the body for the opening",
        ),
        "track_swaps": (
            chosen_cfg,
            r(chosen, arm_labels_decide=False),
            "chosen, the track may swap left and right against the arms' labels",
        ),
        "no_short_arm_rule": (
            chosen_cfg,
            r(chosen, short_arm_rule=False),
            "chosen, a hand geodesically much nearer the head than the other is reported anyway",
        ),
        "with_step_weight": (
            chosen_cfg,
            r(chosen, step_weight_mm_per_px=6),
            "chosen, plus a 6 mm/px in-plane step on every edge (flat regions not free)",
        ),
        "farthest_point": (
            chosen_cfg,
            r(chosen, hand_band=False, hand_tip_fraction=1e-9),
            "chosen, hand point = the blob's farthest pixel",
        ),
        "no_penalised_jumps": (
            chosen_cfg,
            r(chosen, penalised_jumps=False),
            "chosen, jumps above the limit cut",
        ),
        "two_largest_blobs": (
            chosen_cfg,
            r(chosen, hand_strategy="paper"),
            "chosen, hands = two largest far blobs of the whole body",
        ),
    }


# ---------------------------------------------------------------------------- speed
def geodesic_timing(pairs, jump_limit_mm, step, max_jump, penalty):
    """Median CPU ms of the numba geodesic and of numpy CSR + scipy dijkstra over (depth, mask,
    src, jump_ok), interleaved frame by frame, best of N_TIMING_PASSES."""
    from agent.perception.geodesic import geodesic_field, geodesic_field_reference

    best_ours, best_ref = math.inf, math.inf
    for k in range(N_TIMING_PASSES):
        ours, ref = [], []
        for depth, mask, src, zone in pairs:
            t0 = time.thread_time()
            f = geodesic_field(depth, mask, src, jump_limit_mm, step, max_jump, penalty, zone)
            ours.append(time.thread_time() - t0)
            t0 = time.thread_time()
            r = geodesic_field_reference(depth, mask, src, jump_limit_mm, step, max_jump, penalty, zone)
            ref.append(time.thread_time() - t0)
            if k == 0 and not np.array_equal(np.where(f.dist < 0, np.inf, f.dist), r):
                raise AssertionError("numba and scipy geodesic distances differ")
        best_ours, best_ref = min(best_ours, float(np.median(ours))), min(best_ref, float(np.median(ref)))
    return best_ours * 1000, best_ref * 1000


def speed_pairs(p, frames):
    """(depth, mask, source, jump_ok) of each frame as the perceiver's geodesic stage saw them."""
    out = []
    for f in frames:
        p.process(f)
        dbg = p.debug
        if dbg.geodesic is None or dbg.body is None:
            continue
        b = dbg.body
        h, w = f.depth_mm.shape
        hu, hv = dbg.head_px
        hx, hy = b.x_mm[hv, hu], b.y_mm[hv, hu]
        zone = (b.mask > 0) & (
            (b.x_mm - hx) ** 2.0 + (b.y_mm - hy) ** 2.0 <= (p.params.jump_zone_radius_m * 1000) ** 2
        )
        out.append((f.depth_mm, b.mask, (hu, hv), zone))
    return out


#: Timed passes over the same frames; the best pass's median is reported (the machine is shared:
#: other processes only ever add time, so the best pass is the closest to the code's own cost).
N_TIMING_PASSES = 3


def perception_ms(cfg: CellConfig, frames) -> tuple[float, float]:
    """Median (CPU, wall) ms per frame of ``Perceiver.process`` over ``frames``, best of
    N_TIMING_PASSES. CPU = the perceiving thread's CPU time: the work done on one core, which
    other processes on a shared machine do not inflate (wall time does; both are reported)."""
    from agent.perception import Perceiver

    best_cpu, best_wall = math.inf, math.inf
    for _ in range(N_TIMING_PASSES):
        p = Perceiver(cfg)
        p.process(frames[0])  # compiled and warm
        p.reset()
        cpu, wall = [], []
        for f in frames:
            t0, c0 = time.perf_counter(), time.thread_time()
            p.process(f)
            cpu.append((time.thread_time() - c0) * 1000.0)
            wall.append((time.perf_counter() - t0) * 1000.0)
        best_cpu, best_wall = min(best_cpu, float(np.median(cpu))), min(best_wall, float(np.median(wall)))
    return best_cpu, best_wall


def first_frame_seconds(depth: np.ndarray, resolution) -> tuple[float, float]:
    """(wall, CPU) seconds from process start to the first Posture, numba cache warm, best of 3
    fresh processes (after one that warms the cache)."""
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "frame.npy"
        np.save(path, depth, allow_pickle=False)
        code = (
            "import time; t0 = time.perf_counter()\n"
            "import numpy as np\n"
            "from agent.config import load_config\n"
            "from agent.perception import Perceiver\n"
            "from agent.records import DepthFrame\n"
            "cfg = load_config()\n"
            f"cfg = cfg.with_camera(cfg.camera.at_resolution({resolution[0]}, {resolution[1]}))\n"
            f"d = np.load({str(path)!r}, allow_pickle=False)\n"
            "Perceiver(cfg).process(DepthFrame(0, 0.0, d))\n"
            "print(time.perf_counter() - t0, time.process_time())\n"
        )
        env = dict(os.environ, PYTHONPATH=str(REPO))
        subprocess.run(
            [sys.executable, "-c", code], capture_output=True, env=env, cwd=REPO, check=True
        )  # warm
        wall, cpu = [], []
        for _ in range(3):
            res = subprocess.run(
                [sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=REPO, check=True
            )
            a, b = res.stdout.strip().splitlines()[-1].split()
            wall.append(float(a))
            cpu.append(float(b))
        return min(wall), min(cpu)


# ---------------------------------------------------------------------------- figure
def make_figure(cfg: CellConfig, path: Path, worker_id: int = 0) -> None:
    """For one frame of each gesture: depth, geodesic field with head, hands and their geodesics."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from agent.perception import Perceiver
    from agent.sim import VirtualCell

    chosen, _ = chosen_config(cfg)
    cell = VirtualCell(
        chosen, WORKCELL.workers()[worker_id], n_cycles=1, seed=WORKCELL.session_seed(worker_id)
    )
    labels = np.array([cell.script.label_at(cell.frame_time(k))[0] for k in range(len(cell))])
    fig, axes = plt.subplots(2, 6, figsize=(18, 6.2))
    for col, g in enumerate(range(6)):
        ks = np.flatnonzero(labels == g)
        if ks.size == 0:
            continue
        # the middle of the first segment of this label
        seg_end = ks[np.flatnonzero(np.diff(ks) > 1)[0]] if np.any(np.diff(ks) > 1) else ks[-1]
        k = int((ks[0] + seg_end) // 2)
        p = Perceiver(chosen, keep_debug=True)
        for j in range(max(0, k - 8), k + 1):  # a few frames of tracking history
            it = cell.item(j)
            post = p.process(it.frame)
        dbg = p.debug
        depth = it.frame.depth_mm.astype(float)
        depth[depth == 0] = np.nan
        ax0, ax1 = axes[0, col], axes[1, col]
        ax0.imshow(depth, cmap="gray")
        ax0.set_title(f"{GESTURES[g]} (frame {k})")
        fld = dbg.geodesic
        if fld is not None:
            dist = fld.dist.astype(float)
            dist[dist < 0] = np.nan
            ax1.imshow(np.where(dbg.body.mask > 0, 0.0, np.nan), cmap="gray", vmin=-1, vmax=1)
            ax1.imshow(dist, cmap="jet")
            for name, colour in (("left", "cyan"), ("right", "magenta")):
                if name in dbg.hand_px:
                    blob = dbg.hand_blob[name]
                    tip = int(blob[np.argmax(fld.dist.ravel()[blob])])
                    geo = fld.path_to(tip)
                    ax1.plot(geo[:, 0], geo[:, 1], color="white", lw=1)
                    ax1.plot(*dbg.hand_px[name], "o", ms=7, mfc=colour, mec="black")
            if dbg.head_px is not None:
                ax1.plot(*dbg.head_px, "o", ms=7, mfc="white", mec="black")
        tr = it.truth
        for i, c in ((0, "white"), (1, "cyan"), (2, "magenta")):
            if tr.visible[i]:
                ax1.plot(*tr.pixels[i], "+", color=c, ms=12, mew=1.5)
        ax1.set_title(f"merged={post.hands_merged}", fontsize=9)
        for ax in (ax0, ax1):
            ax.set_xlim(20, 300)
            ax.set_ylim(235, 20)
            ax.set_xticks([])
            ax.set_yticks([])
    fig.suptitle(
        "Top row: depth. Bottom: geodesic distance from the head top (blue near, red far), shortest paths "
        "to the hands; dots = found (white head, cyan left, magenta right), + = truth",
        fontsize=10,
    )
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=80)
    plt.close(fig)


# ---------------------------------------------------------------------------- report
TARGETS = {
    "head_err_median_m": ("<=", 0.02),
    "hand_err_median_m": ("<=", 0.03),
    "hand_err_p95_m": ("<=", 0.08),
    "lr_swap_rate": ("<=", 0.005),
    "hand_miss_rate": ("<=", 0.02),
    "ms_per_frame_320": ("<=", 2.0),
    "ms_per_frame_640": ("<=", 8.0),
    "geodesic_speedup_vs_scipy": (">=", 5.0),
    "first_frame_s": ("<=", 1.0),
}


def _fmt(v, unit=""):
    if v is None:
        return "–"
    if unit == "cm":
        return f"{100 * v:.1f} cm"
    if unit == "%":
        return f"{100 * v:.2f} %"
    return f"{v:.3g}"


def markdown(res: dict) -> str:
    units = {
        "head_err_median_m": "cm",
        "hand_err_median_m": "cm",
        "hand_err_p95_m": "cm",
        "lr_swap_rate": "%",
        "hand_miss_rate": "%",
    }
    lines = [
        "## Perception",
        "",
        f"Produced by `python tools/bench_perception.py` on {res['meta']['date']} ({res['meta']['machine']}); "
        f"{res['meta']['n_frames']} frames of the workcell-7 virtual cell ({WORKCELL.n_workers} workers, "
        f"make_workers({WORKCELL.n_workers}, seed={WORKCELL.seed}), "
        f"{res['meta']['n_cycles']} cycles each), every frame where the part is visible. Method and choices: "
        "`docs/perception.md`. Cell-config values the *chosen* setting was decided on (`models/cell.yaml`): "
        f"`{json.dumps(res['config_overrides'])}`.",
        "",
        "| figure | target | chosen | met |",
        "|---|---|---|---|",
    ]
    for key, (op, target) in TARGETS.items():
        v = res.get(key)
        unit = units.get(key, "")
        ok = None if v is None else (v <= target if op == "<=" else v >= target)
        tgt = _fmt(target, unit) if unit else f"{target:g}"
        lines.append(
            f"| `{key}` | {op} {tgt} | {_fmt(v, unit)} | {'yes' if ok else 'NO' if ok is not None else '–'} |"
        )
    rough = res.get("rough_cell")
    if rough:
        levels = ", ".join(f"{k} {v:g}" for k, v in rough["realism"].items() if v)
        lines += [
            "",
            f"The same sessions with what real cells add ({levels}; `{rough['command']}`, "
            f"{rough['n_frames']} frames), chosen setting:",
            "",
            "| figure | target | rough cell | met |",
            "|---|---|---|---|",
        ]
        for key in ROUGH_KEYS:
            op, target = TARGETS[key]
            v, unit = rough[key], units.get(key, "")
            ok = v <= target if op == "<=" else v >= target
            lines.append(
                f"| `{key}` | {op} {_fmt(target, unit)} | {_fmt(v, unit)} | {'yes' if ok else 'NO'} |"
            )
    lines += [
        "",
        "Per gesture (chosen):",
        "",
        "| gesture | frames | head med | hand med | hand p95 | hand miss | L/R swaps | torso err med |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for g, s in res["per_gesture"].items():
        lines.append(
            f"| {g} | {s['n_frames']} | {_fmt(s['head_err_median_m'], 'cm')} | {_fmt(s['hand_err_median_m'], 'cm')} | "
            f"{_fmt(s['hand_err_p95_m'], 'cm')} | {_fmt(s['hand_miss_rate'], '%')} | {_fmt(s['lr_swap_rate'], '%')} | "
            f"{_fmt(s['torso_err_median_rad'])} rad |"
        )
    lines += [
        "",
        "Evaluated alternatives (all frames):",
        "",
        "| variant | hand med | hand p95 | hand miss | L/R swaps | what |",
        "|---|---|---|---|---|---|",
    ]
    for name, s in res["variants"].items():
        lines.append(
            f"| {name} | {_fmt(s['hand_err_median_m'], 'cm')} | {_fmt(s['hand_err_p95_m'], 'cm')} | "
            f"{_fmt(s['hand_miss_rate'], '%')} | {_fmt(s['lr_swap_rate'], '%')} | {s['what']} |"
        )
    sp = res["speed"]
    lines += [
        "",
        f"Speed, one thread, median CPU ms per frame over {sp['320']['n_frames']} frames, best of "
        f"{N_TIMING_PASSES} passes, numba and scipy interleaved frame by frame. CPU time of the perceiving "
        "thread is the work done on one core; wall time is inflated by whatever else runs on the machine "
        f"(1-minute load average {res['meta']['load_average_1min']:.1f} on {os.cpu_count()} cores during this run):",
        "",
        "| resolution | whole perception (CPU) | (wall) | geodesic (numba Dial) | numpy CSR + scipy dijkstra | ratio |",
        "|---|---|---|---|---|---|",
    ]
    for r in ("320", "640"):
        s = sp[r]
        lines.append(
            f"| {s['resolution']} | {s['ms_per_frame']:.2f} | {s['wall_ms_per_frame']:.2f} | {s['geodesic_ms']:.3f} | "
            f"{s['scipy_ms']:.2f} | {s['scipy_ms'] / s['geodesic_ms']:.1f}x |"
        )
    lines += [
        "",
        f"First frame after process start (numba cache warm), wall: {res['first_frame_s']:.2f} s "
        f"(CPU {res['first_frame_cpu_s']:.2f} s). "
        f"Accuracy at 640x480 (worker 0): hand median {_fmt(res['accuracy_640']['hand_err_median_m'], 'cm')}, "
        f"head median {_fmt(res['accuracy_640']['head_err_median_m'], 'cm')}.",
        "",
        "![geodesic fields](figures/perception_geodesics.png)",
        "",
    ]
    return "\n".join(lines)


# ---------------------------------------------------------------------------- main
#: the figures of the cell with what real cells add, beside the plain cell's
ROUGH_KEYS = ("head_err_median_m", "hand_err_median_m", "hand_err_p95_m", "lr_swap_rate", "hand_miss_rate")


def rough_cell(args, cfg: CellConfig) -> int:
    """``--realism``: the chosen perception over workcell-7's sessions rendered with ``args.realism``."""
    from agent.sim.realism import Realism

    realism = Realism.parse(args.realism)
    t_start = time.perf_counter()
    n_cycles = 1 if args.quick else 2
    workers = [0, 1] if args.quick else list(range(7))
    chosen, params, _ = variants(cfg)["chosen"]
    run = Run(chosen, params)
    truth = _new_truth()
    for s, it in stream(cfg, workers, n_cycles, 1, None, 40 if args.quick else None, realism):
        run.feed(s, it.frame)
        _append_truth(truth, s, it)
    frames = _frame_set(truth)
    est, ang, _ = run.arrays()
    overall = score(frames, est, ang)
    out = {
        **{k: overall[k] for k in ROUGH_KEYS},
        "realism": realism.to_dict(),
        "per_gesture": score_by_gesture(frames, est, ang),
        "n_frames": len(frames),
        "n_cycles": n_cycles,
        "workers": workers,
        "command": "python tools/bench_perception.py --realism " + args.realism,
        "seconds": round(time.perf_counter() - t_start, 1),
    }
    for key in ROUGH_KEYS:
        op, target = TARGETS[key]
        ok = out[key] <= target if op == "<=" else out[key] >= target
        print(f"rough cell {key:24s} {out[key]:10.4f}  target {op} {target:<6g} {'ok' if ok else 'NOT MET'}")
    json_path = (
        args.json
        if args.json is not None
        else (None if args.quick else REPO / "docs/benchmarks/perception.json")
    )
    md_path = args.md if args.md is not None else (None if args.quick else REPO / "docs/benchmarks.md")
    if json_path is not None:
        res = json.loads(json_path.read_text()) if json_path.exists() else {}
        res["rough_cell"] = out
        json_path.parent.mkdir(parents=True, exist_ok=True)
        json_path.write_text(json.dumps(res, indent=2, default=float) + "\n", encoding="utf-8")
        if md_path is not None and "meta" in res:
            write_section(md_path, "perception", markdown(res))
    print(f"done in {time.perf_counter() - t_start:.0f} s")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument(
        "--quick", action="store_true", help="2 workers, a few frames; writes nothing unless --json/--md"
    )
    ap.add_argument(
        "--json", type=Path, default=None, help="JSON output (default docs/benchmarks/perception.json)"
    )
    ap.add_argument("--md", type=Path, default=None, help="markdown file (default docs/benchmarks.md)")
    ap.add_argument("--no-figure", action="store_true", help="skip docs/figures/perception_geodesics.png")
    ap.add_argument(
        "--variants",
        nargs="+",
        default=None,
        help="only these variants (chosen is always run); a check, writes nothing unless --json/--md",
    )
    ap.add_argument(
        "--realism",
        default=None,
        metavar="LEVELS",
        help="the chosen perception on workcell-7 with what real cells add ('rough' or name=level,..., "
        "agent/sim/realism.py): its figures go under 'rough_cell' of the JSON, every other key kept",
    )
    args = ap.parse_args(argv)

    cfg = load_config()
    quick = args.quick
    if args.realism is not None:
        return rough_cell(args, cfg)
    n_cycles = 1 if quick else 2
    workers = [0, 1] if quick else list(range(7))
    max_frames = 40 if quick else None
    n_speed = 30 if quick else 200
    t_start = time.perf_counter()

    vs = variants(cfg)
    if args.variants is not None:
        unknown = sorted(set(args.variants) - set(vs))
        if unknown:
            ap.error(f"unknown variant(s) {', '.join(unknown)}; known: {', '.join(vs)}")
        vs = {k: v for k, v in vs.items() if k == "chosen" or k in args.variants}
    runs = {name: Run(c, params) for name, (c, params, _) in vs.items()}
    truth = _new_truth()
    speed_frames = []
    for s, it in stream(cfg, workers, n_cycles, 1, None, max_frames):
        for run in runs.values():
            run.feed(s, it.frame)
        if len(speed_frames) < n_speed:
            speed_frames.append(it.frame)
        _append_truth(truth, s, it)
    frames = _frame_set(truth)
    est, ang, _ = runs["chosen"].arrays()
    overall = score(frames, est, ang)
    per_gesture = score_by_gesture(frames, est, ang)
    var = {}
    for name, run in runs.items():
        e, a, _ = run.arrays()
        var[name] = dict(score(frames, e, a), what=vs[name][2])
    print(f"accuracy done in {time.perf_counter() - t_start:.0f} s", flush=True)

    # ---- speed at 320x240 (same frames as above) and 640x480 (worker 0 rendered at 640x480)
    from agent.perception import Perceiver

    chosen, overrides = chosen_config(cfg)
    pp = vs["chosen"][1]
    step = Perceiver(chosen, pp).cell.step_mm_per_px if pp.upright_step else pp.step_weight_mm_per_px
    geo_args = (pp.jump_limit_mm, step, *pp.geodesic_jumps_mm)
    speed = {}
    g320 = geodesic_timing(speed_pairs(Perceiver(chosen, keep_debug=True), speed_frames), *geo_args)
    cpu, wall = perception_ms(chosen, speed_frames)
    speed["320"] = {
        "resolution": "320x240",
        "ms_per_frame": cpu,
        "wall_ms_per_frame": wall,
        "n_frames": len(speed_frames),
        "geodesic_ms": g320[0],
        "scipy_ms": g320[1],
    }
    run640 = None
    frames640, truth640 = [], _new_truth()
    c640 = chosen.with_camera(chosen.camera.at_resolution(640, 480))
    run640 = Run(c640)
    for s, it in stream(chosen, [0], 1, 1, (640, 480), n_speed):
        run640.feed(s, it.frame)
        frames640.append(it.frame)
        _append_truth(truth640, s, it)
    g640 = geodesic_timing(speed_pairs(Perceiver(c640, keep_debug=True), frames640), *geo_args)
    cpu, wall = perception_ms(c640, frames640)
    speed["640"] = {
        "resolution": "640x480",
        "ms_per_frame": cpu,
        "wall_ms_per_frame": wall,
        "n_frames": len(frames640),
        "geodesic_ms": g640[0],
        "scipy_ms": g640[1],
    }
    e640, a640, _ = run640.arrays()
    acc640 = score(_frame_set(truth640), e640, a640)
    first, first_cpu = first_frame_seconds(speed_frames[len(speed_frames) // 2].depth_mm, (320, 240))

    res = {
        "head_err_median_m": overall["head_err_median_m"],
        "hand_err_median_m": overall["hand_err_median_m"],
        "hand_err_p95_m": overall["hand_err_p95_m"],
        "lr_swap_rate": overall["lr_swap_rate"],
        "hand_miss_rate": overall["hand_miss_rate"],
        "ms_per_frame_320": speed["320"]["ms_per_frame"],
        "ms_per_frame_640": speed["640"]["ms_per_frame"],
        "geodesic_speedup_vs_scipy": min(
            speed[r]["scipy_ms"] / speed[r]["geodesic_ms"] for r in ("320", "640")
        ),
        "first_frame_s": first,
        "first_frame_cpu_s": first_cpu,
        "overall": overall,
        "per_gesture": per_gesture,
        "variants": var,
        "speed": speed,
        "accuracy_640": acc640,
        "config_overrides": overrides,
        "meta": {
            "quick": quick,
            "date": time.strftime("%Y-%m-%d"),
            "machine": f"{platform.machine()}, {os.cpu_count()} cores, python {platform.python_version()}",
            "n_frames": len(frames),
            "n_cycles": n_cycles,
            "workers": workers,
            "workers_seed": WORKCELL.seed,
            "session_seed_base": WORKCELL.session_seed(0),
            "swap_eval_min_separation_m": SWAP_EVAL_MIN_SEPARATION_M,
            "seconds": round(time.perf_counter() - t_start, 1),
            "load_average_1min": os.getloadavg()[0],
        },
    }
    for key, (op, target) in TARGETS.items():
        v = res[key]
        ok = v <= target if op == "<=" else v >= target
        print(f"{key:28s} {v:10.4f}  target {op} {target:<6g} {'ok' if ok else 'NOT MET'}")
    check = quick or args.variants is not None
    json_path = (
        args.json if args.json is not None else (None if check else REPO / "docs/benchmarks/perception.json")
    )
    md_path = args.md if args.md is not None else (None if check else REPO / "docs/benchmarks.md")
    if json_path is not None:
        json_path.parent.mkdir(parents=True, exist_ok=True)
        json_path.write_text(json.dumps(res, indent=2, default=float) + "\n", encoding="utf-8")
    if md_path is not None:
        write_section(md_path, "perception", markdown(res))
    if not check and not args.no_figure:
        make_figure(cfg, REPO / "docs/figures/perception_geodesics.png")
    print(f"done in {time.perf_counter() - t_start:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
