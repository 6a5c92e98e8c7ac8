"""FMU files: the one reader of a modelDescription.

Slaves, SSP export and import, and the container export all read FMUs through ``describe``,
so an FMU is checked the same way wherever it enters: the modelDescription is validated
against the FMI schema (fmpy's validation), so an invalid causality or type is refused, not
silently dropped. ``refuse_unsupported`` refuses what the master cannot run.
"""

from __future__ import annotations

import re
import zipfile
from pathlib import Path

from orchestrator.errors import UserError


def fmi_version(path: Path) -> str:
    """The ``fmiVersion`` attribute of an FMU's modelDescription.xml (UserError if there is none)."""
    from lxml import etree

    path = Path(path)
    if not path.exists():
        raise UserError(f"{path} does not exist (run 'make fmus' to build the FMUs)")
    if not zipfile.is_zipfile(path):
        raise UserError(f"{path} is not an FMU (not a zip archive)")
    with zipfile.ZipFile(path) as zf:
        if "modelDescription.xml" not in zf.namelist():
            raise UserError(f"{path} is not an FMU (no modelDescription.xml)")
        try:
            return etree.fromstring(zf.read("modelDescription.xml")).get("fmiVersion", "?")
        except etree.XMLSyntaxError as exc:
            raise UserError(f"{path}: modelDescription.xml is not XML ({exc})") from None


def describe(path: Path, where: str):
    """The parsed modelDescription (fmpy's ``ModelDescription``) of an FMI 2.0 or 3.0 FMU;
    UserError names ``where`` and the file for anything wrong with it."""
    from fmpy import read_model_description

    try:
        version = fmi_version(path)
    except UserError as exc:
        raise UserError(f"{where}: {exc}") from None
    if version != "2.0" and not version.startswith("3."):
        raise UserError(f"{where}: {path} has FMI version {version}; frictwin runs FMI 2.0 and 3.0")
    from fmpy.model_description import ValidationError

    try:
        return read_model_description(str(path), validate=True)
    except ValidationError as exc:
        problems = [" ".join(p.split()) for p in exc.problems] or [str(exc)]
        more = f" (and {len(problems) - 1} more problems)" if len(problems) > 1 else ""
        raise UserError(f"{where}: {path}: invalid modelDescription.xml: {_located(path, problems[0])}{more}"
                        ) from None
    except Exception as exc:  # fmpy raises plain Exceptions for bad XML
        raise UserError(f"{where}: {path}: unreadable modelDescription.xml ({' '.join(str(exc).split())})") from None


def _located(path: Path, problem: str) -> str:
    """A schema problem prefixed with the variable (name and type) on the line it names."""
    from lxml import etree

    line = re.search(r"\(line (\d+)", problem)
    if not line:
        return problem
    with zipfile.ZipFile(path) as zf:
        root = etree.fromstring(zf.read("modelDescription.xml"))
    for element in root.iter():
        if element.sourceline == int(line.group(1)):
            variable = next((e for e in [element, *element.iterancestors()]
                             if e.getparent() is not None and e.getparent().tag == "ModelVariables"), None)
            if variable is not None and variable.get("name") is not None:
                kind = variable.tag if variable.tag != "ScalarVariable" else next(
                    (c.tag for c in variable if isinstance(c.tag, str)), "?")
                return f"variable {variable.get('name')!r} ({kind}): {problem}"
    return problem


def refuse_unsupported(md, path: Path, where: str) -> None:
    """UserError naming the first Clock variable (FMI 3.0 clocks), or the interface when the FMU
    offers only Scheduled Execution."""
    for v in md.modelVariables:
        if v.type == "Clock" or getattr(v, "clocks", None):
            kind = "is a Clock" if v.type == "Clock" else f"is a {v.type} ticked by a clock"
            raise UserError(f"{where}: {path}: variable '{v.name}' {kind}; frictwin does not run FMI 3.0 clocks")
    if md.coSimulation is None and md.modelExchange is None and getattr(md, "scheduledExecution", None):
        raise UserError(f"{where}: {path} has only the Scheduled Execution interface, which frictwin does not run")


def major(md) -> int:
    """2 or 3: the FMI major version of a model description."""
    return 2 if md.fmiVersion == "2.0" else 3
