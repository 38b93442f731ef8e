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


def test_help_lists_the_commands():
    out = rbs("--help")
    assert out.returncode == 0
    assert "fmu" in out.stdout and "plant" in out.stdout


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
