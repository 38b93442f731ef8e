"""A classical CAN frame as bits on the wire: how long it is and how it arbitrates.

A data or remote frame is SOF, the arbitration and control fields, the data, the 15-bit CRC
(polynomial 0x4599 over SOF .. data, register starting at 0), then the CRC delimiter, the ACK
slot and delimiter, 7 bits of EOF and 3 of interframe space (ISO 11898-1; Bosch CAN 2.0).
From SOF to the end of the CRC a transmitter inserts a complementary stuff bit after every
five equal bits, stuff bits counting towards the next five, so a frame's length depends on
its bits: `frame_bits` computes it exactly.

Speed: the header (SOF .. DLC) of each identifier and DLC is worked out bit by bit once and
cached as its CRC register, its stuffing state and its stuff bits; the data then go through
tables 16 bits at a time (a CRC table, and a stuffing table indexed by the stuffing state and
the chunk), and the CRC through one more stuffing table. The kernel's compiled helper, where
it is built, walks their 8-bit (and 7-bit) steps, which stay in the processor's cache: the
same arithmetic a byte at a time (`keyed_bits`).
"""

from __future__ import annotations

import array
import functools
import struct

import numpy as np

from cosim.compiled import KERNEL

#: CRC-15/CAN generator polynomial (x^15 + x^14 + x^10 + x^8 + x^7 + x^4 + x^3 + 1)
CRC15_POLY = 0x4599
#: Bits after the CRC sequence, never stuffed: CRC delimiter, ACK slot, ACK delimiter, EOF,
#: interframe space.
TRAILER_BITS = 1 + 1 + 1 + 7 + 3
#: Of those, the ones after EOF: a frame is complete for its receivers this many bits before
#: the bus is free for the next one.
IFS_BITS = 3
#: SOF .. DLC of a standard (base format) and an extended frame.
HEADER_BITS = {False: 19, True: 39}


def crc15(value: int, n_bits: int, crc: int = 0) -> int:
    """The CRC-15 register after shifting in the ``n_bits`` low bits of ``value``, most
    significant first, as the CAN specification's shift register does."""
    for i in range(n_bits - 1, -1, -1):
        feedback = ((value >> i) & 1) ^ (crc >> 14)
        crc = (crc << 1) & 0x7FFF
        if feedback:
            crc ^= CRC15_POLY
    return crc


def stuff_bits(value: int, n_bits: int, state: tuple[int, int] = (-1, 0)) -> tuple[int, tuple]:
    """Stuff bits inserted into the ``n_bits`` low bits of ``value`` (most significant
    first), starting with ``state`` = (value of the current run, its length); returns their
    number and the state after them."""
    last, run = state
    added = 0
    for i in range(n_bits - 1, -1, -1):
        bit = (value >> i) & 1
        if bit == last:
            run += 1
        else:
            last, run = bit, 1
        if run == 5:  # a complementary bit follows, and starts the next run
            added += 1
            last, run = 1 - bit, 1
    return added, (last, run)


# The tables. A stuffing state between chunks is (run value, run length 1..4) numbered
# value * 4 + length - 1, 0..7 (a run of five is always broken by its stuff bit). An entry
# of a stuffing table, at index (state << width) | chunk, is (stuff bits << 3) | the state
# after the chunk. A CRC table gives the register after shifting a chunk into zero.
def _state(last: int, run: int) -> int:
    return last * 4 + run - 1


