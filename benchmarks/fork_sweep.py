"""A 32-run sweep of kp x kv from a saved state of T2 at 10 s, timed against the same sweep from t = 0.

T2 (t2-tracking-ii, 5 FMI 2.0 FMUs, 1 ms) runs to 10 s and saves its state (``--save-state``);
the sweep (4 kp x 8 kv around the paper's 1600, 1100, metrics over [10, 20] s) runs every point
from that state to 20 s, and the same sweep without ``from_state`` runs every point from t = 0.
Timed twice: the whole ``frictwin sweep`` command (2 local workers; Dask's start is in it) and
the same runs in this process on one thread (``worker.run_point``, fresh instances each), the
fastest of ``--repeat``. The point with the scenario's own gains is checked: its metrics from the
state equal those from t = 0 bit for bit.

    .venv/bin/python -m benchmarks.fork_sweep [--repeat 3] [--workers 2]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from orchestrator.cosim.run import master
from orchestrator.cosim.run import scenario as sc
from orchestrator.paths import ROOT, SCENARIO_DIR
from orchestrator.sweeps import definitions, probe
from orchestrator.sweeps.points import expand, scenario_for
from orchestrator.sweeps.worker import Scoring, run_point

METRICS = ["rms_tracking_error", "u_total_variation", "chattering_index", "max_abs_u"]
SWEEP = """name = "{name}"
description = "T2 from {origin}: kp x kv, 32 runs to 20 s"
stop_time = 20.0
window = [10.0, 20.0]
metrics = {metrics}
{from_state}
[arms.ii]
scenario = "t2-tracking-ii"

[grid]
"controller.kp" = [800.0, 1600.0, 3200.0, 6400.0]
"controller.kv" = [275.0, 550.0, 1100.0, 2200.0, 4400.0, 8800.0, 17600.0, 35200.0]
"""


def in_process(path: Path) -> tuple[float, list[dict]]:
    """The sweep's runs one after the other in this process: (seconds, rows)."""
    sweep = definitions.load(path)
    probe.check(sweep)
    (arm,) = sweep.arms.values()
    scoring = Scoring(arm.window, arm.excitation_window, tuple(sweep.metrics))
    points = expand(sweep)
    clock = time.perf_counter()
    rows = [run_point(scenario_for(p, sweep.probes[p.arm], sweep.scales), p, scoring, fresh=True).row for p in points]
    return time.perf_counter() - clock, rows


def command(path: Path, out: Path, workers: int) -> float:
    clock = time.perf_counter()
    subprocess.run(
        [sys.executable, "-m", "orchestrator", "sweep", str(path), "-o", str(out), "--workers", str(workers)],
        check=True,
        cwd=ROOT,
        capture_output=True,
    )
    return time.perf_counter() - clock


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        s = sc.load(SCENARIO_DIR / "t2-tracking-ii.toml")
        sc.apply_overrides(s, stop_time=10.0)
        clock = time.perf_counter()
        assert master.run(s, [], save_state=folder / "t2-10s.state").completed
        saving = time.perf_counter() - clock
        files = {}
        for origin, line in (("the state at 10 s", 'from_state = "t2-10s.state"'), ("t = 0", "")):
            name = "t2-from-10s" if line else "t2-from-0s"
            files[origin] = folder / f"{name}.toml"
            files[origin].write_text(SWEEP.format(name=name, origin=origin, metrics=METRICS, from_state=line))
        print(f"T2 to 10 s with --save-state: {saving:.3f} s ({(folder / 't2-10s.state').stat().st_size} bytes)")
        rows = {}
        heading = "32 runs of kp x kv, metrics over [10, 20] s"
        print(f"{heading:40s} {'completed':>9s} {'one thread [s]':>15s} {'command [s]':>12s}")
        for origin, path in files.items():
            timed = [in_process(path) for _ in range(args.repeat)]
            best, rows[origin] = min(seconds for seconds, _ in timed), timed[0][1]
            cmd = min(command(path, folder / f"out-{path.stem}-{i}", args.workers) for i in range(args.repeat))
            completed = sum(row["status"] == "completed" for row in rows[origin])
            print(f"{'from ' + origin:40s} {completed:9d} {best:15.3f} {cmd:12.3f}")
        same = [
            (a, b)
            for a, b in zip(*rows.values(), strict=True)
            if a["controller.kp"] == 1600.0 and a["controller.kv"] == 1100.0
        ]
        assert len(same) == 1 and all(a[m] == b[m] for a, b in same for m in METRICS), same
        print("the scenario's own gains: the same metrics from the state as from t = 0, bit for bit")


if __name__ == "__main__":
    main()
