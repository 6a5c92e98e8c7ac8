"""One content-addressed cache of unpacked FMUs, shared by every slave and every process.

An FMU is unpacked once, into ``<cache>/<sha256 of the FMU file>/`` (``cache_dir``), through a
temporary folder renamed into place, with a manifest of its files' sha256 (``MANIFEST``) checked
before every use (hashed once per process while their stat stays): a damaged entry is unpacked
again. The cache folder is created mode 0700 and refused unless it is this user's and writable
by nobody else (``trusted``). The instances of an FMU share its entry (one library); an FMU that
can be instantiated only once per process gets a copy ``<sha256>.2``, ... per further instance.
An FMU with sources but no binary for this platform is compiled into its entry once
(``fmi.compile``; ``COMPILE = False`` refuses it instead).
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import shutil
import stat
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
#: in each entry: {"fmu": the FMU file's sha256, "files": {path: sha256}} of every file unpacked or compiled
MANIFEST = ".frictwin-manifest.json"

_STALE_SECONDS = 3600  # an unpacking folder this old was left by a killed process
_lock = threading.Lock()
_in_use: dict[str, int] = {}  # the folders this process's instances use, and how many use each
#: a file changed this long before it was checked is not checked again while its stat stays the
#: same: a later change gets a newer ctime, even on filesystems with 1 s or 2 s timestamps
SETTLE_NS = 2_000_000_000
_INTACT: dict[str, tuple[str, list[str], list[tuple]]] = {}  # entry -> (key, its files, their stat)
_KEYS: dict[str, tuple[tuple, str]] = {}  # FMU file -> (its stat, sha256) after check_archive


def cache_dir() -> Path:
    """Where unpacked FMUs are kept: ``$FRICTWIN_CACHE``, else ``fmus/`` in the per-user cache
    folder (platformdirs: ``$XDG_CACHE_HOME/frictwin``, default ``~/.cache/frictwin``). Created
    mode 0700 when missing; UserError unless ``trusted``."""
    if os.environ.get("FRICTWIN_CACHE"):
        folder = Path(os.environ["FRICTWIN_CACHE"]).absolute()
    else:
        folder = _default(os.environ.get("XDG_CACHE_HOME"), os.environ.get("HOME"))
    if not folder.exists():
        try:
            if not os.environ.get("FRICTWIN_CACHE"):
                _mkdir(folder.parent)  # frictwin's own folder in the user's cache: private too
            _mkdir(folder)
        except OSError as exc:
            raise UserError(
                f"{folder}: cannot create the FMU cache ({exc.strerror}); set FRICTWIN_CACHE to a writable folder"
            ) from None
    problem = trusted(folder)
    if problem:
        raise UserError(f"{folder}: refusing the FMU cache: {problem} (set FRICTWIN_CACHE to a folder of your own)")
    return folder


@functools.lru_cache(maxsize=8)
def _default(xdg_cache_home: str | None, home: str | None) -> Path:
    """The default cache folder for these environment variables (platformdirs reads them)."""
    import platformdirs

    return Path(platformdirs.user_cache_dir("frictwin", appauthor=False)).absolute() / "fmus"


def _mkdir(folder: Path) -> None:
    folder.parent.mkdir(parents=True, exist_ok=True)
    try:
        os.mkdir(folder, 0o700)
    except FileExistsError:
        return
    os.chmod(folder, 0o700)  # whatever the umask


def trusted(folder: Path) -> str:
    """Why no FMU may be loaded from ``folder`` ('' when it may): it must be a folder owned by
    this user and writable by nobody else, inside folders that nobody else can rename it out of
    (owned by this user or root, and not writable by others unless sticky, as /tmp)."""
    me = os.geteuid()
    try:
        st = os.stat(folder)
    except OSError as exc:
        return f"cannot read it ({exc.strerror})"
    if not stat.S_ISDIR(st.st_mode):
        return "it is not a folder"
    if st.st_uid != me:
        return f"it belongs to uid {st.st_uid}, not to you (uid {me})"
    if st.st_mode & 0o022:
        return (
            f"it is writable by {'others' if st.st_mode & 0o002 else 'its group'} (mode {stat.S_IMODE(st.st_mode):o})"
        )
    parent = os.path.realpath(folder)
    while parent != (parent := os.path.dirname(parent)):
        ps = os.stat(parent)
        if ps.st_uid not in (me, 0):
            return f"{parent} belongs to uid {ps.st_uid}, who could replace it"
        if ps.st_mode & 0o022 and not ps.st_mode & stat.S_ISVTX:
            return f"{parent} is writable by others (mode {stat.S_IMODE(ps.st_mode):o}), who could replace it"
    return ""


def digest(path: Path) -> str:
    """The sha256 of a file, read in blocks."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _write_manifest(folder: Path, key: str) -> None:
    files = {
        p.relative_to(folder).as_posix(): digest(p)
        for p in sorted(folder.rglob("*"))
        if p.is_file() and not p.is_symlink() and p.name != MANIFEST
    }
    (folder / MANIFEST).write_text(json.dumps({"fmu": key, "files": files}, indent=0))


