"""What FMI 2.0 and 3.0 slaves share: the unpacked FMU, its variables, its C functions by type.

A subclass sets ``self.fmu`` (an instantiated fmpy ``FMU2Slave``, ``FMU2Model``, ``FMU3Slave``
or ``FMU3Model``) in ``instantiate``; every typed call is then bound by name from its library
(``fmi2GetInteger``, ``fmi3GetUInt16``, ``fmi3SetBinary`` ...) on first use, so a Model
Exchange slave inherits them unchanged.
"""

from __future__ import annotations

import ctypes
from collections.abc import Callable
from pathlib import Path

from orchestrator.cosim.fmi import cache as fmu_cache
from orchestrator.cosim.fmi.variables import TYPES, from_model_description
from orchestrator.cosim.slaves import library as fmi_library
from orchestrator.cosim.slaves.base import FmiState, Slave, SlaveError
from orchestrator.cosim.slaves.values import Buffer
from orchestrator.cosim.status import LAST_SUCCESS, FmiStatus


def _element(vtype: str, value):
    """A Python value as a typed buffer takes it."""
    kind = TYPES[vtype].kind
    if kind == "float":
        return float(value)
    if kind == "int":
        return int(value)
    if kind == "bool":
        return bool(value)
    if kind == "string":
        return value.encode() if isinstance(value, str) else value
    return bytes(value)


