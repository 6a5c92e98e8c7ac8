"""The binary of an FMU that ships C sources but no binary for this platform, compiled here.

20-sim exports and many SSPs' FMUs ship C sources and Windows binaries only. ``missing`` names
the libraries an unpacked FMU lacks here; ``compile_into`` builds them from the sources its
modelDescription lists with fmpy's CMake project and settings (plus 20-sim's ``defines.def`` and
``includes.txt``), run here so the compiler's last error line is the message, without the
schema check, one library per interface. The FMU cache calls it on a folder just unpacked.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import tempfile
from pathlib import Path

from orchestrator.errors import UserError

_INTERFACES = ("CoSimulation", "ModelExchange", "ScheduledExecution")


def platform_dir(major: int) -> str:
    """The binaries/ folder of this platform for an FMI major version (FMI 3.0 names it by a tuple)."""
    import fmpy

    return fmpy.platform if major < 3 else fmpy.platform_tuple


def identifiers(folder: Path) -> tuple[int, list[str]]:
    """The FMI major version and the modelIdentifiers of an unpacked FMU's interfaces, read from the
    head of its modelDescription only (the interfaces come before the variables); (0, []) when it
    cannot be read (the reading that follows reports that)."""
    from lxml import etree

    found: list[str] = []
    root = None
    try:
        for _, element in etree.iterparse(
            str(folder / "modelDescription.xml"), events=("start",), resolve_entities=False, no_network=True
        ):
            if root is None:
                root = element
                major = int((element.get("fmiVersion") or "0").split(".")[0] or 0)
                if major == 1:
                    return 1, [element.get("modelIdentifier")] if element.get("modelIdentifier") else []
                continue
            if element.getparent() is not root:
                continue
            if element.tag not in _INTERFACES:
                break
            if element.get("modelIdentifier") and element.get("modelIdentifier") not in found:
                found.append(element.get("modelIdentifier"))
    except (etree.XMLSyntaxError, OSError, ValueError):
        return 0, []
    return (major if root is not None else 0), found


def missing(folder: Path) -> tuple[int, list[str]]:
    """The FMI major version and the modelIdentifiers whose library for this platform the unpacked FMU lacks."""
    import fmpy

    major, ids = identifiers(folder)
    if not major:
        return 0, []
    where = folder / "binaries" / platform_dir(major)
    return major, [i for i in ids if not (where / f"{i}{fmpy.sharedLibraryExtension}").is_file()]


def platforms(folder: Path) -> list[str]:
    """The binaries/ subfolders of an unpacked FMU that hold a file."""
    binaries = folder / "binaries"
    if not binaries.is_dir():
        return []
    return sorted(d.name for d in binaries.iterdir() if d.is_dir() and any(p.is_file() for p in d.rglob("*")))


def has_sources(folder: Path) -> bool:
    sources = folder / "sources"
    return sources.is_dir() and any(p.is_file() for p in sources.rglob("*"))


def lacking(path: Path, folder: Path, major: int, ids: list[str]) -> str:
    """Why the FMU at ``path`` (unpacked in ``folder``) cannot run here: what it lacks, what it has."""
    import fmpy

    plat = platform_dir(major)
    libs = ", ".join(f"binaries/{plat}/{i}{fmpy.sharedLibraryExtension}" for i in ids)
    has = [p if p != plat else f"{p} (other file names)" for p in platforms(folder)]
    others = f"binaries for {', '.join(has)}" if has else "no binaries"
    return f"{path} has no binary for {plat} (no {libs}; it has {others})"


def compile_into(path: Path, folder: Path, major: int, ids: list[str], scratch: Path) -> None:
    """Compile the libraries ``ids`` of the FMU unpacked in ``folder`` from its sources into its
    binaries/ folder, building in a temporary folder under ``scratch``; UserError naming the FMU
    and the compiler's last error line when it cannot."""
    from fmpy import read_model_description

    if major not in (2, 3):
        raise UserError(
            f"{lacking(path, folder, major, ids)}; it has sources, but frictwin compiles the sources "
            f"of FMI 2.0 and 3.0 FMUs only"
        )
    try:
        md = read_model_description(str(folder), validate=False)
    except Exception as exc:  # noqa: BLE001 - fmpy raises plain Exceptions for a bad buildDescription
        raise UserError(f"{path}: cannot read what to compile ({' '.join(str(exc).split())})") from None
    if shutil.which("cmake") is None:
        raise UserError(
            f"{lacking(path, folder, major, ids)}; compiling its sources needs cmake, which is not installed"
        )
    for identifier in ids:
        config = next((c for c in md.buildConfigurations if c.modelIdentifier == identifier), None)
        if config is None and len(md.buildConfigurations) == 1:
            config = md.buildConfigurations[0]
        if config is None or not any(s.sourceFiles for s in config.sourceFileSets):
            lists = "<SourceFiles> in modelDescription.xml" if major == 2 else "sources/buildDescription.xml"
            raise UserError(
                f"{lacking(path, folder, major, ids)}; it has sources, but no {lists} lists the files "
                f"to compile for {identifier}"
            )
        build = Path(tempfile.mkdtemp(prefix=f".{folder.name}.build.", suffix=".unpacking", dir=scratch))
        try:
            _write_settings(build / "CMakeCache.txt", folder, config, identifier, platform_dir(major))
            _cmake(path, build, folder)
        finally:
            shutil.rmtree(build, ignore_errors=True)


