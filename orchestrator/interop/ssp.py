"""SSP archives: a scenario exported as SSP, and SSP archives read back as scenarios.

``export`` writes ``SystemStructure.ssd`` (validated against the standard's XSD), the FMUs under
``resources/``, the parameter values as parameter bindings and the step size both in the
default experiment's Open Simulation Platform annotation (libcosim needs it) and in a frictwin
annotation that also keeps the coupling and the seed. Parameters are bound twice with the same
values: per component (``resources/<instance>.ssv``, unprefixed names, the form libcosim and Ecos
apply; Ecos only under ``init(parameter_set="params")``) and for the whole system
(``resources/params.ssv``, ``instance.variable`` names, what fmpy's ``simulate_ssp`` takes as
``parameter_set=``). SSP 1.0 with FMI 2.0 FMUs by default; SSP 2.0 with FMI 3.0 on request.

``load`` reads any SSP 1.0/2.0 archive of FMU components (ours or another tool's): connections
with their linear transformations, parameter bindings (per component or for the system, inline
or in .ssv files; the system's override the components'), the start and stop time and the step.
"""

from __future__ import annotations

import atexit
import re
import shutil
import tempfile
import zipfile
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path

from lxml import etree

from orchestrator.cosim.scenario import NS, Scenario, from_dict
from orchestrator.errors import UserError
from orchestrator.paths import FMU_DIR

SSD, SSC, SSV = (f"http://ssp-standard.org/SSP1/SystemStructure{n}" for n in
                 ("Description", "Common", "ParameterValues"))
OSP = "http://opensimulationplatform.com/SSP/OSPAnnotations"
FRICTWIN = "https://frictwin.invalid/SSP/Annotations"  # names our annotation's elements
OSP_TYPE, FRICTWIN_TYPE = "com.opensimulationplatform", "org.frictwin.scenario"
PARAMETER_SET = "params"  # the ssv:ParameterSet name (Ecos: init(parameter_set="params"))
SCHEMAS = Path(__file__).parent / "schemas"
FMU_TYPE = "application/x-fmu-sharedlibrary"
_REAL, _INTEGER = {"1.0": "Real", "2.0": "Float64"}, {"1.0": "Integer", "2.0": "Int32"}
_REALS, _INTEGERS = {"Real", "Float64", "Float32"}, {"Integer", "Int8", "UInt8", "Int16", "UInt16", "Int32",
                                                     "UInt32", "Int64", "UInt64"}


def _q(ns: str, tag: str) -> str:
    return f"{{{ns}}}{tag}"


@cache
def _schema(version: str, name: str) -> etree.XMLSchema:
    return etree.XMLSchema(etree.parse(str(SCHEMAS / f"ssp{version[0]}" / f"{name}.xsd")))


def validate(xml: bytes, version: str, kind: str = "SystemStructureDescription") -> list[str]:
    """Problems of an SSD (or, with kind="SystemStructureParameterValues", an SSV) against the XSD."""
    schema = _schema(version, kind)
    ok = schema.validate(etree.fromstring(xml))
    return [] if ok else [f"line {e.line}: {e.message}" for e in schema.error_log]


# -- export --------------------------------------------------------------------------------


def _model_variables(path: Path) -> dict[str, tuple[str, str]]:
    """name -> (causality, "real" | "integer") of an FMU's variables."""
    from fmpy import read_model_description

    md = read_model_description(str(path), validate=False)
    out = {}
    for v in md.modelVariables:
        if v.type in _REALS:
            out[v.name] = (v.causality or "local", "real")
        elif v.type in _INTEGERS:
            out[v.name] = (v.causality or "local", "integer")
    return out


def fmu_file(inst, fmi: int) -> Path:
    """The FMU file of a scenario instance for an export with FMI ``fmi``; UserError if there is none."""
    where = f"instances.{inst.name}"
    if inst.fmu is not None:
        path = Path(inst.fmu)
        if not zipfile.is_zipfile(path):
            raise UserError(f"{where}.fmu: {path} is not an FMU")
        with zipfile.ZipFile(path) as z:
            version = etree.fromstring(z.read("modelDescription.xml")).get("fmiVersion", "")
        if int(version[:1] or 0) != fmi:
            raise UserError(f"{where}.fmu: {path} is an FMI {version} FMU; this export writes FMI {fmi}.0 "
                            f"(--fmi {version[:1]})")
        return path
    path = FMU_DIR / f"fmi{fmi}" / f"{inst.model}.fmu"
    if not path.exists():
        raise UserError(f"{where}.model: {path} does not exist (run 'make fmus' to build the FMUs)")
    return path


