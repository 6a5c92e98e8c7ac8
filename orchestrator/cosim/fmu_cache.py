"""One content-addressed cache of unpacked FMUs, shared by every slave and every process.

An FMU is unpacked once, into ``<cache>/<sha256 of the FMU file>/``, where ``<cache>`` is
``$FRICTWIN_CACHE``, else ``$XDG_CACHE_HOME/frictwin/fmus``, else ``~/.cache/frictwin/fmus``.
It is unpacked into a temporary folder inside the cache and renamed into place, so a folder
under its final name is always complete, whatever process was killed while unpacking, and
concurrent processes agree on one copy (the first rename wins). Nothing is left in /tmp, and
a crash or a kill leaves nothing to clean.

A process that runs two instances of one FMU at the same time gets a second copy,
``<sha256>.2``, ... (``unpack`` hands out copies no other instance of this process uses): an
FMU's library is loaded once per path, and two instances must not share its global state, as
they did not when every instance unpacked its own copy.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import tempfile
import threading
import time
import zipfile
from collections.abc import Callable
from pathlib import Path

from orchestrator.cosim.fmu import check_archive
from orchestrator.errors import UserError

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
        if not folder.is_dir():
            _unpack(path, folder)
    except BaseException:
        release()
        raise
    return folder, release


def _unpack(path: Path, folder: Path) -> None:
    root = folder.parent
    try:
        root.mkdir(parents=True, exist_ok=True)
        _clean(root)
        tmp = Path(tempfile.mkdtemp(prefix=f".{folder.name}.", suffix=".unpacking", dir=root))
    except OSError as exc:
        raise UserError(f"{root}: cannot unpack FMUs into the cache ({exc.strerror}); set FRICTWIN_CACHE "
                        f"to a writable folder") from None
    try:
        with zipfile.ZipFile(path) as zf:
            zf.extractall(tmp)
        try:
            os.rename(tmp, folder)
        except OSError:
            if not folder.is_dir():  # not another process's copy: a real failure
                raise
    except (OSError, zipfile.BadZipFile) as exc:
        raise UserError(f"{path}: cannot be unpacked into {root} ({getattr(exc, 'strerror', None) or exc})") from None
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _clean(root: Path) -> None:
    """Remove unpacking folders of processes killed long ago."""
    now = time.time()
    for entry in root.glob(".*.unpacking"):
        try:
            if now - entry.stat().st_mtime > _STALE_SECONDS:
                shutil.rmtree(entry, ignore_errors=True)
        except OSError:
            pass
