"""SSP systems read back as scenarios.

``load`` reads an SSP 1.0/2.0 system of FMU components, ours or another tool's, in any of its
three forms (``ssp_package``): connections with their linear transformations and their ends' units
checked (``cosim.run.units``), parameter bindings (``ssp_values``), the start and stop time and the
step. SSP names are free text: ``instance_names``
maps them to identifiers (the SSP's name stays on the instance as ``ssp_name``); nested systems
are flattened into instances named after their path, their connections composed.
``read`` is what the SSD says, for the engines that run SSPs themselves.
"""

from __future__ import annotations

import json
import posixpath
import re
from dataclasses import dataclass, field
from pathlib import Path

from lxml import etree

from orchestrator.cosim.fmi.model_description import Unvalidated, describe
from orchestrator.cosim.run import units as unit_check
from orchestrator.cosim.run.scenario import Scenario, from_dict
from orchestrator.errors import UserError
from orchestrator.interop.ssp_format import (
    FMU_TYPE,
    FRICTWIN,
    FRICTWIN_TYPE,
    OMS,
    OSP,
    OSP_TYPE,
    PARAMETER_SET_TYPE,
    SSC,
    SSD,
    SSD_TYPE,
    SSP_TYPE,
    SSV,
    q,
)
from orchestrator.interop.ssp_package import Package, open_package
from orchestrator.interop.ssp_values import Unit, Value, convert, parse_value, units

IMPLEMENTATIONS = {"any": None, "CoSimulation": "co-simulation", "ModelExchange": "model-exchange"}
MAX_DEPTH = 16  # nested systems and SSD files


@dataclass
class SspSystem:
    """What an SSD says, in the terms of a scenario (its components flattened into instances)."""

    name: str
    version: str
    package: Package | None = None
    components: dict[str, str] = field(default_factory=dict)  # instance -> FMU file in the package
    names: dict[str, str] = field(default_factory=dict)  # instance -> SSP component name (nested: a.b)
    interfaces: dict[str, str | None] = field(default_factory=dict)  # instance -> interface (None: any)
    outputs: dict[str, list[str]] = field(default_factory=dict)  # instance -> its output connectors
    connector_units: dict[str, dict[str, str]] = field(default_factory=dict)  # instance -> connector -> unit
    steps: dict[str, float] = field(default_factory=dict)  # instance -> its step size hint (OSP)
    parameters: dict[str, dict[str, Value]] = field(default_factory=dict)
    connections: list[dict] = field(default_factory=list)  # scenario.from_dict connection tables
    where: list[str] = field(default_factory=list)  # per connection, for messages
    start_time: float = 0.0
    stop_time: float | None = None
    step: float | None = None
    coupling: str | None = None
    seed: int | None = None
    tolerance: float | None = None  # OMSimulator's relativeTolerance (its engine passes it to the FMUs)
    description: str = ""
    parameter_sets: set[str] = field(default_factory=set)  # names of the ssv:ParameterSets
    units: dict[str, Unit] = field(default_factory=dict)  # the SSD's and SSV files' unit definitions


def _float(value: str | None, where: str) -> float | None:
    if value is None:
        return None
    try:
        return float(value)
    except ValueError:
        raise UserError(f"{where}: {value!r} is not a number") from None


def instance_names(names: list[str]) -> dict[str, str]:
    """SSP component name -> instance name (see the module's docstring), deterministic."""
    out, taken = {}, {n for n in names if re.fullmatch(r"[A-Za-z_]\w*", n)}
    for n in names:
        if n in taken and n not in out.values():
            out[n] = n
            continue
        base = re.sub(r"\W+", "_", n.strip()) or "component"
        if not re.match(r"[A-Za-z_]", base):
            base = "_" + base
        name, k = base, 2
        while name in taken:
            name, k = f"{base}_{k}", k + 1
        taken.add(name)
        out[n] = name
    return out


# -- reading the SSD files -----------------------------------------------------------------


