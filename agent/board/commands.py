"""Claw command tracking for the board link: ids, answers, time-outs, what each claw is known to be.

:class:`CommandBook` holds the commands in flight; a claw with a command in flight, or whose
last command went unanswered, is not known to be closed (``"unknown"``) until the board says.
An answer counts only if it names a command in flight with the SEQ that carried it: a late
answer (after the time-out), a duplicate or a stray ACK changes nothing.
"""

from __future__ import annotations

from dataclasses import dataclass

from agent.board.protocol import Ack, Claw, Reason
from agent.records import CLAWS

CLAW_NAMES = CLAWS  # the claw codes below follow this order
CLAW_CODES = {"right": Claw.RIGHT, "left": Claw.LEFT}
#: Answered commands kept for :meth:`CommandBook.get` (older ones are forgotten).
_KEEP_ANSWERED = 256


@dataclass
class Command:
    """A claw command sent to the board and what became of it."""

    cmd_id: int
    claw: str
    action: str  # 'open' | 'close'
    sent_t: float
    deadline_ms: int
    result: str = "pending"  # 'pending' | 'acked' | 'nacked' | 'timeout'
    reason: Reason | None = None
    answered_t: float | None = None
    seq: int | None = None  # SEQ of the frame that carried it


class CommandBook:
    """Commands in flight and the known state of each claw."""

    def __init__(self) -> None:
        self.commands: dict[int, Command] = {}
        self.pending: dict[int, Command] = {}
        self.claw_known: dict[str, str] = {name: "closed" for name in CLAW_NAMES}
        self._next_id = 1
        self.n_timeouts = 0
        self.n_unmatched = 0

    def next_id(self) -> int:
        return self._next_id

    def add(self, cmd: Command) -> None:
        self._next_id = self._next_id % 0xFFFF + 1
        self.commands[cmd.cmd_id] = cmd
        self.pending[cmd.cmd_id] = cmd
        if len(self.commands) > 2 * _KEEP_ANSWERED:
            for old in sorted(self.commands)[:_KEEP_ANSWERED]:
                if self.commands[old].result != "pending":
                    del self.commands[old]

    def claw_pending(self, name: str) -> bool:
        return any(c.claw == name for c in self.pending.values())

    def answer(self, ok: bool, a: Ack, now: float) -> Command | None:
        """Apply an ACK (``ok``) or NACK of a CLAW frame; the command it answers, or None if
        it answers none in flight (counted in ``n_unmatched``)."""
        cmd = self.pending.get(a.cmd_id)
        if cmd is None or (cmd.seq is not None and cmd.seq != a.ref_seq):
            self.n_unmatched += 1
            return None
        del self.pending[a.cmd_id]
        cmd.result = "acked" if ok else "nacked"
        cmd.reason = Reason(a.reason)
        cmd.answered_t = now
        if ok:
            self.claw_known[cmd.claw] = "open" if cmd.action == "open" else "closed"
        return cmd

    def expired(self, now: float, timeout_s: float) -> list[Command]:
        return [c for c in self.pending.values() if now - c.sent_t > timeout_s]

    def time_out(self, cmd: Command, now: float) -> None:
        # The claw may or may not have moved: 'unknown' until the next STATUS says.
        self.pending.pop(cmd.cmd_id, None)
        cmd.result = "timeout"
        cmd.answered_t = now
        self.n_timeouts += 1
        self.claw_known[cmd.claw] = "unknown"

    def all_closed(self) -> None:
        """The board has closed both claws (reset, alarm)."""
        self.claw_known = {name: "closed" for name in CLAW_NAMES}

    def from_status(self, states: dict[str, bool]) -> None:
        """A STATUS: ``states[name]`` is True for an open claw; claws with a command in flight
        keep their state until the answer."""
        for name, is_open in states.items():
            if not self.claw_pending(name):
                self.claw_known[name] = "open" if is_open else "closed"
