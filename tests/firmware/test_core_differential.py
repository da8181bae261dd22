"""The firmware's C core and its Python twin (agent.board.core) answer every input alike.

The C core is built as a shared library (``make hostlib``) and both are driven by the same
random programs: bytes (garbage, valid frames, replays, corruptions), time steps across the
32-bit wrap, IMU reads, resets, a full transmit buffer.  After every step the bytes each one
sent and its safety state must be identical.
"""

from __future__ import annotations

import ctypes
import re
from pathlib import Path

import numpy as np
import pytest

from agent.board.core import BoardCore
from agent.board.frames import encode_frame
from agent.board.protocol import PROTO_VERSION, Action, ClawCommand, Msg

CONFIG_H = Path(__file__).resolve().parents[2] / "firmware" / "arduino" / "config.h"


def config_h(name: str) -> int:
    m = re.search(rf"^#define {name}\s+(\d+)\b", CONFIG_H.read_text(), re.M)
    assert m, name
    return int(m.group(1))


#: the firmware acts on this lapse and reports HEARTBEAT_TIMEOUT_MS (the guaranteed figure,
#: lapse plus the worst latency to a closed pulse) in its banner
LAPSE_MS = config_h("HEARTBEAT_LAPSE_MS")
TIMEOUT_MS = config_h("HEARTBEAT_TIMEOUT_MS")


class CCore:
    def __init__(self, lib: ctypes.CDLL):
        self.lib = lib
        self.p = lib.shim_new()

    def init(self, cause: int, now: int) -> None:
        self.lib.shim_init(self.p, cause, now)

    def rx(self, data: bytes, now: int) -> None:
        self.lib.shim_rx(self.p, data, len(data), now)

    def tick(self, now: int) -> None:
        self.lib.shim_tick(self.p, now)

    def imu(self, now_ms: int, now_us: int, ok: bool, raw) -> None:
        self.lib.shim_imu(self.p, now_ms, now_us, int(ok), (ctypes.c_int16 * 6)(*raw))

    def refuse_droppable(self, refuse: bool) -> None:
        self.lib.shim_refuse_droppable(self.p, int(refuse))

    def take(self) -> bytes:
        buf = ctypes.create_string_buffer(16384)
        n = self.lib.shim_take(self.p, buf, len(buf))
        return buf.raw[:n]

    def state(self) -> tuple:
        out = (ctypes.c_uint8 * 8)()
        self.lib.shim_state(self.p, out)
        return tuple(out)

    def close(self) -> None:
        self.lib.shim_free(self.p)


class PyCore:
    def __init__(self):
        self.out = bytearray()
        self.refuse = False
        self.core = BoardCore(self._emit)

    def _emit(self, frame: bytes, droppable: bool) -> bool:
        if droppable and self.refuse:
            return False
        self.out += frame
        return True

    def init(self, cause, now):
        self.core.init(cause, now)

    def rx(self, data, now):
        self.core.rx(data, now)

    def tick(self, now):
        self.core.tick(now)

    def imu(self, now_ms, now_us, ok, raw):
        self.core.imu_result(now_ms, now_us, ok, tuple(raw))

    def refuse_droppable(self, refuse):
        self.refuse = refuse

    def take(self) -> bytes:
        out = bytes(self.out)
        self.out.clear()
        return out

    def state(self) -> tuple:
        c = self.core
        return (c.claw[0], c.claw[1], int(c.armed), int(c.session), int(c.hb_fresh), c.alarms, c.imu_health, c.last_seq)


@pytest.fixture(scope="module")
def lib(build):
    lib = ctypes.CDLL(str(build.hostlib))
    lib.shim_new.restype = ctypes.c_void_p
    vp, u8, u32, sz = ctypes.c_void_p, ctypes.c_uint8, ctypes.c_uint32, ctypes.c_size_t
    lib.shim_free.argtypes = [vp]
    lib.shim_init.argtypes = [vp, u8, u32]
    lib.shim_rx.argtypes = [vp, ctypes.c_char_p, sz, u32]
    lib.shim_tick.argtypes = [vp, u32]
    lib.shim_imu.argtypes = [vp, u32, u32, ctypes.c_int, ctypes.POINTER(ctypes.c_int16)]
    lib.shim_refuse_droppable.argtypes = [vp, ctypes.c_int]
    lib.shim_take.argtypes = [vp, ctypes.c_char_p, sz]
    lib.shim_take.restype = sz
    lib.shim_state.argtypes = [vp, ctypes.POINTER(u8)]
    return lib


