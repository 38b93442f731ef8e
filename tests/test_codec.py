"""The compiled codec against cantools, and its saturation."""

import math

import cantools
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from support import vehicle_db

from cosim.codec import FrameCodec
from scenarios.scenario import VEHICLE_DBC as DEFAULT_DBC

DB = vehicle_db()
CANTOOLS = cantools.database.load_file(str(DEFAULT_DBC))


def test_every_message_uses_the_compiled_path():
    assert all(c._struct is not None for c in DB.codecs)


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(DB.codecs), st.data())
def test_encode_and_decode_equal_cantools(codec, data):
    values = {s.name: data.draw(st.floats(s.lo, s.hi, allow_nan=False)) for s in codec.signals}
    ours = codec.encode(values)
    message = CANTOOLS.get_message_by_name(codec.name)
    assert ours == bytes(message.encode(values, strict=False))
    assert codec.decode(ours) == message.decode(ours, decode_choices=False)


@settings(max_examples=100, deadline=None)
@given(st.sampled_from(DB.codecs), st.binary(min_size=8, max_size=8))
def test_decode_any_payload_equals_cantools(codec, payload):
    message = CANTOOLS.get_message_by_name(codec.name)
    assert codec.decode(payload) == message.decode(payload, decode_choices=False)


def test_encoding_saturates_and_nan_encodes_as_zero():
    c = DB.codec("Motor2Param_ECU")
    assert c.decode(c.encode({"Motor2_Torque_Demand": 1e9}))["Motor2_Torque_Demand"] == 600.0
    assert c.decode(c.encode({"Motor2_Torque_Demand": -math.inf}))["Motor2_Torque_Demand"] == -600.0
    assert c.decode(c.encode({"Motor2_Torque_Demand": math.nan}))["Motor2_Torque_Demand"] == 0.0


def test_short_frames_are_refused():
    with pytest.raises(ValueError, match="Wheel_Sensors: 3 data bytes, the DBC says 8"):
        DB.codec("Wheel_Sensors").decode(b"\0\0\0")


def test_a_layout_struct_cannot_express_falls_back_to_cantools():
    spec = cantools.database.can.Message(
        frame_id=0x300,
        name="Odd",
        length=8,
        signals=[
            cantools.database.can.Signal(
                "A",
                start=3,
                length=11,
                is_signed=True,
                conversion=cantools.database.conversion.LinearConversion(0.5, 1.0, False),
            ),
        ],
    )
    codec = FrameCodec(spec)
    assert codec._struct is None
    assert codec.decode(codec.encode({"A": 100.0}))["A"] == pytest.approx(100.0)
    assert codec.decode(codec.encode({"A": 1e9}))["A"] == pytest.approx(1023 * 0.5 + 1.0)


def test_the_counter_byte_reads_what_decoding_gives():
    import random

    rng = random.Random(5)
    for codec in DB.codecs:
        if codec.counter is None:
            continue
        assert codec.counter_byte is not None, codec.name  # every counter is a whole byte
        for _ in range(20):
            data = bytes(rng.randrange(256) for _ in range(codec.length))
            assert data[codec.counter_byte] == codec.decode(data)[codec.counter]
