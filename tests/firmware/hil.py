"""Helpers for the hardware-in-the-loop tests: the simavr harness process and a raw frame client."""

from __future__ import annotations

import random
import subprocess
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import serial

from agent.board.frames import Frame, FrameParser, encode_frame
from agent.board.protocol import PROTO_VERSION, Msg, decode_payload

#: Every harness runs under coreutils' timeout with SIGKILL, whatever happens to the test.
HARNESS_KILL_AFTER_S = 90


def _sram_used(lines) -> tuple[int, int]:
    """The last "SRAM <static> ... <stack>" line of the harness's (time, line) output."""
    for _, line in reversed(lines):
        p = line.split()
        if p and p[0] == "SRAM":
            return int(p[2]), int(p[4])
    raise RuntimeError("the harness reported no SRAM use")


@dataclass(frozen=True)
class ServoEvent:
    pin: int
    width_us: int
    sim_us: int
    mono_s: float  # CLOCK_MONOTONIC of the pulse's falling edge, comparable with time.monotonic()


class Harness:
    """One simavr harness running the firmware ELF; its pty is :attr:`pty`."""

    def __init__(self, harness_bin: Path, elf: Path, *args: str, kill_after_s: int = HARNESS_KILL_AFTER_S):
        self.lines: list[tuple[float, str]] = []
        self._cond = threading.Condition()
        self._reader: threading.Thread | None = None
        self.proc = subprocess.Popen(
            ["timeout", "-s", "KILL", str(kill_after_s), str(harness_bin), str(elf), *args],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            text=True,
            bufsize=1,
        )
        first = self.proc.stdout.readline().split()
        if len(first) != 2 or first[0] != "PTY":
            self.close()
            raise RuntimeError(f"harness did not print its pty: {first!r}")
        self.pty = first[1]
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        try:
            for line in self.proc.stdout:
                with self._cond:
                    self.lines.append((time.monotonic(), line.strip()))
                    self._cond.notify_all()
        except (ValueError, OSError):
            pass  # closed under us by close() after a kill

    def command(self, line: str, timeout_s: float = 5.0) -> None:
        n = len(self.lines)
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()
        self.wait_for(lambda l: l == f"OK {line}", timeout_s, start=n)

    def wait_for(self, pred, timeout_s: float, start: int = 0) -> str:
        end = time.monotonic() + timeout_s
        with self._cond:
            while True:
                for _, l in self.lines[start:]:
                    if pred(l):
                        return l
                left = end - time.monotonic()
                if left <= 0:
                    raise TimeoutError(f"harness: nothing matched in {timeout_s} s; last lines {self.lines[-5:]}")
                self._cond.wait(left)

    def servo_events(self, pin: int) -> list[ServoEvent]:
        out = []
        for _, l in list(self.lines):
            p = l.split()
            if p[0] == "SERVO" and int(p[1]) == pin:
                out.append(ServoEvent(pin, int(p[2]), int(p[3]), int(p[4]) / 1e6))
        return out

    def rx_events(self) -> list[tuple[int, float]]:
        """(sim_us, mono_s) of each read of host bytes off the pty (harness run with --report-rx)."""
        out = []
        for _, l in list(self.lines):
            p = l.split()
            if p[0] == "RX":
                out.append((int(p[2]), int(p[3]) / 1e6))
        return out

    def delay_s(self, t_write: float, event_sim_us: int) -> float:
        """Host's write at t_write (time.monotonic) -> the simulated instant event_sim_us: wall
        time until the harness took the bytes off the pty, then simulated time, so that a
        simulation lagging the wall clock on a loaded machine does not count.  Needs
        --report-rx; the first read after t_write must hold the bytes written at t_write."""
        rx = [(s, m) for s, m in self.rx_events() if m >= t_write and s <= event_sim_us]
        assert rx, "no RX report after the write: start the harness with --report-rx"
        rx_sim, rx_mono = rx[0]
        return (rx_mono - t_write) + (event_sim_us - rx_sim) / 1e6

    def sram(self) -> tuple[int, int]:
        """(static bytes, deepest stack bytes) the harness measured; call after :meth:`close`."""
        return _sram_used(self.lines)

    def close(self) -> None:
        if self.proc.poll() is None:
            try:
                self.proc.stdin.write("quit\n")
                self.proc.stdin.flush()
                self.proc.wait(timeout=2)
            except (OSError, subprocess.TimeoutExpired):
                self.proc.kill()
                self.proc.wait(timeout=2)
        if self._reader is not None:
            self._reader.join(timeout=2)  # the harness has exited: its stdout is at EOF
        for f in (self.proc.stdin, self.proc.stdout):
            try:
                f.close()
            except OSError:
                pass


