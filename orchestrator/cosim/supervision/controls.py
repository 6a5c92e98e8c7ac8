"""Run controls: parameter changes asked for from another thread (the live view), applied by the
master at the next communication point and reported to the observers.

``RunControls`` holds the requests and says what the loop (Python or a C kernel) must do with
them; ``hooked_exchange`` puts the realtime wait and the changes in front of a point's exchange,
so a run with neither costs nothing per step. Every scalar parameter of a number or Boolean type
can be asked for; a tunable one is accepted, a fixed one, an unknown name or a bad value refused
with a message, and a value the slave refuses when applied is a refused ``Change``: the run goes on.
"""

from __future__ import annotations

import ctypes
import threading
from dataclasses import dataclass

from orchestrator.cosim.fmi.variables import VarInfo, coerce
from orchestrator.cosim.status import LAST_SUCCESS
from orchestrator.errors import UserError

_KINDS = ("float", "int", "bool")  # value kinds that can be set while running


class Refused(Exception):
    """A parameter request that is not applied; the message says why."""


@dataclass
class Tunable:
    """A parameter of an instance, as the live view shows it (``instance.variable``)."""

    name: str
    instance: str
    variable: VarInfo
    tunable: bool  # False: a fixed parameter (shown, refused when set)
    value: object  # the value in effect
    bounds: tuple[float | None, float | None] = (None, None)


@dataclass
class Change:
    """A parameter change applied at communication point ``k`` (time ``t_ns``); ``received_k``
    (time ``received_ns``) is the point whose exchange had last started when it was asked for.
    ``error``: why the slave refused it (then ``new`` was not set)."""

    t_ns: int
    k: int
    received_k: int
    received_ns: int
    name: str
    old: object
    new: object
    error: str = ""


def _tunable(slave, var: VarInfo) -> bool:
    if var.variability:
        return var.variability == "tunable"
    stepper = getattr(slave, "stepper_", None)  # a component's Python implementation
    if stepper is None:
        return False
    from components.core.fmi import VariableKind

    return stepper.gen.kind(stepper.component.variables[var.vr]) == VariableKind.TUNABLE


def _bounds(slave, var: VarInfo) -> tuple[float | None, float | None]:
    """The declared range (min, max) of a variable, None where there is none."""
    md = getattr(slave, "md", None)
    if md is not None:
        mv = next((v for v in md.modelVariables if v.name == var.name), None)
        return tuple(None if x is None else float(x) for x in (getattr(mv, "min", None), getattr(mv, "max", None)))
    stepper = getattr(slave, "stepper_", None)
    bounds = stepper.component.variables[var.vr].bounds if stepper is not None else None
    return tuple(bounds) if bounds else (None, None)


def _python(var: VarInfo, value) -> object:
    kind = var.fmi_type.kind
    return float(value) if kind == "float" else bool(value) if kind == "bool" else int(value)


def read_value(slave, var: VarInfo) -> object:
    """The current value of a scalar number or Boolean variable (typed get)."""
    buf = slave.buffer(var.type, 1)
    f, args = slave.typed_getter(var.type, [var.name], buf)
    if f(*args) > LAST_SUCCESS:
        raise UserError(f"instance '{slave.name}': reading {var.name} failed: {slave.last_message()}")
    return _python(var, buf[0])


def write_value(slave, var: VarInfo, value) -> str:
    """Set a scalar number or Boolean variable (typed set); '' or what the slave said."""
    buf = slave.buffer(var.type, 1)
    buf[0] = value
    f, args = slave.typed_setter(var.type, [var.name], buf)
    return slave.last_message() if f(*args) > LAST_SUCCESS else ""


