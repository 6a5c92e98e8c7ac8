"""Where an SSP's files come from: a zip archive (``.ssp``), a folder holding ``SystemStructure.ssd``,
or an ``.ssd`` file with its files beside it (the three forms libcosim and Ecos accept).

Every file the SSD names is a relative path inside the archive or the SSD's folder: an absolute
path, a URI, a backslash, ``..`` or (in a folder) a symbolic link leading out of the folder is
refused before anything is read. An archive's zip directory is checked like an FMU's (every
member's size and ratio) before anything is unpacked, an XML file read up to ``MAX_XML`` bytes,
and its FMUs copied into the FMU cache (``<cache>/ssp/<sha256>/<name>.fmu``) through a temporary
file named by the process and renamed into place (one left by a killed process is removed).
"""

from __future__ import annotations

import hashlib
import os
import posixpath
import re
import tempfile
import zipfile
import zlib
from pathlib import Path, PurePosixPath
from urllib.parse import unquote

from orchestrator.cosim.fmi.cache import cache_dir
from orchestrator.cosim.fmi.model_description import MAX_MODEL_DESCRIPTION, check_archive
from orchestrator.errors import UserError
from orchestrator.files import alive

DEFAULT_SSD = "SystemStructure.ssd"
#: the largest SSD or SSV file read (bytes, uncompressed)
MAX_XML = MAX_MODEL_DESCRIPTION


class Package:
    """The files of one SSP: ``ssd`` names its system structure inside it; ``label`` is what
    messages call it (the archive, the folder or the .ssd file as given)."""

    kind = "archive"

    def __init__(self, label: str, ssd: str):
        self.label, self.ssd = label, ssd

    def has(self, name: str) -> bool:
        raise NotImplementedError

    def _read(self, name: str) -> bytes:
        raise NotImplementedError

    def _size(self, name: str) -> int:
        raise NotImplementedError

    def read(self, name: str, where: str) -> bytes:
        """The bytes of an XML file of the package; UserError if it is missing or too large."""
        if not self.has(name):
            raise UserError(f"{where}: {name} is not in the {self.kind}")
        if self._size(name) > MAX_XML:
            raise UserError(
                f"{where}: {name} is {self._size(name)} bytes, more than the {MAX_XML} frictwin reads; refused"
            )
        return self._read(name)

    def file(self, name: str) -> Path:
        """A file of the package on disk (an archive's is extracted once, for the process's life)."""
        raise NotImplementedError

    def resolve(self, source: str, base: str, where: str) -> str:
        """The package name of ``source`` (a relative URI, as an SSD writes it) relative to the folder
        ``base`` inside the package; UserError for a path that would leave the archive or folder."""
        text = source.strip()
        why = ""
        if not text:
            why = "is empty"
        elif "\\" in text:
            why = "holds a backslash"
        elif text.startswith("/") or re.match(r"^[A-Za-z][A-Za-z0-9+.-]*:", text):
            why = "is absolute (a path or a URI)"
        elif ".." in PurePosixPath(text).parts:
            why = "climbs out with '..'"
        if why:
            raise UserError(
                f"{where}: source {source!r} {why}; an SSP's files must be relative paths inside its {self.kind}"
            )
        name = posixpath.normpath(posixpath.join(base, text))
        if not self.has(name) and "%" in text:  # a URI's escapes, "My%20Model.fmu"
            escaped = posixpath.normpath(posixpath.join(base, unquote(text)))
            if ".." not in PurePosixPath(escaped).parts and self.has(escaped):
                name = escaped
        self.within(name, f"{where}: source {source!r}")
        return name

    def within(self, name: str, what: str) -> None:
        """UserError unless the file ``name`` is inside the package (in a folder: after links)."""


