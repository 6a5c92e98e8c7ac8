"""Slaves: one adapter per kind of instance the master can step.

``Fmi2Slave`` and ``Fmi3Slave`` load any FMI 2.0 / 3.0 co-simulation FMU with fmpy and, on
the per-step path, call its C functions directly with preallocated ctypes arrays (no
per-call conversion or lookup). ``PythonSlave`` steps a component's Python implementation.
All three expose the same calls: ``getter``/``setter`` return (function, arguments) pairs
that return an FMI status when called, so the master's loop is the same for every slave.
"""

from __future__ import annotations

import ctypes
import shutil
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from orchestrator.cosim.fmu import describe, major
from orchestrator.cosim.status import FmiStatus
from orchestrator.errors import UserError

#: the log category under which our FMUs (and the Python stepper) report a divergence: a
#: non-finite state or a failing integrator (components/core/runtime)
DIVERGENCE_CATEGORY = "logDivergence"


@dataclass
class VarInfo:
    name: str
    vr: int
    causality: str
    type: str  # "real" or "integer"
    unit: str
    description: str
    dependencies: list[str] | None = None  # outputs: inputs they depend on (None = all)


class SlaveError(Exception):
    """A slave returned an error status; the message includes what it logged. ``diverged``: the
    slave reported the failure as a divergence (a non-finite value, a failing integrator)."""

    def __init__(self, message: str, diverged: bool = False) -> None:
        super().__init__(message)
        self.diverged = diverged


class Slave:
    """Common part: variables, messages, parameter setting."""

    kind = ""

    def __init__(self, name: str) -> None:
        self.name = name
        self.variables: dict[str, VarInfo] = {}
        self.messages: list[str] = []
        self.diverged = False  # the slave logged a divergence
        self.model = ""
        self.path = ""
        self.token = ""

    def log(self, category: bytes | None, message: bytes | None) -> None:
        """A message the FMU logged (FMI logger callback)."""
        self.messages.append(_text(message))
        if _text(category) == DIVERGENCE_CATEGORY:
            self.diverged = True

    def last_message(self) -> str:
        return self.messages[-1] if self.messages else "no message logged"

    def inputs(self) -> list[str]:
        return [v.name for v in self.variables.values() if v.causality == "input"]

    def outputs(self) -> list[str]:
        return [v.name for v in self.variables.values() if v.causality == "output"]

    def depends(self, output: str) -> list[str]:
        var = self.variables[output]
        return self.inputs() if var.dependencies is None else var.dependencies

    def describe(self) -> dict[str, str]:
        return {"model": self.model, "implementation": self.kind, "path": self.path, "token": self.token}

    # interface implemented by subclasses
    def instantiate(self) -> None:
        """Load and instantiate; after this the call tuples can be bound."""

    def start(self, start_time: float, parameters: dict[str, float]) -> None:
        """Set up the experiment, set parameters, enter initialisation mode."""

    def exit_initialization(self) -> None:
        """Leave initialisation mode."""

    def getter(self, names: list[str], out) -> tuple[Callable, tuple]:
        """(f, args): f(*args) writes the values of ``names`` into ``out``, returns a status."""

    def setter(self, names: list[str], values) -> tuple[Callable, tuple]:
        """(f, args): f(*args) sets ``names`` to the numbers in ``values``, returns a status."""

    def stepper(self, t: ctypes.c_double, h: ctypes.c_double) -> tuple[Callable, tuple]:
        """(f, args): f(*args) steps from t.value by h.value (the master sets them), returns a status."""

    def close(self) -> None:
        """Terminate and free; never raises."""


def open_fmu(name: str, path: Path, where: str, fmi_version: int | None = None) -> Slave:
    """A slave for the FMU at ``path``; UserError for anything wrong with the file."""
    md = describe(path, where)
    if md.coSimulation is None:
        raise UserError(f"{where}: {path} has no Co-Simulation interface")
    version = major(md)
    if fmi_version is not None and fmi_version != version:
        raise UserError(f"{where}: {path} is an FMI {version} FMU, the scenario asks for FMI {fmi_version}")
    return (Fmi2Slave if version == 2 else Fmi3Slave)(name, path, md)


