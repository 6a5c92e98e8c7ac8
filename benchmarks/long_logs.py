"""Long logs (issue 10, finding 13): ``logs info``, ``compare`` and ``logs export`` on a 4 GB log.

Writes a synthetic log shaped like a T2 closed-loop run (five instances, eleven signals, one
message per instance per millisecond, one chunk per simulated second) with frictwin's own
writer into a temporary folder until it reaches ``--size-gb``, then runs each command as a
separate process and reports its wall time and peak resident memory (``os.wait4``). The
targets: ``info`` under 2 s and 200 MB, ``compare`` (the log against itself: both streamed)
and ``export`` under 1 GB. The CSV export needs about 1.7 times the log's size on disk: with
less free space than three times the log size the benchmark scales the log down and says so.

    .venv/bin/python -m benchmarks.long_logs [--size-gb 4] [--dir DIR] [--keep]
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from orchestrator.logs.log_file import LogFile

ROOT = Path(__file__).resolve().parent.parent
INSTANCES = {
    "reference": ("Reference", ["xd", "xd_dot", "xd_ddot"]),
    "plant": ("Pendulum", ["x1", "x2", "u_applied"]),
    "sensor": ("Sensor", ["y"]),
    "observer": ("IIObserverPendulum", ["x2_hat", "theta1_hat", "theta2_hat"]),
    "controller": ("AdaptiveTrackingController", ["u"]),
}
LIMITS = {"info": (2.0, 200), "compare": (None, 1024), "export": (None, 1024)}  # (wall s, peak MB)


@dataclass
class _Signal:
    name: str
    unit: str = ""
    description: str = ""


def write_synthetic(path: Path, size_bytes: int) -> tuple[int, float]:
    """A T2-shaped log of about ``size_bytes``: (rows, seconds taken)."""
    start = time.perf_counter()
    channels, column = [], 0
    for inst, (model, names) in INSTANCES.items():
        channels.append((inst, model, [_Signal(n) for n in names], list(range(column, column + len(names)))))
        column += len(names)
    log = LogFile(
        path,
        channels,
        {"frictwin.run": {"scenario": "synthetic", "step_size": "0.001"}},
        [("synthetic.toml", "application/toml", b"# synthetic\n")],
    )
    rng = np.random.default_rng(1)
    rows, second = 0, 0
    phases = np.linspace(0.1, 2.0, column)
    while log.part.stat().st_size < size_bytes:
        k = np.arange(second * 1000, (second + 1) * 1000)
        t = k / 1000.0
        values = np.sin(t[:, None] * phases) * (1 + 0.1 * rng.standard_normal((1000, column)))
        log.write(k.astype(np.int64) * 1_000_000, values)
        rows += 1000
        second += 1
    log.close({"status": "completed", "message": "", "samples": str(rows), "end_time": repr((rows - 1) / 1000)})
    return rows, time.perf_counter() - start


def measure(args: list[str]) -> tuple[float, float, float, int, str]:
    """Run ``frictwin ARGS`` as its own process: (wall s, CPU s, peak RSS MB, exit code, stderr's
    last line). CPU time tells the cost when other processes share the machine."""
    start = time.perf_counter()
    proc = subprocess.Popen(
        [sys.executable, "-m", "orchestrator", *args],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    err = proc.stderr.read()
    _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    wall = time.perf_counter() - start
    cpu = usage.ru_utime + usage.ru_stime
    return wall, cpu, usage.ru_maxrss / 1024, proc.returncode, (err.strip().splitlines() or [""])[-1]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--size-gb", type=float, default=4.0, help="size of the synthetic log (default 4 GB)")
    p.add_argument("--dir", type=Path, help="where to write it (default: a temporary folder)")
    p.add_argument("--keep", action="store_true", help="keep the log and the CSV files")
    p.add_argument("--log", type=Path, help="measure this log instead of writing one (it is kept)")
    args = p.parse_args(argv)
    work = Path(tempfile.mkdtemp(prefix="frictwin-long-", dir=args.dir))
    try:
        print(subprocess.run(["df", "-h", str(work)], capture_output=True, text=True).stdout.strip())
        free = shutil.disk_usage(work).free
        size = args.log.stat().st_size if args.log else int(args.size_gb * 1e9)
        if 3 * size > free and not args.log:
            size = int(free / 3 * 0.9)
            print(
                f"only {free / 1e9:.1f} GB free: the log is scaled down to {size / 1e9:.2f} GB "
                f"(the log, its CSV export and a margin)"
            )
        if args.log:
            log = args.log
            print(f"measuring {log} ({log.stat().st_size / 1e9:.2f} GB)")
        else:
            log = work / "long.mcap"
            rows, seconds = write_synthetic(log, size)
            print(
                f"wrote {log.stat().st_size / 1e9:.2f} GB: {rows} rows x {len(INSTANCES)} topics = "
                f"{rows * len(INSTANCES)} messages, {rows / 1000 / 3600:.2f} h at 1 ms, in {seconds:.0f} s"
            )
        runs = {
            "info": ["logs", "info", log],
            "compare": ["compare", log, log],
            "export": ["logs", "export", log, "--csv", work / "csv"],
        }
        print(f"{'command':<8} {'wall s':>8} {'CPU s':>8} {'peak MB':>8} {'exit':>4}  target")
        ok = True
        for name, command in runs.items():
            wall, cpu, peak, code, err = measure([str(c) for c in command])
            limit_s, limit_mb = LIMITS[name]
            passed = code == 0 and peak < limit_mb and (limit_s is None or wall < limit_s)
            ok &= passed
            target = (f"< {limit_s:g} s, " if limit_s else "") + f"< {limit_mb} MB: {'met' if passed else 'MISSED'}"
            failure = f"  ({err})" if code else ""
            print(f"{name:<8} {wall:>8.2f} {cpu:>8.2f} {peak:>8.0f} {code:>4}  {target}{failure}")
        csv = sum(f.stat().st_size for f in (work / "csv").glob("*.csv")) if (work / "csv").exists() else 0
        print(f"CSV export: {csv / 1e9:.2f} GB")
        return 0 if ok else 1
    finally:
        if args.keep:
            print(f"kept {work}")
        else:
            shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
