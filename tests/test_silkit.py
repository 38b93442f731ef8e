"""Vector SIL Kit as the bus (``--bus silkit``): bit-identical to in-process in every
grouping, Vector's own monitor sees the run, and whatever goes wrong ends in one line."""

import json
import os
import signal
import subprocess
import time

import pyarrow.parquet as pq
import pytest
from support import kill_during_run, rbs_cmd, wait_for_node
from test_backends import frames

from cosim.bus import BusSpec
from scenarios.run import run
from scenarios.scenario import load_scenario

pytestmark = pytest.mark.slow  # each runs the testbed on SIL Kit


def in_process(out, duration: float, *faults: str):
    scenario = load_scenario("profile1").replace(duration=duration, faults=list(faults))
    run(scenario, out, BusSpec("rbs_local", bitrate=None), trace=True)
    return out


def rbs(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run(rbs_cmd(*args), capture_output=True, text=True, timeout=timeout)


def same_run(a, b) -> None:
    """The same signals, the same frames and the same summary of every node."""
    assert pq.read_table(a / "signals.parquet").equals(pq.read_table(b / "signals.parquet"))
    assert frames(a) == frames(b)
    ma, mb = (json.loads((p / "manifest.json").read_text())["summary"] for p in (a, b))
    nodes = set(ma) - {"pace", "bus"}
    assert nodes <= set(mb) and {n: ma[n] for n in nodes} == {n: mb[n] for n in nodes}


def test_rbs_run_on_silkit_is_bit_identical_to_in_process(silkit, tmp_path):
    out = tmp_path / "silkit"
    done = rbs(
        "run", "profile1", "--duration", "60", "--bus", "silkit", "--trace", "--out", str(out)
    )
    assert done.returncode == 0, done.stderr
    assert "on silkit" in done.stdout
    same_run(in_process(tmp_path / "local", 60.0), out)
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["complete"] is True and manifest["backend"] == "silkit"
    assert "truth.parquet" in manifest["files"]  # the plant's, written in its own process


def test_one_participant_a_node_with_a_fault_gives_the_same_bits(silkit, tmp_path):
    out = tmp_path / "each"
    done = rbs(
        *("run", "profile1", "--duration", "10", "--bus", "silkit", "--participants", "each"),
        *("--fault", "F9:onset=4", "--network", "Powertrain", "--trace", "--out", str(out)),
    )
    assert done.returncode == 0, done.stderr
    same_run(in_process(tmp_path / "local", 10.0, "F9:onset=4"), out)


def registry(silkit):
    from cosim.transports.silkit.capi import load
    from cosim.transports.silkit.registry import Registry

    return Registry(load(silkit.library))


def run_on_a_registry(silkit, out, *args: str) -> tuple[subprocess.CompletedProcess, str]:
    """``rbs run profile1 --bus silkit ARGS`` on a registry of its own, closed after: the run
    and the registry's URI."""
    reg = registry(silkit)
    try:
        args = ("--bus", "silkit", "--registry", reg.uri, *args, "--out", str(out))
        return rbs("run", "profile1", *args, timeout=60), reg.uri
    finally:
        reg.close()


def test_sil_kit_monitor_lists_the_participants_and_joining_changes_nothing(silkit, tmp_path):
    reg = registry(silkit)
    monitor = subprocess.Popen(
        [str(silkit.program("sil-kit-monitor")), "--connect-uri", reg.uri],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),  # Ctrl-C ends it
    )
    try:
        time.sleep(1.0)  # the monitor joins first, as a tester would
        out = tmp_path / "watched"
        args = ("--bus", "silkit", "--registry", reg.uri, "--participants", "plant+driver,ecus")
        done = rbs("run", "profile1", "--duration", "10", *args, "--trace", "--out", str(out))
        assert done.returncode == 0, done.stderr
    finally:
        monitor.send_signal(signal.SIGINT)
        try:
            seen, _ = monitor.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            monitor.kill()
            seen, _ = monitor.communicate()
        reg.close()
    for name in ("rbs", "plant+driver", "ecus"):
        assert f"New Participant: '{name}'" in seen
        assert f"ParticipantState of '{name}': Running" in seen
    assert "New SystemState: Shutdown" in seen
    same_run(in_process(tmp_path / "local", 10.0), out)


