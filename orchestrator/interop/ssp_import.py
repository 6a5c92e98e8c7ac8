"""SSP archives read back as scenarios.

``load`` reads any SSP 1.0/2.0 archive of FMU components (ours or another tool's): connections
with their linear transformations, parameter bindings (per component or for the system, inline
or in .ssv files; the system's override the components'), the start and stop time and the step.
``read`` is what the SSD says, for the engines that run archives themselves.
"""

from __future__ import annotations

import atexit
import re
import shutil
import tempfile
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

from lxml import etree

from orchestrator.cosim.fmu import describe
from orchestrator.cosim.scenario import Scenario, from_dict
from orchestrator.errors import UserError
from orchestrator.interop.ssp_format import (
    FMU_TYPE,
    FRICTWIN,
    INTEGERS,
    OSP,
    PARAMETER_SET_TYPE,
    REALS,
    SSC,
    SSD,
    SSV,
    q,
)


@dataclass
class SspSystem:
    """What an SSD says, in the terms of a scenario."""

    name: str
    version: str
    components: dict[str, str] = field(default_factory=dict)  # instance -> FMU path in the archive
    outputs: dict[str, list[str]] = field(default_factory=dict)  # instance -> its output connectors
    parameters: dict[str, dict[str, float | int]] = field(default_factory=dict)
    connections: list[dict] = field(default_factory=list)  # scenario.from_dict connection tables
    where: list[str] = field(default_factory=list)  # per connection, for messages
    start_time: float = 0.0
    stop_time: float | None = None
    step: float | None = None
    coupling: str | None = None
    seed: int | None = None
    description: str = ""
    parameter_sets: set[str] = field(default_factory=set)  # names of the ssv:ParameterSets


def _float(value: str | None, where: str) -> float | None:
    if value is None:
        return None
    try:
        return float(value)
    except ValueError:
        raise UserError(f"{where}: {value!r} is not a number") from None


# -- parameter values ----------------------------------------------------------------------


def _ssv_value(value, name: str, where: str) -> float | int:
    """The number of an ssv:Parameter's value element (None: the parameter had none)."""
    kind = etree.QName(value).localname if value is not None else "nothing"
    if kind in REALS:
        return _float(value.get("value"), f"{where}: parameter {name}")
    if kind in INTEGERS:
        try:
            return int(value.get("value"))
        except (TypeError, ValueError):
            raise UserError(f"{where}: parameter {name}: {value.get('value')!r} is not an integer") from None
    raise UserError(f"{where}: parameter {name}: {kind} values are not supported (Real and Integer are)")


def _ssv_values(element, where: str, system: SspSystem) -> dict[str, float | int]:
    """name -> value of an ssv:ParameterSet element."""
    if element.tag != q(SSV, "ParameterSet"):
        raise UserError(f"{where}: expected an ssv:ParameterSet, found {etree.QName(element).localname}")
    system.parameter_sets.add(element.get("name", ""))
    out = {}
    for p in element.iterfind(f"{{{SSV}}}Parameters/{{{SSV}}}Parameter"):
        name = p.get("name", "")
        value = next((c for c in p if isinstance(c.tag, str) and etree.QName(c).namespace == SSV), None)
        out[name] = _ssv_value(value, name, where)
    return out


def _binding_values(b, archive: zipfile.ZipFile, here: str, system: SspSystem) -> dict[str, float | int]:
    """The values of one ssd:ParameterBinding: from its .ssv source in the archive, or inline."""
    if not b.get("source"):
        inline = b.find(f"{{{SSD}}}ParameterValues/{{{SSV}}}ParameterSet")
        if inline is None:
            raise UserError(f"{here}: neither a source nor inline parameter values")
        return _ssv_values(inline, here, system)
    name = b.get("source").removeprefix("./")
    try:
        data = archive.read(name)
    except KeyError:
        raise UserError(f"{here}: {name} is not in the archive") from None
    try:
        return _ssv_values(etree.fromstring(data), name, system)
    except etree.XMLSyntaxError as exc:
        raise UserError(f"{name}: not XML ({exc})") from None


def _bindings(element, archive: zipfile.ZipFile, where: str, system: SspSystem) -> dict[str, float | int]:
    """The parameter values an element's bindings give, their prefix removed."""
    out: dict[str, float | int] = {}
    for i, b in enumerate(element.iterfind(f"{{{SSD}}}ParameterBindings/{{{SSD}}}ParameterBinding")):
        here = f"{where} ParameterBinding {i + 1}"
        if b.find(f"{{{SSD}}}ParameterMapping") is not None:
            raise UserError(f"{here}: parameter mappings are not supported")
        kind = b.get("type", PARAMETER_SET_TYPE)
        if kind != PARAMETER_SET_TYPE:
            raise UserError(f"{here}: parameter source type {kind!r} is not supported")
        values = _binding_values(b, archive, here, system)
        prefix = b.get("prefix", "")
        out.update({k.removeprefix(prefix): v for k, v in values.items() if k.startswith(prefix)})
    return out