class _FmuSlave(Slave):
    def __init__(self, name: str, path: Path, md) -> None:
        from fmpy import extract

        super().__init__(name)
        self.md = md
        self.model = md.modelName
        self.path = str(path)
        self.token = md.guid or ""
        self.kind = f"fmi{md.fmiMajorVersion}"
        self._tmp = tempfile.mkdtemp(prefix=f"frictwin-{name}-")
        self.unzipdir = extract(str(path), unzipdir=self._tmp)
        deps = {u.variable.name: [d.name for d in u.dependencies] if u.dependencies is not None else None
                for u in md.outputs}
        for v in md.modelVariables:
            if v.type in ("Real", "Float64"):
                kind = "real"
            elif v.type in ("Integer", "Int32"):
                kind = "integer"
            else:
                continue
            self.variables[v.name] = VarInfo(v.name, v.valueReference, v.causality or "local", kind,
                                             v.unit or "", v.description or "", deps.get(v.name))
        self._keep: list = []  # ctypes objects the FMU may point to

    def _set_parameter(self, var: VarInfo, value: float) -> None:
        if var.type == "integer":
            self.fmu.setInteger([var.vr], [int(value)]) if self.kind == "fmi2" else \
                self.fmu.setInt32([var.vr], [int(value)])
        else:
            self.fmu.setReal([var.vr], [float(value)]) if self.kind == "fmi2" else \
                self.fmu.setFloat64([var.vr], [float(value)])

    def close(self) -> None:
        _FMI2_LOGS.pop(id(self), None)
        try:
            self.fmu.terminate()
        except Exception:
            pass
        try:
            self.fmu.freeInstance()
        except Exception:
            pass
        shutil.rmtree(self._tmp, ignore_errors=True)

    def _raw(self) -> ctypes.CDLL:
        """The FMU's library again, without argtypes: the per-step calls pass ready-made ctypes
        objects, which halves the cost of a call (fmpy's own function objects keep theirs)."""
        self._component = ctypes.c_void_p(self.fmu.component)
        return ctypes.CDLL(self.fmu.dll._name, handle=self.fmu.dll._handle)

    def _arrays(self, names: list[str]):
        vrs = (ctypes.c_uint * len(names))(*[self.variables[n].vr for n in names])
        self._keep.append(vrs)
        return vrs


_FMI2_LOGS: dict[int, Slave] = {}  # componentEnvironment -> the slave of that instance


def _fmi2_log(env, instance, status, category, message) -> None:
    slave = _FMI2_LOGS.get(env or 0)
    if slave is not None:
        slave.log(category, message)


def _text(value: bytes | None) -> str:
    return (value or b"").decode(errors="replace")


class Fmi2Slave(_FmuSlave):
    _logger = None

    def instantiate(self) -> None:
        from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
        from fmpy.logging import addLoggerProxy

        # fmpy's native proxy (it formats the variadic message) keeps one Python logger for the
        # whole process, so messages are routed to their instance by componentEnvironment
        if Fmi2Slave._logger is None:
            Fmi2Slave._logger = fmi2CallbackLoggerTYPE(_fmi2_log)
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self.unzipdir,
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=self.name)
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = Fmi2Slave._logger
        self._callbacks.componentEnvironment = id(self)
        _FMI2_LOGS[id(self)] = self
        addLoggerProxy(ctypes.byref(self._callbacks))
        self.fmu.instantiate(callbacks=self._callbacks)
        raw = self._raw()
        self._get, self._set, self._step = raw.fmi2GetReal, raw.fmi2SetReal, raw.fmi2DoStep

    def start(self, start_time: float, parameters: dict[str, float]) -> None:
        self.fmu.setupExperiment(startTime=start_time)
        for key, value in parameters.items():
            self._set_parameter(self.variables[key], value)
        self.fmu.enterInitializationMode()

    def exit_initialization(self) -> None:
        self.fmu.exitInitializationMode()

    def getter(self, names, out):
        return self._get, (self._component, self._arrays(names), ctypes.c_size_t(len(names)), out)

    def setter(self, names, values):
        return self._set, (self._component, self._arrays(names), ctypes.c_size_t(len(names)), values)

    def stepper(self, t, h):
        return self._step, (self._component, t, h, ctypes.c_int(1))