@dataclass
class _Component:
    path: tuple[str, ...]  # element names from the top system
    source: str  # FMU file in the package
    interface: str | None
    outputs: list[str]
    parameters: dict[str, Value]
    where: str
    units: dict[str, str] = field(default_factory=dict)  # connector -> the unit its type element names
    step: float | None = None  # OSP's step size hint: the component's own communication step


@dataclass
class _Edge:
    start: tuple[tuple[str, ...], str]  # (element path, connector): a system's own connector has its path
    end: tuple[tuple[str, ...], str]
    factor: float
    offset: float
    where: str
    ignore_units: bool = False  # our annotation: units = "ignore"


class _Reader:
    """One pass over an SSD (and the SSD files it nests): components, systems, connections, values."""

    def __init__(self, package: Package, system: SspSystem):
        self.package, self.s = package, system
        self.components: dict[tuple, _Component] = {}
        self.children: dict[tuple, dict[str, str]] = {}  # system path -> child name -> "component" | "system"
        self.connectors: dict[tuple, set[str]] = {}  # system path -> its own connectors
        self.edges: dict[tuple, _Edge] = {}  # by end
        self.order: list[_Edge] = []
        self.values: dict[tuple, Value] = {}  # (system path, connector) -> a bound value
        self.files: list[str] = []  # the SSD files being read (a cycle is refused)

    def document(self, name: str, where: str):
        """The root element of an SSD file of the package, checked."""
        if name in self.files:
            raise UserError(f"{where}: {name} includes itself")
        data = self.package.read(name, where)
        try:
            root = etree.fromstring(data)
        except etree.XMLSyntaxError as exc:
            raise UserError(f"{name} is not XML ({exc})") from None
        if root.tag != q(SSD, "SystemStructureDescription"):
            raise UserError(f"{name}: the root is {root.tag}, not an SSP 1/2 ssd:SystemStructureDescription")
        version = root.get("version", "")
        if not re.fullmatch(r"[12]\.\d+(-.*)?", version):
            raise UserError(f"{name}: SSP version {version!r} is not supported (1.0 and 2.0 are)")
        if root.find(q(SSD, "System")) is None:
            raise UserError(f"{name}: no ssd:System")
        self.s.units.update(units(root.find(q(SSD, "Units"))))
        return root

    def system(self, el, path: tuple, base: str, where: str, outer=None) -> None:
        """An ssd:System at ``path``: its elements (recursively), then its bindings (and those of
        the ``outer`` component that named its SSD file), then its connections."""
        if len(path) > MAX_DEPTH:
            raise UserError(f"{where}: systems nested more than {MAX_DEPTH} deep")
        self.children[path] = {}
        self.connectors[path] = {c.get("name", "") for c in el.iterfind(f"{{{SSD}}}Connectors/{{{SSD}}}Connector")}
        for child in el.iterfind(f"{{{SSD}}}Elements/*"):
            if isinstance(child.tag, str):
                self.element(child, path, base, where)
        for binding_owner in (el, outer):
            if binding_owner is not None:
                for key, value in self.bindings(binding_owner, base, f"{where} ParameterBindings").items():
                    self.assign(path, key, value)
        for i, c in enumerate(el.iterfind(f"{{{SSD}}}Connections/{{{SSD}}}Connection")):
            self.connection(i, c, path, where)

    def element(self, el, path: tuple, base: str, where: str) -> None:
        local, name = etree.QName(el).localname, el.get("name", "")
        here = f"{where}: {local} {name!r}"
        if not name:
            raise UserError(f"{here}: an element without a name")
        if name in self.children[path]:
            raise UserError(f"{here}: two elements of the system have this name")
        if local == "System":
            self.children[path][name] = "system"
            self.system(el, path + (name,), base, f"{where}: System {name!r}")
            return
        if local != "Component":
            raise UserError(f"{here}: {local} elements are not supported (FMU components and systems are)")
        kind = el.get("type", FMU_TYPE)
        if kind == SSD_TYPE:  # a system in an SSD file of its own
            source = self.package.resolve(el.get("source") or "", base, here)
            root = self.document(source, here)
            self.files.append(source)
            self.children[path][name] = "system"
            self.system(
                root.find(q(SSD, "System")),
                path + (name,),
                posixpath.dirname(source),
                f"{source} (Component {name!r})",
                outer=el,
            )
            self.files.pop()
            return
        if kind != FMU_TYPE:
            what = "nested SSP archives" if kind == SSP_TYPE else f"component type {kind!r}"
            raise UserError(f"{here}: {what} are not supported (FMUs, {FMU_TYPE}, and SSD files, {SSD_TYPE}, are)")
        implementation = el.get("implementation", "any")
        if implementation not in IMPLEMENTATIONS:
            raise UserError(f"{here}: implementation {implementation!r} is not one of {', '.join(IMPLEMENTATIONS)}")
        source = self.package.resolve(el.get("source") or "", base, here)
        if not self.package.has(source):
            raise UserError(f"{here}: its FMU {source!r} is not in the {self.package.kind}")
        self.children[path][name] = "component"
        connectors = list(el.iterfind(f"{{{SSD}}}Connectors/{{{SSD}}}Connector"))
        outputs = [c.get("name") for c in connectors if c.get("kind") == "output"]
        typed = [(c.get("name", ""), next((t for t in c if isinstance(t.tag, str)), None)) for c in connectors]
        declared = {n: t.get("unit") for n, t in typed if t is not None and t.get("unit")}
        hint = el.find(f"{{{SSD}}}Annotations/{{{SSC}}}Annotation[@type='{OSP_TYPE}']/{{{OSP}}}StepSizeHint")
        self.components[path + (name,)] = _Component(
            path + (name,),
            source,
            IMPLEMENTATIONS[implementation],
            outputs,
            self.bindings(el, base, here),
            here,
            declared,
            None if hint is None else _float(hint.get("value"), f"{here}: osp:StepSizeHint value"),
        )

    def assign(self, path: tuple, key: str, value: Value) -> None:
        """A system's binding of ``key``: a variable of a component inside it ("comp.var", the
        longest element name that fits), or a connector of the system itself."""
        children = self.children[path]
        for child in sorted(children, key=len, reverse=True):
            if key.startswith(child + "."):
                rest = key[len(child) + 1 :]
                if children[child] == "system":
                    return self.assign(path + (child,), rest, value)
                self.components[path + (child,)].parameters[rest] = value
                return None
        if key in self.connectors[path]:
            self.values[(path, key)] = value
            return None
        raise UserError(
            f"{value.where}: {key!r} names no variable of an element of the system nor one of its "
            f"connectors (elements: {', '.join(children) or 'none'})"
        )

    def bindings(self, element, base: str, where: str) -> dict[str, Value]:
        """The parameter values an element's bindings give, their prefix removed (later ones override)."""
        out: dict[str, Value] = {}
        for i, b in enumerate(element.iterfind(f"{{{SSD}}}ParameterBindings/{{{SSD}}}ParameterBinding")):
            here = f"{where} ParameterBinding {i + 1}"
            if b.find(f"{{{SSD}}}ParameterMapping") is not None:
                raise UserError(f"{here}: parameter mappings are not supported")
            kind = b.get("type", PARAMETER_SET_TYPE)
            if kind != PARAMETER_SET_TYPE:
                raise UserError(f"{here}: parameter source type {kind!r} is not supported")
            if b.get("sourceBase", "SSD") != "SSD":
                raise UserError(f"{here}: sourceBase {b.get('sourceBase')!r} is not supported (SSD is)")
            if b.get("source"):
                name = self.package.resolve(b.get("source"), base, here)
                try:
                    element_set = etree.fromstring(self.package.read(name, here))
                except etree.XMLSyntaxError as exc:
                    raise UserError(f"{name}: not XML ({exc})") from None
                values = self.parameter_set(element_set, name)
            else:
                inline = b.find(f"{{{SSD}}}ParameterValues/{{{SSV}}}ParameterSet")
                if inline is None:
                    raise UserError(f"{here}: neither a source nor inline parameter values")
                values = self.parameter_set(inline, here)
            prefix = b.get("prefix", "")
            out.update({k.removeprefix(prefix): v for k, v in values.items() if k.startswith(prefix)})
        return out

    def parameter_set(self, element, where: str) -> dict[str, Value]:
        """name -> Value of an ssv:ParameterSet element (its own unit definitions kept)."""
        if element.tag != q(SSV, "ParameterSet"):
            raise UserError(f"{where}: expected an ssv:ParameterSet, found {etree.QName(element).localname}")
        self.s.parameter_sets.add(element.get("name", ""))
        self.s.units.update(units(element.find(q(SSV, "Units"))))
        out = {}
        for p in element.iterfind(f"{{{SSV}}}Parameters/{{{SSV}}}Parameter"):
            name = p.get("name", "")
            value = next((c for c in p if isinstance(c.tag, str) and etree.QName(c).namespace == SSV), None)
            out[name] = parse_value(value, f"{where}: parameter {name}")
        return out

    def connection(self, i: int, c, path: tuple, where: str) -> None:
        a, u, b, v = (c.get(k) or "" for k in ("startElement", "startConnector", "endElement", "endConnector"))
        here = f"{where}: Connection {i + 1} ({a + '.' if a else ''}{u} -> {b + '.' if b else ''}{v})"
        for element in (a, b):
            if element and element not in self.children[path]:
                raise UserError(
                    f"{here}: {element!r} is no element of the system "
                    f"(elements: {', '.join(self.children[path]) or 'none'})"
                )
        factor, offset = 1.0, 0.0
        ours = c.find(f"{{{SSD}}}Annotations/{{{SSC}}}Annotation[@type='{FRICTWIN_TYPE}']/{{{FRICTWIN}}}Connection")
        for child in c:
            if not isinstance(child.tag, str) or etree.QName(child).localname in ("Annotations", "ConnectionGeometry"):
                continue
            if child.tag != q(SSC, "LinearTransformation"):
                raise UserError(f"{here}: {etree.QName(child).localname} is not supported (LinearTransformation is)")
            factor = _float(child.get("factor", "1"), here)
            offset = _float(child.get("offset", "0"), here)
        edge = _Edge((path + (a,) if a else path, u), (path + (b,) if b else path, v), factor, offset, here)
        edge.ignore_units = ours is not None and ours.get("units") == "ignore"
        if edge.end in self.edges:
            raise UserError(f"{here}: {b + '.' if b else ''}{v} is already fed by {self.edges[edge.end].where}")
        self.edges[edge.end] = edge
        self.order.append(edge)

    def flatten(self, names: dict[tuple, str]) -> None:
        """Every connection that ends at a component, traced back through systems' connectors to a
        component's output (one connection) or a system connector's bound value (a parameter)."""
        for edge in self.order:
            if edge.end[0] not in self.components:
                continue  # it feeds a system's connector: followed from what that feeds
            start, factor, offset, seen = edge.start, edge.factor, edge.offset, set()
            ignore = edge.ignore_units
            while start[0] not in self.components and start in self.edges and start not in seen:
                seen.add(start)
                inner = self.edges[start]
                factor, offset = factor * inner.factor, factor * inner.offset + offset
                ignore = ignore or inner.ignore_units
                start = inner.start
            if start in seen:
                raise UserError(f"{edge.where}: the connections through systems' connectors form a loop")
            if start[0] in self.components:
                table = {"from": f"{names[start[0]]}.{start[1]}", "to": f"{names[edge.end[0]]}.{edge.end[1]}"}
                if (factor, offset) != (1.0, 0.0):
                    table.update(factor=factor, offset=offset)
                if ignore:
                    table["units"] = "ignore"
                self.s.connections.append(table)
                self.s.where.append(edge.where)
            elif start in self.values:
                bound = self.values[start]
                value = bound.value
                if (factor, offset) != (1.0, 0.0) and isinstance(value, int | float) and not isinstance(value, bool):
                    value = factor * value + offset
                self.components[edge.end[0]].parameters[edge.end[1]] = Value(value, bound.unit, bound.where)


