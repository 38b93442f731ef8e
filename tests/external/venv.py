"""The Python a user's own SIL Kit participant runs on in the tests: CPython 3.12 or newer
(PyPI's silkit-py has wheels for those only) with silkit-py and the cantools of the
testbed's environment, in a virtual environment of the cache made once."""

from __future__ import annotations

import glob
import shutil
import subprocess
from importlib.metadata import version
from pathlib import Path

from cosim.paths import cache_dir

SILKIT_PY = "silkit-py==1.0.5"  # SIL Kit 5.0.3, as `rbs silkit install`
MINOR = (12, 13, 14)


def interpreters() -> list[str]:
    """CPython 3.12+ on PATH, then pyenv's."""
    found = [shutil.which(f"python3.{m}") for m in MINOR]
    for m in MINOR:
        found += sorted(glob.glob(str(Path.home() / f".pyenv/versions/3.{m}.*/bin/python3")))
    return [p for p in found if p]


def silkit_python() -> tuple[str | None, str]:
    """The venv's python, made if missing; or None and why not."""
    home = cache_dir() / "silkit-py"
    python = home / "bin" / "python"
    done = home / "rbs-ready"  # written last: a half-made venv is made again
    wanted = f"{SILKIT_PY} cantools=={version('cantools')}"
    if done.is_file() and done.read_text() == wanted:
        return str(python), ""
    for base in interpreters():
        shutil.rmtree(home, ignore_errors=True)
        made = subprocess.run([base, "-m", "venv", str(home)], capture_output=True, text=True)
        if made.returncode:
            continue
        pip = [str(python), "-m", "pip", "install", "-q", *wanted.split()]
        got = subprocess.run(pip, capture_output=True, text=True, timeout=600)
        if got.returncode == 0:
            done.write_text(wanted)
            return str(python), ""
        why = got.stderr.strip().splitlines()[-1:] or ["pip failed"]
        return None, f"silkit-py does not install on {base}: {why[0]}"
    return None, "no CPython 3.12 or newer here, which silkit-py needs"
