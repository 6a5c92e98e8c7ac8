"""FMI 3.0 Clocks: what an FMU declares, when its input clocks tick, what a run can and cannot do.

``declarations`` reads what fmpy does not (intervals and shifts as exact fractions of ns,
counters, priorities); ``refusal`` names a clock the interface cannot run; ``Schedule`` gives the
next tick of every time-based input clock on the integer-ns time base, without drift; ``Clocked``
is what the clocked slaves share: clocks as Booleans on the bus, clocked variables held between
ticks, clocked inputs applied at their ticks, triggered clocks ticked by what is connected to
them, and ticks on a communication point handled after its inputs are set, before any get.
"""

from __future__ import annotations

import ctypes
import zipfile
from collections.abc import Callable
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

from orchestrator.cosim.fmi.variables import VarInfo, start_value
from orchestrator.cosim.slaves.base import FmiState, SlaveError
from orchestrator.cosim.status import LAST_SUCCESS, FmiStatus
from orchestrator.cosim.timebase import NS
from orchestrator.errors import UserError

PERIODIC = ("constant", "fixed", "tunable")
APERIODIC = ("changing", "countdown")
TIME_BASED = PERIODIC + APERIODIC
CHANGED, UNCHANGED, NOT_YET_KNOWN = 2, 1, 0  # fmi3IntervalQualifier


@dataclass
class ClockDecl:
    """One Clock variable as the modelDescription declares it."""

    name: str
    vr: int
    causality: str
    kind: str  # intervalVariability
    interval: Fraction | None = None  # ns, from intervalDecimal or intervalCounter / resolution
    shift: Fraction = Fraction(0)  # ns
    priority: int = 0
    decimal_given: bool = False  # intervalDecimal (or intervalCounter) is in the modelDescription
    description: str = ""

    @property
    def time_based(self) -> bool:
        return self.causality == "input" and self.kind in TIME_BASED

    def label(self) -> str:
        period = f", every {float(self.interval) / NS:g} s" if self.interval else ""
        return f"'{self.name}' ({self.causality} clock, intervalVariability=\"{self.kind}\"{period})"


def _fraction(decimal: str | None, counter: str | None, resolution: str | None) -> Fraction | None:
    """A time of the modelDescription in ns: intervalCounter / resolution (exact) or the decimal."""
    if counter is not None and resolution is not None and int(resolution) > 0:
        return Fraction(int(counter) * NS, int(resolution))
    return Fraction(decimal.strip()) * NS if decimal is not None else None  # "0.2": exactly 2e8 ns


def _ns(seconds: float) -> Fraction:
    """A double from the FMU in ns, read as its shortest decimal (0.2 -> exactly 2e8 ns)."""
    return Fraction(repr(float(seconds))) * NS


def declarations(path: Path, md) -> dict[str, ClockDecl]:
    """The Clock variables of an FMI 3.0 FMU by name (empty for other versions or none)."""
    if not str(md.fmiVersion).startswith("3") or not any(v.type == "Clock" for v in md.modelVariables):
        return {}
    from lxml import etree

    with zipfile.ZipFile(path) as zf:
        root = etree.fromstring(zf.read("modelDescription.xml"))
    out = {}
    for e in root.iterfind("ModelVariables/Clock"):
        name = e.get("name")
        interval = _fraction(e.get("intervalDecimal"), e.get("intervalCounter"), e.get("resolution"))
        shift = _fraction(e.get("shiftDecimal"), e.get("shiftCounter"), e.get("resolution")) or Fraction(0)
        out[name] = ClockDecl(
            name,
            int(e.get("valueReference")),
            e.get("causality", "local"),
            e.get("intervalVariability") or "",
            interval,
            shift,
            int(e.get("priority") or 0),
            interval is not None,
            e.get("description") or "",
        )
    return out


def clocked_by(md) -> dict[str, list[str]]:
    """Variable name -> the names of the clocks it is clocked by (``clocks`` attribute)."""
    out = {}
    for v in md.modelVariables:
        clocks = getattr(v, "clocks", None)
        if clocks:
            out[v.name] = [c if isinstance(c, str) else c.name for c in clocks]
    return out


