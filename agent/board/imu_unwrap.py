"""IMU frames -> :class:`agent.records.ImuBatch`: wrap-free counters and board times, SI units.

The board's sample counter and ``micros()`` are u32 and wrap (the microseconds every 71.6 min);
:class:`ImuUnwrapper` extends both to int64 across wraps.  A sample whose counter is one already
taken (a duplicated frame that slipped past the SEQ check, e.g. after a resync) or a little
behind the last one (a late frame) is dropped and counted, so the batch's counters only grow.
"""

from __future__ import annotations

import numpy as np

from agent.board.protocol import ACCEL_LSB_PER_G, GYRO_LSB_PER_DPS, ImuSample
from agent.records import ImuBatch

STANDARD_GRAVITY_MPS2 = 9.80665
_HALF_U32 = 1 << 31
_U32 = 1 << 32
#: A counter up to this far behind the last is a late or repeated sample; further behind, the
#: board restarted its count (a reset whose banner was lost) and the count starts again.
_BEHIND_WINDOW = 1024


class ImuUnwrapper:
    def __init__(self) -> None:
        self._samples: list[tuple[ImuSample, float, int, int]] = []  # sample, host_t, counter, board_us
        self.n_samples_dropped = 0  # duplicates and late samples
        self.reset()

    def reset(self) -> None:
        """The board restarted its clock and counter (reset, port reopened)."""
        self._us_epoch = 0
        self._last_board_us: int | None = None
        self._counter_epoch = 0
        self._last_counter: int | None = None  # unwrapped
        self._samples.clear()

    def add(self, s: ImuSample, host_t: float) -> bool:
        """Queue one sample; False if it was dropped (duplicate or late)."""
        last = self._last_counter
        if last is not None:
            prev = last - self._counter_epoch
            delta = (s.counter - prev) % _U32
            if delta == 0 or _U32 - delta <= _BEHIND_WINDOW:
                self.n_samples_dropped += 1
                return False
            if delta < _HALF_U32:
                if s.counter < prev:
                    self._counter_epoch += _U32
            else:
                # far behind: the board's count restarted
                self._counter_epoch = 0
                self._us_epoch = 0
                self._last_board_us = None
        self._last_counter = self._counter_epoch + s.counter
        if self._last_board_us is not None and s.board_us < self._last_board_us - _HALF_U32:
            self._us_epoch += _U32
        self._last_board_us = s.board_us
        self._samples.append((s, host_t, self._last_counter, self._us_epoch + s.board_us))
        return True

    def __len__(self) -> int:
        return len(self._samples)

    def take(self, accel_fs_sel: int, gyro_fs_sel: int) -> ImuBatch:
        """The queued samples as a batch (accel m/s^2, gyro rad/s at these full-scale codes)."""
        if not self._samples:
            return ImuBatch.empty()
        n = len(self._samples)
        board_t = np.empty(n)
        host_t = np.empty(n)
        counter = np.empty(n, np.int64)
        raw = np.empty((n, 6), np.float64)
        for i, (s, t, c, us) in enumerate(self._samples):
            board_t[i] = us * 1e-6
            host_t[i] = t
            counter[i] = c
            raw[i] = s.raw
        self._samples.clear()
        accel = raw[:, :3] / ACCEL_LSB_PER_G[accel_fs_sel] * STANDARD_GRAVITY_MPS2
        gyro = np.radians(raw[:, 3:] / GYRO_LSB_PER_DPS[gyro_fs_sel])
        return ImuBatch(board_t, host_t, counter, accel.astype(np.float32), gyro.astype(np.float32))