def test_participants_started_by_hand_join_a_run_that_waits_for_them(silkit, tmp_path):
    reg = registry(silkit)
    try:
        out = tmp_path / "external"
        args = ("--bus", "silkit", "--registry", reg.uri, "--nodes", "external")
        scheduler = subprocess.Popen(
            rbs_cmd("run", "profile1", "--duration", "5", *args, "--out", str(out)),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        node = rbs("node", "all", "--bus", "silkit", "--registry", reg.uri, timeout=120)
        _, err = scheduler.communicate(timeout=120)
    finally:
        reg.close()
    assert scheduler.returncode == 0, err
    assert node.returncode == 0, node.stderr
    assert "waiting up to 120 s for a run on the SIL Kit registry" in node.stderr
    same_run_signals = pq.read_table(out / "signals.parquet")
    local = in_process(tmp_path / "local", 5.0)
    assert same_run_signals.equals(pq.read_table(local / "signals.parquet"))


def test_a_participant_that_never_comes_is_named(silkit, tmp_path):
    done, uri = run_on_a_registry(silkit, tmp_path, "--nodes", "external", "--wait", "3")
    assert done.returncode == 2
    assert done.stderr.strip().splitlines()[-1] == (
        f"rbs run: error: participant(s) all did not come up in 3 s (started? on the SIL Kit "
        f"registry {uri}?)"
    )


def test_a_killed_participant_is_named_within_5_s_and_the_run_marked_incomplete(silkit, tmp_path):
    args = ("--duration", "600", "--bus", "silkit", "--participants", "each")
    cmd = rbs_cmd("run", "profile1", *args, "--out", str(tmp_path))
    code, err, took = kill_during_run(cmd, "bcu", after=3.0)  # into the run
    assert code == 2
    assert err.strip().splitlines()[-1].startswith("rbs run: error: participant 'bcu' died")
    assert took < 5.0
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    assert manifest["complete"] is False and "bcu" in manifest["error"]
    assert not (tmp_path / "signals.parquet").exists()


def test_no_registry_there_is_one_line(silkit, tmp_path):
    reg = registry(silkit)
    uri = reg.uri
    reg.close()  # it was there; now nothing listens on its port
    done = rbs("run", "profile1", "--bus", "silkit", "--registry", uri, "--out", str(tmp_path))
    assert done.returncode == 2
    assert done.stderr.strip().splitlines() == [
        f"rbs run: error: participant 'rbs' cannot join the SIL Kit registry at {uri}: "
        "Failed to connect to SIL Kit Registry"
    ]
    assert json.loads((tmp_path / "manifest.json").read_text())["complete"] is False


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (["--participants", "plant+brake"], "--participants plant+brake: no node 'brake'"),
        (["--participants", "ecus,bcu"], "node 'bcu' is in both ecus and bcu"),
        (["--registry", "tcp://x:1"], "registry must be a silkit://HOST:PORT URI"),
    ],
)
def test_bad_silkit_options_are_one_line(args, says, tmp_path):
    done = rbs("run", "profile1", "--bus", "silkit", *args, "--out", str(tmp_path), timeout=60)
    assert done.returncode == 2
    (line,) = done.stderr.strip().splitlines()
    assert says in line


@pytest.fixture
def two_hosts():
    """Two network namespaces joined by a veth pair, 10.77.0.1 and 10.77.0.2: two machines
    as far as SIL Kit can tell (made by the test, removed after it)."""
    import shutil

    if os.geteuid() != 0 or shutil.which("ip") is None:
        pytest.skip("network namespaces need root and iproute2")
    tag = f"{os.getpid() % 100000}"
    a, b, va, vb = f"rbsa{tag}", f"rbsb{tag}", f"rbsva{tag}", f"rbsvb{tag}"

    def ip(*args):
        subprocess.run(["ip", *args], check=True, capture_output=True, timeout=10)

    try:
        ip("netns", "add", a)
        ip("netns", "add", b)
        ip("link", "add", va, "type", "veth", "peer", "name", vb)
        for ns, dev, addr in ((a, va, "10.77.0.1/24"), (b, vb, "10.77.0.2/24")):
            ip("link", "set", dev, "netns", ns)
            ip("-n", ns, "addr", "add", addr, "dev", dev)
            ip("-n", ns, "link", "set", dev, "up")
            ip("-n", ns, "link", "set", "lo", "up")
    except subprocess.CalledProcessError as exc:
        for ns in (a, b):
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)
        pytest.skip(f"cannot make network namespaces here: {exc.stderr.decode().strip()}")
    yield a, b, vb
    for ns in (a, b):
        subprocess.run(["ip", "netns", "del", ns], capture_output=True, timeout=10)


