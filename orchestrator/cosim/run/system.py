"""A scenario made concrete: slaves, checked values and connections, the signal bus, the plan.

Every exchanged or recorded value has its slots in one contiguous float64 ctypes array (the
bus): Float64 getters write outputs straight into it, setters read inputs straight from it,
and a communication point's sample is one copy of the whole bus. Values of the other types
take their slots too, encoded as ``cosim.values`` describes, and are read and written by typed
actions outside that fast path. The plan lists, in order, the get and set calls of one
communication point; its Float64 transfers are plain (source, target) slot pairs.
"""

from __future__ import annotations

import ctypes
import math
from collections import defaultdict
from dataclasses import dataclass, field
from functools import partial
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from orchestrator.cosim.fmi import bounds
from orchestrator.cosim.fmi.variables import (
    PARAMETERS,
    RECORDABLE,
    TIME_FIELD,
    TYPES,
    coerce,
    connectable,
    resolve_shapes,
)
from orchestrator.cosim.run import units
from orchestrator.cosim.run.scenario import Connection, Scenario
from orchestrator.cosim.run.tearing import cut, cyclic, tears
from orchestrator.cosim.slaves import PythonSlave, Slave
from orchestrator.cosim.slaves.isolated import IsolatedSlave
from orchestrator.cosim.slaves.loading import open_fmu, open_table
from orchestrator.cosim.slaves.values import ObjectTable, reader, writer
from orchestrator.errors import UserError
from orchestrator.paths import model_fmu

if TYPE_CHECKING:
    from orchestrator.cosim.run.reuse import Session

GET, SET = "get", "set"
FLOAT64 = "Float64"
_RANK = {t: i for i, t in enumerate(TYPES)}  # Float64 first: a Float64-only plan keeps its order


class Node(NamedTuple):
    """A get or set of one variable in the plan's dependency graph."""

    kind: str  # GET or SET
    instance: str
    name: str


@dataclass
class Transfer:
    """bus[target] = quantize(bus[source] * factor + offset + noise[k])."""

    source: int
    target: int
    connection: Connection
    noise: np.ndarray | None = None


@dataclass
class Action:
    kind: str  # GET or SET
    slave: Slave
    names: list[str]
    slots: list[int]
    call: tuple = ()  # (f, args)
    plain: list[tuple[int, int]] = field(default_factory=list)  # SET: (source, target) copies
    special: list[Transfer] = field(default_factory=list)  # SET: scaled / noisy / quantized
    type: str = FLOAT64  # the values' type: Float64 on the fast path, else a typed call


@dataclass
class Layout:
    """A session's recorded values and plans for a set of slaves, connections and values asked to be
    recorded (``System._planned``), and the plans bound by the last run that gave its slaves back,
    by coupling (Jacobi: True)."""

    levels: dict
    ordered: list[Action]
    jacobi: list[Action]
    recorded: list[tuple[str, str]]
    notes: list[str]  # what ``_recorded`` said
    bound: dict[bool, tuple[list[Action], ctypes.Array, dict]] = field(default_factory=dict)
    tears: list[Node] = field(default_factory=list)
    looped: list[str] = field(default_factory=list)


@dataclass
class Signal:
    instance: str
    name: str
    unit: str
    description: str
    type: str = FLOAT64
    shape: tuple[int, ...] = ()


