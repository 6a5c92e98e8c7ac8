"""Builds ``busy_fmu.c``: an FMI 2.0 co-simulation FMU whose doStep runs ``work`` iterations of a
dependent multiply-add chain (parameter ``work``; the C file says what it does), so a system of
its instances has a per-step cost to choose. ``build(folder)`` compiles it once per folder."""

from __future__ import annotations

import subprocess
import zipfile
from pathlib import Path

import fmpy

SOURCE = Path(__file__).with_name("busy_fmu.c")

_MD = """<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="Busy" guid="{8d3f0a52-busy-fmu}" generationTool="frictwin tests"
  numberOfEventIndicators="0" variableNamingConvention="flat">
  <CoSimulation modelIdentifier="busy" canHandleVariableCommunicationStepSize="true"/>
  <DefaultExperiment startTime="0" stopTime="1" stepSize="0.001"/>
  <ModelVariables>
    <ScalarVariable name="u" valueReference="0" causality="input" variability="continuous"><Real start="0"/>
      </ScalarVariable>
    <ScalarVariable name="y" valueReference="1" causality="output" variability="continuous" initial="exact">
      <Real start="1"/></ScalarVariable>
    <ScalarVariable name="work" valueReference="2" causality="parameter" variability="fixed"><Real start="1000"/>
      </ScalarVariable>
    <ScalarVariable name="a" valueReference="3" causality="parameter" variability="fixed"><Real start="0.999999"/>
      </ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs><Unknown index="2" dependencies=""/></Outputs>
  </ModelStructure>
</fmiModelDescription>
"""


def build(folder: Path) -> Path:
    """``folder/busy.fmu``, its library compiled once into ``folder``."""
    library = folder / "busy.so"
    if not library.exists():
        include = Path(fmpy.__file__).parent / "c-code"
        subprocess.run(
            ["gcc", "-shared", "-fPIC", "-O2", "-Wall", "-I", str(include), "-o", str(library), str(SOURCE)],
            check=True,
            capture_output=True,
        )
    fmu = folder / "busy.fmu"
    with zipfile.ZipFile(fmu, "w") as zf:
        zf.writestr("modelDescription.xml", _MD)
        zf.write(library, "binaries/linux64/busy.so")
    return fmu
