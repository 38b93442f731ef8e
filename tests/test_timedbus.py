"""The timed bus: frame lengths against published and hand-worked frames, arbitration order,
carry-over into the next tick, the controllers' queues; at nominal load the same results as
the ideal bus and the DBC's load; a babbling idiot that delays and then starves the
lower-priority messages, which the monitor sees."""

import can
import numpy as np
import pyarrow.parquet as pq
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from support import vehicle_db

from cosim.bus import BusSpec
from cosim.errors import ConfigError
from cosim.framebits import (
    arbitration_key,
    crc15,
    frame_bits,
    unstuffed_bits,
    worst_case_bits,
)
from cosim.frames import make_frame
from cosim.timedbus import TimedBus, dbc_load
from diagnosis.online.monitor import BusMonitor
from scenarios.nominal import rate_thresholds
from scenarios.run import run
from scenarios.scenario import load_scenario

DB = vehicle_db()

# -- frame lengths -----------------------------------------------------------------------

#: Standard frames whose stuffed bit sequences are written out, stuff bit by stuff bit, in
#: the unit tests of the CanOverhead calculator (github.com/Nik89/CanOverhead,
#: TestCanOverhead.js, "Case 1" to "Case 3"): (ID, data, CRC, stuff bits, total bits with
#: the 13 unstuffed trailer bits).
CAN_OVERHEAD_CASES = [
    # ID 0, no data: SOF .. CRC are 34 dominant bits, one stuff bit after every five: 6
    (0x000, b"", 0b000000000000000, 6, 47 + 6),
    # ID 0, one zero byte: 3 stuff bits in the header, 1 in the data, none in the CRC
    (0x000, b"\x00", 0b100010000100110, 4, 55 + 4),
    # ID 0x133, FF 00 00 00 00 00 00 FF: 11 stuff bits in the data, 1 after the CRC's
    # closing five recessive bits
    (0x133, bytes([0xFF, 0, 0, 0, 0, 0, 0, 0xFF]), 0b001100001011111, 12, 111 + 12),
]


@pytest.mark.parametrize("frame_id, data, crc, stuffed, bits", CAN_OVERHEAD_CASES)
def test_standard_frames_of_the_can_overhead_calculator(frame_id, data, crc, stuffed, bits):
    header = (frame_id << 7) | len(data)  # SOF 0, ID, RTR 0, IDE 0, r0 0, DLC
    assert crc15((header << 8 * len(data)) | int.from_bytes(data, "big"), 19 + 8 * len(data)) == crc
    assert unstuffed_bits(False, len(data)) + stuffed == bits
    assert frame_bits(frame_id, False, data) == bits


def test_crc15_of_the_can_overhead_calculator():
    # CanOverhead's CRC-15 tests, whose expected values were computed with the online
    # calculator at ghsi.de (TestCanOverhead.js, "CRC 15 bits for classic CAN")
    assert crc15(0b0, 1) == 0
    assert crc15(0b11110001, 8) == 0b110001011110110
    assert crc15(0b100000110011, 12) == 0b000010001110100
    assert crc15(0b11010011101100, 14) == 0b010001010101010


def test_an_extended_frame_worked_by_hand():
    """Extended data frame 0x00005990, no data. Its SOF .. DLC field is
        0 | 00000000000 | 1 1 | 000101100110010000 | 0 0 0 | 0000
    (SOF, base ID 0, SRR and IDE, the 18 low ID bits, RTR r1 r0, DLC 0), whose bits 12-27
    are 1100010110011001, the generator x^15 + x^14 + x^10 + x^8 + x^7 + x^4 + x^3 + 1
    itself (0x4599 with its x^15), followed by eleven zeros: the field is G(x) x^11, so its
    CRC is 0. Stuffing: the first 12 zeros take 2 stuff bits (after the 5th and 10th); bits
    12-27 never run to five; the 11 zeros of the field's end and the 15 of the CRC, 26 in a
    row, take 5. 39 + 15 + 13 = 67 bits unstuffed, 74 in all."""
    header = (0b11 << 25) | (0x05990 << 7)
    assert crc15(header, 39) == 0
    assert unstuffed_bits(True, 0) == 67
    assert frame_bits(0x00005990, True, b"") == 74


