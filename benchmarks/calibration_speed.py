"""Speed of ``frictwin calibrate``: one fit of 3 parameters to 20 s of 1 ms data (target: < 10 s),
and the time of one evaluation against the same scenario through the master.

The fit is the shipped same-model calibration (data/calibrations/pendulum-sines.toml: our
Pendulum against its own data with encoder noise), with theta1, theta2, vartheta fitted and the
initial angle taken from the data, so exactly 3 parameters; ``--estimate-initial`` fits the
initial angle too (4). Printed: wall time of the fit, least_squares' nfev and njev, the
simulations run (each 20,000 steps on one FMU instance, reset in between), seconds per
simulation and microseconds per step, and the recovered parameters against the truth.

Then, in the same process and interleaved, ``--evaluations`` evaluations (``Simulator.run``, new
parameter values each time, as a fit's) against the baseline: the same model driven by the
data's log through an input table, run by the master with a reuse session and a ``MemoryLog``
(what a sweep does per run), the same values; the medians and their ratio, and the check that
both give the same outputs bit for bit.

``--calibration NAME`` times another shipped calibration's fit and evaluations.

    .venv/bin/python -m benchmarks.calibration_speed [--repeat 3] [--evaluations 20] [--estimate-initial]
        [--calibration NAME]
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import sys
import time

import numpy as np

from orchestrator.calibration import data, definition, fit, simulator
from orchestrator.cosim.run import master
from orchestrator.cosim.run import scenario as sc
from orchestrator.cosim.run.reuse import Session
from orchestrator.logs.memory_log import MemoryLog
from orchestrator.studies.prepare import ensure_log

TRUTH = {"theta1": 5.317, "theta2": 11.6403, "vartheta": 330.0}
SAME_MODEL = "pendulum-sines"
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
        **{k: result.value(k) for k in TRUTH if k in result.names},
    }


def baseline(cal: definition.Calibration, measured: data.Measured) -> sc.Scenario:
    """The calibrated model driven by the data's log through input tables (the twin's form)."""
    tables = {
        f"data_{c.partition('.')[0]}": {"table": str(cal.data), "topic": f"/{c.partition('.')[0]}"}
        for c in cal.inputs.values()
    }
    return sc.from_dict(
        {
            "name": f"{cal.name}-baseline",
            "start_time": measured.times_ns[0] / data.NS,
            "stop_time": measured.times_ns[-1] / data.NS,
            "step": cal.step,
            "connections": [f"data_{c} -> plant.{i}" for i, c in cal.inputs.items()],
            "instances": {"plant": {"model": cal.model, "parameters": {}}, **tables},
            "record": {"plant": [o.name for o in cal.outputs]},
        },
        path=None,
    )


def start_values(cal: definition.Calibration, measured: data.Measured, sim: simulator.Simulator) -> dict[str, float]:
    """The parameters of an evaluation at the start values (the initial states from the data)."""
    values = {p.name: p.start for p in cal.parameters}
    return values | {sim.initial[s]: float(v) for s, v in measured.initial.items()}


def evaluations(cal: definition.Calibration, count: int) -> dict[str, float]:
    """Median seconds of an evaluation and of the baseline's master run, interleaved, same values."""
    measured = data.read(cal)
    start_ns = int(measured.times_ns[0])
    scenario = baseline(cal, measured)
    sim, session = simulator.Simulator(cal), Session()
    start = start_values(cal, measured, sim)
    times: dict[str, list[float]] = {"evaluation": [], "master": []}
    try:
        for i in range(count + 1):  # the first of each warms up
            values = {k: v * (1 + 1e-6 * i) for k, v in start.items()}  # new values each time, as a fit's
            t0 = time.perf_counter()
            y = sim.run(values, measured.inputs, start_ns)
            t1 = time.perf_counter()
            scenario.instances["plant"].parameters = {**cal.fixed, **values}
            memory = MemoryLog()
            result = master.run(scenario, [memory], session=session)
            t2 = time.perf_counter()
            assert result.completed, result.message
            fields = memory.log().topics["/plant"].fields
            if not np.array_equal(y, np.column_stack([fields[o.name] for o in cal.outputs])):
                raise SystemExit(f"evaluation {i}: the evaluation's outputs differ from the master's")
            if i:
                times["evaluation"].append(t1 - t0)
                times["master"].append(t2 - t1)
    finally:
        sim.close()
        session.close()
    return {k: statistics.median(v) for k, v in times.items()} | {"steps": len(measured.times_ns) - 1}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeat", type=int, default=3, help="fits to time (the median is reported; 0: none)")
    p.add_argument("--evaluations", type=int, default=20, help="evaluations timed against the master (median)")
    p.add_argument("--estimate-initial", action="store_true", help="fit the initial angle too (4 parameters)")
    p.add_argument("--calibration", default=SAME_MODEL, help=f"a shipped calibration (default {SAME_MODEL})")
    args = p.parse_args(argv)
    cal = definition.load(args.calibration)
    ensure_log(cal.generate, cal.data)
    if args.calibration == SAME_MODEL:
        cal = dataclasses.replace(cal, estimate_initial=["x1"] if args.estimate_initial else [])
    ok = True
    if args.repeat:
        ok = report_fits(cal, [once(cal) for _ in range(args.repeat)], args.calibration == SAME_MODEL)
    e = evaluations(cal, args.evaluations)
    us = {k: e[k] / e["steps"] * 1e6 for k in ("evaluation", "master")}
    print(
        f"{cal.name}: one evaluation {e['evaluation'] * 1e3:.2f} ms ({us['evaluation']:.2f} us per step), the same "
        f"run through the master (session, MemoryLog) {e['master'] * 1e3:.2f} ms ({us['master']:.2f} us per step): "
        f"ratio {e['evaluation'] / e['master']:.3f} (medians of {args.evaluations}, interleaved; same bits)"
    )
    return 0 if ok else 1


def report_fits(cal: definition.Calibration, runs: list[dict], same_model: bool) -> bool:
    """Print the fits' figures; whether the same-model fit met its target."""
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
    if not same_model:
        return True
    print("  " + ", ".join(f"{k} = {r[k]:.6g} ({100 * (r[k] - v) / v:+.2g} %)" for k, v in TRUTH.items()))
    ok = wall < TARGET
    print(f"  target < {TARGET:g} s: {'met' if ok else 'MISSED'}")
    return ok


if __name__ == "__main__":
    sys.exit(main())
