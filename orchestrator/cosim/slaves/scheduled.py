"""FMI 3.0 Scheduled Execution: ``Fmi3ScheduledSlave(name, path, md, tolerance)``.

The FMU has no doStep: the master's step from t to t + h activates the model partition of every
input clock that ticks in (t, t + h], in time order, then by ``priority`` (a tick on t + h waits
for that point's exchange). Inputs are set just before the next activation and clocked outputs
read after their partition ran; output and countdown clocks are asked in the ``clockUpdate``
callback, as the standard's Clock Update Mode says. Partitions run one after the other in the
caller's thread: no preemption, so lockPreemption and unlockPreemption do nothing.
"""

from __future__ import annotations

import ctypes
import os
from pathlib import Path

from orchestrator.cosim.slaves.base import FmiState, SlaveError
from orchestrator.cosim.slaves.clocks import CHANGED, ClockCallFailed, Clocked
from orchestrator.cosim.slaves.fmi3 import Fmi3Slave
from orchestrator.cosim.status import FmiStatus
from orchestrator.cosim.timebase import NS
from orchestrator.errors import UserError


class Fmi3ScheduledSlave(Clocked, Fmi3Slave):
    """An FMI 3.0 Scheduled Execution FMU, its partitions activated at its input clocks' ticks."""

    interface = "scheduled-execution"

    def __init__(self, name: str, path: Path, md, tolerance: float | None = None) -> None:
        if getattr(md, "scheduledExecution", None) is None:
            raise UserError(f"{path} has no Scheduled Execution interface")
        super().__init__(name, path, md, tolerance)
        self._setup_clocks(path, md)
        self._deferred: dict[int, tuple] = {}  # the master's sets, applied before the next activation
        self._callback_error: ClockCallFailed | None = None

    def instantiate(self) -> None:
        from fmpy.fmi3 import (
            FMU3ScheduledExecution,
            fmi3ClockUpdateCallback,
            fmi3LockPreemptionCallback,
            fmi3LogMessageCallback,
            fmi3UnlockPreemptionCallback,
        )

        fmu = self._load(FMU3ScheduledExecution, "scheduled-execution", self.md.scheduledExecution)
        self._callbacks = (
            fmi3LogMessageCallback(lambda env, status, category, message: self.log(category, message)),
            fmi3ClockUpdateCallback(lambda env: self._clock_update()),
            fmi3LockPreemptionCallback(lambda: None),
            fmi3UnlockPreemptionCallback(lambda: None),
        )
        resources = os.path.join(self.unzipdir, "resources") + os.path.sep
        fmu.component = fmu.fmi3InstantiateScheduledExecution(
            self.name.encode(), (self.md.guid or "").encode(), resources.encode(), False, False, None, *self._callbacks
        )
        if not fmu.component:
            raise SlaveError(f"fmi3InstantiateScheduledExecution failed: {self.last_message()}")
        self.state = FmiState.INSTANTIATED
        self._raw()
        self._activate = self._function("fmi3ActivateModelPartition")

    def start(self, start_time: float, parameters: dict[str, object]) -> None:
        self._reset_clocks()
        self._deferred.clear()
        self.now_ns = round(start_time * NS)
        super().start(start_time, parameters)

    def exit_initialization(self) -> None:
        """The first ticks and the initial clocked values in initialisation mode, then Clock
        Activation Mode: the partitions of the start time run at the first exchange."""
        try:
            self._plan_initial(self.now_ns)
            self._hold_initial()
        except ClockCallFailed as exc:
            raise SlaveError(f"{exc} failed in initialisation mode: {self.last_message()}") from None
        super().exit_initialization()
        self.catch_up_due = True

    # -- activations ---------------------------------------------------------------------

    def _set_now(self, f, args) -> int:
        if self.state != FmiState.RUNNING:
            return f(*args)
        self._deferred[id(f)] = (f, args)
        return FmiStatus.OK

    def _clock_update(self) -> None:
        """The FMU's clockUpdate (Clock Update Mode): output clocks and countdown intervals."""
        try:
            self.read_clocked(self.poll_clocks(self.now_ns))
            countdown = [c.name for c in self.schedule.clocks.values() if c.kind == "countdown"]
            for name, (interval, qualifier) in zip(countdown, self.intervals(countdown), strict=True):
                if qualifier == CHANGED:
                    self.schedule.at(name, self.now_ns + round(interval * NS))
        except ClockCallFailed as exc:  # a callback must not raise: checked after the activation
            self._callback_error = exc

    def _event(self, t_ns: int) -> None:
        """Activate every partition due at t_ns (and those due at t_ns after them)."""
        self.now_ns = t_ns
        for f, args in list(self._deferred.values()):
            if (status := f(*args)) > FmiStatus.WARNING:
                self.note_status(status)
                raise ClockCallFailed("setting the inputs", status)
        self._deferred.clear()
        done: set[str] = set()
        while ticking := [n for n in self._ticks_at(t_ns) if n not in done]:
            for name in ticking:
                self.write_clocked([name])
                status = self._activate(
                    self._component, ctypes.c_uint(self.clock_decls[name].vr), ctypes.c_double(t_ns / NS)
                )
                if status > FmiStatus.WARNING:
                    self.note_status(status)
                    raise ClockCallFailed(f"fmi3ActivateModelPartition({name})", status)
                if self._callback_error is not None:
                    error, self._callback_error = self._callback_error, None
                    raise error
                done.add(name)
                self.read_clocked([name])
                self._replan(t_ns, [name], countdown=False)

    def stepper(self, t, h):
        """(f, (t, h)): f activates the partitions of the ticks in (t, t + h]."""
        self._check_drivers(h.value)
        return self._guarded(lambda: self._advance(t.value, h.value), "fmi3ActivateModelPartition"), ()

    def _advance(self, t: float, h: float) -> int:
        self._catch_up()
        start, end = round(t * NS), round(t * NS) + round(h * NS)
        self.h_ns = end - start
        while (tick := self.schedule.first()) is not None and tick < end:
            self._event(max(tick, start))
        self.now_ns = end
        self.catch_up_due = bool(self.schedule.due(end))
        return FmiStatus.OK

    def reset(self) -> None:
        super().reset()
        self._reset_clocks()
        self._deferred.clear()
