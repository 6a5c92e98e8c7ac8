"""A scenario exported as an SSP archive that the strictest SSP tools load as it is.

``export`` writes ``SystemStructure.ssd`` (validated against the standard's XSD; identifiers for
names, the scenario's name in descriptions), the FMUs under ``resources/``, the units of the
connectors with their SI definitions, the step in the annotations libcosim, OMSimulator and frictwin
read (the coupling and the seed in ours, an instance's own step as OSP's step size hint), the
parameters bound per component (``resources/<instance>.ssv``, what libcosim and Ecos apply) and
for the system (``resources/params.ssv``, what fmpy's ``simulate_ssp`` takes). SSP 1.0 with FMI
2.0 FMUs by default; SSP 2.0 with FMI 3.0 on request.
"""

from __future__ import annotations

import re
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

from lxml import etree

from orchestrator.cosim.fmi.model_description import Unvalidated, describe
from orchestrator.cosim.run import units
from orchestrator.cosim.run.scenario import Scenario
from orchestrator.cosim.timebase import NS
from orchestrator.errors import UserError
from orchestrator.interop.fmu_files import instance_fmu
from orchestrator.interop.ssp_format import (
    FMU_TYPE,
    FRICTWIN,
    FRICTWIN_TYPE,
    INTEGER,
    INTEGERS,
    OMS,
    OMS_TYPE,
    OSP,
    OSP_TYPE,
    PARAMETER_SET,
    REAL,
    REALS,
    SSC,
    SSD,
    SSV,
    q,
    validate,
)

CONNECTOR_KINDS = ("real", "integer", "enumeration", "boolean")  # what connectors declare (as Real, Integer, Boolean)
OMS_MASTER = "oms-ma"  # OMSimulator's fixed-step master (steps every FMU, then feeds through: ordered)
OMS_TOLERANCE = 1e-4  # the relative tolerance OMSimulator passes to co-simulation FMUs by default


def identifier(name: str) -> str:
    """``name`` as an identifier OMSimulator accepts (``[A-Za-z][A-Za-z0-9_]*``): ``t1-sine-ii`` ->
    ``t1_sine_ii``, ``2nd sensor`` -> ``n_2nd_sensor``."""
    out = re.sub(r"[^A-Za-z0-9_]+", "_", name)
    return out if re.match(r"[A-Za-z]", out) else "n" + ("" if out.startswith("_") else "_") + out


@dataclass
class _Fmus:
    """The FMUs an archive holds."""

    files: dict[str, Path]  # instance -> FMU file
    names: dict[Path, str]  # FMU file -> its name in resources/
    variables: dict[str, dict[str, tuple[str, str]]]  # instance -> variable -> (causality, "real" | "integer")
    components: dict[str, str]  # instance -> its component's name (an identifier)
    units: dict[str, dict[str, str]] = field(default_factory=dict)  # instance -> variable -> its unit
    definitions: dict[str, dict[str, units.Definition]] = field(default_factory=dict)  # instance -> its FMU's
    tolerances: set[float] = field(default_factory=set)  # the instances' (else their FMUs' default) tolerances
    unchecked: set[int] = field(default_factory=set)  # the connections (by position) exported as units = "ignore"


def export(scenario: Scenario, out: Path, fmi: int = 2, version: str | None = None) -> Path:
    """Write ``scenario`` as an SSP archive at ``out``; SSP 1.0 for FMI 2, 2.0 for FMI 3 by default."""
    version = version or {2: "1.0", 3: "2.0"}[fmi]
    if version not in ("1.0", "2.0") or fmi not in (2, 3):
        raise UserError(f"SSP {version} with FMI {fmi}: expected SSP 1.0 or 2.0 and FMI 2 or 3")
    for c in scenario.connections:
        if c.noise_variance or c.quantum:
            raise UserError(
                f"{scenario.label}: {c.where}: noise_variance and quantum on a connection have no "
                f"SSP equivalent (use a Sensor instance)"
            )
    fmus = _fmus(scenario, fmi)
    ssd, files = _system_structure(scenario, fmus, version)
    problems = validate(ssd, version) + [
        f"{n}: {p}" for n, data in files.items() for p in validate(data, version, "SystemStructureParameterValues")
    ]
    if problems:  # a bug here, not a user error
        raise RuntimeError(f"the SSD written for {scenario.label} does not validate: {problems[0]}")
    return _write(Path(out), ssd, files, fmus.names)


