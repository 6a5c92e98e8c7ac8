"""modelDescription.xml (FMI 2.0 and 3.0 Co-Simulation) from a declaration, via fmpy's classes."""

from __future__ import annotations

from pathlib import Path

from fmpy.model_description import (
    Category,
    CoSimulation,
    DefaultExperiment,
    ModelDescription,
    ModelVariable,
    Unknown,
    write_model_description,
)
from lxml import etree

from components.core.codegen import Generated
from components.core.declare import DEFAULT_STEP, DEFAULT_TOLERANCE, Variable
from components.core.fmi import CATEGORY_DESCRIPTIONS
from components.core.units import unit_definitions

GENERATION_TOOL = "frictwin"


def _type(var: Variable, fmi: int) -> str:
    if var.integer:
        return "Integer" if fmi == 2 else "Int32"
    return "Real" if fmi == 2 else "Float64"


def _start(var: Variable) -> str:
    return str(int(var.start)) if var.integer else repr(float(var.start))


def build(gen: Generated, fmi: int, version: str) -> ModelDescription:
    """The fmpy ModelDescription of a component for FMI 2 or 3."""
    c = gen.c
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
        defaultExperiment=DefaultExperiment(startTime="0.0", stopTime=repr(float(c.stop_time)),
                                            stepSize=repr(DEFAULT_STEP)),
        logCategories=[Category(name, text) for name, text in CATEGORY_DESCRIPTIONS.items()],
    )
    md.unitDefinitions = unit_definitions({v.unit for v in c.variables if v.unit})
    by_var: dict[int, ModelVariable] = {}
    for var in c.variables:
        mv = ModelVariable(name=var.name, valueReference=var.vr, type=_type(var, fmi),
                           description=var.description, causality=var.causality)
        mv.unit = var.unit or None
        if var.causality == "independent":
            mv.variability = "continuous"
        elif var.causality == "parameter":
            mv.variability = "fixed" if var in gen.fixed_parameters else "tunable"
            mv.initial = "exact"
            mv.start = _start(var)
        elif var.causality == "input":
            mv.variability = "discrete" if var.integer else "continuous"
            mv.start = _start(var)
        else:
            mv.variability = "discrete" if var.is_discrete_state else "continuous"
            mv.initial = "calculated"
        by_var[var.vr] = mv
        md.modelVariables.append(mv)
    for var in c.outputs:
        md.outputs.append(Unknown(variable=by_var[var.vr],
                                  dependencies=[by_var[d.vr] for d in gen.dependencies(var)]))
        md.initialUnknowns.append(Unknown(
            variable=by_var[var.vr],
            dependencies=[by_var[d.vr] for d in gen.dependencies(var, at_init=True)]))
    return md


def write(gen: Generated, fmi: int, version: str, path: Path, sources: list[str]) -> None:
    """Write modelDescription.xml; adds what fmpy's writer leaves out (tolerance, FMI 2 sources)."""
    write_model_description(build(gen, fmi, version), path)
    tree = etree.parse(str(path))
    root = tree.getroot()
    root.find("DefaultExperiment").set("tolerance", repr(DEFAULT_TOLERANCE))
    if fmi == 2:
        files = etree.SubElement(root.find("CoSimulation"), "SourceFiles")
        for name in sources:
            etree.SubElement(files, "File", name=name)
    tree.write(str(path), encoding="utf-8", xml_declaration=True, pretty_print=True)


def write_build_description(gen: Generated, path: Path, sources: list[str], compiler_options: str) -> None:
    """FMI 3 sources/buildDescription.xml."""
    root = etree.Element("fmiBuildDescription", fmiVersion="3.0")
    config = etree.SubElement(root, "BuildConfiguration", modelIdentifier=gen.c.name)
    file_set = etree.SubElement(config, "SourceFileSet", language="C99", compilerOptions=compiler_options)
    for name in sources:
        etree.SubElement(file_set, "SourceFile", name=name)
    etree.ElementTree(root).write(str(path), encoding="utf-8", xml_declaration=True, pretty_print=True)