class FmuSlave(Slave):
    """An FMU: ``PREFIX`` ("fmi2"/"fmi3"), ``CTYPES`` (type -> C element type, "binary" for
    Binary) and ``FUNCTIONS`` (type -> the suffix of its get/set functions) per version."""

    PREFIX = ""
    CTYPES: dict = {}
    FUNCTIONS: dict[str, str] = {}
    #: the FMU-state functions after the prefix: get, set, free, size, serialize, deserialize
    STATE = (
        "GetFMUstate",
        "SetFMUstate",
        "FreeFMUstate",
        "SerializedFMUstateSize",
        "SerializeFMUstate",
        "DeSerializeFMUstate",
    )

    def __init__(self, name: str, path: Path, md, tolerance: float | None = None) -> None:
        super().__init__(name)
        self.md = md
        self.model = md.modelName
        self.path = str(path)
        self.token = md.guid or ""
        self.kind = f"fmi{md.fmiMajorVersion}"
        if tolerance is not None:
            self.tolerance = tolerance
        # a library of its own per instance for an FMU that says it needs one, and for FMI 1.0 (whose
        # capabilities fmpy does not read): the others share one, as the standard allows
        once = md.fmiMajorVersion == 1 or any(
            getattr(i, "canBeInstantiatedOnlyOncePerProcess", False) for i in (md.coSimulation, md.modelExchange)
        )
        folder, self._release = fmu_cache.unpack(path, own_copy=once)  # unpacked once, content-addressed
        self.unzipdir = str(folder)
        self.variables = from_model_description(md)
        self._keep: list = []  # ctypes objects the FMU may point to
        self._dll: dict | None = None  # name -> C function, from ``_raw`` on
        self.fmu = None  # the fmpy FMU object, from ``instantiate`` on
        self.state = FmiState.LOADED

    def describe(self) -> dict[str, str]:
        return {**super().describe(), "interface": self.interface}

    # -- C functions ---------------------------------------------------------------------

    def _raw(self) -> None:
        """The instance's pointer, and its functions bound anew without argtypes: the per-step
        calls pass ready-made ctypes objects, which halves the cost of a call (fmpy's own
        function objects keep theirs)."""
        self._component = ctypes.c_void_p(self.fmu.component)
        self._dll = {}

    def _function(self, name: str):
        """The C function ``name`` of the instance's library, the same object on every use."""
        if self._dll is None:
            self._raw()
        f = self._dll.get(name)
        if f is None:
            f = fmi_library.exported(self.fmu.dll, name)
            if f is None:
                raise fmi_library.MissingFunction(
                    f"instance '{self.name}' ({self.model}): the FMU does not export {name}, which this run calls"
                )
            self._dll[name] = f
        return f

    @property
    def _get(self):
        """The Float64 getter (fmi2GetReal / fmi3GetFloat64), the same object on every use."""
        return self._function(f"{self.PREFIX}Get{self.FUNCTIONS['Float64']}")

    @property
    def _set(self):
        return self._function(f"{self.PREFIX}Set{self.FUNCTIONS['Float64']}")

    def _load(self, cls, interface: str, element):
        """The fmpy FMU object of class ``cls`` for ``interface`` (``element``: its modelDescription
        element), its library loaded; UserError if it lacks a function the run needs."""
        self.fmu = fmi_library.load(
            cls,
            guid=self.md.guid,
            unzipDirectory=self.unzipdir,
            modelIdentifier=element.modelIdentifier,
            instanceName=self.name,
        )
        fmi_library.check_functions(
            self.fmu, int(self.kind[-1]), interface, element, f"instance '{self.name}' ({self.path})"
        )
        return self.fmu

    def _fmi(self, call: Callable, *args):
        """An fmpy call; the status of a failing one is noted before its exception goes on."""
        from fmpy.fmi1 import FMICallException

        try:
            return call(*args)
        except FMICallException as exc:
            self.note_status(exc.status)
            raise

    def _arrays(self, names: list[str]):
        vrs = (ctypes.c_uint * max(1, len(names)))(*[self.variables[n].vr for n in names])
        self._keep.append(vrs)
        return vrs

    def _args(self, names: list[str], values: tuple, n_values: int) -> tuple:
        """The arguments of a get/set call after the function: FMI 2.0 (c, vr, nvr, values...)."""
        return (self._component, self._arrays(names), ctypes.c_size_t(len(names)), *values)

    def _typed(self, vtype: str, setter: bool) -> Callable:
        if vtype not in self.FUNCTIONS:
            raise SlaveError(f"instance '{self.name}': FMI {self.PREFIX[-1]} has no {vtype} values")
        return self._function(f"{self.PREFIX}{'Set' if setter else 'Get'}{self.FUNCTIONS[vtype]}")

    # -- the slave interface -------------------------------------------------------------

    def buffer(self, vtype: str, n: int) -> Buffer:
        return Buffer(self.CTYPES[vtype], n)

    def typed_getter(self, vtype: str, names: list[str], buf: Buffer) -> tuple[Callable, tuple]:
        return self._typed(vtype, False), self._args(names, buf.args, len(buf))

    def typed_setter(self, vtype: str, names: list[str], buf: Buffer) -> tuple[Callable, tuple]:
        return self._typed(vtype, True), self._args(names, buf.args, len(buf))

    def set_values(self, names: list[str], values: list) -> None:
        """Set variables to Python values (lists for arrays), one call per variable (as fmpy
        does: some FMUs mishandle several values of a type in one call); SlaveError on failure."""
        for name, value in zip(names, values, strict=True):
            var = self.variables[name]
            flat = value if isinstance(value, list | tuple) else [value]
            buf = self.buffer(var.type, len(flat))
            for i, element in enumerate(flat):
                buf[i] = item = _element(var.type, element)
                if type(item) is int and buf[i] != item:  # ctypes wraps integers silently
                    raise SlaveError(f"setting {name} failed: {item} does not fit its C type ({var.type})")
            f, args = self.typed_setter(var.type, [name], buf)
            if (status := f(*args)) > LAST_SUCCESS:
                self.note_status(status)
                raise SlaveError(f"setting {name} failed: {self.last_message()}")

    def get_values(self, names: list[str]) -> list:
        """The Python values of variables (lists for arrays); SlaveError on failure."""
        out = {}
        for vtype, group in self._by_type(names, names).items():
            variables = [self.variables[n] for n, _ in group]
            buf = self.buffer(vtype, sum(v.size for v in variables))
            f, args = self.typed_getter(vtype, [v.name for v in variables], buf)
            if (status := f(*args)) > LAST_SUCCESS:
                self.note_status(status)
                raise SlaveError(f"getting {', '.join(v.name for v in variables)} failed: {self.last_message()}")
            i = 0
            for v in variables:
                items = [buf[j] for j in range(i, i + v.size)]
                if vtype == "String":
                    items = [(x or b"").decode(errors="replace") for x in items]
                out[v.name] = items if v.dims else items[0]
                i += v.size
        return [out[n] for n in names]

    def _by_type(self, names: list[str], values: list) -> dict[str, list]:
        groups: dict[str, list] = {}
        for name, value in zip(names, values, strict=True):
            groups.setdefault(self.variables[name].type, []).append((name, value))
        return groups

    # -- its state (``cosim.run.state``) ---------------------------------------------------

    def state_refusal(self, serialize: bool = True) -> str:
        """'' when the FMU declares it can get and set (``serialize``: and serialize) its state."""
        element = self.md.coSimulation
        wanted = ["canGetAndSetFMUstate"] + (["canSerializeFMUstate"] if serialize else [])
        missing = [flag for flag in wanted if not getattr(element, flag, False)]
        if missing:
            return f"the FMU does not declare {' and '.join(missing)}"
        return ""

    def _state_call(self, i: int, *args) -> None:
        name = f"{self.PREFIX}{self.STATE[i]}"
        if (status := self._function(name)(self._component, *args)) > LAST_SUCCESS:
            self.note_status(status)
            raise SlaveError(f"instance '{self.name}' ({self.model}): {name} failed: {self.last_message()}")

    def snapshot(self) -> ctypes.c_void_p:
        state = ctypes.c_void_p()
        self._state_call(0, ctypes.byref(state))
        return state

    def restore(self, snapshot: ctypes.c_void_p) -> None:
        self._state_call(1, snapshot)

    def release(self, snapshot: ctypes.c_void_p) -> None:
        if snapshot and self.fmu is not None and self.worst < FmiStatus.FATAL:
            try:
                self._state_call(2, ctypes.byref(snapshot))
            except Exception:  # noqa: BLE001 - release never raises
                pass

    def serialize(self, snapshot: ctypes.c_void_p) -> bytes:
        size = ctypes.c_size_t()
        self._state_call(3, snapshot, ctypes.byref(size))
        buf = ctypes.create_string_buffer(size.value)
        self._state_call(4, snapshot, buf, size)
        return buf.raw

    def deserialize(self, data: bytes) -> ctypes.c_void_p:
        state = ctypes.c_void_p()
        self._state_call(
            5, ctypes.create_string_buffer(data, len(data)), ctypes.c_size_t(len(data)), ctypes.byref(state)
        )
        return state

    def reset(self) -> None:
        """fmi2Reset / fmi3Reset: the instance as instantiated (fmpy raises on a failing status);
        an instance that returned fmiFatal cannot be reset."""
        if self.worst >= FmiStatus.FATAL or self.state < FmiState.INSTANTIATED:
            raise SlaveError(f"instance '{self.name}' cannot be reset")
        self._fmi(self.fmu.reset)
        self.state = FmiState.INSTANTIATED
        self._forget()
        self._keep.clear()
        self.__dict__.pop("stop_flag", None)

    def end_run(self) -> None:
        """Terminate, where the state machine allows it (after initialisation, no error)."""
        if self.state == FmiState.RUNNING and self.worst < FmiStatus.ERROR:
            try:
                self._fmi(self.fmu.terminate)
            except Exception:  # noqa: BLE001 - a failing terminate: freeInstance still follows
                pass
            self.state = FmiState.TERMINATED

    def close(self) -> None:
        """Terminate and free what the instance reached, calling only what the FMI state machine
        allows from there: nothing after fmiFatal (the standard forbids every further call),
        freeInstance without terminate after an error or before initialisation ended, no
        instance calls at all when instantiation failed (the library is unloaded)."""
        fmi_library.unregister(self, self.name)
        fmu = self.fmu
        if fmu is not None and self.worst >= FmiStatus.FATAL:
            fmi_library.fatal(fmu)
        elif fmu is not None:
            self.end_run()  # it terminates through self.fmu
            self.fmu = None
            try:
                if self.state >= FmiState.INSTANTIATED and fmu.component is not None:
                    fmu.freeInstance()  # fmpy unloads the library after it
                else:
                    fmu.freeLibrary()
            except Exception:  # noqa: BLE001 - close never raises
                pass
        self.fmu = None
        self.state = FmiState.LOADED
        self._release()
