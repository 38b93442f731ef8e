"""The containers: docker/compose.yaml validates, and its services, each command run as a
local process as its container would run it (the udp_multicast variant), make a whole run:
the monitor alarms on the fault and the logger's trace holds the whole bus. So the compose
file and the code cannot drift apart."""

import json
import os
import re
import shlex
import subprocess
import time
import tomllib
from collections import Counter
from pathlib import Path

import can
import pyarrow.parquet as pq
import pytest
import yaml
from engine import compose_tool
from support import rbs_cmd

from scenarios.nominal import rate_thresholds
from scenarios.plan import NODES
from scenarios.run import free_port, run
from scenarios.scenario import load_scenario

pytestmark = pytest.mark.slow  # each runs the testbed

ROOT = Path(__file__).resolve().parent.parent
COMPOSE = ROOT / "docker" / "compose.yaml"
VCAN = ROOT / "docker" / "compose.vcan.yaml"
SILKIT = ROOT / "docker" / "compose.silkit.yaml"
SERVICES = {"scheduler", *NODES, "monitor", "logger"}
ONSET = 10.0
#: The run's settings, as a user puts them in docker/.env (the rest keep the file's defaults).
SETTINGS = {"RBS_DURATION": "30", "RBS_FAULTS": f"F9:onset={ONSET:g}", "RBS_REALTIME": "2"}


@pytest.mark.skipif(compose_tool() is None, reason="no docker-compose or docker compose here")
@pytest.mark.parametrize(
    "files",
    [[COMPOSE], [COMPOSE, VCAN], [COMPOSE, SILKIT]],
    ids=["udp_multicast", "vcan", "silkit"],
)
def test_compose_files_validate(files):
    args = [a for f in files for a in ("-f", str(f))]
    out = subprocess.run(
        [*compose_tool(), *args, "config"], capture_output=True, text=True, cwd=ROOT
    )
    assert out.returncode == 0, out.stderr
    services = yaml.safe_load(out.stdout)["services"]
    extra = {"vcan"} if VCAN in files else {"registry"} if SILKIT in files else set()
    assert set(services) == SERVICES | extra
    if SILKIT in files:  # every other service on the registry's SIL Kit bus
        for name in SERVICES:
            env = services[name]["environment"]
            assert env["RBS_BUS"] == "silkit" and env["RBS_REGISTRY"] == "silkit://registry:8500"
            assert "registry" in services[name]["depends_on"]
    if VCAN in files:  # only the service that creates vcan0 may configure the network
        granted = {name for name, s in services.items() if s.get("cap_add")}
        assert granted == {"vcan"} and services["vcan"]["cap_add"] == ["NET_ADMIN"]
        assert all(s["network_mode"] == "host" for s in services.values())


def test_the_image_copies_every_package_the_project_installs():
    """docker/Dockerfile copies the sources folder by folder: a package it misses would
    fail the image's pip install (or, worse, a later import)."""
    packages = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    tops = {name.split(".")[0] for name in packages["packages"]}
    copied = set(re.findall(r"^COPY (\w+) \1$", (ROOT / "docker" / "Dockerfile").read_text(), re.M))
    assert tops <= copied, sorted(tops - copied)


def interpolate(text: str, env: dict[str, str]) -> str:
    """Compose's ${VAR}, ${VAR:-default} (unset or empty: the default) and $$."""

    def value(m: re.Match) -> str:
        if m.group(0) == "$$":
            return "$"
        return env.get(m.group(1)) or (m.group(2) or "")

    return re.sub(r"\$\$|\$\{(\w+)(?::-([^}]*))?\}", value, text)


def workdir() -> str:
    """The image's working directory: the last WORKDIR of docker/Dockerfile."""
    lines = (ROOT / "docker" / "Dockerfile").read_text().splitlines()
    return [line.split()[1] for line in lines if line.startswith("WORKDIR ")][-1]


def depends(service: dict) -> list[str]:
    d = service.get("depends_on", [])
    return list(d) if isinstance(d, (list, dict)) else []


def start_order(services: dict) -> list[str]:
    """Every service after those it depends on."""
    order: list[str] = []

    def visit(name: str) -> None:
        for dep in depends(services[name]):
            visit(dep)
        if name not in order:
            order.append(name)

    for name in services:
        visit(name)
    return order


