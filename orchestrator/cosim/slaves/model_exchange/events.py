"""One ME instance from communication point to communication point: integration and events.

``Integration`` holds what persists between points (the time reached, the next time event,
CVODE) and runs the FMI event protocol: integrate to the step's end, the next time event or a
state event, whichever is first; on an event iterate the discrete states in event mode and
restart CVODE from the FMU's states. An FMU asking to terminate ends it there. Failing FMI calls
raise ``Failed`` (CVODE's ``IntegratorError``); the slave turns them into statuses and messages.
"""

from __future__ import annotations

from collections.abc import Callable

from orchestrator.cosim.slaves.model_exchange.calls import MeCalls
from orchestrator.cosim.slaves.model_exchange.cvode import Cvode
from orchestrator.cosim.status import LAST_SUCCESS, FmiStatus

#: events (and event iterations) one communication step may hold before it fails
MAX_EVENTS = 10_000

#: the event iteration's call, by FMI version (for messages)
_UPDATE = {1: "eventUpdate", 2: "newDiscreteStates", 3: "updateDiscreteStates"}

INIT, CONTINUOUS, EVENT, TERMINATED = "initialization", "continuous-time", "event", "terminated"


class Failed(Exception):
    """An FMI call outside CVODE's callbacks returned a failing status."""

    def __init__(self, what: str, status: int) -> None:
        super().__init__(what)
        self.status = status


def ok(what: str, status: int) -> None:
    """Raise Failed when ``status`` is worse than a warning."""
    if status > LAST_SUCCESS:
        raise Failed(what, status)


class Integration:
    """The continuous-time and event state of one ME instance (``log`` receives its messages)."""

    def __init__(self, calls: MeCalls, needs_completed_step: bool, label: str, log: Callable[[str], None]) -> None:
        self.calls, self.label, self.log = calls, label, log
        self.needs_completed_step = needs_completed_step
        self.mode = INIT
        self.t = 0.0
        self.next_event: float | None = None
        self.integrator: Cvode | None = None
        self.terminated = False
        self.terminated_at: float | None = None
        self.events = {"time": 0, "state": 0, "step": 0, "input": 0}  # events handled, by cause
        self._nominals = False  # the FMU said the nominals changed: new absolute tolerances
        self.clocks = None  # FMI 3.0 clocks (``me_clocks.ClockedModelExchange``): ticks are time events

    def initial_event(self, nx: int, nz: int, tolerance: float) -> None:
        """After exitInitializationMode: the initial event iteration, then CVODE on nx states and
        nz indicators (none without either)."""
        self.mode = EVENT
        self.iterate()
        if not self.terminated and (nx or nz):
            self.integrator = Cvode(self.calls, nx, nz, self.t, tolerance)

    def advance(self, t1: float, eps: float) -> int:
        """Integrate to t1 (times within eps are one instant), handling every event on the way."""
        for _ in range(MAX_EVENTS):
            if self.terminated:
                return FmiStatus.DISCARD
            if t1 - self.t <= eps:
                return FmiStatus.OK
            self._substep(t1, eps)
        raise Failed(f"more than {MAX_EVENTS} events in one communication step", FmiStatus.ERROR)

    def _substep(self, t1: float, eps: float) -> None:
        nxt = self.next_event
        if self.clocks is not None:
            nxt = self.clocks.next_tick(nxt, t1 - eps)
        time_event = nxt is not None and nxt <= t1 + eps
        tout = max(nxt, self.t) if time_event else t1
        state_event = False
        if self.integrator is not None and tout - self.t > eps:
            state_event, reached = self.integrator.advance(tout)
            time_event = time_event and reached >= nxt - eps  # a state event may come first
        else:  # no states and no indicators, or a time event now
            ok("setTime", self.calls.set_time(tout))
            reached = tout
        self.t = reached
        step_event = self._completed_step()
        if self.terminated or not (state_event or time_event or step_event):
            return
        for kind, happened in (("time", time_event), ("state", state_event), ("step", step_event)):
            self.events[kind] += happened
        self.enter_event_mode()
        self.iterate()
        self.restart()

    def _completed_step(self) -> bool:
        if not self.needs_completed_step:
            return False
        status, enter, terminate = self.calls.completed_step()
        ok("completedIntegratorStep", status)
        if terminate:
            self._terminate()
        return enter

    def enter_event_mode(self) -> None:
        ok("enterEventMode", self.calls.enter_event_mode())
        self.mode = EVENT

    def iterate(self) -> None:
        """Event iteration at the current time (in event mode), then continuous-time mode, unless
        the FMU asks to terminate."""
        if self.clocks is not None:
            self.clocks.before_iteration(self.t)
        for _ in range(MAX_EVENTS):
            update = self.calls.update_discrete_states()
            ok(_UPDATE[self.calls.version], update.status)
            self._nominals = self._nominals or update.nominals_changed
            if update.terminate:
                self._terminate()
                return
            if not update.again:
                break
        else:
            raise Failed(
                f"event iteration at t={self.t:.9g} s did not converge in {MAX_EVENTS} iterations", FmiStatus.ERROR
            )
        self.next_event = update.next_time
        if self.clocks is not None:
            self.clocks.after_iteration(self.t)
        ok("enterContinuousTimeMode", self.calls.enter_continuous_time_mode())
        self.mode = CONTINUOUS

    def restart(self) -> None:
        """CVODE starts again from the FMU's states (after an event or an input change)."""
        if self.integrator is not None and not self.terminated:
            self.integrator.restart(self.t, self._nominals)
            self._nominals = False

    def _terminate(self) -> None:
        self.terminated, self.terminated_at, self.mode = True, self.t, TERMINATED
        self.log(f"{self.label} asked to terminate the simulation at t={self.t:.9g} s")

    def set_inputs(self, f: Callable, args: tuple, discrete: bool) -> int:
        """f(*args) sets inputs at the current communication point: discrete ones in event mode
        (then event iteration), continuous ones in continuous-time mode (event iteration if an
        indicator changes sign); CVODE restarts, the right-hand side having jumped."""
        indicators = self.integrator is not None and self.integrator.nz > 0 and not discrete
        if discrete:
            self.enter_event_mode()
        before = self.integrator.indicator_signs() if indicators else None
        status = f(*args)
        if status > LAST_SUCCESS:
            return status
        if indicators:
            after = self.integrator.indicator_signs()
            if before is None or after is None:
                raise Failed("getEventIndicators", FmiStatus.ERROR)
            if after != before:
                discrete = True
                self.enter_event_mode()
        if discrete:
            self.events["input"] += 1
            self.iterate()
        self.restart()
        return status

    def free(self) -> None:
        if self.integrator is not None:
            self.integrator.free()
            self.integrator = None
