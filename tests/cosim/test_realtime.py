"""``frictwin run --realtime [FACTOR]``: every communication point waits for its wall-clock time.

Timing on a shared machine: a paced run that misses its bound while the machine's load average
is above its number of cores is run once more (and the test says so); the bound itself is never
widened.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader

from orchestrator.logs.reader import read_log
from orchestrator.paths import SCENARIO_DIR
from tests.test_cli import frictwin

T2 = SCENARIO_DIR / "t2-tracking-ii.toml"
PACING_KEYS = (
    "realtime_factor",
    "achieved_factor",
    "lateness_mean_s",
    "lateness_p99_s",
    "lateness_max_s",
    "overruns",
    "paced_points",
)


def busy() -> bool:
    return os.getloadavg()[0] > (os.cpu_count() or 1)


def paced_run(tmp: Path, stop: float, factor: str) -> tuple[float, dict[str, str], str]:
    """(wall seconds of the run, frictwin.result, stdout) of a paced T2 run."""
    out = tmp / f"rt-{factor}-{time.monotonic_ns()}.mcap"
    r = frictwin("run", T2, "--stop-time", stop, "--realtime", factor, "-o", out)
    assert r.returncode == 0, r.stderr
    result = read_log(out).result
    return float(result["wall_seconds"]), result, r.stdout


@pytest.mark.parametrize(("stop", "factor", "expected"), [(5.0, "1", 5.0), (4.0, "2", 2.0)])
def test_a_paced_run_takes_its_simulated_time_over_the_factor(
    tmp_path: Path, stop: float, factor: str, expected: float
) -> None:
    """5 s at --realtime 1 take 5 s ± 2 % (4 s at 2: 2 s), counted from the run's start (FMU
    loading excluded, initialisation included): ``wall_seconds`` of its frictwin.result."""
    wall, result, stdout = paced_run(tmp_path, stop, factor)
    if abs(wall - expected) > 0.02 * expected and busy():
        print(f"load average {os.getloadavg()[0]:.2f} > {os.cpu_count()} cores: {wall:.3f} s, run once more")
        wall, result, stdout = paced_run(tmp_path, stop, factor)
    assert abs(wall - expected) <= 0.02 * expected, f"{wall:.3f} s for {expected} s"
    assert abs(float(result["achieved_factor"]) - float(factor)) <= 0.02 * float(factor), result
    assert set(PACING_KEYS) <= set(result), result
    assert int(result["paced_points"]) == round(stop * 1000) + 1
    last = stdout.splitlines()[-1]
    assert last.startswith(f"realtime {factor}x: achieved ") and "points more than one step late" in last, stdout


def test_pacing_changes_no_value(tmp_path: Path) -> None:
    """A paced log holds the same messages as the full-speed one (only frictwin.result differs)."""
    fast, paced = tmp_path / "fast.mcap", tmp_path / "paced.mcap"
    assert frictwin("run", T2, "--stop-time", "0.5", "-o", fast).returncode == 0
    assert frictwin("run", T2, "--stop-time", "0.5", "--realtime", "4", "-o", paced).returncode == 0

    def messages(path: Path) -> list[tuple[str, int, bytes]]:
        with open(path, "rb") as f:
            return [(c.topic, m.log_time, m.data) for _, c, m in make_reader(f).iter_messages(log_time_order=True)]

    assert messages(fast) == messages(paced)
    assert "lateness_p99_s" in read_log(paced).result and "lateness_p99_s" not in read_log(fast).result


def test_a_run_without_realtime_has_no_pacing_line(tmp_path: Path) -> None:
    r = frictwin("run", T2, "--stop-time", "0.2", "-o", tmp_path / "x.mcap")
    assert r.returncode == 0 and "x: achieved" not in r.stdout, r.stdout
