"""gesture-agent check: validate the config, the model and the board."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from agent.cli.common import one_line


def cmd_check(args) -> int:
    """Validate the cell config, the model directory and (if a port is given) the board."""
    from agent import models_dir
    from agent.config import ConfigError, load_config

    ok = True
    cfg = None
    try:
        cfg = load_config(args.config)
        print(f"config ok: {cfg.name} ({args.config or 'models/cell.yaml'})")
    except ConfigError as exc:
        print(f"config error: {one_line(exc)}", file=sys.stderr)
        ok = False
    if cfg is not None:
        ok &= check_view(cfg)
    from agent.recognition.model_files import ModelFileError, check_model_dir

    model = Path(args.model) if args.model else models_dir() / "default"
    try:
        print(f"model ok: {check_model_dir(model)}")
    except ModelFileError as exc:
        print(f"model error: {one_line(exc)}", file=sys.stderr)
        ok = False
    port = args.port or (cfg.board.port if cfg is not None else "")
    if port:
        ok &= check_board(port, cfg, args.timeout)
    else:
        print("board: not checked (no port in the config; give --port)")
    return 0 if ok else 1


def check_view(cfg) -> bool:
    """The statures whose heads the config's camera sees over the bench edge (one line)."""
    from agent.commissioning.view import STATURES_M, tallest_worker_in_view

    tallest = tallest_worker_in_view(cfg.camera, cfg.bench.x_range_m, cfg.bench.y_range_m[0])
    if tallest is None:
        print(
            f"camera view error: the camera does not see a {STATURES_M[0]:.2f} m worker's head over the "
            "bench's worker-side edge (docs/commissioning.md, \"The worker's head in view\")",
            file=sys.stderr,
        )
        return False
    warn = (
        " (taller heads leave the image or come inside its minimum range)" if tallest < STATURES_M[1] else ""
    )
    print(f"camera view ok: workers {STATURES_M[0]:.2f}-{tallest:.2f} m tall{warn}")
    return True


def check_board(port: str, cfg, timeout_s: float) -> bool:
    from agent.board.link import BoardLink

    try:
        link = BoardLink(port, cfg.board if cfg is not None else None, auto_arm=False)
    except Exception as exc:
        print(f"board error: {port}: {one_line(exc)}", file=sys.stderr)
        return False
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and not link.healthy and link.fault is None:
        link.poll()
        time.sleep(0.01)
    try:
        if link.fault is not None:
            print(f"board error: {port}: {one_line(link.fault)}", file=sys.stderr)
            return False
        if not link.healthy:
            print(
                f"board error: {port}: no answer within {timeout_s:.1f} s (state {link.state})",
                file=sys.stderr,
            )
            return False
        h = link.hello
        print(
            f"board ok: {port}: firmware {getattr(h, 'firmware_version', '?')}, protocol {getattr(h, 'protocol_version', '?')}, "
            f"IMU {link.imu_status}"
        )
        return True
    finally:
        link.close()


def register(sub) -> None:
    check = sub.add_parser("check", help="validate config, model and board; exit 1 if any is wrong")
    check.add_argument("--config", default=argparse.SUPPRESS, help="cell config YAML")
    check.add_argument("--model", default=argparse.SUPPRESS, help="model directory (default: models/default)")
    check.add_argument(
        "--port", default=None, help="serial port of the board (default: board.port of the config)"
    )
    check.add_argument("--timeout", type=float, default=4.0, help="seconds to wait for the board")
    check.set_defaults(func=cmd_check)
