"""What a tick costs against the plant's own step, the timed bus against the ideal one and a
matrix case against a bare run (`benchmarks/tick.py`, over --seconds); then the real-time
factor of the closed loop (simulated seconds per wall second) on each backend, with and
without trace files, measured in one run; then where the in-process time goes.

Usage: python benchmarks/closed_loop.py [--seconds 1400] [--multi-seconds 300] [--repeat 3]
                                        [--silkit-seconds 200]

The multi-process backends are timed over a shorter stretch (their start-up of eight
processes is excluded by timing two lengths, the best of --repeat each, and taking the
difference): udp_multicast, and Vector SIL Kit in each grouping of the nodes into participants
(`--participants`: all, the default; plant+driver,ecus; each), the best of one run each over
--silkit-seconds, beside udp_multicast over the same.
Every backend carries the frames at once here (the ideal bus, bitrate none), as the
multi-process ones always do; benchmarks/timed_bus.py measures the timed bus against it.
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import tempfile
import time
from pathlib import Path

import tick

from cosim.bus import BusSpec
from scenarios.run import run
from scenarios.scenario import load_scenario

#: Where a function's own time is billed, by the file it lives in.
CATEGORIES = {
    "FMU": ("fmpy", "plant/instance.py"),
    "codec": ("<string>", "cosim/codec.py"),
    "bus": ("cosim/localbus.py", "cosim/lockstep.py", "can/message.py", "can/bus.py"),
    "ECU and plant-node logic": ("ecus/", "plant/node.py", "scenarios/cycles.py"),
    "logging (recorder, traces)": ("cosim/recorder.py", "can/io/"),
    "node runtime": ("cosim/runtime.py", "cosim/frames.py"),
}


def timed(scenario, bus: BusSpec, trace: bool, repeat: int = 1, **how) -> float:
    """Wall time of a run: the best of ``repeat`` (the machine's noise only adds time)."""
    best = float("inf")
    for _ in range(repeat):
        with tempfile.TemporaryDirectory() as out:
            start = time.perf_counter()
            run(scenario, Path(out), bus, trace=trace, **how)
            best = min(best, time.perf_counter() - start)
    return best


def started(scenario, seconds: float, bus: BusSpec, trace: bool, repeat: int, **how) -> float:
    """The real-time factor once started: two lengths timed, their difference."""
    short = timed(scenario.replace(duration=seconds / 4), bus, trace, repeat, **how)
    long_ = timed(scenario.replace(duration=seconds), bus, trace, repeat, **how)
    return 0.75 * seconds / (long_ - short)


def shares(scenario) -> dict[str, float]:
    profile = cProfile.Profile()
    with tempfile.TemporaryDirectory() as out:
        profile.runcall(run, scenario, Path(out), BusSpec("rbs_local", bitrate=None))
    stats = pstats.Stats(profile).stats  # type: ignore[attr-defined]
    total = sum(v[2] for v in stats.values())
    billed = dict.fromkeys(CATEGORIES, 0.0)
    for (filename, _, _), (_, _, tottime, _, _) in stats.items():
        for name, markers in CATEGORIES.items():
            if any(m in filename for m in markers):
                billed[name] += tottime
                break
    billed["other"] = total - sum(billed.values())
    return {k: v / total for k, v in billed.items()}


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--seconds", type=float, default=1400.0, help="in-process run length")
    parser.add_argument(
        "--multi-seconds", type=float, default=300.0, help="multi-process run length"
    )
    parser.add_argument(
        "--silkit-seconds", type=float, default=200.0, help="SIL Kit run length (0: none)"
    )
    parser.add_argument(
        "--repeat",
        type=int,
        default=3,
        help="every run is timed this many times, the best kept",
    )
    args = parser.parse_args()
    tick.report(args.seconds, args.repeat)
    base = load_scenario("profile1")
    full = base.replace(duration=args.seconds)
    print(f"Profile 1, {args.seconds:g} s simulated, 10 ms ticks, sensor noise on")
    rows = []
    for interface in ("rbs_local", "virtual"):
        for trace in (False, True):
            seconds = args.seconds if interface == "rbs_local" else min(args.seconds, 120.0)
            bus = BusSpec(interface, bitrate=None)
            wall = timed(base.replace(duration=seconds), bus, trace, args.repeat)
            rows.append((interface, trace, seconds / wall))
    for trace in (False, True):
        rtf = started(base, args.multi_seconds, BusSpec("udp_multicast"), trace, args.repeat)
        rows.append(("udp_multicast", trace, rtf))
    if args.silkit_seconds:
        seconds = args.silkit_seconds
        rows.append(
            ("udp_multicast", False, started(base, seconds, BusSpec("udp_multicast"), False, 1))
        )
        for groups in ("all", "plant+driver,ecus", "each"):
            rtf = started(base, seconds, BusSpec("silkit"), False, 1, participants=groups)
            rows.append((f"silkit {groups}", False, rtf))
    reference = rows[0][2]
    for interface, trace, rtf in rows:
        print(
            f"  {interface:<24} {'with traces' if trace else 'no traces':<12} {rtf:7.1f}x real "
            f"time   ({rtf / reference:.2f} of rbs_local without traces)"
        )
    print("Share of in-process time (rbs_local, no traces; cProfile, 200 s):")
    for name, share in shares(full.replace(duration=min(200.0, args.seconds))).items():
        print(f"  {name:<28} {100 * share:5.1f} %")


if __name__ == "__main__":
    main()
