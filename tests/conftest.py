"""Shared fixtures: the plant FMU is built once per test session (through the cache). The
tests marked ``vcan`` run in the test guest where this machine has no vcan0 (tests/guest/),
beside the others; those marked ``docker`` run last, once the guest is done, since the
compose run keeps real time on a machine that is not busy with the guest."""

import pytest
from guest.plugin import GuestPlugin

from plant.build import fmu_path


def pytest_configure(config):
    config.pluginmanager.register(GuestPlugin(), "rbs-guest")


def pytest_collection_modifyitems(items):
    items.sort(key=lambda item: item.get_closest_marker("docker") is not None)


def pytest_terminal_summary(terminalreporter):
    """What tests recorded with ``record_property`` (times, factors), at the end."""
    recorded = [
        (report.nodeid, key, value)
        for report in terminalreporter.getreports("passed")
        for key, value in report.user_properties
    ]
    if recorded:
        terminalreporter.section("recorded")
        for nodeid, key, value in recorded:
            terminalreporter.line(f"{nodeid}: {key}: {value}")


@pytest.fixture(scope="session")
def fmu():
    return fmu_path()


@pytest.fixture(scope="session")
def silkit():
    """Vector SIL Kit, fetched into the cache the first time (`rbs silkit install`)."""
    from cosim.errors import RbsError
    from cosim.transports.silkit import install

    try:
        return install.find() or install.install(report=lambda text: None)
    except RbsError as exc:
        pytest.skip(f"no SIL Kit here and none could be fetched: {exc}")


@pytest.fixture(scope="session")
def silkit_py(silkit):
    """A CPython >= 3.12 with PyPI's silkit-py (SIL Kit's own Python binding, wheels for 3.12
    and newer only) and this environment's cantools: where a user's own SIL Kit participant
    runs (`tests/external/`). Made once, in the cache."""
    from external.venv import silkit_python

    python, why = silkit_python()
    if python is None:
        pytest.skip(why)
    return python
