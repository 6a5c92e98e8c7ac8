"""The Model Exchange calls of FMI 2.0 and 3.0 behind one small interface.

``MeCalls`` binds an instantiated fmpy ``FMU2Model`` / ``FMU3Model``'s C functions once, with
argtypes, on a private handle of its library (so fmpy's own function objects keep theirs).
Every method returns the FMI status (an int), never raises: the slave decides what a status
means. The two versions differ only in names, the boolean type and how event iteration
reports its results (``fmi2NewDiscreteStates``' struct, ``fmi3UpdateDiscreteStates``' pointers).
"""

from __future__ import annotations

import ctypes
from ctypes import POINTER, byref, c_bool, c_double, c_int, c_size_t, c_void_p
from typing import NamedTuple


class DiscreteUpdate(NamedTuple):
    """What one call of fmi2NewDiscreteStates / fmi3UpdateDiscreteStates reported."""

    status: int
    again: bool  # newDiscreteStatesNeeded / discreteStatesNeedUpdate
    terminate: bool
    nominals_changed: bool
    values_changed: bool
    next_time: float | None  # the next time event, None when not defined


class MeCalls:
    """The Model Exchange functions of one FMU instance (FMI ``version`` 2 or 3)."""

    def __init__(self, fmu, version: int) -> None:
        lib = ctypes.CDLL(fmu.dll._name, handle=fmu.dll._handle)
        self.version = version
        prefix = "fmi2" if version == 2 else "fmi3"
        self._bool = c_int if version == 2 else c_bool
        component = c_void_p(fmu.component)
        self._c = component

        def bind(name: str, *argtypes):
            f = getattr(lib, prefix + name)
            f.argtypes = [c_void_p, *argtypes]
            f.restype = c_int
            return f

        array = (c_void_p, c_size_t)  # (double*, n): pointers are passed as integers
        self._set_time = bind("SetTime", c_double)
        self._set_x = bind("SetContinuousStates", *array)
        self._get_x = bind("GetContinuousStates", *array)
        self._get_dx = bind("GetDerivatives" if version == 2 else "GetContinuousStateDerivatives", *array)
        self._get_z = bind("GetEventIndicators", *array)
        self._nominals = bind("GetNominalsOfContinuousStates", *array)
        flag = POINTER(self._bool)
        self._completed = bind("CompletedIntegratorStep", self._bool, flag, flag)
        self._enter_event = bind("EnterEventMode")
        self._enter_ct = bind("EnterContinuousTimeMode")
        if version == 2:
            from fmpy.fmi2 import fmi2EventInfo

            self._info = fmi2EventInfo()
            self._update = bind("NewDiscreteStates", POINTER(fmi2EventInfo))
        else:
            self._flags = [c_bool() for _ in range(5)]
            self._next = c_double()
            self._update = bind("UpdateDiscreteStates", *[POINTER(c_bool)] * 5, POINTER(c_double))
        self._enter, self._terminate = self._bool(), self._bool()

    # -- per-step calls (integer pointers to double arrays) ------------------------------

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
        """(status, enterEventMode, terminateSimulation) of fmiCompletedIntegratorStep."""
        status = self._completed(self._c, self._bool(True), byref(self._enter), byref(self._terminate))
        return status, bool(self._enter.value), bool(self._terminate.value)

    # -- mode changes and event iteration ----------------------------------------------

    def enter_event_mode(self) -> int:
        return self._enter_event(self._c)

    def enter_continuous_time_mode(self) -> int:
        return self._enter_ct(self._c)

    def update_discrete_states(self) -> DiscreteUpdate:
        if self.version == 2:
            info = self._info
            status = self._update(self._c, byref(info))
            return DiscreteUpdate(
                status,
                bool(info.newDiscreteStatesNeeded),
                bool(info.terminateSimulation),
                bool(info.nominalsOfContinuousStatesChanged),
                bool(info.valuesOfContinuousStatesChanged),
                info.nextEventTime if info.nextEventTimeDefined else None,
            )
        f = self._flags
        status = self._update(self._c, *(byref(x) for x in f), byref(self._next))
        return DiscreteUpdate(
            status, f[0].value, f[1].value, f[2].value, f[3].value, self._next.value if f[4].value else None
        )