def reference_bits(frame_id: int, extended: bool, data: bytes, remote: bool, dlc: int) -> int:
    """A frame's length straight from the specification's words, one bit at a time."""
    bits = [0]  # SOF

    def put(value: int, width: int) -> None:
        bits.extend((value >> i) & 1 for i in range(width - 1, -1, -1))

    if extended:
        put(frame_id >> 18, 11), put(1, 1), put(1, 1), put(frame_id & 0x3FFFF, 18)
        put(int(remote), 1), put(0, 2)
    else:
        put(frame_id, 11), put(int(remote), 1), put(0, 2)
    put(dlc, 4)
    for byte in b"" if remote else data:
        put(byte, 8)
    crc = 0
    for bit in bits:  # the shift register of the CAN specification
        feedback = bit ^ (crc >> 14)
        crc = ((crc << 1) & 0x7FFF) ^ (0x4599 if feedback else 0)
    put(crc, 15)
    stuffed, run, last = 0, 0, None
    for bit in bits:  # SOF .. CRC: a complementary bit after five equal ones
        run = run + 1 if bit == last else 1
        last = bit
        if run == 5:
            stuffed, run, last = stuffed + 1, 1, 1 - bit
    return len(bits) + stuffed + 1 + 2 + 7 + 3  # CRC delimiter, ACK, EOF, IFS


frames = st.builds(
    lambda extended, raw_id, data, remote, dlc: (
        raw_id & (0x1FFFFFFF if extended else 0x7FF),
        extended,
        b"" if remote else data,
        remote,
        dlc if remote else len(data),
    ),
    st.booleans(),
    st.integers(0, 0x1FFFFFFF),
    st.binary(max_size=8) | st.sampled_from([b"\0" * 8, b"\xff" * 8, b"\x0f\xf0" * 4]),
    st.booleans(),
    st.integers(0, 8),
)


@settings(max_examples=3000, deadline=None)
@given(frames)
def test_frame_bits_equal_the_bit_by_bit_reference_and_stay_within_the_bounds(frame):
    frame_id, extended, data, remote, dlc = frame
    bits = frame_bits(frame_id, extended, data, remote, dlc)
    assert bits == reference_bits(frame_id, extended, data, remote, dlc)
    assert unstuffed_bits(extended, len(data)) <= bits <= worst_case_bits(extended, len(data))


def test_worst_case_lengths_are_the_textbook_ones():
    # Davis et al. 2007: 8 data bytes take at most 135 bits standard, 160 extended
    assert worst_case_bits(False, 8) == 135 and worst_case_bits(True, 8) == 160
    assert unstuffed_bits(False, 8) == 111 and unstuffed_bits(True, 8) == 131


# -- arbitration -------------------------------------------------------------------------


def test_arbitration_order():
    key = arbitration_key
    assert key(0x100, False) < key(0x101, False)  # the lower ID wins
    assert key(0x100, False) < key(0x100, False, is_remote=True)  # data beats remote
    assert key(0x100, False, is_remote=True) < key(0x100 << 18, True)  # IDE: standard wins
    assert key(0x100 << 18, True) < key(0x101, False)  # base IDs first
    assert key(0x123456, True) < key(0x123456, True, is_remote=True)
    assert key(0x123456, True) < key(0x123457, True)
    assert key(0x7FF, False) < key(0x1FFFFFFF, True)


def channel(name, n):
    spec = BusSpec("rbs_local", channel=name)
    return [spec.open() for _ in range(n)]


def frame(frame_id, data=bytes(8), extended=False):
    return make_frame(0.0, frame_id, extended, data)


def test_frames_go_in_arbitration_order_and_arrive_when_their_eof_passes():
    buses = channel("arbitration", 3)
    wire = TimedBus(500_000, 0.01)
    a, b, listener = (wire.controller(x) for x in buses)
    try:
        sent = [frame(0x300), frame(0x10, extended=True), frame(0x20), frame(0x300, b"\x01")]
        for sender, f in zip((a, b, a, b), sent, strict=True):
            sender.send(f)
        wire.advance(0)
        got = listener.drain()
        assert [(f.arbitration_id, f.is_extended_id) for f in got] == [
            (0x10, True),  # base ID 0: first
            (0x20, False),
            (0x300, False),  # the first one sent of the two with this ID
            (0x300, False),
        ]
        assert bytes(got[3].data) == b"\x01"
        end, eofs = 0, []
        for f in got:
            end += frame_bits(f.arbitration_id, f.is_extended_id, f.data)
            eofs.append((end - 3) / 500_000)  # EOF: 3 bits of interframe space before the end
        assert [f.timestamp for f in got] == eofs
        assert all(f.timestamp == 0.0 for f in sent)  # the senders' frames are untouched
    finally:
        for x in buses:
            x.shutdown()


