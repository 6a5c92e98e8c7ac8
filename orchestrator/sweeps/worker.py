"""One run of a sweep, as a worker does it: ``run_point(scenario, point, scoring) -> Outcome``.

The run is co-simulated into memory (``MemoryLog``) and scored by the studies' code, so a row
equals a ``frictwin run`` of that point scored by ``frictwin study``; a failing model is a row
with its status, never an exception, and the log is returned as bytes only when asked for. Each
worker thread keeps a ``Session`` per scenario, so its FMUs are reset rather than loaded again
(a reset instance reproduces a new one bit for bit). A task's runs are co-simulated in groups
and then scored together (``simulate``, ``score_group``): the same rows, less time.
"""

from __future__ import annotations

import math
import queue
import tempfile
import threading
import time
import warnings
from collections.abc import Iterable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from orchestrator.cosim.run.master import Master
from orchestrator.cosim.run.master import run as run_master
from orchestrator.cosim.run.observers import Result
from orchestrator.cosim.run.reuse import Session
from orchestrator.cosim.run.scenario import Scenario
from orchestrator.cosim.status import RunStatus
from orchestrator.logs.memory_log import MemoryLog
from orchestrator.logs.recorder import McapRecorder
from orchestrator.studies import metrics
from orchestrator.sweeps.points import Point


@dataclass(frozen=True)
class Scoring:
    """How the runs of one arm are scored and kept."""

    window: tuple[float, float]
    excitation_window: float
    metrics: tuple[str, ...]
    logs: str = "none"  # "none", "failed" or "all": which runs return their log
    step_timeout: float | None = None  # seconds one FMI call may take (None: no limit); longer: HUNG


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


#: runs scored together, after their masters (scoring right after each master finds the caches
#: filled by the co-simulation); at most this many runs' samples, and at most SCORE_BYTES of them
SCORE_GROUP = 32
SCORE_BYTES = 64 << 20


@dataclass
class Simulated:
    """A run co-simulated into memory, not yet scored (``simulate``, then ``score_group``)."""

    point: Point
    scoring: Scoring
    memory: MemoryLog
    status: str
    message: str
    master_s: float
    call_s: float
    seconds: float  # run_point's wall time so far
    cpu_s: float  # and its thread's CPU time


def run_point(scenario: Scenario, point: Point, scoring: Scoring, fresh: bool = False) -> Outcome:
    """Co-simulate one point and score it: its row (run, arm, seed, swept values, status, message,
    metrics, wall_s) and, if asked, its log. The instances are this thread's for the scenario,
    reset (``fresh``: new ones, freed after the run)."""
    return score_group([simulate(scenario, point, scoring, fresh)])[0]


def run_points(runs: Iterable[tuple[Scenario, Point, Scoring]]) -> list[Outcome]:
    """``run_point`` of each run, in order, the masters of a group (``SCORE_GROUP``) before their
    scoring; the same outcomes."""
    outcomes: list[Outcome] = []
    group: list[Simulated] = []
    held = 0
    for scenario, point, scoring in runs:
        group.append(simulate(scenario, point, scoring))
        held += group[-1].memory.nbytes
        if len(group) >= SCORE_GROUP or held >= SCORE_BYTES:
            outcomes += score_group(group)
            group, held = [], 0
    return outcomes + (score_group(group) if group else [])


def simulate(scenario: Scenario, point: Point, scoring: Scoring, fresh: bool = False) -> Simulated:
    """The first half of ``run_point``: the co-simulation, its samples kept in memory; with a
    step timeout in this thread's runner (``_Runner``), so that a hung run is one row."""
    if scoring.step_timeout is None:
        return _simulate(scenario, point, scoring, fresh)
    runner = getattr(_LOCAL, "runner", None)
    if runner is None or runner.abandoned:
        runner = _LOCAL.runner = _Runner()
    return runner.simulate(scenario, point, scoring, fresh)


def _simulate(scenario: Scenario, point: Point, scoring: Scoring, fresh: bool, job: _Job | None = None) -> Simulated:
    start, cpu = time.perf_counter(), time.thread_time()
    memory = MemoryLog(f"<{point.run}>")
    master_s = math.nan
    call = time.perf_counter()
    try:
        session = None if fresh else session_for(scenario)
        if job is None:
            result = run_master(scenario, [memory], session=session, from_state=point.from_state)
        else:
            job.memory = memory
            options = {"step_timeout": scoring.step_timeout, "session": session, "from_state": point.from_state}
            result = _SweepMaster(job, scenario, [memory], **options).run()
        status, message, master_s = str(result.status), result.message, result.wall_seconds
    except Exception as exc:  # a mistake the probe could not see: this run's failure, not the sweep's
        status, message = str(RunStatus.ERROR), f"{type(exc).__name__}: {exc}"
    call = time.perf_counter() - call
    return Simulated(
        point, scoring, memory, status, message, master_s, call, time.perf_counter() - start, time.thread_time() - cpu
    )


HUNG = "hung"  # the status of a run one of whose FMI calls outlasted the step timeout


