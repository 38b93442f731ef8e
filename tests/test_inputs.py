"""Every bad input is refused before a run starts, in one line naming the file, the field and
the value (exit 2); nothing is accepted that would make a run end with wrong data, and a
reused run folder certifies nothing it did not write. Fuzzed too."""

import json
import math
import subprocess

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from support import rbs_cmd

from cosim.errors import ConfigError
from faults.catalog import make
from scenarios.cycles import read_csv
from scenarios.plan import build
from scenarios.run import run
from scenarios.scenario import load_scenario


def rbs(*args, cwd=None, timeout=300, env=None):
    return subprocess.run(
        rbs_cmd(*map(str, args)), capture_output=True, text=True, cwd=cwd, timeout=timeout, env=env
    )


def one_line_error(out, *words):
    assert out.returncode == 2, out.stdout + out.stderr
    assert out.stderr.count("\n") == 1, out.stderr
    for w in words:
        assert w in out.stderr, out.stderr


@pytest.mark.slow
def test_a_reused_run_folder_certifies_only_what_the_new_run_wrote(tmp_path):
    folder = tmp_path / "X"
    first = rbs(
        "run",
        "profile1",
        "--duration",
        5,
        "--trace",
        "--monitor",
        "--fault",
        "F9:onset=1",
        "--out",
        folder,
    )
    assert first.returncode == 0, first.stderr
    again = rbs("run", "profile2", "--duration", 5, "--seed", 3, "--out", folder)
    assert again.returncode == 0, again.stderr
    manifest = json.loads((folder / "manifest.json").read_text())
    expected = {"plan.json", "faults.json", "signals.parquet", "truth.parquet"}
    assert manifest["complete"] and set(manifest["files"]) == expected
    assert {p.name for p in folder.iterdir()} == expected | {"manifest.json"}
    assert manifest["faults"] == [] and manifest["scenario"]["name"] == "profile2"
    (folder / "notes.txt").write_text("mine")
    refused = rbs("run", "profile2", "--duration", 1, "--out", folder)
    one_line_error(refused, "notes.txt", "not a run's")
    assert (folder / "notes.txt").read_text() == "mine"


def write(tmp_path, name, text):
    path = tmp_path / name
    (path.write_bytes if isinstance(text, bytes) else path.write_text)(text)
    return path


BAD_RUNS = [
    (["--fault", "F2:severity=nan"], "severity=nan: must be a finite number"),
    (["--fault", "F2:severity=inf"], "severity=inf: must be a finite number"),
    (["--fault", "F12:rate=nan"], "rate=nan"),
    (["--fault", "F12:rate=-5"], "rate=-5 is out of range"),
    (["--fault", "F12:rate=1e9"], "rate=1e+09 is out of range"),
    (["--fault", "F15:age=nan"], "age=nan"),
    (["--fault", "F15:age=-1"], "age=-1 is out of range"),
    (["--fault", "F10:length=-1"], "length=-1 is out of range"),
    (["--fault", "F10:every=0"], "every=0 is out of range"),
    (["--fault", "F9:onset=1,rate=2"], "rate=2 is out of range"),
    (["--fault", "F9:window=0"], "window=0 is out of range"),
    (["--fault", "F9:rate=0.1,rate=0.2"], "'rate' is given twice"),
    (["--fault", "F13:onset=5"], "onset=5 is out of range"),
    (["--fault", "F14:severity=6"], "out of the plant's range"),
    (["--duration", "1e300"], "--duration: must be a positive number of seconds"),
    (["--duration", "inf"], "--duration: must be a positive number of seconds"),
    (["--duration", "nan"], "--duration: must be a positive number of seconds"),
    (["--port", "70000"], "--port must be 1024..65533"),
    (["--seed", "-1"], "--seed: must be an integer from 0"),
    (["--realtime", "0"], "--realtime must be positive"),
]


@pytest.mark.parametrize("args, message", BAD_RUNS, ids=[" ".join(a) for a, _ in BAD_RUNS])
def test_bad_run_options_are_one_line(tmp_path, args, message):
    one_line_error(rbs("run", "profile1", "--duration", 2, *args, "--out", tmp_path / "r"), message)
    assert not (tmp_path / "r").exists()


