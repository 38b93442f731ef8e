"""The lockstep's wire format: the datagrams a multi-process run's participants exchange on
its lockstep channel (`channel`). They are the kernel's, not the vehicle's: no DBC knows
them.

Every datagram starts with one header::

    magic "RBS1" | kind u8 | sender u8 | flags u16 | run u64 | tick u32 | time f64 | count u16
    | length u16

``run`` is the run's identity, a random number its scheduler draws: a participant takes no
datagram of another run (and says so: two runs on one channel). ``sender`` is the
participant's index (the scheduler's is 255); ``tick``, ``time`` (the tick's virtual time, s)
and ``count`` mean what the kind says; ``length`` is the payload's.

- HELLO (a node, run 0 or the run it was started for): "I am up"; payload: its name.
- PLAN (the scheduler): the run's plan, zlib-compressed JSON, in ``count`` pieces, ``tick``
  the piece; a node that has them all builds its part of the run.
- READY (a node): built and on the bus.
- START (the scheduler): tick 0 may begin.
- TICK, up (a node): ``sender`` has done tick ``tick``; ``count`` frames follow, 14 bytes
  each: ``id u32 (bit 31 extended, bit 30 remote, bit 29 error) | dlc u8 | n u8 | data[8]``
  (the first n bytes of data are the frame's: classical CAN). On a bus that carries the
  frames itself (SocketCAN), a CRC-32 of the frame's data stands in the place of the data
  (n = 0xFF): what receivers check their frames against.
- TICK, down (the scheduler): every participant has done tick ``tick``; ``count`` sections
  follow, one a participant, each ``sender u8 | frames u16 | bytes u32`` and its frames as
  above. A node takes in every section but its own.
- NACK: up (a node), "send the TICK ``tick`` again"; down (the scheduler), "node ``flags``,
  send your TICK ``tick`` again".
- HEARTBEAT (the scheduler): alive, when it has sent nothing else for a while.
- ABORT (the scheduler): the run ends now; payload: why.
- BYE (a node, after the last tick): its summary and the files it wrote, JSON.
- FIN (the scheduler): every BYE is in; nodes may go.
"""

from __future__ import annotations

import json
import struct
import zlib
from collections.abc import Iterable, Sequence
from typing import NamedTuple

import can

from cosim.compiled import KERNEL
from cosim.frames import canonical, make_frame

MAGIC = b"RBS1"
HEADER = struct.Struct("<4sBBHQIdHH")
HELLO, PLAN, READY, START, TICK, NACK, HEARTBEAT, ABORT, BYE, FIN = range(1, 11)
KINDS = {HELLO, PLAN, READY, START, TICK, NACK, HEARTBEAT, ABORT, BYE, FIN}
SCHEDULER = 255
PIECE = 32_000  # payload bytes of one PLAN piece
_RECORD = struct.Struct("<IBB8s")
_DIGEST = struct.Struct("<IBBI4x")
EXTENDED, REMOTE, ERROR = 1 << 31, 1 << 30, 1 << 29
_ID_MASK = 0x1FFFFFFF
DIGEST = 0xFF  # the n of a frame whose data travel elsewhere


class BadDatagram(ValueError):
    """Not a datagram of this format (counted and dropped by its receiver)."""


class Datagram(NamedTuple):
    kind: int
    sender: int
    flags: int
    run: int
    tick: int
    time: float
    count: int
    payload: bytes


def pack(
    kind: int,
    sender: int,
    run: int,
    tick: int = 0,
    count: int = 0,
    payload: bytes = b"",
    flags: int = 0,
    time: float = 0.0,
) -> bytes:
    header = HEADER.pack(MAGIC, kind, sender, flags, run, tick, time, count, len(payload))
    return header + payload


def unpack(data: bytes) -> Datagram:
    """A datagram's header and payload; a BadDatagram if it is not one of ours."""
    if len(data) < HEADER.size:
        raise BadDatagram(f"{len(data)} bytes: shorter than a header")
    magic, kind, sender, flags, run, tick, t, count, length = HEADER.unpack_from(data)
    if magic != MAGIC or kind not in KINDS or len(data) != HEADER.size + length:
        raise BadDatagram("not a lockstep datagram")
    return Datagram(kind, sender, flags, run, tick, t, count, data[HEADER.size :])


# -- the frames of a tick ----------------------------------------------------------------------


def _flags(frame: can.Message) -> int:
    word = frame.arbitration_id & _ID_MASK
    if frame.is_extended_id:
        word |= EXTENDED
    if frame.is_remote_frame:
        word |= REMOTE
    if frame.is_error_frame:
        word |= ERROR
    return word


def frames_payload(frames: Sequence[can.Message], carried: bool = True) -> bytes:
    """The frames of a TICK: with their data (``carried``), or a CRC-32 of each in its
    place."""
    if carried and KERNEL is not None:
        records = KERNEL.tick_records(frames)
        if records is not None:
            return records
    parts = []
    for f in frames:
        data = bytes(f.data)
        if len(data) > 8:
            raise BadDatagram(
                f"frame 0x{f.arbitration_id:X} has {len(data)} data bytes: a multi-process run "
                "carries classical CAN frames (8 at most)"
            )
        if carried:
            parts.append(_RECORD.pack(_flags(f), f.dlc, len(data), data))
        else:
            parts.append(_DIGEST.pack(_flags(f), f.dlc, DIGEST, zlib.crc32(data)))
    return b"".join(parts)


