"""The scenario matrix: the tensor and its labels, the same bytes on a local pool and on a
Dask cluster, a killed matrix resumed, a failing case named while the others finish, and
the detection scores of a small data set."""

import json
import shutil
import signal
import subprocess
import time

import numpy as np
import pytest
from support import rbs_cmd

from cosim.bus import BusSpec
from cosim.errors import ConfigError, SimulationError
from scenarios.nominal import reference, reference_of, residual_thresholds, stands_for_reference
from scenarios.run import run
from scenarios.scenario import load_scenario
from studies.cases import Case
from studies.dataset import load_dataset, references
from studies.matrix import plan, run_matrix
from studies.scoring import score, summary

pytestmark = pytest.mark.slow  # each runs the testbed

FAULTS = ["F2:onset=10", "F9:onset=10"]


def small(**kw):
    return plan(["profile1", "profile2"], FAULTS, noise_copies=2, duration=20.0, **kw)


@pytest.fixture(scope="module")
def pooled(tmp_path_factory):
    out = tmp_path_factory.mktemp("pool")
    record = run_matrix(out, small(), workers=2, report=lambda _: None)
    return out, record


def test_each_nominal_case_is_its_profiles_reference_bit_for_bit(
    pooled, tmp_path, fmu, monkeypatch
):
    """A fresh data set takes each nominal case's signals as its profile's reference: with no
    fault and no sensor noise the case's seed draws nothing. Made apart in an empty cache,
    with the profile's own seed, the reference is the same to the bit."""
    out, _ = pooled
    stored = references(out)
    shutil.copytree(fmu.parent, tmp_path / "fmu")
    monkeypatch.setenv("RBS_CACHE_DIR", str(tmp_path))
    nominal = [c for c in small().cases if not c.faults]
    assert len(nominal) == 2
    for case in nominal:
        s = load_scenario(case.profile).replace(duration=20.0)
        assert case.seed != s.seed and stands_for_reference(case.scenario(), s)
        made = reference(s)
        assert made.tobytes() == stored[case.profile].tobytes()
        assert run(case.scenario(), None, BusSpec(bitrate=None)).signals.tobytes() == made.tobytes()
    s = load_scenario("profile1").replace(duration=20.0)
    assert not stands_for_reference(Case("profile1", FAULTS[0], 20.0, 1).scenario(), s)
    assert not stands_for_reference(nominal[0].scenario().replace(noise=True), s)
    assert not stands_for_reference(nominal[0].scenario().replace(duration=30.0), s)
    with pytest.raises(SimulationError, match="other signals than the reference"):
        reference_of(s, reference(s) + 1.0)  # a run that should have stood for it, and did not


def test_the_tensor_and_its_labels(pooled):
    out, record = pooled
    assert record["complete"] and not record["failed"]
    ds = load_dataset(out)
    assert ds.X.shape == (12, 25, 201) and ds.X.dtype == np.float32
    assert ds.label.tolist() == [0, 0, 2, 2, 9, 9] * 2
    assert ds.copy.tolist() == [0, 1] * 6
    assert [ds.profiles[p] for p in ds.profile] == ["profile1"] * 6 + ["profile2"] * 6
    assert ds.ledger(2)[0]["onset"] == 10.0
    # copies of one run differ only by their noise; the residual is measured - reference
    assert not np.array_equal(ds.X[0], ds.X[1])
    signals = ds.X[2].T + ds.reference[0]
    j = ds.signals.index("Battery_Current")
    clean = np.abs(ds.reference[0][:, j]) > 1.0
    ratio = (signals[150:, j] / ds.reference[0][150:, j])[clean[150:]]
    assert 1.0 < np.median(ratio) < 1.2  # the 10 % bias after the onset, under the noise


def test_a_dask_cluster_writes_the_same_bytes(pooled, tmp_path):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        run_matrix(tmp_path, small(), scheduler=cluster.scheduler_address, report=lambda _: None)
    assert np.array_equal(load_dataset(tmp_path).X, load_dataset(pooled[0]).X)


