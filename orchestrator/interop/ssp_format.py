"""What SSP export and import share: the SSP namespaces and annotation types, the value types
of SSP 1.0 and 2.0, and validation against the standard's XSD (``schemas/``)."""

from __future__ import annotations

from functools import cache
from pathlib import Path

from lxml import etree

SSD, SSC, SSV = (
    f"http://ssp-standard.org/SSP1/SystemStructure{n}" for n in ("Description", "Common", "ParameterValues")
)
OSP = "http://opensimulationplatform.com/SSP/OSPAnnotations"
OMS = "https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd"  # OMSimulator's
FRICTWIN = "https://frictwin.invalid/SSP/Annotations"  # names our annotation's elements
OSP_TYPE, FRICTWIN_TYPE, OMS_TYPE = "com.opensimulationplatform", "org.frictwin.scenario", "org.openmodelica"
PARAMETER_SET = "params"  # the ssv:ParameterSet name (Ecos: init(parameter_set="params"))
PARAMETER_SET_TYPE = "application/x-ssp-parameter-set"
FMU_TYPE = "application/x-fmu-sharedlibrary"
SSD_TYPE, SSP_TYPE = "application/x-ssp-definition", "application/x-ssp-package"  # nested systems' files
SCHEMAS = Path(__file__).parent / "schemas"

#: the element of a real and of an integer value written, in SSP 1.0 and 2.0 alike: SSP 2.0 keeps
#: them beside Float64 and Int32, and OMSimulator reads no other
REAL, INTEGER = "Real", "Integer"
#: the value elements (and FMI variable types) read as real and as integer numbers
REALS = {"Real", "Float64", "Float32"}
INTEGERS = {"Integer", "Int8", "UInt8", "Int16", "UInt16", "Int32", "UInt32", "Int64", "UInt64", "Enumeration"}


def q(ns: str, tag: str) -> str:
    """An element's qualified name, ``{namespace}tag``."""
    return f"{{{ns}}}{tag}"


@cache
def _schema(version: str, name: str) -> etree.XMLSchema:
    return etree.XMLSchema(etree.parse(str(SCHEMAS / f"ssp{version[0]}" / f"{name}.xsd")))


def validate(xml: bytes, version: str, kind: str = "SystemStructureDescription") -> list[str]:
    """Problems of an SSD (or, with kind="SystemStructureParameterValues", an SSV) against the XSD."""
    schema = _schema(version, kind)
    ok = schema.validate(etree.fromstring(xml))
    return [] if ok else [f"line {e.line}: {e.message}" for e in schema.error_log]
