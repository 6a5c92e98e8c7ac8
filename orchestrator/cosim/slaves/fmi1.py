"""FMI 1.0 co-simulation FMUs (fmpy's ``FMU1Slave``), and what FMI 1.0 CS and ME share (``Fmi1Fmu``).

FMI 1.0 differs from 2.0 in ways the slave interface hides: symbols carry the model identifier,
there is no initialisation mode (``initialized_to_read``: fmiInitializeSlave runs just before
the slave's first get), ``fmiBoolean`` is a char, outputs' ``DirectDependency`` is read here,
stand-alone FMUs only, a discarded step is a failure, and ``reset`` sets the last run's start
values again. fmpy declares fmiInitializeSlave, fmiDoStep and fmiGet*Status as returning a
string, so those are called through the library directly.
"""

from __future__ import annotations

import ctypes
import zipfile
from pathlib import Path

from orchestrator.cosim.fmi.variables import PARAMETERS, start_value
from orchestrator.cosim.slaves import library as fmi_library
from orchestrator.cosim.slaves.base import FmiState, SlaveError
from orchestrator.cosim.slaves.fmu import FmuSlave
from orchestrator.cosim.status import LAST_SUCCESS, FmiStatus
from orchestrator.errors import UserError

#: fmiStatusKind fmiLastSuccessfulTime (FMI 1.0 co-simulation)
LAST_SUCCESSFUL_TIME = 2


def read_extras(path: Path, where: str) -> dict[str, list[str]]:
    """Output name -> the inputs its ``DirectDependency`` lists (for the outputs that have one);
    UserError for a tool-coupling FMU (``CoSimulation_Tool``: it needs its tool running)."""
    from lxml import etree

    with zipfile.ZipFile(path) as zf:
        root = etree.fromstring(zf.read("modelDescription.xml"))
    tool = root.find("Implementation/CoSimulation_Tool")
    if tool is not None:
        model = tool.find("Model")
        raise UserError(
            f"{where}: {path} is an FMI 1.0 tool-coupling FMU (CoSimulation_Tool, type "
            f"{model.get('type') if model is not None else '?'}); frictwin runs stand-alone FMI 1.0 "
            f"co-simulation FMUs"
        )
    return {
        v.get("name"): [(n.text or "").strip() for n in dep.findall("Name")]
        for v in root.iterfind("ModelVariables/ScalarVariable")
        if v.get("causality") == "output" and (dep := v.find("DirectDependency")) is not None
    }


class Fmi1Fmu(FmuSlave):
    """Typed calls, dependencies, start values and callbacks of an FMI 1.0 FMU (CS and ME)."""

    PREFIX = "fmi"  # the instance's: "<modelIdentifier>_fmi"
    CTYPES = {
        "Float64": ctypes.c_double,
        "Int32": ctypes.c_int,
        "Enumeration": ctypes.c_int,
        "Boolean": ctypes.c_bool,
        "String": ctypes.c_char_p,
    }
    FUNCTIONS = {
        "Float64": "Real",
        "Int32": "Integer",
        "Enumeration": "Integer",
        "Boolean": "Boolean",
        "String": "String",
    }
    INTERFACE = "co-simulation"

    def __init__(self, name: str, path: Path, md, tolerance: float | None = None) -> None:
        dependencies = read_extras(path, f"instances.{name}.fmu")
        super().__init__(name, path, md, tolerance)
        self.identifier = self._element().modelIdentifier
        self.PREFIX = f"{self.identifier}_fmi"
        inputs = set(self.inputs())
        for output, names in dependencies.items():
            if output in self.variables:
                self.variables[output].dependencies = [n for n in names if n in inputs]
        self._touched: set[str] = set()  # what start() set in this run (reset restores it)

    def state_refusal(self, serialize: bool = True) -> str:
        return "FMI 1.0 has no FMU state to save (fmi2GetFMUstate came with FMI 2.0)"

    def _element(self):
        return self.md.coSimulation if self.INTERFACE == "co-simulation" else self.md.modelExchange

    def _instantiate(self, cls) -> None:
        """Load the library, instantiate with the FMI 1.0 callbacks (calloc/free, the logger)."""
        fmu = self._load(cls, self.INTERFACE, self._element())
        self._callbacks = fmi_library.fmi1_callbacks(self, self.name)
        self._create(fmu)
        if not fmu.component:
            fmu.component = None
            raise SlaveError(
                f"fmi{'InstantiateSlave' if self.INTERFACE == 'co-simulation' else 'InstantiateModel'} "
                f"returned no instance: {self.last_message()}"
            )
        self.state = FmiState.INSTANTIATED
        self._raw()

    def _create(self, fmu) -> None:
        raise NotImplementedError

    def getter(self, names, out):
        return self._get, (self._component, self._arrays(names), ctypes.c_size_t(len(names)), out)

    def setter(self, names, values):
        return self._set, (self._component, self._arrays(names), ctypes.c_size_t(len(names)), values)

    def _set_start(self, parameters: dict[str, object]) -> None:
        if parameters:
            self._touched |= set(parameters)
            self.set_values(list(parameters), list(parameters.values()))

    def _restore(self) -> None:
        """The declared start values of what the last run set and of every input (after a reset)."""
        names = self._touched | set(self.inputs())
        settable = [
            n
            for n in self.variables
            if n in names and self.variables[n].causality in PARAMETERS and start_value(self.variables[n]) is not None
        ]
        self.set_values(settable, [start_value(self.variables[n]) for n in settable])
        self._touched.clear()

    def _call(self, what: str, status: int) -> None:
        """SlaveError (the status noted) for a failing status of the call ``what``."""
        if status > LAST_SUCCESS:
            self.note_status(status)
            raise SlaveError(f"{what} failed (status {status}): {self.last_message()}")


