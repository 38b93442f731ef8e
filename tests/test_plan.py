"""The run plan: built once from a scenario, the same vehicle in every process; another DBC
layout gives the same run; caches keyed by what made them."""

import json
import re
import shutil
import subprocess

import numpy as np
import pyarrow.parquet as pq
import pytest
from support import rbs_cmd, vehicle_db

from cosim.bus import BusSpec
from cosim.errors import ConfigError
from scenarios import nominal
from scenarios.plan import NODES, build, from_record
from scenarios.run import run
from scenarios.scenario import VEHICLE_DBC, load_scenario

#: A scenario changed in code, as a study would: another vehicle, on a slope, no file of it.
CHANGED = load_scenario("profile2").replace(
    duration=4.0,
    grade=0.02,
    parameters={"battery_soc_init": 0.55, "body_mass": 900.0},
    faults=["F9:onset=1", "F12:onset=2,rate=300"],
    source=None,
)


def signals(folder):
    return pq.read_table(folder / "signals.parquet")


def test_a_plan_is_a_record_that_rebuilds_it_exactly():
    plan = build(CHANGED)
    record = json.loads(json.dumps(plan.record()))
    again = from_record(record)
    assert again.record() == plan.record()
    assert again.calibration == plan.calibration and again.built == plan.built
    assert np.array_equal(again.scenario.cycle.values, CHANGED.cycle.values)
    assert again.db.sha256 == vehicle_db().sha256
    assert [n.name for n in again.nodes()] == list(NODES)
    assert plan.built["vehicle_mass"] != build(CHANGED.replace(parameters={})).built["vehicle_mass"]


def test_a_record_of_another_fmu_is_refused(tmp_path):
    record = build(CHANGED).record()
    record["fmu"]["sha256"] = "0" * 64
    with pytest.raises(ConfigError, match="is not the run's"):
        from_record(record)


@pytest.mark.slow
def test_a_scenario_changed_in_code_is_the_same_vehicle_in_one_process_and_in_nine(tmp_path):
    run(CHANGED, tmp_path / "one", BusSpec("rbs_local", bitrate=None))
    run(CHANGED, tmp_path / "nine", BusSpec("udp_multicast"))
    assert signals(tmp_path / "one").equals(signals(tmp_path / "nine"))
    truth = [pq.read_table(tmp_path / d / "truth.parquet") for d in ("one", "nine")]
    assert truth[0].equals(truth[1])
    run(CHANGED.replace(grade=0.0, parameters={}), tmp_path / "plain", BusSpec(bitrate=None))
    assert not signals(tmp_path / "one").equals(signals(tmp_path / "plain"))


def renumbered(tmp_path):
    """The testbed's DBC with every message on another ID (their order reversed)."""
    text = VEHICLE_DBC.read_text()
    ids = sorted({int(m) for m in re.findall(r"^BO_ (\d+) ", text, re.M)})
    new = dict(zip(ids, [0x100 + i for i in range(len(ids))][::-1], strict=True))
    out = re.sub(
        r"(BO_ |BO_TX_BU_ |VAL_ |SG_ |BA_ \"\w+\" BO_ |BA_ \"\w+\" SG_ |CM_ BO_ |CM_ SG_ )(\d+)",
        lambda m: m.group(1) + str(new.get(int(m.group(2)), int(m.group(2)))),
        text,
    )
    path = tmp_path / "renumbered.dbc"
    path.write_text(out)
    return path, new


@pytest.mark.slow
def test_a_dbc_with_the_ids_renumbered_gives_the_same_signals(tmp_path):
    path, new = renumbered(tmp_path)
    out = subprocess.run(
        rbs_cmd(
            "run",
            "profile2",
            "--duration",
            "6",
            "--fault",
            "F9:onset=2",
            "--bitrate",
            "none",
            "--dbc",
            str(path),
            "--trace",
            "--out",
            str(tmp_path / "other"),
        ),
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr
    scenario = load_scenario("profile2").replace(duration=6.0, faults=["F9:onset=2"])
    run(scenario, tmp_path / "own", BusSpec(bitrate=None))
    assert signals(tmp_path / "other").equals(signals(tmp_path / "own"))
    import can

    seen = {m.arbitration_id for m in can.BLFReader(tmp_path / "other" / "trace.blf")}
    assert seen <= set(new.values()) and len(seen) > 15


def test_the_vehicle_dbc_holds_no_simulation_control():
    assert not [c.name for c in vehicle_db().codecs if c.name.startswith("Sim_")]


def test_cache_keys_change_with_a_cycle_sample_and_an_ecu_constant(tmp_path):
    scenario = load_scenario("profile1").replace(duration=10.0)
    base = nominal.key(scenario, "reference")
    assert nominal.key(scenario, "reference") == base
    values = scenario.cycle.values.copy()
    values[5] += 0.01
    moved = type(scenario.cycle)(scenario.cycle.name, scenario.cycle.time, values)
    assert nominal.key(scenario.replace(cycle=moved), "reference") != base
    tree = tmp_path / "tree"
    for d in [*nominal.SOURCES, "diagnosis"]:
        shutil.copytree(nominal.ROOT / d, tree / d, dirs_exist_ok=True)
    before = nominal.code_hash(tree)
    ptc = tree / "ecus" / "ptc.py"
    ptc.write_text(ptc.read_text().replace("min_on_time: float = 5.0", "min_on_time: float = 6.0"))
    assert nominal.code_hash(tree) != before


def test_rbs_cache_info_and_clear(tmp_path, monkeypatch):
    monkeypatch.setenv("RBS_CACHE_DIR", str(tmp_path))
    (tmp_path / "residuals").mkdir()
    (tmp_path / "residuals" / "reference-x.npy").write_bytes(b"\0" * 1000)
    info = subprocess.run(rbs_cmd("cache", "info"), capture_output=True, text=True)
    assert info.returncode == 0 and re.search(r"residuals/\s+1 file", info.stdout)
    cleared = subprocess.run(rbs_cmd("cache", "clear"), capture_output=True, text=True)
    assert cleared.returncode == 0 and not (tmp_path / "residuals").exists()
