"""The FMU as an artefact: built from source and cached, valid FMI 2.0, runnable by fmpy's
own simulate_fmu and by a second importer, rebuildable from its shipped sources."""

import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from fmpy.validation import validate_fmu

from cosim.errors import BuildError
from plant import build


def test_fmpy_validation_reports_nothing(fmu):
    assert validate_fmu(str(fmu)) == []


def test_model_description_has_si_units_and_every_table3_signal(fmu):
    md = read_model_description(str(fmu))
    names = {v.name: v for v in md.modelVariables}
    physical_signals = [
        "battery_current",
        "battery_temperature",
        "battery_soc",
        "gearbox_speed",
        "wheel_input_speed",
        "wheel_output_speed",
        "clutch_input_speed",
        "clutch_output_speed",
        "engine_speed",
        "motor1_speed",
        "motor2_speed",
        "motor1_current",
        "motor2_current",
        "wheel_torque",
        "vehicle_speed",
        "accessory_torque",
        "battery_voltage",
    ]
    for name in physical_signals:
        assert names[name].causality == "output", name
    assert names["vehicle_speed"].unit == "m/s"
    assert names["battery_temperature"].unit == "K"
    assert names["engine_speed"].unit == "rad/s"
    for name in ("wheel_inertia", "wheel_radius", "battery_soc_init"):
        assert names[name].causality == "parameter"
    assert {
        "engine_on",
        "engine_throttle",
        "clutch_cmd",
        "gear",
        "motor1_cmd",
        "motor2_cmd",
        "wheel_brake_cmd",
    } <= {n for n, v in names.items() if v.causality == "input"}
    assert md.guid == "{122be442-0343-47f8-a26a-b99defefab72}"


def test_simulate_fmu_runs_it_with_an_input_table(fmu):
    signals = np.array(
        [(0.0, 0.5, 2), (10.0, 0.5, 2), (10.01, -0.5, 2), (15.0, -0.5, 2)],
        dtype=[("time", float), ("motor2_cmd", float), ("gear", np.int32)],
    )
    result = simulate_fmu(
        str(fmu),
        stop_time=15.0,
        step_size=0.01,
        input=signals,
        output=["vehicle_speed", "battery_soc"],
    )
    speed, soc = result["vehicle_speed"], result["battery_soc"]
    i10 = np.searchsorted(result["time"], 10.0)
    assert speed[i10] > 10.0  # accelerated on motor2
    assert speed[-1] < speed[i10]  # then braked by it
    assert soc[-1] > soc[i10]  # regeneration


def test_sources_are_shipped_and_fmpy_rebuilds_the_binary(fmu, tmp_path):
    if shutil.which("cmake") is None:
        pytest.skip("cmake is needed by fmpy's build_platform_binary")
    from fmpy.build import build_platform_binary

    with zipfile.ZipFile(fmu) as zf:
        names = zf.namelist()
        zf.extractall(tmp_path / "unzipped")
    md = read_model_description(str(fmu))
    listed = md.buildConfigurations[0].sourceFileSets[0].sourceFiles
    assert listed and all(f"sources/{f}" in names for f in listed)
    binary = next(p for p in (tmp_path / "unzipped" / "binaries").rglob("Powertrain.*"))
    binary.unlink()
    (tmp_path / "build").mkdir()
    build_platform_binary(tmp_path / "unzipped", tmp_path / "build")
    assert binary.exists()
    a = simulate_fmu(
        str(tmp_path / "unzipped"),
        stop_time=2.0,
        step_size=0.01,
        start_values={"vehicle_speed_init": 10.0},
        output=["vehicle_speed"],
    )
    b = simulate_fmu(
        str(fmu),
        stop_time=2.0,
        step_size=0.01,
        start_values={"vehicle_speed_init": 10.0},
        output=["vehicle_speed"],
    )
    np.testing.assert_allclose(a["vehicle_speed"], b["vehicle_speed"], rtol=1e-12)


