"""The host side of the board link: :class:`BoardLink`, polled once per camera frame.

What it does, without ever blocking the frame loop (every call returns at once):

- opens the port (a device, any pyserial URL such as ``loop://``, or a pyserial-like object
  such as :meth:`agent.board.virtual_board.VirtualBoard.serial`), waits for the HELLO banner
  (opening an Uno's port resets it through DTR), and sends its own HELLO when no banner comes;
- checks the protocol version (a mismatch is a :class:`BoardVersionError` in :attr:`fault`,
  the link stays down and nothing is sent);
- sends a HEARTBEAT every ``heartbeat_period_s`` and arms the board once the board has seen one;
- turns IMU frames into :class:`agent.records.ImuBatch` samples (board and host timestamps);
- sends claw commands with an id, a deadline on the board's clock (the board refuses an OPEN
  that arrives after it) and an ACK time-out; a command that cannot go out now is refused
  (``None``), never queued for later;
- notices a reset board (a banner in mid-session), a silent board and an unplugged cable, and
  reconnects with exponential back-off.
"""

from __future__ import annotations

import logging
import time
from collections import deque
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
import serial

from agent.board.frames import Frame, FrameParser, encode_frame
from agent.board.protocol import (
    ACCEL_LSB_PER_G,
    GYRO_LSB_PER_DPS,
    PROTO_VERSION,
    Ack,
    Action,
    Alarm,
    AlarmReport,
    Claw,
    ClawCommand,
    ClawState,
    ErrorReply,
    Flag,
    Hello,
    ImuHealth,
    ImuSample,
    Msg,
    PayloadError,
    Reason,
    ResetCause,
    Status,
    decode_payload,
)
from agent.records import ImuBatch

log = logging.getLogger(__name__)

STANDARD_GRAVITY_MPS2 = 9.80665
_CLAWS = {"right": Claw.RIGHT, "left": Claw.LEFT}


def _cause_name(code: int) -> str:
    return ResetCause(code).name if code in ResetCause._value2member_map_ else f"code {code}"


class BoardError(RuntimeError):
    """The board cannot be used (see the message)."""


class BoardVersionError(BoardError):
    """The firmware speaks another protocol version than this agent."""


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


