"""gesture-agent run: the real cell."""

from __future__ import annotations

from agent.cli.common import (
    agent_options,
    check_complete,
    load_config,
    load_model,
    open_recording,
    shutdown_link,
    summary,
)
from agent.errors import InputError
from agent.stop import check_stop


def cmd_run(args) -> int:
    """The real cell: a board on a serial port, frames from a depth camera or a recording."""
    from agent.board.link import BoardLink
    from agent.online.geometry import refuse_mismatched_cell, startup_frames
    from agent.online.loop import run
    from agent.online.runtime import CellAgent
    from agent.plant.hooks import Plant

    cfg = load_config(args.config)
    model = load_model(args.model)
    port = args.port or cfg.board.port
    if not port:
        raise InputError("board.port: empty (give --port or set it in the config)")
    check_stop()
    if args.recording:
        source = open_recording(args.recording)
        realtime = True
    elif args.camera is not None:
        from agent.camera import DepthCamera

        source = DepthCamera(cfg.camera, args.camera)
        realtime = False
    else:
        from agent.config import LIVE_SOURCE_KINDS
        from agent.sources import open_source

        if cfg.source.kind not in LIVE_SOURCE_KINDS:
            # a real board is never driven by virtual frames or by a recording the config names
            raise InputError(
                f"source.kind: run drives a real board from a live camera "
                f"({', '.join(LIVE_SOURCE_KINDS)}), got {cfg.source.kind!r}; use --recording to play one"
            )
        source = open_source(cfg.source, cfg.camera)
        realtime = False
    cfg = cfg.with_camera(source.camera_config)
    try:
        # before the board is opened: a config the cell contradicts never arms it
        refuse_mismatched_cell(cfg, startup_frames(source))
    except BaseException:
        if hasattr(source, "close"):
            source.close()
        raise
    plant = Plant.from_args(cfg, args)  # before the port: an extra missing is refused with claws untouched
    link = BoardLink(port, cfg.board)
    log = plant.event_log(args.log)
    try:
        agent = CellAgent(cfg, model, link, spotter=args.spotter, log=log, imu_from_source=False)
        check_stop()
        res = run(agent, source, realtime=realtime, status=not args.quiet, hooks=plant)
    finally:
        log.close()
        plant.close()
        shutdown_link(link)
        if hasattr(source, "close"):
            source.close()
    summary({"result": res, "score": None, "agent": agent}, args.log)
    check_complete(res, source, "run")
    return 0


def register(sub) -> None:
    run = sub.add_parser("run", help="the real cell: board on a serial port, depth camera or recording")
    run.add_argument(
        "--port", default=None, help="serial port of the board (default: board.port of the config)"
    )
    run.add_argument("--recording", default=None, help="play a recording instead of the camera")
    run.add_argument(
        "--camera",
        type=int,
        default=None,
        help="OpenNI2 device index (default: the camera of the config's source: section)",
    )
    agent_options(run)
    run.set_defaults(func=cmd_run)