def read(path: Path) -> SspSystem:
    """Parse an SSP's system structure (and its .ssv and nested .ssd files); UserError names the
    archive, folder or file and what is wrong."""
    package = open_package(Path(path))
    try:
        return _read(package)
    except UserError as exc:
        raise UserError(f"{package.label}: {exc}") from None


def _read(package: Package) -> SspSystem:
    s = SspSystem(name="ssp", version="", package=package)
    reader = _Reader(package, s)
    root = reader.document(package.ssd, package.ssd)
    reader.files.append(package.ssd)
    sys_el = root.find(q(SSD, "System"))
    s.name, s.version = root.get("name") or sys_el.get("name") or "ssp", root.get("version")
    s.description = sys_el.get("description", "")
    reader.system(sys_el, (), posixpath.dirname(package.ssd), package.ssd)
    names = instance_names([".".join(p) for p in reader.components])
    by_path = {p: names[".".join(p)] for p in reader.components}
    reader.flatten(by_path)
    for p, comp in reader.components.items():
        inst = by_path[p]
        s.components[inst], s.names[inst], s.interfaces[inst] = comp.source, ".".join(p), comp.interface
        s.outputs[inst], s.parameters[inst], s.connector_units[inst] = comp.outputs, comp.parameters, comp.units
        if comp.step is not None:
            s.steps[inst] = comp.step
    if not s.components:
        raise UserError(f"{package.ssd}: the system has no FMU component")
    _experiment(root, s, package.ssd)
    return s


