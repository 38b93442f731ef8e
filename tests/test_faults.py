"""The CI scenario matrix: the nominal case and every fault of Table 2 on python-can's own
`virtual` bus, timed at 500 kbit/s (the default), each asserting the signature it must leave,
measured from the run's own trace and signals."""

import json
import math
import re
import subprocess

import can
import numpy as np
import pyarrow.parquet as pq
import pytest
from support import rbs_cmd, vehicle_db

from cosim.bus import BusSpec
from cosim.errors import ConfigError
from faults.catalog import CATALOG, make
from scenarios.run import run
from scenarios.scenario import load_scenario

pytestmark = pytest.mark.slow  # each runs the testbed

ONSET = 7.0
#: Profile 2 (highway) from a lower state of charge, so the engine runs too; noise off, so
#: that a signature is exact.
BASE = load_scenario("profile2").replace(
    duration=16.0, noise=False, parameters={"battery_soc_init": 0.5}
)
DB = vehicle_db()
NETWORK = {"F9", "F10", "F11", "F12", "F15", "F16", "F17"}


def case(tmp_path_factory, name: str):
    out = tmp_path_factory.mktemp(name)
    faults = [] if name == "nominal" else [name if name == "F13" else f"{name}:onset={ONSET}"]
    run(
        BASE.replace(faults=faults),
        out,
        BusSpec("virtual"),
        trace=name in NETWORK or name == "nominal",
    )
    return out


@pytest.fixture(scope="module")
def nominal(tmp_path_factory):
    return case(tmp_path_factory, "nominal")


def table(out, name="signals"):
    t = pq.read_table(out / f"{name}.parquet")
    return {c: t.column(c).to_numpy() for c in t.column_names}


def frames(out):
    """(the time of the tick it was sent in, ID, data) of every traced frame: a frame on the
    timed bus is stamped when its EOF passed, within its tick at these loads."""
    return [
        (tick_time(m.timestamp), m.arbitration_id, bytes(m.data))
        for m in can.BLFReader(out / "trace.blf")
    ]


def tick_time(t: float, dt: float = 0.01) -> float:
    return math.floor(t / dt + 1e-6) * dt


def summary(out):
    return json.loads((out / "manifest.json").read_text())["summary"]


@pytest.mark.parametrize("name", ["nominal", *CATALOG])
def test_fault_signature(name, nominal, tmp_path_factory):
    out = nominal if name == "nominal" else case(tmp_path_factory, name)
    ledger = json.loads((out / "faults.json").read_text())
    s, ref = table(out), table(nominal)
    before = s["time"] < ONSET
    if name == "nominal":
        assert ledger == []
        return
    assert [e["fault"] for e in ledger] == [name]
    if name != "F13":  # nothing happens before the onset
        for column in s:
            assert np.array_equal(s[column][before], ref[column][before]), column
    SIGNATURES[CATALOG[name].__mro__[1].__name__](name, out, s, nominal)


def sensor(name, out, s, nominal):
    signal = CATALOG[name].signal
    truth = table(out, "truth")[signal]
    step = DB.codec(DB.signal_message[signal]).message.get_signal_by_name(signal).scale
    seen = (np.abs(truth) > 0.05 * np.abs(truth).max()) & (s["time"] > 0)  # row 0: nothing sent
    after = s["time"] > ONSET + 0.05
    assert (seen & after).sum() > 20 and (seen & ~after).sum() > 10
    gain = np.where(after, 1.1, 1.0)  # the bias: 10 % of the value, from the onset on
    np.testing.assert_allclose(s[signal][seen], (gain * truth)[seen], rtol=0, atol=1.5 * step)


def parameter(name, out, s, nominal):
    p = CATALOG[name].parameter
    built = {"wheel_inertia": 3.6, "wheel_radius": 0.305, "battery_soc_init": 0.5}[p]
    assert summary(out)["plant"]["parameters"][p] == pytest.approx(built * 1.1)
    truth = table(out, "truth")
    if name == "F13":
        assert truth["Battery_SOC"][0] == pytest.approx(0.55)
        assert s["Battery_SOC"][1] == pytest.approx(0.5, abs=1e-3)  # the BCU still believes 0.5
        ref_truth = table(nominal, "truth")  # and the fuller battery has the higher voltage
        assert truth["Battery_Voltage"][0] > ref_truth["Battery_Voltage"][0] + 1.0
    else:
        after = s["time"] > ONSET + 0.5
        ref = table(nominal)
        assert not np.array_equal(s["Vehicle_Speed"][after], ref["Vehicle_Speed"][after])
    if name == "F14":  # the car rolls 10 % further per wheel turn
        moving = truth["Wheel_Output_Speed"] > 1.0
        late = truth["time"] > ONSET
        np.testing.assert_allclose(
            truth["Vehicle_Speed"][moving & late] / truth["Wheel_Output_Speed"][moving & late],
            0.3355,
            rtol=1e-3,
        )


def _times(out, ids):
    return np.array([t for t, i, _ in frames(out) if i in ids])


def drop(name, out, s, nominal):
    ids = {6, 7}  # EngineParam_ECU: demand (10 ms) and limits (20 ms), 150 frames a second
    t = _times(out, ids)
    for start in np.arange(0.0, BASE.duration - 1.0, 1.0):
        n = np.sum((t >= start - 1e-9) & (t < start + 1.0 - 1e-9))
        if start >= ONSET:
            assert abs(n / 150 - 0.88) <= 0.01, (start, n)  # 12 % +- 1 % dropped
        else:
            assert n == 150, (start, n)


