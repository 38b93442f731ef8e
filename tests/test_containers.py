"""The containers for real: docker/Dockerfile built and docker/compose.yaml run by a Docker
engine, as the README tells a user to (marker ``docker``; tests/engine.py gives the engine,
and the base image where the pinned one cannot be pulled). The run's results are read from
its files: the run folder, the logger's BLF, the monitor's log."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import can
import engine as docker_engine
import pyarrow.parquet as pq
import pytest
import yaml

pytestmark = pytest.mark.docker

ROOT = Path(__file__).resolve().parent.parent
COMPOSE = ROOT / "docker" / "compose.yaml"
VCAN = ROOT / "docker" / "compose.vcan.yaml"
SILKIT = ROOT / "docker" / "compose.silkit.yaml"
IMAGE = yaml.safe_load(COMPOSE.read_text())["services"]["scheduler"]["image"]
ONSET = 10.0
SETTINGS = {"RBS_DURATION": "30", "RBS_FAULTS": f"F9:onset={ONSET:g}"}  # real time: the default
#: What the README says of the scheduler: a node whose container died is named after 10 s of
#: silence; the engine takes a moment more to tell its container has exited.
SILENCE = 10.0
ENGINE_SLACK = 5.0
#: Files of the build context an image may hold: the installed packages' and what the
#: final stage copies (docker/Dockerfile).
NEEDED = ("cosim/", "plant/", "ecus/", "faults/", "diagnosis/", "scenarios/", "studies/", "dbc/")
NEEDED_FILES = ("docker/setup-vcan.sh",)


@pytest.fixture(scope="session")
def engine():
    try:
        started = docker_engine.start()
    except docker_engine.NoEngine as exc:
        pytest.skip(str(exc))
    yield
    docker_engine.stop(started)


@pytest.fixture(scope="session")
def image(engine):
    """docker/Dockerfile built from the repository root, on the pinned base if it can be had,
    else on the stand-in; returns how it went."""
    began = time.monotonic()
    base, origin = docker_engine.base_image()
    based = time.monotonic()
    done = subprocess.run(
        ["docker", "build", "-f", "docker/Dockerfile", "--build-arg", f"PYTHON={base}"]
        + ["-t", IMAGE, "."],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=1800,
    )
    return {
        "base": base,
        "origin": origin,
        "ok": done.returncode == 0,
        "log": done.stdout[-3000:] + done.stderr[-3000:],
        "base_seconds": based - began,
        "build_seconds": time.monotonic() - based,
    }


@pytest.fixture(scope="session")
def built(image):
    if not image["ok"]:
        pytest.fail(f"the image did not build:\n{image['log']}")
    return IMAGE


def test_the_image_builds_on_the_pinned_base_or_else_the_stand_in(image, record_property):
    record_property("base", f"{image['base']} ({image['origin']})")
    record_property(
        "seconds", f"base {image['base_seconds']:.0f}, build {image['build_seconds']:.0f}"
    )
    assert image["ok"], image["log"]
    if image["origin"] == "stand-in":
        assert (
            docker_engine.docker(
                "pull",
                "-q",
                docker_engine.pinned_base(),
                check=False,
                timeout=docker_engine.PULL_TIMEOUT,
            ).returncode
            != 0
        )


def in_image(*argv: str, user: str | None = None) -> subprocess.CompletedProcess:
    who = ["--user", user] if user else []
    return docker_engine.docker("run", "--rm", *who, "--entrypoint", argv[0], IMAGE, *argv[1:])


def test_the_image_runs_as_uid_1000_without_a_compiler(built):
    assert in_image("id", "-u").stdout.strip() == "1000"
    compilers = "gcc cc c99 clang tcc x86_64-linux-gnu-gcc-12 cpp"
    found = in_image("sh", "-c", f"for c in {compilers}; do command -v $c; done; true")
    assert found.stdout.strip() == ""
    assert in_image("rbs", "--help").returncode == 0


def context_files() -> dict[str, str]:
    """SHA-256 of every non-empty file docker build sends (the repository's tracked files,
    less .dockerignore's), by path."""
    listed = subprocess.run(
        ["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True
    ).stdout.decode()
    ignored = [
        line.strip().removeprefix("**/")
        for line in (ROOT / ".dockerignore").read_text().splitlines()
        if line.strip() and not line.startswith("#")
    ]
    found = {}
    for name in filter(None, listed.split("\0")):
        path = ROOT / name
        if any(part in ignored for part in Path(name).parts) or not path.is_file():
            continue
        if path.stat().st_size:
            found[name] = hashlib.sha256(path.read_bytes()).hexdigest()
    return found


def test_the_image_holds_no_file_of_the_build_context_it_does_not_need(built):
    listing = in_image(
        "sh", "-c", "find / -xdev -type f -size +0 -exec sha256sum {} + 2>/dev/null; true",
        user="0",
    ).stdout  # fmt: skip
    in_it = {line.split()[0] for line in listing.splitlines() if line.strip()}
    unneeded = [
        name
        for name, digest in context_files().items()
        if digest in in_it and not name.startswith(NEEDED) and name not in NEEDED_FILES
    ]
    assert not unneeded
    assert any(n.startswith("cosim/") for n, d in context_files().items() if d in in_it)


class Compose:
    """docker/compose.yaml run under its own project name, in a folder of its own: a copy of
    the file in ``folder/docker``, so that its ``../runs`` is ``folder/runs``."""

    def __init__(self, folder: Path, settings: dict[str, str], files=(COMPOSE,)):
        tool = docker_engine.compose_tool()
        if tool is None:
            pytest.fail("neither docker compose nor docker-compose is installed")
        (folder / "docker").mkdir(parents=True)
        for file in files:
            shutil.copy(file, folder / "docker" / file.name)
        self.runs = folder / "runs"
        self.runs.mkdir()
        env = {k: v for k, v in os.environ.items() if not k.startswith("RBS_")}
        env.update(settings)
        if os.geteuid() == 0:  # the containers' user, as on a user's machine
            os.chown(self.runs, 1000, 1000)
        else:
            env.update(RBS_UID=str(os.getuid()), RBS_GID=str(os.getgid()))
        self.env = env
        self.project = f"rbs-test-{os.getpid()}-{folder.name}".lower().replace("_", "-")
        chosen = [a for f in files for a in ("-f", str(folder / "docker" / f.name))]
        self.base = [*tool, *chosen, "-p", self.project]

    def __call__(self, *args: str, timeout: float = 600, check: bool = True):
        return subprocess.run(
            [*self.base, *args],
            capture_output=True,
            text=True,
            env=self.env,
            timeout=timeout,
            check=check,
        )

    def container(self, service: str) -> str:
        return self("ps", "-q", service).stdout.strip()

    def logs(self, service: str) -> list[str]:
        text = self("logs", "--no-color", service).stdout
        return [line.split("|", 1)[1] for line in text.splitlines() if "|" in line]

    def down(self) -> None:
        self("down", "-t", "2", "-v", check=False)


@pytest.fixture(scope="module")
def compose_run(built, tmp_path_factory):
    """``docker compose -f docker/compose.yaml up`` with SETTINGS, all its containers to
    their end; returns the Compose and the seconds it took."""
    compose = Compose(tmp_path_factory.mktemp("compose"), SETTINGS)
    began = time.monotonic()
    try:
        up = compose("up", "--no-build", check=False)
        seconds = time.monotonic() - began
        assert up.returncode == 0, up.stdout[-3000:] + up.stderr[-3000:]
        codes = compose("ps", "-a").stdout
        yield compose, seconds, codes
    finally:
        compose.down()


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The same run in one process on the ideal bus, with its trace."""
    out = tmp_path_factory.mktemp("reference")
    argv = ["run", "profile1", "--duration", SETTINGS["RBS_DURATION"]]
    argv += ["--fault", SETTINGS["RBS_FAULTS"], "--bitrate", "none", "--trace", "--out", str(out)]
    env = {k: v for k, v in os.environ.items() if not k.startswith("RBS_") or k == "RBS_CACHE_DIR"}
    subprocess.run([sys.executable, "-m", "cosim.cli", *argv], check=True, env=env,
                   capture_output=True, timeout=600)  # fmt: skip
    return out


def test_compose_up_gives_the_run_of_one_process(compose_run, reference, record_property):
    compose, seconds, _ = compose_run
    record_property("compose up", f"{seconds:.0f} s")
    folder = compose.runs / "profile1"
    manifest = json.loads((folder / "manifest.json").read_text())
    assert manifest["complete"] is True and manifest["backend"] == "udp_multicast"
    assert [f["fault"] for f in manifest["faults"]] == ["F9"]
    assert pq.read_table(folder / "signals.parquet").equals(
        pq.read_table(reference / "signals.parquet")
    )
    assert (folder / "truth.parquet").exists()  # the plant's container shares the run folder


def test_the_monitor_containers_first_alarm_is_f9s_on_engineparam_ecu(compose_run):
    compose, _, _ = compose_run
    lines = compose.logs("monitor")
    alarms = [line.split() for line in lines if line.split()[1:2] == ["s"]]
    assert alarms, "\n".join(lines)
    first = alarms[0]
    assert float(first[0]) > ONSET and first[3] == "EngineParam_ECU", "\n".join(lines[:20])


def test_the_logger_containers_blf_holds_every_frame_once(compose_run, reference):
    compose, _, _ = compose_run
    assert not list(compose.runs.glob("*.part"))

    def frames(path: Path) -> Counter:
        return Counter((m.arbitration_id, bytes(m.data)) for m in can.BLFReader(path))

    logged = frames(compose.runs / "bus.blf")
    assert logged == frames(reference / "trace.blf")
    assert sum(logged.values()) > 50_000


def test_docker_kill_of_a_node_is_named_by_the_scheduler_in_its_silence_time(
    built, tmp_path, record_property
):
    compose = Compose(tmp_path, {"RBS_DURATION": "600"})
    try:
        compose("up", "-d", "--no-build")
        compose("run", "--rm", "--no-deps", "logger", "rbs", "dump", "--count", "1", timeout=300)
        scheduler = compose.container("scheduler")
        docker_engine.docker("kill", compose.container("bcu"))
        killed = time.monotonic()
        code = docker_engine.docker("wait", scheduler, timeout=120).stdout.strip()
        took = time.monotonic() - killed
        log = docker_engine.docker("logs", scheduler).stderr.strip().splitlines()
    finally:
        compose.down()
    record_property("named after", f"{took:.1f} s")
    assert code == "2"
    assert "no answer from node 'bcu' for tick" in log[-1], log[-5:]
    assert took < SILENCE + ENGINE_SLACK
    manifest = json.loads((compose.runs / "profile1" / "manifest.json").read_text())
    assert manifest["complete"] is False and "bcu" in manifest["error"]


def capabilities(compose: Compose, service: str) -> int:
    """The effective capabilities of a container of ``service``, as a bit mask."""
    argv = [
        "run",
        "--rm",
        "--no-deps",
        "--entrypoint",
        "grep",
        service,
        "CapEff",
        "/proc/self/status",
    ]
    out = compose(*argv, timeout=300).stdout
    return int(out.split()[-1], 16)


def test_in_the_vcan_variant_only_the_vcan_service_may_configure_the_network(built, tmp_path):
    compose = Compose(tmp_path, {}, files=(COMPOSE, VCAN))
    try:
        net_admin = 1 << 12  # CAP_NET_ADMIN
        assert capabilities(compose, "vcan") == net_admin
        assert capabilities(compose, "scheduler") == 0
    finally:
        compose.down()


def host_has_vcan() -> bool:
    release = os.uname().release
    return Path("/sys/module/vcan").exists() or any(Path("/lib/modules", release).rglob("vcan.ko*"))


def test_the_vcan_service_says_in_one_line_why_it_cannot_make_vcan0_here(built, tmp_path):
    if host_has_vcan():
        pytest.skip("this host's kernel has vcan: the service would make vcan0 on it")
    compose = Compose(tmp_path, {}, files=(COMPOSE, VCAN))
    try:
        done = compose("run", "--rm", "--no-deps", "vcan", check=False, timeout=300)
    finally:
        compose.down()
    assert done.returncode == 1
    assert "setup-vcan: cannot create vcan0: load the module on the host first" in done.stderr


@pytest.fixture(scope="module")
def silkit_run(built, tmp_path_factory):
    """``docker compose -f docker/compose.yaml -f docker/compose.silkit.yaml up``: a registry
    container and one participant a container, with SETTINGS; every container to its end
    (the registry's once the run's participants have left)."""
    compose = Compose(tmp_path_factory.mktemp("silkit"), SETTINGS, files=(COMPOSE, SILKIT))
    try:
        up = compose("up", "--no-build", check=False)
        assert up.returncode == 0, up.stdout[-3000:] + up.stderr[-3000:]
        yield compose
    finally:
        compose.down()


def test_the_silkit_variant_gives_the_run_of_one_process(silkit_run, reference):
    folder = silkit_run.runs / "profile1"
    manifest = json.loads((folder / "manifest.json").read_text())
    assert manifest["complete"] is True and manifest["backend"] == "silkit"
    assert pq.read_table(folder / "signals.parquet").equals(
        pq.read_table(reference / "signals.parquet")
    )
    assert (folder / "truth.parquet").exists()  # written by the plant's own container
    lines = silkit_run.logs("monitor")  # a listener on SIL Kit, on the run's clock
    alarms = [line.split() for line in lines if line.split()[1:2] == ["s"]]
    assert alarms and float(alarms[0][0]) > ONSET and alarms[0][3] == "EngineParam_ECU", lines
    logged = [
        (m.timestamp, m.arbitration_id, bytes(m.data))
        for m in can.BLFReader(silkit_run.runs / "bus.blf")
    ]
    assert logged == [
        (m.timestamp, m.arbitration_id, bytes(m.data))
        for m in can.BLFReader(reference / "trace.blf")
    ]