def test_a_killed_matrix_resumes_and_ends_as_if_never_stopped(pooled, tmp_path):
    out = tmp_path / "ds"
    argv = rbs_cmd(
        "matrix",
        "--out",
        str(out),
        "--profiles",
        "profile1",
        "profile2",
        "--faults",
        *FAULTS,
        "--noise-copies",
        "2",
        "--duration",
        "20",
        "--workers",
        "1",
    )
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while not list(out.glob("cases/*.json")) and time.monotonic() < deadline:
        time.sleep(0.2)
    proc.send_signal(signal.SIGINT)
    proc.wait(timeout=60)
    done = len(list(out.glob("cases/*.json")))
    assert 1 <= done < 6
    assert json.loads((out / "dataset.json").read_text())["complete"] is False
    with pytest.raises(ConfigError, match="incomplete"):
        load_dataset(out)
    again = subprocess.run(argv, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr
    assert f"resuming: {done} of 6 cases already done" in again.stdout
    assert np.array_equal(load_dataset(out).X, load_dataset(pooled[0]).X)


def test_a_case_failing_at_run_time_is_named_in_one_line_and_the_others_finish(tmp_path):
    reports = []
    p = plan(["profile1"], ["F9:onset=5", "F14:onset=5"], noise_copies=1, duration=10.0)
    bad = p.cases[2].name
    (tmp_path / "runs").mkdir()
    (tmp_path / "runs" / bad).write_text("in the way")  # its run folder cannot be made
    record = run_matrix(tmp_path, p, workers=2, report=reports.append)
    assert record["failed"] == [bad] and not record["complete"]
    line = next(r for r in reports if f"case {bad} failed" in r)
    assert "\n" not in line and "is a file" in line
    log = tmp_path / "logs" / f"{bad}.log"
    assert str(log) in line and "Traceback" in log.read_text()
    ds = load_dataset(tmp_path, partial=True)  # what is done stays readable
    assert ds.failed == [bad] and len(ds) == 2 and ds.X.shape[0] == 2
    with pytest.raises(ConfigError, match="incomplete"):
        load_dataset(tmp_path)


def test_another_plan_in_the_same_folder_is_refused(pooled):
    with pytest.raises(ConfigError, match="another plan"):
        run_matrix(pooled[0], plan(["profile1"], ["F2:onset=5"], noise_copies=2, duration=20.0))


def test_bad_options_name_what_is_wrong():
    with pytest.raises(ConfigError, match="unknown fault 'F99'"):
        plan(faults=["F99"])
    with pytest.raises(ConfigError, match="no parameter 'bogus'"):
        plan(faults=["F9:bogus=1"])
    with pytest.raises(ConfigError, match="--noise-copies"):
        plan(noise_copies=0)


@pytest.mark.parametrize(
    "kw, message",
    [
        ({"faults": ["F9"], "duration": 10.0}, "starts at 100 s, when the 10 s run has ended"),
        ({"faults": ["F9:onset=5", "F9:onset=5"]}, "given twice"),
        ({"faults": ["F14:onset=5,severity=-0.9"], "duration": 10.0}, "out of the plant's range"),
        ({"faults": ["F2:onset=1,severity=nan"], "duration": 10.0}, "must be a finite number"),
        ({"severity": float("nan"), "duration": 10.0, "onset": 1.0}, "must be a finite number"),
        ({"duration": -1.0}, "--duration: must be a positive number"),
        ({"profiles": ["nosuch"]}, "no scenario 'nosuch'"),
    ],
)
def test_a_matrix_that_cannot_run_is_refused_before_any_case(tmp_path, kw, message):
    with pytest.raises(ConfigError, match=message):
        plan(**{"profiles": ["profile1"], **kw})
    assert not list(tmp_path.iterdir())  # nothing written


def test_a_matrix_wide_onset_keeps_an_onset_fixed_at_the_start():
    p = plan(["profile1"], ["F9", "F13"], noise_copies=1, duration=400.0, onset=333.0)
    assert [c.fault for c in p.cases] == ["nominal", "F9:onset=333", "F13"]
    out = subprocess.run(
        rbs_cmd(
            "matrix",
            "--profiles",
            "profile1",
            "--faults",
            "F13",
            "--onset",
            "333",
            "--duration",
            "-1",
        ),
        capture_output=True,
        text=True,
    )
    assert out.returncode == 2 and out.stderr.count("\n") == 1


def test_rbs_matrix_scores_detection_and_draws_the_figures(tmp_path):
    out = subprocess.run(
        rbs_cmd(
            "matrix",
            "--out",
            str(tmp_path),
            "--profiles",
            "profile2",
            "--faults",
            "F2",
            "F9",
            "F12",
            "--onset",
            "10",
            "--noise-copies",
            "2",
            "--duration",
            "40",
        ),
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr
    detection = json.loads((tmp_path / "detection.json").read_text())
    for tests in ("eq26", "cusum", "either"):
        found = {f: d[tests]["detected"] for f, d in detection["faults"].items()}
        assert found == {"F2": 2, "F9": 2, "F12": 2}, tests
        assert detection[tests]["nominal_patterns_with_alarm"] == 0
    assert "CUSUM, GLR + bus" in out.stdout
    assert "X: 8 x 25 x 401" in out.stdout
    for name in ("fig13_message_rate_histogram", "fig14_residual_F2", "fig15_message_rate_F12"):
        assert (tmp_path / "figures" / f"{name}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # scored on two worker processes (the CLI's default here), as on one
    ds = load_dataset(tmp_path)
    thresholds = {"profile2": residual_thresholds(load_scenario("profile2").replace(duration=40))}
    assert score(ds, thresholds, workers=2) == score(ds, thresholds, workers=1)
    assert summary(score(ds, thresholds, workers=1)) == detection


def test_every_case_that_cannot_run_is_named_in_one_line(tmp_path):
    with pytest.raises(ConfigError) as err:
        plan(["profile1", "profile2"], ["F2:onset=50", "F5:onset=60", "F7"], duration=40.0)
    text = str(err.value)
    assert "\n" not in text and text.startswith("6 of 8 cases cannot run")
    for case in ("profile1-F2-onset50", "profile2-F5-onset60", "profile2-F7"):
        assert case in text
    assert "the fault starts at 50 s, when the 40 s run has ended" in text
    out = subprocess.run(
        rbs_cmd("reproduce", "--onset", "5000", "--out", str(tmp_path / "x")),
        capture_output=True,
        text=True,
    )
    assert out.returncode == 2 and out.stderr.count("\n") == 1 and "30 of 34" in out.stderr
    assert not (tmp_path / "x").exists()  # nothing written


def test_a_data_set_is_not_resumed_nor_reused_on_a_scenario_that_changed_since(tmp_path):
    scenario = tmp_path / "hilly.toml"
    scenario.write_text('name = "hilly"\ncycle = "udds"\nduration = 10.0\ngrade = 0.0\n')
    p = plan([str(scenario)], ["F9:onset=5"], noise_copies=1, duration=10.0)
    out = tmp_path / "ds"
    assert run_matrix(out, p, workers=1, report=lambda _: None)["complete"]
    assert run_matrix(out, p, workers=1, report=lambda _: None)["complete"]  # reused as it is
    scenario.write_text('name = "hilly"\ncycle = "udds"\nduration = 10.0\ngrade = 0.02\n')
    with pytest.raises(ConfigError, match=r"nominal run of .*hilly.toml is not the one"):
        run_matrix(out, p, workers=1, report=lambda _: None)  # complete, but of the old grade
    (out / "cases" / f"{p.cases[1].name}.json").unlink()  # as if killed before its end
    with pytest.raises(ConfigError, match=r"nominal run of .*hilly.toml is not the one"):
        run_matrix(out, p, workers=1, report=lambda _: None)
    assert not (out / "cases" / f"{p.cases[1].name}.json").exists()
