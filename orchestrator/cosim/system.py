"""A scenario made concrete: slaves, checked connections, the signal bus and the step plan.

Every exchanged or recorded value has one slot in a contiguous ctypes array (the bus):
getters write outputs straight into it, setters read inputs straight from it, and a
communication point's sample is one copy of the whole bus. The plan lists, in order, the
get and set calls of one communication point.
"""

from __future__ import annotations

import ctypes
import math
from collections import defaultdict
from dataclasses import dataclass, field

import numpy as np

from orchestrator.cosim.scenario import Connection, Scenario
from orchestrator.cosim.slaves import PythonSlave, Slave, open_fmu
from orchestrator.errors import UserError
from orchestrator.paths import model_fmu

GET, SET = "get", "set"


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


@dataclass
class Signal:
    instance: str
    name: str
    unit: str
    description: str


class System:
    """Slaves, connections and plans of one scenario."""

    def __init__(self, scenario: Scenario) -> None:
        self.scenario = scenario
        self.slaves: dict[str, Slave] = {}
        try:
            for name, inst in scenario.instances.items():
                self.slaves[name] = self._slave(inst)
                try:
                    self.slaves[name].instantiate()
                except Exception as exc:
                    raise UserError(f"instances.{name}: {self.slaves[name].path} could not be instantiated: "
                                    f"{self.slaves[name].last_message() if self.slaves[name].messages else exc}"
                                    ) from None
            self._check_parameters()
            self._check_connections()
            self.recorded = self._recorded()
            self._layout()
        except Exception:
            self.close()
            raise

    # -- construction ------------------------------------------------------------------

    def _slave(self, inst) -> Slave:
        where = f"instances.{inst.name}"
        if inst.implementation == "python":
            return PythonSlave(inst.name, inst.model, f"{where}.model")
        if inst.fmu is not None:
            return open_fmu(inst.name, inst.fmu, f"{where}.fmu")
        path = model_fmu(inst.model, inst.fmi_version)
        if not path.exists():
            from components import all_components

            if inst.model not in all_components():
                raise UserError(f"{where}.model: unknown model {inst.model!r} "
                                f"(known: {', '.join(all_components())})")
        return open_fmu(inst.name, path, f"{where}.model", inst.fmi_version)

    def _check_parameters(self) -> None:
        for name, inst in self.scenario.instances.items():
            slave = self.slaves[name]
            params = [v.name for v in slave.variables.values() if v.causality == "parameter"]
            for key, value in inst.parameters.items():
                where = f"instances.{name}.parameters.{key}"
                var = slave.variables.get(key)
                if var is None or var.causality not in ("parameter", "input"):
                    raise UserError(f"{where}: {slave.model} has no parameter {key!r} "
                                    f"(parameters: {', '.join(params)})")
                if var.type == "integer" and not float(value).is_integer():
                    raise UserError(f"{where}: {key} is an integer parameter, got {value!r}")

    def _variable(self, ref: tuple[str, str], where: str, causality: tuple[str, ...]):
        inst, name = ref
        if inst not in self.slaves:
            raise UserError(f"{where}: unknown instance {inst!r} (instances: {', '.join(self.slaves)})")
        slave = self.slaves[inst]
        var = slave.variables.get(name)
        if var is None or var.causality not in causality:
            kind = " or ".join(causality)
            names = [v.name for v in slave.variables.values() if v.causality in causality]
            raise UserError(f"{where}: {inst} ({slave.model}) has no {kind} {name!r} "
                            f"({kind}s: {', '.join(names) or 'none'})")
        return var

    def _check_connections(self) -> None:
        seen: dict[tuple[str, str], str] = {}
        for c in self.scenario.connections:
            src = self._variable(c.source, c.where, ("output",))
            dst = self._variable(c.target, c.where, ("input",))
            if src.type != dst.type:
                raise UserError(f"{c.where}: type mismatch in {c}: {src.type} output to {dst.type} input")
            if src.type != "real":
                raise UserError(f"{c.where}: {c}: only Real connections are supported")
            if c.target in seen:
                raise UserError(f"{c.where}: {c.target[0]}.{c.target[1]} is already connected by {seen[c.target]}")
            seen[c.target] = c.where

    def _recorded(self) -> list[tuple[str, str]]:
        record = self.scenario.record
        if record is None:
            return [(n, v) for n, s in self.slaves.items() for v in s.outputs()]
        out = []
        for inst, names in record.items():
            if inst not in self.slaves:
                raise UserError(f"record.{inst}: unknown instance {inst!r} (instances: {', '.join(self.slaves)})")
            for name in names:
                self._variable((inst, name), f"record.{inst}", ("output", "local", "input", "parameter"))
                out.append((inst, name))
        return out

    # -- plan --------------------------------------------------------------------------

    def _layout(self) -> None:
        connected_inputs = {c.target for c in self.scenario.connections}
        # values that must be fetched: connection sources and recorded non-input variables
        fetched = {c.source for c in self.scenario.connections}
        fetched |= {r for r in self.recorded if r not in connected_inputs}
        # dependency graph on variables
        deps: dict[tuple, set[tuple]] = {}
        for inst, name in fetched:
            slave = self.slaves[inst]
            var = slave.variables[name]
            inputs = (slave.depends(name) if var.causality == "output" else
                      slave.inputs() if var.causality == "local" else [])
            deps[(GET, inst, name)] = {(SET, inst, i) for i in inputs if (inst, i) in connected_inputs}
        for c in self.scenario.connections:
            deps[(SET, *c.target)] = {(GET, *c.source)}
        self.levels = _levels(deps)
        self.ordered_plan = self._ordered(deps)
        # Jacobi: every get (values after the last step), then every set
        grouped: dict[tuple[str, str], list[str]] = defaultdict(list)
        for kind, inst, name in sorted(deps, key=lambda n: (n[0] == SET, list(self.slaves).index(n[1]),
                                                             self.slaves[n[1]].variables[n[2]].vr)):
            grouped[(kind, inst)].append(name)
        self.jacobi_plan = [Action(kind, self.slaves[inst], names, []) for (kind, inst), names in grouped.items()]

    def _ordered(self, deps: dict[tuple, set[tuple]]) -> list[Action]:
        """Gets as early as their inputs allow (one call per instance and level); each set as late
        as possible, merged per instance, just before the first get that needs it."""
        gets: list[Action] = []
        for node in sorted((n for n in deps if n[0] == GET),
                           key=lambda n: (self.levels[n], n[1], self.slaves[n[1]].variables[n[2]].vr)):
            last = gets[-1] if gets else None
            if last and last.slave.name == node[1] and self.levels[(GET, node[1], last.names[0])] == \
                    self.levels[node]:
                last.names.append(node[2])
            else:
                gets.append(Action(GET, self.slaves[node[1]], [node[2]], []))
        before: dict[int, dict[str, list[str]]] = defaultdict(lambda: defaultdict(list))
        for node in (n for n in deps if n[0] == SET):
            consumer = next((i for i, g in enumerate(gets) if g.slave.name == node[1] and
                             any(node in deps[(GET, node[1], o)] for o in g.names)), len(gets))
            before[consumer][node[1]].append(node[2])
        plan: list[Action] = []
        for i in range(len(gets) + 1):
            plan += [Action(SET, self.slaves[inst], names, []) for inst, names in before[i].items()]
            if i < len(gets):
                plan.append(gets[i])
        return plan

    def bind(self, plan: list[Action], n_samples: int) -> tuple[ctypes.Array, np.ndarray]:
        """Allocate the bus for a plan and bind every call to it; returns (bus, numpy view)."""
        slot: dict[tuple[str, str], int] = {}
        for action in plan:
            action.slots = []
            for name in action.names:
                slot[(action.slave.name, name)] = len(slot)
                action.slots.append(slot[(action.slave.name, name)])
        self.slot = slot
        bus = (ctypes.c_double * max(1, len(slot)))()
        size = ctypes.sizeof(ctypes.c_double)
        for action in plan:
            view = (ctypes.c_double * len(action.names)).from_buffer(bus, action.slots[0] * size)
            if action.kind == GET:
                action.call = action.slave.getter(action.names, view)
            else:
                action.call = action.slave.setter(action.names, view)
                action.plain, action.special = [], []
                for name in action.names:
                    c = next(c for c in self.scenario.connections if c.target == (action.slave.name, name))
                    t = Transfer(slot[c.source], slot[c.target], c)
                    if c.noise_variance > 0:
                        index = self.scenario.connections.index(c)
                        rng = np.random.default_rng([self.scenario.seed, index])
                        t.noise = rng.standard_normal(n_samples) * math.sqrt(c.noise_variance)
                    if c.factor == 1.0 and c.offset == 0.0 and t.noise is None and c.quantum == 0.0:
                        action.plain.append((t.source, t.target))
                    else:
                        action.special.append(t)
        return bus, np.frombuffer(bus, dtype=np.float64)

    def signals(self) -> dict[str, list[Signal]]:
        """Recorded signals per instance, in recording order."""
        out: dict[str, list[Signal]] = defaultdict(list)
        for inst, name in self.recorded:
            v = self.slaves[inst].variables[name]
            out[inst].append(Signal(inst, name, v.unit, v.description))
        return dict(out)

    def close(self) -> None:
        for slave in self.slaves.values():
            try:
                slave.close()
            except Exception:
                pass


def _levels(deps: dict[tuple, set[tuple]]) -> dict[tuple, int]:
    """Longest-path level of every node; UserError names the variables of a feedthrough cycle."""
    level: dict[tuple, int] = {}
    state: dict[tuple, int] = {}  # 1 visiting, 2 done

    def visit(node: tuple, path: list[tuple]) -> int:
        if state.get(node) == 2:
            return level[node]
        if state.get(node) == 1:
            cycle = path[path.index(node):] + [node]
            names = " -> ".join(f"{n[1]}.{n[2]}" for n in cycle)
            raise UserError(f"connections: algebraic loop (direct feedthrough cycle): {names}")
        state[node] = 1
        level[node] = 1 + max((visit(d, path + [node]) for d in deps.get(node, ())), default=-1)
        state[node] = 2
        return level[node]

    for node in deps:
        visit(node, [])
    return level
