"""``python -m agent`` and the ``gesture-agent`` command.

The first code of the agent to run: from here on a signal is a request to stop that the
command acts on between its steps (:mod:`agent.stop`), never an exception mid-import.
"""

import os
import sys

from agent.stop import remember_signals, signalled

remember_signals()


def main() -> int:
    from agent.cli import main as cli_main

    code = cli_main()
    if signalled():
        # stopped for a signal: the claws are closed and the log flushed. A signal that came
        # while a library was initialising can still make the interpreter's own shutdown end
        # the process by SIGINT, so the exit status is set here, after flushing what is left.
        import logging

        logging.shutdown()
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    return code


if __name__ == "__main__":
    sys.exit(main())
