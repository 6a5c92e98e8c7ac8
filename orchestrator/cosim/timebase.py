"""The master's time base: integer nanoseconds, so 60 s at 1 ms is exactly 60,000 steps.

Every conversion goes through ``NS``: seconds are ``t_ns / NS``, nanoseconds ``round(t * NS)``,
or ``seconds_to_ns`` for a time read from input (checked). Times are bounded by ``MAX_NS`` =
2^53 ns (about 104 days): every time up to it is a float64 number of nanoseconds exactly, and a
log's uint64 times hold it with room to spare.
"""

from __future__ import annotations

import math

from orchestrator.errors import UserError

NS = 1_000_000_000  # nanoseconds per second
MAX_NS = 2**53  # the longest time of a run: 9,007,199 s, about 104 days


def seconds_to_ns(value: float, where: str) -> int:
    """Seconds to integer nanoseconds; UserError names ``where`` for a non-finite time or one
    beyond ``MAX_NS`` either side of zero."""
    if not math.isfinite(value):
        raise UserError(f"{where}: expected a finite time, got {value!r}")
    if abs(value) > MAX_NS / NS:
        raise UserError(
            f"{where}: {value!r} s is beyond the {MAX_NS / NS:,.0f} s (2^53 ns, about 104 days) "
            f"frictwin's time base holds"
        )
    return round(value * NS)
