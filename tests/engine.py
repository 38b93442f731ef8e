"""A Docker engine for the tests marked ``docker``, and the image's base where the pinned one
cannot be pulled.

- The engine: the one running (``docker info`` answers), else ``dockerd`` started here if it
  is installed and this is root (stopped again by whoever started it), else none, and the
  tests skip saying why.
- The base: ``docker/Dockerfile``'s pinned ``python:3.11.13-slim-bookworm`` if it is there or
  can be pulled; else a stand-in made here of Debian's own packages, as close to it as
  Debian gets: ``debootstrap --variant=minbase`` of bookworm with python3, python3-venv,
  python3-pip, ca-certificates and libpython3-dev (the headers the official image has, for
  the build stage's compiled helpers), from the mirror this machine's apt uses, with this
  machine's CA bundle (pip in the build verifies the index with it), imported with
  ``docker import``.
- The compose tool: ``docker compose`` (v2) where it exists, else ``docker-compose`` (v1).

From the shell, ``python tests/engine.py start`` starts the engine and leaves it running
(.ci/run does), ``python tests/engine.py base`` prints the base image to build on.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
import zlib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = "python3,python3-venv,python3-pip,ca-certificates,libpython3-dev"
#: the stand-in's tag, named by its packages: a stand-in made with other packages is not it
STAND_IN = f"rbs-testbed-base:bookworm-{zlib.crc32(PACKAGES.encode()):08x}"
CA_BUNDLE = Path("/etc/ssl/certs/ca-certificates.crt")
PULL_TIMEOUT = 120.0


class NoEngine(Exception):
    """No Docker engine can be had here (one line saying why)."""


def pinned_base() -> str:
    """The base image docker/Dockerfile pins (its ``ARG PYTHON=``)."""
    text = (ROOT / "docker" / "Dockerfile").read_text()
    found = re.search(r"^ARG PYTHON=(\S+)", text, re.M)
    if found is None:
        raise ValueError("docker/Dockerfile pins no base (ARG PYTHON=...)")
    return found.group(1)


def docker(*args: str, timeout: float = 600, check: bool = True, **kw):
    """``docker ARGS``, its output captured as text."""
    return subprocess.run(
        ["docker", *args], capture_output=True, text=True, timeout=timeout, check=check, **kw
    )


def answers() -> bool:
    """Whether a Docker engine answers here."""
    if shutil.which("docker") is None:
        return False
    try:
        return docker("info", timeout=30, check=False).returncode == 0
    except subprocess.TimeoutExpired:
        return False


def start(log: Path | None = None, wait: float = 120.0) -> subprocess.Popen | None:
    """The engine, started if none answers: returns the dockerd process started (None if one
    was running). Raises NoEngine where there is none and none can be started."""
    if answers():
        return None
    dockerd = shutil.which("dockerd") or shutil.which("dockerd", path="/usr/sbin:/usr/bin")
    if shutil.which("docker") is None or dockerd is None:
        raise NoEngine("no Docker engine here (install docker.io, or Docker, and start it)")
    if os.geteuid() != 0:
        raise NoEngine("the Docker engine is not running, and only root can start dockerd")
    log = log or Path(tempfile.gettempdir()) / "rbs-dockerd.log"
    with open(log, "ab") as out:
        proc = subprocess.Popen(
            [dockerd], stdout=out, stderr=out, stdin=subprocess.DEVNULL, start_new_session=True
        )
    deadline = time.monotonic() + wait
    while not answers():
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            tail = log.read_text(errors="replace").strip().splitlines()[-1:] or ["no output"]
            raise NoEngine(f"dockerd did not come up: {tail[0]}")
        time.sleep(0.5)
    return proc


def stop(proc: subprocess.Popen | None) -> None:
    """Stops a dockerd that `start` started."""
    if proc is not None and proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            proc.kill()


def has_image(name: str) -> bool:
    return docker("image", "inspect", name, check=False).returncode == 0


def base_image(log=sys.stderr) -> tuple[str, str]:
    """The image to build on and where it came from: ("python:...", "pinned") where the
    pinned base is here or pulls, else (STAND_IN, "stand-in")."""
    pinned = pinned_base()
    if has_image(pinned):
        return pinned, "pinned"
    try:
        if docker("pull", "-q", pinned, timeout=PULL_TIMEOUT, check=False).returncode == 0:
            return pinned, "pinned"
    except subprocess.TimeoutExpired:
        pass
    if not has_image(STAND_IN):
        print(f"engine: {pinned} cannot be pulled; making {STAND_IN}", file=log, flush=True)
        make_stand_in(STAND_IN)
    return STAND_IN, "stand-in"


def apt_mirror() -> str:
    """The Debian mirror this machine's apt uses (its first source of the main archive)."""
    sources = [Path("/etc/apt/sources.list"), *sorted(Path("/etc/apt/sources.list.d").glob("*"))]
    for path in sources:
        if not path.is_file():
            continue
        text = path.read_text()
        for line in text.splitlines():  # one-line style: deb URI SUITE COMPONENTS
            parts = re.sub(r"\[[^]]*\]", " ", line.split("#", 1)[0]).split()
            if len(parts) >= 3 and parts[0] == "deb" and _main_archive(parts[1], parts[2:3]):
                return parts[1]
        for stanza in re.split(r"\n\s*\n", text):  # deb822 style
            fields = dict(re.findall(r"^(\w[\w-]*):\s*(.*)$", stanza, re.M))
            for uri in fields.get("URIs", "").split():
                if _main_archive(uri, fields.get("Suites", "").split()):
                    return uri
    raise NoEngine("no Debian mirror in this machine's apt sources, for debootstrap")


