"""The master: runs one scenario and maps how it ended to a Result.

It builds the system, lets the algorithm initialise it and the execution loop run it with its
observers, stops at the next step boundary on Ctrl-C or SIGTERM, and turns every end into a
status: completed, terminated, diverged, error, interrupted. A failing model never raises out
of ``run``; a user mistake does, and so does an observer that fails, after every observer has
ended. What the main thread cannot stop (a call that never returns, one longer than
``step_timeout``) the watchdog gives up: the logs keep the samples up to the last flush.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import time
from dataclasses import replace

from orchestrator.cosim.run.algorithm import AFTER_STEP, AFTER_TRANSFER, Algorithm, Terminated
from orchestrator.cosim.run.loop import Execution, NonFinite
from orchestrator.cosim.run.observers import Observer, Result, RunInfo
from orchestrator.cosim.run.reuse import Session
from orchestrator.cosim.run.scenario import Scenario
from orchestrator.cosim.run.system import System
from orchestrator.cosim.slaves import SlaveError
from orchestrator.cosim.slaves.isolated import TIMEOUT_SHARE
from orchestrator.cosim.status import RunStatus
from orchestrator.cosim.supervision import guard
from orchestrator.cosim.supervision.controls import RunControls, hooked_exchange
from orchestrator.cosim.supervision.pacing import Pacer
from orchestrator.cosim.supervision.watchdog import Watchdog
from orchestrator.cosim.timebase import NS
from orchestrator.errors import UserError

__all__ = ["AFTER_STEP", "AFTER_TRANSFER", "Master", "Observer", "Result", "RunInfo", "run"]

_SAID_NO_GUARD = [False]  # the missing native guard is noted once per process


class Master:
    """Runs one scenario; ``run()`` returns a Result and never raises for a failing model.
    ``step_timeout``: seconds one FMI call may take before the instance is declared hung.
    ``realtime``: pace every communication point to the wall clock, scaled by this factor
    (``cosim.pacing``; the statistics go into ``Result.timing``); ``controls``: apply the
    parameter changes asked for there at the next communication point (``cosim.controls``);
    ``batch_ns``: the observers' batch length (default one simulated second); ``session``: reuse
    the slaves it keeps from earlier runs, reset, and keep this run's for the next
    (``cosim.reuse``)."""

    def __init__(
        self,
        scenario: Scenario,
        observers: list[Observer] = (),
        sample: str = AFTER_STEP,
        step_timeout: float | None = None,
        *,
        realtime: float | None = None,
        controls: RunControls | None = None,
        batch_ns: int | None = None,
        session: Session | None = None,
    ) -> None:
        self.scenario = scenario
        self.session = session
        self.observers = list(observers)
        self.sample = sample
        self.step_timeout = step_timeout
        self.pacer = None if realtime is None else Pacer(realtime, scenario.step_ns, scenario.n_steps + 1)
        self.controls, self.batch_ns = controls, batch_ns
        self.marker = guard.CallMarker()
        self._stop = [False]
        self._ending = threading.Lock()  # held while the run ends, by the main thread or the watchdog
        self._ended = False
        self._result = Result()
        self._clock = time.perf_counter()

    def run(self) -> Result:
        s = self.scenario
        main = threading.current_thread() is threading.main_thread()
        previous = {}
        if main:
            for sig in (signal.SIGINT, signal.SIGTERM):
                previous[sig] = signal.signal(sig, self._request_stop)
        watchdog = Watchdog(self.marker, self._give_up, self.step_timeout)
        watchdog.start(signals=main)
        notes = self._arm() if main else []
        try:
            self.marker.view[0] = self.marker.loading
            try:
                system = System(s, self.session)
            except UserError as exc:
                raise UserError(f"{s.label}: {exc}") from None
            for slave in system.slaves.values():  # an isolated child answers within the step timeout
                if getattr(slave, "isolated", False) and self.step_timeout is not None:
                    slave.call_timeout = self.step_timeout * TIMEOUT_SHARE
            try:
                return self._execute(system, notes)
            finally:
                self.marker.view[0] = self.marker.closing
                system.close()
        finally:
            self.marker.disarm()
            watchdog.stop()
            for sig, handler in previous.items():
                signal.signal(sig, handler)

    def _arm(self) -> list[str]:
        """Let the native guard name a crashing call; the note when it is missing (once)."""
        if self.marker.arm("", self._exited):
            return []
        if guard.native() is None and not _SAID_NO_GUARD[0]:
            _SAID_NO_GUARD[0] = True
            return [guard.MISSING_NOTE]
        return []

    def _request_stop(self, signum, frame) -> None:
        """Ctrl-C or SIGTERM: stop at the end of the current step (never raises: the log must be
        finished; the watchdog ends a run that does not stop)."""
        self._stop[0] = True

    def _execute(self, system: System, notes: list[str]) -> Result:
        algorithm = Algorithm(system, self.scenario, self.sample, self.marker)
        info = RunInfo(self.scenario, system, algorithm.columns)
        result = self._result = Result(notes=list(system.notes) + notes)
        execution = Execution(algorithm, self.observers, result, self._stop, self.batch_ns)
        self._clock = time.perf_counter()
        for i, obs in enumerate(self.observers):
            try:
                obs.begin(info)
            except BaseException:
                self._end_observers(
                    self.observers[:i], replace(result, status=RunStatus.ERROR, message="an output could not be opened")
                )
                raise
        self.marker.note("; ".join(n for obs in self.observers if (n := obs.crash_note())))
        failure = None
        try:
            algorithm.initialize()
            self._hook(algorithm, system)
            execution.run()
        except Terminated as exc:
            self._terminated(result, exc, algorithm, execution)
        except KeyboardInterrupt:
            self._end(result, RunStatus.INTERRUPTED, f"interrupted at step {execution.k}", execution)
        except NonFinite as exc:
            result.status, result.message = RunStatus.DIVERGED, str(exc)
        except SlaveError as exc:
            self._end(result, RunStatus.DIVERGED if exc.diverged else RunStatus.ERROR, str(exc), execution)
        except Exception as exc:  # an observer that cannot write, or a fault of ours: the log still ends
            failure = exc
            result.status, result.message = (
                RunStatus.ERROR,
                f"{type(exc).__name__}: {exc}" if not isinstance(exc, UserError) else str(exc),
            )
        self.marker.view[0] = guard.IDLE
        result.wall_seconds = time.perf_counter() - self._clock
        if self.pacer is not None:
            result.timing.update(self.pacer.statistics())
        with self._ending:
            self._ended = True
            failure = self._end_observers(self.observers, result) or failure
        if failure is not None:
            raise failure
        return result

    @staticmethod
    def _end_observers(observers: list[Observer], result: Result) -> Exception | None:
        """``end`` every observer, whatever the others do; the last exception one raised."""
        failure = None
        for obs in observers:
            try:
                obs.end(result)
            except Exception as exc:
                failure = exc
        return failure

    def _hook(self, algorithm: Algorithm, system: System) -> None:
        """Realtime pacing and run controls: the exchange of every point first waits for its wall
        time and applies the parameter changes asked for (nothing changes without them)."""
        if self.controls is not None:
            self.controls.bind(system)
        algorithm.before = hooked_exchange(
            algorithm.before, self.scenario, self._stop, self.pacer, self.controls, self.observers, self.marker
        )

    def _terminated(self, result: Result, exc: Terminated, algorithm: Algorithm, execution: Execution) -> None:
        """Slaves asked to stop in the step from point k: the run ends at point k + 1 (sampled there
        if every one of them reached it), status terminated."""
        s, k = self.scenario, execution.k + 1
        t_ns = s.start_ns + k * s.step_ns
        names = ", ".join(f"'{n}' ({algorithm.system.slaves[n].model})" for n in exc.stopped)
        at = min(exc.stopped.values())
        message = f"instance {names} asked to stop at t={at:.9g} s"
        if exc.complete:
            try:
                algorithm.final_sample(k, t_ns / NS, set(exc.stopped))
                execution.sample(t_ns)
            except SlaveError as err:
                message += f"; the sample at t={t_ns / NS:.9g} s could not be taken ({err})"
        else:
            message += f", within the step from t={exc.t:.9g} s: the log ends there"
        self._end(result, RunStatus.TERMINATED, message, execution)

    @staticmethod
    def _end(result: Result, status: RunStatus, message: str, execution: Execution) -> None:
        """A run stopped early: keep the rows recorded before it stopped."""
        result.status, result.message = status, message
        try:
            execution.salvage()
        except NonFinite as exc:
            result.status, result.message = RunStatus.DIVERGED, str(exc)

    # -- ends the main thread cannot reach ----------------------------------------------

    def _give_up(self, status: RunStatus, message: str) -> None:
        """End the run from another thread (or from inside an FMU's exit()): every observer that
        can finishes its log with what it has written, two lines say so, the process exits.
        Returns (and nothing happens) when the main thread has ended the logs meanwhile and is
        not stuck in an FMU call."""
        with self._ending:
            if self._ended:
                if not self.marker.in_call(self.marker.current):
                    return
                message = f"{message} (after the run had ended; its logs are finished)"
            r = replace(self._result, status=status, message=message, wall_seconds=time.perf_counter() - self._clock)
            kept = []
            for obs in [] if self._ended else self.observers:
                try:
                    where = obs.abandon(r)
                except Exception as exc:  # noqa: BLE001 - said, then the process ends anyway
                    where = f"not finished ({exc})"
                if where:
                    kept.append(where)
            print(f"frictwin: run {status}: {message}", file=sys.stderr)
            for where in kept:
                print(f"log kept: {where}", file=sys.stderr)
            sys.stderr.flush()
            os._exit(status.exit_code)

    def _exited(self, code: int) -> None:
        """An FMU called exit() during its call (the native guard's callback)."""
        self._give_up(RunStatus.ERROR, f"{self.marker.describe() or 'an FMU'} called exit({code})")


def run(
    scenario: Scenario,
    observers: list[Observer] = (),
    sample: str = AFTER_STEP,
    step_timeout: float | None = None,
    **options,
) -> Result:
    """Co-simulate a scenario with the given observers (``sample``: see ``cosim.algorithm``;
    ``step_timeout`` and ``options`` (``realtime``, ``controls``, ``batch_ns``, ``session``): see
    ``Master``)."""
    return Master(scenario, observers, sample, step_timeout, **options).run()
