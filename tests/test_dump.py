"""Inspection: `rbs dump` on a live multi-process bus, `rbs run --dump` in process."""

import subprocess

import pytest
from support import beside_live_run, rbs_cmd

pytestmark = pytest.mark.slow  # each runs the testbed


def test_rbs_dump_prints_decoded_live_frames(tmp_path):
    dump = beside_live_run(
        ["profile1", "--duration", "30"], ["dump", "--count", "200", "--timeout", "60"], tmp_path
    )
    lines = dump.stdout.splitlines()
    assert dump.returncode == 0 and len(lines) == 200
    assert any("Wheel_Sensors Wheel_Output_Speed=" in line and "m/s" in line for line in lines)
    assert all(line.startswith("(") and "[8]" in line for line in lines)


def test_rbs_run_dump_in_process(tmp_path):
    out = subprocess.run(
        rbs_cmd("run", "profile1", "--duration", "0.02", "--dump", "--out", str(tmp_path)),
        capture_output=True,
        text=True,
    )
    assert out.returncode == 0
    frames = [line for line in out.stdout.splitlines() if line.startswith("(")]
    assert len(frames) >= 2 * 19  # two ticks of the bus
    # the timed bus stamps a frame when its EOF passed: Wheel_Sensors of ticks 0, 1, 2, each
    # within its tick
    stamps = [float(line[1:].split(")")[0]) for line in frames if " rbs  048   [8]" in line]
    assert len(stamps) == 3
    assert all(0.01 * k < t < 0.01 * (k + 1) for k, t in enumerate(stamps))
