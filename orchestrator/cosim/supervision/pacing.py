"""Realtime pacing: each communication point waits for its wall-clock time.

Point k of a run paced by ``factor`` starts at wall time w0 + (t_k - t_0) / factor, w0 being the
start of point 0. ``Pacer.wait`` sleeps until ``spin`` seconds before that time and spins on
``time.perf_counter`` for the rest, since a sleep alone overshoots by more than a step allows;
a shorter spin suits a machine whose cores are busy (``Pacer(spin=...)``). Falling behind is not
an error: a late point starts at once, and ``statistics`` reports the lateness, the overruns
and the achieved factor. The wait runs inside the exchange (``controls.hooked_exchange``).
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
