"""FMU files: the one reader of a modelDescription.

Slaves, SSP export and import and the container export read FMUs through ``describe``, so an FMU
is checked the same way wherever it enters: validated against the FMI schema, so an invalid
causality or type is refused rather than dropped, unless the instance says ``validate = false``.
``check_archive`` first accepts regular files only and bounds what the zip may unpack to (sizes,
compression ratio) and the entry names it may hold (no absolute path, ``..``, backslash, drive).
"""

from __future__ import annotations

import os
import re
import stat
import zipfile
from pathlib import Path, PurePosixPath
from typing import NamedTuple

from components.core.fmi import FMPY_SCHEMA_LOCK
from orchestrator.errors import UserError

#: the largest modelDescription.xml read (bytes, uncompressed)
MAX_MODEL_DESCRIPTION = 64 << 20
#: the most an FMU may unpack to (bytes, every entry)
MAX_UNPACKED = 2 << 30
#: the largest compression ratio of an entry above RATIO_FROM bytes (zip bombs reach 1000:1)
MAX_RATIO = 200
RATIO_FROM = 1 << 20


def _size(n: int) -> str:
    return f"{n / 2**30:.1f} GiB" if n >= 2**30 else f"{n / 2**20:.1f} MiB" if n >= 2**20 else f"{n} bytes"


def _bad_name(name: str) -> str:
    """Why a zip entry name is refused ('' if it is not)."""
    if "\\" in name:
        return "holds a backslash"
    if re.match(r"^[A-Za-z]:", name):
        return "names a drive"
    if name.startswith("/"):
        return "is an absolute path"
    if ".." in PurePosixPath(name).parts:
        return "climbs out of the archive with '..'"
    if "\0" in name:
        return "holds a NUL character"
    return ""


def check_archive(path: Path) -> None:
    """UserError unless ``path`` is a regular file holding a zip archive whose directory
    promises a bounded unpack (see the module's docstring); nothing but the directory is read."""
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        raise UserError(f"{path} does not exist ('frictwin build' builds our models' FMUs)") from None
    except OSError as exc:
        raise UserError(f"{path}: cannot read ({exc.strerror})") from None
    if not stat.S_ISREG(mode):
        raise UserError(f"{path} is not a regular file (an FMU is a zip archive)")
    try:
        with zipfile.ZipFile(path) as zf:
            entries = zf.infolist()
    except (zipfile.BadZipFile, OSError, ValueError, EOFError):
        raise UserError(f"{path} is not an FMU (not a zip archive)") from None
    total = 0
    for info in entries:
        why = _bad_name(info.filename)
        if why:
            raise UserError(f"{path}: zip entry {info.filename!r} {why}; refused")
        total += info.file_size
        if info.file_size > RATIO_FROM and info.file_size > MAX_RATIO * max(1, info.compress_size):
            raise UserError(
                f"{path}: zip entry {info.filename!r} unpacks {_size(info.compress_size)} to "
                f"{_size(info.file_size)} (more than {MAX_RATIO}:1); refused as a zip bomb"
            )
        if info.filename == "modelDescription.xml" and info.file_size > MAX_MODEL_DESCRIPTION:
            raise UserError(
                f"{path}: modelDescription.xml is {_size(info.file_size)}, more than the "
                f"{_size(MAX_MODEL_DESCRIPTION)} frictwin reads; refused"
            )
    if total > MAX_UNPACKED:
        raise UserError(
            f"{path}: unpacks to {_size(total)}, more than the {_size(MAX_UNPACKED)} frictwin unpacks; refused"
        )


def fmi_version(path: Path) -> str:
    """The ``fmiVersion`` attribute of an FMU's modelDescription.xml (UserError if there is none)."""
    from lxml import etree

    path = Path(path)
    check_archive(path)
    with zipfile.ZipFile(path) as zf:
        if "modelDescription.xml" not in zf.namelist():
            raise UserError(f"{path} is not an FMU (no modelDescription.xml)")
        try:
            return etree.fromstring(zf.read("modelDescription.xml")).get("fmiVersion", "?")
        except etree.XMLSyntaxError as exc:
            raise UserError(f"{path}: modelDescription.xml is not XML ({exc})") from None


class Unvalidated(NamedTuple):
    """A modelDescription read without the schema check, what the check found, and the internal
    variables left out because an earlier one has their name."""

    md: object
    problems: list[str]
    dropped: list[str]

    def note(self, path: Path) -> str:
        more = f" (and {len(self.problems) - 1} more problems)" if len(self.problems) > 1 else ""
        return (
            f"{path}: schema validation skipped (validate = false); it fails: {_located(path, self.problems[0])}{more}"
        )


