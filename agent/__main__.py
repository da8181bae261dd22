"""``python -m agent`` and the ``gesture-agent`` command.

A signal may come while the agent is still importing its libraries: this module, the first
code of the agent to run, remembers it instead of dying mid-import, and :func:`agent.cli.main`
then stops cleanly before opening anything.
"""

import signal
import sys

_early_signals: list[int] = []


def _remember(signum, frame):
    _early_signals.append(signum)


for _sig in (signal.SIGINT, signal.SIGTERM):
    signal.signal(_sig, _remember)


def main() -> int:
    from agent.cli import main as cli_main

    try:
        code = cli_main(early_signals=_early_signals)
    except KeyboardInterrupt:  # a signal between the command's end and here: all is closed already
        code = 0
    # the claws are closed and the log flushed: a signal from here on must not turn a clean
    # exit into Python's death by SIGINT
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_IGN)
    return code


if __name__ == "__main__":
    sys.exit(main())
