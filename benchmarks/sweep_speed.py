"""Throughput of ``frictwin sweep``: runs per second on a local Dask cluster of 1 and 2 workers,
on RUNS runs of T1 sine (t1-sine-ii, 10 s at 1 ms, 4 FMUs), metrics only (``--logs none``).

The overhead per run is what a worker spends on a run beyond the master's own time (the
co-simulation loop, ``Result.wall_seconds``, as the workers measured it: the workers' time over
the sum of the masters', so a few slow masters do not count as overhead; the same runs' master in
one process, between fresh builds, is slower and printed for comparison):
building the system (since issue 11 a worker resets the FMUs of its reuse session instead of
loading and instantiating them: both costs are printed), scoring the run, Dask.
Targets of issue 12: overhead <= 10 %, 2 workers >= 1.8x the rate of 1. Printed too: the
master's own time and the CPU time of ``run_point`` on the workers (a run that takes more wall
than CPU waited for a CPU: the load average says how busy the machine was), the overhead beyond
the master's time on the workers, the share of the workers' time spent in ``run_point`` (the
rest is Dask's, or a worker waiting for its next task), and the median over the runs of
``run_point``'s time beyond its own master's (the set-up and teardown outside the master's clock,
the in-memory log, scoring: less swayed than the totals by a load that changes meanwhile). For
comparison, not the target's definition: the overhead beyond the whole master call (building the
system from the session's reset instances, the run, freeing it), as if set-up were the master's.

    .venv/bin/python -m benchmarks.sweep_speed [--runs 1000] [--workers 1 2] [--serial 20]
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

from orchestrator.cosim.run import scenario as sc
from orchestrator.cosim.run.master import run as run_master
from orchestrator.cosim.run.reuse import Session
from orchestrator.cosim.run.system import System
from orchestrator.logs.memory_log import MemoryLog
from orchestrator.paths import SCENARIO_DIR
from orchestrator.studies import metrics
from orchestrator.sweeps import definitions, execution, probe
from orchestrator.sweeps.points import expand, scenario_for
from orchestrator.sweeps.worker import Outcome, Scoring

SCENARIO = SCENARIO_DIR / "t1-sine-ii.toml"
SWEEP = """name = "bench"
stop_time = 10.0
window = [5.0, inf]
excitation_window = 1.2566370614359172
seeds = {runs}                                 # every run its own noise realisation
[arms.t1]
scenario = "{scenario}"
set = {{ "sensor.noise_variance" = 1e-8 }}
"""


def serial(n: int) -> dict[str, float]:
    """Seconds per run, median of n in this process: the master's own time, building and freeing
    the system, scoring."""
    master, build, reset, score = [], [], [], []
    session = Session()
    for seed in range(1, n + 1):
        s = sc.load(SCENARIO)
        sc.apply_overrides(s, stop_time=10.0, sets=["sensor.noise_variance=1e-8", f"sensor.seed={seed}"], seed=seed)
        start = time.perf_counter()
        System(s).close()
        build.append(time.perf_counter() - start)
        start = time.perf_counter()
        System(s, session).close()  # the first one loads, the others reset
        reset.append(time.perf_counter() - start)
        memory = MemoryLog()
        master.append(run_master(s, [memory], session=session).wall_seconds)
        start = time.perf_counter()
        metrics.compute(metrics.signals(memory.log(), "bench"), (5.0, math.inf), 1.2566370614359172)
        score.append(time.perf_counter() - start)
    session.close()
    return {
        "master": statistics.median(master),
        "build": statistics.median(build),
        "reset": statistics.median(reset),
        "score": statistics.median(score),
    }


def on_cluster(sweep, workers: int) -> tuple[float, list[Outcome]]:
    """(seconds from the first submission to the last result, each run's outcome: its time on its
    worker, the master's own time there, the worker thread's CPU time)."""
    points = expand(sweep)
    model = sweep.probes["t1"]
    scoring = Scoring(sweep.arms["t1"].window, sweep.arms["t1"].excitation_window, tuple(sweep.metrics))
    shipment = execution.Shipment([model.scenario])
    outcomes: list[Outcome] = []
    with execution.client(workers, None) as c:
        c.wait_for_workers(workers)
        warm = [(scenario_for(p, model, sweep.scales), p, scoring) for p in points[: 2 * workers]]
        # imports and the FMU shipment in every worker, not timed
        execution.execute(c, iter(warm), len(warm), shipment, lambda p, o, e: None)
        tasks = ((scenario_for(p, model, sweep.scales), p, scoring) for p in points)
        start = time.perf_counter()
        execution.execute(c, tasks, len(points), shipment, lambda p, o, e: outcomes.append(o))
        elapsed = time.perf_counter() - start
    assert len(outcomes) == len(points) and all(o is not None for o in outcomes), "runs lost"
    return elapsed, outcomes


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=1000, help="runs per cluster size (default 1000)")
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2], help="cluster sizes (default 1 2)")
    parser.add_argument("--serial", type=int, default=20, help="runs of the in-process reference (default 20)")
    args = parser.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="frictwin-bench-"))
    (tmp / "bench.toml").write_text(SWEEP.format(runs=args.runs, scenario=SCENARIO))
    sweep = definitions.load(tmp / "bench.toml")
    probe.check(sweep)
    ref = serial(args.serial)
    print(f"T1 sine (t1-sine-ii), 10 s at 1 ms = 10,000 steps, 4 FMUs, metrics only; {args.runs} runs per cluster")
    print(
        f"in one process, per run (median of {args.serial}): master {ref['master'] * 1e3:6.1f} ms, "
        f"build + free the system {ref['build'] * 1e3:5.1f} ms (with the FMUs of a reuse session reset: "
        f"{ref['reset'] * 1e3:5.1f} ms), scoring {ref['score'] * 1e3:5.1f} ms"
    )
    rates = {}
    for workers in args.workers:
        before = os.getloadavg()[0]
        elapsed, outcomes = on_cluster(sweep, workers)
        rates[workers] = args.runs / elapsed
        slot = elapsed * workers / args.runs  # worker time per run
        med = {
            k: statistics.median(getattr(o, k) if k != "wall_s" else o.row[k] for o in outcomes)
            for k in ("wall_s", "master_s", "cpu_s")
        }
        mean_master = statistics.fmean(o.master_s for o in outcomes)
        mean_call = statistics.fmean(o.call_s for o in outcomes)
        busy = sum(o.row["wall_s"] for o in outcomes) / (elapsed * workers)  # the rest: Dask, idle workers
        beyond = statistics.median(o.row["wall_s"] - o.master_s for o in outcomes)  # set-up, scoring, per run
        print(
            f"{workers} worker(s): {rates[workers]:6.2f} runs/s ({elapsed:6.1f} s); per run {slot * 1e3:6.1f} ms of "
            f"a worker ({med['wall_s'] * 1e3:6.1f} ms in run_point, of which the master "
            f"{med['master_s'] * 1e3:5.1f} ms; CPU {med['cpu_s'] * 1e3:5.1f} ms; in run_point {busy * 100:.0f} % of "
            f"the time), overhead beyond the master's time on the workers "
            f"{(slot / mean_master - 1) * 100:5.1f} % of its mean {mean_master * 1e3:.1f} ms "
            f"({(slot / med['master_s'] - 1) * 100:.0f} % of its median) "
            f"(target <= 10 %; beyond the in-process master's, measured between fresh builds and slower, "
            f"{(slot - ref['master']) / ref['master'] * 100:.0f} %; run_point beyond its master, median "
            f"{beyond * 1e3:.2f} ms = {beyond / med['master_s'] * 100:.1f} %; beyond the whole master call, "
            f"set-up and teardown counted as the master's, {(slot / mean_call - 1) * 100:.0f} % of its mean "
            f"{mean_call * 1e3:.1f} ms); "
            f"load average before "
            f"{before:.2f}, after {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs"
        )
    if 1 in rates and 2 in rates:
        print(f"scaling 1 -> 2 workers: {rates[2] / rates[1]:.2f}x (target >= 1.8x)")


if __name__ == "__main__":
    sys.exit(main())