def _model_variables(md) -> dict[str, tuple[str, str]]:
    """name -> (causality, "real" | "integer" | "boolean" | "string" | "enumeration" | "binary") of
    an FMU's variables."""
    out = {}
    for v in md.modelVariables:
        kind = (
            "real"
            if v.type in REALS
            else "enumeration"
            if v.type == "Enumeration"
            else "integer"
            if v.type in INTEGERS
            else v.type.lower()
        )
        if kind in ("real", "integer", "enumeration", "boolean", "string", "binary"):
            out[v.name] = (v.causality or "local", kind)
    return out


def _fmu(inst, fmi: int, scenario: Scenario) -> tuple[Path, object]:
    """An instance's FMU file and model description: its own file (of any FMI version, as an SSP
    imported from another tool holds them), else ``fmu_files.instance_fmu``'s."""
    if inst.fmu is None or inst.table is not None:
        return instance_fmu(inst, fmi, scenario)
    md = describe(Path(inst.fmu), f"instances.{inst.name}.fmu", validate=inst.validate)
    return Path(inst.fmu), md.md if isinstance(md, Unvalidated) else md


def _fmus(scenario: Scenario, fmi: int) -> _Fmus:
    """Every instance's FMU file, named uniquely in resources/; UserError for a parameter the
    scenario sets that its FMU does not have."""
    fmus = _Fmus({}, {}, {}, {})
    for inst in scenario.instances.values():
        path, md = _fmu(inst, fmi, scenario)
        fmus.files[inst.name] = path
        fmus.components[inst.name] = identifier(inst.name)
        fmus.variables[inst.name] = _model_variables(md)
        fmus.units[inst.name], fmus.definitions[inst.name] = units.variable_units(md), units.fmu_definitions(md)
        default = md.defaultExperiment.tolerance if md.defaultExperiment is not None else None
        if inst.tolerance or default:
            fmus.tolerances.add(float(inst.tolerance or default))
        if path not in fmus.names:
            taken = set(fmus.names.values())
            fmus.names[path] = path.name if path.name not in taken else f"{inst.name}-{path.name}"
    for k, c in enumerate(scenario.connections):  # what the run refuses, and OMSimulator with the units written
        if c.units == "ignore":
            fmus.unchecked.add(k)
            continue
        try:
            units.check(c, *[(fmus.units[i].get(v, ""), fmus.definitions[i]) for i, v in (c.source, c.target)])
        except UserError as exc:
            if scenario.check_units:
                raise UserError(f"{scenario.label}: {exc}") from None
            fmus.unchecked.add(k)  # --no-unit-check: exported as units = "ignore"
    twice = {c for c in fmus.components.values() if list(fmus.components.values()).count(c) > 1}
    if twice:
        raise UserError(
            f"{scenario.label}: two instances would be the SSP component {sorted(twice)[0]!r} (names "
            f"are identifiers there)"
        )
    for name, inst in scenario.instances.items():
        for key in inst.parameters:
            if fmus.variables[name].get(key, ("",))[0] not in ("parameter", "input"):
                raise UserError(
                    f"{scenario.label}: instances.{name}.parameters.{key}: "
                    f"{fmus.files[name].name} has no parameter {key!r}"
                )
    return fmus


def _ssv_element(kind: str, value) -> tuple[str, str]:
    """(ssv element, value text) of a scenario value for a variable of ``kind``."""
    if kind == "real":
        return REAL, repr(float(value))
    if kind == "boolean":
        return "Boolean", "true" if value else "false"
    if kind in ("string", "binary"):
        return kind.capitalize(), value.hex() if isinstance(value, bytes) else str(value)
    if kind == "enumeration" and isinstance(value, str):
        return "Enumeration", value  # an item's name
    return INTEGER, str(int(value))