BAD_FILES = [
    ("binary.toml", b"\x00\xff\xfe\x01cycle", "not a text file"),
    ("dt.toml", 'cycle = "udds"\ndt = 0.1\n', "does not divide Motor1Param_ECU's cycle time"),
    ("evil.toml", 'name = "../../evil"\ncycle = "udds"\n', "field 'name': must be a plain name"),
    ("empty.toml", 'name = ""\ncycle = "udds"\n', "field 'name': must be a plain name"),
    ("fast.toml", 'cycle = "fast.csv"\n', "above max_speed = 70 m/s"),
    ("back.toml", 'cycle = "back.csv"\n', "speed_mps = -1: not negative"),
    ("nan.toml", 'cycle = "nan.csv"\n', "line 3: time_s and speed_mps must be finite"),
    ("bin.toml", 'cycle = "bin.csv"\n', "not a text CSV file"),
    ("grade.toml", 'cycle = "udds"\ngrade = 2.0\n', "field 'grade'"),
    (
        "param.toml",
        'cycle = "udds"\n[parameters]\nwheel_radius = 9.0\n',
        "out of the plant's range",
    ),
    (
        "unknown.toml",
        'cycle = "udds"\n[parameters]\nwheel_radios = 0.3\n',
        "did you mean wheel_radius",
    ),
]


@pytest.mark.parametrize("name, text, message", BAD_FILES, ids=[n for n, _, _ in BAD_FILES])
def test_bad_scenario_files_are_one_line_naming_file_and_field(tmp_path, name, text, message):
    write(tmp_path, "fast.csv", "time_s,speed_mps\n0,0\n1,500\n")
    write(tmp_path, "back.csv", "time_s,speed_mps\n0,0\n1,-1\n")
    write(tmp_path, "nan.csv", "time_s,speed_mps\n0,0\nnan,1\n")
    write(tmp_path, "bin.csv", b"\xff\xfe\x00\x00time")
    path = write(tmp_path, name, text)
    out = rbs("run", path, "--duration", 1, "--out", tmp_path / "r")
    one_line_error(out, message)
    assert not (tmp_path / "r").exists() and not (tmp_path.parent / "evil").exists()


def test_a_folder_as_the_scenario_and_as_the_run_folder(tmp_path):
    one_line_error(rbs("run", tmp_path, "--duration", 1), "a folder, not a scenario file")
    (tmp_path / "afile").write_text("x")
    one_line_error(rbs("run", "--duration", 1, "--out", tmp_path / "afile"), "is a file")
    long = tmp_path / ("x" * 300)
    one_line_error(rbs("run", "--duration", 1, "--out", long), "cannot make the run folder")


SCRIPTS = [
    ("syntax.py", "class Broken(:\n", "syntax.py:1"),
    ("raises.py", "x = 1\nraise RuntimeError('no')\n", "raises.py:2: RuntimeError: no"),
    ("exits.py", "import sys\nsys.exit(3)\n", "exits when imported (3)"),
]


@pytest.mark.parametrize("name, text, message", SCRIPTS, ids=[n for n, _, _ in SCRIPTS])
def test_a_broken_fault_script_is_one_line_with_its_file_and_line(tmp_path, name, text, message):
    path = write(tmp_path, name, text)
    one_line_error(rbs("run", "--duration", 1, "--fault", path, "--out", tmp_path / "r"), message)


def test_a_fault_script_that_raises_while_running_ends_the_run_in_one_line(tmp_path):
    path = write(
        tmp_path,
        "late.py",
        "from faults.script import FaultScript\n"
        "class Late(FaultScript):\n"
        "    name, node = 'late', 'ptc'\n"
        "    def on_tick(self):\n"
        "        if self.now > 0.5:\n"
        "            raise ValueError('too late')\n",
    )
    out = rbs("run", "--duration", 2, "--fault", f"{path}:onset=0", "--out", tmp_path / "r")
    one_line_error(out, "fault late", "late.py:6", "ValueError: too late")
    assert json.loads((tmp_path / "r" / "manifest.json").read_text())["complete"] is False


def test_a_fault_that_would_never_fire_is_said(tmp_path):
    out = rbs("run", "--duration", 2, "--fault", "F9:onset=1000", "--out", tmp_path)
    assert out.returncode == 0, out.stderr
    assert "fault F9 starts after the run's end (2 s): it will never fire" in out.stderr


def test_a_damaged_cached_fmu_is_built_anew(tmp_path, fmu):
    import shutil

    cache = tmp_path / "cache"
    shutil.copytree(fmu.parent.parent, cache)
    cached = cache / "fmu" / fmu.name
    cached.write_bytes(cached.read_bytes()[:1000])
    env = {**__import__("os").environ, "RBS_CACHE_DIR": str(cache)}
    out = rbs("run", "--duration", 1, "--out", tmp_path / "r", env=env)
    assert out.returncode == 0, out.stderr
    assert cached.stat().st_size == fmu.stat().st_size


