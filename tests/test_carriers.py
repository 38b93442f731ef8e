"""The frames of a run on a CAN bus of their own (`OnBus` of
`cosim.transports.lockstep.carriers`, SocketCAN's path), on python-can's virtual bus: what a
participant and a follower make of the frames the TICKs announce, of frames ahead of them,
of strays and of foreign IDs. The same on a real vcan0: tests/test_vcan.py."""

import itertools

import can
import pytest

from cosim.errors import SimulationError
from cosim.transports.lockstep import carriers
from cosim.transports.lockstep.carriers import OnBus
from cosim.transports.lockstep.wire import make_frame

KNOWN = [(0x10, False), (0x20, False)]
channels = itertools.count()


@pytest.fixture
def bus_pair():
    channel = f"carriers-{next(channels)}"
    sender = OnBus(can.Bus(interface="virtual", channel=channel), KNOWN, channel)
    opened = []

    def reader(follower: bool = False) -> OnBus:
        bus = OnBus(can.Bus(interface="virtual", channel=channel), KNOWN, channel,
                    follower=follower)  # fmt: skip
        opened.append(bus)
        return bus

    yield sender, reader
    for bus in [sender, *opened]:
        bus.close()


def tick_frames(k: int) -> list[can.Message]:
    return [make_frame(0.0, 0x10, False, bytes([k, 1])), make_frame(0.0, 0x20, False, bytes([k]))]


def send(sender: OnBus, k: int) -> list:
    """Tick ``k``'s frames onto the bus; the section its TICK announces them by."""
    frames = tick_frames(k)
    return [(1, len(frames), sender.send(frames))]


def take(reader: OnBus, sections: list, t: float):
    assert reader.ready(sections)
    return reader.take(sections, t)


def test_a_participant_takes_exactly_the_frames_announced_stamped_with_the_tick(bus_pair):
    sender, reader = bus_pair
    node = reader()
    frames, foreign = take(node, send(sender, 0), 0.01)
    assert [(f.arbitration_id, bytes(f.data), f.timestamp) for f in frames] == [
        (0x10, b"\x00\x01", 0.01),
        (0x20, b"\x00", 0.01),
    ]
    assert foreign == []


def test_a_frame_of_a_known_id_no_tick_claims_stops_a_participant(bus_pair):
    sender, reader = bus_pair
    node = reader()
    take(node, send(sender, 0), 0.0)
    sender.bus.send(make_frame(0.0, 0x10, False, b"\xee"))  # a second sender of 0x10
    take(node, send(sender, 1), 0.01)  # it could still be of the tick ahead
    with pytest.raises(SimulationError, match="no node of this run sent .ID 0x10"):
        take(node, send(sender, 2), 0.02)


def test_a_follower_many_ticks_behind_takes_each_ticks_own_frames(bus_pair):
    sender, reader = bus_pair
    follower = reader(follower=True)
    announced = [send(sender, k) for k in range(5)]  # the run is five ticks ahead
    for k, sections in enumerate(announced):
        frames, foreign = take(follower, sections, k * 0.01)
        assert [bytes(f.data)[0] for f in frames] == [k, k]
        assert foreign == []


def test_a_follower_gives_an_unclaimed_frame_as_foreign_and_goes_on(bus_pair, monkeypatch):
    monkeypatch.setattr(carriers, "UNCLAIMED", 2)
    sender, reader = bus_pair
    follower = reader(follower=True)
    sender.bus.send(make_frame(0.0, 0x10, False, b"\xee"))
    seen = []
    for k in range(5):
        frames, foreign = take(follower, send(sender, k), k * 0.01)
        assert [bytes(f.data)[0] for f in frames] == [k, k]
        seen += [(bytes(f.data), f.timestamp) for f in foreign]
    assert seen == [(b"\xee", 0.03)]


def test_frames_of_ids_outside_the_dbc_are_foreign_on_the_ticks_clock(bus_pair):
    sender, reader = bus_pair
    node = reader()
    sender.bus.send(make_frame(123.0, 0x123, False, b"\xde\xad"))
    frames, foreign = take(node, send(sender, 0), 0.5)
    assert len(frames) == 2
    assert [(f.arbitration_id, f.timestamp) for f in foreign] == [(0x123, 0.5)]
