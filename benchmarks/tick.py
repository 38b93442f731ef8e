"""What one 10 ms tick of the closed loop costs against the plant's own step, measured in one
run so that the ratios hold on a noisy machine.

Prints, in microseconds per tick (each the best of --repeat, set-up excluded by timing two
lengths and taking the difference):
  doStep only       fmi2DoStep through fmpy and nothing else: the model's own cost
  ideal bus         a whole tick in process: six ECUs, the driver, the plant node, the bus
  timed bus         the same at 500 kbit/s, arbitration and bit timing per frame
  matrix case       the ideal bus with a fault (F2) and the bus monitor, as a matrix case
and the three ratios: a tick against doStep, timed against ideal, the case against a bare
run. ``--pure`` runs without the compiled helpers (``RBS_PURE_PYTHON=1``), the code every
helper must equal.

Usage: python benchmarks/tick.py [--seconds 300] [--repeat 3] [--pure]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path


def best(repeat: int, fn) -> float:
    """The least wall time of ``repeat`` calls (the machine's noise only adds time)."""
    out = float("inf")
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        out = min(out, time.perf_counter() - start)
    return out


def per_tick(scenario, seconds: float, repeat: int, options) -> float:
    """Microseconds per tick of ``scenario`` run for ``seconds``, set-up excluded;
    ``options()`` gives each run's keyword arguments of `scenarios.run.run`."""
    from scenarios.run import run

    def one(length: float):
        def go():
            with tempfile.TemporaryDirectory() as out:
                run(scenario.replace(duration=length), Path(out), **options())

        return best(repeat, go)

    ticks = round(0.75 * seconds / scenario.dt)
    return 1e6 * (one(seconds) - one(seconds / 4)) / ticks


def do_step(n: int, repeat: int) -> float:
    """Microseconds of one fmi2DoStep through fmpy's wrapper."""
    from plant.instance import Plant

    def go():
        with Plant(step=0.01) as p:
            f, c = p._fmu, p._fmu.component
            for k in range(n):
                f.fmi2DoStep(c, k * 0.01, 0.01, 1)

    return 1e6 * best(repeat, go) / n


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--seconds", type=float, default=300.0, help="the longer run's length")
    parser.add_argument("--repeat", type=int, default=3, help="runs per figure, the best kept")
    parser.add_argument("--pure", action="store_true", help="without the compiled helpers")
    args = parser.parse_args()
    if args.pure:
        os.environ["RBS_PURE_PYTHON"] = "1"  # before the kernel is imported

    from cosim.bus import BusSpec
    from cosim.codec import load_file
    from diagnosis.online.monitor import BusMonitor
    from scenarios.nominal import rate_thresholds
    from scenarios.scenario import load_scenario

    base = load_scenario("profile1")
    faulty = base.replace(faults=["F2:onset=30"])
    thresholds = rate_thresholds(base, None)
    db = load_file(base.dbc)

    n = round(0.75 * args.seconds / base.dt)
    step = do_step(n, args.repeat)
    ideal = per_tick(base, args.seconds, args.repeat, lambda: {"bus": BusSpec(bitrate=None)})
    timed = per_tick(base, args.seconds, args.repeat, lambda: {"bus": BusSpec()})

    def matrix_case() -> dict:  # a fresh monitor each run, as each case has
        monitor = BusMonitor(db, thresholds, bitrate=None, heard=False)
        return {"bus": BusSpec(bitrate=None), "observers": [monitor]}

    case = per_tick(faulty, args.seconds, args.repeat, matrix_case)
    print(
        f"Profile 1, {args.seconds:g} s, 10 ms ticks, best of {args.repeat}"
        f"{', pure Python' if args.pure else ''}"
    )
    for name, us in (("doStep only", step), ("ideal bus", ideal), ("timed bus", timed)):
        print(f"  {name:<14} {us:8.1f} us per tick")
    print(f"  {'matrix case':<14} {case:8.1f} us per tick")
    print(f"  a tick / doStep          {ideal / step:6.2f}")
    print(f"  timed / ideal            {timed / ideal:6.2f}")
    print(f"  matrix case / ideal      {case / ideal:6.2f}")


if __name__ == "__main__":
    main()
