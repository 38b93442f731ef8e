"""Runs are isolated: two runs on one port, stray datagrams on a run's channels and a killed
scheduler, node or matrix never leave a run that says complete with wrong data, nor a
process behind."""

import json
import os
import random
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import can
import pyarrow.parquet as pq
import pytest
from can.interfaces.udp_multicast.utils import pack_message
from support import rbs_cmd

from cosim.bus import BusSpec
from cosim.transports.lockstep.channel import GROUP
from scenarios.run import free_port, run
from scenarios.scenario import load_scenario

pytestmark = pytest.mark.slow
SHORT = load_scenario("profile2").replace(duration=8.0)


@pytest.fixture(scope="module")
def clean(tmp_path_factory):
    out = tmp_path_factory.mktemp("clean")
    run(SHORT, out, BusSpec("rbs_local", bitrate=None))
    return pq.read_table(out / "signals.parquet")


def children_of(pid: int) -> list[int]:
    """Every process descended from ``pid`` that is still alive."""
    parents: dict[int, int] = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                stat = Path(f"/proc/{entry}/stat").read_text()
            except OSError:
                continue
            fields = stat.rsplit(")", 1)[1].split()
            if fields[0] != "Z":
                parents[int(entry)] = int(fields[1])
    found, todo = [], [pid]
    while todo:
        p = todo.pop()
        kids = [c for c, q in parents.items() if q == p]
        found += kids
        todo += kids
    return found


def alive(pids: list[int]) -> list[int]:
    out = []
    for p in pids:
        try:
            stat = Path(f"/proc/{p}/stat").read_text()
        except OSError:
            continue
        if stat.rsplit(")", 1)[1].split()[0] != "Z":
            out.append(p)
    return out


def gone_within(pids: list[int], seconds: float) -> list[int]:
    deadline = time.monotonic() + seconds
    while alive(pids) and time.monotonic() < deadline:
        time.sleep(0.1)
    return alive(pids)


def start(args: list[str], **kw) -> subprocess.Popen:
    return subprocess.Popen(
        rbs_cmd(*args), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw
    )


def wait_for_nodes(proc: subprocess.Popen, n: int = 8, timeout: float = 60) -> list[int]:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        kids = children_of(proc.pid)
        if len(kids) >= n:
            return kids
        time.sleep(0.2)
    raise AssertionError("the node processes never started")


def test_two_runs_on_one_port_never_mix(tmp_path, clean):
    port = str(free_port())
    args = ["run", "profile2", "--duration", "8", "--bus", "udp_multicast", "--port", port]
    # paced, so that it is surely still running when the second comes (unpaced it may end
    # first: 8 s of the run take well under a second on udp_multicast); the bits are the same
    first = start([*args, "--realtime", "2", "--out", str(tmp_path / "first")])
    wait_for_nodes(first)
    time.sleep(1.0)
    second = start([*args, "--out", str(tmp_path / "second")])
    out2, err2 = second.communicate(timeout=120)
    out1, err1 = first.communicate(timeout=120)
    assert second.returncode == 2 and err2.count("\n") == 1, err2
    assert "another run is on the lockstep channel" in err2 and "--port" in err2
    m2 = json.loads((tmp_path / "second" / "manifest.json").read_text())
    assert m2["complete"] is False
    assert first.returncode == 0, err1  # the first run heard only control: it goes on
    assert pq.read_table(tmp_path / "first" / "signals.parquet").equals(clean)


def test_stray_datagrams_on_every_port_of_a_run_change_nothing(tmp_path, clean):
    port = free_port()
    proc = start(
        [
            "run",
            "profile2",
            "--duration",
            "8",
            "--bus",
            "udp_multicast",
            "--port",
            str(port),
            "--realtime",
            "2",  # 4 s of wall time for the strays to reach (the same bits)
            "--out",
            str(tmp_path),
        ]
    )
    wait_for_nodes(proc)
    rng = random.Random(5)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
    sent, deadline = 0, time.monotonic() + 30
    while proc.poll() is None and sent < 3000 and time.monotonic() < deadline:
        size = rng.choice([0, 1, 7, 40, 41, 200, 1400, 9000])
        data = rng.randbytes(size)
        if size >= 4 and rng.random() < 0.3:
            data = b"RBS1" + data[4:]  # our magic, the rest nonsense
        if sent % 3 == 0:  # a frame in python-can's framing: a foreign ID, or one of the DBC's
            ident = rng.choice([0x123, 0x7FF, 1, 2, 0x10, 0x48])
            data = pack_message(can.Message(arbitration_id=ident, data=rng.randbytes(8)))
        target = ("239.74.163.2", port) if sent % 2 else (GROUP, port + 1)
        sock.sendto(data, target)
        sent += 1
        time.sleep(0.002)
    out, err = proc.communicate(timeout=120)
    assert sent > 100
    assert proc.returncode == 0, err
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    assert manifest["complete"] is True
    assert pq.read_table(tmp_path / "signals.parquet").equals(clean)


