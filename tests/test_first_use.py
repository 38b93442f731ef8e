"""First use: a command that must fill the cache says so first, in one line, with what it
makes, from how many runs of how long and about how long that takes; a short trace is
learned on the stretch of the scenario it covers, not on the whole scenario."""

import io
import json
import shutil
import subprocess
import sys
from types import SimpleNamespace

import can
import numpy as np
import pytest
from support import rbs_cmd

from diagnosis.residuals import learn_both
from scenarios import making as making_module
from scenarios import nominal
from scenarios import run as run_module
from scenarios.making import CONSERVATIVE as PACE
from scenarios.making import Job, Making, measured_pace, pace_path
from scenarios.replay import _stretch, _survey
from scenarios.scenario import load_scenario

JOBS = [
    Job("message rates", "1 nominal run of 30 s", 1, 30.0),
    Job("residual thresholds", "12 nominal runs of 20 s", 12, 20.0, 12),
]


def test_the_notice_says_what_how_many_runs_and_about_how_long(tmp_path, monkeypatch):
    monkeypatch.setenv("RBS_CACHE_DIR", str(tmp_path))
    said: list[str] = []
    with Making("profile2", JOBS, say=said.append):
        pass
    assert said == [
        "rbs: learning profile2's message rates (1 nominal run of 30 s) and residual "
        "thresholds (12 nominal runs of 20 s): 13 runs, up to about "
        f"{round(13 * PACE['setup'] + 270 / PACE['run'] + 240 / PACE['learn'])} s "
        "(this machine's pace is not measured yet); cached for next time"
    ]
    pace_path().parent.mkdir(parents=True)
    pace_path().write_text(json.dumps({"run": 50.0, "setup": 0.5, "learn": 1000.0}))
    said.clear()
    with Making("profile2", JOBS, say=said.append):
        pass
    assert said[0].endswith(": 13 runs, about 12 s on this machine; cached for next time")


def test_nothing_to_make_says_nothing(tmp_path, monkeypatch):
    monkeypatch.setenv("RBS_CACHE_DIR", str(tmp_path))
    said: list[str] = []
    with Making("profile2", [None], say=said.append) as making:
        assert making.total == 0
    assert said == [] and not pace_path().exists()


def test_a_making_keeps_the_pace_it_measured(tmp_path, monkeypatch):
    monkeypatch.setenv("RBS_CACHE_DIR", str(tmp_path))
    with Making("profile2", JOBS[1:], say=lambda _: None) as making:
        making.learned(20.0, 0.01)
    assert json.loads(pace_path().read_text()) == {"learn": pytest.approx(2000.0)}
    assert Making("profile2", JOBS[1:]).known == {"learn": pytest.approx(2000.0)}


def test_a_pace_file_of_the_wrong_shape_counts_as_none(tmp_path, monkeypatch):
    monkeypatch.setenv("RBS_CACHE_DIR", str(tmp_path))
    pace_path().parent.mkdir(parents=True)
    pace_path().write_text(json.dumps({"run": "fast", "setup": None, "learn": -1, "x": 2}))
    assert measured_pace() == {}
    pace_path().write_text("[1, 2]")
    assert measured_pace() == {}


def test_what_the_cache_lacks_is_every_entry_the_command_needs(tmp_path, fmu, monkeypatch):
    shutil.copytree(fmu.parent, tmp_path / "fmu")
    monkeypatch.setenv("RBS_CACHE_DIR", str(tmp_path))
    s = load_scenario("profile2").replace(duration=20.0)

    def names(jobs):
        return [j.what for j in jobs]

    assert names(nominal.lacking(s, [500_000], True, False)) == [
        "message rates",
        "nominal reference",
        "residual thresholds",
    ]
    th = nominal.thresholds_path(s, copies=False)
    th.parent.mkdir(parents=True)
    th.write_text(json.dumps({"sums": [1.0], "cusum": [1.0]}))
    # thresholds made, the reference gone: still made, and said, where the monitor needs it
    assert names(nominal.lacking(s, copies=False)) == []
    assert names(nominal.lacking(s, reference=True, copies=False)) == ["nominal reference"]
    assert nominal.lacking(s, copies=True)[-1].detail == "20 noise copies of the reference"