def _parameter_set(version: str, params: list[tuple[str, str, object]]) -> bytes:
    root = etree.Element(q(SSV, "ParameterSet"), nsmap={"ssv": SSV, "ssc": SSC}, version=version, name=PARAMETER_SET)
    plist = etree.SubElement(root, q(SSV, "Parameters"))
    for name, kind, value in params:
        p = etree.SubElement(plist, q(SSV, "Parameter"), name=name)
        element, text = _ssv_element(kind, value)
        etree.SubElement(p, q(SSV, element), value=text)
    return etree.tostring(root, xml_declaration=True, encoding="UTF-8", pretty_print=True)


def _binding(parent, source: str) -> None:
    bindings = etree.SubElement(parent, q(SSD, "ParameterBindings"))
    etree.SubElement(bindings, q(SSD, "ParameterBinding"), source=source)


def _system_structure(scenario: Scenario, fmus: _Fmus, version: str) -> tuple[bytes, dict[str, bytes]]:
    """(SystemStructure.ssd, {archive path: .ssv file})."""
    nsmap = {"ssd": SSD, "ssc": SSC, "ssv": SSV, "osp": OSP, "oms": OMS, "frictwin": FRICTWIN}
    name = identifier(scenario.name)
    root = etree.Element(
        q(SSD, "SystemStructureDescription"), nsmap=nsmap, version=version, name=name, description=scenario.name
    )
    system = etree.SubElement(root, q(SSD, "System"), name=name, description=scenario.description or scenario.name)
    _binding(system, "resources/params.ssv")
    elements = etree.SubElement(system, q(SSD, "Elements"))
    files: dict[str, bytes] = {}
    system_params = []
    used: dict[str, units.Definition] = {}
    for inst in scenario.instances:
        params = _component(elements, scenario, inst, fmus, used)
        if params:
            files[f"resources/{inst}.ssv"] = _parameter_set(version, params)
            system_params += [(f"{fmus.components[inst]}.{k}", kind, v) for k, kind, v in params]
    files["resources/params.ssv"] = _parameter_set(version, system_params)
    _connections(system, scenario, fmus)
    _system_annotations(system, scenario, min(fmus.tolerances, default=OMS_TOLERANCE))
    if used:
        _units(root, used)
    _experiment(root, scenario)
    return etree.tostring(root, xml_declaration=True, encoding="UTF-8", pretty_print=True), files


def _component(elements, scenario: Scenario, name: str, fmus: _Fmus, used: dict) -> list[tuple]:
    """An instance's ssd:Component: its connected connectors with their units (their definitions
    added to ``used``) and the binding of its parameters (returned as (name, kind, value))."""
    inst = scenario.instances[name]
    connected = {c.target for c in scenario.connections}
    unchecked = {c.target for k, c in enumerate(scenario.connections) if k in fmus.unchecked}
    comp = etree.SubElement(
        elements,
        q(SSD, "Component"),
        name=fmus.components[name],
        type=FMU_TYPE,
        source=f"resources/{fmus.names[fmus.files[name]]}",
    )
    if inst.ssp_name and inst.ssp_name != fmus.components[name]:
        comp.set("description", inst.ssp_name)
    connectors = etree.SubElement(comp, q(SSD, "Connectors"))
    for var, (causality, kind) in fmus.variables[name].items():
        if kind not in CONNECTOR_KINDS:
            continue
        if (
            causality == "output"
            or (causality == "input" and (name, var) in connected)
            or (causality == "parameter" and var in inst.parameters)
        ):
            con = etree.SubElement(connectors, q(SSD, "Connector"), name=var, kind=causality)
            element = "Boolean" if kind == "boolean" else REAL if kind == "real" else INTEGER
            typed = etree.SubElement(con, q(SSC, element))
            unit = fmus.units[name].get(var, "") if kind == "real" and (name, var) not in unchecked else ""
            definition = units.resolve(unit, fmus.definitions[name]) if unit else None
            if definition is not None and used.setdefault(unit, definition) == definition:
                typed.set("unit", unit)  # the input of an unchecked connection has none: tools check none
    params = []
    for k, v in inst.parameters.items():
        if isinstance(v, list):
            raise UserError(f"{scenario.label}: instances.{name}.parameters.{k}: array values are not exported to SSP")
        params.append((k, fmus.variables[name][k][1], v))
    if params:
        _binding(comp, f"resources/{name}.ssv")
    if inst.step_ns is not None:  # libcosim's step of a component (its decimation factor: step / base step)
        note = etree.SubElement(etree.SubElement(comp, q(SSD, "Annotations")), q(SSC, "Annotation"), type=OSP_TYPE)
        etree.SubElement(note, q(OSP, "StepSizeHint"), value=repr(inst.step_ns / NS))
    return params


