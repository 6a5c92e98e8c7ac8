"""One run of a sweep, as a worker does it: ``run_point(scenario, point, scoring) -> Outcome``.

The run is co-simulated with its samples kept in memory (``MemoryLog``), scored by the studies'
code (``studies.metrics.signals`` then ``compute``), so a row equals a ``frictwin run`` of that
point scored by ``frictwin study``. A failing model is a row with its status (``diverged``,
``error``), never an exception. The MCAP log is written only when ``scoring.logs`` asks for it,
and returned as bytes so that it reaches the client's folder from any machine.

The FMUs are loaded once per worker thread and scenario: each thread keeps a ``Session``
(``cosim.reuse``) per scenario, whose instances every later run of that scenario resets
(``fmi2Reset`` / ``fmi3Reset``) instead of loading and instantiating them again; a reset
instance reproduces a new one bit for bit, so a row does not depend on which runs the worker
did before; ``fresh=True`` makes new instances for one run only.
"""

from __future__ import annotations

import math
import tempfile
import threading
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from orchestrator.cosim.master import run as run_master
from orchestrator.cosim.reuse import Session
from orchestrator.cosim.scenario import Scenario
from orchestrator.cosim.status import RunStatus
from orchestrator.logs.recorder import McapRecorder
from orchestrator.studies import metrics
from orchestrator.sweeps.memory_log import MemoryLog
from orchestrator.sweeps.points import Point


@dataclass(frozen=True)
class Scoring:
    """How the runs of one arm are scored and kept."""

    window: tuple[float, float]
    excitation_window: float
    metrics: tuple[str, ...]
    logs: str = "none"  # "none", "failed" or "all": which runs return their log


@dataclass
class Outcome:
    row: dict[str, object]
    log: bytes | None = None  # the run's MCAP file, when asked for
    master_s: float = math.nan  # the master's own time (``Result.wall_seconds``), for the benchmarks
    cpu_s: float = math.nan  # the thread's CPU time in ``run_point``
    call_s: float = math.nan  # the whole master call: building the system (reset instances), the run, freeing it


_LOCAL = threading.local()  # .sessions: scenario -> Session, one set per worker thread


def session_for(scenario: Scenario) -> Session:
    """This thread's session for a scenario (by its file, else its name)."""
    sessions = getattr(_LOCAL, "sessions", None)
    if sessions is None:
        sessions = _LOCAL.sessions = {}
    key = str(scenario.path) if scenario.path is not None else f"<{scenario.name}>"
    if key not in sessions:
        sessions[key] = Session()
    return sessions[key]


def run_point(scenario: Scenario, point: Point, scoring: Scoring, fresh: bool = False) -> Outcome:
    """Co-simulate one point and score it: its row (run, arm, seed, swept values, status, message,
    metrics, wall_s) and, if asked, its log. The instances are this thread's for the scenario,
    reset (``fresh``: new ones, freed after the run)."""
    start, cpu = time.perf_counter(), time.thread_time()
    memory = MemoryLog(f"<{point.run}>")
    master_s = math.nan
    values: dict[str, object] = {}
    call = time.perf_counter()
    try:
        result = run_master(scenario, [memory], session=None if fresh else session_for(scenario))
        status, message, master_s = str(result.status), result.message, result.wall_seconds
    except Exception as exc:  # a mistake the probe could not see: this run's failure, not the sweep's
        status, message = str(RunStatus.ERROR), f"{type(exc).__name__}: {exc}"
    call = time.perf_counter() - call
    if memory.result is not None:
        try:
            with np.errstate(all="ignore"), warnings.catch_warnings():  # huge values of a run near divergence
                warnings.simplefilter("ignore", RuntimeWarning)
                values = metrics.compute(metrics.signals(memory.log(), point.run), scoring.window,
                                         scoring.excitation_window, only=scoring.metrics)
        except Exception as exc:  # e.g. no sample recorded before a divergence
            message = f"{message}; metrics: {type(exc).__name__}: {exc}".lstrip("; ")
    row: dict[str, object] = {"run": point.run, "arm": point.arm, "seed": point.seed, **point.values,
                              "status": status, "message": message}
    for key in scoring.metrics:
        value = values.get(key)
        row[key] = float(value) if isinstance(value, int | float) and math.isfinite(value) else None
    log = None
    if memory.result is not None and (scoring.logs == "all" or (scoring.logs == "failed"
                                                                  and status != RunStatus.COMPLETED)):
        log = _mcap(memory)
    row["wall_s"] = time.perf_counter() - start
    return Outcome(row, log, master_s, time.thread_time() - cpu, call)


def _mcap(memory: MemoryLog) -> bytes:
    """The kept run written by the recorder, as the file's bytes."""
    with tempfile.TemporaryDirectory(prefix="frictwin-sweep-") as tmp:
        path = Path(tmp) / "run.mcap"
        memory.replay(McapRecorder(path))
        return path.read_bytes()