def test_a_run_across_two_network_namespaces_is_bit_identical(silkit, two_hosts, tmp_path):
    a, b, vb = two_hosts
    config = tmp_path / "tcp.json"  # TCP only: no local socket between the namespaces
    config.write_text(json.dumps({"Middleware": {"EnableDomainSockets": False}}))
    env = {**os.environ, "RBS_SILKIT_CONFIG": str(config)}
    uri = "silkit://10.77.0.1:8500"
    out = tmp_path / "two"

    def start(ns, *args):
        return subprocess.Popen(
            ["ip", "netns", "exec", ns, *rbs_cmd(*args)],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )

    reg = start(a, "silkit", "registry", "--registry", uri)
    procs = [reg]
    try:
        time.sleep(1.0)
        args = ("--bus", "silkit", "--registry", uri)
        groups = ("--nodes", "external", "--participants", "plant+driver,ecus")
        procs.append(
            start(
                a,
                "run",
                "profile1",
                "--duration",
                "10",
                *args,
                *groups,
                "--trace",
                "--out",
                str(out),
            )
        )
        procs.append(start(a, "node", "plant+driver", *args))
        procs.append(start(b, "node", "ecus", *args))
        for proc in procs[1:]:
            _, err = proc.communicate(timeout=120)
            assert proc.returncode == 0, err
    finally:
        for proc in procs:
            proc.kill()
            proc.wait(timeout=10)
    same_run(in_process(tmp_path / "local", 10.0), out)
    rx = subprocess.run(
        ["ip", "netns", "exec", b, "cat", f"/sys/class/net/{vb}/statistics/rx_bytes"],
        capture_output=True,
        text=True,
        check=True,
    )
    assert int(rx.stdout) > 100_000  # the ECUs' frames came over the veth pair


def test_frames_of_a_sender_not_in_the_run_are_counted_and_reach_no_node(silkit, tmp_path):
    import threading

    import can

    from cosim.transports.silkit.capi import load
    from cosim.transports.silkit.participant import Participant

    reg = registry(silkit)
    lib = load(silkit.library)
    intruder = Participant(lib, "intruder", reg.uri)  # no lifecycle: joins at any time
    intruder.open_can("CAN1", 0.01, tag=0, receive=False)
    lib.CanController_Start(intruder.can)
    stop = threading.Event()

    def babble() -> None:  # BattParam_ECU's ID with nonsense, as a second sender would
        frame = can.Message(arbitration_id=0x2, is_extended_id=False, data=bytes(8))
        while not stop.wait(0.002):
            intruder.send([frame])

    sender = threading.Thread(target=babble)
    sender.start()
    try:
        out = tmp_path / "intruded"
        args = ("--bus", "silkit", "--registry", reg.uri, "--participants", "plant+driver,ecus")
        done = rbs("run", "profile1", "--duration", "30", *args, "--trace", "--out", str(out))
    finally:
        stop.set()
        sender.join()
        intruder.close()
        reg.close()
    assert done.returncode == 0, done.stderr
    same_run(in_process(tmp_path / "local", 30.0), out)
    summary = json.loads((out / "manifest.json").read_text())["summary"]
    counted = summary["silkit"]["foreign_frames"]
    assert set(counted) == {"rbs", "plant+driver", "ecus"}
    assert all(n > 0 for n in counted.values()), counted


