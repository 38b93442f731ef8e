"""Cost of one plant step through fmpy: 1400 s at h = 10 ms (140 000 steps), writing every
input and reading every output at each step, as the plant node does.

Prints microseconds per step for three ways of driving the same FMU, measured in one run so
that the ratios hold on a noisy machine:
  doStep only         fmi2DoStep and nothing else: the model's own cost plus one FMI call
  Plant.step          all inputs set, doStep, all outputs read, from preallocated buffers
  fmpy list API       the same through FMU2Slave.setReal/getReal with Python lists

Usage: python benchmarks/fmu_step.py [--seconds 1400] [--step 0.01]
"""

from __future__ import annotations

import argparse
import math
import time

from plant.build import fmu_path
from plant.instance import Plant


def commands(k: int) -> tuple[float, float]:
    phase = 2 * math.pi * k / 3000
    return 0.2 * math.sin(phase), 0.1 * math.cos(phase)


def bench_do_step(fmu, n: int, h: float) -> float:
    with Plant(fmu, step=h) as p:
        f, c = p._fmu, p._fmu.component
        start = time.perf_counter()
        for k in range(n):
            f.fmi2DoStep(c, k * h, h, 1)
        return time.perf_counter() - start


def bench_plant_step(fmu, n: int, h: float) -> float:
    with Plant(fmu, step=h) as p:
        real = p._inputs["Real"][1].array
        i1, i2 = p.input_names.index("motor1_cmd"), p.input_names.index("motor2_cmd")
        y = p.outputs()
        speed = p.output_index("vehicle_speed")
        start = time.perf_counter()
        for k in range(n):
            real[i1], real[i2] = commands(k)
            p.step()
            y[speed]
        return time.perf_counter() - start


def bench_list_api(fmu, n: int, h: float) -> float:
    with Plant(fmu, step=h) as p:
        f = p._fmu
        md = {v.name: v for v in p.model.modelVariables}
        ins = {t: [md[n].valueReference for n in names] for t, (names, _) in p._inputs.items()}
        outs = {t: [md[n].valueReference for n in names] for t, (names, _) in p._outputs.items()}
        values = {t: b.array.tolist() for t, (_, b) in p._inputs.items()}
        i1 = p._inputs["Real"][0].index("motor1_cmd")
        i2 = p._inputs["Real"][0].index("motor2_cmd")
        start = time.perf_counter()
        for k in range(n):
            values["Real"][i1], values["Real"][i2] = commands(k)
            f.setReal(ins["Real"], values["Real"])
            f.setInteger(ins["Integer"], values["Integer"])
            f.setBoolean(ins["Boolean"], values["Boolean"])
            f.doStep(k * h, h)
            f.getReal(outs["Real"])
            f.getBoolean(outs["Boolean"])
        return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--seconds", type=float, default=1400.0, help="simulated time (default 1400)"
    )
    parser.add_argument(
        "--step", type=float, default=0.01, help="communication step (default 0.01)"
    )
    args = parser.parse_args()
    fmu = fmu_path()
    n = int(round(args.seconds / args.step))
    with Plant(fmu) as p:
        n_in, n_out = len(p.input_names), len(p.output_names)
    print(
        f"{fmu.name}: {n} steps of {args.step * 1e3:g} ms, "
        f"{n_in} inputs and {n_out} outputs per step"
    )
    results = {}
    for name, fn in (
        ("doStep only", bench_do_step),
        ("Plant.step", bench_plant_step),
        ("fmpy list API", bench_list_api),
    ):
        results[name] = fn(fmu, n, args.step) / n * 1e6
    base = results["doStep only"]
    for name, us in results.items():
        print(
            f"  {name:<14} {us:7.2f} us/step   {us / base:5.2f}x doStep   "
            f"{args.step * 1e6 / us:8.0f}x real time"
        )


if __name__ == "__main__":
    main()
