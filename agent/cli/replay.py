"""gesture-agent replay: a recording through the agent on the virtual board."""

from __future__ import annotations

import argparse

from agent.cli.common import (
    agent_options,
    check_complete,
    load_config,
    load_model,
    open_recording,
    shutdown_link,
    summary,
)
from agent.stop import check_stop


class _Clocked:
    """A recording whose frame times drive a :class:`agent.online.demo.SimClock`."""

    def __init__(self, rec, clock):
        self.rec, self.clock = rec, clock
        self.path = rec.path

    def __len__(self) -> int:
        return len(self.rec)

    def __iter__(self):
        for item in self.rec:
            t = float(item.frame.t)
            if t == t and abs(t) < 1e12 and t > self.clock.t:  # the clock only moves forward
                self.clock.t = t
            yield item

    def __getattr__(self, name):
        return getattr(self.rec, name)


def cmd_replay(args) -> int:
    """A recording through the agent (claws on the virtual board), scored if it has truth."""
    import numpy as np

    from agent.board.link import BoardLink
    from agent.board.virtual_board import VirtualBoard
    from agent.online.demo import SimClock
    from agent.online.evaluate import score_run
    from agent.online.geometry import refuse_mismatched_cell, startup_frames
    from agent.online.loop import run
    from agent.online.runtime import CellAgent
    from agent.plant.hooks import Plant

    cfg = load_config(args.config)
    model = load_model(args.model)
    check_stop()
    rec = open_recording(args.recording)
    try:
        cfg = cfg.with_camera(rec.camera_config)
        refuse_mismatched_cell(cfg, startup_frames(rec))
        # the virtual board runs on the recording's clock: a fast replay is the same as a paced one
        clock = SimClock()
        board = VirtualBoard(clock=clock)
        plant = Plant.from_args(cfg, args, worker=str(rec.meta.get("worker_id", "")))
        log = plant.event_log(args.log)
        try:
            agent = CellAgent(cfg, model, None, spotter=args.spotter, log=log)
            check_stop()
            link = BoardLink(board.serial(), cfg.board, clock=clock)
            agent.board = link
            try:
                res = run(
                    agent,
                    _Clocked(rec, clock),
                    realtime=not args.fast,
                    status=not args.quiet,
                    keep_truth=True,
                    hooks=plant,
                )
            finally:
                shutdown_link(link)
        finally:
            log.close()
            plant.close()
    finally:
        rec.close()
    segs = rec.segments
    if segs is not None and res.truths:
        ft = np.array([t for t, _ in res.truths])
        hand_at = {
            "right": np.array([tr.hand_at_right_claw for _, tr in res.truths]),
            "left": np.array([tr.hand_at_left_claw for _, tr in res.truths]),
        }
        seg = np.stack([segs["label"], segs["t_start"], segs["t_end"]], 1)
        seg = seg[seg[:, 2] <= ft[-1] + 1e-9]
        score = score_run(agent.gestures, agent.claw_opens, seg, ft, hand_at)
    else:
        score = None
    summary({"result": res, "score": score, "agent": agent}, args.log)
    check_complete(res, rec, "replay")
    return 0


def register(sub) -> None:
    rp = sub.add_parser(
        "replay", help="a recording through the agent (virtual board), scored against its truth"
    )
    rp.add_argument("recording")
    rp.add_argument(
        "--fast", action="store_true", default=argparse.SUPPRESS, help="as fast as the machine goes"
    )
    agent_options(rp)
    rp.set_defaults(func=cmd_replay)
