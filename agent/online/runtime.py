"""The frame loop of the cell PC: one SourceItem in, gesture events and claw commands out.

Per frame: order check -> perception -> features -> quantise -> spotting (with the assembly
prior) -> interlock (may open a claw) ; per finished gesture: IMU late fusion -> assembly state
machine. Every failure of an input (corrupt frame, frames out of order, IMU unknown, board
unplugged) is counted and reported, never raised out of :meth:`CellAgent.process`, and never
opens a claw: the interlock is default-deny and sees only the current frame.
"""

from __future__ import annotations

import json
import math
from collections import Counter
from dataclasses import dataclass, field, replace

import numpy as np

from agent.assembly import AssemblyMachine
from agent.config import CellConfig
from agent.feature_stream import FeatureStream, claw_points
from agent.fusion import GunMotionDetector, fusion_from_manifest
from agent.fusion.motion import GunMotion
from agent.interlock import BoardState, HandsObservation, HandSpeed, Interlock, TakeHypothesis
from agent.online import DEFAULT_SPOTTER
from agent.online.geometry import GeometryGuard
from agent.perception import Perceiver
from agent.recognition.classifier import OnlineScorer
from agent.records import N_GESTURES, NO_GESTURE, ImuBatch, Posture, SourceItem
from agent.spotting import (
    GestureEvent,
    HandMotion,
    NetworkSpotter,
    SegmentalSpotter,
    Spotter,
    WindowSpotter,
    spotter_from_manifest,
)

#: how long past the detector's own lag a finished gesture may wait for the IMU verdict (s)
FUSION_EXTRA_WAIT_S = 0.4
#: IMU samples are handed to the gun motion detector in batches of about this span (s): its cost
#: is mostly per call and its verdicts do not depend on how samples are batched; the spotter
#: sees the gun's states this much later at most (segments wait for them, GUN_WAIT_MARGIN_FRAMES)
IMU_PUSH_INTERVAL_S = 1.0
#: frames a segment waits for the gun's states beyond the detector's lag and the push interval
GUN_WAIT_MARGIN_FRAMES = 2


@dataclass
class FrameReport:
    t: float
    index: int
    posture: Posture | None
    label: int  # the spotter's current run (0 = none)
    belief: np.ndarray  # (6,) none, G1..G5
    events: list = field(default_factory=list)  # dicts, also written to the event log
    dropped: str = ""  # why the frame was not processed ("" = processed)


class EventLog:
    """One JSON object per line, flushed as it happens, and to each sink (``write(event)``:
    MQTT, metrics; :mod:`agent.plant`), which must neither block nor raise."""

    def __init__(self, path=None, sinks=()):
        # open for the agent's whole run and closed by close(): no with-block spans it
        self._f = open(path, "a", encoding="utf-8") if path else None  # noqa: SIM115
        self.sinks = list(sinks)
        self.sink_errors = 0

    def write(self, event: dict) -> None:
        if self._f is not None:
            self._f.write(json.dumps(event, default=_json_default) + "\n")
            self._f.flush()
        for sink in self.sinks:
            try:
                sink.write(event)
            except Exception:  # a sink is never worth the frame loop
                self.sink_errors += 1

    def close(self) -> None:
        if self._f is not None and not self._f.closed:
            self._f.flush()
            self._f.close()


def _json_default(x):
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    return str(x)


