"""Drive a CellAgent from a FrameSource: pacing, live status, faults, clean shutdown.

The loop owns what can go wrong around the agent: a source that raises or stalls (degraded:
claws closed, recovery when frames return), SIGINT/SIGTERM (claws closed, log flushed, exit 0).
"""

from __future__ import annotations

import signal
import sys
import time
from dataclasses import dataclass, field

from agent import GESTURES
from agent.online.runtime import CellAgent

#: no frame for this long = the source has stalled: claws are closed and the state is degraded
STALL_S = 0.5


@dataclass
class LoopResult:
    n_frames: int = 0
    wall_s: float = 0.0
    degraded_episodes: int = 0
    source_errors: list = field(default_factory=list)
    stopped_by_signal: bool = False
    truths: list = field(default_factory=list)  # (t, FrameTruth) when the source has truth

    @property
    def fps(self) -> float:
        return self.n_frames / self.wall_s if self.wall_s > 0 else 0.0


class _Stop:
    def __init__(self):
        self.flag = False
        self._old = {}

    def __enter__(self):
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                self._old[sig] = signal.signal(sig, self._handler)
            except ValueError:  # not the main thread
                pass
        return self

    def _handler(self, signum, frame):
        self.flag = True

    def __exit__(self, *exc):
        for sig, old in self._old.items():
            signal.signal(sig, old)


def status_line(agent: CellAgent, report, fps: float) -> str:
    a = agent.assembly
    b = agent.board
    claws = "-"
    if b is not None:
        claws = f"R:{b.claw_state('right')} L:{b.claw_state('left')}" + ("" if b.healthy else " (link down)")
    gesture = GESTURES[report.label] if report.label else "-"
    return (f"{fps:6.1f} fps | t {report.t:7.2f} s | gesture {gesture:>4} | step {a.step}/{a.n_steps} "
            f"({a.state}) | cycles {a.n_cycles_complete} | claws {claws}")


def run(agent: CellAgent, source, realtime: bool = False, status: bool = False, keep_truth: bool = False,
        max_frames: int | None = None) -> LoopResult:
    res = LoopResult()
    it = iter(source)
    fps_nominal = agent.fps
    t_wall0 = time.perf_counter()
    t_src0 = None
    last_status = 0.0
    degraded = False
    last_frame_wall = time.perf_counter()
    report = None
    with _Stop() as stop:
        while not stop.flag:
            if max_frames is not None and res.n_frames >= max_frames:
                break
            try:
                item = next(it)
            except StopIteration:
                break
            except Exception as exc:  # the source failed: close the claws and try again
                res.source_errors.append(f"{type(exc).__name__}: {exc}")
                if not degraded:
                    degraded = True
                    res.degraded_episodes += 1
                    _close_claws(agent, "frame source failed")
                if len(res.source_errors) > 50:
                    break
                time.sleep(0.05)
                continue
            now = time.perf_counter()
            if now - last_frame_wall > STALL_S and res.n_frames:
                if not degraded:
                    res.degraded_episodes += 1
                    _close_claws(agent, "frame source stalled")
            degraded = False
            last_frame_wall = now
            if realtime:
                if t_src0 is None:
                    t_src0 = item.frame.t - (now - t_wall0)
                wait = (item.frame.t - t_src0) - (time.perf_counter() - t_wall0)
                if wait > 0:
                    time.sleep(wait)
            report = agent.process(item)
            res.n_frames += 1
            if keep_truth and item.truth is not None:
                res.truths.append((item.frame.t, item.truth))
            if status and time.perf_counter() - last_status > 0.2:
                last_status = time.perf_counter()
                fps = res.n_frames / max(last_status - t_wall0, 1e-9)
                sys.stdout.write("\r" + status_line(agent, report, min(fps, 9999) if not realtime else min(fps, fps_nominal * 1.05)))
                sys.stdout.flush()
        res.stopped_by_signal = stop.flag
    res.wall_s = time.perf_counter() - t_wall0
    if report is not None:
        agent.finish(report.t)
    _close_claws(agent, "stopped")
    agent.log.close()
    if status:
        sys.stdout.write("\n")
    return res


def _close_claws(agent: CellAgent, why: str) -> None:
    if agent.board is not None:
        try:
            agent.board.close_all()
        except Exception:  # closing is best effort: the firmware closes on its own without heartbeats
            agent.counters["close_failed"] += 1
    agent.log.write({"kind": "claws_closed", "reason": why})