# -- the system structure ------------------------------------------------------------------


def read(path: Path) -> SspSystem:
    """Parse an SSP archive's SystemStructure.ssd (and its .ssv files); UserError names what is wrong."""
    path = Path(path)
    if not path.exists():
        raise UserError(f"{path}: no such SSP archive")
    if not zipfile.is_zipfile(path):
        raise UserError(f"{path}: not an SSP archive (not a zip file)")
    with zipfile.ZipFile(path) as archive:
        try:
            root = etree.fromstring(archive.read("SystemStructure.ssd"))
        except KeyError:
            raise UserError(f"{path}: not an SSP archive (no SystemStructure.ssd)") from None
        except etree.XMLSyntaxError as exc:
            raise UserError(f"{path}: SystemStructure.ssd is not XML ({exc})") from None
        try:
            return _read(root, archive)
        except UserError as exc:
            raise UserError(f"{path}: {exc}") from None


_WHERE = "SystemStructure.ssd"


def _read(root, archive: zipfile.ZipFile) -> SspSystem:
    if root.tag != q(SSD, "SystemStructureDescription"):
        raise UserError(f"{_WHERE}: the root is {root.tag}, not an SSP 1/2 ssd:SystemStructureDescription")
    version = root.get("version", "")
    if not re.fullmatch(r"[12]\.\d+(-.*)?", version):
        raise UserError(f"{_WHERE}: SSP version {version!r} is not supported (1.0 and 2.0 are)")
    sys_el = root.find(f"{{{SSD}}}System")
    if sys_el is None:
        raise UserError(f"{_WHERE}: no ssd:System")
    s = SspSystem(name=root.get("name") or sys_el.get("name") or "ssp", version=version,
                  description=sys_el.get("description", ""))
    for el in sys_el.iterfind(f"{{{SSD}}}Elements/*"):
        _component(el, archive, s)
    for key, value in _bindings(sys_el, archive, f"{_WHERE}: System", s).items():
        inst, dot, var = key.partition(".")
        if not dot or inst not in s.components:
            raise UserError(f"{_WHERE}: System parameter {key!r} names no component's variable "
                            f"(components: {', '.join(s.components)})")
        s.parameters[inst][var] = value  # the system's bindings override the components'
    for i, c in enumerate(sys_el.iterfind(f"{{{SSD}}}Connections/{{{SSD}}}Connection")):
        here, table = _connection(i, c)
        s.connections.append(table)
        s.where.append(here)
    _experiment(root, s)
    return s


def _component(el, archive: zipfile.ZipFile, s: SspSystem) -> None:
    """An ssd:Elements child, which must be an FMU component in the archive: its FMU, its output
    connectors, its parameter values."""
    local, name = etree.QName(el).localname, el.get("name", "")
    here = f"{_WHERE}: {local} {name!r}"
    if local != "Component":
        raise UserError(f"{here}: only FMU components are supported, not nested {local} elements")
    if el.get("type", FMU_TYPE) != FMU_TYPE:
        raise UserError(f"{here}: component type {el.get('type')!r} is not an FMU ({FMU_TYPE})")
    if el.get("implementation", "any") not in ("any", "CoSimulation"):
        raise UserError(f"{here}: implementation {el.get('implementation')!r}: only co-simulation is supported")
    if not re.fullmatch(r"[A-Za-z_]\w*", name):
        raise UserError(f"{here}: component names must be identifiers")
    source = (el.get("source") or "").removeprefix("./")
    if source not in archive.namelist():
        raise UserError(f"{here}: its FMU {source!r} is not in the archive")
    s.components[name] = source
    s.outputs[name] = [c.get("name") for c in el.iterfind(f"{{{SSD}}}Connectors/{{{SSD}}}Connector")
                       if c.get("kind") == "output"]
    s.parameters[name] = _bindings(el, archive, here, s)


