"""Prometheus metrics of the running agent (``--metrics 127.0.0.1:9108``, docs/deployment.md).

Fed from two sides: the event log's sink (:meth:`Metrics.write`: gestures, claw opens, cycles,
alarms, camera drops) and the frame loop's hook (:meth:`Metrics.frame`: frames, stage times,
denials, link and IMU state). The HTTP server is prometheus-client's own thread; a port already
in use is a one-line warning and the agent runs without metrics.
"""

from __future__ import annotations

import logging
import time

from agent import GESTURES
from agent.errors import InputError
from agent.records import gesture_name

log = logging.getLogger("agent.plant.metrics")

#: the board's state and the frame rate are sampled this often, not every frame (s)
SAMPLE_PERIOD_S = 0.5
#: cycle times of the motor-hose assembly (s): a nominal cycle is 20-40 s
CYCLE_BUCKETS_S = (10, 15, 20, 25, 30, 35, 40, 50, 60, 90, 120)
#: per-frame stage times (s): a frame at 30 fps has 33 ms
STAGE_BUCKETS_S = (0.0005, 0.001, 0.002, 0.005, 0.01, 0.02, 0.033, 0.05, 0.1, 0.25)
#: what the IMU state gauge can say (agent.board.link.BoardLink.imu_status)
IMU_STATES = ("ok", "fault", "unknown")
#: IMU samples from the frame source (a recording) are current while the gun's states are
#: decided this close to the frame: the detector's lag plus the agent's batching is about 1.5 s
IMU_CURRENT_S = 3.0
#: events counted as camera drops
CAMERA_DROP_KINDS = ("frame_rejected", "source_error", "time_jump")


class MetricsUnavailable(InputError):
    """--metrics given but prometheus-client is not installed."""


