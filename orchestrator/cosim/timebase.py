"""The master's time base: integer nanoseconds, so 60 s at 1 ms is exactly 60,000 steps."""

from __future__ import annotations

import math

from orchestrator.errors import UserError

NS = 1_000_000_000  # nanoseconds per second


def seconds_to_ns(value: float, where: str) -> int:
    """Seconds to integer nanoseconds; UserError names ``where`` for a non-finite time."""
    if not math.isfinite(value):
        raise UserError(f"{where}: expected a finite time, got {value!r}")
    return round(value * NS)


def ns_to_seconds(value: int) -> float:
    return value / NS