class _Job:
    """One run handed to a runner: ended by the runner (its Simulated) or, first, by the
    watchdog (hung)."""

    def __init__(self, args: tuple) -> None:
        self.args, self.started, self.cpu = args, time.perf_counter(), time.thread_time()
        self.memory: MemoryLog | None = None
        self.outcome: Simulated | None = None
        self._lock = threading.Lock()
        self.done = threading.Event()

    def end(self, outcome: Simulated) -> bool:
        with self._lock:
            if self.outcome is not None:
                return False
            self.outcome = outcome
        self.done.set()
        return True

    def hung(self, result: Result) -> None:
        """The run's FMU call outlasted the step timeout (the watchdog's thread): its row holds
        the samples up to the last flush, its log (if kept) says ``error`` and why."""
        scenario, point, scoring, _ = self.args
        kept = None
        if self.memory is not None and self.memory.info is not None:
            kept = MemoryLog(self.memory.path)
            self.memory.replay(kept)  # the batches handed over so far, copied
            kept.end(result)
        seconds = time.perf_counter() - self.started
        self.end(
            Simulated(
                point,
                scoring,
                kept or MemoryLog(f"<{point.run}>"),
                HUNG,
                result.message,
                math.nan,
                seconds,
                seconds,
                math.nan,
            )
        )


class _SweepMaster(Master):
    """The master of a run in a runner: a call that outlasts the step timeout ends the run, not
    the worker process, which serves the sweep's other runs (``Master._give_up`` ends it)."""

    def __init__(self, job: _Job, *args, **options) -> None:
        super().__init__(*args, **options)
        self.job, self.thread = job, threading.current_thread()

    def _give_up(self, status: RunStatus, message: str) -> None:
        if threading.current_thread() is self.thread:  # an FMU called exit(): the process ends anyway
            super()._give_up(status, message)
            return
        with self._ending:
            if self._ended and not self.marker.in_call(self.marker.current):
                return  # the run ended meanwhile
            self._stop[0] = True  # should the call ever return, the run stops there
            self.job.hung(replace(self._result, status=status, message=message))


class _Runner:
    """A thread that co-simulates the runs of one worker thread, which waits for each: when a run's
    FMU call hangs, the waiting thread takes its row and goes on with a new runner, leaving this
    one to the call (and to end, should the call return)."""

    def __init__(self) -> None:
        self.jobs: queue.SimpleQueue = queue.SimpleQueue()
        self.abandoned = False
        threading.Thread(target=self._loop, name="frictwin-sweep-runner", daemon=True).start()

    def simulate(self, scenario: Scenario, point: Point, scoring: Scoring, fresh: bool) -> Simulated:
        job = _Job((scenario, point, scoring, fresh))
        self.jobs.put(job)
        job.done.wait()
        if job.outcome.status == HUNG:
            self.abandoned = True
            self.jobs.put(None)
        return job.outcome

    def _loop(self) -> None:
        while (job := self.jobs.get()) is not None:
            outcome = _simulate(*job.args, job)
            if not job.end(outcome):  # hung, and then the call returned after all
                return


def score_group(runs: list[Simulated]) -> list[Outcome]:
    """The second half of ``run_point`` for each run: its row, and its log if asked for, the same
    as alone; the metrics of the runs scored alike are computed together (``metrics.compute_runs``),
    and each run's ``wall_s`` and ``cpu_s`` count an equal share of that."""
    start, cpu = time.perf_counter(), time.thread_time()
    alike: dict[tuple, list[int]] = {}
    for i, run in enumerate(runs):
        if run.memory.result is not None:
            key = (tuple(run.scoring.window), run.scoring.excitation_window, run.scoring.metrics)
            alike.setdefault(key, []).append(i)
    values: dict[int, dict | Exception] = {}
    with np.errstate(all="ignore"), warnings.catch_warnings():  # huge values of a run near divergence
        warnings.simplefilter("ignore", RuntimeWarning)
        for members in alike.values():
            values.update(zip(members, _values([runs[i] for i in members]), strict=True))
    share, cpu_share = (time.perf_counter() - start) / len(runs), (time.thread_time() - cpu) / len(runs)
    return [_outcome(run, values.get(i, {}), share, cpu_share) for i, run in enumerate(runs)]


def _values(runs: list[Simulated]) -> list[dict | Exception]:
    """The metrics of runs scored alike, computed together; when that fails, each run's alone (the
    failure, e.g. no sample recorded before a divergence, is that run's)."""
    scoring = runs[0].scoring
    try:
        signals = [metrics.signals(run.memory.log(), run.point.run) for run in runs]
        return metrics.compute_runs(signals, scoring.window, scoring.excitation_window, only=scoring.metrics)
    except Exception as exc:
        return [exc] if len(runs) == 1 else [v for run in runs for v in _values([run])]


def _outcome(run: Simulated, values: dict | Exception, share: float, cpu_share: float) -> Outcome:
    """A scored run's row and log; ``share``, ``cpu_share``: its part of the metrics' time."""
    start, cpu = time.perf_counter(), time.thread_time()
    point, scoring, memory, message = run.point, run.scoring, run.memory, run.message
    if isinstance(values, Exception):
        message, values = f"{message}; metrics: {type(values).__name__}: {values}".lstrip("; "), {}
    row: dict[str, object] = {
        "run": point.run,
        "arm": point.arm,
        "seed": point.seed,
        **point.values,
        "status": run.status,
        "message": message,
    }
    for key in scoring.metrics:
        value = values.get(key)
        row[key] = float(value) if isinstance(value, int | float) and math.isfinite(value) else None
    log = None
    if memory.result is not None and (
        scoring.logs == "all" or (scoring.logs == "failed" and run.status != RunStatus.COMPLETED)
    ):
        log = _mcap(memory)
    row["wall_s"] = run.seconds + share + time.perf_counter() - start
    return Outcome(row, log, run.master_s, run.cpu_s + cpu_share + time.thread_time() - cpu, run.call_s)


def _mcap(memory: MemoryLog) -> bytes:
    """The kept run written by the recorder, as the file's bytes."""
    with tempfile.TemporaryDirectory(prefix="frictwin-sweep-") as tmp:
        path = Path(tmp) / "run.mcap"
        memory.replay(McapRecorder(path))
        return path.read_bytes()
