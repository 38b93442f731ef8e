"""The pytest side of the test guest: where this machine has no ``vcan0`` but can boot the
guest, the tests marked ``vcan`` run there, all in one boot, and each reports here the
guest's verdict for the same node id (with the guest's failure text), so that a plain
``pytest`` on the host shows them one by one. Where it has ``vcan0`` (the guest itself, or a
host with the module) they run as they are; where neither, they skip with the reason.

The guest's pytest writes JUnit XML to the writable share; the guest's times are shown in the
terminal summary, its tests' records (`record_property`) as the host's own."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
import threading
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import pytest

from guest import boot

MARKER = "vcan"


def has_vcan0() -> bool:
    return os.path.exists("/sys/class/net/vcan0")


@dataclass
class Verdict:
    """One test's outcome in the guest: passed, failed, skipped or xfailed, with its text."""

    outcome: str
    text: str = ""
    seconds: float = 0.0
    properties: tuple[tuple[str, str], ...] = ()


def junit_address(nodeid: str) -> tuple[str, str]:
    """The (classname, name) pytest's JUnit XML gives the test of ``nodeid``."""
    parts = [p for p in nodeid.split("::") if p != "()"]
    parts[0] = parts[0].replace("/", ".").removesuffix(".py")
    return ".".join(parts[:-1]), parts[-1]


def read_junit(path: Path) -> dict[tuple[str, str], Verdict]:
    """Verdicts by (classname, name) from a JUnit XML file of pytest's."""
    verdicts: dict[tuple[str, str], Verdict] = {}
    for case in ET.parse(path).getroot().iter("testcase"):
        key = (case.get("classname", ""), case.get("name", ""))
        props = tuple((p.get("name", ""), p.get("value", "")) for p in case.iter("property"))
        seconds = float(case.get("time", "0") or 0)
        outcome, text = "passed", ""
        for child in case:
            body = "\n".join(s for s in (child.get("message"), child.text) if s)
            if child.tag in ("failure", "error"):
                outcome, text = "failed", body
                break
            if child.tag == "skipped":
                xfail = child.get("type") == "pytest.xfail"
                outcome = "xfailed" if xfail else "skipped"
                text = child.get("message", "") or ""
        verdicts[key] = Verdict(outcome, text, seconds, props)
    return verdicts


class GuestRun:
    """The one boot of the guest for this session: prepared on the host (the FMU and the
    monitor's thresholds into the cache, which the guest copies), then the selected node ids
    run by pytest in the guest. It runs beside the host's tests, from the start of the test
    loop (`start`); the first verdict asked for waits for it."""

    def __init__(self, nodeids: list[str], rootdir: Path):
        self.nodeids = nodeids
        self.rootdir = rootdir
        self.verdicts: dict[tuple[str, str], Verdict] | None = None
        self.problem = ""
        self.outcome: boot.Outcome | None = None
        self.share: Path | None = None
        self.thread: threading.Thread | None = None
        self.qemu: subprocess.Popen | None = None

    def start(self) -> None:
        if self.thread is None:
            self.thread = threading.Thread(target=self._run, name="rbs-guest", daemon=True)
            self.thread.start()

    def verdict(self, nodeid: str) -> Verdict:
        """The guest's verdict on a test (waits for the guest to be done)."""
        self.start()
        assert self.thread is not None
        self.thread.join()
        assert self.verdicts is not None
        found = self.verdicts.get(junit_address(nodeid))
        if found is None:
            why = self.problem or "the guest's pytest did not report it"
            return Verdict("failed", f"{why}\n{self._console_tail()}")
        return found

    def _run(self) -> None:
        self.share = Path(tempfile.mkdtemp(prefix="rbs-guest-"))
        try:
            boot.prepare_cache(sys.executable, self.share)
            command = boot.guest_pytest(sys.executable, self.nodeids, self.rootdir)
            self.outcome = boot.boot(command, self.share, started=self._started)
        except Exception as exc:  # in this thread: told as each guest test's failure
            self.problem = f"the test guest did not run: {type(exc).__name__}: {exc}"
            self.verdicts = {}
            return
        junit = self.share / "junit.xml"
        if not junit.exists():
            self.problem = f"the guest wrote no results (exit status {self.outcome.status})"
            self.verdicts = {}
            return
        self.verdicts = read_junit(junit)

    def _started(self, proc: subprocess.Popen) -> None:
        self.qemu = proc

    def _console_tail(self, lines: int = 40) -> str:
        if self.outcome is None:
            return ""
        tail = "\n".join(self.outcome.console.splitlines()[-lines:])
        return f"--- the guest's console, last {lines} lines ---\n{tail}"

    def cleanup(self, keep: bool) -> None:
        if self.qemu is not None and self.qemu.poll() is None:  # the session was interrupted
            self.qemu.kill()
            self.qemu.wait()
        if self.share is not None and not keep:
            shutil.rmtree(self.share, ignore_errors=True)