def test_a_second_run_on_the_same_registry_is_refused_and_the_first_goes_on(silkit, tmp_path):
    reg = registry(silkit)
    try:
        args = ("--bus", "silkit", "--registry", reg.uri)
        first = subprocess.Popen(
            rbs_cmd("run", "profile1", "--duration", "60", *args, "--out", str(tmp_path / "a")),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        wait_for_node(first.pid, "all")
        second = rbs("run", "profile1", *args, "--out", str(tmp_path / "b"), timeout=60)
        _, err = first.communicate(timeout=120)
    finally:
        reg.close()
    assert second.returncode == 2
    assert second.stderr.strip().splitlines() == [
        f"rbs run: error: participant 'rbs' cannot join the SIL Kit registry at {reg.uri}: a "
        "participant of that name is already there (another run? leave --registry out for a "
        "registry of this run's own, or stop the other)"
    ]
    assert first.returncode == 0, err
    assert json.loads((tmp_path / "a" / "manifest.json").read_text())["complete"] is True


def test_dump_monitor_and_python_can_follow_a_run_on_its_virtual_clock(silkit, tmp_path):
    import can

    reg = registry(silkit)
    live = ("--bus", "silkit", "--registry", reg.uri)
    tools = [
        subprocess.Popen(
            rbs_cmd(*command, *live, "--timeout", "60"),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for command in (("dump", "--log", str(tmp_path / "dump.blf")), ("monitor",))
    ]
    viewer = can.Bus(interface="silkit", channel="CAN1", registry=reg.uri)
    try:
        for tool in tools:  # both say they wait before the run starts
            said = []
            while not said or "waiting for a run" not in said[-1]:
                said.append(tool.stderr.readline())
                assert said[-1], said  # not the end of its output
            assert "on the SIL Kit registry" in said[-1]
        out = tmp_path / "run"
        args = ("--duration", "20", "--fault", "F9:onset=10", "--trace", "--out", str(out))
        done = rbs("run", "profile1", *live, *args)
        assert done.returncode == 0, done.stderr
        results = [tool.communicate(timeout=60) for tool in tools]
        heard = []
        while (frame := viewer.recv(0.5)) is not None:
            heard.append(frame)
    finally:
        viewer.shutdown()
        for tool in tools:
            tool.kill()
        reg.close()
    assert all(tool.returncode == 0 for tool in tools), results
    assert frames(out) == [  # the dump's trace is the run's own, stamped in virtual time
        (m.timestamp, m.arbitration_id, bytes(m.data)) for m in can.BLFReader(tmp_path / "dump.blf")
    ]
    first = results[1][0].splitlines()[0].split()
    assert first[2:4] == ["counter", "EngineParam_ECU"] and 10.0 <= float(first[0]) < 10.5

    def stamped(items):  # python-can's view, stamped in SIL Kit's ns: to the microsecond
        return sorted((round(t, 6), i, d) for t, i, d in items)

    seen = [(m.timestamp, m.arbitration_id, bytes(m.data)) for m in heard]
    assert stamped(seen) == stamped(frames(out))  # every frame of the run, in virtual time


def test_the_matrix_on_silkit_makes_the_same_data_set(silkit, tmp_path):
    import numpy as np

    from studies.dataset import load_dataset
    from studies.matrix import plan, run_matrix

    p = plan(["profile1"], ["F9:onset=5", "F2:onset=5"], noise_copies=2, duration=10.0)
    for bus in ("rbs_local", "silkit"):  # two cases at once on SIL Kit: two runs side by side
        record = run_matrix(tmp_path / bus, p, workers=2, report=lambda _: None, bus=bus)
        assert record["complete"], record
    a, b = load_dataset(tmp_path / "rbs_local"), load_dataset(tmp_path / "silkit")
    for name in ("X", "rates", "counters", "label"):
        assert np.array_equal(np.asarray(getattr(a, name)), np.asarray(getattr(b, name))), name
    manifest = json.loads(next((tmp_path / "silkit").rglob("manifest.json")).read_text())
    assert manifest["backend"] == "silkit"


def test_a_participant_whose_node_fails_ends_the_run_naming_it_and_why(silkit, tmp_path):
    script = tmp_path / "boom.py"
    script.write_text(
        "from faults.script import FaultScript\n"
        "class Boom(FaultScript):\n"
        "    name, node, description = 'boom', 'brake_cu', 'raises at its onset'\n"
        "    def on_tx(self, name, frame):\n"
        "        if self.active():\n"
        "            raise RuntimeError('boom at onset')\n"
        "        return frame\n"
    )
    args = ("--bus", "silkit", "--participants", "ecus", "--fault", f"{script}:onset=2")
    done = rbs("run", "profile1", "--duration", "10", *args, "--out", str(tmp_path / "run"))
    assert done.returncode == 2
    assert done.stderr.strip().splitlines()[-1] == (
        f"rbs run: error: participant 'ecus' failed: fault boom ({script}:6): RuntimeError: "
        "boom at onset"
    )
    assert json.loads((tmp_path / "run" / "manifest.json").read_text())["complete"] is False


def test_without_the_compiled_helpers_a_group_gives_the_same_bits(silkit, tmp_path):
    out = tmp_path / "pure"
    args = ("--bus", "silkit", "--participants", "plant+driver,ecus", "--fault", "F9:onset=4")
    done = subprocess.run(
        rbs_cmd("run", "profile1", "--duration", "10", *args, "--trace", "--out", str(out)),
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "RBS_PURE_PYTHON": "1"},
    )
    assert done.returncode == 0, done.stderr
    same_run(in_process(tmp_path / "local", 10.0, "F9:onset=4"), out)
