"""The co-simulation algorithm: a bound plan's exchange (gets, transfers, sets) and steps.

``ordered`` coupling propagates values at each communication point in the order of the declared
direct feedthrough; ``jacobi`` sets every input from the outputs of the previous step (sampled
right after it, or after the transfer with ``sample=AFTER_TRANSFER``): docs/cosimulation.md.
A slave that asks to stop ends the run at that point (``Terminated``, then ``final_sample``).
Before every call its label goes into the ``CallMarker`` (one int store), so the watchdog and
the native guard can name a call that hangs or crashes.
"""

from __future__ import annotations

import ctypes
import math
import weakref
from collections.abc import Callable
from functools import partial
from typing import NamedTuple

from orchestrator.cosim.run import loops
from orchestrator.cosim.run.scenario import Scenario
from orchestrator.cosim.run.system import SET, Action, System, Transfer
from orchestrator.cosim.slaves import Slave, SlaveError
from orchestrator.cosim.status import LAST_SUCCESS, FmiStatus
from orchestrator.cosim.supervision.guard import NO_TIME, POINT_TIME, STEP_TIME, CallMarker
from orchestrator.cosim.timebase import NS
from orchestrator.errors import UserError

AFTER_STEP, AFTER_TRANSFER = "after_step", "after_transfer"  # where a Jacobi sample is taken


class Exchange(NamedTuple):
    """A get or set of a communication point, bound: a set first copies its inputs on the bus
    (``plain`` slot pairs, ``special`` transfers); then ``f(*args)`` returns the FMI status.
    ``label`` is its call marker's, ``action`` the plan's action it binds."""

    is_set: bool
    plain: list[tuple[int, int]]
    special: list[Transfer]
    f: Callable[..., int]
    args: tuple
    action: Action
    label: int
    every: int = 1  # run at points k with k % every == 0 only (its slave's own, longer step)


class Step(NamedTuple):
    """A slave's step, bound: ``f(*args)`` steps it from the time cell and returns the status;
    ``every``: at points k with k % every == 0 only, over its ``h`` (every scenario steps)."""

    f: Callable[..., int]
    args: tuple
    slave: Slave
    label: int
    every: int = 1
    h: ctypes.c_double | None = None


class Terminated(Exception):
    """Slaves asked to stop in the step from ``t``: ``stopped`` maps their names to the time each
    stopped at; ``complete`` says whether all of them reached the step's end."""

    def __init__(self, stopped: dict[str, float], t: float, h: float) -> None:
        self.stopped, self.t, self.h = stopped, t, h
        self.complete = all(at >= t + h / 2 for at in stopped.values())
        super().__init__("; ".join(f"instance '{n}' asked to stop at t={at:.9g} s" for n, at in stopped.items()))


def failure(slave: Slave, what: str, t: float, status: int = FmiStatus.ERROR) -> SlaveError:
    """The error of a call that returned a failing ``status``, with what the slave logged."""
    slave.note_status(status)
    return SlaveError(
        f"instance '{slave.name}' ({slave.model}): {what} failed at t={t:.9g} s: {slave.last_message()}",
        diverged=slave.diverged,
    )


def call_name(slave: Slave, kind: str, vtype: str = "Float64") -> str:
    """The FMI function a get, a set or a step of ``slave`` calls (``kind``: "get", "set", "step")."""
    prefix = {"fmi1": "fmi", "fmi2": "fmi2", "fmi3": "fmi3"}.get(slave.kind)
    if prefix is None:
        return f"{kind} ({slave.kind or 'Python'} implementation)"
    if kind == "step":
        return f"{prefix}DoStep" if slave.interface != "model-exchange" else "the Model Exchange step (CVODE)"
    return f"{prefix}{kind.capitalize()}{getattr(slave, 'FUNCTIONS', {}).get(vtype, vtype)}"


def _label(slave: Slave, kind: str, vtype: str, tail: str) -> str:
    """The text of a call's label (``CallMarker.label``): the instance, the FMI function of a get, a
    set or a step (``kind`` "" for the initialisation), and ``tail``."""
    what = call_name(slave, kind, vtype) if kind else "initialisation (parameters, start values, initialisation mode)"
    return f"instance '{slave.name}' ({slave.model}): {what}{tail}"


def _transfer(bus, tr: Transfer, k: int) -> float:
    """quantize(factor * source + offset + noise[k]); a value too large for its quantum to
    matter (value / quantum overflows) stays as it is."""
    c = tr.connection
    value = bus[tr.source] * c.factor + c.offset
    if tr.noise is not None:
        value += tr.noise[k]
    if c.quantum > 0.0:
        steps = value / c.quantum + 0.5
        if math.isfinite(steps):
            value = c.quantum * math.floor(steps)
    return value


