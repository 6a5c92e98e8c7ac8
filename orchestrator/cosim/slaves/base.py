"""The base of every slave: ``Slave``, the interface through which the master steps them all."""

from __future__ import annotations

import ctypes
from collections.abc import Callable
from enum import IntEnum
from functools import cached_property

from orchestrator.cosim.fmi.variables import VarInfo

#: the log category under which our FMUs (and the Python stepper) report a divergence: a
#: non-finite state or a failing integrator (components/core/runtime)
DIVERGENCE_CATEGORY = "logDivergence"


class FmiState(IntEnum):
    """How far an FMU instance got, for a clean-up that calls only what the FMI state machine
    allows there (``FmuSlave.close``)."""

    LOADED = 0  # the library (perhaps) loaded, no instance
    INSTANTIATED = 1  # instantiated, or reset
    CONFIGURING = 2  # FMI 3.0 configuration mode
    INITIALIZING = 3  # initialisation mode
    RUNNING = 4  # step mode, event or continuous-time mode
    TERMINATED = 5


class SlaveError(Exception):
    """A slave returned an error status; the message includes what it logged. ``diverged``: the
    slave reported the failure as a divergence (a non-finite value, a failing integrator)."""

    def __init__(self, message: str, diverged: bool = False) -> None:
        super().__init__(message)
        self.diverged = diverged


def text(value: bytes | None) -> str:
    return (value or b"").decode(errors="replace")