class Service:
    """One service's command, run here as its container would run it: the image's working
    directory is ``root``, where the service's volumes are, its environment interpolated."""

    def __init__(self, name: str, spec: dict, env: dict[str, str], root: Path):
        self.name = name
        self.env = {k: interpolate(str(v), env) for k, v in spec.get("environment", {}).items()}
        argv = shlex.split(interpolate(spec["command"], env))
        assert argv[0] == "rbs", f"{name}: the image runs rbs commands, not {argv[0]}"
        self.argv = rbs_cmd(*argv[1:])
        for volume in spec.get("volumes", []):
            target = Path(volume.split(":")[1])
            (root / target.relative_to(workdir())).mkdir(parents=True, exist_ok=True)
        self.root = root
        self.log = root / f"{name}.log"
        self.err = root / f"{name}.err"

    def start(self) -> None:
        env = {k: v for k, v in os.environ.items() if not k.startswith("RBS_")}
        env["RBS_CACHE_DIR"] = os.environ.get("RBS_CACHE_DIR", "")
        env = {k: v for k, v in {**env, **self.env}.items() if v}
        with open(self.log, "w") as out, open(self.err, "w") as err:
            self.proc = subprocess.Popen(
                self.argv, stdout=out, stderr=err, env=env, cwd=self.root, text=True
            )

    def wait_ready(self, timeout: float = 60) -> None:
        """Until the service says on stderr that it is on the bus (the monitor and the logger
        print one line then)."""
        deadline = time.monotonic() + timeout
        while not self.err.read_text().strip():
            assert self.proc.poll() is None, f"{self.name} exited: {self.err.read_text()}"
            assert time.monotonic() < deadline, f"{self.name} never came up"
            time.sleep(0.1)

    def output(self) -> str:
        return f"{self.name}: {self.log.read_text()}{self.err.read_text()}"


@pytest.fixture(scope="module")
def compose_run(tmp_path_factory):
    """Every service of docker/compose.yaml run here, with SETTINGS on a free port; returns
    the working directory and the services, all finished."""
    root = tmp_path_factory.mktemp("compose")
    spec = yaml.safe_load(COMPOSE.read_text())["services"]
    env = {**SETTINGS, "RBS_PORT": str(free_port())}
    services = {name: Service(name, spec[name], env, root) for name in start_order(spec)}
    awaited = {dep for s in spec.values() for dep in depends(s)}
    rate_thresholds(load_scenario("profile1"))  # learnt in advance, as the image's build does
    try:
        for name, service in services.items():
            service.start()
            if name in awaited:
                service.wait_ready()
        assert services["scheduler"].proc.wait(timeout=300) == 0, services["scheduler"].output()
        for service in services.values():
            assert service.proc.wait(timeout=60) == 0, service.output()
    finally:
        for service in services.values():
            if service.proc.poll() is None:
                service.proc.terminate()
                service.proc.wait(timeout=30)
    return root, services


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The same scenario in one process, with its trace."""
    out = tmp_path_factory.mktemp("reference")
    scenario = load_scenario("profile1").replace(duration=30.0, faults=[f"F9:onset={ONSET:g}"])
    run(scenario, out, trace=True)
    return out


def test_compose_services_make_the_run_the_code_makes(compose_run, reference):
    root, _ = compose_run
    folder = root / "runs" / "profile1"
    manifest = json.loads((folder / "manifest.json").read_text())
    assert manifest["complete"] is True and manifest["backend"] == "udp_multicast"
    assert [f["fault"] for f in manifest["faults"]] == ["F9"]
    assert pq.read_table(folder / "signals.parquet").equals(
        pq.read_table(reference / "signals.parquet")
    )
    assert (folder / "truth.parquet").exists()  # the plant shares the run folder


def test_the_monitor_service_alarms_on_the_fault(compose_run):
    root, services = compose_run
    alarms = [line.split() for line in services["monitor"].log.read_text().splitlines()]
    counter = [float(a[0]) for a in alarms if a[2:4] == ["counter", "EngineParam_ECU"]]
    assert counter, services["monitor"].output()
    assert counter[0] > ONSET / 2  # the fault's, not the start's


def test_the_logger_service_writes_the_whole_bus_to_a_blf_trace(compose_run, reference):
    root, _ = compose_run
    assert not list((root / "runs").glob("*.part"))

    def frames(path: Path) -> Counter:
        return Counter((m.arbitration_id, bytes(m.data)) for m in can.BLFReader(path))

    logged = frames(root / "runs" / "bus.blf")
    assert logged == frames(reference / "trace.blf")  # every frame, once
    assert sum(logged.values()) > 50_000
