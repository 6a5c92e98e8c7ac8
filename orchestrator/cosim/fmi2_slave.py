"""FMI 2.0 co-simulation FMUs (fmpy's ``FMU2Slave``), their C functions called directly."""

from __future__ import annotations

import ctypes

from orchestrator.cosim.fmu_slave import _FMI2_LOGS, FmuSlave, _fmi2_log


class Fmi2Slave(FmuSlave):
    """Real as Float64, Integer as Int32 (and Enumeration), Boolean (C int), String."""

    rebinds_after_reset = True  # the calls take the instance's pointer and arrays, which reset keeps

    _logger = None
    PREFIX = "fmi2"
    CTYPES = {"Float64": ctypes.c_double, "Int32": ctypes.c_int, "Enumeration": ctypes.c_int,
              "Boolean": ctypes.c_int, "String": ctypes.c_char_p}
    FUNCTIONS = {"Float64": "Real", "Int32": "Integer", "Enumeration": "Integer", "Boolean": "Boolean",
                 "String": "String"}

    def instantiate(self) -> None:
        from fmpy.fmi2 import FMU2Slave

        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self.unzipdir,
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=self.name)
        self.fmu.instantiate(callbacks=self.callbacks())
        raw = self._raw()
        self._get, self._set, self._step = raw.fmi2GetReal, raw.fmi2SetReal, raw.fmi2DoStep

    def callbacks(self):
        """fmi2CallbackFunctions whose logger reaches this slave: fmpy's native proxy (it formats
        the variadic message) keeps one Python logger for the whole process, so messages are
        routed to their instance by componentEnvironment."""
        from fmpy.fmi2 import fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
        from fmpy.logging import addLoggerProxy

        if Fmi2Slave._logger is None:
            Fmi2Slave._logger = fmi2CallbackLoggerTYPE(_fmi2_log)
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = Fmi2Slave._logger
        self._callbacks.componentEnvironment = id(self)
        _FMI2_LOGS[id(self)] = self
        addLoggerProxy(ctypes.byref(self._callbacks))
        return self._callbacks

    def start(self, start_time: float, parameters: dict[str, object]) -> None:
        self.fmu.setupExperiment(tolerance=self.tolerance, startTime=start_time)
        if parameters:
            self.set_values(list(parameters), list(parameters.values()))
        self.fmu.enterInitializationMode()

    def exit_initialization(self) -> None:
        self.fmu.exitInitializationMode()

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