def _connection(i: int, c) -> tuple[str, dict]:
    """(where, scenario connection table) of the i-th ssd:Connection."""
    a, u, b, v = (c.get(k) for k in ("startElement", "startConnector", "endElement", "endConnector"))
    here = f"{_WHERE}: Connection {i + 1} ({a}.{u} -> {b}.{v})"
    if not a or not b:
        raise UserError(f"{here}: connections to the system's own connectors are not supported")
    table = {"from": f"{a}.{u}", "to": f"{b}.{v}"}
    for child in c:
        if not isinstance(child.tag, str) or etree.QName(child).localname == "Annotations":
            continue
        if child.tag != q(SSC, "LinearTransformation"):
            raise UserError(f"{here}: {etree.QName(child).localname} is not supported "
                            f"(LinearTransformation is)")
        table["factor"] = _float(child.get("factor", "1"), here)
        table["offset"] = _float(child.get("offset", "0"), here)
    return here, table


def _experiment(root, s: SspSystem) -> None:
    """Start, stop and step from the default experiment and its OSP annotation; step, coupling
    and seed from our annotation."""
    experiment = root.find(f"{{{SSD}}}DefaultExperiment")
    if experiment is not None:
        s.start_time = _float(experiment.get("startTime", "0"), f"{_WHERE}: DefaultExperiment startTime")
        s.stop_time = _float(experiment.get("stopTime"), f"{_WHERE}: DefaultExperiment stopTime")
        osp = experiment.find(f".//{{{OSP}}}FixedStepAlgorithm")
        if osp is not None:
            s.step = _float(osp.get("baseStepSize"), f"{_WHERE}: osp:FixedStepAlgorithm baseStepSize")
    ours = root.find(f".//{{{FRICTWIN}}}Scenario")
    if ours is not None:
        s.step = s.step or _float(ours.get("step"), f"{_WHERE}: frictwin:Scenario step")
        s.coupling = ours.get("coupling")
        s.seed = int(ours.get("seed", "1"))


# -- as a scenario -------------------------------------------------------------------------


def _default_step(fmus: dict[str, Path], where: str) -> float | None:
    """The FMUs' common default experiment step, if they state one and agree."""
    steps = set()
    for inst, path in fmus.items():
        de = describe(path, f"{where}: component {inst}").defaultExperiment
        if de is not None and de.stepSize is not None:
            steps.add(float(de.stepSize))
    return steps.pop() if len(steps) == 1 else None


def load(path: Path) -> Scenario:
    """An SSP archive as a scenario. Its FMUs are extracted to a temporary folder that lives as
    long as the process. The step: the OSP annotation's, else ours, else the FMUs' common default
    experiment step, else 1 ms; coupling ``ordered`` unless our annotation says otherwise."""
    path = Path(path).resolve()
    s = read(path)
    tmp = Path(tempfile.mkdtemp(prefix="frictwin-ssp-"))
    atexit.register(shutil.rmtree, tmp, True)
    with zipfile.ZipFile(path) as archive:
        for member in set(s.components.values()):
            archive.extract(member, tmp)
    fmus = {inst: tmp / member for inst, member in s.components.items()}
    step = s.step or _default_step(fmus, str(path)) or 1e-3
    data = {"name": s.name, "description": s.description or f"imported from {path.name}",
            "start_time": s.start_time, "step": step, "coupling": s.coupling or "ordered",
            "instances": {inst: {"fmu": str(fmus[inst]), "parameters": s.parameters[inst]} for inst in fmus},
            "connections": s.connections}
    if s.stop_time is not None:
        data["stop_time"] = s.stop_time
    if s.seed is not None:
        data["seed"] = s.seed
    text = to_toml(data, f"{path.name} (SSP {s.version}) as a frictwin scenario; FMU paths are where "
                         f"this run extracted them")
    try:
        scenario = from_dict(data, path=path, text=text)
    except UserError as exc:
        raise UserError(f"{path}: {exc}") from None
    for c, where in zip(scenario.connections, s.where, strict=True):
        c.where = where
    return scenario


def to_toml(data: dict, comment: str = "") -> str:
    """A scenario table as TOML text (the form ``scenario.load`` reads)."""
    def text(v: str) -> str:
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'

    def value(v) -> str:
        if isinstance(v, str):
            return text(v)
        if isinstance(v, dict):
            return "{ " + ", ".join(f"{k if re.fullmatch(r'[A-Za-z0-9_-]+', k) else text(k)} = {value(x)}"
                                    for k, x in v.items()) + " }"
        return repr(v)

    lines = [f"# {comment}"] if comment else []
    lines += [f"{k} = {value(v)}" for k, v in data.items() if k not in ("instances", "connections")]
    lines.append("connections = [")
    lines += [f"    {value(c)}," for c in data.get("connections", [])]
    lines.append("]")
    for name, inst in data.get("instances", {}).items():
        lines += ["", f"[instances.{name}]"] + [f"{k} = {value(v)}" for k, v in inst.items()]
    return "\n".join(lines) + "\n"