def burst(name, out, s, nominal):
    ids = {6, 7} if name == "F10" else {1, 3, 4, 5, 6, 7, 8, 0x20}
    t = _times(out, ids)
    length, every = 0.5, 10.0
    phase = (t - ONSET) % every
    in_burst = (t >= ONSET - 1e-9) & (phase < length - 1e-9)
    assert not in_burst.any()  # nothing in the bursts
    ref = _times(nominal, ids)
    ref_phase = (ref - ONSET) % every
    expected = ref[~((ref >= ONSET - 1e-9) & (ref_phase < length - 1e-9))]
    np.testing.assert_array_equal(t, expected)  # everything outside them


def babble(name, out, s, nominal):
    t = _times(out, {2})
    before = np.sum(t < ONSET) / ONSET
    after = np.sum(t >= ONSET) / (BASE.duration - ONSET)
    assert before == pytest.approx(10, abs=0.5)  # its 100 ms cycle
    assert after > 50 * before  # babbling: about 1010 a second


def stale(name, out, s, nominal):
    frame_id = {"F15": 6, "F16": 1, "F17": 4}[name]
    sent = [(t, data[7]) for t, i, data in frames(out) if i == frame_id]
    age_ticks = 100  # 1 s of a 10 ms message
    for t, counter in sent:
        k = round(t / 0.01)
        expected = (k - age_ticks) % 256 if t >= ONSET + 1.0 else k % 256
        if t >= ONSET and t < ONSET + 1.0:
            continue  # the history reaches back before the onset: those frames are stale too
        assert counter == expected, (t, counter, expected)
    assert len(sent) > 1000


SIGNATURES = {
    "SensorBias": sensor,
    "ParameterChange": parameter,
    "Drop": drop,
    "Burst": burst,
    "Babble": babble,
    "Stale": stale,
}


def test_same_seed_same_bytes_with_faults(tmp_path):
    scenario = BASE.replace(faults=["F9:onset=2", "F2:onset=3"], noise=True, duration=6.0)
    run(scenario, tmp_path / "a", trace=True)
    run(scenario, tmp_path / "b", trace=True)
    assert (tmp_path / "a" / "signals.parquet").read_bytes() == (
        tmp_path / "b" / "signals.parquet"
    ).read_bytes()
    stamped = [
        [(m.timestamp, m.arbitration_id, bytes(m.data)) for m in can.BLFReader(d / "trace.blf")]
        for d in (tmp_path / "a", tmp_path / "b")
    ]
    assert stamped[0] == stamped[1] and len(stamped[0]) > 10_000


def test_fault_markers_are_in_the_traces(tmp_path):
    run(BASE.replace(faults=["F10:onset=2,end=5"], duration=6.0), tmp_path, trace=True)
    asc = (tmp_path / "trace.asc").read_text()
    assert "2.000000 fault F10 on" in asc and "5.000000 fault F10 off" in asc


def test_several_faults_at_once_and_a_fault_that_ends(tmp_path):
    run(
        BASE.replace(faults=["F12:onset=2,end=4", "F7:onset=3"], duration=6.0), tmp_path, trace=True
    )
    ledger = json.loads((tmp_path / "faults.json").read_text())
    assert [(e["fault"], e["onset"], e["end"]) for e in ledger] == [
        ("F12", 2.0, 4.0),
        ("F7", 3.0, None),
    ]
    t = _times(tmp_path, {2})
    assert np.sum((t >= 2) & (t < 4)) > 1000 and np.sum(t >= 4.05) < 25


@pytest.mark.parametrize(
    "spec, message",
    [
        ("F99", "no fault 'F99' (did you mean F9?)"),
        ("F9:rat=0.2", "no parameter 'rat' (did you mean rate?)"),
        ("F9:onset=5,end=2", "needs 0 <= onset < end"),
        ("F9:onset", "'onset' is not name=number"),
    ],
)
def test_bad_fault_specs_get_one_line(spec, message):
    with pytest.raises(ConfigError, match=re.escape(message)):
        make(spec)


def test_a_user_script_by_path(tmp_path):
    script = tmp_path / "mine.py"
    script.write_text(
        "from faults.script import FaultScript\n"
        "class Silence(FaultScript):\n"
        "    name, node, description = 'silence', 'brake_cu', 'the brake CU stops talking'\n"
        "    def on_tx(self, name, frame):\n"
        "        return None if self.active() else frame\n"
    )
    run(BASE.replace(faults=[f"{script}:onset=1"], duration=3.0), tmp_path / "out", trace=True)
    t = _times(tmp_path / "out", {0x24})
    assert t.max() < 1.0


def test_rbs_faults_ranges_are_the_ranges_a_run_refuses_outside():
    out = subprocess.run(rbs_cmd("faults", "--ranges"), capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    for cls in CATALOG.values():
        block = out.stdout.split(f"{cls.name:<4} ", 1)[1].split("\nF", 1)[0]
        for name, p in cls.spec().items():
            assert re.search(
                rf"^ +{name} +\S+ +" + re.escape(f"[{p.low:g}, {p.high:g}]"), block, re.M
            ), name
    # the edge of a listed range: inside runs, outside is refused
    with pytest.raises(ConfigError, match=r"rate=1\.01 is out of range \[0, 1\]"):
        make("F9:rate=1.01")
    assert make("F9:rate=1").values["rate"] == 1
