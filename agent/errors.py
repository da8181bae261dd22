"""The one base class of every error that user input can cause.

Configs, recordings, model directories, calibration frames and devices each raise their own
subclass (:class:`agent.config.ConfigError`, :class:`agent.recording.RecordingError`, ...),
with a one-line message naming what is wrong. The command line turns any of them into that
line on stderr and exit code 1; anything else escaping is a bug in the agent.
"""

from __future__ import annotations


class InputError(ValueError):
    """Input the agent cannot use; the message is one line and names what is wrong."""
