"""The board link's states and transitions, declared as data.

:data:`TRANSITIONS` maps a trigger to the states it applies in and where each goes; a trigger
that does not apply in the current state leaves it unchanged (e.g. ``disarmed`` while still
waiting for the heartbeat).  :class:`agent.board.link.BoardLink` moves only through
:func:`next_state`, so this table is the whole lifecycle::

    closed/backoff --opened--> wait_banner --hello_out--> hello_sent --session--> wait_heartbeat
    wait_heartbeat --arm_sent--> arming --armed--> ready
    arming --arm_failed--> wait_heartbeat      (NACK or no answer; retried with back-off)
    arming/ready --disarmed--> wait_heartbeat  (host DISARM, board disarmed, alarm)
    any session state --hello_out--> hello_sent (board reset, session lost, board silent)
    any open state --lost--> backoff --opened--> ...
"""

from __future__ import annotations

from enum import StrEnum


class LinkState(StrEnum):
    """Where the link is; a ``str`` so ``link.state == "ready"`` and f-strings read naturally."""

    CLOSED = "closed"
    BACKOFF = "backoff"
    WAIT_BANNER = "wait_banner"
    HELLO_SENT = "hello_sent"
    WAIT_HEARTBEAT = "wait_heartbeat"
    ARMING = "arming"
    READY = "ready"
    VERSION_MISMATCH = "version_mismatch"


S = LinkState

#: States in which the board has accepted our HOST_HELLO (heartbeats flow).
SESSION_STATES = frozenset({S.WAIT_HEARTBEAT, S.ARMING, S.READY})
#: States with the port open.
OPEN_STATES = frozenset({S.WAIT_BANNER, S.HELLO_SENT, S.VERSION_MISMATCH}) | SESSION_STATES

TRANSITIONS: dict[str, dict[LinkState, LinkState]] = {
    "opened": {S.CLOSED: S.WAIT_BANNER, S.BACKOFF: S.WAIT_BANNER},
    "open_failed": {S.CLOSED: S.BACKOFF, S.BACKOFF: S.BACKOFF},
    "lost": {s: S.BACKOFF for s in OPEN_STATES | {S.CLOSED, S.BACKOFF}},
    "close": {s: S.CLOSED for s in S},
    # a wrong-version board that is reflashed sends a good banner: start the handshake again
    "hello_out": {s: S.HELLO_SENT for s in OPEN_STATES},
    "session": {S.HELLO_SENT: S.WAIT_HEARTBEAT},
    "version_mismatch": {s: S.VERSION_MISMATCH for s in OPEN_STATES},
    "arm_sent": {S.WAIT_HEARTBEAT: S.ARMING},
    "armed": {S.ARMING: S.READY},
    "arm_failed": {S.ARMING: S.WAIT_HEARTBEAT},
    "disarmed": {S.ARMING: S.WAIT_HEARTBEAT, S.READY: S.WAIT_HEARTBEAT},
}


def next_state(state: LinkState, trigger: str) -> LinkState:
    """Where ``trigger`` takes ``state`` (itself if the trigger does not apply there).

    Raises
    ------
    KeyError
        If ``trigger`` is not in :data:`TRANSITIONS` (a programming error, not a board fault).
    """
    return TRANSITIONS[trigger].get(state, state)
