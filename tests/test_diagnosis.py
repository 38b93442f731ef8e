"""The diagnosis methods end to end on a small data set: 5x2cv with every method fitted in
fold, the report files, training on one data set and testing on another, several faults at
once for DMFD, and a saved model naming the fault of a new run folder."""

import json
import subprocess

import numpy as np
import pytest
from support import rbs_cmd

from diagnosis.evaluation import TIMED, Result, cross_validate, paired_tests, splits
from diagnosis.features import layout_of, pattern_matrix
from studies.dataset import load_dataset
from studies.matrix import plan, run_matrix
from studies.report import pick, table4_study, transfer_study

pytestmark = pytest.mark.slow  # each runs the testbed

FAULTS = ["F3", "F7", "F9", "F12", "F14", "F15"]  # faults that show within 100 s
ONSET, DURATION = 20.0, 300.0


def make(out, profiles, faults=FAULTS, copies=4):
    p = plan(profiles, faults, noise_copies=copies, duration=DURATION, onset=ONSET)
    assert run_matrix(out, p, workers=2, report=lambda _: None)["complete"]
    return load_dataset(out)


@pytest.fixture(scope="module")
def both(tmp_path_factory):
    return make(tmp_path_factory.mktemp("both"), ["profile1", "profile2"])


def test_5x2cv_table4_and_its_files(both, tmp_path):
    text, record = table4_study(both, tmp_path)
    acc = {n: m["accuracy"] for n, m in record["methods"].items()}
    assert acc["Signature + SVM"] >= 90, acc
    assert acc["DMFD"] >= 75 and acc["D-matrix (Hamming)"] >= 75, acc
    assert min(acc.values()) > 100 / 7 * 2, acc  # all far above guessing among seven classes
    assert record["classes"] == ["nominal", "F3", "F7", "F9", "F12", "F14", "F15"]
    assert all(len(m["folds"]) == 10 for m in record["methods"].values())
    assert "95.7 +- 0.6" in text  # the paper's figure beside ours
    assert json.loads((tmp_path / "table4.json").read_text())["patterns"] == len(both)
    assert "| DMFD |" in (tmp_path / "table4.md").read_text()
    assert len(list(tmp_path.glob("confusion-*.png"))) == len(acc)
    curve = json.loads((tmp_path / "a_curve.json").read_text())
    assert curve["A"] == list(range(1, 17)) and set(curve["methods"]) >= {"MPLS + SVM"}
    assert curve["methods"]["MPLS + SVM"]["accuracy"][3] == acc["MPLS + SVM"]  # A = 4: Table 4's
    assert "[leaky]" in text and (tmp_path / "a_curve.png").read_bytes()[:4] == b"\x89PNG"


def test_the_folds_side_by_side_and_shared_give_what_one_after_the_other_gives(both):
    """Two workers, the methods sharing what they compute of each half (`diagnosis.memo`)
    but in the timed folds: the same as one worker with every fold timed, nothing shared of
    a test half."""
    P, y = pattern_matrix(both), both.label.astype(int)
    names = ["D-matrix (Hamming)", "DMFD", "Signature + SVM"]
    candidates, folds, classes = pick(names, layout_of(both)), splits(y), np.unique(y)
    seen = []
    one = cross_validate(P, y, candidates, folds, classes, workers=1, timed=10)
    two = cross_validate(P, y, candidates, folds, classes, lambda *a: seen.append(a), workers=2)
    for name in names:
        assert one[name].accuracy == two[name].accuracy, name
        assert np.array_equal(one[name].confusion, two[name].confusion), name
        assert len(one[name].test_time) == 10 and min(one[name].test_time) > 0
        assert len(two[name].test_time) == TIMED and min(two[name].test_time) > 0
    assert sorted(seen) == sorted((n, f) for n in names for f in range(10))


