"""The bus monitor on a recorded trace gives back the run's own alarms, from every format
python-can converts the trace to; a bad trace is one line."""

import json
import subprocess
import sys

import can
import pytest
from support import rbs_cmd

pytestmark = pytest.mark.slow
FAULTS = ["", "F9:onset=5", "F10:onset=5", "F12:onset=5,rate=3000", "F15:onset=5"]


def rbs(*args, timeout=300):
    return subprocess.run(rbs_cmd(*map(str, args)), capture_output=True, text=True, timeout=timeout)


def alarms(folder):
    return json.loads((folder / "alarms.json").read_text())


@pytest.mark.parametrize("fault", FAULTS, ids=[f or "nominal" for f in FAULTS])
def test_the_monitor_on_a_runs_trace_gives_the_runs_alarms_in_every_format(tmp_path, fault):
    run = tmp_path / "run"
    faults = ["--fault", fault] if fault else []
    made = rbs(
        "run", "profile2", "--duration", 20, "--trace", "blf", "--monitor", *faults, "--out", run
    )
    assert made.returncode == 0, made.stderr
    for suffix in (".blf", ".asc", ".log"):
        trace = run / f"trace{suffix}"
        if suffix != ".blf":  # converted by python-can's own tool
            conv = subprocess.run(
                [sys.executable, "-m", "can.logconvert", str(run / "trace.blf"), str(trace)],
                capture_output=True,
                text=True,
            )
            assert conv.returncode == 0, conv.stderr
        out = tmp_path / f"monitor{suffix}"
        got = rbs("monitor", trace, "--out", out)
        assert got.returncode == 0, got.stderr
        assert alarms(out) == alarms(run), (suffix, got.stdout)
        lines = [line for line in got.stdout.splitlines() if " s " in line]
        assert len(lines) == len(alarms(run)) + len(
            json.loads((run / "residual_alarms.json").read_text())
        )
        if suffix != ".blf":
            trace.unlink()


def test_the_monitor_on_a_multi_process_runs_trace(tmp_path):
    run = tmp_path / "run"
    made = rbs(
        "run",
        "profile2",
        "--duration",
        12,
        "--bus",
        "udp_multicast",
        "--trace",
        "log",
        "--monitor",
        "--fault",
        "F9:onset=4",
        "--out",
        run,
    )
    assert made.returncode == 0, made.stderr
    got = rbs("monitor", run / "trace.log", "--out", tmp_path / "m")
    assert got.returncode == 0, got.stderr
    assert alarms(tmp_path / "m") == alarms(run) and alarms(run)


def test_bad_traces_are_one_line(tmp_path):
    good = tmp_path / "good.blf"
    with can.BLFWriter(good) as w:
        for i in range(2000):
            w.on_message_received(can.Message(timestamp=i * 0.01, arbitration_id=0x123, data=b"x"))
    cut = tmp_path / "cut.blf"
    cut.write_bytes(good.read_bytes()[:700])
    text = tmp_path / "text.blf"
    text.write_text("not a trace\n" * 100)
    cases = [
        (good, "none of its first 201 frames is a message of rbs.dbc"),
        (cut, "cut.blf"),
        (text, "text.blf: not a"),
        (tmp_path / "nosuch.asc", "no such trace file"),
        (tmp_path / "x.pdf", "not a trace format python-can reads"),
    ]
    for path, message in cases:
        out = rbs("monitor", path, "--scenario", "profile1", "--out", tmp_path / path.stem)
        assert out.returncode == 2 and out.stderr.count("\n") == 1, (path, out.stderr)
        assert message in out.stderr, (path, out.stderr)


def test_rbs_plot_draws_a_run_and_a_trace_beside_them(tmp_path):
    run = tmp_path / "run"
    made = rbs(
        "run",
        "profile2",
        "--duration",
        30,
        "--fault",
        "F9:onset=10",
        "--monitor",
        "--trace",
        "log",
        "--out",
        run,
    )
    assert made.returncode == 0, made.stderr
    for source, png in (
        (run, tmp_path / "run.png"),
        (run / "trace.log", tmp_path / "run-trace.png"),
    ):
        out = rbs("plot", source, "--signals", "Battery_Current")
        assert out.returncode == 0, out.stderr
        assert out.stdout.strip() == str(png)
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000
    bad = rbs("plot", run, "--signals", "No_Such")
    assert bad.returncode == 2 and "no signal 'No_Such'" in bad.stderr