class Algorithm:
    """Binds a system's plan to its bus; ``before(k, t)``, ``step(k, t)`` and ``after(k, t)`` (None
    for ordered coupling) are the per-step work, plain functions for the execution loop. A slave
    with a step of its own (``every`` scenario steps) has its sets, gets and steps at the points k
    with k % every == 0 only: its inputs sampled there and held, its outputs held on the bus."""

    def __init__(
        self, system: System, scenario: Scenario, sample: str = AFTER_STEP, marker: CallMarker | None = None
    ) -> None:
        if sample not in (AFTER_STEP, AFTER_TRANSFER):
            raise ValueError(f"sample: expected {AFTER_STEP!r} or {AFTER_TRANSFER!r}, got {sample!r}")
        self.system, self.scenario = system, scenario
        self.marker = marker = marker if marker is not None else CallMarker()
        self.jacobi = scenario.coupling == "jacobi"
        plan, self.bus, self.bus_np = system.bound(self.jacobi, scenario.n_steps + 1)
        self.loop = (
            None if self.jacobi or not system.tears else loops.solver(system, plan, self.bus, scenario, _transfer)
        )
        self.columns: dict[str, list[tuple[str, int]]] = {}
        for inst, name in system.recorded:
            self.columns.setdefault(inst, []).append((name, system.slot[(inst, name)]))
        every = {name: scenario.every(name) if name in scenario.instances else 1 for name in system.slaves}
        self.actions = [
            Exchange(
                a.kind == SET,
                a.plain,
                a.special,
                *a.call,
                a,
                marker.label(partial(_label, a.slave, a.kind, a.type, " at t="), POINT_TIME),
                every[a.slave.name],
            )
            for a in plan
        ]
        gets = [x for x in self.actions if not x.is_set]
        if self.jacobi:
            sets = [x for x in self.actions if x.is_set]
            self._before, self._after = sets + (gets if sample == AFTER_TRANSFER else []), gets
        else:
            self._before, self._after = self.actions, []
        self._t, self._h = ctypes.c_double(), ctypes.c_double(scenario.step_ns / NS)
        marker.watch_time(self._t, self._h)
        hs = {m: ctypes.c_double(m * scenario.step_ns / NS) for m in set(every.values()) if m > 1}
        self._steps = [
            Step(
                *slave.stepper(self._t, hs.get(every[name], self._h)),
                slave,
                marker.label(partial(_label, slave, "step", "Float64", " in the step from t="), STEP_TIME),
                every[name],
                hs.get(every[name], self._h),
            )
            for name, slave in system.slaves.items()
        ]
        self.multirate = any(m > 1 for m in every.values())
        if self.loop is not None and any(every[name] > 1 for name in system.looped):
            name = next(name for name in system.looped if every[name] > 1)
            raise UserError(
                f"instances.{name}.step: instance '{name}' is in an algebraic loop "
                f"({', '.join(self.loop.labels)}), which is solved at the scenario's every step: "
                f"leave its step out"
            )
        at = f" at t={scenario.start_ns / NS!r} s"
        self._setup = {
            name: marker.label(partial(_label, slave, "", "", at), NO_TIME) for name, slave in system.slaves.items()
        }
        self.before = self.plain_before = self._exchanger(self._before)  # the master may hook ``before``
        if self.loop is not None:
            self.before = partial(self.loop.solve, self.plain_before)  # the kernel declines it (``why_not``)
        self.after = self._exchanger(self._after) if self._after else None
        self.step = self._stepper()
        self.stepped = None  # each step's status at the point, when the kernel's threads took them all

    def _exchanger(self, actions: list[Exchange]):
        bus, mark, last = self.bus, self.marker.view, int(LAST_SUCCESS)  # a plain int compares faster
        actions = [tuple(x) for x in actions]  # exact tuples: CPython unpacks a subclass through its iterator
        if any(x[-1] > 1 for x in actions):
            return self._exchanger_multirate(actions)

        def exchange(k: int, t: float) -> None:
            for is_set, plain, special, f, args, action, label, _ in actions:
                mark[0] = label
                if is_set:
                    for src, dst in plain:
                        bus[dst] = bus[src]
                    for tr in special:
                        bus[tr.target] = _transfer(bus, tr, k)
                if (status := f(*args)) > last:
                    raise failure(action.slave, "set" if is_set else "get", t, status)

        return exchange

    def _exchanger_multirate(self, actions: list[tuple]):
        """``_exchanger``'s exchange, an action skipped at the points that are not its slave's."""
        bus, mark, last = self.bus, self.marker.view, int(LAST_SUCCESS)

        def exchange(k: int, t: float) -> None:
            for is_set, plain, special, f, args, action, label, every in actions:
                if every > 1 and k % every:
                    continue
                mark[0] = label
                if is_set:
                    for src, dst in plain:
                        bus[dst] = bus[src]
                    for tr in special:
                        bus[tr.target] = _transfer(bus, tr, k)
                if (status := f(*args)) > last:
                    raise failure(action.slave, "set" if is_set else "get", t, status)

        return exchange

    def _stepper(self):
        t_cell, mark, last = self._t, self.marker.view, int(LAST_SUCCESS)
        steps = [tuple(s)[:5] for s in self._steps]  # exact tuples, as in ``_exchanger``
        flags = [s.slave.stop_flag for s in self._steps if s.slave.stop_flag is not None]
        me = weakref.proxy(self)  # the step is this object's attribute: no cycle for the collector to free

        def step(k: int, t: float) -> None:
            t_cell.value = t
            for f, args, slave, label, _ in steps:
                mark[0] = label
                if (status := f(*args)) > last:
                    me._failed(slave, status, t, k)

        def step_checked(k: int, t: float) -> None:
            """``step`` with the slaves of their own steps at their points only, and the FMI 3.0
            slaves' requests to stop after a good step."""
            t_cell.value = t
            for f, args, slave, label, every in steps:
                if every > 1 and k % every:
                    continue
                mark[0] = label
                if (status := f(*args)) > last:
                    me._failed(slave, status, t, k)
            for flag in flags:
                if flag.value:
                    me._failed(None, FmiStatus.OK, t, k)

        return step_checked if self.multirate or flags else step

    def _failed(self, failed: Slave | None, status: int, t: float, k: int) -> None:
        """A step from point k returned ``status`` (None: every step succeeded but a stop flag is
        set): an error, or, when every slave that failed returned DISCARD or set its flag and asks
        to stop (``stop_requested``), Terminated once the others have finished the step
        (``stepped``: they have, on the kernel's threads, with these statuses)."""
        stopped: dict[str, float] = {}
        after, stepped = False, self.stepped
        for i, step in enumerate(self._steps if stepped is not None else ()):
            if stepped[i] > LAST_SUCCESS and step.slave is not failed:
                step.slave.note_status(stepped[i])  # stepped beside it and failed too: cleaned up as such
        for i, (f, args, slave, label, every, _) in enumerate(self._steps):
            if every > 1 and k % every:
                continue
            if slave is failed:
                after, code = True, status
            elif after and stepped is not None:
                code = stepped[i]  # stepped already, beside the failed one (the kernel's threads)
            elif after:
                self.marker.view[0] = label
                code = f(*args)  # the slaves after the failed one finish the step
            else:
                code = FmiStatus.OK
            flagged = slave.stop_flag is not None and slave.stop_flag.value
            if code <= LAST_SUCCESS and not flagged:
                continue
            at = slave.stop_requested() if code in (FmiStatus.OK, FmiStatus.WARNING, FmiStatus.DISCARD) else None
            if at is None:
                raise failure(slave, "doStep", t, code)
            stopped[slave.name] = at
        raise Terminated(stopped, t, self._h.value)

    def final_sample(self, k: int, t: float, stopped: set[str]) -> None:
        """The exchange of communication point k after a Terminated step, without setting
        inputs of the slaves in ``stopped``."""
        if self._after:
            self._exchanger(self._after)(k, t)
        self._exchanger([x for x in self._before if not (x.is_set and x.action.slave.name in stopped)])(k, t)

    def _initial(self, t0: float) -> list[Exchange]:
        """The initial exchange: the plan, and a slave that is read only once initialised
        (``Slave.initialized_to_read``: FMI 1.0) leaves initialisation just before its first get."""
        out, early = [], {s for s in self.system.slaves.values() if s.initialized_to_read}
        for x in self.actions:
            slave = x.action.slave
            if not x.is_set and slave in early:
                early.discard(slave)
                out.append(
                    Exchange(False, [], [], partial(self._exit, slave, t0), (), x.action, self._setup[slave.name])
                )
            out.append(x)
        return out

    @staticmethod
    def _exit(slave: Slave, t0: float) -> int:
        try:
            slave.exit_initialization()
        except Exception:
            raise failure(slave, "exitInitializationMode", t0) from None
        return FmiStatus.OK

    def initialize(self) -> None:
        """Set up every slave with its parameters, exchange the initial values, leave initialisation."""
        s = self.scenario
        t0 = s.start_ns / NS
        mark = self.marker.view
        self._t.value = (s.start_ns - s.step_ns) / NS  # an exchange at point k is timed t + h: here t0
        for slave in self.system.slaves.values():
            mark[0] = self._setup[slave.name]
            try:
                slave.start(t0, self.system.start_values(slave.name))
            except Exception as exc:
                raise SlaveError(
                    f"instance '{slave.name}' ({slave.model}): initialisation failed: "
                    f"{slave.last_message() if slave.messages else exc}"
                ) from None
        if self.loop is None:
            self._exchanger(self._initial(t0))(0, t0)
        else:
            self.loop.solve(self._exchanger(self._initial(t0)), 0, t0)
        for slave in self.system.slaves.values():
            mark[0] = self._setup[slave.name]
            try:
                slave.exit_initialization()
            except Exception:
                raise failure(slave, "exitInitializationMode", t0) from None
        if self.jacobi:
            self._exchanger(self._after)(0, t0)