class BoardLink:
    """Non-blocking link to the claw/IMU board.

    Parameters
    ----------
    port : str or serial-like object
        A device (``/dev/ttyACM0``), a pyserial URL (``loop://``), or an object with the
        pyserial methods ``read``, ``write``, ``in_waiting`` and ``close`` (and ``open`` to
        reconnect), e.g. ``VirtualBoard().serial()``.
    config : agent.config.BoardConfig, optional
        ``baudrate``, ``heartbeat_period_s``, ``ack_timeout_s`` (defaults: the config's).
    clock : callable
        Monotonic seconds; host timestamps of IMU samples use it.
    auto_arm, banner_timeout_s, link_timeout_s, reopen_after_s, backoff_s
        Default to the config's values (``models/cell.yaml``, section ``board``); given here,
        they override it.
    auto_arm : bool
        Arm as soon as the board has a session and a heartbeat, and again after an alarm or a
        reset.  With False, call :meth:`arm`.
    banner_timeout_s : float
        How long to wait for the banner after opening before sending HELLO unasked (an Uno
        with its bootloader takes about 1.6 s).
    link_timeout_s : float
        No frame from the board for this long: the link is unhealthy and resynchronises
        (3 heartbeat periods + 0.1 s by default).
    reopen_after_s : float
        Still nothing this long after that: close and reopen the port.
    backoff_s : (float, float)
        First and largest delay between reconnection attempts (doubling).
    """

    def __init__(
        self,
        port: Any,
        config=None,
        *,
        clock: Callable[[], float] = time.monotonic,
        auto_arm: bool | None = None,
        banner_timeout_s: float | None = None,
        link_timeout_s: float | None = None,
        reopen_after_s: float | None = None,
        backoff_s: tuple[float, float] | None = None,
    ) -> None:
        if config is None:
            from agent.config import BoardConfig

            config = BoardConfig()
        # the cell config is the one home of these values; arguments override it (tests)
        auto_arm = config.auto_arm if auto_arm is None else auto_arm
        banner_timeout_s = config.banner_timeout_s if banner_timeout_s is None else banner_timeout_s
        link_timeout_s = config.link_timeout_s if link_timeout_s is None else link_timeout_s
        reopen_after_s = config.reopen_after_s if reopen_after_s is None else reopen_after_s
        backoff_s = (config.backoff_initial_s, config.backoff_max_s) if backoff_s is None else backoff_s
        if isinstance(port, str) and not port:
            raise ValueError("port: empty; give a device, a pyserial URL or VirtualBoard().serial()")
        for name, value in (("banner_timeout_s", banner_timeout_s), ("reopen_after_s", reopen_after_s)):
            if not value > 0:
                raise ValueError(f"{name}: must be > 0, got {value!r}")
        if not (0 < backoff_s[0] <= backoff_s[1]):
            raise ValueError(f"backoff_s: must be (first, largest) with 0 < first <= largest, got {backoff_s!r}")
        self.config = config
        self._clock = clock
        self._want_armed = bool(auto_arm)
        self.banner_timeout_s = float(banner_timeout_s)
        self.heartbeat_period_s = float(config.heartbeat_period_s)
        self.ack_timeout_s = float(config.ack_timeout_s)
        self.link_timeout_s = float(link_timeout_s)
        self.reopen_after_s = float(reopen_after_s)
        self._backoff = (float(backoff_s[0]), float(backoff_s[1]))

        if isinstance(port, str):
            self._url: str | None = port
            self._port: Any = None
        else:
            self._url = None
            self._port = port
        self.port_name = port if isinstance(port, str) else getattr(port, "port", repr(port))

        #: 'closed' 'backoff' 'wait_banner' 'hello_sent' 'wait_heartbeat' 'arming' 'ready' 'version_mismatch'
        self.state = "closed"
        self.fault: BoardError | None = None
        self.hello: Hello | None = None
        self.status: Status | None = None
        self.last_error: ErrorReply | None = None
        self.alarms = 0
        self.events: deque[tuple[float, str, str]] = deque(maxlen=256)

        self.n_board_resets = 0
        self.n_reconnects = 0
        self.n_lost_frames = 0
        self.n_timeouts = 0

        self._parser = FrameParser()
        self._tx_seq = 0
        self._tx_pending = b""
        self._next_cmd_id = 1
        self._commands: dict[int, Command] = {}
        self._pending: dict[int, Command] = {}  # sent, not answered yet
        self._claw_known: dict[str, str] = {"right": "closed", "left": "closed"}
        self._samples: list[tuple[ImuSample, float]] = []
        self._board_seq: int | None = None
        self._offsets: deque[tuple[float, float]] = deque()  # (host_t, board_ms - host_ms)
        self._us_epoch = 0
        self._last_board_us: int | None = None
        self._counter_epoch = 0
        self._last_counter: int | None = None
        self._t_state = clock()
        self._t_last_rx = -np.inf
        self._t_last_status = -np.inf
        self._t_last_imu = -np.inf
        self._t_last_hb = -np.inf
        self._t_hello = -np.inf
        self._retry_at = clock()
        self._delay = self._backoff[0]
        if self._port is not None and getattr(self._port, "is_open", True):
            self._opened(self._clock())

    # ---- public API -------------------------------------------------------------------

    def poll(self) -> ImuBatch:
        """Process what the board sent, send what is due; returns the new IMU samples.

        Never blocks and never raises for board or cable problems (they show in
        :attr:`healthy`, :attr:`state`, :attr:`fault` and :attr:`events`).
        """
        now = self._clock()
        if self.state not in ("closed", "backoff") and not self._is_open():
            self._lost(now, "port closed")  # e.g. the cable pulled: the driver closed the port
        if self.state in ("closed", "backoff") and now >= self._retry_at:
            self._try_open(now)
        if self._is_open():
            self._read(now)
        if self._is_open() and self._tx_pending:
            self._flush_pending(now)  # the rest of a frame the port took only in part
        if self._is_open():
            self._timers(now)
        self._expire_commands(now)
        return self._take_batch()

    @property
    def healthy(self) -> bool:
        """Session established and the board heard recently, with a fresh heartbeat."""
        now = self._clock()
        return (
            self.state in ("wait_heartbeat", "arming", "ready")
            and now - self._t_last_rx < self.link_timeout_s
            and now - self._t_last_status < self.link_timeout_s
            and self.status is not None
            and bool(self.status.flags & Flag.HEARTBEAT)
        )

    @property
    def armed(self) -> bool:
        return self.healthy and self.state == "ready" and bool(self.status.flags & Flag.ARMED)

    @property
    def imu_status(self) -> str:
        """'ok' (samples arriving), 'fault' (the board reports the sensor absent or stuck),
        'unknown' (no current information: link down, not read yet, samples stopped)."""
        if not self.healthy:
            return "unknown"
        health = self.status.imu_health
        if health in (ImuHealth.ABSENT, ImuHealth.STUCK):
            return "fault"
        period_s = (self.hello.imu_period_ms if self.hello else 10) / 1000.0
        if health == ImuHealth.OK and self._clock() - self._t_last_imu < 10 * period_s + 0.05:
            return "ok"
        return "unknown"

    def claw_state(self, claw: str) -> str:
        """'open', 'closed', or 'unknown' (link down, or a command still unanswered)."""
        name = self._claw_name(claw)
        if not self.healthy:
            return "unknown"
        if self._claw_pending(name):
            return "unknown"
        return self._claw_known[name]

    def request_open(self, claw: str) -> int | None:
        """Ask the board to open a claw now; returns the command id, or None if it cannot be
        sent now (not armed, link unhealthy, a command for this claw still unanswered, or
        bytes still waiting in the port).  Nothing is ever queued for later."""
        return self._claw_command(self._claw_name(claw), Action.OPEN, require_armed=True)

    def request_close(self, claw: str) -> int | None:
        """Ask the board to close a claw (allowed when disarmed)."""
        return self._claw_command(self._claw_name(claw), Action.CLOSE, require_armed=False)

    def close_all(self) -> bool:
        """Close both claws; True if both commands went out."""
        ids = [self._claw_command(name, Action.CLOSE, require_armed=False, force=True) for name in _CLAWS]
        return all(i is not None for i in ids)

    def command(self, cmd_id: int) -> Command | None:
        """What became of a command (None if unknown or forgotten)."""
        return self._commands.get(cmd_id)

    def arm(self) -> None:
        """Arm (and clear latched alarms) as soon as the board allows; stays armed across
        resets and alarms until :meth:`disarm`."""
        self._want_armed = True
        if self.state == "wait_heartbeat":
            self._maybe_arm(self._clock())

    def disarm(self) -> bool:
        """Disarm now (the board closes both claws); True if the DISARM went out."""
        self._want_armed = False
        if self.state in ("arming", "ready"):
            self._set_state("wait_heartbeat")
        return self._send(Msg.DISARM) if self._session() else False

    def board_time_ms(self) -> float | None:
        """Estimate of the board's clock now (ms), from the frames that carry it."""
        if not self._offsets:
            return None
        now = self._clock()
        return now * 1000.0 + max(o for _, o in self._offsets)

    def wait_ready(self, timeout_s: float, *, armed: bool | None = None, sleep_s: float = 0.002) -> None:
        """Poll until the link is healthy (and armed, if it arms automatically); for start-up
        and tests, not for the frame loop.  Raises the :attr:`fault`, or TimeoutError."""
        want_armed = self._want_armed if armed is None else armed
        end = self._clock() + timeout_s
        while True:
            self.poll()
            if self.fault is not None:
                raise self.fault
            if self.healthy and (self.armed or not want_armed):
                return
            if self._clock() > end:
                raise TimeoutError(f"board on {self.port_name} not ready after {timeout_s} s (state {self.state})")
            time.sleep(sleep_s)

    def close(self) -> None:
        """Close the port; the link stays closed until the next :meth:`poll`."""
        self._close_port()
        self._set_state("closed")
        self._retry_at = np.inf

    # ---- port handling -------------------------------------------------------------------

    def _is_open(self) -> bool:
        return self._port is not None and bool(getattr(self._port, "is_open", True))

    def _try_open(self, now: float) -> None:
        try:
            if self._url is not None:
                # write_timeout=0 is non-blocking on a device; loop:// would fail with it.
                wt = None if self._url.startswith("loop://") else 0
                self._port = serial.serial_for_url(
                    self._url, baudrate=self.config.baudrate, timeout=0, write_timeout=wt
                )
            else:
                self._port.open()
        except (serial.SerialException, OSError, ValueError, AttributeError) as e:
            self._event(now, "open_failed", str(e))
            self._schedule_retry(now)
            return
        self._opened(now)

    def _opened(self, now: float) -> None:
        self._parser = FrameParser()
        self._tx_pending = b""
        self._board_seq = None
        self._reset_board_clock()
        self._event(now, "opened", str(self.port_name))
        self._set_state("wait_banner", now)

    def _close_port(self) -> None:
        if self._port is not None:
            try:
                self._port.close()
            except (serial.SerialException, OSError):
                pass
        if self._url is not None:
            self._port = None

    def _schedule_retry(self, now: float) -> None:
        self._set_state("backoff", now)
        self._retry_at = now + self._delay
        self._delay = min(self._delay * 2, self._backoff[1])

    def _lost(self, now: float, why: str) -> None:
        """The cable or the board went away: drop everything in flight, retry later."""
        self._event(now, "lost", why)
        log.warning("board link on %s lost: %s", self.port_name, why)
        self._close_port()
        self.n_reconnects += 1
        self._fail_pending(now, "link lost")
        self._schedule_retry(now)

    # ---- receiving -----------------------------------------------------------------------

    def _read(self, now: float) -> None:
        try:
            n = self._port.in_waiting
            data = self._port.read(n) if n else b""
        except (serial.SerialException, OSError) as e:
            self._lost(now, f"read failed: {e}")
            return
        if not data:
            return
        for frame in self._parser.feed(data):
            self._handle(frame, now)
            if not self._is_open() or self.state == "version_mismatch":
                return

    def _handle(self, f: Frame, now: float) -> None:
        try:
            payload = decode_payload(f.type, f.payload)
        except PayloadError as e:
            self._event(now, "bad_payload", str(e))
            return
        self._t_last_rx = now
        if self._board_seq is not None:
            self.n_lost_frames += (f.seq - self._board_seq - 1) & 0xFF
        self._board_seq = f.seq
        msg = Msg(f.type)
        if msg == Msg.HELLO:
            self._on_hello(payload, now)
        elif msg == Msg.STATUS:
            self._on_status(payload, now)
        elif msg in (Msg.ACK, Msg.NACK):
            self._on_ack(msg, payload, now)
        elif msg == Msg.IMU:
            self._on_imu(payload, now)
        elif msg == Msg.ERROR:
            self._on_error(payload, now)
        elif msg == Msg.ALARM:
            self._on_alarm(payload, now)

    def _on_hello(self, h: Hello, now: float) -> None:
        self.hello = h
        self.alarms = h.alarms
        self._add_offset(now, h.board_ms)
        if h.proto_version != PROTO_VERSION:
            self.fault = BoardVersionError(
                f"board on {self.port_name} runs firmware {h.fw_version_str} speaking protocol "
                f"v{h.proto_version}, this agent speaks v{PROTO_VERSION}: flash the firmware of this "
                f"checkout (make -C firmware/arduino flash) or install the matching agent"
            )
            log.error("%s", self.fault)
            self._event(now, "version_mismatch", str(self.fault))
            self._set_state("version_mismatch", now)
            return
        self.fault = None  # e.g. the board was reflashed with the right firmware
        if h.flags & Flag.SESSION:
            if self.state == "hello_sent":
                self._event(now, "session", f"firmware {h.fw_version_str}, reset cause {_cause_name(h.reset_cause)}")
                self._delay = self._backoff[0]
                self._set_state("wait_heartbeat", now)
                self._send_heartbeat(now)
            return
        # A banner: the board has just reset.
        if self.state in ("hello_sent", "wait_heartbeat", "arming", "ready"):
            self.n_board_resets += 1
            cause = _cause_name(h.reset_cause)
            self._event(now, "board_reset", f"reset cause {cause}")
            log.warning("board on %s reset (cause %s); resynchronising", self.port_name, cause)
            self._fail_pending(now, "board reset")
        self._reset_board_clock()
        self._add_offset(now, h.board_ms)
        self._claw_known = {"right": "closed", "left": "closed"}
        self._send_hello(now)

    def _on_status(self, s: Status, now: float) -> None:
        self.status = s
        self.alarms = s.alarms
        self._t_last_status = now
        self._add_offset(now, s.board_ms)
        for name, c in _CLAWS.items():
            if not self._claw_pending(name):
                self._claw_known[name] = "open" if s.claw(c) == ClawState.OPEN else "closed"
        if not s.flags & Flag.SESSION and self._session():
            # The board lost our session without a banner: start again.
            self._event(now, "session_lost", "")
            self._send_hello(now)
            return
        if self.state == "ready" and not s.flags & Flag.ARMED:
            self._event(now, "disarmed_by_board", f"alarms 0x{s.alarms:02X}")
            self._set_state("wait_heartbeat", now)
        if self.state == "wait_heartbeat":
            self._maybe_arm(now)

    def _on_ack(self, msg: Msg, a: Ack, now: float) -> None:
        ok = msg == Msg.ACK
        if a.ref_type == Msg.ARM:
            if self.state == "arming":
                if ok:
                    self._event(now, "armed", "")
                    self._set_state("ready", now)
                else:
                    self._event(now, "arm_refused", Reason(a.reason).name)
                    self._set_state("wait_heartbeat", now)
            return
        if a.ref_type == Msg.CLAW:
            cmd = self._pending.pop(a.cmd_id, None)
            if cmd is None:
                return  # late answer to a command already timed out, or not ours
            cmd.result = "acked" if ok else "nacked"
            cmd.reason = Reason(a.reason) if a.reason in Reason._value2member_map_ else None
            cmd.answered_t = now
            if ok:
                self._claw_known[cmd.claw] = "open" if cmd.action == "open" else "closed"
            else:
                self._event(now, "nack", f"{cmd.action} {cmd.claw}: {a.reason}")

    def _on_imu(self, s: ImuSample, now: float) -> None:
        self._t_last_imu = now
        self._samples.append((s, now))

    def _on_error(self, e: ErrorReply, now: float) -> None:
        self.last_error = e
        self._event(now, "error", f"{e.reason} for type 0x{e.ref_type:02X} seq {e.ref_seq}")
        if e.reason in (Reason.NO_SESSION, Reason.OUT_OF_SEQUENCE) and self._session():
            self._send_hello(now)

    def _on_alarm(self, a: AlarmReport, now: float) -> None:
        self.alarms = a.alarms
        names = Alarm(a.alarm).name if a.alarm in (1, 2) else str(a.alarm)
        self._event(now, "alarm", names)
        log.warning("board on %s raised alarm %s", self.port_name, names)
        self._claw_known = {"right": "closed", "left": "closed"}
        if self.state in ("arming", "ready"):
            self._set_state("wait_heartbeat", now)

    # ---- sending -------------------------------------------------------------------------

    def _session(self) -> bool:
        return self.state in ("wait_heartbeat", "arming", "ready")

    def _send(self, msg: Msg, payload: bytes = b"") -> bool:
        """Write one frame now; False (and nothing sent) if the port is busy or gone."""
        if not self._is_open():
            return False
        now = self._clock()
        if not self._flush_pending(now):
            return False
        frame = encode_frame(self._tx_seq, msg, payload)
        try:
            n = self._port.write(frame)
        except serial.SerialTimeoutException:
            return False
        except (serial.SerialException, OSError) as e:
            self._lost(now, f"write failed: {e}")
            return False
        self._tx_seq = (self._tx_seq + 1) & 0xFF
        n = len(frame) if n is None else n
        if n < len(frame):
            # The rest must follow (a half frame would eat the next one); the board's
            # deadline refuses an OPEN that completes too late.
            self._tx_pending = frame[n:]
        return True

    def _flush_pending(self, now: float) -> bool:
        if not self._tx_pending:
            return True
        try:
            n = self._port.write(self._tx_pending)
        except serial.SerialTimeoutException:
            return False
        except (serial.SerialException, OSError) as e:
            self._lost(now, f"write failed: {e}")
            return False
        self._tx_pending = self._tx_pending[(len(self._tx_pending) if n is None else n) :]
        return not self._tx_pending

    def _port_idle(self) -> bool:
        try:
            return not self._tx_pending and not getattr(self._port, "out_waiting", 0)
        except (serial.SerialException, OSError):
            return False

    def _send_hello(self, now: float) -> None:
        self._t_hello = now
        self._set_state("hello_sent", now)
        self._send(Msg.HOST_HELLO, bytes((PROTO_VERSION,)))

    def _send_heartbeat(self, now: float) -> None:
        if self._send(Msg.HEARTBEAT):
            self._t_last_hb = now

    def _maybe_arm(self, now: float) -> None:
        if (
            self._want_armed
            and self.status is not None
            and self.status.flags & Flag.HEARTBEAT
            and self.status.flags & Flag.SESSION
        ):
            if self._send(Msg.ARM):
                self._set_state("arming", now)

    def _claw_command(self, name: str, action: Action, *, require_armed: bool, force: bool = False) -> int | None:
        now = self._clock()
        if require_armed and not self.armed:
            return None
        if not (self._is_open() and self._session()):
            return None
        if self._claw_pending(name) and not force:
            return None
        board_ms = self.board_time_ms()
        if board_ms is None or not self._port_idle():
            return None
        cmd_id = self._next_cmd_id
        self._next_cmd_id = self._next_cmd_id % 0xFFFF + 1
        deadline = int(board_ms + self.ack_timeout_s * 1000.0) & 0xFFFFFFFF
        cmd = ClawCommand(int(_CLAWS[name]), int(action), cmd_id, deadline)
        if not self._send(Msg.CLAW, cmd.pack()):
            return None
        cmd_rec = Command(cmd_id, name, "open" if action == Action.OPEN else "close", now, deadline)
        self._commands[cmd_id] = cmd_rec
        self._pending[cmd_id] = cmd_rec
        if len(self._commands) > 512:
            for old in sorted(self._commands)[:256]:
                if self._commands[old].result != "pending":
                    del self._commands[old]
        return cmd_id

    # ---- timers --------------------------------------------------------------------------

    def _timers(self, now: float) -> None:
        if self.state == "version_mismatch":
            return
        if self.state == "wait_banner" and now - self._t_state > self.banner_timeout_s:
            self._event(now, "no_banner", f"after {self.banner_timeout_s} s; sending HELLO")
            self._send_hello(now)
        elif self.state == "hello_sent" and now - self._t_hello > max(0.2, 2 * self.heartbeat_period_s):
            if now - self._t_last_rx > self.reopen_after_s and now - self._t_state > self.reopen_after_s:
                self._lost(now, f"no answer for {self.reopen_after_s} s")
                return
            self._t_hello = now
            self._send(Msg.HOST_HELLO, bytes((PROTO_VERSION,)))
        if self._session():
            if now - self._t_last_hb >= self.heartbeat_period_s:
                self._send_heartbeat(now)
            if now - self._t_last_rx > self.link_timeout_s:
                self._event(now, "silent", f"nothing for {self.link_timeout_s:.2f} s; resynchronising")
                self._fail_pending(now, "board silent")
                self._send_hello(now)

    def _claw_pending(self, name: str) -> bool:
        return any(c.claw == name for c in self._pending.values())

    def _expire_commands(self, now: float) -> None:
        for cmd_id, cmd in list(self._pending.items()):
            if now - cmd.sent_t > self.ack_timeout_s:
                self._timed_out(cmd, now, "no answer")

    def _fail_pending(self, now: float, why: str) -> None:
        for cmd in list(self._pending.values()):
            self._timed_out(cmd, now, why)

    def _timed_out(self, cmd: Command, now: float, why: str) -> None:
        # The claw may or may not have moved: 'unknown' until the next STATUS says.
        del self._pending[cmd.cmd_id]
        cmd.result = "timeout"
        cmd.answered_t = now
        self.n_timeouts += 1
        self._claw_known[cmd.claw] = "unknown"
        self._event(now, "ack_timeout", f"{cmd.action} {cmd.claw} (id {cmd.cmd_id}): {why}")

    # ---- IMU samples and clocks --------------------------------------------------------------

    def _reset_board_clock(self) -> None:
        self._offsets.clear()
        self._us_epoch = 0
        self._last_board_us = None
        self._counter_epoch = 0
        self._last_counter = None

    def _add_offset(self, now: float, board_ms: float) -> None:
        # board_ms - host_ms is largest for the frame that travelled fastest: keep the
        # largest of the last second as the estimate of the board's clock.
        self._offsets.append((now, board_ms - now * 1000.0))
        while self._offsets and now - self._offsets[0][0] > 1.0:
            self._offsets.popleft()

    def _take_batch(self) -> ImuBatch:
        if not self._samples:
            return ImuBatch.empty()
        n = len(self._samples)
        board_t = np.empty(n)
        host_t = np.empty(n)
        counter = np.empty(n, np.int64)
        raw = np.empty((n, 6), np.float64)
        for i, (s, t) in enumerate(self._samples):
            if self._last_board_us is not None and s.board_us < self._last_board_us - (1 << 31):
                self._us_epoch += 1 << 32
            self._last_board_us = s.board_us
            if self._last_counter is not None and s.counter < self._last_counter - (1 << 31):
                self._counter_epoch += 1 << 32
            self._last_counter = s.counter
            board_t[i] = (self._us_epoch + s.board_us) * 1e-6
            host_t[i] = t
            counter[i] = self._counter_epoch + s.counter
            raw[i] = s.raw
        self._samples.clear()
        accel_fs = self.hello.accel_fs_sel if self.hello else 1
        gyro_fs = self.hello.gyro_fs_sel if self.hello else 1
        accel = raw[:, :3] / ACCEL_LSB_PER_G[accel_fs] * STANDARD_GRAVITY_MPS2
        gyro = np.radians(raw[:, 3:] / GYRO_LSB_PER_DPS[gyro_fs])
        return ImuBatch(board_t, host_t, counter, accel.astype(np.float32), gyro.astype(np.float32))

    # ---- helpers -----------------------------------------------------------------------------

    @staticmethod
    def _claw_name(claw: str) -> str:
        if claw not in _CLAWS:
            raise ValueError(f"claw: must be 'right' or 'left', got {claw!r}")
        return claw

    def _set_state(self, state: str, now: float | None = None) -> None:
        if state != self.state:
            self.state = state
            self._t_state = self._clock() if now is None else now

    def _event(self, now: float, kind: str, detail: str) -> None:
        self.events.append((now, kind, detail))
        log.debug("board %s: %s %s", self.port_name, kind, detail)
