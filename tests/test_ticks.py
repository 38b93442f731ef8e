"""A multi-process lockstep's TICKs as the kernel's helper reads, packs and waits for them
(`cosim/native/ticks.c`), against the Python code of `cosim.transports.lockstep.wire` and
`peer`: the same records, the same frames in the same order, the same refusals, and on a
real UDP socket the TICKs awaited taken and everything else handed back in order.

A whole udp_multicast run compiled against pure Python: tests/test_native.py."""

import socket
import time
from unittest import mock

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cosim.compiled import KERNEL
from cosim.frames import make_frame
from cosim.transports.lockstep import wire

pytestmark = pytest.mark.skipif(KERNEL is None, reason="the kernel's helper is not built here")

RUN = 0x1234_5678_9ABC_DEF1


@st.composite
def frames(draw, max_size=12):
    out = []
    for _ in range(draw(st.integers(0, max_size))):
        extended = draw(st.booleans())
        ident = draw(st.integers(0, 0x1FFFFFFF if extended else 0x7FF))
        if draw(st.integers(0, 9)) == 0:  # a few out of range, as a user's node might send
            ident = draw(st.integers(0, 1 << 33))
        f = make_frame(0.0, ident, extended, draw(st.binary(max_size=8)))
        if draw(st.integers(0, 4)) == 0:
            f.is_remote_frame, f.is_error_frame = draw(st.booleans()), draw(st.booleans())
            f.dlc = draw(st.integers(0, 15))
        out.append(f)
    return out


def python_payload(frames_) -> bytes:
    """wire.frames_payload's own Python path (the helper left out)."""
    with mock.patch.object(wire, "KERNEL", None):
        return wire.frames_payload(frames_)


def python_frames(payload, count, skip, t, wanted):
    """wire.tick_frames's own Python path (the helper left out)."""
    with mock.patch.object(wire, "KERNEL", None):
        return wire.tick_frames(payload, count, skip, t, wanted)


def fields(frames_) -> list[tuple]:
    return [
        (type(f), f.timestamp, f.arbitration_id, f.is_extended_id, f.is_remote_frame,
         f.is_error_frame, f.dlc, bytes(f.data), f.is_rx, f.channel)
        for f in frames_
    ]  # fmt: skip


@settings(max_examples=300, deadline=None)
@given(frames())
def test_the_records_of_a_tick_are_the_python_records(tick):
    assert KERNEL.tick_records(tick) == python_payload(tick) == wire.frames_payload(tick)


def test_a_frame_no_tick_carries_is_refused_by_both():
    big = make_frame(0.0, 0x10, False, bytes(8))
    big.data = bytearray(12)
    assert KERNEL.tick_records([big]) is None
    with pytest.raises(wire.BadDatagram, match="12 data bytes"):
        wire.frames_payload([big])


@settings(max_examples=300, deadline=None)
@given(
    st.lists(frames(), max_size=9),
    st.integers(-1, 9),
    st.none() | st.sets(st.integers(0, 0x7FF), max_size=40),
)
def test_the_frames_of_a_tick_are_the_python_frames_in_canonical_order(parts, skip, wanted):
    sections = [(i, len(p), wire.frames_payload(p)) for i, p in enumerate(parts)]
    payload, t = wire.sections_payload(sections), 0.37
    bits = None if wanted is None else wire.id_bits(wanted)
    ours = KERNEL.tick_frames(payload, len(sections), skip, bits, t)
    assert fields(ours) == fields(python_frames(payload, len(sections), skip, t, wanted))
    assert fields(wire.tick_frames(payload, len(sections), skip, t, wanted)) == fields(ours)


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=80), st.integers(0, 4), st.integers(-1, 3))
def test_a_malformed_tick_is_refused_by_both(payload, count, skip):
    """The helper gives None wherever the Python code raises, and the same frames where it
    does not."""
    try:
        theirs = fields(python_frames(payload, count, skip, 0.0, None))
    except wire.BadDatagram:
        theirs = None
    ours = KERNEL.tick_frames(payload, count, skip, None, 0.0)
    if theirs is None:
        assert ours is None
        with pytest.raises(wire.BadDatagram):
            wire.tick_frames(payload, count, skip, 0.0)
    elif ours is not None:
        assert fields(ours) == theirs


@pytest.fixture
def pair():
    """A UDP socket on loopback and one that sends to it."""
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    yield rx, lambda data: tx.sendto(data, rx.getsockname())
    rx.close()
    tx.close()


def awaited(*senders) -> bytes:
    return bytes(int(i in senders) for i in range(256))


def tick_of(sender: int, tick: int, payload: bytes = b"", run: int = RUN) -> bytes:
    return wire.pack(wire.TICK, sender, run, tick, len(payload) // 14, payload)


def test_gather_takes_the_ticks_awaited_and_hands_back_the_rest_in_order(pair):
    rx, send = pair
    records = wire.frames_payload([make_frame(0.0, 0x21, False, b"\x01\x02")])
    send(tick_of(0, 7, records))
    send(tick_of(0, 7))  # the same sender again (a NACK's answer): dropped, the first kept
    send(tick_of(1, 8))  # a tick ahead
    heartbeat = wire.pack(wire.HEARTBEAT, 255, RUN)
    send(heartbeat)
    box: dict = {}
    others = KERNEL.gather(rx.fileno(), 1.0, RUN, 7, awaited(0, 1), box)
    assert box == {0: (1, records)}
    assert others == [tick_of(1, 8), heartbeat]
    for stray in (tick_of(1, 7, run=RUN + 2), b"RBS1 not one of ours", tick_of(2, 7)):
        send(stray)
        assert KERNEL.gather(rx.fileno(), 1.0, RUN, 7, awaited(0, 1), box) == [stray]
    send(tick_of(1, 7))
    assert KERNEL.gather(rx.fileno(), 1.0, RUN, 7, awaited(0, 1), box) == []
    assert list(box) == [0, 1]  # in the order heard


def test_gather_returns_when_every_sender_awaited_is_in_or_the_time_is_up(pair):
    rx, send = pair
    box = {0: (0, b"")}
    assert KERNEL.gather(rx.fileno(), 30.0, RUN, 1, awaited(0), box) == []  # nothing awaited
    start = time.monotonic()
    assert KERNEL.gather(rx.fileno(), 0.02, RUN, 1, awaited(0, 1), box) == []
    assert time.monotonic() - start < 10  # it came back (no timing asserted beyond that)
    assert list(box) == [0]


def test_gather_refuses_what_is_not_its_arguments(pair):
    rx, _ = pair
    with pytest.raises(TypeError, match="gather"):
        KERNEL.gather(rx.fileno(), 0.0, RUN, 0, b"\x01", {})
    with pytest.raises(OSError):
        KERNEL.gather(10_000, 0.0, RUN, 0, awaited(0), {})
