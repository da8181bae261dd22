"""Drive a CellAgent from a FrameSource: pacing, live status, faults, clean shutdown.

The loop owns what can go wrong around the agent: a source that raises or stalls (degraded:
claws closed, recovery when frames return), SIGINT/SIGTERM (claws closed, log flushed, exit 0),
a recording whose clock jumps (reported and skipped: pacing never waits longer than
:data:`MAX_PACING_WAIT_S`). A source that cannot go on (a damaged recording, a camera that
keeps failing) ends the run with :attr:`LoopResult.stop_reason` set, never silently.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field

from agent.online.runtime import CellAgent
from agent.records import gesture_name
from agent.stop import StopOnSignal

#: no frame for this long = the source has stalled: claws are closed and the state is degraded
STALL_S = 0.5
#: real-time pacing waits at most this long for a frame: a longer gap in a recording's clock is
#: a jump (an edited or damaged file), reported once and skipped
MAX_PACING_WAIT_S = 1.0
#: pacing sleeps in slices this long so that a signal stops the loop at once
SLEEP_SLICE_S = 0.05
#: a live source failing this many times in a row (no frame between) ends the run
MAX_SOURCE_ERRORS = 50


@dataclass
class LoopResult:
    n_frames: int = 0
    wall_s: float = 0.0
    degraded_episodes: int = 0
    source_errors: list = field(default_factory=list)
    stopped_by_signal: bool = False
    stop_reason: str = ""  # why the run ended before its source did ("" = it did not)
    source_errors_total: int = 0
    time_jumps: int = 0  # gaps in the source's clock that pacing skipped
    truths: list = field(default_factory=list)  # (t, FrameTruth) when the source has truth

    @property
    def fps(self) -> float:
        return self.n_frames / self.wall_s if self.wall_s > 0 else 0.0


def status_line(agent: CellAgent, report, fps: float) -> str:
    a = agent.assembly
    b = agent.board
    claws = "-"
    if b is not None:
        claws = f"R:{b.claw_state('right')} L:{b.claw_state('left')}" + ("" if b.healthy else " (link down)")
    gesture = gesture_name(report.label) if report.label else "-"
    return (
        f"{fps:6.1f} fps | t {report.t:7.2f} s | gesture {gesture:>4} | step {a.step}/{a.n_steps} "
        f"({a.state}) | cycles {a.n_cycles_complete} | claws {claws}" + geometry_note(agent)
    )


def geometry_note(agent: CellAgent) -> str:
    """The geometry watch on the status line: nothing while it agrees, else its state."""
    g = getattr(agent, "geometry", None)
    return "" if g is None or g.ok else f" | {g.status}"


def run(
    agent: CellAgent,
    source,
    realtime: bool = False,
    status: bool = False,
    keep_truth: bool = False,
    max_frames: int | None = None,
    hooks=None,
) -> LoopResult:
    """Feed ``source``'s items to ``agent`` until the source ends, fails for good or a signal.

    A source with a length (a recording) is finite: an error reading it ends the run, since
    reading on would skip what it could not read. A live source is retried, claws closed.
    ``hooks`` (:class:`agent.plant.hooks.Plant`): ``started(agent)``, ``frame(agent, report)``
    after each frame, ``stopped(agent)``; they must not block.
    """
    res = LoopResult()
    finite = hasattr(source, "__len__")
    it = iter(source)
    if hasattr(source, "idle"):
        # a source waiting for its next frame keeps the board's heartbeat going: dropped or late
        # frames must not trip the firmware's failsafe (the interlock still wants a fresh frame)
        source.idle = agent.keep_alive
    fps_nominal = agent.fps
    t_wall0 = time.perf_counter()
    t_src0 = None
    last_status = 0.0
    degraded = False
    last_frame_wall = time.perf_counter()
    errors_in_row = 0
    report = None
    with StopOnSignal() as stop:
        if hooks is not None:
            hooks.started(agent)
        while not stop.flag:
            if max_frames is not None and res.n_frames >= max_frames:
                break
            try:
                item = next(it)
            except StopIteration:
                break
            except Exception as exc:  # the source failed: close the claws and try again
                res.source_errors_total += 1
                if len(res.source_errors) >= 100:  # a long shift keeps the latest, counts them all
                    del res.source_errors[0]
                res.source_errors.append(f"{type(exc).__name__}: {_first_line(exc)}")
                if not degraded:
                    degraded = True
                    res.degraded_episodes += 1
                    _close_claws(agent, "frame source failed")
                agent.log.write({"kind": "source_error", "error": res.source_errors[-1]})
                if finite:
                    res.stop_reason = f"the source failed: {res.source_errors[-1]}"
                    break
                errors_in_row += 1
                if errors_in_row > MAX_SOURCE_ERRORS:
                    res.stop_reason = (
                        f"the source failed {errors_in_row} times in a row: {res.source_errors[-1]}"
                    )
                    break
                time.sleep(SLEEP_SLICE_S)
                agent.keep_alive()
                continue
            errors_in_row = 0
            now = time.perf_counter()
            if now - last_frame_wall > STALL_S and res.n_frames and not degraded:
                res.degraded_episodes += 1
                _close_claws(agent, "frame source stalled")
            degraded = False
            last_frame_wall = now
            if realtime:
                t_src0 = _pace(agent, res, stop, item.frame.t, t_src0, t_wall0)
                if stop.flag:
                    break
            report = agent.process(item)
            res.n_frames += 1
            if hooks is not None:
                hooks.frame(agent, report)
            if keep_truth and item.truth is not None:
                res.truths.append((item.frame.t, item.truth))
            if status and time.perf_counter() - last_status > 0.2:
                last_status = time.perf_counter()
                fps = res.n_frames / max(last_status - t_wall0, 1e-9)
                sys.stdout.write(
                    "\r"
                    + status_line(
                        agent, report, min(fps, 9999) if not realtime else min(fps, fps_nominal * 1.05)
                    )
                )
                sys.stdout.flush()
        res.wall_s = time.perf_counter() - t_wall0
        # still under the stop handlers: a second signal cannot cut the shutdown short
        try:
            if report is not None:
                agent.finish(report.t)
        finally:
            _close_claws(agent, "stopped")
            if hooks is not None:
                hooks.stopped(agent)
            agent.log.close()
        res.stopped_by_signal = stop.flag
    if status:
        sys.stdout.write("\n")
    return res


def _pace(agent: CellAgent, res: LoopResult, stop: StopOnSignal, t_frame: float, t_src0, t_wall0: float):
    """Wait until the frame's time on the wall clock; returns the (possibly re-anchored) origin."""
    now = time.perf_counter() - t_wall0
    if not math.isfinite(t_frame):
        return t_src0  # the agent drops it; nothing to wait for
    if t_src0 is None:
        return t_frame - now
    wait = (t_frame - t_src0) - now
    if wait > MAX_PACING_WAIT_S or wait < -MAX_PACING_WAIT_S:
        # a jump in the source's clock: play on from here instead of waiting (or racing) for it
        res.time_jumps += 1
        agent.log.write({"kind": "time_jump", "t": round(float(t_frame), 4), "gap_s": round(float(wait), 3)})
        return t_frame - now
    end = time.perf_counter() + max(wait, 0.0)
    while not stop.flag:
        left = end - time.perf_counter()
        if left <= 0:
            break
        time.sleep(min(left, SLEEP_SLICE_S))
        agent.keep_alive()
    return t_src0


def _first_line(exc: BaseException) -> str:
    text = str(exc).splitlines()
    return text[0][:300] if text else ""


def _close_claws(agent: CellAgent, why: str) -> None:
    if agent.board is not None:
        try:
            agent.board.close_all()
        except Exception:  # closing is best effort: the firmware closes on its own without heartbeats
            agent.counters["close_failed"] += 1
    agent.log.write({"kind": "claws_closed", "reason": why})