def refusal(md, path: Path, interface: str) -> str:
    """Why the clocks of this FMU cannot run through ``interface`` ('' when they can), one line."""
    clocks = declarations(path, md)
    if not clocks:
        return ""
    if interface == "co-simulation" and not getattr(md.coSimulation, "hasEventMode", False):
        first = next(iter(clocks.values()))
        return (
            f"clock {first.label()}: its Co-Simulation interface has no event mode (hasEventMode is not "
            f"true), which FMI 3.0 clocks need"
        )
    for c in clocks.values():
        if c.causality == "input" and c.kind not in TIME_BASED + ("triggered",):
            return f"clock {c.label()}: frictwin does not run input clocks of this kind"
        if c.causality in ("output", "local") and c.kind != "triggered":
            return f"clock {c.label()}: an {c.causality} clock must be triggered; frictwin does not run it"
        if c.causality not in ("input", "output", "local"):
            return f"clock {c.label()}: frictwin does not run clocks of causality {c.causality!r}"
        if c.kind == "constant" and not c.interval:
            return f"clock {c.label()}: a constant clock without a positive intervalDecimal cannot be scheduled"
    return ""


# -- the schedule of time-based input clocks --------------------------------------------------


class Schedule:
    """Next ticks (integer ns) of time-based input clocks: periodic ones on anchor + round(i *
    interval), aperiodic ones where the FMU says."""

    def __init__(self, clocks: list[ClockDecl]) -> None:
        self.clocks = {c.name: c for c in clocks}
        self.anchor: dict[str, int] = {}
        self.interval: dict[str, Fraction] = {}
        self.index: dict[str, int] = {}
        self.next: dict[str, int | None] = {c.name: None for c in clocks}

    def periodic(self, name: str, anchor_ns: int, interval: Fraction, first: int = 0) -> None:
        """Ticks at anchor + round(i * interval) for i = first, first + 1, ..."""
        if interval <= 0:
            raise SlaveError(f"clock '{name}': the interval {float(interval) / NS!r} s is not positive")
        self.anchor[name], self.interval[name], self.index[name] = anchor_ns, interval, first
        self.next[name] = anchor_ns + round(first * interval)

    def at(self, name: str, t_ns: int | None) -> None:
        """One next tick (aperiodic clocks); None: none is known."""
        self.interval.pop(name, None)
        self.next[name] = t_ns

    def ticked(self, name: str) -> None:
        """The tick at ``next[name]`` happened: a periodic clock moves on, an aperiodic one waits."""
        if name in self.interval:
            self.index[name] += 1
            self.next[name] = self.anchor[name] + round(self.index[name] * self.interval[name])
        else:
            self.next[name] = None

    def first(self) -> int | None:
        times = [t for t in self.next.values() if t is not None]
        return min(times) if times else None

    def due(self, t_ns: int) -> list[str]:
        """The clocks ticking at ``t_ns`` (missed ticks before it too), in priority order."""
        names = [n for n, t in self.next.items() if t is not None and t <= t_ns]
        return sorted(names, key=lambda n: (self.clocks[n].priority, self.clocks[n].vr))


# -- the slave side ----------------------------------------------------------------------------


class ClockCallFailed(Exception):
    """An FMI clock call returned a failing status."""

    def __init__(self, what: str, status: int) -> None:
        super().__init__(what)
        self.status = status


