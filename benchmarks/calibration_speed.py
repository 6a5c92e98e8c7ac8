"""Speed of ``frictwin calibrate``: one fit of 3 parameters to 20 s of 1 ms data (target: < 10 s).

The fit is the shipped same-model calibration (data/calibrations/pendulum-sines.toml: our
Pendulum against its own data with encoder noise), with theta1, theta2, vartheta fitted and the
initial angle taken from the data, so exactly 3 parameters; ``--estimate-initial`` fits the
initial angle too (4). Printed: wall time of the fit, least_squares' nfev and njev, the
simulations run (each 20,000 steps on one FMU instance, reset in between), seconds per
simulation and microseconds per step, and the recovered parameters against the truth.

    .venv/bin/python -m benchmarks.calibration_speed [--repeat 3] [--estimate-initial]
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import sys
import time

from orchestrator.calibration import data, definition, fit, simulator
from orchestrator.studies.prepare import ensure_log

TRUTH = {"theta1": 5.317, "theta2": 11.6403, "vartheta": 330.0}
TARGET = 10.0


def once(cal: definition.Calibration) -> dict[str, float]:
    start = time.perf_counter()
    measured = data.read(cal)
    sim = simulator.Simulator(cal)  # load and instantiate: once per fit
    loaded = time.perf_counter()
    try:
        result = fit.fit(cal, measured, sim)
    finally:
        sim.close()
    end = time.perf_counter()
    steps = len(measured.times_ns) - 1
    return {
        "wall": end - start,
        "load": loaded - start,
        "fit": result.wall_seconds,
        "nfev": result.nfev,
        "njev": result.njev,
        "simulations": result.simulations,
        "steps": steps,
        **{k: result.value(k) for k in TRUTH},
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeat", type=int, default=3, help="fits to time (the median is reported)")
    p.add_argument("--estimate-initial", action="store_true", help="fit the initial angle too (4 parameters)")
    args = p.parse_args(argv)
    cal = definition.load("pendulum-sines")
    ensure_log(cal.generate, cal.data)
    cal = dataclasses.replace(cal, estimate_initial=["x1"] if args.estimate_initial else [])
    runs = [once(cal) for _ in range(args.repeat)]
    wall = statistics.median(r["wall"] for r in runs)
    r = min(runs, key=lambda x: abs(x["wall"] - wall))
    per_sim = r["fit"] / r["simulations"]
    n = len(cal.parameters) + len(cal.estimate_initial)
    print(
        f"{n}-parameter fit to {r['steps'] * cal.step:g} s of {cal.step * 1e3:g} ms data "
        f"({r['steps']} steps per simulation), median of {len(runs)}:"
    )
    walls = ", ".join(f"{x['wall']:.2f}" for x in runs)
    print(f"  wall {wall:.2f} s (all: {walls}; reading the data and loading the FMU {r['load']:.2f} s of it)")
    print(
        f"  nfev {r['nfev']}, njev {r['njev']}, {r['simulations']} simulations: {per_sim * 1e3:.0f} ms each, "
        f"{per_sim / r['steps'] * 1e6:.1f} us per step"
    )
    print("  " + ", ".join(f"{k} = {r[k]:.6g} ({100 * (r[k] - v) / v:+.2g} %)" for k, v in TRUTH.items()))
    ok = wall < TARGET
    print(f"  target < {TARGET:g} s: {'met' if ok else 'MISSED'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