def test_a_frame_not_finished_in_its_tick_arrives_in_the_next_and_is_not_preempted():
    buses = channel("carry", 2)
    wire = TimedBus(500_000, 0.001)  # 500 bits a tick
    node, listener = (wire.controller(x) for x in buses)
    data = bytes([0xFF, 0, 0, 0, 0, 0, 0, 0xFF])  # 123 bits with ID 0x133 (CanOverhead)
    try:
        for _ in range(5):
            node.send(frame(0x133, data))
        wire.advance(0)
        first = listener.drain()
        assert [f.timestamp * 500_000 for f in first] == pytest.approx([120, 243, 366, 489])
        node.send(frame(0x001))  # higher priority, queued at tick 1 while the 5th is on the wire
        wire.advance(1)
        second = listener.drain()
        assert [f.arbitration_id for f in second] == [0x133, 0x001]
        assert second[0].timestamp * 500_000 == pytest.approx(612)  # EOF in tick 1
        s = wire.summary(DB)
        row = s["messages"]["0x133"]
        assert row["frames"] == 5 and row["delayed"] == 1
        assert row["latency_max_ms"] == pytest.approx(612 / 500)
        assert s["messages"]["Motor1Param_ECU"]["latency_max_ms"] == pytest.approx(
            (615 + frame_bits(1, False, bytes(8)) - 3 - 500) / 500
        )
    finally:
        for x in buses:
            x.shutdown()


def test_a_full_transmit_queue_drops_and_counts_the_frame():
    buses = channel("overflow", 2)
    wire = TimedBus(500_000, 0.01, tx_buffers=2)
    node, listener = (wire.controller(x) for x in buses)
    try:
        for counter in range(3):
            node.send(frame(0x048, bytes([counter] * 8)))
        node.send(frame(0x040))  # another ID has its own queue
        wire.advance(0)
        got = listener.drain()
        assert [(f.arbitration_id, f.data[0]) for f in got] == [(0x40, 0), (0x48, 0), (0x48, 1)]
        s = wire.summary(DB)
        assert s["dropped"] == s["messages"]["Wheel_Sensors"]["dropped"] == 1
    finally:
        for x in buses:
            x.shutdown()


@pytest.mark.parametrize(
    "spec, message",
    [
        (dict(bitrate=0), "bitrate must be a positive number of bit/s or none"),
        (dict(bitrate=1.5e5), "bitrate must be a positive number of bit/s or none"),
        (dict(tx_buffers=0), "tx_buffers must be a whole number of frames >= 1"),
        (dict(interface="udp_multicast", bitrate=500_000), "the timed bus runs in one process"),
    ],
)
def test_bad_bus_options_are_one_line(spec, message):
    with pytest.raises(ConfigError, match=message):
        BusSpec(**spec)


def test_the_default_bus_is_timed_in_process_only():
    assert BusSpec().bitrate == BusSpec("virtual").bitrate == 500_000
    assert BusSpec("udp_multicast").bitrate is None


# -- whole runs ----------------------------------------------------------------------------

NOMINAL = load_scenario("profile2").replace(duration=30.0)


@pytest.fixture(scope="module")
def nominal(tmp_path_factory):
    out = {}
    for name, spec in (("ideal", BusSpec(bitrate=None)), ("timed", BusSpec())):
        out[name] = tmp_path_factory.mktemp(name)
        out[name + "_result"] = run(NOMINAL, out[name], spec, trace=True)
    return out


def traced(folder):
    return [(m.timestamp, m.arbitration_id, bytes(m.data)) for m in can.BLFReader(folder)]


def test_at_nominal_load_the_timed_bus_gives_the_ideal_bus_results(nominal):
    assert pq.read_table(nominal["ideal"] / "signals.parquet").equals(
        pq.read_table(nominal["timed"] / "signals.parquet")
    )
    ideal, timed = traced(nominal["ideal"] / "trace.blf"), traced(nominal["timed"] / "trace.blf")
    assert len(ideal) == len(timed) > 50_000
    for (t0, id0, d0), (t1, id1, d1) in zip(ideal, timed, strict=True):
        assert (id0, d0) == (id1, d1)  # the same frames in the same order
        assert t0 < t1 < t0 + 0.01  # each one's EOF within the tick it was sent in
    bus = nominal["timed_result"].summary["bus"]
    assert bus["delayed"] == bus["dropped"] == bus["unsent"] == 0


