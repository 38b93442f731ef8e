"""``rbs matrix``: the paper's data set, in parallel, resumable, with detection scores. Only
the parser is made at import (``rbs --help``): the studies, the methods and the testbed load
when the command runs."""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from cosim.errors import ConfigError
from cosim.files import atomic_write
from studies.defaults import NOISE_COPIES, PROFILES

if TYPE_CHECKING:
    from studies.dataset import Dataset


def add_matrix_command(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "matrix",
        help="run the scenario matrix: the paper's data set of residual patterns",
        description="Run every profile x (nominal + every fault) and write the residual tensor "
        "X (patterns x 25 signals x samples) with its labels to DATASET/dataset.zarr, one run "
        "folder per case; each pattern is a noise copy of a run (sensor noise of variance "
        "0.6 % of the signal's square, SNR 22.2 dB). The default is the paper's: profiles 1 "
        "and 2, 17 cases, 1400 s, 6 copies: 204 patterns. Cases run in parallel on a local process "
        "pool, or on a Dask cluster with --scheduler. A killed matrix resumes where it "
        "stopped when run again with the same options. Then the bus monitor is scored "
        "against the fault ledger and the detection figures are drawn.",
    )
    add_matrix_arguments(p)
    p.set_defaults(func=run_matrix_command)


#: Where `rbs matrix` and `rbs reproduce` write by default: one folder for the paper's data set.
DEFAULT_OUT = Path("runs/paper")


def add_matrix_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--out",
        type=Path,
        default=DEFAULT_OUT,
        metavar="DATASET",
        help=f"the data set folder (default: {DEFAULT_OUT})",
    )
    p.add_argument(
        "--profiles",
        nargs="+",
        default=list(PROFILES),
        metavar="SCENARIO",
        help="scenarios (built-in names or TOML paths) (default: profile1 profile2)",
    )
    p.add_argument(
        "--faults",
        nargs="+",
        metavar="FAULT",
        help="faults NAME[:param=value,...] (default: every fault of Table 2)",
    )
    p.add_argument(
        "--random-pairs",
        type=int,
        metavar="N",
        help="instead of --faults: N distinct pairs of faults at once, the second from 400 s",
    )
    p.add_argument(
        "--noise-copies",
        type=int,
        default=NOISE_COPIES,
        metavar="N",
        help=f"noise copies of each run (default: {NOISE_COPIES})",
    )
    _fault_arguments(p)
    p.add_argument("--seed", type=int, default=0, help="base of every case's seed (default: 0)")
    p.add_argument(
        "--workers",
        type=int,
        default=None,
        metavar="N",
        help="local worker processes (default: the number of CPUs)",
    )
    p.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="a Dask scheduler, e.g. tcp://HOST:8786, to run the cases on "
        "(the data set folder must be shared by its workers)",
    )
    p.add_argument("--trace", action="store_true", help="also write every run's bus traces")
    p.add_argument(
        "--bus",
        choices=("rbs_local", "silkit"),
        default="rbs_local",
        help="where each case runs: in its worker's process on the ideal bus (rbs_local, the "
        "default), or on Vector SIL Kit, each case a run of its own registry and participant "
        "processes (the same data set, bit for bit; `rbs silkit install` first)",
    )


def _fault_arguments(p: argparse.ArgumentParser) -> None:
    """The matrix-wide settings of every fault and run."""
    p.add_argument(
        "--duration", type=float, metavar="S", help="seconds of each run (default: the scenario's)"
    )
    p.add_argument(
        "--severity",
        type=float,
        metavar="DELTA",
        help="severity of every fault that does not set its own (default: 0.1)",
    )
    p.add_argument(
        "--onset",
        type=float,
        metavar="S",
        help="onset of every fault that does not set its own (default: the fault's)",
    )


def worker_count(workers: int | None) -> int:
    """``--workers`` as given, or the number of CPUs; refused below 1."""
    workers = (os.cpu_count() or 1) if workers is None else workers
    if workers < 1:
        raise ConfigError(f"--workers must be 1 or more, got {workers}")
    return workers


def run_matrix_command(args: argparse.Namespace) -> int:
    return matrix_and_detection(args)[0]