def _experiment(root, s: SspSystem, where: str) -> None:
    """Start, stop and step from the default experiment and its OSP annotation (else OMSimulator's
    fixed step), with the OSP's Jacobi coupling; step, coupling and seed from our annotation."""
    experiment = root.find(f"{{{SSD}}}DefaultExperiment")
    if experiment is not None:
        s.start_time = _float(experiment.get("startTime", "0"), f"{where}: DefaultExperiment startTime")
        s.stop_time = _float(experiment.get("stopTime"), f"{where}: DefaultExperiment stopTime")
    osp = root.find(f".//{{{OSP}}}FixedStepAlgorithm")
    if osp is not None:  # the Open Simulation Platform's fixed-step algorithm couples by Jacobi
        s.step = _float(osp.get("baseStepSize"), f"{where}: osp:FixedStepAlgorithm baseStepSize")
        s.coupling = "jacobi"
    ours = root.find(f".//{{{FRICTWIN}}}Scenario")
    if ours is not None:
        s.name = ours.get("name") or s.name  # the SSD's name is its identifier form
        s.step = s.step or _float(ours.get("step"), f"{where}: frictwin:Scenario step")
        s.coupling = ours.get("coupling", s.coupling)
        s.seed = int(ours.get("seed", "1"))
    oms = root.find(f"{{{SSD}}}System/{{{SSD}}}Annotations//{{{OMS}}}FixedStepMaster")
    if oms is not None:
        s.step = s.step or _float(oms.get("stepSize"), f"{where}: oms:FixedStepMaster stepSize")
        s.tolerance = _float(oms.get("relativeTolerance"), f"{where}: oms:FixedStepMaster relativeTolerance")


