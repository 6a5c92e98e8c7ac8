"""The master: runs one scenario and maps how it ended to a Result.

It builds the system, lets the algorithm initialise it and the execution loop run it with its
observers, stops at the next step boundary on Ctrl-C or SIGTERM, and turns every end into a
status: completed, terminated, diverged, error, interrupted. A failing model never raises out
of ``run``; a user mistake does, and so does an observer that fails, after every observer has
ended. What the main thread cannot stop (a call that never returns, one longer than
``step_timeout``) the watchdog gives up: the logs keep the samples up to the last flush.
"""

from __future__ import annotations

import math
import os
import signal
import sys
import threading
import time
from dataclasses import replace

from orchestrator.cosim.run import state
from orchestrator.cosim.run.algorithm import AFTER_STEP, AFTER_TRANSFER, Algorithm, Terminated
from orchestrator.cosim.run.loop import Execution, NonFinite
from orchestrator.cosim.run.observers import Observer, Result, RunInfo
from orchestrator.cosim.run.reuse import Session
from orchestrator.cosim.run.scenario import Scenario
from orchestrator.cosim.run.system import System
from orchestrator.cosim.slaves import SlaveError
from orchestrator.cosim.slaves.isolated import TIMEOUT_SHARE
from orchestrator.cosim.status import RunStatus
from orchestrator.cosim.supervision import guard, interrupts
from orchestrator.cosim.supervision.controls import Change, RunControls, hooked_exchange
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
    (``cosim.reuse``). ``from_state``: continue from a saved state (a ``state.SavedState`` or its
    file); ``save_state``: write the state there at the stop time (or where the run was
    interrupted) and, with ``save_every`` (simulated seconds), at the first pause after each
    multiple of it (``cosim.run.state``)."""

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
        from_state: state.SavedState | str | os.PathLike | None = None,
        save_state: str | os.PathLike | None = None,
        save_every: float | None = None,
    ) -> None:
        self.scenario = scenario
        self.session = session
        self.observers = list(observers)
        self.sample = sample
        self.step_timeout = step_timeout
        self.pacer = None if realtime is None else Pacer(realtime, scenario.step_ns, scenario.n_steps + 1)
        self.controls, self.batch_ns = controls, batch_ns
        if from_state is not None and not isinstance(from_state, state.SavedState):
            from_state = state.read(from_state)
        if from_state is not None:
            state.check_scenario(from_state, scenario)  # before anything is loaded
        self.from_state, self.save_state = from_state, save_state
        self.save_every = None
        if save_every is not None:
            if save_state is None or not 0 < save_every < math.inf:
                raise UserError(
                    f"--save-state-every: expected a positive number of seconds with --save-state, got {save_every!r}"
                )
            self.save_every = max(1, round(save_every * NS / scenario.step_ns))  # in steps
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
        finished; the watchdog ends a run that does not stop). Its repeats once the run has ended
        end nothing more on the command line (``interrupts``)."""
        self._stop[0] = True
        interrupts.taken()

    def _execute(self, system: System, notes: list[str]) -> Result:
        if self.save_state is not None:
            state.refuse_unsaveable(system)
        algorithm = Algorithm(system, self.scenario, self.sample, self.marker)
        restoring = None if self.from_state is None else state.Restoring(self.from_state, algorithm)
        info = RunInfo(self.scenario, system, algorithm.columns)
        result = self._result = Result(notes=list(system.notes) + notes + (restoring.notes if restoring else []))
        execution = Execution(algorithm, self.observers, result, self._stop, self.batch_ns)
        if restoring is not None:
            info.metadata.update(from_state=restoring.saved.source, from_state_time=repr(restoring.saved.time_ns / NS))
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
            if restoring is not None:
                self._restore(restoring, execution, system)
            self._hook(algorithm, system)
            if restoring is not None and restoring.saved.pending:
                self.controls.requeue(restoring.saved.pending)
            if self.save_every is not None:
                execution.checkpoint = self._checkpointer(algorithm, execution.first)
            execution.run()
            self._save(algorithm, execution.k, result)
        except BaseException as exc:  # noqa: BLE001 - each ending is a status (``settle``)
            failure = settle(result, exc, algorithm, execution)
            if result.status == RunStatus.INTERRUPTED and failure is None:
                failure = self._saved_or_failure(algorithm, execution.k, result)
        self.marker.view[0] = guard.IDLE
        result.wall_seconds = time.perf_counter() - self._clock
        if self.pacer is not None:
            result.timing.update(self.pacer.statistics())
        if algorithm.loop is not None:
            result.timing.update(algorithm.loop.statistics())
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

    def _restore(self, restoring: state.Restoring, execution: Execution, system: System) -> None:
        """The saved state put back, its changed parameters set and heard of by every observer;
        the pacer counts from the state's point; live changes that were waiting will apply at
        the next point (run controls are made for them)."""
        k, t_ns = restoring.saved.k, restoring.saved.time_ns
        for change, old, error in restoring.apply(execution):
            record = Change(t_ns, k, k, t_ns, f"{change.instance}.{change.name}", old, change.value, error)
            if error:
                raise UserError(f"{record.name}: the instance refused {change.value!r} at t={t_ns / NS:g} s: {error}")
            for obs in self.observers:
                obs.changed(record)
        if self.pacer is not None:
            self.pacer = _Shifted(self.pacer, k)
        if restoring.saved.pending and self.controls is None:
            self.controls = RunControls()

    def _checkpointer(self, algorithm: Algorithm, first: int):
        """What the loop calls where it pauses: the state written at the first pause after each
        multiple of ``save_every`` steps."""
        every, due = self.save_every, [(first // self.save_every + 1) * self.save_every]

        def checkpoint(k: int) -> None:
            if k >= due[0]:
                due[0] = (k // every + 1) * every
                state.write(state.capture(algorithm, k, self._waiting()), self.save_state)

        return checkpoint

    def _waiting(self) -> list:
        return self.controls.waiting() if self.controls is not None else []

    def _save(self, algorithm: Algorithm, k: int, result: Result) -> None:
        """The state at point k into ``save_state`` (when asked), said in the result's notes."""
        if self.save_state is None:
            return
        state.write(state.capture(algorithm, k, self._waiting()), self.save_state)
        t = (self.scenario.start_ns + k * self.scenario.step_ns) / NS
        result.notes.append(f"state at t={t:g} s saved: {self.save_state}")

    def _saved_or_failure(self, algorithm: Algorithm, k: int, result: Result) -> Exception | None:
        try:
            self._save(algorithm, k, result)
        except Exception as exc:  # noqa: BLE001 - the run's log still ends
            return exc
        return None

    def _hook(self, algorithm: Algorithm, system: System) -> None:
        """Realtime pacing and run controls: the exchange of every point first waits for its wall
        time and applies the parameter changes asked for (nothing changes without them)."""
        if self.controls is not None:
            self.controls.bind(system)
        algorithm.before = hooked_exchange(
            algorithm.before, self.scenario, self._stop, self.pacer, self.controls, self.observers, self.marker
        )

    # -- ends the main thread reaches ---------------------------------------------------

    @staticmethod
    def _terminated(result: Result, exc: Terminated, algorithm: Algorithm, execution: Execution) -> None:
        """Slaves asked to stop in the step from point k: the run ends at point k + 1 (sampled there
        if every one of them reached it), status terminated."""
        s, k = algorithm.scenario, execution.k + 1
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
        Master._end(result, RunStatus.TERMINATED, message, execution)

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


def settle(result: Result, exc: BaseException, algorithm: Algorithm, execution: Execution) -> Exception | None:
    """How a run's loop ended, ``exc`` being what it raised, as ``result``'s status and message;
    the exception to raise once the observers have ended (None: a failing model, not ours)."""
    if isinstance(exc, Terminated):
        Master._terminated(result, exc, algorithm, execution)
    elif isinstance(exc, KeyboardInterrupt):
        Master._end(result, RunStatus.INTERRUPTED, f"interrupted at step {execution.k}", execution)
    elif isinstance(exc, NonFinite):
        result.status, result.message = RunStatus.DIVERGED, str(exc)
    elif isinstance(exc, SlaveError):
        Master._end(result, RunStatus.DIVERGED if exc.diverged else RunStatus.ERROR, str(exc), execution)
    elif isinstance(exc, Exception):  # an observer that cannot write, or a fault of ours: the log still ends
        result.status, result.message = (
            RunStatus.ERROR,
            f"{type(exc).__name__}: {exc}" if not isinstance(exc, UserError) else str(exc),
        )
        return exc
    else:
        raise exc
    return None


class _Shifted:
    """A pacer for a run that starts at point ``first``: point k waits as point k - first would."""

    def __init__(self, pacer: Pacer, first: int) -> None:
        self.pacer, self.first = pacer, first

    def wait(self, k: int, stop: list[bool] | None = None) -> None:
        self.pacer.wait(k - self.first, stop)

    def statistics(self) -> dict[str, float]:
        return self.pacer.statistics()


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
