"""Board link: the wire protocol to the claw/IMU Arduino, the serial link, a virtual board.

- :mod:`agent.board.protocol` - codes and payloads, mirrored from ``firmware/arduino/protocol.h``
- :mod:`agent.board.frames` - CRC-16/CCITT-FALSE, frame encoding and the resynchronising parser
- :mod:`agent.board.core` - the firmware's protocol/safety state machine, in Python
- :mod:`agent.board.virtual_board` - :class:`VirtualBoard`, an in-process board behind a
  pyserial-like port, for the demo and the tests when there is no Arduino
- :mod:`agent.board.link` - :class:`BoardLink`, the host side the online agent polls per frame;
  its receiving and sending halves are :mod:`agent.board.link_rx` and :mod:`agent.board.link_tx`,
  its states the table of :mod:`agent.board.states`, its commands :mod:`agent.board.commands`,
  its IMU samples :mod:`agent.board.imu_unwrap`, its checks on every reply :mod:`agent.board.replies`
"""

from agent.board.link import BoardError, BoardLink, BoardVersionError
from agent.board.states import LinkState
from agent.board.virtual_board import VirtualBoard

__all__ = ["BoardError", "BoardLink", "BoardVersionError", "LinkState", "VirtualBoard"]
