"""The `rbs` command line, run as a user runs it."""

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from support import rbs_cmd

from cosim.memory import TRIM_THRESHOLD, on_glibc


def rbs(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(
        rbs_cmd(*args),
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=300,
    )


COMMANDS = {
    "cache": "--",
    "diagnose": "--methods",
    "dump": "--log",
    "faults": "",
    "fmu": "--rebuild",
    "matrix": "--noise-copies",
    "monitor": "--tolerance",
    "node": "--wait",
    "plant": "--step",
    "plot": "--signals",
    "reproduce": "--workers",
    "run": "--bitrate",
    "silkit": "--registry",
}


def test_help_lists_every_command_with_what_it_does():
    from importlib.metadata import entry_points

    registered = {ep.name for ep in entry_points(group="rbs.commands")}
    assert registered == set(COMMANDS)
    out = rbs("--help")
    assert out.returncode == 0
    listed = dict(
        line.split(None, 1)
        for line in out.stdout.splitlines()
        if line.startswith("    ") and not line.startswith("     ")
    )
    assert set(listed) >= registered
    assert all(len(listed[name].split()) >= 3 for name in registered)  # a line of help each


#: What no parser may load: ``rbs --help`` would wait for it (the science, the FMU's, the
#: bus's, the files', the progress bars' libraries, and the kernel).
HEAVY = (
    "numpy",
    "scipy",
    "sklearn",
    "fmpy",
    "cantools",
    "can",
    "pyarrow",
    "zarr",
    "matplotlib",
    "pywt",
    "joblib",
    "msgpack",
    "tqdm",
    "cosim.bus",
    "cosim.codec",
    "cosim.runtime",
    "cosim.lockstep",
    "scenarios.plan",
    "scenarios.nominal",
)
EVERY_HELP = """
import json, sys
from cosim.cli import build_parser

parser = build_parser([])  # every command's parser, as `rbs --help` builds them
parser.format_help()
for action in parser._subparsers._group_actions:
    for command in action.choices.values():
        command.format_help()
print(json.dumps(sorted(sys.modules)))
"""


def test_the_parsers_load_no_heavy_module():
    out = subprocess.run(
        [sys.executable, "-c", EVERY_HELP], capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 0, out.stderr
    loaded = set(json.loads(out.stdout))
    assert {"cosim.cli", "scenarios.cli", "studies.matrix_cli"} <= loaded  # it did build them
    assert sorted(m for m in loaded if m.split(".")[0] in HEAVY or m in HEAVY) == []


KEEP = """
import subprocess, sys
from cosim.memory import keep_freed_memory
print(keep_freed_memory())
child = "import os; print(*(os.environ.get(f'MALLOC_{v}_THRESHOLD_') for v in ('TRIM', 'MMAP')))"
print(subprocess.run([sys.executable, "-c", child], capture_output=True, text=True).stdout.strip())
"""


@pytest.mark.skipif(not on_glibc(), reason="glibc's allocator only")
def test_rbs_keeps_freed_memory_in_the_processes_it_starts_and_leaves_what_the_user_set():
    """What `rbs` does first (`cosim.memory`): glibc's trim threshold raised here (mallopt
    said yes) and in a process started after; the mmap threshold the user set is left."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("MALLOC_")}
    env["MALLOC_MMAP_THRESHOLD_"] = "131072"
    out = subprocess.run(
        [sys.executable, "-c", KEEP], env=env, capture_output=True, text=True, timeout=60
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.splitlines() == ["['MALLOC_TRIM_THRESHOLD_']", f"{TRIM_THRESHOLD} 131072"]


def test_the_command_line_has_the_kernels_figures():
    """The parsers name the bus's defaults and the run's nodes without loading the kernel:
    they are the kernel's own."""
    from cosim import bus, options, timedbus
    from scenarios import plan

    assert (options.DEFAULT_BITRATE, options.DEFAULT_TX_BUFFERS) == (
        timedbus.DEFAULT_BITRATE,
        timedbus.DEFAULT_TX_BUFFERS,
    )
    assert bus.BusSpec().tx_buffers == options.DEFAULT_TX_BUFFERS
    assert tuple(plan.BUILDERS) == plan.NODES


@pytest.mark.slow
@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_every_command_explains_its_options(command):
    out = rbs(command, "--help")
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith(f"usage: rbs {command}")
    assert COMMANDS[command] in out.stdout


def test_fmu_prints_the_path_on_its_last_line(fmu):
    out = rbs("fmu")
    assert out.returncode == 0, out.stderr
    last = out.stdout.strip().splitlines()[-1]
    assert Path(last) == fmu and Path(last).is_file()
    assert "fmpy validation: passed" in out.stdout


def test_fmu_without_a_compiler_is_one_line(tmp_path, monkeypatch):
    monkeypatch.setenv("RBS_CACHE_DIR", str(tmp_path))
    out = rbs("fmu", "--cc", "no-such-compiler")
    assert out.returncode == 2
    assert out.stderr.count("\n") == 1 and "no C compiler found" in out.stderr


def test_plant_runs_every_manoeuvre_and_writes_csv_and_png(tmp_path, fmu):
    out = rbs("plant", "--out", str(tmp_path))
    assert out.returncode == 0, out.stderr
    for name in ("acceleration", "coastdown", "regen", "heat"):
        assert name in out.stdout
        with open(tmp_path / f"{name}.csv") as f:
            rows = list(csv.reader(f))
        assert rows[0][0] == "time" and len(rows) > 100
    assert (tmp_path / "plant.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not list(tmp_path.glob("*.part"))


@pytest.mark.parametrize(
    "args, message",
    [
        (["plant", "--step", "0"], "--step must be positive"),
        (["plant", "nosuch"], "invalid choice: 'nosuch'"),
    ],
)
def test_plant_bad_arguments(args, message):
    out = rbs(*args)
    assert out.returncode == 2
    assert message in out.stderr