@pytest.mark.parametrize("victim", ["scheduler", "node"])
def test_a_killed_run_leaves_no_process_behind_within_5_s(tmp_path, victim):
    proc = start(
        ["run", "profile1", "--duration", "600", "--bus", "udp_multicast", "--out", str(tmp_path)]
    )
    nodes = wait_for_nodes(proc)
    time.sleep(1.0)
    os.kill(proc.pid if victim == "scheduler" else nodes[2], signal.SIGKILL)
    left = gone_within([proc.pid, *nodes], 5.0)
    proc.communicate(timeout=30)
    assert left == []
    if victim == "node":
        manifest = json.loads((tmp_path / "manifest.json").read_text())
        assert manifest["complete"] is False and "died" in manifest["error"]


def test_a_killed_matrix_leaves_no_worker_behind_within_5_s(tmp_path):
    proc = start(
        [
            "matrix",
            "--profiles",
            "profile1",
            "--faults",
            "F9:onset=5",
            "--duration",
            "300",
            "--noise-copies",
            "1",
            "--workers",
            "2",
            "--out",
            str(tmp_path),
        ]
    )
    deadline = time.monotonic() + 120
    while len(children_of(proc.pid)) < 2 and time.monotonic() < deadline:
        time.sleep(0.2)
    workers = children_of(proc.pid)
    assert workers
    time.sleep(2.0)
    os.kill(proc.pid, signal.SIGKILL)
    assert gone_within(workers, 5.0) == []
    proc.communicate(timeout=30)


def test_a_node_with_no_scheduler_gives_up_in_one_line(tmp_path):
    out = subprocess.run(
        rbs_cmd("node", "plant", "--port", str(free_port()), "--wait", "2"),
        capture_output=True,
        text=True,
        timeout=60,
    )
    lines = out.stderr.strip().splitlines()
    assert out.returncode == 2
    assert lines[0].startswith("node plant: waiting up to 2 s for a scheduler on")
    assert lines[-1].startswith("rbs node: error: node plant: no scheduler on") and len(lines) == 2


@pytest.mark.parametrize("tool", [["dump", "--count", "5"], ["monitor"]])
def test_dump_and_monitor_with_no_bus_say_so_and_honour_the_timeout(tool):
    out = subprocess.run(
        rbs_cmd(*tool, "--port", str(free_port()), "--timeout", "2"),
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 0, out.stderr
    assert "waiting for a run on" in out.stderr


def test_a_node_still_starting_up_is_ended_outright_not_interrupted(tmp_path):
    # a node process that has not said HELLO may still be in its start-up, where SIGTERM
    # would interrupt it aloud ("rbs node: interrupted") on the run's stderr: the scheduler
    # kills it outright; it has written nothing yet
    from cosim.errors import SimulationError
    from cosim.transports.lockstep.carriers import Inline
    from cosim.transports.lockstep.channel import Lockstep
    from cosim.transports.lockstep.scheduler import Scheduler

    said = tmp_path / "said"
    child = (
        "import signal, sys, time\n"
        "def loud(*_):\n"
        f"    open({str(said)!r}, 'w').write('interrupted'); sys.exit(130)\n"
        "signal.signal(signal.SIGTERM, loud)\n"
        "time.sleep(60)\n"
    )
    where = Lockstep(port=free_port() + 1, loopback=True)

    def spawn(name, index, run):
        return [sys.executable, "-c", child]

    scheduler = Scheduler(["bcu"], {}, where, Inline(), 0.01, spawn, startup=1.0)
    with pytest.raises(SimulationError, match="bcu"):
        try:
            scheduler.start()
        finally:
            scheduler.close("the test stops it")
    assert scheduler.procs[0].returncode == -signal.SIGKILL
    assert not said.exists()