class Clocked:
    """Mixin of the clocked FMI 3.0 slaves (put before the FMU slave class). The subclass
    implements ``_event(t_ns)`` (an event at t_ns: the input clocks due then tick, ``_ticks_at``)
    and calls ``_setup_clocks`` at the end of ``__init__``."""

    clocked_slave = True
    rebinds_after_reset = False

    def state_refusal(self, serialize: bool = True) -> str:
        return "an FMU with Clocks: the master's schedule of its ticks is not part of a saved state"

    def _setup_clocks(self, path: Path, md) -> None:
        self.clock_decls = declarations(path, md)
        self.clocked = {n: cs for n, cs in clocked_by(md).items() if n in self.variables or n in self.clock_decls}
        deps = {
            u.variable.name: [d.name for d in u.dependencies] if u.dependencies is not None else None
            for u in md.outputs
        }
        for c in self.clock_decls.values():
            self.variables[c.name] = VarInfo(
                c.name,
                c.vr,
                c.causality,
                "Boolean",
                "",
                c.description or f"1 when the clock ticked in the step ending here ({c.kind})",
                deps.get(c.name),
                "discrete",
            )
        self.schedule = Schedule([c for c in self.clock_decls.values() if c.time_based])
        self.triggered_inputs = [
            c.name for c in self.clock_decls.values() if c.causality == "input" and c.kind == "triggered"
        ]
        self.polled = [c.name for c in self.clock_decls.values() if c.causality in ("output", "local")]
        self._driven: set[str] = set()  # triggered input clocks a setter drives
        self.terminated_flag = ctypes.c_bool(False)  # the stop flag the master reads (co-simulation)
        self._reset_clocks()

    def _reset_clocks(self) -> None:
        self.now_ns = 0
        self.h_ns = 1
        self.last_tick: dict[str, int] = {}  # clock -> time of its last tick (ns)
        self.held: dict[str, object] = {}  # clocked variable -> its value since its clock's last tick
        self.pending: dict[str, object] = {}  # clocked input -> the value to set at its next tick
        self.applied: dict[str, object] = {}  # clocked input -> the value set at its last tick
        self.triggers: set[str] = set()  # triggered input clocks asked to tick now
        self.catch_up_due = False  # an event at now_ns is waiting (ticks on this communication point)
        self.terminated_flag.value = False
        self.clock_terminated_at: float | None = None
        self.schedule = Schedule(list(self.schedule.clocks.values()))

    # -- calls ---------------------------------------------------------------------------

    def _c(self, name: str, *args) -> None:
        """fmi3<name>(instance, *args); ClockCallFailed on a failing status."""
        status = self._function(f"fmi3{name}")(self._component, *args)
        if status > LAST_SUCCESS:
            self.note_status(status)
            raise ClockCallFailed(f"fmi3{name}", status)

    def _vrs(self, names: list[str]):
        return (ctypes.c_uint * max(1, len(names)))(*[self.variables[n].vr for n in names])

    def set_clocks(self, names: list[str]) -> None:
        if names:
            self._c(
                "SetClock",
                self._vrs(names),
                ctypes.c_size_t(len(names)),
                (ctypes.c_bool * len(names))(*[True] * len(names)),
            )

    def poll_clocks(self, t_ns: int) -> list[str]:
        """fmi3GetClock of the output (and local) clocks: those active now, marked as ticked."""
        if not self.polled:
            return []
        values = (ctypes.c_bool * len(self.polled))()
        self._c("GetClock", self._vrs(self.polled), ctypes.c_size_t(len(self.polled)), values)
        active = [n for n, v in zip(self.polled, values, strict=True) if v]
        for n in active:
            self.last_tick[n] = t_ns
        return active

    def intervals(self, names: list[str]) -> list[tuple[float, int]]:
        """fmi3GetIntervalDecimal: (interval s, qualifier) per clock."""
        n = len(names)
        values, qualifiers = (ctypes.c_double * max(1, n))(), (ctypes.c_int * max(1, n))()
        if names:
            self._c("GetIntervalDecimal", self._vrs(names), ctypes.c_size_t(n), values, qualifiers)
        return [(values[i], qualifiers[i]) for i in range(n)]

    def shifts(self, names: list[str]) -> list[float]:
        n = len(names)
        values = (ctypes.c_double * max(1, n))()
        if names:
            self._c("GetShiftDecimal", self._vrs(names), ctypes.c_size_t(n), values)
        return [values[i] for i in range(n)]

    # -- the schedule, at initialisation and after events --------------------------------------

    def _plan_initial(self, start_ns: int) -> None:
        """In initialisation mode: the first tick of every time-based input clock."""
        for c in self.schedule.clocks.values():
            if c.kind == "constant" or (c.kind in ("fixed", "tunable") and c.decimal_given):
                if c.kind != "constant":
                    self._c(
                        "SetIntervalDecimal",
                        self._vrs([c.name]),
                        ctypes.c_size_t(1),
                        (ctypes.c_double * 1)(float(c.interval) / NS),
                    )
                self.schedule.periodic(c.name, start_ns + round(c.shift), c.interval)
            elif c.kind in ("fixed", "tunable"):
                ((interval, _),) = self.intervals([c.name])  # asked in initialisation mode, whatever the qualifier
                (shift,) = self.shifts([c.name])
                self.schedule.periodic(c.name, start_ns + round(_ns(shift)), _ns(interval))
            else:  # changing, countdown: the first interval counts from the start
                ((interval, qualifier),) = self.intervals([c.name])
                if qualifier != NOT_YET_KNOWN or c.kind == "changing":
                    self.schedule.at(c.name, start_ns + round(_ns(interval)))

    def _replan(self, t_ns: int, ticked: list[str], countdown: bool = True) -> None:
        """After an event at t_ns: intervals that may have changed (tunable without a declared
        interval, changing clocks that ticked, countdown clocks when ``countdown``)."""
        for c in self.schedule.clocks.values():
            if c.kind == "tunable" and not c.decimal_given:
                ((interval, qualifier),) = self.intervals([c.name])
                if qualifier == CHANGED:
                    self.schedule.periodic(c.name, t_ns, _ns(interval), first=1)
            elif c.kind == "changing" and c.name in ticked:
                ((interval, qualifier),) = self.intervals([c.name])
                if qualifier != NOT_YET_KNOWN:
                    self.schedule.at(c.name, t_ns + round(_ns(interval)))
            elif c.kind == "countdown" and countdown:
                ((interval, qualifier),) = self.intervals([c.name])
                if qualifier == CHANGED:
                    self.schedule.at(c.name, t_ns + round(_ns(interval)))

    def _ticks_at(self, t_ns: int) -> list[str]:
        """The input clocks ticking at t_ns (time-based due, triggered asked), marked as ticked."""
        ticking = self.schedule.due(t_ns)
        for n in ticking:
            self.schedule.ticked(n)
        ticking += sorted(self.triggers - set(ticking), key=lambda n: self.clock_decls[n].priority)
        self.triggers.clear()
        for n in ticking:
            self.last_tick[n] = t_ns
        return ticking

    # -- clocked values --------------------------------------------------------------------------

    def clocked_names(self, clocks: list[str], causalities: tuple[str, ...]) -> list[str]:
        want = set(clocks)
        return [
            n
            for n, cs in self.clocked.items()
            if want.intersection(cs)
            and n in self.variables
            and self.variables[n].causality in causalities
            and n not in self.clock_decls
        ]

    def read_clocked(self, clocks: list[str]) -> None:
        """Hold the values of the variables clocked by ``clocks`` (read while they are active)."""
        names = self.clocked_names(clocks, ("output", "local"))
        if names:
            self.held.update(zip(names, self._plain_get(names), strict=True))

    def write_clocked(self, clocks: list[str]) -> None:
        """Set the clocked inputs of ``clocks`` whose values changed since they were last set."""
        names = [
            n
            for n in self.clocked_names(clocks, ("input",))
            if n in self.pending and self.applied.get(n) != self.pending[n]
        ]
        if names:
            self._plain_set(names, [self.pending[n] for n in names])
            self.applied.update((n, self.pending[n]) for n in names)

    def _hold_initial(self) -> None:
        """In initialisation mode (clocked variables may be read whatever their clocks): every
        clocked output's initial value; one the FMU refuses starts at its start value (or 0)."""
        for name in self.clocked_names(list(self.clock_decls), ("output", "local")):
            try:
                self.held[name] = self._plain_get([name])[0]
            except SlaveError:
                var = self.variables[name]
                value = start_value(var)
                self.held[name] = value if value is not None else ([0] * var.size if var.dims else 0)

    def _plain_get(self, names: list[str]) -> list:
        """The FMU's values of ``names`` (Python values, lists for arrays), past what is held."""
        out = {}
        for vtype in {self.variables[n].type for n in names}:
            group = [n for n in names if self.variables[n].type == vtype]
            buf = self.buffer(vtype, sum(self.variables[n].size for n in group))
            f, args = super().typed_getter(vtype, group, buf)
            if (status := f(*args)) > LAST_SUCCESS:
                self.note_status(status)
                raise SlaveError(f"getting {', '.join(group)} failed: {self.last_message()}")
            i = 0
            for n in group:
                var = self.variables[n]
                items = [buf[j] for j in range(i, i + var.size)]
                out[n] = items if var.dims else items[0]
                i += var.size
        return [out[n] for n in names]

    def _plain_set(self, names: list[str], values: list) -> None:
        """Set ``names`` on the FMU (Python values), past the holding of clocked inputs."""
        for name, value in zip(names, values, strict=True):
            var = self.variables[name]
            flat = value if isinstance(value, list) else [value]
            buf = self.buffer(var.type, len(flat))
            for i, element in enumerate(flat):
                buf[i] = element
            f, args = super().typed_setter(var.type, [name], buf)
            if (status := f(*args)) > LAST_SUCCESS:
                self.note_status(status)
                raise SlaveError(f"setting {name} failed: {self.last_message()}")

    # -- the bus -----------------------------------------------------------------------------

    def _special(self, name: str) -> bool:
        return name in self.clock_decls or name in self.clocked

    def _catch_up(self) -> None:
        """Process the event waiting at now_ns (ticks on this communication point, triggers)."""
        if (self.catch_up_due or self.triggers) and self.state == FmiState.RUNNING:
            self.catch_up_due = False
            self._event(self.now_ns)

    def _value(self, name: str):
        if name in self.clock_decls:
            last = self.last_tick.get(name)
            return last is not None and self.now_ns - self.h_ns < last <= self.now_ns
        if self.state != FmiState.RUNNING:  # initialisation mode: clocked variables may be read
            self.held[name] = self._plain_get([name])[0]
        return self.held[name]

    def _guarded(self, fn: Callable[[], int], what: str) -> Callable[[], int]:
        """fn as a bus call: clock failures become statuses with a message naming them."""

        def call() -> int:
            try:
                return fn()
            except ClockCallFailed as exc:
                self.messages.append(f"{exc} failed at t={self.now_ns / NS:.9g} s ({what}): {self.last_message()}")
                return exc.status
            except SlaveError as exc:
                self.messages.append(str(exc))
                return FmiStatus.ERROR

        return call

    def _clocked_getter(self, names: list[str], target, plain_call: tuple | None, sub) -> tuple[Callable, tuple]:
        """A get of mixed names: the waiting event first, the plain ones from the FMU (into
        ``sub``, copied to their places), clocks and clocked variables from what is held."""
        sizes = [self.variables[n].size for n in names]
        offsets = [sum(sizes[:i]) for i in range(len(names))]
        special = [(n, offsets[i], sizes[i]) for i, n in enumerate(names) if self._special(n)]
        plain_offsets = [
            o for i, n in enumerate(names) if not self._special(n) for o in range(offsets[i], offsets[i] + sizes[i])
        ]

        def get() -> int:
            self._catch_up()
            if plain_call is not None:
                f, args = plain_call
                if (status := f(*args)) > LAST_SUCCESS:
                    return status
                if sub is not target:
                    for j, o in enumerate(plain_offsets):
                        target[o] = sub[j]
            for n, o, size in special:
                value = self._value(n)
                if size == 1 and not self.variables[n].dims:
                    target[o] = value
                else:
                    for j in range(size):
                        target[o + j] = value[j]
            return FmiStatus.OK

        return self._guarded(get, "get"), ()

    def _clocked_setter(self, names: list[str], source, plain_call: tuple | None, sub) -> tuple[Callable, tuple]:
        """A set of mixed names: plain ones to the FMU now (``_set_now`` may defer them),
        clocked inputs held for their clock's next tick, a true triggered input clock ticks now."""
        sizes = [self.variables[n].size for n in names]
        offsets = [sum(sizes[:i]) for i in range(len(names))]
        special = [(n, offsets[i], sizes[i]) for i, n in enumerate(names) if self._special(n)]
        plain_offsets = [
            o for i, n in enumerate(names) if not self._special(n) for o in range(offsets[i], offsets[i] + sizes[i])
        ]
        self._driven.update(n for n, _, _ in special if n in self.triggered_inputs)

        def put() -> int:
            for n, o, size in special:
                if n in self.clock_decls:
                    if source[o] and self.last_tick.get(n) != self.now_ns:  # once per time instant
                        self.triggers.add(n)
                else:
                    self.pending[n] = (
                        source[o] if size == 1 and not self.variables[n].dims else [source[o + j] for j in range(size)]
                    )
            if plain_call is None:
                return FmiStatus.OK
            if sub is not source:
                for j, o in enumerate(plain_offsets):
                    sub[j] = source[o]
            return self._set_now(*plain_call)

        return self._guarded(put, "set"), ()

    def _set_now(self, f: Callable, args: tuple) -> int:
        """Set plain inputs (scheduled execution defers them to the next activation)."""
        return f(*args)

    def _split(self, vtype: str, names: list[str], values, make: Callable) -> tuple[tuple | None, object]:
        """(the FMU call of the plain names, its values): ``values`` itself when every name is plain."""
        plain = [n for n in names if not self._special(n)]
        if not plain:
            return None, None
        if len(plain) == len(names):
            return make(vtype, names, values), values
        sub = self.buffer(vtype, sum(self.variables[n].size for n in plain))
        return make(vtype, plain, sub), sub

    def getter(self, names, out):
        if not any(self._special(n) for n in names):
            return self._clocked_getter(names, out, super().getter(names, out), out)
        call, sub = self._split("Float64", names, out, super().typed_getter)
        return self._clocked_getter(names, out, call, sub)

    def setter(self, names, values):
        if not any(self._special(n) for n in names):
            return self._clocked_setter(names, values, super().setter(names, values), values)
        call, sub = self._split("Float64", names, values, super().typed_setter)
        return self._clocked_setter(names, values, call, sub)

    def typed_getter(self, vtype, names, buf):
        call, sub = self._split(vtype, names, buf, super().typed_getter)
        return self._clocked_getter(names, buf, call, sub)

    def typed_setter(self, vtype, names, buf):
        call, sub = self._split(vtype, names, buf, super().typed_setter)
        return self._clocked_setter(names, buf, call, sub)

    def _check_drivers(self, h: float) -> None:
        """UserError naming a triggered input clock nothing drives (bound setters name them)."""
        self.h_ns = max(1, round(h * NS))
        for n in self.triggered_inputs:
            if n not in self._driven:
                raise UserError(
                    f"instances.{self.name}: input clock {self.clock_decls[n].label()} has no driver: "
                    f"connect a Boolean output or an output clock to it"
                )

    def _ask_to_stop(self, t_ns: int) -> None:
        self.terminated_flag.value = True
        self.clock_terminated_at = t_ns / NS
        self.messages.append(
            f"instance '{self.name}' ({self.model}) asked to terminate the simulation at t={t_ns / NS:.9g} s"
        )


def aligned(clock: ClockDecl, step_ns: int) -> bool:
    """Every tick of a periodic clock with a declared interval falls on a communication point."""
    if clock.interval is None:
        return True
    return clock.interval % step_ns == 0 and clock.shift % step_ns == 0
