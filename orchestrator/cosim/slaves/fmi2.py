"""FMI 2.0 co-simulation FMUs (fmpy's ``FMU2Slave``), their C functions called directly."""

from __future__ import annotations

import ctypes

from orchestrator.cosim.slaves import library as fmi_library
from orchestrator.cosim.slaves.base import FmiState
from orchestrator.cosim.slaves.fmu import FmuSlave


class Fmi2Slave(FmuSlave):
    """Real as Float64, Integer as Int32 (and Enumeration), Boolean (C int), String."""

    rebinds_after_reset = True  # the calls take the instance's pointer and arrays, which reset keeps

    PREFIX = "fmi2"
    CTYPES = {
        "Float64": ctypes.c_double,
        "Int32": ctypes.c_int,
        "Enumeration": ctypes.c_int,
        "Boolean": ctypes.c_int,
        "String": ctypes.c_char_p,
    }
    FUNCTIONS = {
        "Float64": "Real",
        "Int32": "Integer",
        "Enumeration": "Integer",
        "Boolean": "Boolean",
        "String": "String",
    }

    def instantiate(self) -> None:
        from fmpy.fmi2 import FMU2Slave

        self._instantiate(FMU2Slave, "co-simulation", self.md.coSimulation)
        self._step = self._function("fmi2DoStep")

    def _instantiate(self, cls, interface: str, element) -> None:
        """Load the library, instantiate with the standard's callbacks (one place for CS and ME)."""
        fmu = self._load(cls, interface, element)
        self._callbacks = fmi_library.fmi2_callbacks(self, self.name)
        fmu.instantiate(callbacks=self._callbacks)
        self.state = FmiState.INSTANTIATED
        self._raw()

    def start(self, start_time: float, parameters: dict[str, object]) -> None:
        self._fmi(self.fmu.setupExperiment, self.tolerance, start_time)
        if parameters:
            self.set_values(list(parameters), list(parameters.values()))
        self._fmi(self.fmu.enterInitializationMode)
        self.state = FmiState.INITIALIZING

    def exit_initialization(self) -> None:
        self._fmi(self.fmu.exitInitializationMode)
        self.state = FmiState.RUNNING

    def getter(self, names, out):
        return self._get, (self._component, self._arrays(names), ctypes.c_size_t(len(names)), out)

    def setter(self, names, values):
        return self._set, (self._component, self._arrays(names), ctypes.c_size_t(len(names)), values)

    def stepper(self, t, h):
        return self._step, (self._component, t, h, ctypes.c_int(1))

    def stop_requested(self) -> float | None:
        """After fmi2Discard: fmi2Terminated (the FMU asks to stop) and fmi2LastSuccessfulTime."""
        if self.terminated:
            return self.terminated_at
        from fmpy.fmi2 import fmi2LastSuccessfulTime, fmi2Terminated

        try:
            if self.fmu.getBooleanStatus(fmi2Terminated):
                return self.fmu.getRealStatus(fmi2LastSuccessfulTime)
        except Exception:  # the FMU does not say: a plain failure
            pass
        return None
