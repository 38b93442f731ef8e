"""The bus monitor: message-rate thresholds learned from a nominal run, alive counters and
timeouts; silent on nominal runs, alarming on the network faults."""

import json
import subprocess
import time

import can
import pytest
from support import beside_live_run, rbs_cmd, vehicle_db

from cosim.bus import DEFAULT_CHANNEL
from diagnosis.online.monitor import BusMonitor
from scenarios.nominal import rate_thresholds
from scenarios.run import free_port, run
from scenarios.scenario import load_scenario

pytestmark = pytest.mark.slow  # each runs the testbed

DB = vehicle_db()
ONSET = 5.0


@pytest.fixture(scope="module")
def rates():
    return rate_thresholds(load_scenario("profile2"))


def monitored(profile, faults, rates, tmp_path, duration=12.0):
    monitor = BusMonitor(DB, rates)
    run(
        load_scenario(profile).replace(duration=duration, faults=faults),
        tmp_path,
        observers=[monitor],
    )
    return monitor


def test_learned_thresholds_are_the_dbc_cycle_rates(rates):
    for name, (low, high) in rates.items():
        expected = round(1.0 / DB.codec(name).cycle_time)
        assert low == high == expected, name


@pytest.mark.parametrize("profile", ["profile1", "profile2"])
def test_no_alarm_on_nominal_runs(profile, rates, tmp_path):
    monitor = monitored(profile, [], rates, tmp_path, duration=60.0)
    assert monitor.alarms == []
    assert json.loads((tmp_path / "alarms.json").read_text()) == []


@pytest.mark.parametrize(
    "fault, test, message, within",
    [
        ("F9", "rate_low", "EngineParam_ECU", 1.0),
        ("F9", "counter", "EngineParam_ECU", 1.0),
        ("F10", "timeout", "EngineParam_ECU", 0.1),
        ("F11", "timeout", "Motor2Param_ECU", 0.1),
        ("F12", "rate_high", "BattParam_ECU", 1.0),
        ("F15", "counter", "EngineParam_ECU", 0.05),
        ("F16", "counter", "Motor1Param_ECU", 0.05),
        ("F17", "counter", "Mechanical_BrkParam_ECU", 0.05),
    ],
)
def test_network_faults_are_detected_soon_after_onset(
    fault, test, message, within, rates, tmp_path
):
    monitor = monitored("profile2", [f"{fault}:onset={ONSET}"], rates, tmp_path)
    hits = [a for a in monitor.alarms if a.test == test and a.message == message]
    assert hits, [a.line() for a in monitor.alarms[:5]]
    assert ONSET <= hits[0].time <= ONSET + within
    assert all(a.time >= ONSET for a in monitor.alarms)  # nothing before the fault


def test_rbs_monitor_on_a_live_bus_prints_alarms_as_they_happen(tmp_path):
    out = beside_live_run(
        ["profile2", "--duration", "8", "--realtime", "1", "--fault", "F12:onset=3"],
        ["monitor", "--duration", "12"],
        tmp_path,
        timeout=90,
    )
    lines = out.stdout.splitlines()
    assert out.returncode == 0
    alarms = [line.split() for line in lines if " s " in line]
    first = next(a for a in alarms if a[2] == "rate_high")
    assert first[3] == "BattParam_ECU" and 3.0 <= float(first[0]) <= 5.0
    before = [a for a in alarms if float(a[0]) < 3.0]
    assert before == []  # nothing before the fault


def test_a_run_behind_its_pace_raises_no_false_alarm_and_says_so(tmp_path):
    """At a pace no machine keeps, the live monitor follows the run's own clock: nothing
    before the fault, the fault's message first, and the scheduler says it is behind."""
    port = str(free_port())
    monitor = subprocess.Popen(
        rbs_cmd("monitor", "--port", port, "--timeout", "120"),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    run = subprocess.run(
        rbs_cmd(
            "run",
            "profile1",
            "--duration",
            "20",
            "--bus",
            "udp_multicast",
            "--realtime",
            "1000",
            "--fault",
            "F9:onset=10",
            "--port",
            port,
            "--out",
            str(tmp_path),
        ),
        capture_output=True,
        text=True,
        timeout=300,
    )
    out, err = monitor.communicate(timeout=120)
    assert run.returncode == 0, run.stderr
    assert "behind the pace" in run.stderr and "not the 1000x asked" in run.stderr
    pace = json.loads((tmp_path / "manifest.json").read_text())["summary"]["pace"]
    assert pace["asked"] == 1000 and pace["achieved"] < 1000
    assert monitor.returncode == 0, err
    assert "on its own clock" in err
    alarms = [line.split() for line in out.splitlines() if " s " in line]
    assert alarms and all(float(a[0]) >= 10.0 for a in alarms), alarms[:3]
    assert alarms[0][3].startswith("EngineParam_ECU")


def test_a_monitor_counting_by_the_wall_clock_follows_a_run_that_starts_later(tmp_path):
    """Frames of another sender first (no run: the wall clock), then a run on the same bus:
    the monitor takes the run's own clock from its start, and raises nothing before its
    fault."""
    port = free_port()
    monitor = subprocess.Popen(
        rbs_cmd("monitor", "--port", str(port), "--timeout", "60"),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    # the foreign frames only once it listens: its start-up takes seconds on a busy machine
    assert "waiting for a run" in monitor.stderr.readline()
    with can.Bus(
        interface="udp_multicast", channel=DEFAULT_CHANNEL["udp_multicast"], port=port
    ) as other:
        for _ in range(30):  # 1.5 s of a foreign ID: more than the monitor waits to decide
            other.send(can.Message(arbitration_id=0x123, data=b"\x01", is_extended_id=False))
            time.sleep(0.05)
    time.sleep(0.5)
    run = subprocess.run(
        rbs_cmd("run", "profile1", "--duration", "8", "--bus", "udp_multicast", "--port",
                str(port), "--fault", "F9:onset=4", "--out", str(tmp_path)),
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    out, err = monitor.communicate(timeout=120)
    assert run.returncode == 0, run.stderr
    assert monitor.returncode == 0, err
    assert "counting by the wall clock" in err and "on its own clock" in err, err
    alarms = [line.split() for line in out.splitlines() if " s " in line]
    assert alarms and all(float(a[0]) >= 4.0 for a in alarms), alarms[:3]
    assert alarms[0][3].startswith("EngineParam_ECU")