class RawClient:
    """Frames straight onto a port (the harness's pty or a VirtualSerial), no BoardLink logic."""

    def __init__(self, port):
        self.port = serial.Serial(port, 115200, timeout=0) if isinstance(port, str) else port
        self.parser = FrameParser()
        self.seq = 0
        self.sent: list[bytes] = []

    def frame(self, msg_type: int, payload: bytes = b"", seq: int | None = None) -> bytes:
        if seq is None:
            self.seq = (self.seq + 1) & 0xFF
            seq = self.seq
        return encode_frame(seq, msg_type, payload)

    def send_bytes(self, data: bytes) -> None:
        self.port.write(data)
        self.sent.append(bytes(data))

    def send(self, msg_type: int, payload: bytes = b"", seq: int | None = None) -> bytes:
        f = self.frame(msg_type, payload, seq)
        self.send_bytes(f)
        return f

    def receive(self, duration_s: float) -> list[Frame]:
        end = time.monotonic() + duration_s
        out: list[Frame] = []
        while True:
            data = self.port.read(4096)
            if data:
                out.extend(self.parser.feed(data))
            if time.monotonic() >= end:
                return out
            time.sleep(0.002)

    def until(self, pred, timeout_s: float) -> list[Frame]:
        """Frames up to and including the first that matches ``pred``."""
        end = time.monotonic() + timeout_s
        out: list[Frame] = []
        while time.monotonic() < end:
            data = self.port.read(4096)
            for f in self.parser.feed(data):
                out.append(f)
                if pred(f):
                    return out
            time.sleep(0.002)
        raise TimeoutError(f"no matching frame in {timeout_s} s; got {[hex(f.type) for f in out[-10:]]}")

    def sync(self, timeout_s: float = 5.0) -> None:
        """Wait until the board has processed everything sent so far: a frame of an unknown
        type is answered by an ERROR naming its sequence number (and counted as rejected)."""
        marker = self.send(0x7F)
        seq = marker[2]
        self.until(lambda f: f.type == Msg.ERROR and f.payload[1] == 0x7F and f.payload[2] == seq, timeout_s)

    def status(self, timeout_s: float = 2.0):
        """The board's STATUS after everything sent so far."""
        self.sync(timeout_s)
        self.send(Msg.STATUS_REQ)
        return decode_payload(Msg.STATUS, self.until(lambda f: f.type == Msg.STATUS, timeout_s)[-1].payload)

    def handshake(self, timeout_s: float = 2.0):
        self.seq = random.Random(7).randrange(256)
        self.send(Msg.HOST_HELLO, bytes((PROTO_VERSION,)), seq=self.seq)
        hello = self.until(lambda f: f.type == Msg.HELLO and decode_payload(f.type, f.payload).flags & 1, timeout_s)
        return decode_payload(Msg.HELLO, hello[-1].payload)

    def sram(self) -> tuple[int, int]:
        """(static bytes, deepest stack bytes) the harness measured; call after :meth:`close`."""
        return _sram_used(self.lines)

    def close(self) -> None:
        if isinstance(self.port, serial.Serial):
            self.port.close()
