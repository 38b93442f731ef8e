"""SocketCAN for real: the testbed on ``vcan0``, driven and watched as a user would, with
``rbs``, can-utils and python-can's tools (marker ``vcan``: where this machine has no vcan0
these run in the test guest, tests/guest/).

Every Python start-up is slow in an emulated guest, so two runs serve all the checks. First
`killed_run`, unpaced, gives the bus's real-time factor and then loses a node to SIGKILL.
Then `live_run`, shared by the rest: a few seconds of Profile 2 with F9 and F12, with
``candump -L``, ``rbs dump``, ``python -m can.logger`` and ``rbs monitor`` beside it and a
``cansend`` of an ID outside the DBC during it. It is asked for real time, a pace the
emulated guest is far from keeping (it reaches a few hundredths): the scheduler says it is
behind, and the monitor, on the run's own clock, raises no alarm for it."""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import can
import cantools
import pyarrow.parquet as pq
import pytest
from support import like_in_process

pytestmark = pytest.mark.vcan

ROOT = Path(__file__).resolve().parent.parent
DBC = cantools.database.load_file(str(ROOT / "dbc" / "rbs.dbc"))
PERIODIC = {m.frame_id: m for m in DBC.messages if m.cycle_time}
CLOCK = DBC.get_message_by_name("Driver_Demand")  # sent every tick by the driver
TICK_MS = 10
SCENARIO = "profile2"
DURATION = 2.2  # s: the monitor's 1 s windows [0, 1) nominal, [1, 2) with both faults
ONSET = 1.2
FAULTS = [f"F9:onset={ONSET:g}", f"F12:onset={ONSET:g},rate=200"]
F9_MESSAGE, F12_MESSAGE = "EngineParam_ECU", "BattParam_ECU"
#: The pace asked of the shared run, times real time: more than the guest keeps.
PACE = 1.0
FOREIGN = can.Message(arbitration_id=0x123, data=bytes.fromhex("DEADBEEF"), is_extended_id=False)
PROBE = 0x321  # sent until the tools beside the run hear it, before it starts
CHANNEL = "vcan0"
STARTUP = 900  # s for the nine processes of a run to come up under emulation


def say(text: str) -> None:
    """Progress on the guest's console (its pytest runs with -s): runs here take minutes."""
    print(f"[{time.strftime('%H:%M:%S')}] {text}", flush=True)


def rbs(*args: str) -> list[str]:
    return [sys.executable, "-m", "cosim.cli", *args]


def run_args(out: Path, *extra: str, traces: str = "blf,asc") -> list[str]:
    faults = [a for f in FAULTS for a in ("--fault", f)]
    return rbs(
        "run", SCENARIO, "--duration", f"{DURATION:g}", *faults, "--trace", traces,
        "--out", str(out), *extra,
    )  # fmt: skip


def cansend(frame: can.Message) -> None:
    text = f"{frame.arbitration_id:03X}#{bytes(frame.data).hex().upper()}"
    subprocess.run(["cansend", CHANNEL, text], check=True, timeout=60)


def candump_frames(path: Path) -> list[tuple[float, int, bytes]]:
    """(time, ID, data) of every line of a ``candump -L`` log (python-can's writer adds the
    direction, R or T, which canplayer ignores)."""
    frames = []
    for line in path.read_text().splitlines():
        m = re.fullmatch(r"\((\d+\.\d+)\) (\S+) ([0-9A-F]+)#([0-9A-F]*)(?: [RT])?", line.strip())
        if m:
            frames.append((float(m[1]), int(m[3], 16), bytes.fromhex(m[4])))
    return frames


def blf_frames(path: Path) -> list[tuple[float, int, bytes]]:
    return [(m.timestamp, m.arbitration_id, bytes(m.data)) for m in can.BLFReader(path)]


def dbc_only(frames) -> Counter:
    """The frames on the DBC's IDs, as (ID, data) counts."""
    return Counter((i, d) for _, i, d in frames if DBC_IDS.get(i))


