"""modelDescription.xml (FMI 2.0 and 3.0, Co-Simulation and, for continuous models, Model
Exchange in the same FMU) from a declaration, via fmpy's classes."""

from __future__ import annotations

from pathlib import Path

from fmpy.model_description import (
    Category,
    CoSimulation,
    DefaultExperiment,
    Item,
    ModelDescription,
    ModelExchange,
    ModelVariable,
    SimpleType,
    Unknown,
    write_model_description,
)
from lxml import etree

from components.core.codegen import Generated
from components.core.declare import DEFAULT_STEP, DEFAULT_TOLERANCE, Variable
from components.core.fmi import CATEGORY_DESCRIPTIONS, VariableType
from components.core.units import unit_definitions

GENERATION_TOOL = "frictwin"


def _literal(var: Variable, value: float | int | str | bool) -> str:
    """A start, min or max value as the modelDescription writes it."""
    if var.type is VariableType.BOOLEAN:
        return "true" if value else "false"
    if var.type is VariableType.STRING:
        return str(value)
    return str(int(value)) if var.integer else repr(float(value))


def _variability(gen: Generated, var: Variable) -> str:
    if var.causality == "parameter":
        return "fixed" if var in gen.fixed_parameters else "tunable"
    real = var.type is VariableType.REAL
    return "continuous" if real and not var.is_discrete_state else "discrete"


def _enumeration(gen: Generated, var: Variable) -> SimpleType:
    """The Enumeration type of a variable: its items, numbered from 0."""
    return SimpleType(
        name=f"{gen.c.name}.{var.name}",
        type="Enumeration",
        description=var.description,
        items=[Item(name=name, value=str(i), description=text) for i, (name, text) in enumerate(var.items)],
    )


def build(gen: Generated, fmi: int, version: str) -> ModelDescription:
    """The fmpy ModelDescription of a component for FMI 2 or 3."""
    c = gen.c
    model_exchange = None
    if gen.model_exchange:
        model_exchange = ModelExchange(
            modelIdentifier=c.name,
            canGetAndSetFMUstate=True,
            canSerializeFMUstate=True,
            canNotUseMemoryManagementFunctions=True,
        )
        model_exchange.completedIntegratorStepNotNeeded = fmi == 2
    md = ModelDescription(
        fmiVersion="2.0" if fmi == 2 else "3.0",
        modelName=c.name,
        instantiationToken=gen.token,
        description=c.description,
        version=version,
        generationTool=f"{GENERATION_TOOL} {version}",
        coSimulation=CoSimulation(
            modelIdentifier=c.name,
            canHandleVariableCommunicationStepSize=True,
            canGetAndSetFMUstate=True,
            canSerializeFMUstate=True,
            canNotUseMemoryManagementFunctions=True,
        ),
        modelExchange=model_exchange,
        defaultExperiment=DefaultExperiment(
            startTime="0.0", stopTime=repr(float(c.stop_time)), stepSize=repr(DEFAULT_STEP)
        ),
        logCategories=[Category(name, text) for name, text in CATEGORY_DESCRIPTIONS.items()],
    )
    md.numberOfEventIndicators = len(gen.indicators)
    md.unitDefinitions = unit_definitions({v.unit for v in gen.variables if v.unit})
    by_var: dict[int, ModelVariable] = {}
    for var in gen.variables:
        mv = ModelVariable(
            name=var.name,
            valueReference=var.vr,
            description=var.description,
            causality=var.causality,
            type=var.type.value if fmi == 2 else var.type.fmi3,
        )
        mv.unit = var.unit or None
        mv.variability = _variability(gen, var)
        if var.causality == "parameter":
            mv.initial = "exact"
        elif var.causality in ("output", "local"):
            mv.initial = "calculated"
        if var.start is not None:
            mv.start = _literal(var, var.start)
        mv.min = None if var.min is None else _literal(var, var.min)
        mv.max = None if var.max is None else _literal(var, var.max)
        if var.type is VariableType.ENUMERATION:
            mv.declaredType = _enumeration(gen, var)
            md.typeDefinitions.append(mv.declaredType)
        by_var[var.vr] = mv
        md.modelVariables.append(mv)
    pairs = list(zip(gen.derivative_variables, gen.states, strict=True)) if gen.model_exchange else []
    for der, state in pairs:
        by_var[der.vr].derivative = by_var[state.vr]
    for var in c.outputs:
        md.outputs.append(Unknown(variable=by_var[var.vr], dependencies=[by_var[d.vr] for d in gen.dependencies(var)]))
    for der, state in pairs:
        deps = gen.depends_on(state.derivative, ("input",), states=True)
        md.derivatives.append(Unknown(variable=by_var[der.vr], dependencies=[by_var[d.vr] for d in deps]))
    for var, expr in gen.indicators:
        deps = gen.depends_on(expr, ("input",), states=True)
        md.eventIndicators.append(Unknown(variable=by_var[var.vr], dependencies=[by_var[d.vr] for d in deps]))
    # outputs, then (Model Exchange) the calculated states and the derivatives, in index order
    initial = list(c.outputs)
    if gen.model_exchange:
        initial += [v for v in gen.states if v.causality != "output"] + gen.derivative_variables
    initial_values = {v.symbol: gen.expand(v.initial) for v in c.variables if v.is_state}
    for var in sorted(initial, key=lambda v: v.vr):
        if var in gen.derivative_variables:
            state = gen.states[gen.derivative_variables.index(var)]
            deps = gen.depends_on(gen.expand(state.derivative).xreplace(initial_values), ("input", "parameter"))
        elif var.is_state:
            deps = gen.depends_on(initial_values[var.symbol], ("input", "parameter"))
        else:
            deps = gen.dependencies(var, at_init=True)
        md.initialUnknowns.append(Unknown(variable=by_var[var.vr], dependencies=[by_var[d.vr] for d in deps]))
    return md


