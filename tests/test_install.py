"""A plain `pip install .`, as the container image does it, is a working install: the DBC,
the FMU's C sources and the scenarios come along, and `rbs run` runs from it."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow  # each runs the testbed

ROOT = Path(__file__).resolve().parent.parent
EXCLUDED = (".git", ".venv", ".cache", "runs", "build", "dist", "*.egg-info", "__pycache__")


def test_a_plain_pip_install_runs(tmp_path):
    source, site = tmp_path / "source", tmp_path / "site"
    # the sources alone, as the image's build context has them (no build/ of an earlier install)
    shutil.copytree(ROOT, source, ignore=shutil.ignore_patterns(*EXCLUDED))
    out = subprocess.run(
        [sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--target", site, source],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert out.returncode == 0, out.stderr
    env = {**os.environ, "PYTHONPATH": str(site)}  # before this checkout's editable install
    where = subprocess.run(
        [sys.executable, "-c", "import scenarios.scenario as s; print(s.VEHICLE_DBC)"],
        capture_output=True,
        text=True,
        env=env,
        cwd=tmp_path,
    )
    assert Path(where.stdout.strip()).is_relative_to(site) and Path(where.stdout.strip()).exists()
    run = subprocess.run(
        [sys.executable, "-m", "cosim.cli", "run", "--duration", "1", "--out", tmp_path / "run"],
        capture_output=True,
        text=True,
        env=env,
        cwd=tmp_path,
        timeout=300,
    )
    assert run.returncode == 0, run.stderr
    assert (tmp_path / "run" / "manifest.json").exists()
