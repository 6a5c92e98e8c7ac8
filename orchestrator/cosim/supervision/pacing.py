"""Realtime pacing: each communication point waits for its wall-clock time.

Point k of a run paced by ``factor`` starts at wall time w0 + (t_k - t_0) / factor, w0 being
the start of point 0 (factor 1: real time, 2: twice as fast). ``Pacer.wait`` sleeps until
``spin`` seconds before that time and spins on ``time.perf_counter`` for the rest: a sleep
alone overshoots by 50-150 µs on this machine (ms under load), more than a 1 ms step allows;
the thread's timer slack is set to 1 ns first (Linux ``PR_SET_TIMERSLACK``), which takes about
40 µs off every overshoot.

``SPIN`` is 1 ms, so a run at 1 ms steps spins all the time and takes a core. That meets 1 ms
steps on an idle machine (10 s of T2: lateness mean 3.5 µs, p99 153 µs, 3 points of 10,001
more than one step late; a 200 µs spin: 12 µs, 305 µs, 12), but on a machine whose cores are
busy with other processes a shorter spin does better, because the scheduler lets other
processes preempt a loop that never sleeps (load 2.5: 570 late points with a 200 µs spin
against 2,650 with 1 ms). ``Pacer(spin=...)`` chooses.

Falling behind is not an error: a point that is late starts at once, and the lateness of every
point is kept, from which ``statistics`` gives the mean, p99 and maximum, the *overruns* (points
that started more than one step late: the run lost a whole step against the clock) and the
achieved real-time factor (simulated time over wall time).

The master waits inside the exchange of each point (``cosim.controls.hooked_exchange``), so a
run without pacing has no per-step cost at all; the wait is the first thing a point does.
"""

from __future__ import annotations

import ctypes
import math
import sys
import time

import numpy as np

from orchestrator.cosim.timebase import NS

SPIN = 0.001  # spin for the last millisecond before a point's time (sleep before that)
SLICE = 0.05  # sleep at most this long at once, so a stop request is seen while waiting


def _fine_timer_slack() -> None:
    """Let this thread's sleeps end as close to their time as the kernel can (Linux only)."""
    if sys.platform.startswith("linux"):
        try:
            ctypes.CDLL(None).prctl(29, 1, 0, 0, 0)  # PR_SET_TIMERSLACK, 1 ns
        except (OSError, AttributeError):
            pass


class Pacer:
    """Waits for each communication point's wall-clock time and keeps its lateness."""

    def __init__(self, factor: float, step_ns: int, points: int, spin: float = SPIN) -> None:
        if not (math.isfinite(factor) and factor > 0):
            raise ValueError(f"realtime factor must be a positive number, got {factor!r}")
        self.factor, self.spin = factor, spin
        self.step_wall = step_ns / NS / factor  # wall seconds per step
        self.late = np.zeros(points)  # seconds behind each point's wall time when it started
        self.count = 0  # points waited for
        self.origin = 0.0  # wall time of point 0
        self.last = 0.0  # wall time the last point started

    def wait(self, k: int, stop: list[bool] | None = None) -> None:
        """Return at point k's wall time (at once when late or when ``stop[0]`` becomes true)."""
        clock = time.perf_counter
        if self.count == 0:
            _fine_timer_slack()
            self.origin = clock()
        target = self.origin + k * self.step_wall
        while (left := target - clock()) > self.spin:
            if stop is not None and stop[0]:
                break
            time.sleep(min(left - self.spin, SLICE))
        while clock() < target:
            pass
        now = self.last = clock()
        if self.count < len(self.late):
            self.late[self.count] = now - target
        self.count += 1

    def statistics(self) -> dict[str, float]:
        """Lateness mean, p99 and max (seconds), overruns, requested and achieved factor."""
        late = self.late[: self.count]
        if not len(late):
            return {"realtime_factor": self.factor}
        wall = self.last - self.origin
        simulated = (self.count - 1) * self.step_wall * self.factor
        return {
            "realtime_factor": self.factor,
            "achieved_factor": simulated / wall if wall > 0 else math.inf,
            "lateness_mean_s": float(late.mean()),
            "lateness_p99_s": float(np.percentile(late, 99)),
            "lateness_max_s": float(late.max()),
            "overruns": int((late > self.step_wall).sum()),
            "paced_points": self.count,
        }
