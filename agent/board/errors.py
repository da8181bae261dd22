"""The board link's error types (raised by :meth:`agent.board.link.BoardLink.wait_ready`,
held in :attr:`agent.board.link.BoardLink.fault`)."""

from __future__ import annotations


class BoardError(RuntimeError):
    """The board cannot be used (see the message)."""


class BoardVersionError(BoardError):
    """The firmware speaks another protocol version than this agent."""


def one_line(e: object) -> str:
    """An exception (or any object) as one short line for an event or a log."""
    text = str(e).splitlines()[0] if str(e) else ""
    return (f"{type(e).__name__}: {text}" if isinstance(e, BaseException) else text)[:200]