WORKER = """
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from scenarios.making import notice
if __name__ == "__main__":
    with ProcessPoolExecutor(1, mp_context=get_context("spawn")) as pool:
        pool.submit(notice, "rbs: from a worker").result()
    notice("rbs: from the command")
"""


def test_a_pool_worker_says_nothing(tmp_path):
    script = tmp_path / "pool.py"
    script.write_text(WORKER)
    done = subprocess.run([sys.executable, script], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert done.stderr == "rbs: from the command\n"


def test_learning_one_pattern_at_a_time_gives_the_same_thresholds(tmp_path, monkeypatch):
    monkeypatch.setenv("RBS_CACHE_DIR", str(tmp_path))
    rng = np.random.default_rng(3)
    ref = rng.uniform(1.0, 2.0, (400, 5))
    patterns = [ref * (1 + rng.normal(0, 0.08, ref.shape)) for _ in range(6)]
    accel = rng.normal(0, 1, len(ref))
    for a in (accel, None):
        whole = learn_both(ref, patterns, 2.0, 3.0, accel=a)
        making = Making("x", [Job("residual thresholds", "", 0, 39.9, 6)], say=lambda _: None)
        each = nominal.learn_each(ref, iter(patterns), (2.0, 3.0), a, making)
        assert np.array_equal(each.sums, whole.sums) and np.array_equal(each.cusum, whole.cusum)
        assert (each.coupling is None) == (a is None)
        assert a is None or np.array_equal(each.coupling, whole.coupling)
        assert making.done == pytest.approx(6 * 39.9)


def test_a_trace_needs_the_scenario_up_to_its_last_tick_in_whole_seconds():
    profile2 = load_scenario("profile2")  # 1400 s at 0.01 s a tick
    assert _stretch(profile2, 2000) == 20.0  # a 20 s run's last tick
    assert _stretch(profile2, 2001) == 21.0
    assert _stretch(profile2, 0) == 1.0
    assert _stretch(profile2, 10**9) == profile2.duration
    assert _stretch(profile2.replace(duration=12.5), 1250) == 12.5  # a run's own trace


def test_a_short_traces_stretch_is_its_own_in_whole_seconds_not_the_profile():
    profile2 = load_scenario("profile2")
    # a 20 s trace of the timed bus: frames stamped with their EOF, the last in tick 1999
    frames = [
        can.Message(timestamp=k * 0.01 + 0.0004, arbitration_id=0x100, is_extended_id=False)
        for k in range(2000)
    ]
    survey = _survey(frames[:201], iter(frames[201:]), profile2.dt, 500_000)
    assert (survey.shift, survey.first, survey.last) == (0.0, 0, 1999)
    assert survey.ids == {(0x100, False): 2000}
    assert _stretch(profile2, survey.last) == 20.0  # not 1400 s: 70 times shorter
    late = [
        can.Message(timestamp=t, arbitration_id=0x100, is_extended_id=False)
        for t in (600.0, 620.014)  # joined late; its last frame in tick 62001
    ]
    assert _stretch(profile2, _survey(late, iter(()), profile2.dt, 500_000).last) == 621.0


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def _learn_three(say) -> None:
    with Making("profile2", JOBS[1:], say=say) as making:
        for _ in range(3):
            making.learned(80.0, 0.01)


def test_a_progress_bar_only_on_a_terminal(tmp_path, monkeypatch):
    monkeypatch.setenv("RBS_CACHE_DIR", str(tmp_path))
    said: list[str] = []
    piped = io.StringIO()
    monkeypatch.setattr(sys, "stderr", piped)
    _learn_three(said.append)
    assert len(said) == 1 and piped.getvalue() == ""  # the notice only, no bar
    terminal = _Terminal()
    monkeypatch.setattr(sys, "stderr", terminal)
    _learn_three(said.append)
    assert terminal.getvalue().startswith("\rprofile2: learning:   0%|")  # of 480 s
    assert "/480 " in terminal.getvalue()


def test_the_pace_is_written_whole_or_not_at_all(tmp_path, monkeypatch):
    monkeypatch.setenv("RBS_CACHE_DIR", str(tmp_path))
    _learn_three(lambda _: None)
    assert measured_pace() == {"learn": pytest.approx(8000.0, rel=0.5)}
    kept = pace_path().read_bytes()

    def torn(obj, f, **kwargs):
        f.write('{"learn": 1')
        raise OSError("disk full")

    monkeypatch.setattr(making_module.json, "dump", torn)
    with pytest.raises(OSError, match="disk full"):
        _learn_three(lambda _: None)
    assert pace_path().read_bytes() == kept  # the pace as it was, no torn file beside it
    assert [p.name for p in pace_path().parent.iterdir()] == ["pace.json"]


def _fake_run(ran: list, said: list):
    """`scenarios.run.run` in a hurry: a pattern of the scenario's samples, its progress
    said; what the notice had said by then recorded."""
    rng = np.random.default_rng(len(ran))

    def run(scenario, progress=None, **options):
        ran.append(len(said))
        if progress is not None:
            progress(0)
        samples = round(scenario.duration / 0.1) + 1
        return SimpleNamespace(signals=1.0 + rng.uniform(0, 0.01, (samples, 25)))

    return run


def test_the_notice_comes_once_before_the_making_and_not_when_warm(tmp_path, fmu, monkeypatch):
    shutil.copytree(fmu.parent, tmp_path / "fmu")
    monkeypatch.setenv("RBS_CACHE_DIR", str(tmp_path))
    said: list[str] = []
    ran: list[int] = []
    monkeypatch.setattr(making_module, "notice", said.append)
    monkeypatch.setattr(run_module, "run", _fake_run(ran, said))
    s = load_scenario("profile2").replace(duration=20.0)
    nominal.monitoring(s)
    assert len(said) == 1 and said[0].startswith("rbs: learning profile2's message rates")
    assert ran == [1] * 14  # 1 + 1 + 12 runs, each after the notice
    for entry in (
        nominal.rates_path(s),
        nominal.reference_path(s),
        nominal.thresholds_path(s, False),
    ):
        assert entry.is_file()
    assert set(measured_pace()) == {"run", "setup", "learn"}
    nominal.monitoring(s)
    assert len(said) == 1 and len(ran) == 14  # warm: nothing said, nothing run


@pytest.mark.slow
def test_a_short_trace_is_learned_on_its_own_stretch_said_first(tmp_path, fmu, monkeypatch):
    cache = tmp_path / "cache"
    shutil.copytree(fmu.parent, cache / "fmu")  # the FMU and the helpers: nothing learned yet
    if (fmu.parent.parent / "native").is_dir():
        shutil.copytree(fmu.parent.parent / "native", cache / "native")
    monkeypatch.setenv("RBS_CACHE_DIR", str(cache))

    def rbs(*args):
        return subprocess.run(rbs_cmd(*map(str, args)), capture_output=True, text=True)

    made = rbs("run", "profile2", "--duration", 6, "--trace", "blf", "--out", tmp_path / "run")
    assert made.returncode == 0 and "rbs: " not in made.stderr, made.stderr
    trace = tmp_path / "run" / "trace.blf"
    cold = rbs("monitor", trace, "--scenario", "profile2", "--out", tmp_path / "m1")
    assert cold.returncode == 0, cold.stderr
    notice = cold.stderr.splitlines()[0]
    assert notice.startswith("rbs: learning profile2's message rates (1 nominal run of 30 s)")
    assert "(12 nominal runs of 6 s)" in notice and "cached for next time" in notice
    assert sum(line.startswith("rbs: ") for line in cold.stderr.splitlines()) == 1
    stretch = load_scenario("profile2").replace(duration=6.0)
    assert nominal.thresholds_path(stretch, copies=False).is_file()
    assert len(nominal.reference(stretch)) == 61
    assert not nominal.reference_path(stretch.replace(duration=1400.0)).exists()
    warm = rbs("monitor", trace, "--scenario", "profile2", "--out", tmp_path / "m2")
    assert warm.returncode == 0 and "rbs: " not in warm.stderr, warm.stderr
    assert warm.stdout == cold.stdout
    # `rbs run --monitor` of the same stretch uses the same entries: nothing to learn
    again = rbs("run", "profile2", "--duration", 6, "--monitor", "--out", tmp_path / "run2")
    assert again.returncode == 0 and "rbs: " not in again.stderr, again.stderr
