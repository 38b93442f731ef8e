"""Your own ECU in the loop (``--external NODE``): a node the testbed leaves out, whose
messages someone else's participant sends. On SIL Kit, a BCU written with SIL Kit's own
Python binding (tests/external/silkit_bcu.py, none of the testbed's code) takes the BCU's
place bit for bit; one that sends nothing, never comes, dies or hangs is named. On a real bus
by the wall clock, a plain python-can BCU (tests/external/pythoncan_bcu.py) does, within a
stated tolerance: here on python-can's udp_multicast, on vcan0 in tests/test_vcan.py."""

import json
import re
import subprocess
import sys
from pathlib import Path

import pyarrow.parquet as pq
import pytest
from support import like_in_process, rbs_cmd
from test_backends import frames
from test_silkit import in_process, rbs, registry, run_on_a_registry

from cosim.bus import DEFAULT_CHANNEL
from scenarios.plan import build
from scenarios.run import free_port
from scenarios.scenario import load_scenario

BCU = Path(__file__).resolve().parent / "external" / "silkit_bcu.py"
PLAIN_BCU = Path(__file__).resolve().parent / "external" / "pythoncan_bcu.py"
DBC = Path(__file__).resolve().parent.parent / "dbc" / "rbs.dbc"


def with_bcu(silkit, silkit_py, tmp_path, run_args, bcu_args=(), timeout=300):
    """``rbs run profile1 --bus silkit --external bcu RUN_ARGS`` beside the test's BCU on a
    registry of the test's; (the run, the BCU) as completed processes."""
    cal = build(load_scenario("profile1")).calibration
    reg = registry(silkit)
    try:
        bcu = subprocess.Popen(
            [
                *(silkit_py, str(BCU), "--registry", reg.uri, "--dbc", str(DBC)),
                *("--soc", repr(cal.battery_soc_init), "--capacity", repr(cal.battery_capacity)),
                *bcu_args,
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        try:
            args = ("--bus", "silkit", "--registry", reg.uri, "--external", "bcu", *run_args)
            run = rbs("run", "profile1", *args, "--out", str(tmp_path / "run"), timeout=timeout)
        finally:
            try:
                out, _ = bcu.communicate(timeout=5)
            except subprocess.TimeoutExpired:
                bcu.kill()
                out, _ = bcu.communicate()
    finally:
        reg.close()
    return run, subprocess.CompletedProcess(bcu.args, bcu.returncode, out, "")


@pytest.mark.slow
def test_a_bcu_on_sil_kits_own_api_takes_the_bcus_place_bit_for_bit(silkit, silkit_py, tmp_path):
    args = ("--duration", "20", "--fault", "F12:onset=5", "--trace")  # F12: on the BCU's frames
    run, bcu = with_bcu(silkit, silkit_py, tmp_path, args)
    assert run.returncode == 0, run.stderr
    assert bcu.returncode == 0 and "Shutdown" in bcu.stdout, bcu.stdout
    ours, local = tmp_path / "run", in_process(tmp_path / "local", 20.0, "F12:onset=5")
    assert pq.read_table(ours / "signals.parquet").equals(pq.read_table(local / "signals.parquet"))
    assert frames(ours) == frames(local)
    manifest = json.loads((ours / "manifest.json").read_text())
    assert manifest["complete"] is True and manifest["external"] == ["bcu"]
    assert manifest["summary"]["silkit"]["external_frames"] == {"bcu": 201}  # its own, 10 Hz
    assert "bcu" not in manifest["summary"]  # not ours
    mine = json.loads((local / "manifest.json").read_text())["summary"]
    nodes = set(mine) - {"pace", "bus", "bcu"}
    assert {n: manifest["summary"][n] for n in nodes} == {n: mine[n] for n in nodes}
    plan = json.loads((ours / "plan.json").read_text())
    assert plan["scenario"]["external"] == ["bcu"]


@pytest.mark.slow
def test_a_bcu_that_sends_nothing_has_the_monitor_raise_its_timeout(silkit, silkit_py, tmp_path):
    args = ("--duration", "10", "--monitor")
    run, _ = with_bcu(silkit, silkit_py, tmp_path, args, ("--silent",))
    assert run.returncode == 0, run.stderr
    assert "timeout   BattParam_ECU            never heard for 0.3" in run.stdout
    assert "rate_low  BattParam_ECU" in run.stdout
    assert "warning: external node bcu sent none of its messages" in run.stderr


@pytest.mark.slow
@pytest.mark.parametrize(
    "bcu_args, says",
    [
        (
            ("--die-at", "2"),
            r"rbs run: error: participant 'bcu' \(external\) is gone: "
            r"(its connection was lost|it left the run)",
        ),
        (
            ("--hang-at", "2"),  # the run's own participant may be at step 200 or not yet
            r"rbs run: error: no tick for 10 s after tick (199|200): external participant\(s\) "
            r"bcu stopped stepping",
        ),
    ],
    ids=["dies", "hangs"],
)
def test_an_external_node_that_goes_silent_is_named(silkit, silkit_py, tmp_path, bcu_args, says):
    run, _ = with_bcu(silkit, silkit_py, tmp_path, ("--duration", "60"), bcu_args, timeout=60)
    assert run.returncode == 2
    assert re.match(says, run.stderr.strip().splitlines()[-1]), run.stderr
    manifest = json.loads((tmp_path / "run" / "manifest.json").read_text())
    assert manifest["complete"] is False


@pytest.mark.slow
def test_an_external_node_that_never_comes_is_named(silkit, tmp_path):
    done, uri = run_on_a_registry(silkit, tmp_path, "--external", "bcu", "--wait", "3")
    assert done.returncode == 2
    assert done.stderr.strip().splitlines()[-1] == (
        f"rbs run: error: participant(s) bcu (external) did not come up in 3 s (started? on "
        f"the SIL Kit registry {uri}?)"
    )
    assert f"for the external participant(s) bcu on the SIL Kit registry {uri}" in done.stderr


@pytest.mark.slow
def test_a_plain_python_can_bcu_by_the_wall_clock_takes_the_bcus_place(tmp_path):
    pace, port = 0.5, str(free_port())  # half real time: a busy CI machine keeps it
    bcu = subprocess.Popen(
        [sys.executable, str(PLAIN_BCU), "--interface", "udp_multicast", "--channel",
         DEFAULT_CHANNEL["udp_multicast"], "--port", port, "--dbc", str(DBC), "--speed",
         str(pace)],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    try:
        args = ("--bus", "udp_multicast", "--port", port, "--external", "bcu", "--realtime")
        faults = ("--fault", "F9:onset=2.5", "--fault", "F12:onset=2.5")
        run = rbs("run", "profile1", "--duration", "4", *args, str(pace), *faults, "--monitor",
                  "--out", str(tmp_path / "run"))  # fmt: skip
        assert run.returncode == 0, run.stderr
        assert bcu.wait(timeout=30) == 0  # it ends once the bus is quiet
    finally:
        bcu.kill()
    manifest = json.loads((tmp_path / "run" / "manifest.json").read_text())
    assert manifest["paced_by_the_wall_clock"]["reproducible"] is False
    assert abs(manifest["summary"]["gateway"]["external_frames"]["bcu"] - 40) <= 3
    local = in_process(tmp_path / "local", 4.0, "F9:onset=2.5", "F12:onset=2.5")
    ours, theirs = (pq.read_table(p / "signals.parquet") for p in (tmp_path / "run", local))
    like_in_process(ours, theirs)  # the state of charge within 0.1 %, the rest within 1 %
    alarms = [line.split() for line in run.stdout.splitlines() if line.strip().startswith("first")]
    assert alarms and all(float(a[1]) >= 2.5 for a in alarms), run.stdout
    assert {a[4] for a in alarms} >= {"EngineParam_ECU", "BattParam_ECU"}, run.stdout


def test_a_pace_the_rest_of_the_bus_does_not_keep_is_said(tmp_path):
    port = str(free_port())
    args = ("--bus", "udp_multicast", "--port", port, "--external", "bcu", "--realtime", "1000")
    done = rbs("run", "profile1", "--duration", "3", *args, "--out", str(tmp_path / "run"))
    assert done.returncode == 0, done.stderr
    assert "behind the pace: " in done.stderr and "not the 1000x asked" in done.stderr


def test_a_second_sender_of_the_testbeds_own_messages_ends_a_wall_clock_run(tmp_path):
    """Another sender of the testbed's messages on the real bus (another run?) could send the
    external node's too: the run ends in one line rather than take its frames."""
    import time

    import can

    port = str(free_port())
    args = ("--bus", "udp_multicast", "--port", port, "--external", "bcu", "--realtime", "1")
    run = subprocess.Popen(
        rbs_cmd("run", "profile1", "--duration", "20", *args, "--out", str(tmp_path / "run")),
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    bus = can.Bus(interface="udp_multicast", channel=DEFAULT_CHANNEL["udp_multicast"], port=port)
    try:
        time.sleep(4.0)  # into the run (its start-up included)
        sensors = can.Message(arbitration_id=0x40, data=bytes(8), is_extended_id=False)
        for _ in range(20000):  # Batt_Sensors, the plant's, more than the run's own echo
            bus.send(sensors)
        _, err = run.communicate(timeout=60)
    finally:
        bus.shutdown()
        run.kill()
    assert run.returncode == 2
    where = f"udp_multicast {DEFAULT_CHANNEL['udp_multicast']}"
    assert err.strip().splitlines()[-1] == (
        f"rbs run: error: gateway: {where} carries frames of the testbed's own messages "
        "(ID 0x40) from another sender: another run on this bus?"
    ), err


ON_RX = """from faults.script import FaultScript
class Deaf(FaultScript):
    name, node, description = 'deaf', 'bcu', 'drops what the BCU receives'
    def on_message(self, name, frame):
        return None
"""


@pytest.mark.parametrize(
    "args, says",
    [
        (
            ("--external", "bcu"),
            "external node(s) bcu: they join a run on --bus silkit (a participant of that "
            "name) or on a real bus by the wall clock (socketcan, udp_multicast), not on "
            "rbs_local",
        ),
        (
            ("--bus", "socketcan", "--external", "bcu"),
            "external node(s) bcu on socketcan: the run goes by the wall clock, at --realtime "
            "FACTOR (1: real time)",
        ),
        (
            ("--bus", "silkit", "--external", "plant", "--fault", "F14"),
            "fault F14: acts inside node 'plant', which is external: only a fault on the "
            "frames it sends can act on a node the testbed does not run",
        ),
        (
            ("--bus", "silkit", "--external", "bcu", "--fault", "{script}"),
            "fault deaf: acts on what it receives node 'bcu', which is external: only a fault "
            "on the frames it sends can act on a node the testbed does not run",
        ),
        (("--bus", "silkit", "--external", "bms"), "--external: no node 'bms'; nodes: driver"),
        (
            ("--bus", "silkit", "--external", "bcu", "--external", "bcu"),
            "--external: node 'bcu' is named twice",
        ),
    ],
    ids=["in-process", "no-pace", "parameter-fault", "rx-fault", "no-node", "twice"],
)
def test_what_an_external_node_cannot_be_is_refused_in_one_line(args, says, tmp_path):
    script = tmp_path / "deaf.py"
    script.write_text(ON_RX)
    args = tuple(a.format(script=script) for a in args)
    done = rbs("run", "profile1", "--duration", "5", *args, "--out", str(tmp_path / "run"))
    assert done.returncode == 2
    assert done.stderr.strip().splitlines()[-1].startswith(f"rbs run: error: {says}")
    assert not (tmp_path / "run").exists()  # refused before the run folder


def test_a_scenario_file_names_its_external_nodes(tmp_path):
    good = tmp_path / "mine.toml"
    good.write_text('cycle = "profile1"\nduration = 5.0\nexternal = ["bcu", "ptc"]\n')
    plan = build(load_scenario(good))
    assert [n.name for n in plan.nodes()] == [
        "driver", "engine_ecu", "motor1_cu", "motor2_cu", "brake_cu", "plant"
    ]  # fmt: skip
    assert plan.external_ids()[(2, False)] == "bcu"  # BattParam_ECU, by the DBC's BO_ ... BCU
    assert set(plan.external_ids().values()) == {"bcu", "ptc"}
    assert plan.describe()["external"] == ["bcu", "ptc"]
    bad = tmp_path / "bad.toml"
    bad.write_text('cycle = "profile1"\nexternal = "bcu"\n')
    done = rbs("run", str(bad))
    assert done.returncode == 2
    assert done.stderr.strip().splitlines()[-1] == (
        f"rbs run: error: {bad}: field 'external': must be a list of node names, as \"bcu\""
    )
    assert "external" not in build(load_scenario("profile1")).record()["scenario"]
