"""``frictwin run --realtime/--live``: a run recorded as usual, paced to the wall clock and/or
served to Foxglove clients while it goes on, with its parameters settable from there.

Paced runs hand the observers a batch per ``BATCH_WALL`` of wall time (20 ms at factor 1)
instead of one per simulated second: the live view follows closely, and the recorder's work per
batch (a chunk of 20 points) stays well inside one step's slack, so it does not make points late.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable
from pathlib import Path

from orchestrator.cosim.run.master import run
from orchestrator.cosim.run.observers import Observer, Result
from orchestrator.cosim.run.scenario import Scenario
from orchestrator.cosim.supervision.controls import RunControls
from orchestrator.cosim.timebase import MAX_NS, NS
from orchestrator.errors import UserError
from orchestrator.live.access import Access, check_origins
from orchestrator.live.server import LiveServer, parse_address
from orchestrator.logs.recorder import McapRecorder

BATCH_WALL = 0.02  # seconds of wall time per observer batch in a paced run


def batch_ns(scenario: Scenario, factor: float) -> int:
    """The batch of a paced run: ``BATCH_WALL`` of wall time, at least one step, at most 1 s."""
    return max(scenario.step_ns, min(NS, round(BATCH_WALL * factor * NS)))


def warn(text: str) -> None:
    print(f"frictwin: warning: {text}", file=sys.stderr, flush=True)


def check_factor(factor: float | None, scenario: Scenario | None = None) -> None:
    """UserError unless ``factor`` is a finite number > 0 under which the ``scenario``'s run
    takes a wall time the time base holds."""
    if factor is None:
        return
    if not 0 < factor < math.inf:  # also NaN
        raise UserError(f"--realtime {factor:g}: the factor must be > 0 and finite (1 = real time, 2 = twice as fast)")
    wall = (scenario.stop_ns - scenario.start_ns) / factor if scenario is not None else 0.0
    if wall > MAX_NS:
        raise UserError(
            f"--realtime {factor:g}: the run's {(scenario.stop_ns - scenario.start_ns) / NS:g} s would take "
            f"{wall / NS:.3g} s of wall time, beyond the {MAX_NS / NS:,.0f} s (2^53 ns, about 104 days) "
            f"frictwin's time base holds"
        )


class Watch:
    """What ``--realtime`` and ``--live`` add to a run: ``observers`` (the live server, its
    address checked: it listens from the run's begin), ``options`` for the master
    (``realtime``, ``controls``, ``batch_ns``), ``events`` (the recorder writes
    ``/frictwin/events``); ``close`` after the run. Neither: adds nothing. ``tune`` and
    ``origins``: who may change parameters and which web pages may connect (``live.access``)."""

    def __init__(
        self,
        scenario: Scenario,
        realtime: float | None = None,
        live: str | None = None,
        announce: Callable[[str], None] = print,
        tune: bool = False,
        origins: list[str] | None = None,
    ) -> None:
        check_factor(realtime, scenario)
        if live is None and (tune or origins):
            raise UserError(f"{'--live-tune' if tune else '--live-origin'}: only with --live")
        access = Access(tune, check_origins(origins))
        self.paced = realtime is not None
        self.server = None
        controls = None
        if live is not None:
            host, port = parse_address(live)
            controls = RunControls()
            self.server = LiveServer(
                host, port, controls, paced=self.paced, announce=announce, access=access, warn=warn
            )
            self.server.start()  # the address checked; the URL is announced once the run's server listens
        self.events = controls is not None
        self.observers: list[Observer] = [self.server] if self.server is not None else []
        self.options = {
            "realtime": realtime,
            "controls": controls,
            "batch_ns": batch_ns(scenario, realtime) if self.paced else None,
        }

    def close(self) -> None:
        if self.server is not None:
            self.server.close()

    def last_line(self, result: Result) -> str | None:
        """The pacing statistics, the command's last line of a paced run."""
        return pacing_line(result) if self.paced else None


def run_watched(
    scenario: Scenario,
    out: Path,
    observers: list[Observer] = (),
    *,
    realtime: float | None = None,
    live: str | None = None,
    announce: Callable[[str], None] = print,
    tune: bool = False,
) -> Result:
    """Run ``scenario`` into the log ``out``, paced by ``realtime`` and/or served at ``live``
    (``[HOST:]PORT``, changes accepted with ``tune``), as ``frictwin run`` does; ``announce``
    hears where the live view is."""
    watch = Watch(scenario, realtime, live, announce, tune)
    try:
        recorder = McapRecorder(out, events=watch.events)
        return run(scenario, [recorder, *watch.observers, *observers], **watch.options)
    finally:
        watch.close()


def pacing_line(result: Result) -> str:
    """The command's last line for a paced run: lateness, overruns, achieved factor."""
    t = result.timing
    if "lateness_mean_s" not in t:
        return f"realtime {t.get('realtime_factor', 0):g}x: no communication point paced"
    us = {key: t[key] * 1e6 for key in ("lateness_mean_s", "lateness_p99_s", "lateness_max_s")}
    return (
        f"realtime {t['realtime_factor']:g}x: achieved {t['achieved_factor']:.4g}x; lateness mean "
        f"{us['lateness_mean_s']:.0f} us, p99 {us['lateness_p99_s']:.0f} us, max {us['lateness_max_s']:.0f} us; "
        f"{t['overruns']} of {t['paced_points']} points more than one step late"
    )
