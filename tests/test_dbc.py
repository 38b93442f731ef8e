"""dbc/rbs.dbc: Table 1 and the message-ID table of the paper exactly, the rest of the loop,
and what every frame must carry."""

import math

import cantools
import pytest
from support import vehicle_db

from cosim.codec import dbc_sha256, load_file
from cosim.errors import ConfigError
from scenarios.scenario import VEHICLE_DBC as DEFAULT_DBC

DB = cantools.database.load_file(str(DEFAULT_DBC))

#: Table 1 of the paper: message, sender -> receiver, signals (our identifiers).
TABLE1 = {
    "Motor1Param_ECU": (
        "PTC",
        "Motor1CU",
        ["Motor1_Torque_Demand", "Motor1_Max_Propelling_Torque", "Motor1_Max_Braking_Torque"],
    ),
    "BattParam_ECU": ("BCU", "PTC", ["Battery_SOC"]),
    "Motor2Param_ECU": (
        "PTC",
        "Motor2CU",
        ["Motor2_Torque_Demand", "Motor2_Max_Propelling_Torque", "Motor2_Max_Braking_Torque"],
    ),
    "Mechanical_BrkParam_ECU": ("PTC", "MechBrakeCU", ["Wheel_Brake_Torque_Demand"]),
    "EngineParam_ECU": (
        "PTC",
        "EngineECU",
        ["Engine_On_Command", "Engine_Torque_Demand", "Max_Engine_Torque", "Min_Engine_Torque"],
    ),
}
#: The paper's message-ID table: ID -> (source, destination).
IDS = {
    1: ("PTC", "Motor1CU"),
    5: ("PTC", "Motor1CU"),
    2: ("BCU", "PTC"),
    3: ("PTC", "Motor2CU"),
    8: ("PTC", "Motor2CU"),
    4: ("PTC", "MechBrakeCU"),
    6: ("PTC", "EngineECU"),
    7: ("PTC", "EngineECU"),
}


def table_message(m) -> str:
    return m.dbc.attributes["TableMessage"].value if "TableMessage" in m.dbc.attributes else ""


def test_table1_messages_signals_senders_and_receivers():
    for name, (sender, receiver, signals) in TABLE1.items():
        frames = [m for m in DB.messages if table_message(m) == name]
        assert frames and frames[0].name == name, name
        carried = [s.name for m in frames for s in m.signals if not s.name.endswith("_Counter")]
        assert sorted(carried) == sorted(signals), name
        for m in frames:
            assert m.senders == [sender]
            assert all(s.receivers == [receiver] for s in m.signals)


def test_message_id_table_five_messages_on_eight_ids():
    table = {m.frame_id: m for m in DB.messages if table_message(m)}
    assert set(table) == set(IDS)
    for frame_id, (source, destination) in IDS.items():
        m = table[frame_id]
        assert m.senders == [source] and m.signals[0].receivers == [destination]
    assert len({table_message(m) for m in table.values()}) == 5
    assert "five messages on the eight message IDs" in DEFAULT_DBC.read_text()  # CM_ says how


def test_every_periodic_frame_has_a_cycle_time_and_an_alive_counter():
    for m in DB.messages:
        assert m.cycle_time and m.cycle_time % 10 == 0, m.name
        counter = m.get_signal_by_name(f"{m.name}_Counter")
        assert counter.length == 8 and counter.maximum == 255
        assert m.comment, m.name
        for s in m.signals:
            assert s.comment, (m.name, s.name)


def test_monitored_signals_s1_to_s25_each_once():
    numbers = [n for n, _, _ in vehicle_db().monitored_signals()]
    assert numbers == list(range(1, 26))


def test_si_units():
    units = {s.unit for m in DB.messages for s in m.signals if s.unit}
    assert units <= {"N.m", "rad/s", "A", "V", "degC", "m/s"}


def test_quantisation_is_below_the_sensor_noise():
    """Noise has variance 0.6 % of the signal's square: at a tenth of a signal's range the
    quantisation error (step / sqrt 12) must be under a tenth of the noise."""
    for m in DB.messages:
        for s in m.signals:
            if s.unit in (None, "") or s.name.endswith("_Counter"):
                continue
            level = 0.1 * max(abs(s.minimum), abs(s.maximum))
            noise = math.sqrt(0.006) * level
            assert s.scale / math.sqrt(12) < 0.1 * noise, (m.name, s.name)


def test_loads_in_canmatrix_too():
    canmatrix_formats = pytest.importorskip("canmatrix.formats")
    cm = canmatrix_formats.loadp_flat(str(DEFAULT_DBC))
    assert {f.arbitration_id.id for f in cm.frames} == {m.frame_id for m in DB.messages}
    for f in cm.frames:
        m = DB.get_message_by_frame_id(f.arbitration_id.id)
        assert f.name == m.name
        assert sorted(s.name for s in f.signals) == sorted(s.name for s in m.signals)


def test_every_message_round_trips_through_cantools():
    for m in DB.messages:
        values = {s.name: (s.minimum + s.maximum) / 3 for s in m.signals}
        encoded = m.encode(values, strict=False)
        decoded = m.decode(encoded, decode_choices=False)
        for s in m.signals:
            assert decoded[s.name] == pytest.approx(values[s.name], abs=s.scale), (m.name, s.name)


def test_a_dbcs_digest_without_parsing_it_is_the_loaded_ones(tmp_path):
    """Cache keys take the DBC's digest from `dbc_sha256`, which reads the file as
    `load_file` does (UTF-8, else cp1252) without parsing it."""
    assert dbc_sha256(DEFAULT_DBC) == load_file(DEFAULT_DBC).sha256
    text = DEFAULT_DBC.read_text(encoding="utf-8").replace('"Battery state', '"Batterie \xe9tat')
    cp1252 = tmp_path / "cp1252.dbc"
    cp1252.write_bytes(text.encode("cp1252"))
    assert dbc_sha256(cp1252) == load_file(cp1252).sha256 != dbc_sha256(DEFAULT_DBC)
    with pytest.raises(ConfigError, match="missing.dbc: cannot read the DBC"):
        dbc_sha256(tmp_path / "missing.dbc")
