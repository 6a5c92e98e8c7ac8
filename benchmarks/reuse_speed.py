"""Repeated runs in one process: RUNS runs of T1 sine (t1-sine-ii, 10 s at 1 ms, 4 FMUs, each
its own noise seed), metrics only, as a sweep worker does them (``sweeps.worker.run_point``:
co-simulate into memory, score), with the FMUs of a reuse session reset between runs and with
new instances for every run, against RUNS × one run's master time (``Result.wall_seconds``, the
co-simulation loop, median of the same runs). Target of issue 11: with reuse <= 1.2x. The runs
are scored on three metrics (the cheap ones; since the worker computes only the metrics asked
for, the chattering FFTs and the excitation are skipped), and once more on every metric.

    .venv/bin/python -m benchmarks.reuse_speed [--runs 200]
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import sys
import threading
import time

from orchestrator.cosim.run import master
from orchestrator.cosim.run import scenario as sc
from orchestrator.cosim.run.reuse import Session
from orchestrator.logs.memory_log import MemoryLog
from orchestrator.paths import SCENARIO_DIR
from orchestrator.sweeps import worker
from orchestrator.sweeps.points import Point

SCENARIO = SCENARIO_DIR / "t1-sine-ii.toml"
SCORING = worker.Scoring(
    (5.0, math.inf), 1.2566370614359172, ("rms_speed_error", "final_theta1_error", "final_theta2_error")
)
#: every metric of an open-loop pendulum run, as a sweep without a ``metrics`` list scores it (the
#: chattering FFTs and the excitation's sliding integrals too)
EVERY = worker.Scoring(
    SCORING.window,
    SCORING.excitation_window,
    (
        "rms_speed_error",
        "final_theta1_error",
        "final_theta2_error",
        "max_abs_u",
        "peak_abs_u",
        "u_total_variation",
        "chattering_index",
        "speed_chattering_index",
        "speed_error_chattering_index",
        "excitation_lambda_min",
        "excitation_ratio",
    ),
)


def scenario(seed: int) -> sc.Scenario:
    s = sc.load(SCENARIO)
    sc.apply_overrides(s, stop_time=10.0, sets=["sensor.noise_variance=1e-8", f"sensor.seed={seed}"], seed=seed)
    return s


def runs(n: int, fresh: bool, scoring: worker.Scoring = SCORING) -> tuple[float, list[float], list[dict]]:
    """(seconds for n runs, each run's master time, the rows)."""
    masters: list[float] = []
    run = master.run

    def timed(*args, **kwargs):  # the master's own time of each run, as Result.wall_seconds says
        result = run(*args, **kwargs)
        masters.append(result.wall_seconds)
        return result

    worker.run_master = timed
    scenarios = [scenario(seed) for seed in range(1, n + 1)]
    rows = []
    try:
        start = time.perf_counter()
        for seed, s in enumerate(scenarios, start=1):
            rows.append(worker.run_point(s, Point(f"run{seed}", "t1", seed, {}, seed), scoring, fresh=fresh).row)
        elapsed = time.perf_counter() - start
    finally:
        worker.run_master = run
    assert all(r["status"] == "completed" for r in rows), rows[0]
    return elapsed, masters, rows


def per_run_ratio(rows: list[dict], masters: list[float]) -> float:
    """Median over the runs of run_point's time over the master's own time in the same run: less
    swayed than the totals by a load that changes while the benchmark runs."""
    return statistics.median(r["wall_s"] / m for r, m in zip(rows, masters, strict=True))


def unscored(n: int) -> tuple[float, list[float]]:
    """(seconds for n runs co-simulated into memory with a reuse session, not scored, each run's
    master time)."""
    scenarios = [scenario(seed) for seed in range(1, n + 1)]
    session = Session()
    master.run(scenario(1), [MemoryLog()], session=session)
    start = time.perf_counter()
    masters = [master.run(s, [MemoryLog()], session=session).wall_seconds for s in scenarios]
    elapsed = time.perf_counter() - start
    session.close()
    return elapsed, masters


def in_thread(fn, *args):
    """fn(*args) in another thread, as a Dask worker runs its tasks (the master then has no
    watchdog: it watches Ctrl-C of the main thread only)."""
    out = []
    t = threading.Thread(target=lambda: out.append(fn(*args)))
    t.start()
    t.join()
    return out[0]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=200, help="runs of each kind (default 200)")
    args = parser.parse_args()
    n = args.runs
    runs(3, fresh=True)  # imports, FMU cache, first calls: not timed
    print(
        f"T1 sine (t1-sine-ii), 10 s at 1 ms, 4 FMUs, metrics only (run_point: co-simulated into memory, "
        f"scored); {n} runs of each kind in one process"
    )
    rows = None
    for label, fresh, thread in (
        ("new instances every run, worker thread", True, True),
        ("reuse session, worker thread", False, True),
        ("reuse session, main thread", False, False),
    ):
        elapsed, masters, got = in_thread(runs, n, fresh) if thread else runs(n, fresh)
        per_run = per_run_ratio(got, masters)
        got = [{k: v for k, v in r.items() if k != "wall_s"} for r in got]
        assert rows is None or got == rows, "reuse changed a row"
        rows, one = got, statistics.median(masters)
        print(
            f"{label:40s}: {elapsed:6.2f} s = {elapsed / n * 1e3:5.1f} ms/run; one run's master time "
            f"(median) {one * 1e3:5.1f} ms; {elapsed / (n * one):.3f}x {n} x that (target with reuse <= 1.2x); "
            f"per run (median) {per_run:.3f}x"
        )
    elapsed, masters, got = in_thread(runs, n, False, EVERY)
    one = statistics.median(masters)
    print(
        f"{'reuse session, worker thread, every metric':40s}: {elapsed:6.2f} s = {elapsed / n * 1e3:5.1f} ms/run; "
        f"one run's master time (median) {one * 1e3:5.1f} ms; {elapsed / (n * one):.3f}x {n} x that; "
        f"per run (median) {per_run_ratio(got, masters):.3f}x"
    )
    elapsed, masters = in_thread(unscored, n)
    one = statistics.median(masters)
    print(
        f"{'reuse session, worker thread, not scored':40s}: {elapsed:6.2f} s = {elapsed / n * 1e3:5.1f} ms/run; "
        f"one run's master time (median) {one * 1e3:5.1f} ms; {elapsed / (n * one):.3f}x {n} x that"
    )
    print(
        f"rows equal with and without reuse; scored: {', '.join(SCORING.metrics)} (every metric: "
        f"{len(EVERY.metrics)}); load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs"
    )


if __name__ == "__main__":
    sys.exit(main())