class Slave:
    """An instance the master steps; this class holds the variables, messages and termination protocol.

    The master calls, in order: ``instantiate``, ``configure``, ``start``, the bound ``getter`` /
    ``setter`` (Float64, on the bus) and typed calls, ``exit_initialization``, the bound ``stepper``
    at every step, ``stop_requested`` after a step that failed or set ``stop_flag``, then
    ``end_run`` or ``close``. ``variables`` (name -> ``VarInfo``) is filled on construction."""

    kind = ""  # "fmi2", "fmi3", "python"
    interface = "co-simulation"
    stop_flag: ctypes.c_bool | None = None  # set by the step when the slave asks to stop (FMI 3.0)
    #: its bound calls (``getter``, ``setter``) still serve after ``reset``, so a session may keep
    #: them with the bus they write for the next run of the same plan (``System.bound``)
    rebinds_after_reset = False
    terminated = False  # a slave that stopped by itself (Model Exchange) says so here
    terminated_at: float | None = None
    tolerance: float | None = None
    #: its outputs can be read only after ``exit_initialization`` (FMI 1.0: no initialisation mode),
    #: which the initial exchange then calls just before its first get (``Algorithm.initialize``)
    initialized_to_read = False
    worst = 0  # the worst FMI status a call returned (``note_status``)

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
        self.messages.append(text(message))
        if text(category) == DIVERGENCE_CATEGORY:
            self.diverged = True

    def note_status(self, status: int) -> None:
        """A call of this slave returned ``status`` (failing calls only: the hot path does not)."""
        self.worst = max(self.worst, int(status))

    def last_message(self) -> str:
        return self.messages[-1] if self.messages else "no message logged"

    @cached_property
    def structural(self) -> frozenset[str]:
        """The names of its structural parameters (FMI 3.0; set in configuration mode)."""
        return frozenset(v.name for v in self.variables.values() if v.causality == "structuralParameter")

    def inputs(self) -> list[str]:
        return [v.name for v in self.variables.values() if v.causality == "input"]

    def outputs(self) -> list[str]:
        return [v.name for v in self.variables.values() if v.causality == "output"]

    def depends(self, output: str) -> list[str]:
        var = self.variables[output]
        return self.inputs() if var.dependencies is None else var.dependencies

    def describe(self) -> dict[str, str]:
        return {"model": self.model, "implementation": self.kind, "path": self.path, "token": self.token}

    # interface implemented by subclasses, in the order the master calls it
    def instantiate(self) -> None:
        """Load and instantiate (an FMU slave sets ``self.fmu``); after this the calls can be bound."""

    def configure(self, values: dict[str, object]) -> None:
        """Set the structural parameters among ``values`` (FMI 3.0 configuration mode); the System
        resolves the array shapes after it."""

    def start(self, start_time: float, parameters: dict[str, object]) -> None:
        """Set up the experiment (the tolerance), set parameters and start values (Python values as
        ``variables.coerce`` gives them), enter initialisation mode; raises on failure."""

    def exit_initialization(self) -> None:
        """Leave initialisation mode."""

    def getter(self, names: list[str], out) -> tuple[Callable, tuple]:
        """(f, args): f(*args) writes the Float64 values of ``names`` (arrays row-major) into ``out``,
        a ``ctypes.c_double`` view of the bus, and returns the FMI status. The per-step fast path."""
        raise NotImplementedError

    def setter(self, names: list[str], values) -> tuple[Callable, tuple]:
        """(f, args): f(*args) sets the Float64 ``names`` from ``values``, returns a status."""
        raise NotImplementedError

    def buffer(self, vtype: str, n: int):
        """A ``values.Buffer`` for ``n`` elements of ``vtype`` as this slave's typed calls take them
        (``buf.args`` the C arguments, ``buf[i]`` Python values)."""
        raise NotImplementedError

    def typed_getter(self, vtype: str, names: list[str], buf) -> tuple[Callable, tuple]:
        """(f, args): f(*args) writes the ``vtype`` values of ``names`` into ``buf``, returns a status."""
        raise NotImplementedError

    def typed_setter(self, vtype: str, names: list[str], buf) -> tuple[Callable, tuple]:
        """(f, args): f(*args) sets the ``vtype`` ``names`` from ``buf``, returns a status."""
        raise NotImplementedError

    def stepper(self, t: ctypes.c_double, h: ctypes.c_double) -> tuple[Callable, tuple]:
        """(f, args): f(*args) steps from t.value by h.value (the master sets them), returns a status."""
        raise NotImplementedError

    def stop_requested(self) -> float | None:
        """After a step that failed or set ``stop_flag``: the time the slave stopped at if it asks
        to end the run, else None (a failure). A slave asks by setting ``stop_flag`` (FMI 3.0's
        terminateSimulation) or by returning DISCARD from its step."""
        return self.terminated_at if self.terminated else None

    def reset(self) -> None:
        """Back to the state right after ``instantiate``, for another run (``cosim.reuse``): start
        values as a new instance has them, nothing logged, not diverged. Raises when it cannot
        (the session then makes a new slave); this base class cannot."""
        raise NotImplementedError(f"a {type(self).__name__} cannot be reset")

    # -- its state, for saved runs and forks (``cosim.run.state``) --------------------------

    def state_refusal(self, serialize: bool = True) -> str:
        """Why its state cannot be kept and restored exactly ('' when it can); ``serialize``:
        also written to a file."""
        return f"a {type(self).__name__} cannot save its state"

    def snapshot(self) -> object:
        """Its whole state now, kept in memory (an FMU's: fmi2GetFMUstate / fmi3GetFMUState)."""
        raise NotImplementedError(self.state_refusal())

    def restore(self, snapshot: object) -> None:
        """Back to a state ``snapshot`` took (of this slave, or ``deserialize`` made)."""
        raise NotImplementedError(self.state_refusal())

    def release(self, snapshot: object) -> None:
        """Free a snapshot (never raises)."""

    def serialize(self, snapshot: object) -> bytes:
        """A snapshot as bytes, which ``deserialize`` of an instance of the same model reads."""
        raise NotImplementedError(self.state_refusal())

    def deserialize(self, data: bytes) -> object:
        """A snapshot from ``serialize``'s bytes; SlaveError when the slave refuses them."""
        raise NotImplementedError(self.state_refusal())

    def _forget(self) -> None:
        """What a run left on the slave: messages (the same list), divergence, failing statuses."""
        self.messages.clear()
        self.diverged = False
        self.worst = 0

    def end_run(self) -> None:
        """The run is over and the slave is kept for another (terminate, do not free); never raises."""

    def close(self) -> None:
        """Terminate and free; never raises."""
