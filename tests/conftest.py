"""Shared fixtures: the plant FMU is built once per test session (through the cache)."""

import pytest

from plant.build import fmu_path


@pytest.fixture(scope="session")
def fmu():
    return fmu_path()