class Fmi1Slave(Fmi1Fmu):
    """FMI 1.0 co-simulation: Real as Float64, Integer as Int32 (and Enumeration), Boolean, String."""

    rebinds_after_reset = True  # the calls take the instance's pointer and arrays, which reset keeps
    initialized_to_read = True

    def _create(self, fmu) -> None:
        fmu.instantiate(functions=self._callbacks)  # fmuLocation, mimeType, timeout 0, not visible/interactive

    def instantiate(self) -> None:
        from fmpy.fmi1 import FMU1Slave

        self._instantiate(FMU1Slave)
        self._step = self._function(f"{self.PREFIX}DoStep")
        self._init = self._function(f"{self.PREFIX}InitializeSlave")
        self._init.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_char, ctypes.c_double]
        self._t0 = 0.0

    def start(self, start_time: float, parameters: dict[str, object]) -> None:
        """Parameters and start values; the FMU is initialised in ``exit_initialization``."""
        self._t0 = start_time
        self._set_start(parameters)

    def exit_initialization(self) -> None:
        """fmiInitializeSlave(tStart, StopTimeDefined = false, tStop = 0), after the initial inputs
        (once: the initial exchange calls it before the first get)."""
        if self.state == FmiState.RUNNING:
            return
        self._call("fmiInitializeSlave", self._init(self._component, self._t0, b"\0", 0.0))
        self.state = FmiState.RUNNING

    def stepper(self, t, h):
        # newStep = fmiTrue; an int as the C kernel passes it (fmiBoolean is a char: the same register)
        return self._step, (self._component, t, h, ctypes.c_int(1))

    def stop_requested(self) -> float | None:
        """None: FMI 1.0 co-simulation cannot ask to stop; a discarded step is a failure, its message
        says where the FMU got to (fmiLastSuccessfulTime) when the FMU tells it."""
        try:
            f = self._function(f"{self.PREFIX}GetRealStatus")
            f.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.POINTER(ctypes.c_double)]
            value = ctypes.c_double()
            said = self.last_message() if self.messages else "the step was discarded"
            if f(self._component, LAST_SUCCESSFUL_TIME, ctypes.byref(value)) <= LAST_SUCCESS:
                self.messages.append(f"{said} (fmiLastSuccessfulTime {value.value:.9g} s)")
        except Exception:  # noqa: BLE001 - the FMU does not say
            pass
        return None

    def reset(self) -> None:
        """fmiResetSlave (if it was initialised), then the start values of what the last run set;
        an instance that returned fmiError or worse is not reset (the session makes a new one)."""
        if self.worst >= FmiStatus.ERROR or self.state < FmiState.INSTANTIATED:
            raise SlaveError(f"instance '{self.name}' cannot be reset")
        if self.state > FmiState.INSTANTIATED:
            self._fmi(self.fmu.reset)
            self.state = FmiState.INSTANTIATED
        self._forget()
        self._keep.clear()
        self._restore()