def random_program(rng: np.random.Generator, n_ops: int):
    """Yields (kind, args) steps; valid frames dominate so the armed states are reached."""
    seq = 0
    sent: list[bytes] = []
    for _ in range(n_ops):
        r = rng.random()
        if r < 0.45:
            kind = rng.integers(0, 9)
            payload = b""
            if kind == 0:
                t, payload = Msg.HOST_HELLO, bytes((PROTO_VERSION if rng.random() < 0.9 else PROTO_VERSION + 1,))
            elif kind in (1, 2):
                t = Msg.HEARTBEAT
            elif kind == 3:
                t = Msg.ARM
            elif kind == 4:
                t = Msg.DISARM
            elif kind in (5, 6, 7):
                deadline = int(rng.integers(0, 2**32))
                action = Action.OPEN if rng.random() < 0.8 else Action.CLOSE
                t, payload = Msg.CLAW, ClawCommand(int(rng.integers(0, 3)) % 3 % 2 if rng.random() < 0.95 else 5, action, int(rng.integers(0, 65536)), deadline).pack()
            else:
                t = int(rng.choice([Msg.STATUS_REQ, 0x7E, Msg.STATUS]))
                payload = bytes(rng.integers(0, 256, int(rng.integers(0, 4)), dtype=np.uint8))
            if rng.random() < 0.1:
                s = int(rng.integers(0, 256))
            else:
                seq = (seq + 1) & 0xFF
                s = seq
            f = encode_frame(s, t, payload)
            sent.append(f)
            yield "rx", f
        elif r < 0.52 and sent:
            yield "rx", sent[int(rng.integers(0, len(sent)))]  # replay
        elif r < 0.6 and sent:
            f = bytearray(sent[-1])
            f[int(rng.integers(0, len(f)))] ^= 1 << int(rng.integers(0, 8))
            yield "rx", bytes(f)
        elif r < 0.68:
            yield "rx", bytes(rng.integers(0, 256, int(rng.integers(1, 40)), dtype=np.uint8))
        elif r < 0.82:
            yield "dt", int(rng.choice([1, 5, 10, 50, 120, LAPSE_MS - 1, LAPSE_MS, LAPSE_MS + 1, TIMEOUT_MS, 1499, 1500, 2000]))
        elif r < 0.95:
            ok = rng.random() < 0.8
            raw = [0, 0, 8192, 0, 0, 0] if rng.random() < 0.5 else [int(v) for v in rng.integers(-32768, 32768, 6)]
            yield "imu", (ok, raw)
        elif r < 0.98:
            yield "refuse", bool(rng.random() < 0.5)
        else:
            yield "reset", int(rng.integers(0, 5))


@pytest.mark.parametrize("seed", range(40))
def test_c_core_and_python_twin_agree(lib, seed):
    rng = np.random.default_rng(seed)
    c, py = CCore(lib), PyCore()
    now = 0xFFFFF000 - int(rng.integers(0, 100000))  # cross the 32-bit wrap of millis()
    try:
        for core in (c, py):
            core.init(1, now)
        assert c.take() == py.take()
        for step, (kind, arg) in enumerate(random_program(rng, 400)):
            if kind == "rx":
                for core in (c, py):
                    core.rx(arg, now)
            elif kind == "dt":
                now = (now + arg) & 0xFFFFFFFF
                for core in (c, py):
                    core.tick(now)
            elif kind == "imu":
                now = (now + 10) & 0xFFFFFFFF
                for core in (c, py):
                    core.imu(now, (now * 1000) & 0xFFFFFFFF, *arg)
            elif kind == "refuse":
                for core in (c, py):
                    core.refuse_droppable(arg)
            else:
                for core in (c, py):
                    core.init(arg, now)
            out_c, out_py = c.take(), py.take()
            assert out_c == out_py, f"step {step} ({kind}): C sent {out_c.hex()}, Python {out_py.hex()}"
            assert c.state() == py.state(), f"step {step} ({kind})"
    finally:
        c.close()
