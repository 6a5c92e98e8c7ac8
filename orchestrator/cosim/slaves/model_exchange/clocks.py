"""FMI 3.0 Model Exchange FMUs with Clocks: ``ClockedModelExchange`` (``fmi3_model_exchange``, the
loader's FMI 3.0 ME slave, picks it when the FMU declares a Clock).

The ticks of the time-based input clocks are time events: CVODE stops at each tick inside a
communication step (``Integration.clocks.next_tick``); in the event mode there (and in every
event mode: the initial one, state, step and input events) the input clocks due tick
(``fmi3SetClock``), their clocked inputs are set and clocked outputs held, output clocks are
polled before the event iteration, and the intervals asked again after it. A tick on the end of
a step waits for that point's exchange (``clocks.Clocked``): an event mode of its own there.
"""

from __future__ import annotations

from pathlib import Path

from orchestrator.cosim.slaves.base import SlaveError
from orchestrator.cosim.slaves.clocks import ClockCallFailed, Clocked
from orchestrator.cosim.slaves.model_exchange.events import Failed
from orchestrator.cosim.slaves.model_exchange.slave import Fmi3ModelExchangeSlave
from orchestrator.cosim.timebase import NS


class ClockedModelExchange(Clocked, Fmi3ModelExchangeSlave):
    """An FMI 3.0 Model Exchange FMU whose input clocks tick as time events."""

    def __init__(self, name: str, path: Path, md, tolerance: float | None = None) -> None:
        super().__init__(name, path, md, tolerance)
        self._setup_clocks(path, md)
        self._step_end_ns: int | None = None  # while a step integrates: ticks from here on wait
        self._ticking: list[str] = []

    def _integration(self):
        integration = super()._integration()
        integration.clocks = self
        return integration

    def start(self, start_time: float, parameters: dict[str, object]) -> None:
        self._reset_clocks()
        self.now_ns = round(start_time * NS)
        super().start(start_time, parameters)

    def exit_initialization(self) -> None:
        try:
            self._plan_initial(self.now_ns)
            self._hold_initial()
        except ClockCallFailed as exc:
            raise SlaveError(f"{exc} failed in initialisation mode: {self.last_message()}") from None
        super().exit_initialization()  # the initial event: the ticks at the start time

    # -- the hooks of ``me_events.Integration`` ------------------------------------------

    def next_tick(self, next_event: float | None, before: float) -> float | None:
        """The earlier of the FMU's next time event and the next tick before ``before``."""
        first = self.schedule.first()
        if first is None or first / NS >= before:
            return next_event
        return first / NS if next_event is None else min(next_event, first / NS)

    def before_iteration(self, t: float) -> None:
        t_ns = round(t * NS)
        waiting = self._step_end_ns is not None and t_ns >= self._step_end_ns
        self._ticking = [] if waiting else self._ticks_at(t_ns)
        try:
            self.set_clocks(self._ticking)
            self.write_clocked(self._ticking)
            self.read_clocked(self._ticking)
            self.read_clocked(self.poll_clocks(t_ns))
        except ClockCallFailed as exc:
            raise Failed(str(exc), exc.status) from None

    def after_iteration(self, t: float) -> None:
        try:
            self._replan(round(t * NS), self._ticking)
        except ClockCallFailed as exc:
            raise Failed(str(exc), exc.status) from None

    # -- ticks on a communication point, steps ---------------------------------------------

    def _event(self, t_ns: int) -> None:
        if self.terminated:
            return
        try:
            self.me.enter_event_mode()
            self.me.iterate()
            self.me.restart()
        except Failed as exc:
            raise ClockCallFailed(str(exc), exc.status) from None

    def stepper(self, t, h):
        self._check_drivers(h.value)
        f, args = super().stepper(t, h)

        def step() -> int:
            self._catch_up()
            start = round(t.value * NS)
            end = start + round(h.value * NS)
            self.h_ns, self._step_end_ns = end - start, end
            try:
                status = f(*args)
            finally:
                self._step_end_ns = None
            self.now_ns = end
            self.catch_up_due = bool(self.schedule.due(end))
            return status

        return self._guarded(step, "the Model Exchange step (CVODE)"), ()


def fmi3_model_exchange(name: str, path: Path, md, tolerance: float | None = None) -> Fmi3ModelExchangeSlave:
    """The FMI 3.0 Model Exchange slave of an FMU: ``ClockedModelExchange`` when it has Clocks."""
    clocked = any(v.type == "Clock" for v in md.modelVariables)
    return (ClockedModelExchange if clocked else Fmi3ModelExchangeSlave)(name, path, md, tolerance)