class GuestFailure(Exception):
    """A test that failed in the guest; its text is the guest's report."""


class GuestItem(pytest.Item):
    """A host-side stand-in for a test run in the guest: reports the guest's verdict."""

    def __init__(self, *, run: GuestRun, location: tuple, **kwargs):
        super().__init__(**kwargs)
        self.run = run
        self._where = location

    def runtest(self) -> None:
        verdict = self.run.verdict(self.nodeid)
        for name, value in verdict.properties:
            self.user_properties.append((name, value))
        if verdict.outcome == "skipped":
            pytest.skip(f"in the guest: {verdict.text}")
        if verdict.outcome == "xfailed":
            pytest.xfail(f"in the guest: {verdict.text}")
        if verdict.outcome == "failed":
            raise GuestFailure(verdict.text)

    def repr_failure(self, excinfo, style=None):
        if isinstance(excinfo.value, GuestFailure):
            return f"in the test guest:\n{excinfo.value}"
        return super().repr_failure(excinfo)

    def reportinfo(self):
        return self._where


class GuestPlugin:
    """Registered by tests/conftest.py."""

    def __init__(self):
        self.run: GuestRun | None = None
        self.failed = False

    @pytest.hookimpl(trylast=True)  # after -m and -k have deselected
    def pytest_collection_modifyitems(self, session, config, items):
        chosen = [i for i in items if i.get_closest_marker(MARKER)]
        if not chosen or has_vcan0():
            return
        missing = boot.missing_tools()
        if missing:
            reason = (
                f"no vcan0 here, and the test guest needs {', '.join(missing)} "
                "(see README, Tests and figures)"
            )
            for item in chosen:
                item.add_marker(pytest.mark.skip(reason=reason))
            return
        self.run = GuestRun([i.nodeid for i in chosen], Path(str(config.rootpath)))
        for n, item in enumerate(items):
            if item in chosen:
                stand_in = GuestItem.from_parent(
                    item.parent, name=item.name, run=self.run, location=item.location
                )
                stand_in.add_marker(MARKER)
                items[n] = stand_in

    def pytest_runtestloop(self, session):
        if self.run is not None and not session.config.option.collectonly:
            self.run.start()  # beside the host's tests

    def pytest_runtest_logreport(self, report):
        if report.failed and self.run is not None:
            self.failed = True

    def pytest_terminal_summary(self, terminalreporter):
        run = self.run
        if run is None or run.outcome is None:
            return
        o = run.outcome
        tr = terminalreporter
        tr.section("test guest")
        boot_s = f"{o.boot_seconds:.1f} s" if o.boot_seconds is not None else "never"
        tr.line(f"booted in {boot_s}, powered off after {o.wall_seconds:.0f} s")
        for (classname, name), v in sorted((run.verdicts or {}).items()):
            tr.line(f"{v.seconds:7.1f} s  {v.outcome:<8} {classname}::{name}")
        if self.failed and run.share is not None:
            tr.line(f"the guest's console and results: {run.share}")

    def pytest_unconfigure(self, config):
        if self.run is not None:
            self.run.cleanup(keep=self.failed)