class Fmi3Slave(_FmuSlave):
    def instantiate(self) -> None:
        from fmpy.fmi3 import FMU3Slave

        def log(env, status, category, message):
            self.log(category, message)

        self.fmu = FMU3Slave(guid=self.md.guid, unzipDirectory=self.unzipdir,
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=self.name)
        self.fmu.instantiate(logMessage=log)
        raw = self._raw()
        self._get, self._set, self._step = raw.fmi3GetFloat64, raw.fmi3SetFloat64, raw.fmi3DoStep
        self._flags = [ctypes.c_bool() for _ in range(3)] + [ctypes.c_double()]

    def start(self, start_time: float, parameters: dict[str, float]) -> None:
        for key, value in parameters.items():
            self._set_parameter(self.variables[key], value)
        self.fmu.enterInitializationMode(startTime=start_time)

    def exit_initialization(self) -> None:
        self.fmu.exitInitializationMode()

    def getter(self, names, out):
        n = ctypes.c_size_t(len(names))
        return self._get, (self._component, self._arrays(names), n, out, n)

    def setter(self, names, values):
        n = ctypes.c_size_t(len(names))
        return self._set, (self._component, self._arrays(names), n, values, n)

    def stepper(self, t, h):
        flags = tuple(ctypes.byref(f) for f in self._flags)
        return self._step, (self._component, t, h, ctypes.c_bool(True), *flags)


class PythonSlave(Slave):
    """A component's Python implementation (components/core/stepper.py)."""

    kind = "python"

    def __init__(self, name: str, model: str, where: str) -> None:
        from components import load
        from components.core.codegen import generate
        from components.core.stepper import Stepper

        super().__init__(name)
        try:
            component = load(model)
        except KeyError as exc:
            raise UserError(f"{where}: {exc.args[0]}") from None
        gen = generate(component)
        self.model = model
        self.path = f"components ({model})"
        self.token = gen.token
        self.stepper_ = Stepper(component, name)
        for v in component.variables:
            deps = [d.name for d in gen.dependencies(v)] if v.causality == "output" else None
            self.variables[v.name] = VarInfo(v.name, v.vr, v.causality, "integer" if v.integer else "real",
                                             v.unit, v.description, deps)

    def _guard(self, fn, *args) -> int:
        from components.core.stepper import StepError

        try:
            fn(*args)
            return FmiStatus.OK
        except StepError as exc:
            self.messages.append(str(exc))
            self.diverged = self.diverged or getattr(exc, "diverged", False)
            return FmiStatus.ERROR

    def start(self, start_time: float, parameters: dict[str, float]) -> None:
        for key, value in parameters.items():
            self.stepper_.set(key, value)
        self.stepper_.setup(start_time)
        self.stepper_.enter_initialization()

    def exit_initialization(self) -> None:
        self.stepper_.exit_initialization()

    def getter(self, names, out):
        vrs = [self.variables[n].vr for n in names]
        get = self.stepper_.get_values

        def fetch(out=out):
            out[:] = get(vrs)

        return self._guard, (fetch,)

    def setter(self, names, values):
        vrs = [self.variables[n].vr for n in names]
        return self._guard, (self.stepper_.set_values, vrs, values)

    def stepper(self, t, h):
        do_step = self.stepper_.do_step

        def step():
            do_step(t.value, h.value)

        return self._guard, (step,)

    def close(self) -> None:
        self.stepper_.terminate()
