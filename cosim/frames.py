"""CAN frames as the kernel makes and orders them: a fast ``can.Message`` constructor, the
canonical order of one tick's frames, and python-can filters for a set of messages. Where
the kernel's compiled helper is built, it makes the frames (the same objects, with the same
fields) and reads them back through the same slots."""

from __future__ import annotations

from collections.abc import Iterable

import can

from cosim.codec import Database
from cosim.compiled import KERNEL


class Frame(can.Message):
    """A ``can.Message`` made without the keyword-argument constructor: the runtime makes two
    thousand a second of simulated time, and this is half the cost. Everything else is
    python-can's."""

    __slots__ = ()

    @classmethod
    def make(cls, t: float, arbitration_id: int, is_extended: bool, data: bytes) -> can.Message:
        f = _new(cls)
        f.timestamp, f.arbitration_id, f.is_extended_id = t, arbitration_id, is_extended
        f.is_remote_frame = f.is_error_frame = f.is_fd = f.bitrate_switch = False
        f.error_state_indicator, f.is_rx, f.channel = False, True, None
        f.data = bytearray(data)
        f.dlc = len(f.data)
        return f


_new = object.__new__
_KNOWN_SLOTS = {
    "__weakref__",
    "arbitration_id",
    "bitrate_switch",
    "channel",
    "data",
    "dlc",
    "error_state_indicator",
    "is_error_frame",
    "is_extended_id",
    "is_fd",
    "is_remote_frame",
    "is_rx",
    "timestamp",
}


def _make_frame(t: float, arbitration_id: int, is_extended: bool, data: bytes) -> can.Message:
    return can.Message(
        timestamp=t,
        arbitration_id=arbitration_id,
        is_extended_id=is_extended,
        data=data,
        check=False,
    )


#: The fast path only while can.Message has exactly the attributes Frame.make sets.
FAST = set(can.Message.__slots__) == _KNOWN_SLOTS
make_frame = Frame.make if FAST else _make_frame
#: Whether the compiled helper makes and reads the frames (it needs the fast path's slots).
NATIVE = KERNEL is not None and FAST
if NATIVE:
    KERNEL.register(Frame, can.Message)
    make_frame = KERNEL.make


def rx_filters(db: Database, names: Iterable[str]) -> list[dict]:
    """python-can filters that pass exactly the given messages."""
    out = []
    for name in names:
        c = db.codec(name)
        out.append(
            {
                "can_id": c.frame_id,
                "can_mask": 0x1FFFFFFF if c.is_extended else 0x7FF,
                "extended": c.is_extended,
            }
        )
    return out


def _frame_id(frame: can.Message) -> int:
    return frame.arbitration_id


def canonical(frames: list[can.Message]) -> list[can.Message]:
    """Frames of one tick in the order every backend delivers them: by ID, stable (one
    sender's frames of an ID keep their order)."""
    if len(frames) > 1:
        frames.sort(key=_frame_id)
    return frames
