"""The capture: eight scenarios run through `rbs run`, and the SHA-256 of every file each
writes but its manifest (which holds wall times and versions), an ASC trace but for
its first line (the wall-clock date). Run it before and after a
change to the kernel, the nodes or the codec: the same lines mean the same bytes.

The eight cover both buses (the timed one at 500 kbit/s and the ideal one), noise in the
loop, every trace format, the bus monitor and the residual tests, and each kind of fault
mechanism: a sensor bias (F2), a parameter changed in the running FMU (F8), message loss
(F9), burst loss (F11), a babbling idiot that floods the bus (F12) and stale data (F16).

Usage: python benchmarks/capture.py [--seconds 60] [--out runs/capture] [--against FILE]

With --against, the lines are compared with a file of an earlier capture, and the script
exits 1 naming every file that differs. The monitor's thresholds are learned into the cache
first (`rbs run --monitor` does that on a cold cache).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

from cosim.traces import digest

#: name: the arguments of `rbs run` after the scenario
SCENARIOS = {
    "p1-nominal-timed": ["profile1", "--trace", "blf,asc,log"],
    "p2-nominal-ideal": ["profile2", "--bitrate", "none", "--trace", "blf"],
    "p1-F2-ideal": ["profile1", "--bitrate", "none", "--fault", "F2:onset=20", "--trace", "blf"],
    "p1-F8-timed": ["profile1", "--fault", "F8:onset=20"],
    "p2-F9-timed": ["profile2", "--fault", "F9:onset=20", "--trace", "blf"],
    "p2-F11-ideal": ["profile2", "--bitrate", "none", "--fault", "F11:onset=20", "--trace", "asc"],
    "p2-F12-flood": ["profile2", "--fault", "F12:onset=20,rate=4000", "--trace", "blf"],
    "p1-F16-timed": ["profile1", "--fault", "F16:onset=20", "--trace", "log"],
}


def capture(out: Path, seconds: float) -> list[str]:
    """Runs every scenario into ``out/NAME`` and returns a line per file: hash, name."""
    lines = []
    for name, args in SCENARIOS.items():
        folder = out / name
        argv = [sys.executable, "-m", "cosim.cli", "run", *args, "--duration", str(seconds)]
        argv += ["--monitor", "--out", str(folder)]
        print(f"{name}: rbs run {' '.join(args)}", file=sys.stderr, flush=True)
        subprocess.run(argv, check=True, stdout=subprocess.DEVNULL)
        for path in sorted(folder.iterdir()):
            if path.name != "manifest.json":
                lines.append(f"{digest(path)}  {name}/{path.name}")
    return lines


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--seconds", type=float, default=60.0, help="each run's length")
    parser.add_argument("--out", type=Path, default=Path("runs/capture"), help="where the runs go")
    parser.add_argument(
        "--against", type=Path, metavar="FILE", help="an earlier capture's lines to compare"
    )
    args = parser.parse_args()
    lines = capture(args.out, args.seconds)
    print("\n".join(lines))
    if args.against is None:
        return 0
    before = set(args.against.read_text().split("\n")) - {""}
    differ = sorted({line.split()[1] for line in set(lines) ^ before})
    for name in differ:
        print(f"differs: {name}", file=sys.stderr)
    print(f"{len(lines)} files, {len(differ)} differ", file=sys.stderr)
    return 1 if differ else 0


if __name__ == "__main__":
    sys.exit(main())
