"""``rbs diagnose`` and ``rbs reproduce``: the paper's diagnosis study on data sets made by
``rbs matrix``, and the whole paper in one command. Only their parsers are made at import
(``rbs --help``): the methods and the data sets load when a command runs."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from cosim.errors import ConfigError
from studies.matrix_cli import add_matrix_arguments, matrix_and_detection, worker_count


def add_diagnose_command(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "diagnose",
        help="the diagnosis methods on a data set: Table 4 by 5x2 cross-validation",
        description="With DATASET: 5x2 cross-validation of the paper's four diagnosis methods "
        "(and one beyond it) on a data set made by rbs matrix; prints Table 4 beside the "
        "paper's figures, the paired tests, and writes table4.json, table4.md and a confusion "
        "matrix PNG per method. With --train/--test: fitted on whole data sets, tested on "
        "another (e.g. unseen drive cycles). With --save-model: one method fitted on a whole "
        "data set and saved. With --model: a saved model names the fault of run folders.",
    )
    p.add_argument(
        "dataset",
        nargs="*",
        type=Path,
        metavar="DATASET|RUN",
        help="a data set (or, with --model, run folders)",
    )
    p.add_argument(
        "--methods",
        nargs="+",
        metavar="NAME",
        help="methods by name (default: all; see the printed table for names), or your own: "
        "FILE.py:NAME or package.module:NAME, a scikit-learn estimator or a function of the "
        "data set's layout that returns one",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the 5x2cv splits (default: 0)")
    p.add_argument(
        "--workers",
        type=int,
        metavar="N",
        help="processes the 5x2cv folds run on (default: the number of CPUs)",
    )
    p.add_argument("--out", type=Path, help="report folder (default: DATASET/diagnosis)")
    p.add_argument(
        "--train", nargs="+", type=Path, metavar="DATASET", help="fit on these data sets ..."
    )
    p.add_argument("--test", type=Path, metavar="DATASET", help="... and test on this one")
    p.add_argument(
        "--save-model",
        type=Path,
        metavar="FILE",
        help="fit --methods (one) on DATASET and save it (joblib)",
    )
    p.add_argument("--model", type=Path, metavar="FILE", help="a saved model to apply to RUNs")
    p.set_defaults(func=_diagnose)


def _diagnose(args: argparse.Namespace) -> int:
    from studies.apply import apply_model, save_model
    from studies.report import transfer_study

    workers = worker_count(args.workers)  # refused before the data set is read
    if args.model:
        if not args.dataset:
            raise ConfigError("--model: name the run folders to diagnose")
        for run in args.dataset:
            print(apply_model(args.model, run))
        return 0
    if args.train or args.test:
        if not (args.train and args.test):
            raise ConfigError("--train and --test go together")
        out = args.out or args.test / "diagnosis"
        text, _ = transfer_study(
            [_load(d) for d in args.train], _load(args.test), out, args.methods
        )
        print(text)
        return 0
    if len(args.dataset) != 1:
        raise ConfigError("name one data set (made by rbs matrix)")
    ds = _load(args.dataset[0])
    if args.save_model:
        print(save_model(ds, args.methods, args.save_model))
        return 0
    out = args.out or args.dataset[0] / "diagnosis"
    print(table4_text(ds, out, args.methods, args.seed, workers))
    return 0


def _load(path: Path):
    """A data set, or what is done of one (saying what is missing)."""
    from studies.dataset import load_dataset

    ds = load_dataset(path, partial=True)
    if ds.failed:
        shown = ", ".join(ds.failed[:6]) + (", ..." if len(ds.failed) > 6 else "")
        print(
            f"{path}: {len(ds.failed)} case(s) not done ({shown}): diagnosing the "
            f"{len(ds)} patterns there are",
            file=sys.stderr,
        )
    return ds


def table4_text(ds, out: Path, methods=None, seed: int = 0, workers: int | None = None) -> str:
    """Table 4 of ``ds`` by 5x2cv on ``workers`` processes (default: the CPUs), as printed."""
    from tqdm import tqdm

    from diagnosis.features import layout_of
    from studies.report import pick, table4_study

    workers = worker_count(workers)
    n = len(pick(methods, layout_of(ds))) * 10
    bar = tqdm(total=n, unit="fit", disable=not sys.stderr.isatty(), desc="5x2cv")
    try:
        text, record = table4_study(
            ds, out, methods, seed, lambda *_: bar.update(), workers=workers
        )
    finally:
        bar.close()
    return (
        f"Table 4 on {ds.path} ({len(ds)} patterns, {len(record['classes'])} classes), "
        f"5x2cv in {record['wall_time']:.0f} s:\n{text}\nwrote {out}"
    )


def add_reproduce_command(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "reproduce",
        help="the whole paper: the default matrix, detection scores, then Table 4",
        description="rbs matrix with the paper's defaults (or the options given), then "
        "rbs diagnose on the data set: detection delays, Figs. 13-15, data reduction, Table 4.",
    )
    add_matrix_arguments(p)
    p.set_defaults(func=_reproduce)


def _reproduce(args: argparse.Namespace) -> int:
    started = time.monotonic()
    code, ds = matrix_and_detection(args)
    if code:
        return code
    print(table4_text(ds, args.out / "diagnosis", workers=args.workers))
    print(f"reproduced in {time.monotonic() - started:.0f} s")
    return 0