def _stuffing(width: int):
    """(stuff bits, next state) of every state and ``width``-bit chunk, bit by bit."""
    added = np.zeros((8, 1 << width), np.uint8)
    after = np.zeros((8, 1 << width), np.uint8)
    for state in range(8):
        for chunk in range(1 << width):
            n, (last, run) = stuff_bits(chunk, width, (state // 4, state % 4 + 1))
            added[state, chunk], after[state, chunk] = n, _state(last, run)
    return added, after


def _then(first, second):
    """The table of a chunk of ``first``'s width followed by one of ``second``'s."""
    (a1, s1), (a2, s2) = first, second
    mid = s1[:, :, None]
    added = a1[:, :, None] + a2[mid, np.arange(a2.shape[1])]
    return added.reshape(8, -1), s2[mid, np.arange(a2.shape[1])].reshape(8, -1)


def _packed(table) -> bytes:
    added, after = table
    return ((added << 3) | after).astype("uint8").reshape(-1).tobytes()


_CRC8 = [crc15(b, 8) for b in range(256)]
_BYTE, _SEVEN = _stuffing(8), _stuffing(7)
_STUFF8, _STUFF7 = _packed(_BYTE), _packed(_SEVEN)


@functools.cache
def _wide() -> tuple[array.array, bytes, bytes]:
    """The Python loop's 16-bit tables: its CRC table, and its stuffing tables of two bytes
    and of a byte then the CRC's seven bits. A third of a second to make, so made where
    that loop runs, not at import."""
    #: shifting 16 bits d into a register r gives crc16[(r << 1) ^ d]: (r x^16 + d x^15) mod G
    crc16 = array.array(
        "H",
        (
            ((_CRC8[v >> 8] << 8) & 0x7FFF) ^ _CRC8[((_CRC8[v >> 8] >> 7) ^ v) & 0xFF]
            for v in range(1 << 16)
        ),
    )
    return crc16, _packed(_then(_BYTE, _BYTE)), _packed(_then(_BYTE, _SEVEN))


_WORDS = [struct.Struct(f">{n}H").unpack_from for n in range(5)]  # big-endian 16-bit chunks
_headers: dict[int, tuple[int, int, int]] = {}


def arbitration_key(arbitration_id: int, is_extended: bool, is_remote: bool = False) -> int:
    """The arbitration field as a number whose order is the bus's: the lower key wins.

    Dominant bits are 0, so arbitration compares the fields bit by bit from the first: base
    ID (11 bits), then RTR of a standard frame or SRR (recessive) of an extended one, then
    IDE (dominant in a standard frame), then an extended frame's 18 more ID bits and its RTR.
    Hence a lower ID wins, a data frame beats a remote frame of the same ID, and a standard
    frame beats an extended one with the same base ID."""
    if not is_extended:
        return (arbitration_id << 21) | (is_remote << 20)
    return (
        ((arbitration_id >> 18) << 21)
        | (3 << 19)  # SRR and IDE, both recessive
        | ((arbitration_id & 0x3FFFF) << 1)
        | is_remote
    )


def identifier(key: int) -> tuple[int, bool, bool]:
    """(arbitration ID, extended, remote) of an arbitration key."""
    if (key >> 19) & 3 == 3:
        return ((key >> 21) << 18) | ((key >> 1) & 0x3FFFF), True, bool(key & 1)
    return key >> 21, False, bool((key >> 20) & 1)


def _header(key: int, dlc: int) -> tuple[int, int, int]:
    """The cache entry of a header (SOF .. DLC): its CRC register, its stuffing state and
    the frame's bits but for the data and the stuff bits after the header."""
    arbitration_id, extended, remote = identifier(key)
    rtr = 1 if remote else 0
    if extended:  # SOF, base 11, SRR, IDE, ext 18, RTR, r1, r0, DLC 4 (SOF: the leading 0)
        base, ext = arbitration_id >> 18, arbitration_id & 0x3FFFF
        header = (base << 27) | (3 << 25) | (ext << 7) | (rtr << 6) | dlc
    else:  # SOF, ID 11, RTR, IDE, r0, DLC 4
        header = (arbitration_id << 7) | (rtr << 6) | dlc
    n = HEADER_BITS[extended]
    added, state = stuff_bits(header, n)
    entry = _headers[(key << 4) | dlc] = (
        crc15(header, n),
        _state(*state),
        n + 15 + TRAILER_BITS + added,
    )
    return entry


def frame_bits(
    arbitration_id: int,
    is_extended: bool,
    data: bytes | bytearray,
    is_remote: bool = False,
    dlc: int | None = None,
) -> int:
    """Bits a classical CAN data or remote frame occupies on the bus, from SOF to the end
    of its interframe space, stuff bits included. A remote frame carries no data; its DLC
    is ``dlc``."""
    n = 0 if is_remote else len(data)
    code = (dlc or 0) if is_remote else n
    if n > 8 or not 0 <= code <= 15:
        raise ValueError(f"not a classical CAN frame: {n} data bytes, DLC {code}")
    key = arbitration_key(arbitration_id, is_extended, is_remote)
    return keyed_bits(key, b"" if is_remote else data, code)


def keyed_bits(key: int, data: bytes | bytearray, dlc: int) -> int:
    """`frame_bits` of a frame known by its `arbitration_key`, with at most 8 data bytes
    (none for a remote frame) and DLC ``dlc`` (the number of data bytes of a data frame):
    the fast path, which checks nothing."""
    entry = _headers.get((key << 4) | dlc)
    if entry is None:
        entry = _header(key, dlc)
    crc, state, bits = entry
    n = len(data)
    bits += 8 * n
    crc16, table16, stuff15 = _wide()
    for chunk in _WORDS[n >> 1](data):
        crc = crc16[(crc << 1) ^ chunk]
        t = table16[(state << 16) | chunk]
        bits += t >> 3
        state = t & 7
    if n & 1:
        byte = data[n - 1]
        crc = ((crc << 8) & 0x7FFF) ^ _CRC8[(crc >> 7) ^ byte]
        t = _STUFF8[(state << 8) | byte]
        bits += t >> 3
        state = t & 7
    return bits + (stuff15[(state << 15) | crc] >> 3)


def unstuffed_bits(is_extended: bool, n_bytes: int) -> int:
    """A frame's length without stuff bits: 47 bits plus the data for a standard frame, 67
    for an extended one."""
    return HEADER_BITS[is_extended] + 8 * n_bytes + 15 + TRAILER_BITS


def worst_case_bits(is_extended: bool, n_bytes: int) -> int:
    """The longest a frame can be: the unstuffed length plus the most stuff bits its g + 8 n
    stuffed bits can take, (g + 8 n - 1) // 4, where g = 34 for a standard frame and 54 for
    an extended one (Davis, Burns, Bril and Lukkien, "Controller Area Network (CAN)
    schedulability analysis: refuted, revisited and revised", Real-Time Systems 35, 2007)."""
    g = HEADER_BITS[is_extended] + 8 * n_bytes + 15
    return unstuffed_bits(is_extended, n_bytes) + (g - 1) // 4


#: the Python loop, kept beside the compiled one that replaces it where it is built (the
#: tests compare them)
py_keyed_bits = keyed_bits
if KERNEL is not None:
    KERNEL.tables(array.array("H", _CRC8), _STUFF8, _STUFF7, _headers, _header)
    keyed_bits = KERNEL.keyed_bits  # noqa: F811 - the same function, compiled
