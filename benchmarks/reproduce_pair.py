"""`rbs reproduce` of two commits from fresh clones, timed in turn on this machine: the
ratio, and whether both made the same bytes.

Usage: python benchmarks/reproduce_pair.py BEFORE [AFTER] [--order ABA] [--log FILE]

Each run is a fresh clone of this repository at its commit, in a temporary folder, with an
empty cache (``RBS_CACHE_DIR``: the FMU, the compiled helpers, the references and the
thresholds are all made anew, as on a fresh machine), run by this Python: ``python -m
cosim.cli reproduce``. ``--order`` says which runs, in turn (A: BEFORE, B: AFTER, default
HEAD); the default, B A B, times the slower one between two of the other, since this kind of
machine's pace drifts. Reported: each run's total, its matrix, what comes after it and its
5x2cv, the ratios B / A, and the checks of the bytes: the sha256 of the data set's arrays
(X, rates, counters, label, reference), ``detection.json``, and every method's accuracy,
std and folds in ``table4.json`` (which also holds timings, so is not compared whole).
Every output line of every run goes to ``--log`` with the seconds since its start.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
ARRAYS = ("X", "rates", "counters", "label", "reference")
SAID = {"matrix": r"matrix done in ([\d.]+) s", "cv": r"5x2cv in ([\d.]+) s"}


def run(commit: str, log) -> dict:
    """One fresh clone's ``rbs reproduce``: its times and what its bytes hash to."""
    with tempfile.TemporaryDirectory(prefix="rbs-pair-") as tmp:
        clone = Path(tmp) / "p"
        subprocess.run(["git", "clone", "-q", str(ROOT), str(clone)], check=True)
        subprocess.run(["git", "-C", str(clone), "checkout", "-q", commit], check=True)
        env = {**os.environ, "RBS_CACHE_DIR": str(Path(tmp) / "cache"), "MPLBACKEND": "Agg"}
        log.write(f"== {commit}\n")
        began, found = time.perf_counter(), {}
        with subprocess.Popen(
            [sys.executable, "-m", "cosim.cli", "reproduce"],
            cwd=clone,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        ) as proc:
            for line in proc.stdout:
                log.write(f"{time.perf_counter() - began:7.1f} {line}")
                for key, pattern in SAID.items():
                    if m := re.search(pattern, line):
                        found[key] = float(m.group(1))
        found["total"] = time.perf_counter() - began
        if proc.returncode != 0:
            raise SystemExit(f"{commit}: rbs reproduce exited {proc.returncode} (see the log)")
        found["bytes"] = fingerprint(clone / "runs" / "paper")
    return found


def fingerprint(out: Path) -> dict:
    """What must be the same in two runs: the arrays' sha256, the detection table, and each
    method's accuracy, std and folds in Table 4."""
    import numpy as np
    import zarr

    group = zarr.open_group(str(out / "dataset.zarr"), mode="r")
    found = {a: hashlib.sha256(np.asarray(group[a][:]).tobytes()).hexdigest() for a in ARRAYS}
    found["detection.json"] = hashlib.sha256((out / "detection.json").read_bytes()).hexdigest()
    table = json.loads((out / "diagnosis" / "table4.json").read_text())
    kept = {
        n: {k: m.get(k) for k in ("accuracy", "std", "folds")} for n, m in table["methods"].items()
    }
    found["table4"] = hashlib.sha256(json.dumps(kept, sort_keys=True).encode()).hexdigest()
    return found


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("before", metavar="BEFORE", help="the commit to compare with (A)")
    ap.add_argument("after", metavar="AFTER", nargs="?", default="HEAD", help="B (default: HEAD)")
    ap.add_argument("--order", default="BAB", help="the runs in turn (default: %(default)s)")
    ap.add_argument(
        "--log",
        type=Path,
        default=Path(tempfile.gettempdir()) / "reproduce_pair.log",
        help="every output line of every run (default: %(default)s)",
    )
    args = ap.parse_args()
    if not args.order or set(args.order) - {"A", "B"}:
        raise SystemExit(f"--order {args.order!r}: a string of A and B, e.g. BAB")
    commits = {}
    for key, rev in (("A", args.before), ("B", args.after)):
        done = subprocess.run(
            ["git", "-C", str(ROOT), "rev-parse", "--verify", f"{rev}^{{commit}}"],
            capture_output=True,
            text=True,
        )
        if done.returncode != 0:
            raise SystemExit(f"{rev}: not a commit of this repository")
        commits[key] = done.stdout.strip()
    runs = []
    with args.log.open("w") as log:
        for key in args.order:
            print(f"{key} {commits[key][:7]}: rbs reproduce on a fresh clone ...", flush=True)
            runs.append((key, run(commits[key], log)))
            log.flush()
    report(runs, commits)
    print(f"every line: {args.log}")


def report(runs: list[tuple[str, dict]], commits: dict) -> None:
    print(f"{'run':<12}{'total':>9}{'matrix':>9}{'after it':>10}{'5x2cv':>8}")
    for key, r in runs:
        after = r["total"] - r.get("matrix", 0.0)
        print(
            f"{key} {commits[key][:7]:<10}{r['total']:8.1f}s{r.get('matrix', 0):8.1f}s"
            f"{after:9.1f}s{r.get('cv', 0):7.0f}s"
        )
    mean = {k: [r for key, r in runs if key == k] for k in "AB"}
    if mean["A"] and mean["B"]:
        for what in ("total", "matrix"):
            a = sum(r.get(what, 0) for r in mean["A"]) / len(mean["A"])
            b = [r.get(what, 0) / a for r in mean["B"]] if a else []
            print(f"B / A, {what}: " + ", ".join(f"{x:.3f}" for x in b))
    prints = {json.dumps(r["bytes"], sort_keys=True) for _, r in runs}
    print("the same bytes in every run" if len(prints) == 1 else "THE BYTES DIFFER between runs")
    for name, value in runs[0][1]["bytes"].items():
        print(f"  {name:<15} {value[:16]}")


if __name__ == "__main__":
    main()
