"""The `rbs` command line, run as a user runs it."""

import csv
import subprocess
from pathlib import Path

import pytest
from support import rbs_cmd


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
