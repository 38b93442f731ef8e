"""The nominal closed loop on the paper's two profiles, and the controllers' duties."""

import json

import numpy as np
import pyarrow.parquet as pq
import pytest

from scenarios.run import run
from scenarios.scenario import load_scenario

pytestmark = pytest.mark.slow  # each runs the testbed


@pytest.fixture(scope="module", params=["profile1", "profile2"])
def nominal(request, tmp_path_factory):
    out = tmp_path_factory.mktemp(request.param)
    result = run(load_scenario(request.param), out)
    return result, out


def test_speed_tracking_within_1_kmh(nominal):
    result, _ = nominal
    assert result.summary["plant"]["speed_rms_error_kmh"] <= 1.0


def test_soc_stays_in_the_window_and_ends_charge_sustaining(nominal):
    plant = nominal[0].summary["plant"]
    assert plant["soc_min"] >= 0.35 and plant["soc_max"] <= 0.85  # the PTC's SOC window
    assert abs(plant["soc_end"] - plant["soc_start"]) <= 0.03


def test_regeneration_recovers_braking_energy(nominal):
    plant = nominal[0].summary["plant"]
    assert plant["braking_energy_kJ"] > 1000
    assert 0.3 < plant["regeneration_share"] < 1.0


def test_every_torque_within_its_component_limits(nominal):
    assert nominal[0].summary["plant"]["torque_limit_excess_Nm"] <= 1e-6


def test_run_folder(nominal):
    result, out = nominal
    table = pq.read_table(out / "signals.parquet")
    assert table.num_rows == 14001 and table.num_columns == 26
    assert table.column("time").to_numpy()[-1] == pytest.approx(1400.0)
    assert table.schema.field("Battery_Current").metadata[b"monitored"] == b"S7"
    assert table.schema.field("Vehicle_Speed").metadata[b"unit"] == b"m/s"
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["complete"] is True
    assert set(manifest["files"]) == {
        "signals.parquet",
        "truth.parquet",
        "faults.json",
        "plan.json",
    }
    assert json.loads((out / "faults.json").read_text()) == [] and manifest["faults"] == []
    assert manifest["fmu_sha256"] and manifest["versions"]["python-can"]
    speed = table.column("Vehicle_Speed").to_numpy()
    assert np.all(np.isfinite(speed)) and speed.max() > 20  # it drove


def test_engine_turns_on_when_soc_is_low(tmp_path):
    low = load_scenario("profile1").replace(duration=150.0, parameters={"battery_soc_init": 0.45})
    result = run(low, tmp_path)
    plant = result.summary["plant"]
    assert plant["engine_on_s"] > 30
    assert plant["soc_end"] > plant["soc_start"]  # the engine charges it
    high = run(load_scenario("profile1").replace(duration=150.0), tmp_path / "nominal")
    assert high.summary["plant"]["engine_on_s"] < plant["engine_on_s"]
