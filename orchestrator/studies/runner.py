"""Running studies: every run co-simulated into its log, its metrics, then the figures and reports.

A study (``orchestrator.studies.definitions``) lists runs and figures. Every run is co-simulated
into ``DIR/<study>/<run>.mcap`` and scored from that log; then the figures, ``metrics.json`` and
``report.md`` are written, independent runs and figures spread over worker processes. A run that
diverges is a finding, not a failure. On Ctrl-C or SIGTERM the parent cancels the queued runs and
sends each worker (in its own process group) a SIGINT, so the runs under way finish their logs
as ``interrupted``, and then ends the workers (killed if they have not ended within seconds); a worker whose
parent dies gets SIGTERM (``PR_SET_PDEATHSIG``) and does the same.
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys
import threading
import time
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

from orchestrator.cosim.status import RunStatus
from orchestrator.cosim.timebase import NS
from orchestrator.errors import RunIncomplete
from orchestrator.progress import counter
from orchestrator.studies.definitions import RunDef, Study
from orchestrator.studies.figures import FigureSpec

if TYPE_CHECKING:
    from orchestrator.cosim.run.scenario import Scenario
    from orchestrator.studies.metrics import RunSignals


# ---------------------------------------------------------------- work done in the worker processes

_STOPPED = [False]  # this process was told to stop: no further run starts
_PARENT = [0]  # the parent's pid, in a worker
CANCELLED = "cancelled"  # the status of a run a stopped worker did not start
_PR_SET_PDEATHSIG = 1
#: after the first Ctrl-C, how long the runs under way have to end (the master gives up a hung FMU
#: call after 2 s, at once on a second signal) before the workers are killed
STOP_SECONDS = 5.0
_IDLE_END_SECONDS = 2.0  # how long idle workers have to end when told to
_POLL_SECONDS = 0.05  # how often the parent looks for a stop signal while it waits for its workers


def _worker_init(parent: int) -> None:
    """A worker: its own process group (Ctrl-C reaches the parent only), stop signals that end
    it when idle and its parent is gone, SIGTERM from the kernel when the parent dies."""
    _PARENT[0] = parent
    os.setpgid(0, 0)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, _worker_signal)
    try:
        told = ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0) == 0
    except (OSError, AttributeError):  # not Linux
        told = False
    if os.getppid() != parent:  # the parent died before prctl
        os._exit(128 + signal.SIGTERM)
    if not told:  # no kernel to tell us: a thread watches the parent
        threading.Thread(target=_watch_parent, name="frictwin-parent-watch", daemon=True).start()


def _parent_gone() -> bool:
    return _PARENT[0] != 0 and os.getppid() != _PARENT[0]


def _watch_parent() -> None:
    while not _parent_gone():
        time.sleep(0.5)
    os.kill(os.getpid(), signal.SIGTERM)  # the run under way stops, or the idle worker ends


def _worker_signal(signum, frame) -> None:
    _STOPPED[0] = True
    if _parent_gone():
        os._exit(128 + signum)


def simulate(run: RunDef, mcap: Path, span: float, stop_cap: float | None = None) -> tuple[dict, RunSignals | None]:
    """Co-simulate one run into its log, read the log back, compute its metrics: (metrics, signals);
    an interrupted run (or one a stopped worker does not start): ({"status": ...}, None)."""
    from orchestrator.cosim.run import scenario
    from orchestrator.cosim.run.master import run as run_master
    from orchestrator.logs.reader import read_log
    from orchestrator.logs.recorder import McapRecorder
    from orchestrator.studies import metrics

    if _STOPPED[0]:
        return {"status": CANCELLED}, None
    s = scenario.load(run.scenario)
    stop = _stop_time(run, s)
    if stop_cap is not None:
        stop = min(stop, stop_cap)
    scenario.apply_overrides(s, stop_time=stop, step=run.step, sets=run.sets)
    result = run_master(s, [McapRecorder(mcap, stale="replace")])  # a study's runs are simply run again
    if result.status == RunStatus.INTERRUPTED or _STOPPED[0]:
        _STOPPED[0] = True
        if _parent_gone():
            os._exit(128 + signal.SIGTERM)
        return {"status": RunStatus.INTERRUPTED, "message": result.message}, None
    sig = metrics.signals(read_log(mcap), run.name, run.label)
    values = metrics.compute(sig, run.window, span)
    if result.message:
        values["message"] = result.message
    return values, sig


def draw(spec: FigureSpec, runs: dict[str, RunSignals], directory: Path) -> Path | None:
    """Render one figure (in a worker; None in one told to stop)."""
    from orchestrator.studies.figures import render

    return None if _STOPPED[0] else render(spec, runs, directory)


class _Serial:
    """The executor interface, doing the work at submit time (``--jobs 1``)."""

    def submit(self, fn, *args) -> Future:
        future: Future = Future()
        try:
            future.set_result(fn(*args))
        except BaseException as exc:  # noqa: B036 - handed to the caller through the future
            if isinstance(exc, KeyboardInterrupt):
                raise
            future.set_exception(exc)
        return future

    def shutdown(self, wait: bool = True, cancel_futures: bool = False) -> None: ...


def _stop_time(run: RunDef, s: Scenario) -> float:
    """The run's stop time in seconds: its own, else its scenario's."""
    return run.stop_time if run.stop_time is not None else s.stop_ns / NS


def _cost(run: RunDef) -> float:
    from orchestrator.cosim.run import scenario

    s = scenario.load(run.scenario)
    step = run.step if run.step is not None else s.step_ns / NS
    return _stop_time(run, s) / step * len(s.instances)


def _needed(spec: FigureSpec) -> set[str]:
    keys = set()
    for p in spec.panels:
        keys |= {"x2", "x2_hat"} if p.signal == "speed" else {p.signal}
    return keys


def _figure_data(spec: FigureSpec, signals: dict[str, RunSignals]) -> dict[str, RunSignals]:
    """The runs a figure shows, each with only the series it draws (less to send to a worker)."""
    keys = _needed(spec)
    used = {n for p in spec.panels for n in p.runs}
    return {n: replace(signals[n], series={k: v for k, v in signals[n].series.items() if k in keys}) for n in used}


# ---------------------------------------------------------------- running studies


def run_studies(
    studies: list[Study], out: Path, jobs: int = 2, stop_cap: float | None = None, progress: bool = True
) -> dict[str, dict[str, dict]]:
    """Run every run of the studies, then their figures and reports; metrics by study and run.
    KeyboardInterrupt (Ctrl-C, SIGTERM, an interrupted run) stops them promptly (see the module)."""
    from orchestrator.studies.prepare import ensure_log

    out = Path(out)
    for study in studies:
        (out / study.name).mkdir(parents=True, exist_ok=True)
        for scenario, log in study.prepare:  # the logs its runs replay, before any run reads them
            ensure_log(scenario, log, f"{study.path}: prepare")
    tasks = sorted(((st, run) for st in studies for run in st.runs.values()), key=lambda x: -_cost(x[1]))
    total = len(tasks) + sum(len(st.all_figures()) for st in studies)
    _STOPPED[0] = False
    pool = (
        ProcessPoolExecutor(max_workers=jobs, initializer=_worker_init, initargs=(os.getpid(),))
        if jobs > 1
        else _Serial()
    )
    results: dict[str, dict[str, tuple]] = {st.name: {} for st in studies}
    pending: dict[Future, tuple] = {}
    stopped: list[str] = []  # runs that came back interrupted
    bar = counter("study", "task", total, show=progress)
    asked = _StopAsked()
    try:
        for st, run in tasks:
            if asked.is_set():
                raise KeyboardInterrupt
            future = pool.submit(simulate, run, out / st.name / f"{run.name}.mcap", st.excitation_window, stop_cap)
            pending[future] = ("run", st, run.name)
        while pending:
            done, _ = wait(pending, timeout=_POLL_SECONDS, return_when=FIRST_COMPLETED)
            if asked.is_set():
                raise KeyboardInterrupt
            for future in done:
                kind, st, what = pending.pop(future)
                value = future.result()
                bar.update()
                bar.set_postfix_str(f"{st.name}/{what}", refresh=False)
                if kind != "run":
                    continue
                if value[0]["status"] in (RunStatus.INTERRUPTED, CANCELLED):  # stopped at a step boundary
                    stopped += [f"{st.name}/{what}"] if value[0]["status"] == RunStatus.INTERRUPTED else []
                    raise KeyboardInterrupt
                results[st.name][what] = value
                if len(results[st.name]) == len(st.runs):
                    signals = {name: sig for name, (_, sig) in results[st.name].items()}
                    for spec in st.all_figures():
                        future = pool.submit(draw, spec, _figure_data(spec, signals), out / st.name)
                        pending[future] = ("figure", st, spec.file)
    except BrokenProcessPool:
        under_way = sorted({f"{st.name}/{what}" for kind, st, what in pending.values() if kind == "run"})
        _stop(pool, pending)
        raise RunIncomplete(
            f"a worker process died (an FMU crashed it or exited? see its message above); the "
            f"study stopped; runs not done: {', '.join(under_way[:6])}"
            f"{' ...' if len(under_way) > 6 else ''}"
        ) from None
    except BaseException:
        stopped += _stop(pool, pending)
        if stopped:
            print(
                f"frictwin: study interrupted: {len(stopped)} run(s) under way stopped with their logs "
                f"finished as interrupted ({', '.join(stopped[:4])}{' ...' if len(stopped) > 4 else ''}); "
                f"the queued runs were cancelled",
                file=sys.stderr,
            )
        raise
    finally:
        asked.restore()
        bar.close()
    pool.shutdown()
    return {
        st.name: _write_reports(st, {name: results[st.name][name][0] for name in st.runs}, out / st.name)
        for st in studies
    }


class _StopAsked:
    """Ctrl-C and SIGTERM noted while the study runs (the main loop stops at its next look), not
    raised wherever the parent happens to be (inside concurrent.futures' locks, say). The handler
    only sets a flag: a lock taken in a handler can be the one the interrupted code holds."""

    def __init__(self) -> None:
        self._asked = False
        self._previous: dict = {}
        if threading.current_thread() is threading.main_thread():
            self._previous = {sig: signal.signal(sig, self._note) for sig in (signal.SIGINT, signal.SIGTERM)}

    def _note(self, signum, frame) -> None:
        self._asked = True

    def is_set(self) -> bool:
        return self._asked

    def restore(self) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous = {}


def _stop(pool, pending: dict[Future, tuple]) -> list[str]:
    """Cancel the queued runs, tell every worker to stop (a SIGINT: the run under way stops at a
    step boundary, its log finished) and wait for the runs under way, at most ``STOP_SECONDS``;
    meanwhile a further signal is passed on to the workers (the second ends a hung FMU call at
    once). Then the workers end, or are killed; the runs that were stopped."""
    processes = list((getattr(pool, "_processes", None) or {}).values())

    def passed_on(signum, frame) -> None:
        _signal(processes, signal.SIGINT)

    main = threading.current_thread() is threading.main_thread()
    previous = {sig: signal.signal(sig, passed_on) for sig in (signal.SIGINT, signal.SIGTERM)} if main else {}
    try:
        for future in pending:
            future.cancel()
        _signal(processes, signal.SIGINT)
        under_way = [f for f in pending if not f.cancelled()]
        deadline = time.monotonic() + STOP_SECONDS
        while not all(f.done() for f in under_way) and time.monotonic() < deadline:
            wait(under_way, timeout=0.05)
        pool.shutdown(wait=False, cancel_futures=True)  # the idle workers are told to end
        deadline = time.monotonic() + _IDLE_END_SECONDS
        while any(p.is_alive() for p in processes) and time.monotonic() < deadline:
            time.sleep(0.02)
        _signal([p for p in processes if p.is_alive()], signal.SIGKILL)
        for process in processes:
            process.join(timeout=5)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    stopped = []
    for future, (kind, st, what) in pending.items():
        if kind == "run" and future.done() and not future.cancelled() and future.exception() is None:
            if future.result()[0]["status"] == RunStatus.INTERRUPTED:
                stopped.append(f"{st.name}/{what}")
    return stopped


def _signal(processes: list, sig: int) -> None:
    for process in processes:
        try:
            os.kill(process.pid, sig)
        except (ProcessLookupError, TypeError):
            pass


def _write_reports(study: Study, runs: dict[str, dict], directory: Path) -> dict[str, dict]:
    """The baseline ratios added to the runs' metrics, then metrics.json and report.md; the metrics."""
    from orchestrator.studies.metrics import add_baseline_ratios
    from orchestrator.studies.report import write_metrics, write_report

    for name, run in study.runs.items():
        if run.baseline:
            add_baseline_ratios(runs[name], runs[run.baseline], run.baseline)
    write_metrics(directory / "metrics.json", study.name, runs)
    write_report(directory, study, runs, study.all_figures())
    return runs