class System:
    """Slaves, values, connections and plans of one scenario."""

    def __init__(self, scenario: Scenario, session: Session | None = None) -> None:
        self.scenario = scenario
        self.session = session  # a cosim.reuse.Session: its kept slaves, reset, serve this run
        self.slaves: dict[str, Slave] = {}
        self.values: dict[str, dict[str, object]] = {}  # instance -> the scenario's values, checked
        self.objects = ObjectTable()  # strings and binary values of the run
        self.notes: list[str] = []  # what was left out, in words
        self._layout_kept: Layout | None = None  # the session's layout of these plans (``_planned``)
        self._keep_bound: tuple | None = None  # what ``close`` gives back to it (``bound``)
        self._into: dict | None = None  # input -> (index, connection) of the scenario's connections
        self._plans: dict[bool, list[Action]] = {}  # the plans by coupling (Jacobi: True), see ``_plan``
        self._loop = ""  # a feedthrough cycle, which Jacobi coupling runs and ordered cannot
        self.tears: list[Node] = []  # ordered coupling: the inputs of a loop it iterates (``loops``)
        self.looped: list[str] = []  # and the instances in its loops, saved and restored there
        try:
            for name, inst in scenario.instances.items():
                opened = partial(self._open, name, inst)
                slave = self.slaves[name] = opened() if session is None else session.slave(inst, scenario, opened)
                self.values[name] = self._parameters(name, slave)
            self.notes += [n for slave in self.slaves.values() for n in getattr(slave, "notes", ())]
            self._planned()
        except Exception:
            self.close()
            raise

    # -- construction ------------------------------------------------------------------

    def _open(self, name: str, inst) -> Slave:
        """A new slave for an instance, instantiated (kept in ``slaves`` for ``close`` if that fails)."""
        slave = self.slaves[name] = self._slave(inst)
        try:
            slave.instantiate()
        except Exception as exc:
            raise UserError(
                f"instances.{name}: {slave.path} could not be instantiated: "
                f"{slave.last_message() if slave.messages else exc}"
            ) from None
        return slave

    def _slave(self, inst) -> Slave:
        where = f"instances.{inst.name}"
        if inst.table is not None:
            s = self.scenario
            return open_table(inst, s.start_ns, s.step_ns, s.n_steps)
        if inst.implementation == "python":
            return PythonSlave(inst.name, inst.model, f"{where}.model", inst.tolerance)
        options = {k: v for k, v in (("interface", inst.interface), ("tolerance", inst.tolerance)) if v is not None}
        options["validate"] = inst.validate
        opened = open_fmu if inst.process == "in-process" else IsolatedSlave
        if inst.fmu is not None:
            return opened(inst.name, inst.fmu, f"{where}.fmu", None, **options)
        path = model_fmu(inst.model, inst.fmi_version)
        if not path.exists():
            from components import all_components

            if inst.model not in all_components():
                raise UserError(f"{where}.model: unknown model {inst.model!r} (known: {', '.join(all_components())})")
        return opened(inst.name, path, f"{where}.model", inst.fmi_version, **options)

    def _parameters(self, name: str, slave: Slave) -> dict[str, object]:
        """The scenario's values for an instance, checked against the variables' types; the
        structural parameters set (configuration mode) and the array shapes resolved first. In a
        session, each value as an earlier run of the same slave checked it, when the model has no
        structural parameters (those are set on the slave, and shape its arrays, every run; without
        them each value is checked on its own), so a sweep's new seed is the one value checked."""
        given = self.scenario.instances[name].parameters
        memo = getattr(self.session, "checked", None)
        if memo is None or slave.structural:
            return self._checked(name, slave, given)
        values = {}
        for k, v in given.items():
            key = (slave, k, repr(v))  # a slave hashes by its identity; repr tells 1 from 1.0 and True
            if key not in memo:
                if len(memo) >= 1024:
                    memo.clear()
                memo[key] = self._checked(name, slave, {k: v})[k]
            values[k] = memo[key]
        return values

    def _checked(self, name: str, slave: Slave, given: dict[str, object]) -> dict[str, object]:
        where = f"instances.{name}.parameters"
        for key in given:
            var = slave.variables.get(key)
            if var is None or var.causality not in PARAMETERS:
                names = [
                    v.name for v in slave.variables.values() if v.causality in ("parameter", "structuralParameter")
                ]
                raise UserError(
                    f"{where}.{key}: {slave.model} has no parameter {key!r} (parameters: {', '.join(names)})"
                )
        structural = {
            k: coerce(slave.variables[k], v, f"{where}.{k}")
            for k, v in given.items()
            if slave.variables[k].causality == "structuralParameter"
        }
        for key, value in structural.items():
            bounds.check(slave, key, value, f"{where}.{key}")
        if structural:
            try:
                slave.configure(structural)
            except Exception as exc:
                raise UserError(
                    f"{where}: {slave.model} refused the structural parameters "
                    f"{', '.join(structural)}: {slave.last_message() if slave.messages else exc}"
                ) from None
        resolve_shapes(slave.variables, structural, f"instances.{name}")
        values = {k: coerce(slave.variables[k], v, f"{where}.{k}") for k, v in given.items() if k not in structural}
        for key, value in values.items():
            bounds.check(slave, key, value, f"{where}.{key}")
        return {**structural, **values}

    def start_values(self, name: str) -> dict[str, object]:
        """What ``start`` sets on an instance: its checked values but the structural parameters."""
        structural = self.slaves[name].structural
        return {k: v for k, v in self.values[name].items() if k not in structural}

    def _variable(self, ref: tuple[str, str], where: str, causality: tuple[str, ...]):
        inst, name = ref
        if inst not in self.slaves:
            raise UserError(f"{where}: unknown instance {inst!r} (instances: {', '.join(self.slaves)})")
        slave = self.slaves[inst]
        var = slave.variables.get(name)
        if var is None or var.causality not in causality:
            kind = " or ".join(causality)
            names = [v.name for v in slave.variables.values() if v.causality in causality]
            raise UserError(
                f"{where}: {inst} ({slave.model}) has no {kind} {name!r} ({kind}s: {', '.join(names) or 'none'})"
            )
        return var

    def _check_connections(self) -> None:
        seen: dict[tuple[str, str], str] = {}
        tables: dict[str, tuple[dict, dict]] = {}
        for c in self.scenario.connections:
            src = self._variable(c.source, c.where, ("output",))
            dst = self._variable(c.target, c.where, ("input",))
            ends = f"{c.source[0]}.{src.name} ({src.label()}) -> {c.target[0]}.{dst.name} ({dst.label()})"
            if not connectable(src, dst):
                raise UserError(
                    f"{c.where}: {ends}: a {src.type} output cannot drive a {dst.type} input "
                    f"(connections join equal types or widen a number into a float)"
                )
            if src.shape != dst.shape:
                raise UserError(f"{c.where}: {ends}: the shapes differ")
            if src.size == 0:
                raise UserError(f"{c.where}: {ends}: the arrays have no elements")
            if not c.plain and (dst.fmi_type.kind != "float" or dst.dims):
                raise UserError(
                    f"{c.where}: {ends}: factor, offset, noise and quantum apply to scalar Float inputs only"
                )
            if c.target in seen:
                raise UserError(f"{c.where}: {c.target[0]}.{c.target[1]} is already connected by {seen[c.target]}")
            seen[c.target] = c.where
            if self.scenario.check_units and c.units != "ignore":
                self._check_units(c, tables)

    def _check_units(self, c: Connection, tables: dict[str, tuple[dict, dict]]) -> None:
        """The ends' units agree, or the connection's factor and offset convert between them;
        ``tables`` keeps each instance's (variable -> unit, unit definitions) for the next."""
        ends = []
        for inst, name in (c.source, c.target):
            if inst not in tables:
                slave = self.slaves[inst]
                md = getattr(slave, "md", None)  # a Python or table slave has none: its units are read by name
                tables[inst] = (
                    ({n: v.unit for n, v in slave.variables.items() if v.unit}, {})
                    if md is None
                    else (units.variable_units(md), units.fmu_definitions(md))
                )
            ends.append((tables[inst][0].get(name, ""), tables[inst][1]))
        units.check(c, *ends)

    @staticmethod
    def _unrecordable(var) -> str:
        """Why a channel cannot hold a variable ('' when it can)."""
        if var.name == TIME_FIELD:
            return f"its name is the messages' time field '{TIME_FIELD}'"
        if var.size == 0:
            return "the array has no elements"
        return ""

    def _recorded(self) -> list[tuple[str, str]]:
        record = self.scenario.record
        out = []
        if record is None:
            left = []
            for n, s in self.slaves.items():
                for v in s.outputs():
                    why = self._unrecordable(s.variables[v])
                    (left.append(f"{n}.{v} ({why})") if why else out.append((n, v)))
            if left:
                self.notes.append(f"not recorded: {', '.join(left)}")
            return out
        for inst, names in record.items():
            if inst not in self.slaves:
                raise UserError(f"record.{inst}: unknown instance {inst!r} (instances: {', '.join(self.slaves)})")
            for name in names:
                var = self._variable((inst, name), f"record.{inst}", RECORDABLE)
                why = self._unrecordable(var) or ("listed twice" if (inst, name) in out else "")
                if why:
                    raise UserError(f"record.{inst}: {name} ({var.label()}) cannot be recorded: {why}")
                out.append((inst, name))
        return out

    # -- plan --------------------------------------------------------------------------

    def _type(self, node: Node) -> str:
        return self.slaves[node.instance].variables[node.name].type

    def _key(self, node: Node) -> tuple:
        var = self.slaves[node.instance].variables[node.name]
        return _RANK[var.type], var.vr

    def _planned(self) -> None:
        """The connections checked, the values recorded and the plans (``_layout``). In a session,
        those of an earlier run with the same slaves, connections (their ends, and whether they
        only copy), values asked to be recorded and structural parameters, on which they alone
        depend; its plans as new unbound actions, made when a run needs them (``bound``)."""
        memo = getattr(self.session, "layouts", None)
        if memo is not None:
            structural = tuple(
                (n, repr(values[n]))
                for name, values in self.values.items()
                for n in sorted(self.slaves[name].structural)
                if n in values
            )
            record = self.scenario.record
            key = (
                tuple((n, id(slave)) for n, slave in self.slaves.items()),  # the memo holds them: ids stay theirs
                tuple((c.source, c.target, c.plain) for c in self.scenario.connections),
                None if record is None else tuple((i, tuple(names)) for i, names in record.items()),
                structural,
            )
            kept = memo.get(key)
            if kept is not None:
                self.levels, self.recorded, self._layout_kept = kept.levels, kept.recorded, kept
                self.tears, self.looped = kept.tears, kept.looped
                self.notes += kept.notes
                return
        self._check_connections()
        said = len(self.notes)
        self.recorded = self._recorded()
        self._layout()
        if memo is not None:
            if len(memo) >= 16:
                memo.clear()
            self._layout_kept = memo[key] = Layout(
                self.levels,
                self._plans.get(False),
                self._plans[True],
                self.recorded,
                self.notes[said:],
                tears=self.tears,
                looped=self.looped,
            )
            self._plans = {}  # the kept ones stay unbound: this run binds copies

    def _plan(self, jacobi: bool) -> list[Action]:
        """The plan of a coupling; of a session's layout, a copy of its unbound actions."""
        plan = self._plans.get(jacobi)
        if plan is None and not jacobi and (self._loop or self._layout_kept.ordered is None):
            raise UserError(
                self._loop or "connections: an algebraic loop (direct feedthrough cycle) that only jacobi coupling runs"
            )
        if plan is None:
            kept = self._layout_kept.jacobi if jacobi else self._layout_kept.ordered
            plan = self._plans[jacobi] = [Action(a.kind, a.slave, list(a.names), [], type=a.type) for a in kept]
        return plan

    ordered_plan = property(lambda self: self._plan(False), doc="The plan of ordered coupling.")
    jacobi_plan = property(lambda self: self._plan(True), doc="The plan of Jacobi coupling.")

    def _layout(self) -> None:
        connected_inputs = {c.target for c in self.scenario.connections}
        # values that must be fetched: connection sources and recorded non-input variables
        fetched = {c.source for c in self.scenario.connections}
        fetched |= {r for r in self.recorded if r not in connected_inputs}
        # dependency graph on variables
        deps: dict[Node, set[Node]] = {}
        for inst, name in fetched:
            slave = self.slaves[inst]
            var = slave.variables[name]
            inputs = (
                slave.depends(name) if var.causality == "output" else slave.inputs() if var.causality == "local" else []
            )
            deps[Node(GET, inst, name)] = {Node(SET, inst, i) for i in inputs if (inst, i) in connected_inputs}
        for c in self.scenario.connections:
            deps[Node(SET, *c.target)] = {Node(GET, *c.source)}
        try:
            self.levels = _levels(deps)
            self._plans[False] = self._ordered(deps)
        except UserError as loop:  # Jacobi gets every value of the last step before any set: no loop
            if self.scenario.coupling == "jacobi":
                self.levels, self._loop = {}, str(loop)
            else:  # ordered: the loop's tear inputs, set from a guess its iteration refines (``loops``)
                torn = self._torn(deps, str(loop))
                self.levels = _levels(torn)
                self._plans[False] = self._ordered(torn)
        # Jacobi: every get (values after the last step), then every set
        grouped: dict[tuple[str, str, str], list[str]] = defaultdict(list)
        order = {name: i for i, name in enumerate(self.slaves)}
        for node in sorted(deps, key=lambda n: (n.kind == SET, order[n.instance], *self._key(n))):
            grouped[(node.kind, node.instance, self._type(node))].append(node.name)
        self._plans[True] = [
            Action(kind, self.slaves[inst], names, [], type=t) for (kind, inst, t), names in grouped.items()
        ]

    def _torn(self, deps: dict[Node, set[Node]], loop: str) -> dict[Node, set[Node]]:
        """The graph with the tear inputs' dependencies cut (``tears``); UserError (``loop``, and the
        instance) when an instance of a loop cannot get and set its state."""
        self.tears = tears(deps, {n for n in deps if n.kind == SET})
        for n in self.tears:
            var = self.slaves[n.instance].variables[n.name]
            if var.type != FLOAT64 or var.dims:
                raise UserError(
                    f"{loop}; ordered coupling solves a loop of scalar Float64 inputs only, not {var.label()}"
                )
        self.looped = list(dict.fromkeys(n.instance for component in cyclic(deps) for n in sorted(component)))
        for inst in self.looped:
            why = self.slaves[inst].state_refusal(serialize=False)
            if why:
                raise UserError(
                    f"{loop}; ordered coupling solves a loop only on instances that can get and set their "
                    f"state: instance '{inst}' ({self.slaves[inst].model}) cannot ({why})"
                )
        return cut(deps, set(self.tears))

    def _ordered(self, deps: dict[Node, set[Node]]) -> list[Action]:
        """Gets as early as their inputs allow (one call per instance, level and type); each set
        as late as possible, merged per instance and type, just before the first get that needs it."""
        gets: list[Action] = []
        for node in sorted(
            (n for n in deps if n.kind == GET), key=lambda n: (self.levels[n], n.instance, *self._key(n))
        ):
            last = gets[-1] if gets else None
            if (
                last
                and last.slave.name == node.instance
                and last.type == self._type(node)
                and self.levels[Node(GET, node.instance, last.names[0])] == self.levels[node]
            ):
                last.names.append(node.name)
            else:
                gets.append(Action(GET, self.slaves[node.instance], [node.name], [], type=self._type(node)))
        before: dict[int, dict[tuple[str, str], list[str]]] = defaultdict(lambda: defaultdict(list))
        gets_of = defaultdict(list)  # instance -> its (index, get action): the plan is linear in size
        for i, g in enumerate(gets):
            gets_of[g.slave.name].append((i, g))
        for node in (n for n in deps if n.kind == SET):
            consumer = next(
                (
                    i
                    for i, g in gets_of[node.instance]
                    if any(node in deps[Node(GET, node.instance, o)] for o in g.names)
                ),
                len(gets),
            )
            before[consumer][(node.instance, self._type(node))].append(node.name)
        plan: list[Action] = []
        for i in range(len(gets) + 1):
            plan += [Action(SET, self.slaves[inst], names, [], type=t) for (inst, t), names in before[i].items()]
            if i < len(gets):
                plan.append(gets[i])
        return plan

    def bound(self, jacobi: bool, n_samples: int) -> tuple[list[Action], ctypes.Array, np.ndarray]:
        """The plan of the coupling (Jacobi or ordered) bound to a bus (``bind``). In a session, the
        plan and bus that the last run of the same layout bound, when its slaves' calls still serve
        after their reset (``Slave.rebinds_after_reset``) and every value is a Float64: the bus
        zeroed and the transfers made again for this scenario (factors, offsets, its noise)."""
        layout = self._layout_kept
        kept = layout.bound.pop(jacobi, None) if layout is not None else None
        if kept is not None:
            plan, bus, self.slot = kept
            ctypes.memset(bus, 0, ctypes.sizeof(bus))
            for action in plan:
                if action.kind == SET:
                    self._transfers(action, n_samples)
        else:
            plan = self.jacobi_plan if jacobi else self.ordered_plan
            bus, _ = self.bind(plan, n_samples)
        self._plans[jacobi] = plan
        if (
            layout is not None
            and all(slave.rebinds_after_reset for slave in self.slaves.values())
            and all(action.type == FLOAT64 for action in plan)
        ):
            self._keep_bound = (layout, jacobi, plan, bus)
        return plan, bus, np.frombuffer(bus, dtype=np.float64)

    def bind(self, plan: list[Action], n_samples: int) -> tuple[ctypes.Array, np.ndarray]:
        """Allocate the bus for a plan and bind every call to it; returns (bus, numpy view).
        ``slot`` maps (instance, variable) to its first slot, and (instance, "y[2]") to the
        slot of each element of an array."""
        slot: dict[tuple[str, str], int] = {}
        used = 0
        for action in plan:
            action.slots = []
            for name in action.names:
                var = action.slave.variables[name]
                for i, element in enumerate(_element_names(var)):
                    slot[(action.slave.name, element)] = used + i * var.fmi_type.width
                slot[(action.slave.name, name)] = used
                action.slots.append(used)
                used += var.slots
        self.slot = slot
        bus = (ctypes.c_double * max(1, used))()
        size = ctypes.sizeof(ctypes.c_double)
        for action in plan:
            if action.kind == SET:
                self._transfers(action, n_samples)
            if action.type != FLOAT64:
                bound = reader if action.kind == GET else writer
                action.call = bound(action.slave, action.type, action.names, action.slots, bus, self.objects)
                continue
            n = sum(action.slave.variables[name].size for name in action.names)
            view = (ctypes.c_double * n).from_buffer(bus, action.slots[0] * size)
            action.call = (action.slave.getter if action.kind == GET else action.slave.setter)(action.names, view)
        return bus, np.frombuffer(bus, dtype=np.float64)

    def _transfers(self, action: Action, n_samples: int) -> None:
        """A set's copies: element by element, every slot for equal types, the value slot when
        widening; scaled, noisy or quantized (scalar floats) as Transfers."""
        action.plain, action.special = [], []
        if self._into is None:
            self._into = {c.target: (i, c) for i, c in enumerate(self.scenario.connections)}
        for name in action.names:
            index, c = self._into[(action.slave.name, name)]
            src, dst = self.slaves[c.source[0]].variables[c.source[1]], action.slave.variables[name]
            t = Transfer(self.slot[c.source], self.slot[c.target], c)
            if c.noise_variance > 0:
                rng = np.random.default_rng([self.scenario.seed, index])
                t.noise = rng.standard_normal(n_samples) * math.sqrt(c.noise_variance)
            if not c.plain:
                action.special.append(t)
                continue
            ws, wd = src.fmi_type.width, dst.fmi_type.width
            copied = ws if src.type == dst.type else 1
            action.plain += [
                (t.source + i * ws + j, t.target + i * wd + j) for i in range(dst.size) for j in range(copied)
            ]

    def signals(self) -> dict[str, list[Signal]]:
        """Recorded signals per instance, in recording order."""
        out: dict[str, list[Signal]] = defaultdict(list)
        for inst, name in self.recorded:
            v = self.slaves[inst].variables[name]
            out[inst].append(Signal(inst, name, v.unit, v.description, v.type, v.shape if v.dims else ()))
        return dict(out)

    def close(self) -> None:
        """Free every slave (or give it back to the session for the next run, with the bound plan
        when every slave went back)."""
        given = 0
        for slave in self.slaves.values():
            try:
                if self.session is None or not self.session.give(slave):
                    slave.close()
                else:
                    given += 1
            except Exception:
                pass
        kept, self._keep_bound = self._keep_bound, None
        if kept is not None and given == len(self.slaves):
            layout, jacobi, plan, bus = kept
            layout.bound[jacobi] = (plan, bus, self.slot)


def _element_names(var) -> list[str]:
    """``y[1]``, ``y[2]`` ... (``A[1,2]`` for matrices) of an array, 1-based as in FMI; [] for a scalar."""
    if not var.dims:
        return []
    index = np.indices(var.shape).reshape(len(var.shape), -1).T + 1
    return [f"{var.name}[{','.join(map(str, ix))}]" for ix in index.tolist()]


def _levels(deps: dict[Node, set[Node]]) -> dict[Node, int]:
    """Longest-path level of every node; UserError names the variables of a feedthrough cycle."""
    level: dict[Node, int] = {}
    state: dict[Node, int] = {}  # 1 visiting, 2 done

    def visit(node: Node, path: list[Node]) -> int:
        if state.get(node) == 2:
            return level[node]
        if state.get(node) == 1:
            cycle = path[path.index(node) :] + [node]
            names = " -> ".join(f"{n.instance}.{n.name}" for n in cycle)
            raise UserError(f"connections: algebraic loop (direct feedthrough cycle): {names}")
        state[node] = 1
        level[node] = 1 + max((visit(d, path + [node]) for d in deps.get(node, ())), default=-1)
        state[node] = 2
        return level[node]

    for node in deps:
        visit(node, [])
    return level
