"""The same scenario and seed give bit-identical signals on every backend; a node process
that dies is named and ends the run."""

import json
import os
import signal
import subprocess
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest
from support import kill_during_run, rbs_cmd

from cosim.bus import BusSpec
from scenarios.plan import NODES
from scenarios.run import free_port, run
from scenarios.scenario import load_scenario

pytestmark = pytest.mark.slow  # each runs the testbed

SCENARIO = load_scenario("profile2").replace(duration=60.0)


#: The ideal in-process bus: frames arrive at once, stamped with the tick they were sent in,
#: as on the multi-process buses (the timed bus is compared with it in test_timedbus.py).
IDEAL = {"bitrate": None}


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("rbs_local")
    run(SCENARIO, out, BusSpec("rbs_local", **IDEAL), trace=True)
    return out


def same_signals(a: Path, b: Path) -> bool:
    return pq.read_table(a / "signals.parquet").equals(pq.read_table(b / "signals.parquet"))


def test_python_can_virtual_bus_gives_the_same_bits(reference, tmp_path):
    run(SCENARIO, tmp_path, BusSpec("virtual", **IDEAL))
    assert same_signals(reference, tmp_path)


def test_one_process_per_node_on_udp_multicast_gives_the_same_bits(reference, tmp_path):
    run(SCENARIO, tmp_path, BusSpec("udp_multicast"), trace=True)
    assert same_signals(reference, tmp_path)
    assert frames(tmp_path) == frames(reference)  # the whole bus, frame for frame


def frames(run_folder: Path) -> list[tuple]:
    import can

    return [
        (m.timestamp, m.arbitration_id, bytes(m.data))
        for m in can.BLFReader(run_folder / "trace.blf")
    ]


def test_lost_sync_and_ack_frames_are_retransmitted(tmp_path):
    short = SCENARIO.replace(duration=3.0)
    run(short, tmp_path / "clean", BusSpec("rbs_local"))
    run(short, tmp_path / "lossy", BusSpec("udp_multicast"), loss=0.02)
    assert same_signals(tmp_path / "clean", tmp_path / "lossy")


def _vcan0() -> bool:
    return os.path.exists("/sys/class/net/vcan0")


# The socketcan backend on a real vcan0 (signals and frames against the in-process run, the
# tools beside it, a killed node): tests/test_vcan.py, in the test guest where there is none.


def test_traces_are_readable_by_python_can(reference):
    import can

    blf = list(can.BLFReader(reference / "trace.blf"))
    asc = list(can.ASCReader(reference / "trace.asc"))
    assert len(blf) == len(asc) > 100_000
    assert blf[0].timestamp == 0.0 and blf[-1].timestamp == pytest.approx(60.0)  # the last tick
    manifest = json.loads((reference / "manifest.json").read_text())
    assert set(manifest["files"]) == {
        "trace.blf",
        "trace.asc",
        "signals.parquet",
        "truth.parquet",
        "faults.json",
        "plan.json",
    }


def test_a_killed_node_is_named_within_5_s_and_the_run_marked_incomplete(tmp_path):
    cmd = rbs_cmd(
        "run", "profile1", "--duration", "600", "--bus", "udp_multicast", "--out", str(tmp_path)
    )
    code, err, took = kill_during_run(cmd, "bcu", after=1.0)  # let it run a little
    assert code != 0
    assert "node 'bcu' died" in err
    assert took < 5.0
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    assert manifest["complete"] is False and "bcu" in manifest["error"]
    assert not (tmp_path / "signals.parquet").exists()


def external_run(port: str, out: Path, *args: str) -> list[str]:
    """``rbs run`` waiting for nodes started elsewhere."""
    return rbs_cmd(
        "run",
        *args,
        "--bus",
        "udp_multicast",
        "--nodes",
        "external",
        "--port",
        port,
        "--out",
        str(out),
    )


def test_a_scheduler_of_external_nodes_names_those_that_never_come(tmp_path):
    port = str(free_port())
    driver = subprocess.Popen(rbs_cmd("node", "driver", "--port", port), cwd=tmp_path)
    try:
        out = subprocess.run(
            external_run(port, tmp_path / "run", "--wait", "10"),
            capture_output=True,
            text=True,
            timeout=120,
        )
    finally:
        driver.terminate()
        driver.wait(timeout=30)
    assert out.returncode == 2
    assert out.stderr.splitlines()[-1] == (
        "rbs run: error: node(s) ptc, bcu, engine_ecu, motor1_cu, motor2_cu, brake_cu, plant "
        f"did not come up in 10 s (started? on the lockstep channel 239.74.163.3:{int(port) + 1}-"
        f"{int(port) + 2}?)"
    )
    assert json.loads((tmp_path / "run" / "manifest.json").read_text())["complete"] is False


def test_a_dead_external_node_is_named_by_its_silence(tmp_path):
    port = str(free_port())
    nodes = {
        name: subprocess.Popen(rbs_cmd("node", name, "--port", port), cwd=tmp_path)
        for name in NODES
    }
    scheduler = subprocess.Popen(
        external_run(port, tmp_path / "run", "--duration", "600"),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:  # the first frame on the bus: every node is up and stepping
        subprocess.run(rbs_cmd("dump", "--count", "1", "--port", port), timeout=120, check=True)
        nodes["bcu"].kill()
        _, err = scheduler.communicate(timeout=60)
    finally:
        for proc in [scheduler, *nodes.values()]:
            proc.kill()
            proc.wait()
    assert scheduler.returncode == 2
    assert "no answer from node 'bcu' for tick" in err.splitlines()[-1]
    manifest = json.loads((tmp_path / "run" / "manifest.json").read_text())
    assert manifest["complete"] is False and "bcu" in manifest["error"]


def test_faults_give_the_same_bits_across_processes(tmp_path):
    faulty = SCENARIO.replace(duration=5.0, faults=["F9:onset=1", "F2:onset=2", "F12:onset=3"])
    run(faulty, tmp_path / "local", BusSpec("rbs_local"))
    run(faulty, tmp_path / "multi", BusSpec("udp_multicast"))
    assert same_signals(tmp_path / "local", tmp_path / "multi")
    truth = [pq.read_table(tmp_path / d / "truth.parquet") for d in ("local", "multi")]
    assert truth[0].equals(truth[1])


@pytest.mark.skipif(_vcan0(), reason="this host has vcan0")
def test_socketcan_without_can_is_one_clear_line(tmp_path):
    out = subprocess.run(
        rbs_cmd("run", "--duration", "1", "--bus", "socketcan", "--out", str(tmp_path)),
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 2
    assert out.stderr.count("\n") == 1 and "cannot open the socketcan bus on vcan0" in out.stderr


def test_an_interrupted_run_leaves_no_half_written_file(tmp_path):
    proc = subprocess.Popen(
        rbs_cmd("run", "profile1", "--trace", "--out", str(tmp_path)),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 60
    while not list(tmp_path.glob("*.part")) and time.monotonic() < deadline:
        time.sleep(0.1)
    time.sleep(1.0)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and "interrupted" in err
    assert json.loads((tmp_path / "manifest.json").read_text())["complete"] is False
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "faults.json",
        "manifest.json",
        "plan.json",
    ]
