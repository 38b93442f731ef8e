"""What one 10 ms tick of the closed loop costs against the plant's own step, measured in one
run so that the ratios hold on a noisy machine.

Prints, in microseconds per tick (each the best of --repeat, set-up excluded by timing two
lengths and taking the difference):
  doStep only       fmi2DoStep through fmpy and nothing else: the model's own cost
  ideal bus         a whole tick in process: six ECUs, the driver, the plant node, the bus
  timed bus         the same at 500 kbit/s, arbitration and bit timing per frame
  F2, bare          the ideal bus with a fault (F2, a sensor bias), nothing else
  F2, matrix case   the same with the bus monitor, as `rbs matrix` runs a case
and the three ratios: a tick against doStep, timed against ideal, the case against the bare
run of its scenario. `benchmarks/closed_loop.py` prints them first. ``--pure`` runs without
the compiled helpers (``RBS_PURE_PYTHON=1``), the code every helper must equal.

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


def report(seconds: float, repeat: int, pure: bool = False) -> dict[str, float]:
    """Measures and prints the figures (microseconds per tick) and the ratios."""
    from cosim.bus import BusSpec
    from cosim.codec import load_file
    from diagnosis.online.monitor import BusMonitor
    from scenarios.nominal import rate_thresholds
    from scenarios.scenario import load_scenario

    base = load_scenario("profile1")
    faulty = base.replace(faults=["F2:onset=30"])
    thresholds = rate_thresholds(base, None)
    db = load_file(base.dbc)

    def ideal_bus() -> dict:
        return {"bus": BusSpec(bitrate=None)}

    def matrix_case() -> dict:  # a fresh monitor each run, as each case has
        monitor = BusMonitor(db, thresholds, bitrate=None, heard=False)
        return {"bus": BusSpec(bitrate=None), "observers": [monitor]}

    us = {
        "doStep only": do_step(round(0.75 * seconds / base.dt), repeat),
        "ideal bus": per_tick(base, seconds, repeat, ideal_bus),
        "timed bus": per_tick(base, seconds, repeat, lambda: {"bus": BusSpec()}),
        "F2, bare": per_tick(faulty, seconds, repeat, ideal_bus),
        "F2, matrix case": per_tick(faulty, seconds, repeat, matrix_case),
    }
    print(
        f"Profile 1, {seconds:g} s, 10 ms ticks, best of {repeat}{', pure Python' if pure else ''}"
    )
    for name, value in us.items():
        print(f"  {name:<16} {value:8.1f} us per tick")
    ratios = {
        "a tick / doStep": us["ideal bus"] / us["doStep only"],
        "timed / ideal": us["timed bus"] / us["ideal bus"],
        "matrix case / bare": us["F2, matrix case"] / us["F2, bare"],
    }
    for name, value in ratios.items():
        print(f"  {name:<24} {value:6.2f}")
    return {**us, **ratios}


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
    report(args.seconds, args.repeat, args.pure)


if __name__ == "__main__":
    main()
