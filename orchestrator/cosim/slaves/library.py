"""An FMU's shared library through fmpy, as the field exports them: FMI plumbing written once.

``load`` gives an fmpy FMU object whose missing functions raise ``MissingFunction`` when called
instead of refusing the FMU (many leave out what they never need); ``check_functions`` requires
those the master calls in every run and those of every capability the modelDescription declares;
``fmi2_callbacks`` / ``fmi1_callbacks`` build the callback structs (``calloc``/``free``, no
``stepFinished``, a logger that formats safely and reaches the instance's slave).
"""

from __future__ import annotations

import ctypes
from collections.abc import Callable
from functools import cache

from orchestrator.cosim.slaves.base import SlaveError
from orchestrator.errors import UserError


class MissingFunction(SlaveError):
    """The master called a function the FMU's library does not export."""


class _Missing:
    """Stands in for a function the library does not export; fmpy sets attributes on it."""

    def __init__(self, name: str) -> None:
        self.name = self.__name__ = name

    def __call__(self, *args):
        raise MissingFunction(f"the FMU does not export {self.name}")


class _Prototype:
    """What fmpy's ``_loadFunctions`` sets on one C function, recorded instead of bound."""

    def __init__(self, name: str) -> None:
        self.__name__ = name


class _Recorder:
    """A library whose every symbol is a ``_Prototype``: fmpy's reading of its signatures, kept."""

    def __getattr__(self, name: str) -> _Prototype:
        return _Prototype(name)


#: (fmpy class, model identifier) -> {fmpy's name: (C symbol, argnames, argtypes, restype)}
_PROTOTYPES: dict[tuple[type, str], dict[str, tuple]] = {}


def _prototypes(cls: type, fmu) -> dict[str, tuple]:
    """The prototypes fmpy gives the functions of ``cls``, read once per class and identifier
    (FMI 1.0 symbols carry it): fmpy reads every signature again for each instance it loads."""
    key = (cls, fmu.modelIdentifier)
    if key not in _PROTOTYPES:
        dll, fmu.dll = fmu.dll, _Recorder()
        try:
            cls._loadFunctions(fmu)
        finally:
            fmu.dll = dll
        _PROTOTYPES[key] = {
            name: (f.__name__, tuple(f.argnames), tuple(f.argtypes), f.restype) for name, f in fmu._functions.items()
        }
    return _PROTOTYPES[key]


class _Functions(dict):
    """fmpy's table of one instance's C functions, each bound from its prototype on first use
    (a run calls a few of them through fmpy; bound ctypes functions weigh on the garbage
    collector); a ``_Missing`` for what the library does not export."""

    def __init__(self, dll: ctypes.CDLL, prototypes: dict[str, tuple]) -> None:
        super().__init__()
        self._dll, self._prototypes = dll, prototypes

    def __missing__(self, name: str):
        symbol, argnames, argtypes, restype = self._prototypes[name]
        f = exported(self._dll, symbol)
        if f is None:
            f = _Missing(symbol)
        f.argnames, f.argtypes, f.restype = argnames, argtypes, restype
        self[name] = f
        return f


def exported(dll: ctypes.CDLL, name: str):
    """A new function object of ``name`` in ``dll`` (none cached on it), None if it does not export it."""
    try:
        return dll._FuncPtr((name, dll))
    except AttributeError:
        return None


@cache
def _tolerant(cls: type) -> type:
    def _loadFunctions(self) -> None:  # noqa: N802 - fmpy's name
        self._functions = _Functions(self.dll, _prototypes(cls, self))

    return type(cls.__name__, (cls,), {"_loadFunctions": _loadFunctions})


#: (unpacked folder, model identifier) of FMUs that returned fmiFatal in this process
_FATAL: set[tuple[str, str]] = set()


def load(cls: type, **kwargs):
    """``cls(**kwargs)`` (an fmpy FMU class), its functions bound on first use; UserError
    for an FMU that returned fmiFatal earlier in this process (its library stays loaded, and the
    standard allows no further call to any of its instances)."""
    if (kwargs["unzipDirectory"], kwargs["modelIdentifier"]) in _FATAL:
        raise UserError(
            f"instance '{kwargs['instanceName']}': this FMU returned fmiFatal earlier in this process, "
            f"after which the FMI standard allows no further call to it"
        )
    return _tolerant(cls)(**kwargs)


