"""frictwin's native libraries: one CMake project (``CMakeLists.txt``), one build, one loader.

``build`` compiles them into ``build/`` when their sources changed (``make native``, in a
checkout ``frictwin build``; a wheel's build hook prebuilds them there); ``load`` opens one by
path and checks its interface version. Each library's Python binding lives in its room: the
crash guard and the FMI logger (``cosim.supervision.guard``), the stepping kernel
(``cosim.run.kernel``), the record layout (``logs.messages``), the study metrics' loops
(``studies.native``). Without a built library each room falls back to Python.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

NATIVE_DIR = Path(__file__).parent
BUILD_DIR = NATIVE_DIR / "build"
GUARD_LIBRARY = BUILD_DIR / "libfrictwin_guard.so"  # the crash guard and the FMI logger
KERNEL_LIBRARY = BUILD_DIR / "libfrictwin_kernel.so"  # the stepping kernel
RECORDS_LIBRARY = BUILD_DIR / "libfrictwin_records.so"  # the record layout
METRICS_LIBRARY = BUILD_DIR / "libfrictwin_metrics.so"  # the study metrics' loops
_STAMP = "libfrictwin_guard.sha256"
_LIBRARIES = (GUARD_LIBRARY, KERNEL_LIBRARY, RECORDS_LIBRARY, METRICS_LIBRARY)
_SOURCES = ("guard.c", "fmi_logger.c", "kernel.c", "records.c", "metrics.c", "CMakeLists.txt")


class BuildError(RuntimeError):
    """The native libraries could not be compiled; the message holds the compiler's last lines."""


def _fingerprint() -> str:
    h = hashlib.sha256()
    for name in _SOURCES:
        h.update(name.encode() + b"\0" + (NATIVE_DIR / name).read_bytes())
    return h.hexdigest()


def build(force: bool = False, directory: Path = BUILD_DIR) -> bool:
    """Compile the native libraries with CMake into ``directory`` unless they are up to date there;
    True if they were (re)built. Each is replaced atomically, so running processes keep the one
    they loaded."""
    fingerprint, stamp = _fingerprint(), directory / _STAMP
    libraries = [directory / library.name for library in _LIBRARIES]
    if not force and all(p.exists() for p in (*libraries, stamp)) and stamp.read_text() == fingerprint:
        return False
    directory.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="cmake-", dir=directory) as tmp:
        for command in (
            ["cmake", "-S", str(NATIVE_DIR), "-B", tmp, "-DCMAKE_BUILD_TYPE=Release"],
            ["cmake", "--build", tmp, "--config", "Release"],
        ):
            try:
                done = subprocess.run(command, capture_output=True, text=True)
            except FileNotFoundError:
                raise BuildError("the native libraries need cmake, which is not installed") from None
            if done.returncode != 0:
                tail = "\n".join((done.stdout + done.stderr).splitlines()[-25:])
                raise BuildError(f"native libraries: {' '.join(command[:2])} failed:\n{tail}")
        for library in libraries:
            fresh = directory / f".{library.name}.{os.getpid()}"
            shutil.copyfile(Path(tmp) / library.name, fresh)
            os.replace(fresh, library)
    stamp.write_text(fingerprint)
    return True


def load(library: Path, version: int) -> ctypes.CDLL | None:
    """One of the native libraries, or None when it is not built, cannot be loaded or is not of
    ``version`` (its ``frictwin_<name>_version()``, libfrictwin_<name>.so)."""
    name = library.stem.removeprefix("libfrictwin_")
    try:
        lib = ctypes.CDLL(str(library))
        return lib if getattr(lib, f"frictwin_{name}_version")() == version else None
    except (OSError, AttributeError):
        return None