def _parameter_set(version: str, params: list[tuple[str, str, float | int]]) -> bytes:
    root = etree.Element(_q(SSV, "ParameterSet"), nsmap={"ssv": SSV, "ssc": SSC}, version=version,
                         name=PARAMETER_SET)
    plist = etree.SubElement(root, _q(SSV, "Parameters"))
    for name, kind, value in params:
        p = etree.SubElement(plist, _q(SSV, "Parameter"), name=name)
        if kind == "integer":
            etree.SubElement(p, _q(SSV, _INTEGER[version]), value=str(int(value)))
        else:
            etree.SubElement(p, _q(SSV, _REAL[version]), value=repr(float(value)))
    return etree.tostring(root, xml_declaration=True, encoding="UTF-8", pretty_print=True)


def export(scenario: Scenario, out: Path, fmi: int = 2, version: str | None = None) -> Path:
    """Write ``scenario`` as an SSP archive at ``out``; SSP 1.0 for FMI 2, 2.0 for FMI 3 by default."""
    version = version or {2: "1.0", 3: "2.0"}[fmi]
    if version not in ("1.0", "2.0") or fmi not in (2, 3):
        raise UserError(f"SSP {version} with FMI {fmi}: expected SSP 1.0 or 2.0 and FMI 2 or 3")
    for c in scenario.connections:
        if c.noise_variance or c.quantum:
            raise UserError(f"{scenario.label}: {c.where}: noise_variance and quantum on a connection have no "
                            f"SSP equivalent (use a Sensor instance)")
    fmus: dict[str, Path] = {}  # instance -> FMU file
    names: dict[Path, str] = {}  # FMU file -> its name in resources/
    for inst in scenario.instances.values():
        path = fmu_file(inst, fmi)
        fmus[inst.name] = path
        if path not in names:
            taken = set(names.values())
            names[path] = path.name if path.name not in taken else f"{inst.name}-{path.name}"
    variables = {name: _model_variables(path) for name, path in fmus.items()}
    for name, inst in scenario.instances.items():
        for key in inst.parameters:
            if variables[name].get(key, ("",))[0] not in ("parameter", "input"):
                raise UserError(f"{scenario.label}: instances.{name}.parameters.{key}: "
                                f"{fmus[name].name} has no parameter {key!r}")

    nsmap = {"ssd": SSD, "ssc": SSC, "ssv": SSV, "osp": OSP, "frictwin": FRICTWIN}
    root = etree.Element(_q(SSD, "SystemStructureDescription"), nsmap=nsmap, version=version,
                         name=scenario.name)
    system = etree.SubElement(root, _q(SSD, "System"), name=scenario.name)
    if scenario.description:
        system.set("description", scenario.description)
    bindings = etree.SubElement(system, _q(SSD, "ParameterBindings"))
    etree.SubElement(bindings, _q(SSD, "ParameterBinding"), source="resources/params.ssv")
    elements = etree.SubElement(system, _q(SSD, "Elements"))
    connected = {c.target for c in scenario.connections}
    files: dict[str, bytes] = {}
    system_params = []
    for name, inst in scenario.instances.items():
        comp = etree.SubElement(elements, _q(SSD, "Component"), name=name, type=FMU_TYPE,
                                source=f"resources/{names[fmus[name]]}")
        connectors = etree.SubElement(comp, _q(SSD, "Connectors"))
        for var, (causality, kind) in variables[name].items():
            if causality == "output" or (causality == "input" and (name, var) in connected) or \
                    (causality == "parameter" and var in inst.parameters):
                con = etree.SubElement(connectors, _q(SSD, "Connector"), name=var, kind=causality)
                etree.SubElement(con, _q(SSC, (_INTEGER if kind == "integer" else _REAL)[version]))
        if inst.parameters:
            params = [(k, variables[name][k][1], v) for k, v in inst.parameters.items()]
            files[f"resources/{name}.ssv"] = _parameter_set(version, params)
            system_params += [(f"{name}.{k}", kind, v) for k, kind, v in params]
            pb = etree.SubElement(comp, _q(SSD, "ParameterBindings"))
            etree.SubElement(pb, _q(SSD, "ParameterBinding"), source=f"resources/{name}.ssv")
    files["resources/params.ssv"] = _parameter_set(version, system_params)
    cons = etree.SubElement(system, _q(SSD, "Connections"))
    for c in scenario.connections:
        con = etree.SubElement(cons, _q(SSD, "Connection"), startElement=c.source[0], startConnector=c.source[1],
                               endElement=c.target[0], endConnector=c.target[1])
        if c.factor != 1.0 or c.offset != 0.0:
            etree.SubElement(con, _q(SSC, "LinearTransformation"), factor=repr(c.factor), offset=repr(c.offset))
    step = repr(scenario.step_ns / NS)
    experiment = etree.SubElement(root, _q(SSD, "DefaultExperiment"), startTime=repr(scenario.start_ns / NS),
                                  stopTime=repr(scenario.stop_ns / NS))
    osp = etree.SubElement(etree.SubElement(etree.SubElement(experiment, _q(SSD, "Annotations")),
                                            _q(SSC, "Annotation"), type=OSP_TYPE), _q(OSP, "Algorithm"))
    etree.SubElement(osp, _q(OSP, "FixedStepAlgorithm"), baseStepSize=step)
    note = etree.SubElement(etree.SubElement(root, _q(SSD, "Annotations")), _q(SSC, "Annotation"),
                            type=FRICTWIN_TYPE)
    etree.SubElement(note, _q(FRICTWIN, "Scenario"), step=step, coupling=scenario.coupling, seed=str(scenario.seed))
    ssd = etree.tostring(root, xml_declaration=True, encoding="UTF-8", pretty_print=True)
    problems = validate(ssd, version) + [f"{n}: {p}" for n, data in files.items()
                                         for p in validate(data, version, "SystemStructureParameterValues")]
    if problems:  # a bug here, not a user error
        raise RuntimeError(f"the SSD written for {scenario.label} does not validate: {problems[0]}")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    part = out.with_name(out.name + ".part")
    with zipfile.ZipFile(part, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("SystemStructure.ssd", ssd)
        for name, data in files.items():
            z.writestr(name, data)
        for path, name in names.items():
            z.write(path, f"resources/{name}")
    part.replace(out)
    return out


# -- import --------------------------------------------------------------------------------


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


def _ssv_values(element, where: str, system: SspSystem) -> dict[str, float | int]:
    """name -> value of an ssv:ParameterSet element."""
    if element.tag != _q(SSV, "ParameterSet"):
        raise UserError(f"{where}: expected an ssv:ParameterSet, found {etree.QName(element).localname}")
    system.parameter_sets.add(element.get("name", ""))
    out = {}
    for p in element.iterfind(f"{{{SSV}}}Parameters/{{{SSV}}}Parameter"):
        name = p.get("name", "")
        value = next((c for c in p if isinstance(c.tag, str) and etree.QName(c).namespace == SSV), None)
        kind = etree.QName(value).localname if value is not None else "nothing"
        if kind in _REALS:
            out[name] = _float(value.get("value"), f"{where}: parameter {name}")
        elif kind in _INTEGERS:
            try:
                out[name] = int(value.get("value"))
            except (TypeError, ValueError):
                raise UserError(f"{where}: parameter {name}: {value.get('value')!r} is not an integer") from None
        else:
            raise UserError(f"{where}: parameter {name}: {kind} values are not supported (Real and Integer are)")
    return out


def _bindings(element, archive: zipfile.ZipFile, where: str, system: SspSystem) -> dict[str, float | int]:
    out: dict[str, float | int] = {}
    for i, b in enumerate(element.iterfind(f"{{{SSD}}}ParameterBindings/{{{SSD}}}ParameterBinding")):
        here = f"{where} ParameterBinding {i + 1}"
        if b.find(f"{{{SSD}}}ParameterMapping") is not None:
            raise UserError(f"{here}: parameter mappings are not supported")
        kind = b.get("type", "application/x-ssp-parameter-set")
        if kind != "application/x-ssp-parameter-set":
            raise UserError(f"{here}: parameter source type {kind!r} is not supported")
        if b.get("source"):
            name = b.get("source").removeprefix("./")
            try:
                data = archive.read(name)
            except KeyError:
                raise UserError(f"{here}: {name} is not in the archive") from None
            try:
                values = _ssv_values(etree.fromstring(data), name, system)
            except etree.XMLSyntaxError as exc:
                raise UserError(f"{name}: not XML ({exc})") from None
        else:
            inline = b.find(f"{{{SSD}}}ParameterValues/{{{SSV}}}ParameterSet")
            if inline is None:
                raise UserError(f"{here}: neither a source nor inline parameter values")
            values = _ssv_values(inline, here, system)
        prefix = b.get("prefix", "")
        out.update({k.removeprefix(prefix): v for k, v in values.items() if k.startswith(prefix)})
    return out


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


def _read(root, archive: zipfile.ZipFile) -> SspSystem:
    where = "SystemStructure.ssd"
    if root.tag != _q(SSD, "SystemStructureDescription"):
        raise UserError(f"{where}: the root is {root.tag}, not an SSP 1/2 ssd:SystemStructureDescription")
    version = root.get("version", "")
    if not re.fullmatch(r"[12]\.\d+(-.*)?", version):
        raise UserError(f"{where}: SSP version {version!r} is not supported (1.0 and 2.0 are)")
    sys_el = root.find(f"{{{SSD}}}System")
    if sys_el is None:
        raise UserError(f"{where}: no ssd:System")
    s = SspSystem(name=root.get("name") or sys_el.get("name") or "ssp", version=version,
                  description=sys_el.get("description", ""))
    for el in sys_el.iterfind(f"{{{SSD}}}Elements/*"):
        local, name = etree.QName(el).localname, el.get("name", "")
        here = f"{where}: {local} {name!r}"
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
    for key, value in _bindings(sys_el, archive, f"{where}: System", s).items():
        inst, dot, var = key.partition(".")
        if not dot or inst not in s.components:
            raise UserError(f"{where}: System parameter {key!r} names no component's variable "
                            f"(components: {', '.join(s.components)})")
        s.parameters[inst][var] = value  # the system's bindings override the components'
    for i, c in enumerate(sys_el.iterfind(f"{{{SSD}}}Connections/{{{SSD}}}Connection")):
        a, u, b, v = (c.get(k) for k in ("startElement", "startConnector", "endElement", "endConnector"))
        here = f"{where}: Connection {i + 1} ({a}.{u} -> {b}.{v})"
        if not a or not b:
            raise UserError(f"{here}: connections to the system's own connectors are not supported")
        table = {"from": f"{a}.{u}", "to": f"{b}.{v}"}
        for child in c:
            if not isinstance(child.tag, str) or etree.QName(child).localname == "Annotations":
                continue
            if child.tag != _q(SSC, "LinearTransformation"):
                raise UserError(f"{here}: {etree.QName(child).localname} is not supported "
                                f"(LinearTransformation is)")
            table["factor"] = _float(child.get("factor", "1"), here)
            table["offset"] = _float(child.get("offset", "0"), here)
        s.connections.append(table)
        s.where.append(here)
    experiment = root.find(f"{{{SSD}}}DefaultExperiment")
    if experiment is not None:
        s.start_time = _float(experiment.get("startTime", "0"), f"{where}: DefaultExperiment startTime")
        s.stop_time = _float(experiment.get("stopTime"), f"{where}: DefaultExperiment stopTime")
        osp = experiment.find(f".//{{{OSP}}}FixedStepAlgorithm")
        if osp is not None:
            s.step = _float(osp.get("baseStepSize"), f"{where}: osp:FixedStepAlgorithm baseStepSize")
    ours = root.find(f".//{{{FRICTWIN}}}Scenario")
    if ours is not None:
        s.step = s.step or _float(ours.get("step"), f"{where}: frictwin:Scenario step")
        s.coupling = ours.get("coupling")
        s.seed = int(ours.get("seed", "1"))
    return s


def _default_step(fmus: list[Path]) -> float | None:
    """The FMUs' common default experiment step, if they state one and agree."""
    from fmpy import read_model_description

    steps = set()
    for path in fmus:
        de = read_model_description(str(path), validate=False).defaultExperiment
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
    step = s.step or _default_step(list(fmus.values())) or 1e-3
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