class ArchivePackage(Package):
    """A zip archive; its FMUs are copied out into the FMU cache, named by their content."""

    def __init__(self, path: Path):
        super().__init__(str(path), DEFAULT_SSD)
        self.path = path
        with zipfile.ZipFile(path) as z:
            self.infos = {i.filename: i for i in z.infolist() if not i.is_dir()}

    def has(self, name: str) -> bool:
        return name in self.infos

    def _size(self, name: str) -> int:
        return self.infos[name].file_size

    def _read(self, name: str) -> bytes:
        try:
            with zipfile.ZipFile(self.path) as z:
                return z.read(name)
        except (zipfile.BadZipFile, zlib.error, EOFError) as exc:
            raise UserError(f"{self.path}: member {name} is damaged ({exc})") from None

    def file(self, name: str) -> Path:
        folder = cache_dir() / "ssp"
        folder.mkdir(parents=True, exist_ok=True)
        for stale in folder.glob(".*.part"):  # .<pid>.<random>.part of a process that is gone
            pid = stale.name.split(".")[1]
            if not pid.isdigit() or not alive(int(pid)):
                stale.unlink(missing_ok=True)
        h = hashlib.sha256()
        out = tempfile.NamedTemporaryFile(dir=folder, prefix=f".{os.getpid()}.", suffix=".part", delete=False)
        try:
            try:
                with out, zipfile.ZipFile(self.path) as z, z.open(name) as src:
                    for block in iter(lambda: src.read(1 << 20), b""):
                        h.update(block)
                        out.write(block)
            except (zipfile.BadZipFile, zlib.error, EOFError) as exc:
                raise UserError(f"{self.path}: member {name} is damaged ({exc})") from None
            target = folder / h.hexdigest() / posixpath.basename(name)
            if not target.exists():
                target.parent.mkdir(exist_ok=True)
                os.replace(out.name, target)
        finally:
            Path(out.name).unlink(missing_ok=True)
        return target


class FolderPackage(Package):
    """An SSD file and the files beside it (names relative to its folder)."""

    kind = "folder"

    def __init__(self, folder: Path, ssd: str, label: str):
        super().__init__(label, ssd)
        self.folder = folder

    def has(self, name: str) -> bool:
        return (self.folder / name).is_file()

    def within(self, name: str, what: str) -> None:
        real, top = os.path.realpath(self.folder / name), os.path.realpath(self.folder)
        if os.path.commonpath([real, top]) != top:
            raise UserError(
                f"{what} leads out of the folder {top} (through a symbolic link, to {real}); "
                f"an SSP's files must be inside its folder"
            )

    def _size(self, name: str) -> int:
        return (self.folder / name).stat().st_size

    def _read(self, name: str) -> bytes:
        self.within(name, f"{self.label}: {name}")
        try:
            return (self.folder / name).read_bytes()
        except OSError as exc:
            raise UserError(f"{self.folder / name}: cannot read ({exc.strerror})") from None

    def file(self, name: str) -> Path:
        self.within(name, f"{self.label}: {name}")
        return (self.folder / name).absolute()


def is_ssp(path: str | Path) -> bool:
    """Whether ``path`` names an SSP in one of its three forms (by its name, or a folder holding
    ``SystemStructure.ssd``), not a TOML scenario."""
    path = Path(path)
    return path.suffix.lower() in (".ssp", ".ssd") or path.is_dir()


def open_package(path: Path) -> Package:
    """The package at ``path``: a folder, an .ssd file or an archive; UserError naming the path if
    it is none of them."""
    label = str(path)
    if path.is_dir():
        if not (path / DEFAULT_SSD).is_file():
            raise UserError(f"{label}: a folder without {DEFAULT_SSD} (a folder runs as an SSP when it holds one)")
        return FolderPackage(path, DEFAULT_SSD, label)
    if path.suffix.lower() == ".ssd":
        if not path.is_file():
            raise UserError(f"{label}: no such SSD file")
        return FolderPackage(path.parent, path.name, label)
    if not path.exists():
        raise UserError(f"{label}: no such SSP archive")
    if not path.is_file() or not zipfile.is_zipfile(path):
        raise UserError(f"{label}: not an SSP archive (not a zip file)")
    try:
        check_archive(path)
    except UserError as exc:
        raise UserError(str(exc).replace("is not an FMU", "is not an SSP archive")) from None
    package = ArchivePackage(path)
    if not package.has(DEFAULT_SSD):
        raise UserError(f"{label}: not an SSP archive (no {DEFAULT_SSD})")
    return package
