"""``rbs dump``: the bus live, candump-style, each frame decoded by the DBC.

    (12.340000) vcan0  048   [8]  36 06 C3 02 22 12 00 6F  Wheel_Sensors Wheel_Output_Speed=...

Works on every backend a second process can join (udp_multicast, socketcan); in-process runs
print the same lines with ``rbs run --dump``.
"""

from __future__ import annotations

import sys
from collections.abc import Mapping

import can

from cosim.codec import Database
from cosim.node import Node


def line(frame: can.Message, db: Database, channel: str, decode: bool = True) -> str:
    """One candump-style line (``-ta`` timestamps), with the decoded signals appended."""
    ident = f"{frame.arbitration_id:08X}" if frame.is_extended_id else f"{frame.arbitration_id:03X}"
    data = " ".join(f"{b:02X}" for b in frame.data)
    text = f"({frame.timestamp:.6f}) {channel}  {ident}   [{frame.dlc}]  {data:<23}"
    codec = db.by_id.get((frame.arbitration_id, frame.is_extended_id))
    if decode and codec is not None:
        try:
            values = codec.decode(frame.data)
        except ValueError as exc:
            return f"{text}  {codec.name} (malformed: {exc})"
        units = {s.name: s.unit for s in codec.message.signals}
        shown = ", ".join(
            f"{k}={_fmt(v)}{' ' + units[k] if units.get(k) else ''}" for k, v in values.items()
        )
        return f"{text}  {codec.name} {shown}"
    return text


def _fmt(v: float) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v)


class Dump(Node):
    """A passive node that prints every frame it hears (for in-process runs)."""

    name = "dump"
    decode_frames = False

    def __init__(self, db: Database, channel: str, out=sys.stdout):
        self.db, self.channel, self.out = db, channel, out
        self.rx = tuple(c.name for c in db.codecs)

    def on_frame(self, tick: int, frame: can.Message, values: Mapping[str, float] | None) -> None:
        print(line(frame, self.db, self.channel), file=self.out)
