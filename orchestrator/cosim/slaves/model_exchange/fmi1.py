"""FMI 1.0 Model Exchange FMUs, integrated by the FMI 2.0/3.0 Model Exchange slave's CVODE and event loop.

``Fmi1MeCalls`` gives FMI 1.0's functions the interface of ``calls.MeCalls``, so ``events`` and
``cvode`` run them unchanged: entering event or continuous-time mode is a no-op, fmiEventUpdate
is the event iteration, fmiCompletedIntegratorStep follows every integrator step, and
fmiInitialize runs the initial event iteration itself. ``Fmi1ModelExchangeSlave`` calls
fmiInitialize in ``exit_initialization``, after the master's initial inputs; FMI 1.0 Model
Exchange has no reset, so a session makes a new instance.
"""

from __future__ import annotations

import ctypes
from ctypes import POINTER, byref, c_char, c_double, c_int, c_size_t, c_void_p

from orchestrator.cosim.slaves.base import FmiState, SlaveError
from orchestrator.cosim.slaves.fmi1 import Fmi1Fmu
from orchestrator.cosim.slaves.model_exchange.calls import DiscreteUpdate
from orchestrator.cosim.slaves.model_exchange.cvode import IntegratorError
from orchestrator.cosim.slaves.model_exchange.events import Failed, Integration
from orchestrator.cosim.slaves.model_exchange.slave import ModelExchangeSlave
from orchestrator.cosim.status import FmiStatus

_FALSE = b"\0"


class Fmi1MeCalls:
    """The Model Exchange functions of one FMI 1.0 instance, as ``MeCalls`` offers them."""

    version = 1

    def __init__(self, fmu, identifier: str) -> None:
        from fmpy.fmi1 import fmi1EventInfo

        lib = ctypes.CDLL(fmu.dll._name, handle=fmu.dll._handle)
        self._c = c_void_p(fmu.component)

        def bind(name: str, *argtypes):
            f = getattr(lib, f"{identifier}_fmi{name}")
            f.argtypes = [c_void_p, *argtypes]
            f.restype = c_int
            return f

        array = (c_void_p, c_size_t)
        self._set_time = bind("SetTime", c_double)
        self._set_x = bind("SetContinuousStates", *array)
        self._get_x = bind("GetContinuousStates", *array)
        self._get_dx = bind("GetDerivatives", *array)
        self._get_z = bind("GetEventIndicators", *array)
        self._nominals = bind("GetNominalContinuousStates", *array)
        self._completed = bind("CompletedIntegratorStep", POINTER(c_char))
        self._initialize = bind("Initialize", c_char, c_double, POINTER(fmi1EventInfo))
        self._event_update = bind("EventUpdate", c_char, POINTER(fmi1EventInfo))
        self._info = fmi1EventInfo()
        self._call_update = c_char()
        self._pending: DiscreteUpdate | None = None  # fmiInitialize's result, the first iteration's

    def set_time(self, t: float) -> int:
        return self._set_time(self._c, t)

    def set_states(self, x: int, n: int) -> int:
        return self._set_x(self._c, x, n)

    def get_states(self, x: int, n: int) -> int:
        return self._get_x(self._c, x, n)

    def derivatives(self, dx: int, n: int) -> int:
        return self._get_dx(self._c, dx, n)

    def indicators(self, z: int, n: int) -> int:
        return self._get_z(self._c, z, n)

    def nominals(self, x: int, n: int) -> int:
        return self._nominals(self._c, x, n)

    def completed_step(self) -> tuple[int, bool, bool]:
        """(status, callEventUpdate, False): FMI 1.0 cannot ask to terminate here."""
        status = self._completed(self._c, byref(self._call_update))
        return status, self._call_update.value != _FALSE, False

    def enter_event_mode(self) -> int:
        return FmiStatus.OK

    def enter_continuous_time_mode(self) -> int:
        return FmiStatus.OK

    def initialize(self, tolerance: float) -> int:
        """fmiInitialize(toleranceControlled = true, tolerance); its eventInfo is kept for the
        first ``update_discrete_states``."""
        status = self._initialize(self._c, b"\1", tolerance, byref(self._info))
        self._pending = self._update(status)
        return status

    def _update(self, status: int) -> DiscreteUpdate:
        i = self._info
        return DiscreteUpdate(
            status,
            i.iterationConverged == _FALSE,
            i.terminateSimulation != _FALSE,
            i.stateValueReferencesChanged != _FALSE,
            i.stateValuesChanged != _FALSE,
            i.nextEventTime if i.upcomingTimeEvent != _FALSE else None,
        )

    def update_discrete_states(self) -> DiscreteUpdate:
        pending, self._pending = self._pending, None
        if pending is not None:
            return pending
        return self._update(self._event_update(self._c, _FALSE, byref(self._info)))


class Fmi1ModelExchangeSlave(ModelExchangeSlave, Fmi1Fmu):
    """FMI 1.0: ``FMU1Model``, typed calls as ``Fmi1Slave``'s, the ME slave's integration."""

    INTERFACE = "model-exchange"
    initialized_to_read = True

    def _create(self, fmu) -> None:
        fmu.instantiate(functions=self._callbacks)

    def instantiate(self) -> None:
        from fmpy.fmi1 import FMU1Model

        self._instantiate(FMU1Model)
        self.calls = Fmi1MeCalls(self.fmu, self.identifier)
        self.me = self._integration()

    def _integration(self) -> Integration:
        return Integration(self.calls, True, f"instance '{self.name}' ({self.model})", self.messages.append)

    def _sizes(self) -> tuple[int, int]:
        return self.md.numberOfContinuousStates, self.md.numberOfEventIndicators

    def start(self, start_time: float, parameters: dict[str, object]) -> None:
        """fmiSetTime(start), then parameters and start values (fmpy's order)."""
        self.me.t = start_time
        self._call("fmiSetTime", self.calls.set_time(start_time))
        self._set_start(parameters)

    def exit_initialization(self) -> None:
        """fmiInitialize (with its event iteration), then CVODE; once (see ``Fmi1Slave``)."""
        if self.state == FmiState.RUNNING:
            return
        self._call("fmiInitialize", self.calls.initialize(self.tolerance))
        self.state = FmiState.RUNNING
        try:
            self.me.initial_event(*self._sizes(), self.tolerance)
        except (Failed, IntegratorError) as exc:
            self.messages.append(f"model exchange initialisation: {exc}")
            raise

    def reset(self) -> None:
        raise SlaveError(f"instance '{self.name}': FMI 1.0 Model Exchange has no reset")