DBC_IDS = {m.frame_id: m.name for m in DBC.messages}
UNBUFFERED = {**os.environ, "PYTHONUNBUFFERED": "1"}  # the tools' lines as they come


class Tool:
    """A program beside the run, its output in files."""

    def __init__(self, name: str, argv: list[str], folder: Path):
        self.name = name
        self.out, self.err = folder / f"{name}.out", folder / f"{name}.err"
        with open(self.out, "w") as out, open(self.err, "w") as err:
            self.proc = subprocess.Popen(
                argv, stdout=out, stderr=err, stdin=subprocess.DEVNULL, env=UNBUFFERED
            )

    def says(self, text: str) -> bool:
        return text in self.out.read_text() or text in self.err.read_text()

    def stop(self) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
        try:
            return self.proc.wait(timeout=120)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            return self.proc.wait()

    def output(self) -> str:
        return f"{self.name}: {self.out.read_text()[-2000:]}{self.err.read_text()[-2000:]}"


def wait_for(what: str, ok, timeout: float, every: float = 0.5, tools=()) -> None:
    deadline = time.monotonic() + timeout
    while not ok():
        for tool in tools:
            assert tool.proc.poll() is None, f"{tool.name} exited: {tool.output()}"
        assert time.monotonic() < deadline, f"{what}: not in {timeout:g} s"
        time.sleep(every)


@pytest.fixture(scope="module")
def killed_run(tmp_path_factory):
    """An unpaced run with candump beside it: its ticks a second of wall time, measured
    from candump's stamps over ``MEASURED`` ticks, then one node killed by its PID."""
    folder = tmp_path_factory.mktemp("killed")
    say("killed run: starting, unpaced")
    candump = Tool("candump", ["stdbuf", "-oL", "candump", "-L", CHANNEL], folder)
    run = Tool(
        "run",
        rbs("run", SCENARIO, "--duration", "600", "--bus", "socketcan", "--wait", str(STARTUP),
            "--out", str(folder / "run")),
        folder,
    )  # fmt: skip
    try:

        def clock() -> list[float]:
            return [t for t, i, _ in candump_frames(candump.out) if i == CLOCK.frame_id]

        wait_for("the unpaced run's ticks", lambda: len(clock()) > MEASURED, 2 * STARTUP,
                 tools=[run, candump])  # fmt: skip
        stamps = clock()
        say(f"killed run: {len(stamps)} ticks seen, killing bcu")
        rate = (len(stamps) - 1) / (stamps[-1] - stamps[0])
        victim = child_node(run.proc.pid, "bcu")
        os.kill(victim, signal.SIGKILL)
        killed = time.monotonic()
        code = run.proc.wait(timeout=120)
        took = time.monotonic() - killed
    finally:
        candump.stop()
        run.stop()
    return {"code": code, "took": took, "err": run.err.read_text(), "ticks_per_s": rate,
            "folder": folder / "run"}  # fmt: skip


MEASURED = 50


def child_node(parent: int, name: str) -> int:
    """The PID of node ``name``'s process among the children of ``parent``."""
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
            ppid = int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, ValueError, IndexError):
            continue
        if ppid == parent and b"node" in argv and name.encode() in argv:
            return int(pid)
    raise AssertionError(f"no process of node {name} under {parent}")


def test_a_killed_node_ends_the_run_named_within_5_s(killed_run):
    assert killed_run["code"] != 0
    assert "node 'bcu' died" in killed_run["err"], killed_run["err"]
    assert killed_run["took"] < 5.0
    manifest = json.loads((killed_run["folder"] / "manifest.json").read_text())
    assert manifest["complete"] is False and "bcu" in manifest["error"]
    assert not (killed_run["folder"] / "signals.parquet").exists()