class RunControls:
    """Parameter requests from any thread, applied by the master's loop; the contract a loop keeps.

    ``pending`` (a ``c_int``, nonzero while requests wait) is read once before every point's
    exchange: the whole cost when nobody asks. A C kernel reads it at its address and, when it is
    set, returns *before* exchanging point k, so Python calls ``apply(k, t_ns)`` and goes on.
    ``point`` (a ``c_longlong``) is the point whose exchange is about to start, written before
    ``pending`` is read; a request is dated by it. A change asked for while the step from point j
    was under way is in effect at j + 1; ``apply`` returns the ``Change`` records, which the
    master hands to every observer with a ``changed`` method."""

    def __init__(self) -> None:
        self.pending = ctypes.c_int(0)
        self.point = ctypes.c_longlong(-1)
        self.parameters: dict[str, Tunable] = {}
        self._lock = threading.Lock()
        self._queue: list[tuple[str, object, int]] = []
        self._slaves: dict = {}
        self._step_ns = 1
        self.bound = threading.Event()  # set once the table is read (the run has started)

    def bind(self, system) -> None:
        """Read every settable parameter of the system's slaves (after initialisation)."""
        table = {}
        for inst, slave in system.slaves.items():
            for var in slave.variables.values():
                if var.causality != "parameter" or var.dims or var.fmi_type.kind not in _KINDS:
                    continue
                try:
                    value = read_value(slave, var)
                except UserError:
                    continue  # a parameter the slave cannot report is not offered
                table[f"{inst}.{var.name}"] = Tunable(
                    f"{inst}.{var.name}", inst, var, _tunable(slave, var), value, _bounds(slave, var)
                )
        self._slaves = dict(system.slaves)
        self._step_ns = system.scenario.step_ns
        self.parameters = table
        self.bound.set()

    def request(self, name: str, value) -> object:
        """Ask for ``name`` = ``value`` at the next communication point; returns the value as it
        will be set. Refused: an unknown or fixed parameter, a wrong type, outside its range."""
        p = self.parameters.get(name)
        if p is None:
            raise Refused(f"{name}: no such parameter (settable: instance.variable of a tunable parameter)")
        if not p.tunable:
            raise Refused(f"{name} is a fixed parameter: it can be set only before the run starts (--set)")
        try:
            checked = coerce(p.variable, value, name)
        except UserError as exc:
            raise Refused(str(exc)) from None
        lo, hi = p.bounds
        if (lo is not None and checked < lo) or (hi is not None and checked > hi):
            low, high = ("-inf" if lo is None else f"{lo:g}"), ("inf" if hi is None else f"{hi:g}")
            raise Refused(f"{name}: {checked!r} is outside its range [{low}, {high}]")
        with self._lock:
            self._queue.append((name, checked, self.point.value))
            self.pending.value = 1
        return checked

    def waiting(self) -> list[tuple[str, object, int]]:
        """The requests not applied yet, (name, value, received point): part of a saved state."""
        with self._lock:
            return list(self._queue)

    def requeue(self, requests: list[tuple[str, object, int]]) -> None:
        """Requests of a saved state, applied at the next point as if received before it."""
        with self._lock:
            self._queue[:0] = [tuple(r) for r in requests]
            self.pending.value = int(bool(self._queue))

    def apply(self, k: int, t_ns: int) -> list[Change]:
        """Set every waiting value (called by the master before point k's exchange)."""
        with self._lock:
            queue, self._queue = self._queue, []
            self.pending.value = 0
        changes = []
        for name, value, received in queue:
            p = self.parameters[name]
            error = write_value(self._slaves[p.instance], p.variable, value)
            received = max(0, min(received, k - 1))
            change = Change(t_ns, k, received, t_ns - (k - received) * self._step_ns, name, p.value, value, error)
            if not error:
                p.value = value
            changes.append(change)
        return changes


def _marked(wait, marker):
    view, waiting = marker.view, marker.label("waiting for the wall clock (realtime pacing)", call=False)

    def marked(k: int, stop: list[bool]) -> None:
        was, view[0] = view[0], waiting
        wait(k, stop)
        view[0] = was

    return marked


def hooked_exchange(
    before, scenario, stop: list[bool], pacer=None, controls: RunControls | None = None, observers=(), marker=None
):
    """The exchange of a communication point, ``before(k, t)``, preceded by the realtime wait
    (``pacer``, ``cosim.pacing``) and the run controls' check (``controls``): what the master
    runs instead of ``before`` in a paced or controlled run; ``before`` itself otherwise. While
    it waits the call marker (``cosim.guard``) says so, so no FMU call is timed for the wait."""
    if pacer is None and controls is None:
        return before
    wait = None
    if pacer is not None:
        wait = pacer.wait if marker is None else _marked(pacer.wait, marker)
    if controls is None:

        def paced(k: int, t: float) -> None:
            wait(k, stop)
            before(k, t)

        return paced
    listeners = [obs.changed for obs in observers]
    pending, point = controls.pending, controls.point
    start_ns, step_ns = scenario.start_ns, scenario.step_ns

    def apply(k: int) -> None:
        for change in controls.apply(k, start_ns + k * step_ns):
            for listener in listeners:
                listener(change)

    def controlled(k: int, t: float) -> None:
        if wait is not None:
            wait(k, stop)
        point.value = k
        if pending.value:
            apply(k)
        before(k, t)

    return controlled