def parse_address(text: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise InputError(f"--metrics: must look like 127.0.0.1:9108, got {text!r}")
    return host.strip("[]"), int(port)


class Metrics:
    """The agent's metrics in a registry of their own (several agents in one process stay apart)."""

    def __init__(self):
        try:
            import prometheus_client as pc
        except ImportError:
            raise MetricsUnavailable(
                "--metrics: prometheus-client is not installed (pip install 'gesture-agent[metrics]')"
            ) from None
        self._pc = pc
        r = self.registry = pc.CollectorRegistry()
        p = "gesture_agent_"
        self.frames = pc.Counter(p + "frames", "Frames through the agent", registry=r)
        self.fps = pc.Gauge(p + "fps", "Frames per second over the last sample period", registry=r)
        self.stage = pc.Histogram(
            p + "stage_seconds",
            "Time per frame in each stage",
            ["stage"],
            buckets=STAGE_BUCKETS_S,
            registry=r,
        )
        self.gestures = pc.Counter(p + "gestures", "Gestures recognised, by class", ["gesture"], registry=r)
        self.opens = pc.Counter(p + "claw_opens", "Claw open commands sent", ["claw"], registry=r)
        self.denials = pc.Counter(
            p + "claw_denials",
            "Frames where a take was seen and the interlock denied, by the first failed condition",
            ["claw", "reason"],
            registry=r,
        )
        self.link_healthy = pc.Gauge(p + "link_healthy", "1 while the board link is healthy", registry=r)
        self.board_armed = pc.Gauge(p + "board_armed", "1 while the board is armed", registry=r)
        self.imu = pc.Enum(
            p + "imu_state", "The screwgun IMU as the board reports it", states=list(IMU_STATES), registry=r
        )
        self.camera_drops = pc.Counter(
            p + "camera_drops", "Frames lost or rejected, by kind", ["kind"], registry=r
        )
        self.cycle = pc.Histogram(
            p + "cycle_seconds", "Assembly cycle times", buckets=CYCLE_BUCKETS_S, registry=r
        )
        self.cycles_abandoned = pc.Counter(
            p + "cycles_abandoned", "Cycles timed out or abandoned", registry=r
        )
        self.anomalies = pc.Counter(p + "anomalies", "Assembly anomalies, by code", ["code"], registry=r)
        self.alarms = pc.Counter(p + "alarms", "Alarm events, by what raised them", ["alarm"], registry=r)
        self.geometry_alarms = pc.Counter(p + "geometry_alarms", "Geometry watch alarms", registry=r)
        self.events = pc.Counter(p + "events", "Events of the event log, by kind", ["kind"], registry=r)
        for g in GESTURES[1:]:
            self.gestures.labels(g)
        self._server = None
        self._last_sample = -1e18
        self._frames_at_sample = 0
        self._n_frames = 0
        self._t_perc0 = 0.0
        self._t_perc1 = 0.0

    # ------------------------------------------------------------------ HTTP
    def serve(self, host: str, port: int) -> bool:
        try:
            self._server, _ = self._pc.start_http_server(port, addr=host, registry=self.registry)
        except OSError as exc:
            log.warning("--metrics %s:%d: %s; running without metrics", host, port, exc.strerror or exc)
            return False
        return True

    @property
    def port(self) -> int | None:
        return None if self._server is None else int(self._server.server_address[1])

    def close(self) -> None:
        if self._server is not None:
            self._server.shutdown()
            self._server.server_close()
            self._server = None

    # ------------------------------------------------------------------ the event log's sink
    def write(self, event: dict) -> None:
        kind = str(event.get("kind", ""))
        self.events.labels(kind).inc()
        if kind == "gesture":
            label = event.get("label")
            name = gesture_name(label)
            if name not in ("?", GESTURES[0]):
                self.gestures.labels(name).inc()
        elif kind == "claw_open":
            self.opens.labels(str(event.get("claw"))).inc()
        elif kind == "cycle_complete":
            ct = event.get("cycle_time_s")
            if isinstance(ct, (int, float)):
                self.cycle.observe(float(ct))
        elif kind in ("cycle_timeout", "cycle_abandoned"):
            self.cycles_abandoned.inc()
        elif kind == "anomaly":
            self.anomalies.labels(str(event.get("code"))).inc()
        elif kind == "alarm":
            what = str(event.get("alarm") or event.get("what") or event.get("source") or "other")
            self.alarms.labels(what).inc()
            if "geometry" in (what, event.get("source"), event.get("what")):
                self.geometry_alarms.inc()
        elif kind in CAMERA_DROP_KINDS:
            self.camera_drops.labels(kind).inc()

    # ------------------------------------------------------------------ the frame loop's hook
    def instrument(self, agent) -> None:
        """Time perception and see the interlock's decisions: the agent's own objects keep every
        attribute; only their method is looked up through a timing/counting wrapper."""
        perceiver, interlock = agent.perceiver, agent.interlock
        process, decide = perceiver.process, interlock.decide

        def timed_process(frame):
            self._t_perc0 = time.perf_counter()
            try:
                return process(frame)
            finally:
                self._t_perc1 = time.perf_counter()

        def counted_decide(*args, **kwargs):
            decision = decide(*args, **kwargs)
            for d in (decision.right, decision.left):
                if not d.open and d.failed and d.failed[0] != "gesture":
                    self.denials.labels(d.claw, d.failed[0]).inc()
            return decision

        perceiver.process = timed_process
        interlock.decide = counted_decide

    def frame(self, agent, report) -> None:
        now = time.perf_counter()
        if report.dropped:
            if report.dropped.startswith("out of order"):
                self.camera_drops.labels("out_of_order").inc()
            return
        self._n_frames += 1
        self.frames.inc()
        if self._t_perc1 >= self._t_perc0 > 0:
            self.stage.labels("perception").observe(self._t_perc1 - self._t_perc0)
            self.stage.labels("recognition").observe(max(0.0, now - self._t_perc1))
        if now - self._last_sample >= SAMPLE_PERIOD_S:
            if self._last_sample > 0:
                self.fps.set((self._n_frames - self._frames_at_sample) / (now - self._last_sample))
            self._last_sample, self._frames_at_sample = now, self._n_frames
            b = agent.board
            status = "unknown"
            try:
                if b is not None:
                    self.link_healthy.set(1.0 if b.healthy else 0.0)
                    self.board_armed.set(1.0 if b.armed else 0.0)
                if agent.imu_from_source:
                    current = report.t - agent.motion.decided_until_s < IMU_CURRENT_S
                    status = "ok" if current else "unknown"
                elif b is not None:
                    status = str(getattr(b, "imu_status", "unknown"))
            except Exception:  # a board that cannot say is unknown, and never the loop's problem
                status = "unknown"
            self.imu.state(status if status in IMU_STATES else "unknown")