def _write_settings(cache: Path, folder: Path, config, identifier: str, plat: str) -> None:
    """The CMake cache fmpy's ``create_cmake_settings`` writes, for one build configuration (every
    source file set of it, with its include directories) and one identifier."""
    sources = folder / "sources"
    files, includes, definitions, options = [], [sources.as_posix()], [], {}
    for s in config.sourceFileSets:
        files += [(sources / f).as_posix() for f in s.sourceFiles]
        includes += [(sources / d).as_posix() for d in s.includeDirectories]
        definitions += [d.name if d.value is None else f"{d.name}={d.value}" for d in s.preprocessorDefinitions]
        standard = re.fullmatch(r"C(\+\+)?(\d+)", s.language or "")
        if standard:
            number = {"89": "90"}.get(standard.group(2), standard.group(2))
            options[f"CMAKE_{'CXX' if standard.group(1) else 'C'}_STANDARD"] = number
    for name, into, make in (
        ("defines.def", definitions, str),
        ("includes.txt", includes, lambda d: (sources / d).as_posix()),
    ):
        if (sources / name).is_file():  # 20-sim's: its definitions (NO_FUNCTION_PREFIX) and include folders
            into += [
                make(line.strip()) for line in (sources / name).read_text(errors="replace").splitlines() if line.strip()
            ]
    lines = [
        "CMAKE_BUILD_TYPE:STRING=Release",
        f"FMI_MODEL_IDENTIFIER:STRING={identifier}",
        f"FMI_INCLUDE_DIRS:STRING={';'.join(includes)}",
        f"FMI_SOURCES:STRING={';'.join(files)}",
        f"FMI_DEFINITIONS:STRING={';'.join(definitions)}",
        f"FMI_TARGET_DIR:STRING={(folder / 'binaries' / plat).as_posix()}",
        "FMI_ALL_WARNINGS:BOOL=OFF",
        "CMAKE_C_STANDARD_LIBRARIES:STRING=-lm",
        *(f"{k}={v}" for k, v in options.items()),
    ]
    cache.write_text("\n".join(lines) + "\n")


def _cmake(path: Path, build: Path, folder: Path) -> None:
    import fmpy.build

    project = Path(fmpy.build.__file__).parent / "c-code"
    for command in (
        ["cmake", "-S", str(project), "-B", str(build)],
        [
            "cmake",
            "--build",
            str(build),
            "--target",
            "install",
            "--config",
            "Release",
            "--parallel",
            str(os.cpu_count() or 1),
        ],
    ):
        done = subprocess.run(command, capture_output=True, text=True, stdin=subprocess.DEVNULL)
        if done.returncode != 0:
            line = last_error(done.stdout + done.stderr).replace(f"{folder.as_posix()}/", "")
            raise UserError(f"{path}: compiling its sources failed: {line}")


def last_error(output: str) -> str:
    """The compiler's (or CMake's) last error line of a build's output, else its last line."""
    lines = [" ".join(line.split()) for line in output.splitlines() if line.strip()]
    for pattern in (r"(fatal )?error:", r"CMake Error|undefined reference", r"\berror\b"):
        found = [line for line in lines if re.search(pattern, line, re.IGNORECASE) and not line.startswith("make")]
        if found:
            return found[-1][:400]
    return lines[-1][:400] if lines else "no output"
