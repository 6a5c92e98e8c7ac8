"""One content-addressed cache of unpacked FMUs, shared by every slave and every process.

An FMU is unpacked once, into ``<cache>/<sha256 of the FMU file>/`` (``cache_dir``), through a
temporary folder renamed into place, so a folder under its final name is always complete and
concurrent processes agree on one copy. Two instances of one FMU in one process get copies
``<sha256>.2``, ... (a library is loaded once per path; instances must not share its globals).
An FMU with sources but no binary for this platform is compiled into its entry once
(``fmi.compile``; ``COMPILE = False`` refuses it instead).
"""

from __future__ import annotations

import hashlib
import os
import shutil
import sys
import tempfile
import threading
import time
import zipfile
from collections.abc import Callable
from pathlib import Path

from orchestrator.cosim.fmi import compile as fmu_compile
from orchestrator.cosim.fmi.model_description import check_archive
from orchestrator.errors import UserError

#: compile FMUs that have sources but no binary for this platform (False: refuse them; --no-compile)
COMPILE = True

_STALE_SECONDS = 3600  # an unpacking folder this old was left by a killed process
_lock = threading.Lock()
_in_use: set[str] = set()  # copies this process's instances use


def cache_dir() -> Path:
    """Where unpacked FMUs are kept."""
    if os.environ.get("FRICTWIN_CACHE"):
        return Path(os.environ["FRICTWIN_CACHE"])
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "frictwin" / "fmus"


def digest(path: Path) -> str:
    """The sha256 of a file, read in blocks."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def unpack(path: Path) -> tuple[Path, Callable[[], None]]:
    """The unpacked folder of an FMU (unpacked now if it is not in the cache yet) and the
    function that hands it back when the instance is freed."""
    path = Path(path)
    check_archive(path)
    key = digest(path)
    with _lock:
        n = 1
        while (name := key if n == 1 else f"{key}.{n}") in _in_use:
            n += 1
        _in_use.add(name)

    def release() -> None:
        with _lock:
            _in_use.discard(name)

    try:
        folder = cache_dir() / name
        if not folder.is_dir() or fmu_compile.missing(folder)[1]:
            _unpack(path, folder, cache_dir() / key if name != key else None)
    except BaseException:
        release()
        raise
    return folder, release


def _unpack(path: Path, folder: Path, first: Path | None = None) -> None:
    """Unpack (or copy the complete entry ``first`` of the same FMU), compile what it lacks, and
    rename into place."""
    root = folder.parent
    try:
        root.mkdir(parents=True, exist_ok=True)
        _clean(root)
        tmp = Path(tempfile.mkdtemp(prefix=f".{folder.name}.", suffix=".unpacking", dir=root))
    except OSError as exc:
        raise UserError(
            f"{root}: cannot unpack FMUs into the cache ({exc.strerror}); set FRICTWIN_CACHE to a writable folder"
        ) from None
    try:
        if first is not None and first.is_dir() and not fmu_compile.missing(first)[1]:
            shutil.copytree(first, tmp, symlinks=True, dirs_exist_ok=True)
        else:
            with zipfile.ZipFile(path) as zf:
                zf.extractall(tmp)
            _provide(path, tmp, root)
        if folder.is_dir() and fmu_compile.missing(folder)[1]:  # an old entry without its binary
            # (never another process's complete entry: it may be loading from it right now)
            aside = tempfile.mkdtemp(prefix=f".{folder.name}.", suffix=".unpacking", dir=root)
            os.rename(folder, os.path.join(aside, "old"))
            shutil.rmtree(aside, ignore_errors=True)
        try:
            os.rename(tmp, folder)
        except OSError:
            if not folder.is_dir():  # not another process's copy: a real failure
                raise
    except (OSError, zipfile.BadZipFile) as exc:
        raise UserError(f"{path}: cannot be unpacked into {root} ({getattr(exc, 'strerror', None) or exc})") from None
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _provide(path: Path, tmp: Path, root: Path) -> None:
    """The binary an unpacked FMU lacks for this platform, compiled from its sources (and said on
    stderr), or UserError: no sources, or ``COMPILE`` False."""
    major, ids = fmu_compile.missing(tmp)
    if not ids:
        return
    if not fmu_compile.has_sources(tmp):
        raise UserError(f"{fmu_compile.lacking(path, tmp, major, ids)} and no sources to compile one")
    if not COMPILE:
        raise UserError(
            f"{fmu_compile.lacking(path, tmp, major, ids)}; it has sources for this platform, which "
            f"--no-compile forbids compiling"
        )
    start = time.perf_counter()
    fmu_compile.compile_into(path, tmp, major, ids, root)
    print(
        f"frictwin: note: {path} has no binary for {fmu_compile.platform_dir(major)}: compiled from its sources "
        f"into the FMU cache in {time.perf_counter() - start:.1f} s (the FMU file is unchanged)",
        file=sys.stderr,
        flush=True,
    )


def _clean(root: Path) -> None:
    """Remove unpacking folders of processes killed long ago."""
    now = time.time()
    for entry in root.glob(".*.unpacking"):
        try:
            if now - entry.stat().st_mtime > _STALE_SECONDS:
                shutil.rmtree(entry, ignore_errors=True)
        except OSError:
            pass