def test_folds_are_stratified_halves_shared_by_every_method():
    y = np.repeat(np.arange(7), 8)
    folds = splits(y)
    assert len(folds) == 10
    again = splits(y)
    for (a1, b1), (a2, b2) in zip(folds, again, strict=True):
        assert np.array_equal(a1, a2) and np.array_equal(b1, b2)
    for train, test in folds:
        assert sorted(np.concatenate([train, test])) == list(range(len(y)))
        assert (np.bincount(y[train]) == 4).all()


def test_the_5x2cv_tests_match_their_definitions():
    a, b = Result(), Result()
    a.accuracy = [0.9, 0.8, 0.85, 0.9, 0.95, 0.9, 0.8, 0.85, 0.9, 0.9]
    b.accuracy = [0.8, 0.8, 0.80, 0.85, 0.9, 0.8, 0.8, 0.80, 0.85, 0.9]
    p = (np.array(a.accuracy) - b.accuracy).reshape(5, 2)
    s2 = ((p - p.mean(axis=1, keepdims=True)) ** 2).sum(axis=1)
    t = paired_tests(a, b)
    assert t["t"] == pytest.approx(p[0, 0] / np.sqrt(s2.mean()), abs=1e-3)
    assert t["f"] == pytest.approx((p**2).sum() / (2 * s2.sum()), abs=1e-3)


def test_trained_on_one_drive_cycle_tested_on_another(both, tmp_path_factory):
    unseen = make(tmp_path_factory.mktemp("unseen"), ["profile4"], copies=2)
    out = tmp_path_factory.mktemp("t")
    text, record = transfer_study([both], unseen, out)
    assert record["Signature + SVM"]["accuracy"] >= 85, text
    # the severity of each pattern as the best method names it, against the ledger's 0.1
    sizes = record["severity"]
    assert set(sizes) <= {"F3", "F7", "F14"} and "F3" in sizes, text  # the message faults: none
    assert sizes["F3"]["severity"] == 0.1 and sizes["F3"]["mae"] < 0.02, sizes
    rows = (out / "severity.csv").read_text().splitlines()
    assert rows[0] == "pattern,case,fault,named,severity,estimated" and len(rows) == len(unseen) + 1
    assert any(r.split(",")[2] == "F9" and r.endswith(",,") for r in rows[1:])
    # a case's ledger gone: said in one line, the methods' figures still made
    (unseen.run(len(unseen) - 1) / "faults.json").unlink()
    text, record = transfer_study([both], unseen, out, ["Signature + SVM"])
    assert "severity" not in record and record["Signature + SVM"]["accuracy"] >= 85, text
    assert text.splitlines()[-1].startswith("no severity estimate: ") and "no fault ledger" in text


def test_dmfd_names_both_of_two_simultaneous_faults(both, tmp_path_factory):
    pairs = ["F3+F12:onset=100", "F7+F9:onset=100", "F14+F15:onset=100"]
    two = make(tmp_path_factory.mktemp("pairs"), ["profile2"], pairs, copies=2)
    assert two.fault_sets()[2] == {3, 12}
    text, record = transfer_study([both], two, tmp_path_factory.mktemp("t2"), ["DMFD"])
    assert record["DMFD, several faults"]["all_named"] >= 80, text


def test_a_saved_model_names_the_fault_of_a_new_run(both, tmp_path):
    model = tmp_path / "model.joblib"
    out = subprocess.run(
        rbs_cmd("diagnose", str(both.path), "--save-model", str(model)),
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr
    run = tmp_path / "run"
    subprocess.run(
        rbs_cmd(
            "run",
            "profile2",
            "--no-noise",
            "--duration",
            str(DURATION),
            "--seed",
            "99",
            "--fault",
            f"F7:onset={ONSET}",
            "--monitor",
            "--out",
            str(run),
        ),
        check=True,
        capture_output=True,
        timeout=300,
    )
    named = subprocess.run(
        rbs_cmd("diagnose", "--model", str(model), str(run)),
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert named.returncode == 0, named.stderr
    assert "F7 Vehicle speed sensor fault" in named.stdout
