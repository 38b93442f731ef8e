"""False alarms of the residual tests on hours of nominal driving: every built-in profile's
nominal reference with fresh sensor noise (the data set's kind of pattern), seeds of this
benchmark's own (neither the data set's nor those the thresholds were learned from).

Usage: python benchmarks/false_alarms.py [--hours 10] [--profiles profile1 ... profile4]

The thresholds are each profile's as the data set uses them (`scenarios.nominal`, learned
from 20 noise copies of the reference). The bus monitor's tests see the same frames in every
copy of a run (the noise is on the signals), so they are not counted here: the data set's
nominal runs raise none. Prints, per profile and in all, the hours driven and the alarms of
eq. (26), of the CUSUM, of the coupling test and of any, and the rate per hour.
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from cosim.codec import load_file
from cosim.measurement import noise_copy
from diagnosis.residuals import acceleration, coupling_glr, cusum_over, statistic
from scenarios.nominal import reference, residual_thresholds
from scenarios.scenario import load_scenario
from studies.scoring import residual_alarms, rising_alarms

SEED = 271828  # this benchmark's noise, [SEED, profile, copy]
PROFILES = ("profile1", "profile2", "profile3", "profile4")


def alarms(r: np.ndarray, ref: np.ndarray, th, accel: np.ndarray) -> tuple[int, ...]:
    """Alarms of eq. (26), of the CUSUM, of the coupling test, and of any (their sum)."""
    names = range(r.shape[1])
    a = residual_alarms(statistic(r, ref), th.sums, 1.0, names)
    b = rising_alarms(cusum_over(r, ref, th.cusum), 1.0, names, "cusum")
    c = rising_alarms(coupling_glr(r, ref, accel) > th.coupling, 1.0, names, "coupling")
    return len(a), len(b), len(c), len(a) + len(b) + len(c)


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--hours", type=float, default=10.0, help="in all (default: 10)")
    ap.add_argument(
        "--profiles",
        nargs="+",
        default=list(PROFILES),
        help="scenarios (default: the four built-in profiles)",
    )
    args = ap.parse_args()
    total = np.zeros(4)
    hours = 0.0
    print(
        f"{'profile':<10}{'hours':>7}{'copies':>8}{'eq. (26)':>10}{'CUSUM':>8}{'GLR':>8}{'any':>8}"
    )
    for i, name in enumerate(args.profiles):
        scenario = load_scenario(name)
        ref, th = reference(scenario), residual_thresholds(scenario)
        names = [n for _, n, _ in load_file(scenario.dbc).monitored_signals()]
        accel = acceleration(ref, names)
        length = len(ref) * 0.1 / 3600
        copies = math.ceil(args.hours / len(args.profiles) / length)
        found = np.zeros(4)
        for c in range(copies):
            x = noise_copy(ref, np.random.default_rng([SEED, i, c]))
            found += alarms(x - ref, ref, th, accel)
        total += found
        hours += copies * length
        print(
            f"{name:<10}{copies * length:>7.2f}{copies:>8}" + "".join(f"{v:>8.0f}" for v in found)
        )
    rates = "".join(f"{v / hours:>8.3f}" for v in total)
    print(f"{'all':<10}{hours:>7.2f}{'':>8}" + "".join(f"{v:>8.0f}" for v in total))
    print(f"{'per hour':<25}{rates}")


if __name__ == "__main__":
    main()