# -- as a scenario -------------------------------------------------------------------------


def _parameters(inst: str, values: dict[str, Value], md, fmu: Path, s: SspSystem) -> dict[str, object]:
    """An instance's bound values checked against its FMU's variables and converted to their units."""
    variables = {v.name for v in md.modelVariables}
    var_units, defined = unit_check.variable_units(md), unit_check.fmu_definitions(md)
    out = {}
    for name, value in values.items():
        if name not in variables:
            raise UserError(f"{value.where}: {fmu.name} (component {s.names[inst]!r}) has no variable {name!r}")
        out[name] = convert(value, var_units.get(name, ""), s.units, defined)
    return out


def _check_connectors(inst: str, md, fmu: Path, s: SspSystem) -> None:
    """A connector whose unit is not its FMU variable's (another dimension or scale) is refused: the
    run checks each connection's units by the FMUs' (``cosim.run.units``)."""
    var_units, fmu_defs = unit_check.variable_units(md), unit_check.fmu_definitions(md)
    for name, unit in s.connector_units[inst].items():
        theirs = var_units.get(name, "")
        if theirs and unit != theirs and unit_check.resolve(unit, s.units) != unit_check.resolve(theirs, fmu_defs):
            raise UserError(
                f"component {s.names[inst]!r}: connector {name!r} declares the unit {unit!r}, but "
                f"{fmu.name}'s variable {name!r} is in {theirs!r}"
            )