def matrix_and_detection(args: argparse.Namespace) -> tuple[int, Dataset | None]:
    """``rbs matrix``: the data set, then its detection scores; returns the exit code and
    the data set (None where a case failed), read once for whatever comes next."""
    from studies.dataset import load_dataset
    from studies.matrix import fixed_onsets, plan, random_pairs

    faults = random_pairs(args.random_pairs, args.seed) if args.random_pairs else args.faults
    p = plan(
        args.profiles,
        faults,
        args.noise_copies,
        args.duration,
        args.severity,
        args.onset,
        args.seed,
        args.trace,
    )
    workers = worker_count(args.workers)
    if args.bus == "silkit":  # before the first case: one line if there is none
        from cosim.transports.silkit.install import need

        need()
    where = args.scheduler or f"{workers} local worker(s)"
    kept = fixed_onsets(faults) if args.onset is not None else []
    note = f"; {', '.join(kept)} kept at onset 0 (fixed at the start)" if kept else ""
    print(
        f"{len(p.cases)} runs x {p.noise_copies} noise copies = {p.patterns} patterns "
        f"on {where} -> {args.out}{note}"
    )
    record, learned = _matrix(args, p, workers)
    if record["failed"]:
        print(
            f"failed: {', '.join(record['failed'])} (the others are done and can be diagnosed; "
            "rerun the same command to retry these)"
        )
        return 1, None
    print(f"matrix done in {record['wall_time']:.1f} s")
    ds = load_dataset(args.out)
    print(sizes_text(ds))
    detection(ds, args.profiles, args.duration, workers, learned or None)
    return 0, ds


def _matrix(args: argparse.Namespace, p, workers: int) -> tuple[dict, dict]:
    """`run_matrix` of plan ``p`` with a progress bar; returns its record and the residual
    thresholds learned while its last cases ran (empty where they were not)."""
    from tqdm import tqdm  # after the plan: a plan refused costs no more than its checks

    from studies.matrix import run_matrix

    bar = tqdm(total=len(p.cases), unit="run", disable=not sys.stderr.isatty())

    def progress(done: int, total: int) -> None:
        bar.n = done
        bar.refresh()

    learned: dict = {}

    def tail() -> None:  # what the detection needs, made while the last cases run
        try:
            learned.update(thresholds_of(args.profiles, args.duration))
        except Exception:  # noqa: BLE001 - met again, and said, by the detection itself
            learned.clear()
        import matplotlib.pyplot  # noqa: F401 - and what it runs on, loaded meanwhile

        import studies.scoring  # noqa: F401

    try:
        record = run_matrix(
            args.out,
            p,
            workers,
            args.scheduler,
            progress,
            report=lambda text: tqdm.write(text),
            bus=args.bus,
            tail=tail,
        )
    finally:
        bar.close()
    return record, learned


def sizes_text(ds: Dataset) -> str:
    """The data set's size, as the paper gives it, against its reductions."""
    import numpy as np
    import pywt

    from diagnosis.features import LEVEL, WAVELET
    from studies.dataset import ARRAYS

    i, j, k = ds.X.shape
    disk = sum(f.stat().st_size for f in (ds.path / ARRAYS).rglob("*") if f.is_file())
    details = len(pywt.wavedec(np.zeros(k), WAVELET, level=LEVEL)[1])
    return (
        f"X: {i} x {j} x {k} = {i * j * k * 8 / 1e6:.1f} MB as float64 "
        f"({ds.X.nbytes / 1e6:.1f} MB float32 in memory, {disk / 1e6:.1f} MB compressed on "
        f"disk); reduced to 4 MPLS scores a pattern: {i * 4 * 8 / 1e3:.1f} KB; {WAVELET} "
        f"level-{LEVEL} details: {i * j * details * 8 / 1e6:.1f} MB"
    )


def thresholds_of(profiles: list[str], duration: float | None) -> dict:
    """The residual tests' thresholds of each profile at the data set's ``duration``."""
    from scenarios.nominal import residual_thresholds
    from scenarios.scenario import load_scenario

    found = {}
    for spec in profiles:
        s = load_scenario(spec)
        found[spec] = residual_thresholds(s.replace(duration=duration or s.duration))
    return found


def detection(
    ds: Dataset, profiles: list[str], duration: float | None, workers: int = 1, thresholds=None
) -> None:
    """The bus monitor scored against the fault ledger (detection.json), the patterns on
    ``workers`` processes, and Figs. 13-15; ``thresholds``: `thresholds_of` the profiles,
    where learned already."""
    from studies.figures import figures
    from studies.scoring import score, summary, table

    thresholds = thresholds or thresholds_of(profiles, duration)
    drawn: list[Path] = []  # the figures, drawn here while the workers score

    def draw() -> None:
        drawn.extend(figures(ds, thresholds, ds.path / "figures"))

    summ = summary(score(ds, thresholds, workers, draw))
    print(table(summ))
    with atomic_write(ds.path / "detection.json") as f:
        json.dump(summ, f, indent=1)
    for path in drawn:
        print(f"wrote {path}")