def test_a_second_importer_runs_it(fmu):
    cosim = pytest.importorskip("libcosimpy.CosimExecution")
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    execution = cosim.CosimExecution.from_step_size(step_size=int(1e7))  # 10 ms in ns
    index = execution.add_local_slave(CosimLocalSlave(fmu_path=str(fmu), instance_name="plant"))
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    assert execution.real_initial_value(index, vr["motor2_cmd"], 0.3)
    assert execution.integer_initial_value(index, vr["gear"], 2)
    assert execution.simulate_until(target_time=int(5e9))
    speed, soc = observer.last_real_values(index, [vr["vehicle_speed"], vr["battery_soc"]])

    expected = simulate_fmu(
        str(fmu),
        stop_time=5.0,
        step_size=0.01,
        start_values={"motor2_cmd": 0.3, "gear": 2},
        output=["vehicle_speed", "battery_soc"],
    )
    assert speed == pytest.approx(expected["vehicle_speed"][-1], rel=1e-9)
    assert soc == pytest.approx(expected["battery_soc"][-1], rel=1e-9)


def test_build_is_cached_and_rebuilt_when_sources_change(tmp_path, monkeypatch, capsys):
    first = build.fmu_path(cache=tmp_path)
    said = capsys.readouterr().err.splitlines()  # a build says so first, in one line
    assert len(said) == 1 and said[0].startswith("rbs: building the plant FMU from its ")
    stamp = first.stat().st_mtime_ns
    assert build.fmu_path(cache=tmp_path) == first
    assert first.stat().st_mtime_ns == stamp  # not rebuilt
    assert capsys.readouterr().err == ""  # nor said

    model = tmp_path / "model"
    shutil.copytree(build.MODEL_DIR, model)
    with open(model / "model.c", "a") as f:
        f.write("\n/* an edit */\n")
    monkeypatch.setattr(build, "MODEL_DIR", model)
    second = build.fmu_path(cache=tmp_path)
    assert second != first and second.exists()
    assert validate_fmu(str(second)) == []


def test_same_sources_give_the_same_fmu_bytes(tmp_path):
    a = build.fmu_path(cache=tmp_path / "a")
    b = build.fmu_path(cache=tmp_path / "b")
    assert a.read_bytes() == b.read_bytes()


def test_warnings_are_errors(tmp_path, monkeypatch):
    model = tmp_path / "model"
    shutil.copytree(build.MODEL_DIR, model)
    with open(model / "model.c", "a") as f:
        f.write("\nstatic int unused_function(void) { return 0; }\n")
    monkeypatch.setattr(build, "MODEL_DIR", model)
    with pytest.raises(BuildError, match="unused_function"):
        build.fmu_path(cache=tmp_path)


def test_without_a_compiler_a_cached_fmu_of_the_same_sources_will_do(fmu, tmp_path, monkeypatch):
    monkeypatch.setenv("PATH", str(tmp_path / "no-compiler-here"))
    monkeypatch.delenv("CC", raising=False)
    assert build.fmu_path(cache=fmu.parent.parent) == fmu  # as in the image's final stage
    with pytest.raises(BuildError, match="no C compiler found"):
        build.fmu_path(cache=tmp_path)  # nothing cached: nothing to fall back on
    with pytest.raises(BuildError, match="no C compiler found"):
        build.fmu_path(cache=fmu.parent.parent, rebuild=True)


def test_missing_compiler_is_one_clear_error(tmp_path):
    with pytest.raises(BuildError, match="no C compiler found") as info:
        build.fmu_path(cache=tmp_path, cc="no-such-compiler-here")
    assert "\n" not in str(info.value)


def test_package_data_lists_every_source():
    import tomllib

    patterns = tomllib.loads(Path("pyproject.toml").read_text())["tool"]["setuptools"][
        "package-data"
    ]["plant"]
    root = Path(build.__file__).parent
    covered = {p for pattern in patterns for p in root.glob(pattern)}
    assert set(build.sources()) <= covered
