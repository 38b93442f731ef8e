"""Shared fixtures: the plant FMU is built once per test session (through the cache). The
tests marked ``vcan`` run in the test guest where this machine has no vcan0 (tests/guest/)."""

import pytest
from guest.plugin import GuestPlugin

from plant.build import fmu_path


def pytest_configure(config):
    config.pluginmanager.register(GuestPlugin(), "rbs-guest")


@pytest.fixture(scope="session")
def fmu():
    return fmu_path()