def test_a_broken_cached_entry_is_made_anew(tmp_path):
    from scenarios import nominal

    scenario = load_scenario("profile1").replace(duration=2.0)
    good = nominal.rate_thresholds(scenario)
    path = nominal.rates_path(scenario)
    path.write_text("{not json")
    assert nominal.rate_thresholds(scenario) == good
    assert json.loads(path.read_text())


def test_the_rate_thresholds_of_a_scenario_do_not_depend_on_its_length():
    """The image learns them in a 1 s run; the monitor of a 30 s or a whole run uses them."""
    from scenarios import nominal

    scenario = load_scenario("profile1")
    paths = {nominal.rates_path(scenario.replace(duration=d)) for d in (1.0, 30.0, 600.0)}
    assert len(paths) == 1
    assert nominal.rates_path(scenario.replace(grade=0.01)) not in paths
    assert nominal.rates_path(scenario, bitrate=None) not in paths


@pytest.mark.slow
def test_5x2cv_on_too_few_patterns_a_class_is_one_line(tmp_path):
    from studies.matrix import plan, run_matrix

    run_matrix(tmp_path, plan(["profile1"], ["F9:onset=2"], noise_copies=2, duration=5.0))
    one_line_error(rbs("diagnose", tmp_path), "needs 6 patterns of each class", "has 2")
    one_line_error(rbs("diagnose", tmp_path, "--workers", 0), "--workers must be 1 or more")


# -- fuzz ------------------------------------------------------------------------------------

VALUES = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-(10**20), 10**20),
    st.booleans(),
    st.text(max_size=12),
    st.lists(st.text(max_size=8), max_size=3),
)


def toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        return "inf" if v == math.inf else ("-inf" if v == -math.inf else repr(v))
    return json.dumps(v)


@settings(
    max_examples=80, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    st.dictionaries(
        st.sampled_from(["name", "cycle", "duration", "dt", "seed", "noise", "grade", "max_speed"]),
        VALUES,
        max_size=5,
    ),
    st.sampled_from(["udds", "profile2", "nycc"]),
)
def test_fuzzed_scenario_files_load_or_are_refused(tmp_path_factory, fields, cycle):
    path = tmp_path_factory.mktemp("fuzz") / "s.toml"
    text = f'cycle = "{cycle}"\n' if "cycle" not in fields else ""
    path.write_text(text + "".join(f"{k} = {toml_value(v)}\n" for k, v in fields.items()))
    try:
        s = load_scenario(path)
    except ConfigError:
        return
    assert math.isfinite(s.duration) and s.duration > 0 and math.isfinite(s.grade)
    plan = build(s.replace(duration=min(s.duration, 0.3)))
    result = run(plan)
    assert np.isfinite(result.signals).all()


CELLS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.sampled_from(["", "x", "1e400", "-0", "nan", " 3 "]),
)


@settings(
    max_examples=120, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(st.lists(st.tuples(CELLS, CELLS), max_size=6), st.booleans())
def test_fuzzed_cycle_csvs_read_or_are_refused(tmp_path_factory, rows, header):
    path = tmp_path_factory.mktemp("csv") / "c.csv"
    head = "time_s,speed_mps\n" if header else ""
    path.write_text(head + "".join(f"{a},{b}\n" for a, b in rows))
    try:
        cycle = read_csv(path)
    except ConfigError:
        return
    assert np.isfinite(cycle.time).all() and np.isfinite(cycle.values).all()
    assert (np.diff(cycle.time) > 0).all() and (cycle.values >= 0).all()


NAMES = st.sampled_from(["F2", "F8", "F9", "F10", "F12", "F13", "F15", "f9", "F99", ""])
KEYS = st.sampled_from(
    ["onset", "end", "severity", "rate", "window", "length", "every", "age", "x"]
)


@settings(max_examples=300, deadline=None)
@given(NAMES, st.lists(st.tuples(KEYS, CELLS), max_size=4), st.sampled_from([",", ", ", ",,"]))
def test_fuzzed_fault_specs_make_a_fault_or_are_refused(name, items, sep):
    spec = name + (":" + sep.join(f"{k}={v}" for k, v in items) if items else "")
    try:
        script = make(spec)
    except ConfigError:
        return
    for key, value in script.values.items():
        assert not math.isnan(value), (spec, key)
        assert math.isfinite(value) or key == "end", (spec, key)
    assert 0 <= script.onset < script.end
