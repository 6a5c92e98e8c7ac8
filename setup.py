"""The wheel's build hook: setuptools' build_py, plus what an installed frictwin runs without a compiler.

Into the wheel's ``orchestrator/``: the FMUs built from the declarations
(``components.core.fmu_build.build_all``, incrementally in setuptools' build_temp), the native
libraries (``orchestrator.native.build``), the table FMU's runtime, the calibrations' generated
data and the shipped definitions of ``data/``, which ``orchestrator.paths`` then finds in
``orchestrator/shipped/``. An editable install (the checkout's ``make setup``) builds nothing here.
The wheel is tagged py3-none-manylinux for the newest glibc symbol its libraries use.
"""

import os
import platform
import re
import shutil
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

from setuptools import Distribution, setup
from setuptools.command.bdist_wheel import bdist_wheel
from setuptools.command.build_py import build_py

HERE = Path(__file__).resolve().parent
#: the shipped definitions: data/<folder>/ files matching these (docs, figures stay in the checkout)
DATA = {"scenarios": "*.toml", "studies": "*.toml", "sweeps": "*.toml", "calibrations": "*.toml", "foxglove": "*.json"}


class BuildPy(build_py):
    def run(self) -> None:
        super().run()
        if not self.editable_mode:
            ship(Path(self.build_lib) / "orchestrator", Path(self.get_finalized_command("build").build_temp))


def ship(package: Path, scratch: Path) -> None:
    """Build what the wheel carries into the built ``orchestrator`` package at ``package``."""
    sys.path.insert(0, str(HERE))  # the sources being built, not an installed frictwin
    from components.core.fmu_build import build_all
    from orchestrator import native, paths
    from orchestrator.interop.table_fmu import builder

    fmus = scratch / "fmus"
    print(f"frictwin: building the FMUs in {fmus}", flush=True)
    build_all(fmus, jobs=os.cpu_count() or 1)
    native.build(directory=package / "native" / "build")
    paths.FMU_DIR = fmus  # where the calibrations' data runs find them
    builder.CACHE = fmus / ".build" / "table"
    for fmi in (2, 3):
        builder.binary(fmi)
    _generate_data()

    shipped = package / "shipped"
    shutil.rmtree(shipped, ignore_errors=True)
    for folder, pattern in DATA.items():
        for source in sorted((HERE / "data" / folder).glob(pattern)):
            _copy(source, shipped / "data" / folder / source.name)
    for log in sorted((HERE / "data" / "calibrations" / "measured").glob("*.mcap")):
        _copy(log, shipped / "data" / "calibrations" / "measured" / log.name)
    for fmu in sorted(fmus.glob("fmi[23]/*.fmu")):
        _copy(fmu, shipped / "fmus" / fmu.parent.name / fmu.name)
    for library in sorted((fmus / ".build" / "table").glob("*/*.so")):
        _copy(library, shipped / "fmus" / ".build" / "table" / library.parent.name / library.name)


def _generate_data() -> None:
    """The synthetic measurements the shipped calibrations (and the twin-replay study) read."""
    from orchestrator.calibration import definition
    from orchestrator.studies.prepare import ensure_log

    for name in definition.SHIPPED.names():
        cal = definition.load(name)
        if cal.generate is not None and ensure_log(cal.generate, cal.data, "generate"):
            print(f"frictwin: generated {cal.data.relative_to(HERE)}", flush=True)


def _copy(source: Path, target: Path) -> None:
    target.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(source, target)


def glibc_needed(libraries: list[bytes]) -> tuple[int, int]:
    """The newest GLIBC_x.y symbol version the ELF files need (readelf -V), at least 2.17."""
    newest = (2, 17)
    for data in libraries:
        with tempfile.NamedTemporaryFile(suffix=".so") as tmp:
            tmp.write(data)
            tmp.flush()
            text = subprocess.run(["readelf", "-V", tmp.name], capture_output=True, text=True, check=True).stdout
        for major, minor in re.findall(r"Name: GLIBC_(\d+)\.(\d+)", text):
            newest = max(newest, (int(major), int(minor)))
    return newest


class Platform(Distribution):
    """Our libraries make the wheel a platform wheel (installed into platlib, not purelib)."""

    def has_ext_modules(self) -> bool:
        return True


class BdistWheel(bdist_wheel):
    """Tagged for every Python 3 (the libraries are loaded with ctypes: no CPython ABI) and the
    glibc the built libraries and FMU binaries need."""

    def get_tag(self) -> tuple[str, str, str]:
        built = Path(self.get_finalized_command("build").build_lib) / "orchestrator"
        elf = [path.read_bytes() for path in sorted(built.rglob("*.so"))]
        for fmu in sorted(built.rglob("*.fmu")):
            with zipfile.ZipFile(fmu) as zf:
                elf += [zf.read(n) for n in zf.namelist() if n.endswith(".so")]
        if not elf:  # an editable install's wheel, which carries none
            return super().get_tag()
        major, minor = glibc_needed(elf)
        return "py3", "none", f"manylinux_{major}_{minor}_{platform.machine()}"


setup(distclass=Platform, cmdclass={"build_py": BuildPy, "bdist_wheel": BdistWheel})