def write(gen: Generated, fmi: int, version: str, path: Path, sources: list[str]) -> None:
    """Write modelDescription.xml; adds what fmpy's writer leaves out (tolerance, FMI 2 sources,
    FMI 3 min/max and String start elements)."""
    md = build(gen, fmi, version)
    write_model_description(md, path)
    tree = etree.parse(str(path))
    root = tree.getroot()
    root.find("DefaultExperiment").set("tolerance", repr(DEFAULT_TOLERANCE))
    if fmi == 2:
        for interface in ("ModelExchange", "CoSimulation"):
            if root.find(interface) is not None:
                files = etree.SubElement(root.find(interface), "SourceFiles")
                for name in sources:
                    etree.SubElement(files, "File", name=name)
    else:
        for mv, element in zip(md.modelVariables, root.find("ModelVariables"), strict=True):
            for attribute in ("min", "max"):
                if getattr(mv, attribute) is not None:
                    element.set(attribute, getattr(mv, attribute))
            if mv.type == "String" and "start" in element.attrib:
                etree.SubElement(element, "Start", value=element.attrib.pop("start"))
    tree.write(str(path), encoding="utf-8", xml_declaration=True, pretty_print=True)


def write_build_description(gen: Generated, path: Path, sources: list[str], compiler_options: str) -> None:
    """FMI 3 sources/buildDescription.xml."""
    root = etree.Element("fmiBuildDescription", fmiVersion="3.0")
    config = etree.SubElement(root, "BuildConfiguration", modelIdentifier=gen.c.name)
    file_set = etree.SubElement(config, "SourceFileSet", language="C99", compilerOptions=compiler_options)
    for name in sources:
        etree.SubElement(file_set, "SourceFile", name=name)
    etree.ElementTree(root).write(str(path), encoding="utf-8", xml_declaration=True, pretty_print=True)


def importer_notes(gen: Generated, interface: str = "cs") -> list[str]:
    """What an importer must do to reproduce frictwin's runs with this FMU (``interface`` "cs" or
    "me"): the FMU's documentation/index.html and the cross-check ReadMe say it."""
    c = gen.c
    notes = []
    if interface == "cs" and c.integrator == "dopri5":
        notes.append(
            "Co-Simulation: doStep integrates the states with error-controlled Dormand-Prince 5(4) at the "
            f"importer's tolerance or {DEFAULT_TOLERANCE:g} when it gives none, but never looser than the "
            f"parameter max_tolerance (default {gen.max_tolerance.start:g}): an importer's looser tolerance "
            "(OMSimulator passes 1e-4) gives the same run as the default; raise max_tolerance to let it loosen "
            "the integration."
        )
    if gen.initial_inputs:
        names = ", ".join(v.name for v in gen.initial_inputs)
        notes.append(
            f"The initial states depend on the input {names}: set it before exitInitializationMode. An importer "
            f"that sets no {names} before then (fmpy's simulate_ssp) gets the initial states computed again from "
            f"the {names} it sets before the first doStep (or continuous-time mode), the same run."
        )
    feedthrough = [v.name for v in c.outputs if gen.dependencies(v)]
    if feedthrough:
        inputs = sorted({d.name for v in c.outputs for d in gen.dependencies(v)})
        notes.append(
            f"The outputs {', '.join(feedthrough)} depend directly on {', '.join(inputs)}: they are computed from "
            "the inputs as last set, so read right after doStep they still hold the previous step's inputs. "
            "frictwin's ordered coupling sets the new communication point's inputs first and reads them after; "
            "a Jacobi importer reads them before."
        )
    if interface == "cs" and gen.extrapolated:
        names = ", ".join(v.name for v in gen.extrapolated)
        notes.append(
            f"{names} is a sampled measurement: inside each step it is extrapolated linearly from its last two "
            "samples, so set it once per communication point."
        )
    if interface == "me":
        notes.append(
            "Model Exchange: no discrete states and no time events; the event indicators (if any) are zero where "
            "a saturation starts or stops acting. frictwin's references use CVODE at relative tolerance 1e-10."
        )
        if gen.extrapolated:
            notes.append(
                f"The inputs are used as the importer gives them ({', '.join(v.name for v in gen.extrapolated)} "
                "is not extrapolated): held constant between samples, they make the estimates worse than the "
                "Co-Simulation interface's (docs/model-notes.md)."
            )
    return notes


def documentation(gen: Generated) -> str:
    """documentation/index.html: the model, what an importer must know, every variable."""
    from html import escape

    c = gen.c
    interfaces = ["cs", "me"] if gen.model_exchange else ["cs"]
    notes = [n for i in interfaces for n in importer_notes(gen, i)]
    rows = "\n".join(
        f"<tr><td><code>{escape(v.name)}</code></td><td>{v.causality}</td><td>{escape(v.unit)}</td>"
        f"<td>{'' if v.start is None else escape(str(v.start))}</td><td>{escape(v.description)}</td></tr>"
        for v in gen.variables
    )
    items = "\n".join(f"<li>{escape(n)}</li>" for n in notes)
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{escape(c.name)}</title></head>
<body>
<h1>{escape(c.name)}</h1>
<p>{escape(c.description)}. Interfaces: {"Co-Simulation and Model Exchange" if gen.model_exchange else "Co-Simulation"}.
Generated by {GENERATION_TOOL} from its declaration.</p>
<h2>Reproducing frictwin's runs in another importer</h2>
<ul>
{items}
</ul>
<h2>Variables</h2>
<table>
<tr><th>name</th><th>causality</th><th>unit</th><th>start</th><th>description</th></tr>
{rows}
</table>
</body></html>
"""
