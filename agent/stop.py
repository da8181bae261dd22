"""SIGINT and SIGTERM as a flag: a loop checks it between frames, so a signal never cuts a
claw command, a log line or a recording chunk in half."""

from __future__ import annotations

import signal


class StopOnSignal:
    """``with StopOnSignal() as stop: while not stop.flag: ...``; the previous handlers come back on exit."""

    def __init__(self) -> None:
        self.flag = False
        self._old: dict = {}

    def __enter__(self) -> "StopOnSignal":
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                self._old[sig] = signal.signal(sig, self._handler)
            except ValueError:  # not the main thread: the caller stops the loop itself
                pass
        return self

    def _handler(self, signum, frame) -> None:
        self.flag = True

    def __exit__(self, *exc) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)
