"""Wall time of the scenario matrix and its scaling with workers, measured in one run.

Usage: python benchmarks/matrix.py [--duration 1400] [--workers 1 2] [--noise-copies 6]

Each worker count makes the whole default matrix (profiles 1 and 2 x 17 cases) afresh in a
temporary folder, with the nominal references already cached (they are made once per
machine); reported: the wall time of each, runs a minute, and the speed-up over the first.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from scenarios.nominal import reference
from scenarios.scenario import load_scenario
from studies.matrix import plan, run_matrix


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument(
        "--duration", type=float, default=1400.0, help="s of each run (default: %(default)s)"
    )
    ap.add_argument(
        "--workers", type=int, nargs="+", default=[1, 2], help="pool sizes (default: 1 2)"
    )
    ap.add_argument(
        "--noise-copies", type=int, default=6, help="of each run (default: %(default)s)"
    )
    args = ap.parse_args()
    p = plan(duration=args.duration, noise_copies=args.noise_copies)
    for profile in dict.fromkeys(c.profile for c in p.cases):
        reference(load_scenario(profile).replace(duration=args.duration))
    print(f"{len(p.cases)} runs of {args.duration:g} s, {p.patterns} patterns")
    first = None
    for workers in args.workers:
        with tempfile.TemporaryDirectory() as out:
            start = time.perf_counter()
            record = run_matrix(Path(out), p, workers, report=lambda _: None)
            wall = time.perf_counter() - start
        assert record["complete"], record["failed"]
        first = first or wall
        print(
            f"  {workers} worker(s): {wall:7.1f} s  ({len(p.cases) / wall * 60:5.1f} runs a "
            f"minute, {first / wall:4.2f}x the first)"
        )


if __name__ == "__main__":
    main()
