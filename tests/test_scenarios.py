"""Scenario files and drive cycles: built-ins, user CSVs, one-line errors."""

import subprocess

import numpy as np
import pytest
from support import rbs_cmd

from cosim.errors import ConfigError
from scenarios.cycles import PROFILE_LENGTH, Cycle, builtin, load_cycle, read_csv, write_csv
from scenarios.scenario import load_scenario


def test_profiles_are_the_papers_lengths():
    p1, p2 = load_cycle("profile1"), load_cycle("profile2")
    assert p1.duration == p2.duration == PROFILE_LENGTH
    assert p1.speed(1399.0) == 0.0 and max(p1.values) == pytest.approx(25.35, abs=0.1)  # UDDS
    assert max(p2.values) == pytest.approx(35.9, abs=0.1)  # US06's 80.3 mph
    assert p2.speed(100.0) == pytest.approx(load_cycle("hwfet").speed(100.0))
    assert {"udds", "hwfet", "us06", "nedc", "profile1", "profile2"} <= set(builtin())


def test_interpolation_between_samples():
    c = load_cycle("udds")
    a, b = c.speed(30.0), c.speed(31.0)
    assert c.speed(30.5) == pytest.approx((a + b) / 2)


def test_user_csv_relative_to_the_scenario(tmp_path):
    (tmp_path / "mine.csv").write_text("time_s,speed_mps\n0,0\n10,5\n20,0\n")
    (tmp_path / "s.toml").write_text('cycle = "mine.csv"\nseed = 3\n')
    s = load_scenario(tmp_path / "s.toml")
    assert s.duration == 20.0 and s.cycle.speed(5.0) == 2.5 and s.seed == 3
    assert s.n_ticks == 2001


@pytest.mark.parametrize(
    "text, message",
    [
        ('cycle = "udds"\nduration = -1\n', "field 'duration': must be positive"),
        ('cycle = "udds"\nspeed = 3\n', "unknown field 'speed'"),
        ("duration = 10\n", "field 'cycle' is missing"),
        ('cycle = "nowhere"\n', "field 'cycle': no drive cycle 'nowhere'"),
        ('cycle = "udds"\nseed = 1.5\n', "field 'seed': must be an integer from 0"),
        ('cycle = "udds"\nnoise = "yes"\n', "field 'noise': must be true or false"),
        ('cycle = "udds"\n[parameters]\nwheel_radius = "big"\n', "field 'parameters.wheel_radius'"),
        ('cycle = "udds"\ndt = 0.03\n', "field 'dt': must divide the 0.1 s sampling period"),
        ('cycle = "udds"\nduration = [\n', "not valid TOML"),
    ],
)
def test_bad_scenarios_get_one_line_naming_the_file_and_field(tmp_path, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=message) as info:
        load_scenario(path)
    assert str(path) in str(info.value) and "\n" not in str(info.value)


def test_bad_csv_names_the_line(tmp_path):
    (tmp_path / "c.csv").write_text("time_s,speed_mps\n0,0\n1,fast\n")
    with pytest.raises(ConfigError, match="line 3: time_s and speed_mps must be numbers"):
        load_cycle(str(tmp_path / "c.csv"))


def test_rbs_run_reports_a_bad_scenario_in_one_line(tmp_path):
    (tmp_path / "bad.toml").write_text('cycle = "udds"\nduration = 0\n')
    out = subprocess.run(
        rbs_cmd("run", str(tmp_path / "bad.toml")),
        capture_output=True,
        text=True,
    )
    assert out.returncode == 2 and out.stderr.count("\n") == 1
    assert "field 'duration'" in out.stderr


def test_a_written_cycle_reads_back_bit_for_bit(tmp_path):
    us06 = load_cycle("us06")
    odd = Cycle("odd", us06.time / 3.0, us06.values * 0.6)  # speeds with no short decimal
    back = read_csv(write_csv(odd, tmp_path / "odd.csv"))
    assert back.name == "odd"
    assert np.array_equal(back.time, odd.time) and np.array_equal(back.values, odd.values)
    assert not list(tmp_path.glob(".*"))  # nothing half-written left beside it
