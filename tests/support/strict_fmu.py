"""Builds ``strict_fmu.c``: an FMI 2.0 FMU (CS and ME) that aborts on any call the FMI state
machine forbids, refuses callbacks without memory functions and logs odd messages (the C file
says what it does). ``build(folder, variant)`` compiles it once per folder and zips one FMU per
modelDescription variant: "plain", "serializable" (declares canSerializeFMUstate without the
functions) and "invalid" (fails the FMI schema: an attribute the XSD does not know)."""

from __future__ import annotations

import subprocess
import zipfile
from pathlib import Path

import fmpy

SOURCE = Path(__file__).with_name("strict_fmu.c")
GUID = "{5b1c7c4e-strict-fmu}"

_MD = """<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="Strict" guid="{guid}" generationTool="frictwin tests"
  numberOfEventIndicators="0" variableNamingConvention="flat"{extra}>
  <ModelExchange modelIdentifier="strict" completedIntegratorStepNotNeeded="true"/>
  <CoSimulation modelIdentifier="strict" canHandleVariableCommunicationStepSize="true"{capability}/>
  <DefaultExperiment startTime="0" stopTime="2" stepSize="0.001"/>
  <ModelVariables>
    <ScalarVariable name="x" valueReference="0" causality="output" variability="continuous" initial="exact">
      <Real start="1"/></ScalarVariable>
    <ScalarVariable name="k" valueReference="1" causality="parameter" variability="fixed"><Real start="1"/>
      </ScalarVariable>
    <ScalarVariable name="u" valueReference="2" causality="input" variability="continuous"><Real start="0"/>
      </ScalarVariable>
    <ScalarVariable name="fail_at" valueReference="3" causality="parameter" variability="fixed">
      <Real start="0"/></ScalarVariable>
    <ScalarVariable name="der(x)" valueReference="4" causality="local" variability="continuous"
      initial="calculated"><Real derivative="1"/></ScalarVariable>
    <ScalarVariable name="fail" valueReference="0" causality="parameter" variability="fixed">
      <Integer start="0"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs><Unknown index="1" dependencies=""/></Outputs>
    <Derivatives><Unknown index="5" dependencies="1 3"/></Derivatives>
    <InitialUnknowns><Unknown index="5" dependencies="1 2 3"/></InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
"""
VARIANTS = {
    "plain": {},
    "serializable": {"capability": ' canGetAndSetFMUstate="true" canSerializeFMUstate="true"'},
    "invalid": {"extra": ' exportedBy="a tool that writes attributes the schema does not know"'},
}


def model_description(variant: str) -> str:
    return _MD.format(guid=GUID, **{"extra": "", "capability": "", **VARIANTS[variant]})


def build(folder: Path, variant: str = "plain", tag: str = "") -> Path:
    """``folder/strict-<variant>.fmu``, its library compiled once into ``folder``; ``tag`` in the
    archive's comment makes an FMU of other content (the FMU cache unpacks it apart)."""
    library = folder / "strict.so"
    if not library.exists():
        include = Path(fmpy.__file__).parent / "c-code"
        subprocess.run(
            ["gcc", "-shared", "-fPIC", "-O1", "-Wall", "-I", str(include), "-o", str(library), str(SOURCE), "-lm"],
            check=True,
            capture_output=True,
        )
    fmu = folder / f"strict-{variant}.fmu"
    with zipfile.ZipFile(fmu, "w") as zf:
        zf.comment = tag.encode()
        zf.writestr("modelDescription.xml", model_description(variant))
        zf.write(library, "binaries/linux64/strict.so")
    return fmu