def test_nominal_bus_load_is_the_dbc_load(nominal):
    bus = nominal["timed_result"].summary["bus"]
    low, high = dbc_load(DB, 500_000)
    assert 0.40 < low < bus["load"] < high < 0.55
    # the DBC's cycle times with the frames' measured lengths give the load measured
    from_dbc = sum(
        m["bits_per_frame"] / DB.codec(name).cycle_time for name, m in bus["messages"].items()
    )
    assert bus["load"] == pytest.approx(from_dbc / 500_000, rel=2e-3)


RATES = [0, 1000, 2000, 4000]  # babbling frames a second; 4000 puts the bus past 100 %
LOW_PRIORITY = ["Batt_Sensors", "Motor2_Sensors", "Driveline_Sensors", "Wheel_Sensors"]


@pytest.fixture(scope="module")
def babbling(tmp_path_factory):
    scenario = load_scenario("profile2").replace(duration=5.0)
    rates = rate_thresholds(scenario)
    out = {}
    for rate in RATES:
        monitor = BusMonitor(DB, rates)
        faults = [f"F12:onset=1,rate={rate}"] if rate else []
        result = run(
            scenario.replace(faults=faults),
            tmp_path_factory.mktemp(f"babble{rate}"),
            observers=[monitor],
        )
        out[rate] = (result.summary["bus"], monitor, result.summary["monitor"])
    return out


def test_a_babbling_idiot_delays_then_starves_the_lower_priority_messages(babbling):
    def latency(rate):
        bus = babbling[rate][0]
        return np.mean([bus["messages"][m]["latency_mean_ms"] for m in LOW_PRIORITY])

    assert latency(0) < latency(1000) < latency(2000)
    nominal, flooded = babbling[0][0], babbling[4000][0]
    assert flooded["load_peak"] > 0.99
    for m in LOW_PRIORITY:
        assert nominal["messages"][m]["frames"] == 501
        assert flooded["messages"][m]["frames"] < 120  # the first second's, and hardly any more
        lost = flooded["messages"][m]
        assert lost["dropped"] + lost["unsent"] > 300
        assert lost["waiting_max_ms"] > 3500  # queued since the onset, 4 s before the end
    assert flooded["messages"]["Motor1Param_ECU"]["frames"] == 501  # ID 1 still wins


def test_the_monitor_sees_the_babbling_idiot_on_the_timed_bus(babbling):
    def alarms(rate):
        return {(a.test, a.message) for a in babbling[rate][1].alarms}

    assert alarms(0) == set()
    assert ("rate_high", "BattParam_ECU") in alarms(1000)
    assert not {m for _, m in alarms(1000)} & set(LOW_PRIORITY)  # delayed within the tick
    for m in LOW_PRIORITY:
        assert ("rate_low", m) in alarms(4000) and ("timeout", m) in alarms(4000)
    for rate in RATES:  # the load the monitor hears is the bus's
        bus, _, heard = babbling[rate]
        assert heard["bus_load_max"] == pytest.approx(bus["load_peak"], abs=0.01)


def test_same_seed_same_bytes_on_a_flooded_bus(tmp_path):
    scenario = load_scenario("profile2").replace(duration=3.0, faults=["F12:onset=1,rate=4000"])
    for name in ("a", "b"):
        run(scenario, tmp_path / name, trace=True)
    assert traced(tmp_path / "a" / "trace.blf") == traced(tmp_path / "b" / "trace.blf")
    assert (tmp_path / "a" / "signals.parquet").read_bytes() == (
        tmp_path / "b" / "signals.parquet"
    ).read_bytes()


def test_rbs_run_bitrate_option(tmp_path):
    import json
    import subprocess

    from support import rbs_cmd

    def rbs_run(*args):
        return subprocess.run(
            rbs_cmd("run", "profile2", "--duration", "1", "--out", str(tmp_path), *args),
            capture_output=True,
            text=True,
            timeout=300,
        )

    out = rbs_run("--bitrate", "250000")
    assert out.returncode == 0, out.stderr
    assert "bus 250 kbit/s: load" in out.stdout
    assert json.loads((tmp_path / "manifest.json").read_text())["bitrate"] == 250_000
    out = rbs_run("--bitrate", "none")
    assert out.returncode == 0 and "kbit/s" not in out.stdout
    assert json.loads((tmp_path / "manifest.json").read_text())["bitrate"] is None
    for args, message in [
        (["--bitrate", "fast"], "--bitrate must be a positive number of bit/s or none"),
        (["--bus", "udp_multicast", "--bitrate", "500000"], "the timed bus runs in one process"),
        (["--tx-buffers", "0"], "tx_buffers must be a whole number of frames >= 1"),
    ]:
        out = rbs_run(*args)
        assert out.returncode == 2 and out.stderr.count("\n") == 1 and message in out.stderr