#: (device, inode, size, mtime, ctime, validate) -> what ``describe`` returned: one reading per FMU file
_READ: dict[tuple, object] = {}


def describe(path: Path, where: str, validate: bool = True):
    """The parsed modelDescription (fmpy's ``ModelDescription``) of an FMI 1.0, 2.0 or 3.0 FMU;
    UserError names ``where`` and the file for anything wrong with it. ``validate=False`` reads
    an FMU that fails the FMI schema (fmpy's structural reading still checks the variables,
    their types and value references) and returns ``Unvalidated(md, problems)`` when it fails.
    A file read before (the same inode, size, mtime and ctime) is not parsed again."""
    try:
        st = os.stat(path)
        if stat.S_ISDIR(st.st_mode):
            st = os.stat(os.path.join(path, "modelDescription.xml"))
        key = (st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns, st.st_ctime_ns, validate)
    except OSError:
        return _describe(path, where, validate)
    if key not in _READ:
        _READ[key] = _describe(path, where, validate)
    return _READ[key]


def _describe(path: Path, where: str, validate: bool):
    from fmpy import read_model_description

    try:
        version = fmi_version(path)
    except UserError as exc:
        raise UserError(f"{where}: {exc}") from None
    if version not in ("1.0", "2.0") and not version.startswith("3."):
        raise UserError(f"{where}: {path} has FMI version {version}; frictwin runs FMI 1.0, 2.0 and 3.0")
    from fmpy.model_description import ValidationError

    try:
        try:
            with FMPY_SCHEMA_LOCK:  # fmpy parses the FMI XSD on every validating read
                return read_model_description(str(path), validate=True)
        except ValidationError as exc:
            problems = [" ".join(p.split()) for p in exc.problems] or [" ".join(str(exc).split())]
            if validate:
                more = f" (and {len(problems) - 1} more problems)" if len(problems) > 1 else ""
                raise UserError(
                    f"{where}: {path}: invalid modelDescription.xml: {_located(path, problems[0])}{more}"
                    f" (validate = false on the instance runs it anyway)"
                ) from None
            md = read_model_description(str(path), validate=False)
            return Unvalidated(md, problems, _check_essentials(md, path, where))
    except UserError:
        raise
    except Exception as exc:  # fmpy raises plain Exceptions for bad XML
        raise UserError(f"{where}: {path}: unreadable modelDescription.xml ({' '.join(str(exc).split())})") from None


_INTERNAL = ("local", "internal", None)  # causalities no connection, binding or output names


def _check_essentials(md, path: Path, where: str) -> list[str]:
    """What a run needs of a modelDescription read without validation: every variable with a name,
    a type and a value reference, and no name declared twice unless both are internal (20-sim
    FMI 1.0 exports repeat internal names): the later ones are left out, named in the list
    returned. UserError names the first variable that breaks this."""
    seen: dict[str, object] = {}
    dropped: list[str] = []
    for v in list(md.modelVariables):
        if not v.name:
            raise UserError(f"{where}: {path}: a variable has no name")
        if v.valueReference is None or not v.type:
            raise UserError(
                f"{where}: {path}: variable {v.name!r} has no "
                + ("value reference" if v.valueReference is None else "type")
            )
        first = seen.setdefault(v.name, v)
        if first is v:
            continue
        if first.causality not in _INTERNAL or v.causality not in _INTERNAL:
            raise UserError(f"{where}: {path}: variable {v.name!r} is declared twice")
        md.modelVariables.remove(v)
        dropped.append(
            f"{v.name!r} (value reference {v.valueReference}, declared again after "
            f"value reference {first.valueReference})"
        )
    return dropped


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
            variable = next(
                (
                    e
                    for e in [element, *element.iterancestors()]
                    if e.getparent() is not None and e.getparent().tag == "ModelVariables"
                ),
                None,
            )
            if variable is not None and variable.get("name") is not None:
                kind = (
                    variable.tag
                    if variable.tag != "ScalarVariable"
                    else next((c.tag for c in variable if isinstance(c.tag, str)), "?")
                )
                return f"variable {variable.get('name')!r} ({kind}): {problem}"
    return problem


def major(md) -> int:
    """1, 2 or 3: the FMI major version of a model description."""
    return int(md.fmiVersion.split(".")[0])