def _units(root, used: dict[str, units.Definition]) -> None:
    """The ssd:Units the connectors name: each unit's SI exponents, factor and offset."""
    element = etree.SubElement(root, q(SSD, "Units"))
    for name, (exps, factor, offset) in sorted(used.items()):
        base = etree.SubElement(etree.SubElement(element, q(SSC, "Unit"), name=name), q(SSC, "BaseUnit"))
        for e, p in zip(units.EXPONENTS, exps, strict=True):
            if p:
                base.set(e, str(p))
        if factor != 1.0:
            base.set("factor", repr(factor))
        if offset != 0.0:
            base.set("offset", repr(offset))


def _connections(system, scenario: Scenario, fmus: _Fmus) -> None:
    components = fmus.components
    if not scenario.connections:  # the XSD wants at least one ssd:Connection in ssd:Connections
        return
    cons = etree.SubElement(system, q(SSD, "Connections"))
    for k, c in enumerate(scenario.connections):
        con = etree.SubElement(
            cons,
            q(SSD, "Connection"),
            startElement=components[c.source[0]],
            startConnector=c.source[1],
            endElement=components[c.target[0]],
            endConnector=c.target[1],
        )
        if c.factor != 1.0 or c.offset != 0.0:
            etree.SubElement(con, q(SSC, "LinearTransformation"), factor=repr(c.factor), offset=repr(c.offset))
        if k in fmus.unchecked:
            note = etree.SubElement(etree.SubElement(con, q(SSD, "Annotations")), q(SSC, "Annotation"))
            note.set("type", FRICTWIN_TYPE)
            etree.SubElement(note, q(FRICTWIN, "Connection"), units="ignore")


def _system_annotations(system, scenario: Scenario, tolerance: float) -> None:
    """OMSimulator's (first: it reads no other) with its fixed-step master, the step and the
    tolerance it passes to every FMU (the instances' smallest); then ours with the scenario's name,
    step, coupling and seed."""
    step = repr(scenario.step_ns / NS)
    notes = etree.SubElement(system, q(SSD, "Annotations"))
    oms = etree.SubElement(notes, q(SSC, "Annotation"), type=OMS_TYPE)
    info = etree.SubElement(etree.SubElement(oms, q(OMS, "Annotations")), q(OMS, "SimulationInformation"))
    etree.SubElement(
        info, q(OMS, "FixedStepMaster"), description=OMS_MASTER, stepSize=step, relativeTolerance=repr(tolerance)
    )
    ours = etree.SubElement(notes, q(SSC, "Annotation"), type=FRICTWIN_TYPE)
    etree.SubElement(
        ours,
        q(FRICTWIN, "Scenario"),
        name=scenario.name,
        step=step,
        coupling=scenario.coupling,
        seed=str(scenario.seed),
    )


def _experiment(root, scenario: Scenario) -> None:
    """The default experiment (start and stop, as SSP 1.0 and 2.0 have it) with the step in the
    Open Simulation Platform's annotation (libcosim needs it there)."""
    experiment = etree.SubElement(
        root, q(SSD, "DefaultExperiment"), startTime=repr(scenario.start_ns / NS), stopTime=repr(scenario.stop_ns / NS)
    )
    osp = etree.SubElement(
        etree.SubElement(etree.SubElement(experiment, q(SSD, "Annotations")), q(SSC, "Annotation"), type=OSP_TYPE),
        q(OSP, "Algorithm"),
    )
    etree.SubElement(osp, q(OSP, "FixedStepAlgorithm"), baseStepSize=repr(scenario.step_ns / NS))


def _write(out: Path, ssd: bytes, files: dict[str, bytes], names: dict[Path, str]) -> Path:
    """The archive, written as ``OUT.part`` and renamed once complete."""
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