def fatal(fmu) -> None:
    """``fmu`` returned fmiFatal: no instance of it is made again in this process."""
    _FATAL.add((fmu.unzipDirectory, fmu.modelIdentifier))


#: what the master calls in every run, by FMI version and interface (fmpy's names)
_ALWAYS = {
    (1, "co-simulation"): (
        "fmi1InstantiateSlave",
        "fmi1InitializeSlave",
        "fmi1DoStep",
        "fmi1TerminateSlave",
        "fmi1FreeSlaveInstance",
    ),
    (1, "model-exchange"): (
        "fmi1InstantiateModel",
        "fmi1Initialize",
        "fmi1SetTime",
        "fmi1SetContinuousStates",
        "fmi1GetContinuousStates",
        "fmi1GetDerivatives",
        "fmi1GetEventIndicators",
        "fmi1GetNominalContinuousStates",
        "fmi1CompletedIntegratorStep",
        "fmi1EventUpdate",
        "fmi1Terminate",
        "fmi1FreeModelInstance",
    ),
    (2, "co-simulation"): (
        "fmi2Instantiate",
        "fmi2SetupExperiment",
        "fmi2EnterInitializationMode",
        "fmi2ExitInitializationMode",
        "fmi2DoStep",
        "fmi2Terminate",
        "fmi2FreeInstance",
    ),
    (2, "model-exchange"): (
        "fmi2Instantiate",
        "fmi2SetupExperiment",
        "fmi2EnterInitializationMode",
        "fmi2ExitInitializationMode",
        "fmi2SetTime",
        "fmi2SetContinuousStates",
        "fmi2GetContinuousStates",
        "fmi2GetDerivatives",
        "fmi2CompletedIntegratorStep",
        "fmi2EnterEventMode",
        "fmi2NewDiscreteStates",
        "fmi2EnterContinuousTimeMode",
        "fmi2Terminate",
        "fmi2FreeInstance",
    ),
    (3, "co-simulation"): (
        "fmi3InstantiateCoSimulation",
        "fmi3EnterInitializationMode",
        "fmi3ExitInitializationMode",
        "fmi3DoStep",
        "fmi3Terminate",
        "fmi3FreeInstance",
    ),
    (3, "model-exchange"): (
        "fmi3InstantiateModelExchange",
        "fmi3EnterInitializationMode",
        "fmi3ExitInitializationMode",
        "fmi3SetTime",
        "fmi3SetContinuousStates",
        "fmi3GetContinuousStates",
        "fmi3GetContinuousStateDerivatives",
        "fmi3CompletedIntegratorStep",
        "fmi3EnterEventMode",
        "fmi3UpdateDiscreteStates",
        "fmi3EnterContinuousTimeMode",
        "fmi3Terminate",
        "fmi3FreeInstance",
    ),
    (3, "scheduled-execution"): (
        "fmi3InstantiateScheduledExecution",
        "fmi3EnterInitializationMode",
        "fmi3ExitInitializationMode",
        "fmi3ActivateModelPartition",
        "fmi3Terminate",
        "fmi3FreeInstance",
    ),
}
#: the functions a declared capability promises (the attribute of the interface element)
_CAPABILITIES = {
    2: {
        "canGetAndSetFMUstate": ("fmi2GetFMUstate", "fmi2SetFMUstate", "fmi2FreeFMUstate"),
        "canSerializeFMUstate": ("fmi2SerializedFMUstateSize", "fmi2SerializeFMUstate", "fmi2DeSerializeFMUstate"),
        "providesDirectionalDerivative": ("fmi2GetDirectionalDerivative",),
    },
    3: {
        "canGetAndSetFMUState": ("fmi3GetFMUState", "fmi3SetFMUState", "fmi3FreeFMUState"),
        "canSerializeFMUState": ("fmi3SerializedFMUStateSize", "fmi3SerializeFMUState", "fmi3DeserializeFMUState"),
        "providesDirectionalDerivatives": ("fmi3GetDirectionalDerivative",),
        "providesAdjointDerivatives": ("fmi3GetAdjointDerivative",),
    },
}


def _c_name(name: str, identifier: str) -> str:
    """The symbol of fmpy's function ``name`` (FMI 1.0 symbols carry the model identifier)."""
    return f"{identifier}_{name.replace('fmi1', 'fmi')}" if name.startswith("fmi1") else name


