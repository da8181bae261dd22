"""Range checks on every board -> host payload, before the link uses any field.

A frame with a good CRC can still carry impossible values (a corrupted buffer on the board, a
foreign device on the port, a firmware bug): :func:`check_reply` names the first field out of
its range, and the link rejects the whole frame (counted, an event) rather than act on a part
of it.  The ranges are the protocol's (``docs/protocol.md``) plus the firmware's invariants:
``ARMED`` implies ``HEARTBEAT`` implies ``SESSION``, and a claw is open only while armed
(``safety.c`` closes both claws whenever it disarms).

The HELLO's protocol version is not checked here: another version is a
:class:`agent.board.link.BoardVersionError`, whose layout may differ anyway.
"""

from __future__ import annotations

from agent.board.protocol import (
    COMMANDS,
    Ack,
    Alarm,
    AlarmReport,
    ErrorReply,
    Flag,
    Hello,
    ImuHealth,
    ImuSample,
    Msg,
    Reason,
    ResetCause,
    Status,
)

_FLAG_BITS = int(Flag.SESSION | Flag.ARMED | Flag.HEARTBEAT)
_ALARM_BITS = int(Alarm.LINK_LOST | Alarm.WATCHDOG)
_N_FS_SEL = 4  # MPU-6050 AFS_SEL / FS_SEL codes 0..3
_REASONS = frozenset(int(r) for r in Reason)
_COMMAND_TYPES = frozenset(int(m) for m in COMMANDS)


def _field(name: str, value: int, bound: str) -> str:
    return f"{name} {value} out of range ({bound})"


def _check_flags(flags: int) -> str | None:
    if flags & ~_FLAG_BITS:
        return _field("flags", flags, f"bits 0x{_FLAG_BITS:02X}")
    if flags & Flag.ARMED and not flags & Flag.HEARTBEAT:
        return _field("flags", flags, "ARMED without HEARTBEAT")
    if flags & Flag.HEARTBEAT and not flags & Flag.SESSION:
        return _field("flags", flags, "HEARTBEAT without SESSION")
    return None


def _check_common(flags: int, alarms: int, reset_cause: int) -> str | None:
    if (err := _check_flags(flags)) is not None:
        return err
    if alarms & ~_ALARM_BITS:
        return _field("alarms", alarms, f"bits 0x{_ALARM_BITS:02X}")
    if reset_cause not in ResetCause._value2member_map_:
        return _field("reset_cause", reset_cause, f"0..{max(ResetCause)}")
    return None


def _check_hello(h: Hello) -> str | None:
    if (err := _check_common(h.flags, h.alarms, h.reset_cause)) is not None:
        return err
    if not 0 <= h.accel_fs_sel < _N_FS_SEL:
        return _field("accel_fs_sel", h.accel_fs_sel, f"0..{_N_FS_SEL - 1}")
    if not 0 <= h.gyro_fs_sel < _N_FS_SEL:
        return _field("gyro_fs_sel", h.gyro_fs_sel, f"0..{_N_FS_SEL - 1}")
    for name in ("imu_period_ms", "heartbeat_timeout_ms", "claw_hold_ms"):
        if getattr(h, name) == 0:
            return _field(name, 0, ">= 1")
    return None


def _check_status(s: Status) -> str | None:
    if (err := _check_common(s.flags, s.alarms, s.reset_cause)) is not None:
        return err
    for name in ("right_claw", "left_claw"):
        v = getattr(s, name)
        if v not in (0, 1):
            return _field(name, v, "0 closed, 1 open")
        if v == 1 and not s.flags & Flag.ARMED:
            return _field(name, v, "open only while ARMED")
    if s.imu_health not in ImuHealth._value2member_map_:
        return _field("imu_health", s.imu_health, f"0..{max(ImuHealth)}")
    return None


def _check_ack(msg: Msg, a: Ack) -> str | None:
    if a.ref_type not in _COMMAND_TYPES:
        return _field("ref_type", a.ref_type, "ARM, DISARM or CLAW")
    if a.ref_type != Msg.CLAW and a.cmd_id != 0:
        return _field("cmd_id", a.cmd_id, "0 for ARM and DISARM")
    if msg == Msg.ACK and a.reason != Reason.OK:
        return _field("reason", a.reason, "OK in an ACK")
    if msg == Msg.NACK and (a.reason not in _REASONS or a.reason == Reason.OK):
        return _field("reason", a.reason, f"1..{max(Reason)} in a NACK")
    return None


def _check_error(e: ErrorReply) -> str | None:
    if e.reason not in _REASONS or e.reason == Reason.OK:
        return _field("reason", e.reason, f"1..{max(Reason)}")
    if e.ref_type in _COMMAND_TYPES:
        return _field("ref_type", e.ref_type, "commands are answered by NACK, not ERROR")
    return None


def _check_alarm(a: AlarmReport) -> str | None:
    if a.alarm not in (int(Alarm.LINK_LOST), int(Alarm.WATCHDOG)):
        return _field("alarm", a.alarm, "one of LINK_LOST 0x01, WATCHDOG 0x02")
    if a.alarms & ~_ALARM_BITS or not a.alarms & a.alarm:
        return _field("alarms", a.alarms, f"bits 0x{_ALARM_BITS:02X} including the alarm")
    return None


def check_reply(msg: Msg, payload) -> str | None:
    """The first field of a decoded board payload that is out of range, as
    ``"<field> <value> out of range (<bound>)"``, or None if every field is valid.

    IMU samples carry no field with a range of its own (every int16 is a reading; counters
    and times wrap): their sequence is checked where they are unwrapped.
    """
    if msg == Msg.HELLO:
        return _check_hello(payload)
    if msg == Msg.STATUS:
        return _check_status(payload)
    if msg in (Msg.ACK, Msg.NACK):
        return _check_ack(msg, payload)
    if msg == Msg.ERROR:
        return _check_error(payload)
    if msg == Msg.ALARM:
        return _check_alarm(payload)
    if msg == Msg.IMU and isinstance(payload, ImuSample):
        return None
    return f"type 0x{int(msg):02X} is not a board -> host message"