def _signature(st: os.stat_result) -> tuple:
    return st.st_dev, st.st_ino, st.st_mode, st.st_size, st.st_mtime_ns, st.st_ctime_ns


def _settled(signatures, since_ns: int) -> bool:
    """Every file last changed ``SETTLE_NS`` before ``since_ns``: a later change gets a newer ctime."""
    return all(sig[5] < since_ns - SETTLE_NS for sig in signatures)


def intact(folder: Path, key: str) -> bool:
    """True when ``folder`` is a complete entry of the FMU whose sha256 is ``key``: its manifest
    names that FMU and every file it lists is there, a regular file with that content. Checked
    once per process while its manifest and files keep their inode, size, mtime and ctime."""
    folder = os.fspath(folder)
    known = _INTACT.get(folder)
    if known is not None and known[0] == key:
        try:
            if [_signature(os.lstat(p)) for p in known[1]] == known[2]:
                return True
        except OSError:
            pass
    _INTACT.pop(folder, None)
    since = time.time_ns()
    try:
        paths = [os.path.join(folder, MANIFEST)]
        signatures = [_signature(os.lstat(paths[0]))]
        with open(paths[0], "rb") as f:
            manifest = json.loads(f.read())
        if manifest.get("fmu") != key or not isinstance(manifest.get("files"), dict):
            return False
        for name, sha in manifest["files"].items():
            paths.append(path := os.path.join(folder, name))
            st = os.lstat(path)
            signatures.append(_signature(st))
            if not stat.S_ISREG(st.st_mode) or digest(path) != sha:
                return False
    except (OSError, ValueError, AttributeError, TypeError):
        return False
    if _settled(signatures, since):
        _INTACT[folder] = (key, paths, signatures)
    return True


def _key(path: Path) -> str:
    """The sha256 of an FMU file after ``check_archive``, once per process while the file keeps
    its inode, size, mtime and ctime."""
    name = os.path.abspath(path)
    try:
        st = os.stat(name)
    except OSError:
        st = None
    known = _KEYS.get(name)
    if st is not None and known is not None and known[0] == _signature(st):
        return known[1]
    _KEYS.pop(name, None)
    since = time.time_ns()
    check_archive(path)
    key = digest(path)
    if st is not None and _settled([_signature(st)], since):
        _KEYS[name] = (_signature(st), key)
    return key


def unpack(path: Path, own_copy: bool = False) -> tuple[Path, Callable[[], None]]:
    """The unpacked folder of an FMU (unpacked now if it is not in the cache yet) and the
    function that hands it back when the instance is freed. The instances of one FMU share its
    folder, so its library is loaded once; ``own_copy`` (an FMU that can be instantiated only
    once per process) gives the instance a copy no other instance uses, and so its own library."""
    path = Path(path)
    key = _key(path)
    with _lock:
        n = 1
        while own_copy and _in_use.get(name := key if n == 1 else f"{key}.{n}"):
            n += 1
        name = key if n == 1 else f"{key}.{n}"
        _in_use[name] = _in_use.get(name, 0) + 1

    def release() -> None:
        with _lock:
            if _in_use.get(name, 0) > 1:
                _in_use[name] -= 1
            else:
                _in_use.pop(name, None)

    try:
        root = cache_dir()
        folder = root / name
        if not intact(folder, key):
            _unpack(path, folder, key, root / key if name != key else None)
    except BaseException:
        release()
        raise
    return folder, release


def _unpack(path: Path, folder: Path, key: str, first: Path | None = None) -> None:
    """Unpack (or copy the intact entry ``first`` of the same FMU), compile what it lacks, write the
    manifest, and rename into place (replacing a damaged entry there)."""
    root = folder.parent
    try:
        _clean(root)
        tmp = Path(tempfile.mkdtemp(prefix=f".{folder.name}.", suffix=".unpacking", dir=root))
    except OSError as exc:
        raise UserError(
            f"{root}: cannot unpack FMUs into the cache ({exc.strerror}); set FRICTWIN_CACHE to a writable folder"
        ) from None
    try:
        if first is not None and intact(first, key):
            shutil.copytree(first, tmp, symlinks=True, dirs_exist_ok=True)
        else:
            with zipfile.ZipFile(path) as zf:
                zf.extractall(tmp)
            _provide(path, tmp, root)
            _write_manifest(tmp, key)
        if os.path.lexists(folder):
            if intact(folder, key):  # another process's, placed meanwhile
                return
            # damaged, or unpacked before entries had manifests: renamed away first (a library
            # loaded from it stays mapped), then deleted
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