class CellAgent:
    """Everything between the frame source and the board link.

    Parameters
    ----------
    cfg : the cell config
    model : agent.recognition.model_files.LoadedModel, trained with a null class (label 0)
    board : the board link (``poll``, ``healthy``, ``armed``, ``claw_state``, ``request_open``,
        ``close_all``, ``imu_status``) or None (no claws: recognition only)
    spotter : "segmental" (semi-Markov decoding with gesture durations, the default), "network"
        (frame-level HMM network with filler model) or "window" (sliding window)
    fusion : a rule of the manifest's ``extras.fusion`` ("paper", "paper_runner_up",
        "naive_bayes", "graded_bayes"); None = the one the manifest names
    geometry_watch : run the geometry watch on the frames (:mod:`agent.online.geometry`); False
        only for callers that pass cached perception without depth images (then nothing
        checks the cell's geometry: the benchmarks' replays of perceived sessions)
    """

    def __init__(
        self,
        cfg: CellConfig,
        model,
        board=None,
        spotter: str = DEFAULT_SPOTTER,
        fusion: str | None = None,
        log: EventLog | None = None,
        imu_from_source: bool = True,
        geometry_watch: bool = True,
    ):
        clf = model.classifier
        if NO_GESTURE not in clf.classes_.tolist():
            raise ValueError(
                f"{model.path}: the model has no null class (label 0); online spotting needs one"
            )
        from agent.recognition.model_files import validate_online_extras

        # the extras through their schema: a model that does not fit it is refused here with
        # the key path, as check and load_model refuse it (in-memory models included)
        ex = validate_online_extras(clf, model.extras, model.path, build=False)
        self.cfg = cfg
        self.model = model
        self.fps = float(ex.features.fps if ex.features.fps is not None else cfg.camera.fps)
        self.features = FeatureStream(ex.features.name, self.fps, claws_m=claw_points(cfg))
        self.scorer = OnlineScorer(clf)
        classes = clf.classes_.astype(int)
        sp = ex.spotting
        thresholds = dict(sp.null_thresholds)
        mean_frames = sp.mean_frames_of(classes)
        params = sp.spotter_params()
        self.motion = GunMotionDetector(cfg.imu, cfg.gun_motion)
        self.spotter: Spotter
        if spotter == "network":
            self.spotter = NetworkSpotter(clf.bank_, classes, mean_frames, thresholds, self.fps, params)
        elif spotter == "window":
            self.spotter = WindowSpotter(clf.bank_, classes, thresholds, self.fps, params)
        elif spotter == "segmental":
            lag = sp.segmental.commit_lag_frames
            # the gun's states through a segment's end are decided the detector's lag after it,
            # and seen once the agent next feeds the detector
            gun_wait = max(
                0,
                math.ceil((self.motion.lag_s + IMU_PUSH_INTERVAL_S) * self.fps)
                + GUN_WAIT_MARGIN_FRAMES
                - lag,
            )
            self.spotter = spotter_from_manifest(
                clf, sp.segmental.to_manifest(), thresholds, self.fps, gun_wait
            )
        else:
            raise ValueError(f"spotter must be 'segmental', 'network' or 'window', got {spotter!r}")
        self.spotter_kind = spotter
        # only the segmental spotter takes the gun's states and the hands' speed
        self._segmental = self.spotter if isinstance(self.spotter, SegmentalSpotter) else None
        mm = self._segmental.motion if self._segmental is not None else None
        self.hand_motion = (
            HandMotion(mm.window_frames, mm.edges_m_s, self.fps, mm.per_hand) if mm is not None else None
        )
        use = fusion or ex.fusion.use
        if use not in ex.fusion.rules:
            raise ValueError(f"fusion: the model has no {use!r} rule (it has {', '.join(ex.fusion.rules)})")
        self.fusion = fusion_from_manifest(ex.fusion.rules[use])
        self.fusion_kind = use
        self.gesture_cols = [int(np.nonzero(classes == g)[0][0]) for g in range(1, 6)]
        self.perceiver = Perceiver(cfg)
        self.assembly = AssemblyMachine.from_config(cfg)
        self.interlock = Interlock.from_config(cfg)
        self.board = board
        #: take IMU samples from the frame source (recordings, virtual cell) or only from the board
        self.imu_from_source = bool(imu_from_source)
        self.log = log or EventLog(None)
        self.counters: Counter[str] = Counter()
        self.last_index = -1
        self.last_t = -math.inf
        self._pending: list[GestureEvent] = []
        self._imu_queue: list = []
        self._imu_pushed_t = -math.inf
        self._gun_seen_t = -math.inf  # the detector's decided-until time the spotter last saw
        self.gestures: list[dict] = []  # accepted gestures (after fusion)
        self.claw_opens: list[dict] = []
        self.geometry = GeometryGuard(cfg, self._emit, enabled=geometry_watch)
        self.hand_speed = HandSpeed()

    # ------------------------------------------------------------------ helpers
    def _queue_imu(self, batch, t: float) -> None:
        self._imu_queue.append(batch)
        if t - self._imu_pushed_t >= IMU_PUSH_INTERVAL_S:
            self._flush_imu(t)

    def _flush_imu(self, t: float) -> None:
        if self._imu_queue:
            try:
                batch = self._imu_queue[0] if len(self._imu_queue) == 1 else ImuBatch.concat(self._imu_queue)
                self.motion.push(batch)
            except ValueError as exc:  # a malformed batch is lost, never the agent
                self.counters["imu_batches_rejected"] += 1
                self.log.write(
                    {
                        "kind": "imu_rejected",
                        "t": round(float(t), 4),
                        "reason": str(exc).splitlines()[0][:300],
                    }
                )
            self._imu_queue = []
            for alarm in self.motion.take_alarms():  # each input alarm once (rate, units)
                self.counters["imu_alarms"] += 1
                self.log.write({**alarm.as_event(), "t": round(float(t), 4)})
        self._imu_pushed_t = t

    def _emit(self, report: FrameReport, kind: str, **details) -> None:
        ev = {"kind": kind, "t": round(float(report.t), 4), **details}
        report.events.append(ev)
        self.log.write(ev)

    def _emit_assembly(self, report: FrameReport, events) -> None:
        for ev in events:
            d = {"kind": ev.kind, "t": round(float(ev.t), 4), **ev.details}
            report.events.append(d)
            self.log.write(d)

    def _log_board_events(self, report: FrameReport) -> None:
        """The link's own events (arming, alarms, rejected frames, reconnects) into the event log."""
        take = getattr(self.board, "take_events", None)
        if take is None:
            return
        try:
            events = take()
        except Exception:
            self.counters["board_errors"] += 1
            return
        for t_link, kind, detail in events:
            self.counters[f"board_{kind}"] += 1
            self._emit(report, f"board_{kind}", detail=str(detail)[:300], link_t=round(float(t_link), 4))

    def _board_state(self) -> BoardState:
        b = self.board
        if b is None:
            return BoardState(False, False, False, False, False, False)
        right, left = b.claw_state("right"), b.claw_state("left")
        # a claw whose state is not known to be "closed" counts as commanded: deny
        return BoardState(
            bool(b.healthy),
            bool(b.armed),
            right == "open",
            left == "open",
            right not in ("open", "closed"),
            left not in ("open", "closed"),
        )

    def keep_alive(self) -> None:
        """Between frames: the board link's heartbeat and replies, so that a source waiting for
        a frame (a camera dropping frames, a paced recording) does not trip the firmware's
        heartbeat failsafe. The IMU samples that arrive wait in the queue for the next frame;
        nothing here can open a claw (only :meth:`process` asks the interlock)."""
        if self.board is None:
            return
        try:
            batch = self.board.poll()
        except Exception:  # the next frame's poll meets the fault again and reports it
            self.counters["board_errors"] += 1
            return
        if batch is not None and len(batch):
            self._imu_queue.append(batch)

    # ------------------------------------------------------------------ the frame
    def process(self, item: SourceItem, posture: Posture | None = None) -> FrameReport:
        """One frame. ``posture``: perception's result for it if already known (the benchmarks
        replay cached perception; the live agent always perceives)."""
        frame = item.frame
        t = float(frame.t)
        report = FrameReport(t, int(frame.index), None, self.spotter.current, np.zeros(6))
        if frame.index <= self.last_index or t <= self.last_t:
            self.counters["frames_out_of_order"] += 1
            report.dropped = "out of order or duplicated"
            return report
        if self.imu_from_source and len(item.imu):
            self._queue_imu(item.imu, t)
        if self.board is not None:
            try:
                batch = self.board.poll()
            except Exception as exc:  # a board link must never stop recognition
                self.counters["board_errors"] += 1
                batch = None
                self._emit(
                    report, "board_error", error=str(exc).splitlines()[0] if str(exc) else type(exc).__name__
                )
            if batch is not None and len(batch):
                self._queue_imu(batch, t)
            self._log_board_events(report)
        try:
            if posture is None:
                posture = self.perceiver.process(frame)
        except ValueError as exc:
            self.counters["frames_corrupt"] += 1
            report.dropped = f"corrupt frame: {exc}"
            self._emit(report, "frame_rejected", index=int(frame.index), reason=str(exc))
            return report
        self.last_index, self.last_t = int(frame.index), t
        self.counters["frames"] += 1
        report.posture = posture
        self.geometry.update(report, frame)
        x = self.features.push(posture)
        motion_state = (
            self.hand_motion.push(posture.left_hand_m, posture.right_hand_m)
            if self.hand_motion is not None
            else None
        )
        belief = np.zeros(6)
        belief[0] = 1.0
        if x is not None:
            symbol = self.scorer.quantize_one(x)
            decided = self.motion.decided_until_s
            seg = self._segmental
            if decided > self._gun_seen_t and seg is not None:
                seg.observe_gun(self.motion.states_at, decided)
                self._gun_seen_t = decided
            if motion_state is None or seg is None:
                step = self.spotter.step(symbol, t, self.assembly.log_prior())
            else:
                step = seg.step(symbol, t, self.assembly.log_prior(), motion_state=motion_state)
            belief = step.posterior
            self._pending.extend(step.events)
        report.belief = belief
        report.label = self.spotter.current
        self._fuse_ready(report, t, final=False)
        self._emit_assembly(report, self.assembly.tick(t))
        self._interlock(report, t, posture, belief)
        return report

    def _interlock(self, report: FrameReport, t: float, posture: Posture, belief: np.ndarray) -> None:
        g = 1 if belief[1] >= belief[2] else 2
        hyp = TakeHypothesis(g, float(belief[g]), t)
        hands = HandsObservation.from_posture(posture, *self.hand_speed.push(posture))
        board = self._board_state()
        decision = self.interlock.decide(
            t,
            hands,
            hyp,
            board,
            self.assembly.claw_loaded("right"),
            self.assembly.claw_loaded("left"),
            geometry_ok=self.geometry.ok,
        )
        for claw in decision.open_claws:
            cmd = self.board.request_open(claw) if self.board is not None else None
            if cmd is None:
                self.counters["opens_not_sent"] += 1
                self._emit(report, "claw_open_not_sent", claw=claw)
                continue
            d = getattr(decision, claw)
            rec = {
                "claw": claw,
                "command_id": cmd,
                "confidence": round(float(belief[g]), 3),
                "distance_m": round(float(d.distance_m), 4),
                "frame": int(report.index),
            }
            self.claw_opens.append({"t": t, **rec})
            self._emit(report, "claw_open", **rec)
            self._emit_assembly(report, self.assembly.mark_claw_emptied(claw, t))

    def _fuse_ready(self, report: FrameReport, now: float, final: bool) -> None:
        keep = []
        for ev in self._pending:
            covered = self.motion.decided_until_s >= ev.t_end
            if not covered and self._imu_queue:
                self._flush_imu(now)  # the samples waiting in the queue may decide it
                covered = self.motion.decided_until_s >= ev.t_end
            if not (covered or final or now - ev.t_end >= self.motion.lag_s + FUSION_EXTRA_WAIT_S):
                keep.append(ev)
                continue
            if ev.label > N_GESTURES:
                # a gesture added to the model: outside the assembly and its fusion rules; reported,
                # and the assembly only sees the time pass
                self.gestures.append({**ev.to_dict(), "label": int(ev.label), "fused": "added gesture"})
                self._emit(report, "gesture", **self.gestures[-1])
                self._emit_assembly(report, self.assembly.on_gesture(int(ev.label), ev.t_end, ev.t_start))
                continue
            verdict = self.motion.segment_verdict(ev.t_start, ev.t_end)  # the verdict and the moving share
            ll = ev.log_likelihoods[self.gesture_cols]
            res = self.fusion.apply(ll, verdict, ll * ev.n_frames)
            if ev.gun_decoded and not res.depth_only:
                # the decoder weighed the gun frame by frame with the stream's durations, order
                # and assembly around the span; relabelling the span alone would count the gun
                # twice and drop that context (docs/decisions/spotting-gun.md)
                res = replace(res, label=int(ev.label), rule="decoder")
            if res.depth_only:
                self.counters["fused_depth_only"] += 1
            # depth_label: the segment classified by its likelihoods (the paper's decision);
            # spotted_label: what the spotter's run was; label: after the IMU fusion
            details = {
                **ev.to_dict(),
                "label": int(res.label),
                "depth_label": int(res.depth_label),
                "spotted_label": int(ev.label),
                "fused": "depth-only (IMU unknown)" if res.depth_only else f"{self.fusion_kind}:{res.rule}",
                "gun": GunMotion(int(res.gun)).name.lower(),
            }
            if res.label == NO_GESTURE:
                self._emit(report, "gesture_rejected", **details)
                continue
            self.gestures.append(details)
            self._emit(report, "gesture", **details)
            self._emit_assembly(report, self.assembly.on_gesture(int(res.label), ev.t_end, ev.t_start))
        self._pending = keep

    def finish(self, t: float) -> FrameReport:
        """End of stream: finish the gesture in progress and fuse everything pending."""
        report = FrameReport(t, self.last_index, None, 0, np.zeros(6))
        self._flush_imu(t)
        self.motion.close()
        self._pending.extend(self.spotter.flush())
        self._fuse_ready(report, t, final=True)
        return report
