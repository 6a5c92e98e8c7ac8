"""Build native FMI 2.0 / 3.0 co-simulation FMUs from declarations, incrementally.

Each FMU holds its modelDescription, its documentation (documentation/index.html: what an
importer must do to reproduce our runs), its C sources (shared runtime plus the generated
model.c) and the binary for this platform, compiled with fmpy's CMake settings
(``fmpy.build.create_cmake_settings``) and the system cmake. An FMU whose inputs (sources,
model description, compiler flags, fmpy version) are unchanged is not rebuilt.
"""

from __future__ import annotations

import hashlib
import subprocess
import tempfile
import zipfile
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import fmpy
import fmpy.build

from components import all_components
from components.core import model_description
from components.core.codegen import generate
from components.core.declare import Component
from components.core.fmi import C_FLAGS, FMPY_SCHEMA_LOCK, c_header
from components.core.version import package_version

RUNTIME_FILES = {
    2: ["fw_runtime.h", "fw_runtime.c", "fw_state.c", "fw_integrators.c", "fw_model_exchange.c", "fw_fmi2.c"],
    3: ["fw_runtime.h", "fw_runtime.c", "fw_state.c", "fw_integrators.c", "fw_model_exchange.c", "fw_fmi3.c"],
}
#: generated next to the runtime: the tables it shares with the Python stepper
TABLES_HEADER = "fw_fmi.h"
VERSIONS = (2, 3)


class BuildError(RuntimeError):
    """A model could not be compiled; the message holds the compiler's last lines."""


@dataclass
class Built:
    path: Path
    rebuilt: bool


RUNTIME_DIR = Path(__file__).parent / "runtime"


def _runtime_source(name: str) -> str:
    return (RUNTIME_DIR / name).read_text()


def stage(component: Component, fmi: int, directory: Path) -> list[str]:
    """Write an unzipped source FMU into ``directory``; returns its source files."""
    gen = generate(component)
    sources_dir = directory / "sources"
    sources_dir.mkdir(parents=True)
    compiled = [f for f in RUNTIME_FILES[fmi] if f.endswith(".c")] + ["model.c"]
    for name in RUNTIME_FILES[fmi]:
        (sources_dir / name).write_text(_runtime_source(name))
    (sources_dir / TABLES_HEADER).write_text(c_header())
    (sources_dir / "model.c").write_text(gen.c_source())
    model_description.write(gen, fmi, package_version(), directory / "modelDescription.xml", compiled)
    (directory / "documentation").mkdir()
    (directory / "documentation" / "index.html").write_text(model_description.documentation(gen))
    if fmi == 3:
        model_description.write_build_description(gen, sources_dir / "buildDescription.xml", compiled, C_FLAGS)
    return compiled


def _fingerprint(directory: Path) -> str:
    h = hashlib.sha256(f"{C_FLAGS}|{fmpy.__version__}|{fmpy.platform}".encode())
    for path in sorted(directory.rglob("*")):
        if path.is_file():
            h.update(str(path.relative_to(directory)).encode())
            h.update(path.read_bytes())
    return h.hexdigest()


def compile_binary(directory: Path, build_dir: Path) -> None:
    """Compile the sources of an unzipped FMU into its binaries/ folder."""
    build_dir.mkdir(parents=True, exist_ok=True)
    with FMPY_SCHEMA_LOCK:  # fmpy validates the modelDescription: one at a time; the compiling is not
        fmpy.build.create_cmake_settings(
            directory,
            build_dir,
            cmake_options={
                "CMAKE_C_FLAGS:STRING": C_FLAGS,
                "CMAKE_C_STANDARD_LIBRARIES:STRING": "-lm",
            },
        )
    cmake_source = Path(fmpy.build.__file__).parent / "c-code"
    for command in (
        ["cmake", "-S", str(cmake_source), "-B", str(build_dir)],
        ["cmake", "--build", str(build_dir), "--target", "install", "--config", "Release"],
    ):
        result = subprocess.run(command, capture_output=True, text=True)
        if result.returncode != 0:
            tail = "\n".join((result.stdout + result.stderr).splitlines()[-25:])
            raise BuildError(f"{directory.name}: {' '.join(command[:2])} failed:\n{tail}")


def _zip(directory: Path, target: Path) -> None:
    tmp = target.with_suffix(".fmu.part")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
        for path in sorted(directory.rglob("*")):
            if path.is_file():  # fixed timestamps: the same sources give the same archive
                info = zipfile.ZipInfo(path.relative_to(directory).as_posix(), (1980, 1, 1, 0, 0, 0))
                info.compress_type = zipfile.ZIP_DEFLATED
                info.external_attr = 0o644 << 16
                zf.writestr(info, path.read_bytes())
    tmp.replace(target)


def build_all(
    out_dir: Path,
    force: bool = False,
    jobs: int = 2,
    progress: Callable[[Built], None] | None = None,
    components: list[Component] | None = None,
) -> list[Built]:
    """Build every component for FMI 2 and 3 into ``out_dir/fmi<v>/<Model>.fmu``.

    Sources are staged here (sympy is not thread-safe); only compilation runs in parallel.
    ``progress(built)`` is called after each FMU.
    """
    components = list(all_components().values()) if components is None else components
    with tempfile.TemporaryDirectory(prefix="frictwin-build-") as tmp:
        todo, results = [], []
        for component in components:
            for fmi in VERSIONS:
                target = out_dir / f"fmi{fmi}" / f"{component.name}.fmu"
                manifest = out_dir / ".build" / f"fmi{fmi}-{component.name}.sha256"
                staged = Path(tmp) / f"fmi{fmi}" / component.name
                stage(component, fmi, staged)
                fingerprint = _fingerprint(staged)
                fresh = target.exists() and manifest.exists() and manifest.read_text() == fingerprint
                if fresh and not force:
                    results.append(Built(target, False))
                    if progress:
                        progress(results[-1])
                else:
                    todo.append((staged, target, manifest, fingerprint))

        def compile_and_pack(job: tuple) -> Built:
            staged, target, manifest, fingerprint = job
            compile_binary(staged, staged.parent / f"{staged.name}-build")
            target.parent.mkdir(parents=True, exist_ok=True)
            _zip(staged, target)
            manifest.parent.mkdir(parents=True, exist_ok=True)
            manifest.write_text(fingerprint)
            return Built(target, True)

        with ThreadPoolExecutor(max_workers=jobs) as pool:
            for built in pool.map(compile_and_pack, todo):
                results.append(built)
                if progress:
                    progress(built)
    return results


def fmu_path(out_dir: Path, name: str, fmi: int) -> Path:
    """Where ``build_all`` puts the FMU of a model."""
    return out_dir / f"fmi{fmi}" / f"{name}.fmu"