def check_functions(fmu, version: int, interface: str, element, where: str) -> None:
    """UserError naming the first function the master needs, or a declared capability promises,
    that the library does not export (``element``: the modelDescription's interface element)."""
    identifier = element.modelIdentifier
    for name in _ALWAYS[(version, interface)]:
        if exported(fmu.dll, _c_name(name, identifier)) is None:
            raise UserError(
                f"{where}: the FMU does not export {_c_name(name, identifier)}, which every {interface} run calls"
            )
    for capability, names in _CAPABILITIES.get(version, {}).items():
        if getattr(element, capability, False):
            for name in names:
                if exported(fmu.dll, name) is None:
                    raise UserError(f'{where}: the FMU declares {capability}="true" but does not export {name}')


# -- callbacks --------------------------------------------------------------------------------

_SINK = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_char_p)
_ROUTES: dict[int, Callable] = {}  # componentEnvironment -> the slave's log method
_BY_NAME: dict[bytes, Callable] = {}  # instance name -> the same (FMI 1.0 passes no environment)


def _route(env, instance, status, category, message) -> None:
    log = _ROUTES.get(env or 0) or _BY_NAME.get(instance or b"")
    if log is not None:
        log(category, message)


@cache
def _logger() -> tuple[int, object]:
    """(address of the C logger, what keeps it alive): frictwin's own (``fmi_logger.c``) when the
    native library is built, else fmpy's proxy (which formats every message with vsnprintf)."""
    from orchestrator.cosim.supervision import guard

    sink = _SINK(_route)
    lib = guard.native()
    if lib is not None:
        lib.frictwin_logger_sink.argtypes = [_SINK]
        lib.frictwin_logger_sink(sink)
        return ctypes.cast(lib.frictwin_fmi_logger, ctypes.c_void_p).value, (lib, sink)
    from fmpy.fmi2 import fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
    from fmpy.logging import addLoggerProxy

    proxy = fmi2CallbackFunctions()
    python = fmi2CallbackLoggerTYPE(lambda *args: _route(*args))
    proxy.logger = python
    addLoggerProxy(ctypes.byref(proxy))  # replaces proxy.logger by fmpy's C formatter
    return ctypes.cast(proxy.logger, ctypes.c_void_p).value, (proxy, python, sink)


@cache
def _memory() -> tuple[int, int]:
    libc = ctypes.CDLL(None)
    return ctypes.cast(libc.calloc, ctypes.c_void_p).value, ctypes.cast(libc.free, ctypes.c_void_p).value


def register(slave, instance: str) -> int:
    """Route what the FMU of ``slave`` logs to ``slave.log``; the componentEnvironment to pass."""
    env = id(slave)
    _ROUTES[env] = _BY_NAME[instance.encode()] = slave.log
    return env


def unregister(slave, instance: str) -> None:
    _ROUTES.pop(id(slave), None)
    if _BY_NAME.get(instance.encode()) == slave.log:
        del _BY_NAME[instance.encode()]


def _fill(callbacks, env: int | None) -> None:
    logger, _ = _logger()
    calloc, free = _memory()
    fields = dict(callbacks._fields_)
    callbacks.logger = ctypes.cast(logger, fields["logger"])
    callbacks.allocateMemory = ctypes.cast(calloc, fields["allocateMemory"])
    callbacks.freeMemory = ctypes.cast(free, fields["freeMemory"])
    callbacks.stepFinished = fields["stepFinished"]()  # NULL: no asynchronous stepping
    if env is not None:
        callbacks.componentEnvironment = env


def fmi2_callbacks(slave, instance: str):
    """fmi2CallbackFunctions for an instance of ``slave`` (keep it as long as the instance lives)."""
    from fmpy.fmi2 import fmi2CallbackFunctions

    callbacks = fmi2CallbackFunctions()
    _fill(callbacks, register(slave, instance))
    return callbacks


def fmi1_callbacks(slave, instance: str):
    """fmiCallbackFunctions (FMI 1.0, co-simulation and model exchange) for an instance of ``slave``."""
    from fmpy.fmi1 import fmi1CallbackFunctions

    callbacks = fmi1CallbackFunctions()
    register(slave, instance)
    _fill(callbacks, None)
    return callbacks
