"""FMI 3.0 co-simulation FMUs (fmpy's ``FMU3Slave``), their C functions called directly."""

from __future__ import annotations

import ctypes

from orchestrator.cosim.fmu_slave import FmuSlave
from orchestrator.cosim.slave_base import FmiState
from orchestrator.cosim.variables import TYPES

_C = {"Float64": ctypes.c_double, "Float32": ctypes.c_float, "Int8": ctypes.c_int8, "UInt8": ctypes.c_uint8,
      "Int16": ctypes.c_int16, "UInt16": ctypes.c_uint16, "Int32": ctypes.c_int32, "UInt32": ctypes.c_uint32,
      "Int64": ctypes.c_int64, "UInt64": ctypes.c_uint64, "Boolean": ctypes.c_bool, "String": ctypes.c_char_p,
      "Binary": "binary", "Enumeration": ctypes.c_int64}


class Fmi3Slave(FmuSlave):
    """Every FMI 3.0 type with its own call (Enumeration through fmi3GetInt64/SetInt64); arrays
    flat, row-major; structural parameters set in configuration mode."""

    rebinds_after_reset = True  # the calls take the instance's pointer and arrays, which reset keeps

    PREFIX = "fmi3"
    CTYPES = _C
    FUNCTIONS = {t: ("Int64" if t == "Enumeration" else t) for t in TYPES}

    def instantiate(self) -> None:
        from fmpy.fmi3 import FMU3Slave

        self._instantiate(FMU3Slave, "co-simulation", self.md.coSimulation)
        self._step = self._function("fmi3DoStep")

    def _instantiate(self, cls, interface: str, element) -> None:
        """Load the library, instantiate with a logger that reaches this slave (CS and ME)."""

        def log(env, status, category, message):
            self.log(category, message)

        fmu = self._load(cls, interface, element)
        fmu.instantiate(logMessage=log)
        self.state = FmiState.INSTANTIATED
        self._raw()

    def configure(self, values: dict[str, object]) -> None:
        """The structural parameters among ``values``, set in configuration mode."""
        structural = {k: v for k, v in values.items() if self.variables[k].causality == "structuralParameter"}
        if structural:
            self._fmi(self.fmu.enterConfigurationMode)
            self.state = FmiState.CONFIGURING
            self.set_values(list(structural), list(structural.values()))
            self._fmi(self.fmu.exitConfigurationMode)
            self.state = FmiState.INSTANTIATED

    def start(self, start_time: float, parameters: dict[str, object]) -> None:
        if parameters:
            self.set_values(list(parameters), list(parameters.values()))
        self._fmi(self.fmu.enterInitializationMode, self.tolerance, start_time)
        self.state = FmiState.INITIALIZING

    def exit_initialization(self) -> None:
        self._fmi(self.fmu.exitInitializationMode)
        self.state = FmiState.RUNNING

    def _args(self, names: list[str], values: tuple, n_values: int) -> tuple:
        """(instance, vr, nvr, values..., nValues): nValues counts every element of arrays."""
        return (self._component, self._arrays(names), ctypes.c_size_t(len(names)), *values,
                ctypes.c_size_t(n_values))

    def getter(self, names, out):
        return self._get, self._args(names, (out,), sum(self.variables[n].size for n in names))

    def setter(self, names, values):
        n = sum(self.variables[name].size for name in names)
        return self._set, self._args(names, (values,), n)

    def stepper(self, t, h):
        # eventHandlingNeeded, terminateSimulation, earlyReturn, lastSuccessfulTime
        self._flags = [ctypes.c_bool() for _ in range(3)] + [ctypes.c_double()]
        self.stop_flag, self._cells = self._flags[1], (t, h)
        flags = tuple(ctypes.byref(f) for f in self._flags)
        return self._step, (self._component, t, h, ctypes.c_bool(True), *flags)

    def stop_requested(self) -> float | None:
        """terminateSimulation after doStep: the FMU asks to stop, at the step's end (at
        lastSuccessfulTime if it returned early)."""
        if self.terminated:
            return self.terminated_at
        flags = getattr(self, "_flags", None)
        if flags is None or not flags[1].value:
            return None
        t, h = self._cells
        return flags[3].value if flags[2].value else t.value + h.value