def read_frames(payload: bytes, count: int, t: float, wanted=None) -> list[can.Message]:
    """The frames of a TICK payload as messages stamped ``t`` (only those whose standard ID
    is in ``wanted``, and every extended one, if given)."""
    if len(payload) != count * _RECORD.size:
        raise BadDatagram("a TICK's frames do not fill its payload")
    out = []
    for word, dlc, n, data in _RECORD.iter_unpack(payload):
        ident = word & _ID_MASK
        if wanted is not None and not word & EXTENDED and ident not in wanted:
            continue
        if n == DIGEST:
            raise BadDatagram("a TICK of a bus that carries its own frames")
        frame = make_frame(t, ident, bool(word & EXTENDED), data[:n])
        if word & (REMOTE | ERROR):
            frame.is_remote_frame = bool(word & REMOTE)
            frame.is_error_frame = bool(word & ERROR)
            frame.dlc = dlc
        out.append(frame)
    return out


def id_bits(ids: Iterable[int]) -> bytes:
    """The standard IDs ``ids`` as 256 bytes, bit i % 8 of byte i // 8 set for ID i."""
    bits = bytearray(256)
    for i in ids:
        if 0 <= i < 2048:
            bits[i >> 3] |= 1 << (i & 7)
    return bytes(bits)


def tick_frames(
    payload: bytes, count: int, skip: int, t: float, wanted=None, bits: bytes | None = None
) -> list[can.Message]:
    """The frames of a TICK's ``count`` sections but sender ``skip``'s (only those whose
    standard ID is in ``wanted``, and every extended one, if given; ``bits``: the same as
    `id_bits` gives), stamped ``t``, in canonical order."""
    if KERNEL is not None:
        if wanted is not None and bits is None:
            bits = id_bits(wanted)
        frames = KERNEL.tick_frames(payload, count, skip, bits, t)
        if frames is not None:
            return frames
    out: list[can.Message] = []
    for sender, n, part in read_sections(payload, count):
        if sender != skip:
            out += read_frames(part, n, t, wanted)
    return canonical(out)


_SECTION = struct.Struct("<BHI")


def sections_payload(sections: Sequence[tuple[int, int, bytes]]) -> bytes:
    """The sections of a downlink TICK: (sender, frames, their bytes) of each participant."""
    return b"".join(_SECTION.pack(s, n, len(p)) + p for s, n, p in sections)


def read_sections(payload: bytes, count: int) -> list[tuple[int, int, bytes]]:
    out, pos = [], 0
    for _ in range(count):
        if pos + _SECTION.size > len(payload):
            raise BadDatagram("a TICK's sections do not fit its payload")
        sender, n, size = _SECTION.unpack_from(payload, pos)
        pos += _SECTION.size
        out.append((sender, n, payload[pos : pos + size]))
        pos += size
    if pos != len(payload):
        raise BadDatagram("a TICK's sections do not fill its payload")
    return out


def read_digests(payload: bytes, count: int) -> list[tuple[int, int]]:
    """(ID word, CRC-32 of the data) of each frame of a TICK whose frames travel elsewhere."""
    if len(payload) != count * _DIGEST.size:
        raise BadDatagram("a TICK's digests do not fill its payload")
    out = []
    for word, _, n, crc in _DIGEST.iter_unpack(payload):
        if n != DIGEST:
            raise BadDatagram("a TICK with frames where digests were expected")
        out.append((word & (_ID_MASK | EXTENDED), crc))
    return out


def digest(frame: can.Message) -> tuple[int, int]:
    """What a frame that arrived on the bus is checked against: its ID word and CRC-32."""
    word = frame.arbitration_id & _ID_MASK | (EXTENDED if frame.is_extended_id else 0)
    return word, zlib.crc32(bytes(frame.data))


# -- the plan and the summaries ------------------------------------------------------------------


def pieces(record: dict) -> list[bytes]:
    """A JSON record, compressed and cut into PLAN pieces."""
    blob = zlib.compress(json.dumps(record, separators=(",", ":")).encode(), 6)
    return [blob[i : i + PIECE] for i in range(0, len(blob), PIECE)] or [b""]


def joined(parts: Iterable[bytes]) -> dict:
    try:
        return json.loads(zlib.decompress(b"".join(parts)))
    except (zlib.error, ValueError) as exc:
        raise BadDatagram(f"a plan that does not decode: {exc}") from None


def encode_json(value) -> bytes:
    return json.dumps(value, separators=(",", ":"), allow_nan=False).encode()


def decode_json(payload: bytes):
    try:
        return json.loads(payload)
    except ValueError as exc:
        raise BadDatagram(f"a payload that is not JSON: {exc}") from None