def test_setup_vcan_creates_vcan0_where_there_is_none(tmp_path):
    if os.geteuid() != 0 or shutil.which("unshare") is None:
        pytest.skip("needs root and unshare, for a network namespace without vcan0")
    script = ROOT / "docker" / "setup-vcan.sh"
    check = f"ip -details link show {CHANNEL}"
    # a network namespace of its own, and a sysfs of it, as a container has
    inside = "mount -t sysfs sysfs /sys && "
    inside += f"! {check} >/dev/null 2>&1 && sh {script} && sh {script} && {check}"
    done = subprocess.run(
        ["unshare", "--net", "--mount", "sh", "-c", inside],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stdout + done.stderr
    assert done.stdout.count(f"setup-vcan: {CHANNEL} is up") == 2  # twice: it is idempotent
    assert "vcan" in done.stdout.split(f"{CHANNEL}:", 1)[1] and "UP" in done.stdout


def test_the_socketcan_real_time_factor_against_the_in_process_one(
    killed_run, reference, record_property
):
    socketcan = killed_run["ticks_per_s"] * TICK_MS / 1000
    summary = (reference / "stdout.txt").read_text().splitlines()[0]
    m = re.search(r"(\d+(?:\.\d+)?) s on rbs_local in (\d+(?:\.\d+)?) s", summary)
    assert m, summary
    in_process = float(m[1]) / float(m[2])
    line = (
        f"socketcan {socketcan:.3f}x real time (9 processes, ticks a second of wall time "
        f"between two of candump's stamps), in-process {in_process:.2f}x (the whole run): "
        f"ratio {socketcan / in_process:.3f}"
    )
    print(line)
    record_property("real-time factors", line)
    assert socketcan > 0 and in_process > 0


@pytest.fixture(scope="module")
def live_run(tmp_path_factory):
    """The shared run on vcan0 and what the tools beside it recorded: returns the folder
    holding run/ (the run folder), the tools' outputs and the run's stdout."""
    if shutil.which("candump") is None or shutil.which("cansend") is None:
        pytest.fail("can-utils (candump, cansend) is not installed")
    folder = tmp_path_factory.mktemp("live")
    tools = [
        Tool("candump", ["stdbuf", "-oL", "candump", "-L", CHANNEL], folder),
        Tool("dump", rbs("dump", "--bus", "socketcan"), folder),
        Tool("logger", [sys.executable, "-m", "can.logger", "-i", "socketcan", "-c", CHANNEL,
                        "-f", str(folder / "logger.blf")], folder),
    ]  # fmt: skip
    run = None
    say("live run: candump, rbs dump and can.logger starting")
    try:
        wait_for("can.logger on the bus", lambda: tools[2].says("Started on"), STARTUP, tools=tools)
        probe = can.Message(arbitration_id=PROBE, data=b"\x01", is_extended_id=False)

        def heard() -> bool:
            cansend(probe)
            return f"{PROBE:03X}#01" in tools[0].out.read_text() and tools[1].says(f"{PROBE:03X}")

        wait_for("candump and rbs dump on the bus", heard, STARTUP, every=2.0, tools=tools)
        say(f"live run: rbs monitor and {DURATION:g} s of {SCENARIO} asked at {PACE:g}x")
        monitor = Tool("monitor", rbs("monitor", "--bus", "socketcan", "--scenario", SCENARIO),
                       folder)  # fmt: skip
        tools.append(monitor)
        listening = lambda: monitor.says("waiting for a run")  # noqa: E731
        wait_for("rbs monitor on the bus", listening, STARTUP, tools=tools)
        early = [f for f in candump_frames(tools[0].out) if f[1] in DBC_IDS]
        assert not early, "a run was on vcan0 before this one started"
        # started only now: the run waits for its own nodes, never for the tools beside it
        run = Tool("run", run_args(folder / "run", "--bus", "socketcan", "--realtime",
                                   f"{PACE:g}", "--wait", str(STARTUP)), folder)  # fmt: skip

        def ticking(n: int):
            return lambda: sum(i == CLOCK.frame_id for _, i, _ in candump_frames(tools[0].out)) >= n

        wait_for("the run's first 50 ticks", ticking(50), 2 * STARTUP, tools=[run, *tools])
        cansend(FOREIGN)  # mid-run, well before the faults' onset
        say("live run: 50 ticks done, a foreign frame sent")
        assert run.proc.wait(timeout=2 * STARTUP + DURATION / PACE) == 0, run.output()
        say("live run: done")
        time.sleep(2.0)  # the tools read what is left in their sockets
    finally:
        codes = {tool.name: tool.stop() for tool in tools}
        if run is not None and run.proc.poll() is None:
            run.stop()
    for tool in tools:
        if tool.name != "candump":  # candump ends by SIGINT with status 0 or 130
            assert codes[tool.name] in (0, 130), tool.output()
    return folder


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The same scenario and seed in one process on the ideal bus, here; its stdout."""
    out = tmp_path_factory.mktemp("reference")
    say("reference: the same run in one process")
    done = subprocess.run(
        run_args(out, "--bitrate", "none", traces="blf,asc,log"),
        capture_output=True,
        text=True,
        timeout=STARTUP,
    )
    assert done.returncode == 0, done.stderr
    (out / "stdout.txt").write_text(done.stdout)
    return out


def test_a_socketcan_run_gives_the_signals_and_frames_of_the_in_process_run(live_run, reference):
    run = live_run / "run"
    manifest = json.loads((run / "manifest.json").read_text())
    assert manifest["complete"] is True and manifest["backend"] == "socketcan"
    pace = manifest["summary"]["pace"]
    assert pace["asked"] == PACE and pace["achieved"] > 0
    if pace["achieved"] < 0.5 * PACE:  # as in the guest: the scheduler said so as it went
        assert "behind the pace" in (live_run / "run.err").read_text()
    assert [f["fault"] for f in manifest["faults"]] == ["F9", "F12"]
    signals = pq.read_table(run / "signals.parquet")
    assert signals.equals(pq.read_table(reference / "signals.parquet"))

    def on_dbc(frames):
        return [f for f in frames if f[1] in DBC_IDS]

    ours = on_dbc(blf_frames(run / "trace.blf"))
    assert ours == on_dbc(blf_frames(reference / "trace.blf"))  # stamps, IDs, data, order
    assert len(ours) > 1000


def test_candump_records_every_dbc_id_at_its_cycle_time(live_run):
    frames = [f for f in candump_frames(live_run / "candump.out") if f[1] in DBC_IDS]
    assert dbc_only(frames) == dbc_only(blf_frames(live_run / "run" / "trace.blf"))
    # a tick's frames all come before the next tick's (lockstep): count ticks by the clock
    ticks: dict[int, list[int]] = {}
    tick = -1
    for _, ident, _ in frames:
        tick += ident == CLOCK.frame_id
        ticks.setdefault(ident, []).append(tick)
    assert set(ticks) == set(PERIODIC)  # every periodic message of the DBC
    onset_tick = round(ONSET * 1000 / TICK_MS)
    for ident, message in PERIODIC.items():  # F12's flood from its onset, give or take a tick
        seen = [t for t in ticks[ident] if message.name != F12_MESSAGE or t < onset_tick - 1]
        gaps = Counter(b - a for a, b in zip(seen, seen[1:], strict=False))
        cycle = message.cycle_time // TICK_MS
        if message.name.startswith(F9_MESSAGE):  # F9 drops some of its two frames
            assert gaps.most_common(1)[0][0] == cycle, (message.name, gaps)
            continue
        # a frame counted a tick early moves two gaps by one each, never the whole span
        assert set(gaps) <= {cycle - 1, cycle, cycle + 1}, (message.name, gaps)
        assert abs(seen[-1] - seen[0] - cycle * (len(seen) - 1)) <= 1, (message.name, gaps)
    flood = [t for t in ticks[DBC.get_message_by_name(F12_MESSAGE).frame_id] if t >= onset_tick]
    assert len(flood) > 10 * (tick - onset_tick) * TICK_MS / 100  # over 10x its 100 ms cycle


def test_a_foreign_frame_shows_in_candump_and_the_tools_and_changes_no_signal(live_run, reference):
    foreign = (FOREIGN.arbitration_id, bytes(FOREIGN.data))
    dumped = [(i, d) for _, i, d in candump_frames(live_run / "candump.out")]
    assert dumped.count(foreign) == 1
    logged = [(i, d) for _, i, d in blf_frames(live_run / "logger.blf")]
    assert logged.count(foreign) == 1
    assert "123   [4]  DE AD BE EF" in (live_run / "dump.out").read_text()
    signals = pq.read_table(live_run / "run" / "signals.parquet")
    assert signals.equals(pq.read_table(reference / "signals.parquet"))


def test_a_foreign_frame_is_in_the_runs_trace_on_the_runs_clock(live_run):
    """The scheduler hears the whole bus: the frame is in the run's trace once, stamped
    with the run time of the tick it came in (never a node's input: their kernel filters
    pass their DBC IDs only)."""
    foreign = (FOREIGN.arbitration_id, bytes(FOREIGN.data))
    traced = blf_frames(live_run / "run" / "trace.blf")
    stamps = [t for t, i, d in traced if (i, d) == foreign]
    assert len(stamps) == 1
    assert 0.45 <= stamps[0] <= DURATION  # sent once candump has seen 50 ticks


def test_rbs_dump_and_can_logger_see_the_whole_run(live_run):
    trace = dbc_only(blf_frames(live_run / "run" / "trace.blf"))
    assert dbc_only(blf_frames(live_run / "logger.blf")) == trace  # every frame, once
    pattern = re.compile(r"\(\d+\.\d+\) vcan0\s+([0-9A-F]+)\s+\[(\d)\]\s+((?:[0-9A-F]{2} )*)")
    decoded = Counter()
    for line in (live_run / "dump.out").read_text().splitlines():
        m = pattern.match(line + " ")
        if m and int(m[1], 16) in DBC_IDS:
            decoded[(int(m[1], 16), bytes.fromhex(m[3]))] += 1
            assert f" {DBC_IDS[int(m[1], 16)]} " in line, line  # decoded by the DBC
    assert decoded == trace


def test_rbs_monitor_raises_f12s_rate_alarm_after_its_onset_and_nothing_before(live_run):
    lines = (live_run / "monitor.out").read_text().splitlines()
    alarms = [line.split() for line in lines if re.match(r"\s*\d+\.\d+ s ", line)]
    assert alarms, (live_run / "monitor.out").read_text()
    assert all(float(a[0]) >= ONSET for a in alarms), "\n".join(lines)
    rate = [a for a in alarms if a[2:4] == ["rate_high", F12_MESSAGE]]
    assert rate, "\n".join(lines)
    assert any(a[2:4] == ["counter", F9_MESSAGE] for a in alarms), "\n".join(lines)


def test_canplayer_replays_a_runs_candump_log_onto_vcan0_frame_for_frame(reference, tmp_path):
    """`rbs run --trace log` writes candump's log; ``canplayer -I trace.log vcan0=vcan0``
    plays it onto the bus, where candump hears every frame of the run's trace, in order,
    with its gaps."""
    if shutil.which("canplayer") is None:
        pytest.fail("can-utils (canplayer) is not installed")
    log = reference / "trace.log"
    candump = Tool("candump", ["stdbuf", "-oL", "candump", "-L", CHANNEL], tmp_path)
    try:
        probe = can.Message(arbitration_id=PROBE, data=b"\x02", is_extended_id=False)

        def heard() -> bool:
            cansend(probe)
            return f"{PROBE:03X}#02" in candump.out.read_text()

        wait_for("candump on the bus", heard, STARTUP, every=2.0, tools=[candump])
        say(f"canplayer: replaying {DURATION:g} s of the reference run's trace.log")
        subprocess.run(["canplayer", "-I", str(log), f"{CHANNEL}={CHANNEL}"], check=True,
                       timeout=STARTUP)  # fmt: skip
        time.sleep(1.0)  # candump writes what is left in its socket
    finally:
        candump.stop()
    played = [f for f in candump_frames(candump.out) if f[1] != PROBE]
    written = candump_frames(log)
    assert [f[1:] for f in played] == [f[1:] for f in written]  # IDs, data, order
    assert len(written) > 1000
    span = played[-1][0] - played[0][0]  # canplayer keeps the log's gaps, give or take
    assert span >= 0.5 * (written[-1][0] - written[0][0])


#: The external BCU's run: as fast as the guest keeps with margin (its CPU is emulated), real
#: time on a host with vcan0 of its own.
EXTERNAL_PACE = 0.1 if os.environ.get("RBS_GUEST") else 1.0
PLAIN_BCU = ROOT / "tests" / "external" / "pythoncan_bcu.py"


@pytest.fixture(scope="module")
def external_run(tmp_path_factory):
    """The shared run's scenario and faults with the BCU left out (``--external bcu``): a
    plain python-can BCU on vcan0 takes its place, both at `EXTERNAL_PACE`."""
    folder = tmp_path_factory.mktemp("external")
    say(f"external BCU: {DURATION:g} s of {SCENARIO} at {EXTERNAL_PACE:g}x, python-can's BCU")
    bcu = Tool("bcu", [sys.executable, str(PLAIN_BCU), "--interface", "socketcan", "--channel",
                       CHANNEL, "--dbc", str(ROOT / "dbc" / "rbs.dbc"), "--speed",
                       f"{EXTERNAL_PACE:g}"], folder)  # fmt: skip
    try:
        args = ("--bus", "socketcan", "--external", "bcu", "--realtime", f"{EXTERNAL_PACE:g}")
        done = subprocess.run(
            run_args(folder / "run", *args, "--monitor"),
            capture_output=True,
            text=True,
            timeout=STARTUP + DURATION / EXTERNAL_PACE,
        )
        assert done.returncode == 0, done.stderr
        (folder / "stdout.txt").write_text(done.stdout)
        (folder / "stderr.txt").write_text(done.stderr)
        assert bcu.proc.wait(timeout=60) == 0, bcu.output()  # it ends once the bus is quiet
    finally:
        if bcu.proc.poll() is None:
            bcu.stop()
    say("external BCU: done")
    return folder


def test_a_plain_python_can_bcu_on_vcan0_takes_the_bcus_place_by_the_wall_clock(
    external_run, reference, record_property
):
    manifest = json.loads((external_run / "run" / "manifest.json").read_text())
    assert manifest["complete"] is True and manifest["external"] == ["bcu"]
    paced = manifest["paced_by_the_wall_clock"]
    assert paced["realtime"] == EXTERNAL_PACE and paced["reproducible"] is False
    gateway = manifest["summary"]["gateway"]
    heard = gateway["external_frames"]["bcu"]  # BattParam_ECU every 100 ms of its own clock
    assert abs(heard - 10 * DURATION) <= 3, gateway
    pace = manifest["summary"]["pace"]
    record_property("external BCU", f"{heard} frames of it heard, pace {pace}")
    # the signals: within 0.1 % of the state of charge, the rest as in the in-process run
    ours = pq.read_table(external_run / "run" / "signals.parquet")
    like_in_process(ours, pq.read_table(reference / "signals.parquet"))
    # the monitor, on the run's ticks: nothing before the faults' onset, their alarms after
    stdout = (external_run / "stdout.txt").read_text()
    alarms = [line.split() for line in stdout.splitlines() if line.strip().startswith("first")]
    assert alarms, stdout
    assert all(float(a[1]) >= ONSET for a in alarms), stdout
    assert any(a[4] == F12_MESSAGE for a in alarms), stdout  # F12 acts on the BCU's frames
