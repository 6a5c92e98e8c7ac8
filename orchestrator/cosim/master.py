"""The master: runs one scenario and maps how it ended to a Result.

It builds the system, lets the algorithm (``cosim.algorithm``) initialise it and the
execution loop (``cosim.execution``) run it with its observers, answers Ctrl-C and SIGTERM
by stopping at the next step boundary, and turns every way a run can end into a status:
completed, terminated (an FMU asked to stop: the run ends at that communication point),
diverged (a non-finite value, or an FMU reporting divergence), error (an FMU error),
interrupted. A failing model never raises out of ``run``; a user mistake does.
"""

from __future__ import annotations

import signal
import threading
import time

from orchestrator.cosim.algorithm import AFTER_STEP, AFTER_TRANSFER, Algorithm, Terminated
from orchestrator.cosim.execution import Execution, NonFinite
from orchestrator.cosim.interfaces import Observer, Result, RunInfo, run_description
from orchestrator.cosim.scenario import Scenario
from orchestrator.cosim.slaves import SlaveError
from orchestrator.cosim.status import RunStatus
from orchestrator.cosim.system import System
from orchestrator.cosim.timebase import NS
from orchestrator.errors import UserError

__all__ = ["AFTER_STEP", "AFTER_TRANSFER", "Master", "Observer", "Result", "RunInfo", "run"]


class Master:
    """Runs one scenario; ``run()`` returns a Result and never raises for a failing model."""

    def __init__(self, scenario: Scenario, observers: list[Observer] = (), sample: str = AFTER_STEP) -> None:
        self.scenario = scenario
        self.observers = list(observers)
        self.sample = sample
        self._stop = [False]

    def run(self) -> Result:
        s = self.scenario
        try:
            system = System(s)
        except UserError as exc:
            raise UserError(f"{s.label}: {exc}") from None
        previous = {}
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                previous[sig] = signal.signal(sig, self._request_stop)
        try:
            return self._execute(system)
        finally:
            for sig, handler in previous.items():
                signal.signal(sig, handler)
            system.close()

    def _request_stop(self, signum, frame) -> None:
        """Ctrl-C or SIGTERM: stop at the end of the current step; a second one stops at once."""
        if self._stop[0]:
            raise KeyboardInterrupt
        self._stop[0] = True

    def _execute(self, system: System) -> Result:
        algorithm = Algorithm(system, self.scenario, self.sample)
        info = RunInfo(self.scenario, system, algorithm.columns, run_description(self.scenario, system))
        result = Result(notes=list(system.notes))
        execution = Execution(algorithm, self.observers, result, self._stop)
        clock = time.perf_counter()
        for obs in self.observers:
            obs.begin(info)
        try:
            algorithm.initialize()
            execution.run()
        except Terminated as exc:
            self._terminated(result, exc, algorithm, execution)
        except KeyboardInterrupt:
            self._end(result, RunStatus.INTERRUPTED, f"interrupted at step {execution.k}", execution)
        except NonFinite as exc:
            result.status, result.message = RunStatus.DIVERGED, str(exc)
        except SlaveError as exc:
            self._end(result, RunStatus.DIVERGED if exc.diverged else RunStatus.ERROR, str(exc), execution)
        result.wall_seconds = time.perf_counter() - clock
        for obs in self.observers:
            obs.end(result)
        return result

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


def run(scenario: Scenario, observers: list[Observer] = (), sample: str = AFTER_STEP) -> Result:
    """Co-simulate a scenario with the given observers (``sample``: see ``cosim.algorithm``)."""
    return Master(scenario, observers, sample).run()