def _main_archive(uri: str, words: list[str]) -> bool:
    return uri.rstrip("/").endswith("/debian") and any(w.startswith("bookworm") for w in words)


def make_stand_in(name: str) -> None:
    """A stand-in for the pinned slim Python base: Debian bookworm's minbase with python3,
    venv and pip, and this machine's CA bundle, imported as image ``name``."""
    debootstrap = shutil.which("debootstrap") or shutil.which("debootstrap", path="/usr/sbin")
    if debootstrap is None:
        raise NoEngine("the pinned base cannot be pulled, and debootstrap is not installed")
    with tempfile.TemporaryDirectory(prefix="rbs-base-") as tmp:
        rootfs = Path(tmp) / "rootfs"
        argv = [debootstrap, "--variant=minbase", f"--include={PACKAGES}", "bookworm"]
        done = subprocess.run(
            [*argv, str(rootfs), apt_mirror()], capture_output=True, text=True, check=False
        )
        if done.returncode:
            last = (done.stderr.strip() or done.stdout.strip()).splitlines()[-1:] or ["failed"]
            raise NoEngine(f"debootstrap failed: {last[0]}")
        if CA_BUNDLE.exists():
            target = rootfs / CA_BUNDLE.relative_to("/")
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy(CA_BUNDLE, target)
        shutil.rmtree(rootfs / "var" / "cache" / "apt" / "archives", ignore_errors=True)
        tar = subprocess.Popen(["tar", "-C", str(rootfs), "-c", "."], stdout=subprocess.PIPE)
        imported = subprocess.run(
            ["docker", "import", "--change", 'CMD ["python3"]', "-", name],
            stdin=tar.stdout,
            capture_output=True,
            text=True,
            check=False,
        )
        tar.wait()
        if imported.returncode:
            raise NoEngine(f"docker import failed: {imported.stderr.strip()}")


def compose_tool() -> list[str] | None:
    """``docker compose`` (v2) where it exists, else ``docker-compose`` (v1), else None."""
    if shutil.which("docker"):
        version = subprocess.run(["docker", "compose", "version"], capture_output=True)
        if version.returncode == 0:
            return ["docker", "compose"]
    if shutil.which("docker-compose"):
        return ["docker-compose"]
    return None


def main(argv: list[str]) -> int:
    what = argv[1] if len(argv) > 1 else ""
    try:
        if what == "start":
            proc = start(Path(argv[2]) if len(argv) > 2 else None)
            print("engine: started dockerd" if proc else "engine: running already")
        elif what == "base":
            print(base_image()[0])
        else:
            print("usage: python tests/engine.py start [LOG] | base", file=sys.stderr)
            return 2
    except NoEngine as exc:
        print(f"engine: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