def load(path: Path) -> Scenario:
    """An SSP (archive, .ssd file or folder) as a scenario (an archive's FMUs copied out into the
    FMU cache, ``ssp_package``). The step: the OSP annotation's, else
    ours, else OMSimulator's, else the FMUs' common default experiment step, else 1 ms; the coupling
    our annotation's, else ``jacobi`` under the OSP annotation (libcosim's and Ecos' algorithm),
    else ``ordered``. An FMU whose modelDescription fails the FMI
    schema runs with ``validate = false`` (the log says why)."""
    path = Path(path)
    s = read(path)
    label = s.package.label
    fmus = {inst: s.package.file(member) for inst, member in s.components.items()}
    instances, steps = {}, set()
    try:
        for inst, fmu in fmus.items():
            md = describe(fmu, f"component {s.names[inst]!r}", validate=False)
            spec = {"fmu": str(fmu)}
            if isinstance(md, Unvalidated):
                md, spec["validate"] = md.md, False
            if s.names[inst] != inst:
                spec["ssp_name"] = s.names[inst]
            if s.interfaces[inst]:
                spec["interface"] = s.interfaces[inst]
            spec["parameters"] = _parameters(inst, s.parameters[inst], md, fmu, s)
            _check_connectors(inst, md, fmu, s)
            instances[inst] = spec
            de = md.defaultExperiment
            steps.add(float(de.stepSize) if de is not None and de.stepSize is not None else None)
    except UserError as exc:
        raise UserError(f"{label}: {exc}") from None
    common = steps.pop() if len(steps) == 1 else None
    base = s.step or common or 1e-3
    for inst, hint in s.steps.items():  # libcosim's decimation: the whole number of base steps, at least one
        every = max(1, round(hint * 1e9) // round(base * 1e9))
        if every > 1:
            instances[inst]["step"] = every * round(base * 1e9) / 1e9
    data = {
        "name": s.name,
        "description": s.description or f"imported from {Path(label).name}",
        "start_time": s.start_time,
        "step": base,
        "coupling": s.coupling or "ordered",
        "instances": instances,
        "connections": s.connections,
    }
    if s.stop_time is not None:
        data["stop_time"] = s.stop_time
    if s.seed is not None:
        data["seed"] = s.seed
    text = to_toml(
        data, f"{Path(label).name} (SSP {s.version}) as a frictwin scenario; FMU paths are where this run found them"
    )
    try:
        scenario = from_dict(data, path=path, text=text)
    except UserError as exc:
        raise UserError(f"{label}: {exc}") from None
    for c, where in zip(scenario.connections, s.where, strict=True):
        c.where = where
    return scenario


def to_toml(data: dict, comment: str = "") -> str:
    """A scenario table as TOML text (the form ``scenario.load`` reads)."""

    def text(v: str) -> str:
        return json.dumps(v, ensure_ascii=False)  # JSON's string escapes are TOML's

    def value(v) -> str:
        if isinstance(v, str):
            return text(v)
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, list):
            return "[" + ", ".join(value(x) for x in v) + "]"
        if isinstance(v, dict):
            return (
                "{ "
                + ", ".join(
                    f"{k if re.fullmatch(r'[A-Za-z0-9_-]+', k) else text(k)} = {value(x)}" for k, x in v.items()
                )
                + " }"
            )
        return repr(v)

    lines = [f"# {comment}"] if comment else []
    lines += [f"{k} = {value(v)}" for k, v in data.items() if k not in ("instances", "connections")]
    lines.append("connections = [")
    lines += [f"    {value(c)}," for c in data.get("connections", [])]
    lines.append("]")
    for name, inst in data.get("instances", {}).items():
        lines += ["", f"[instances.{name}]"] + [f"{k} = {value(v)}" for k, v in inst.items()]
    return "\n".join(lines) + "\n"
