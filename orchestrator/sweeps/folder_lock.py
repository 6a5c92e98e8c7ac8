"""One sweep at a time in an output folder: ``DIR/.sweep.lock``, locked with ``flock`` and holding
its owner's pid.

The kernel drops the lock when its owner dies, however it dies, so a lock file whose lock is
free was left by a sweep that did not finish: it is taken over, with a note naming that process.
A held lock refuses the second sweep (or ``--resume``) in one line naming the owner.
"""

from __future__ import annotations

import fcntl
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from orchestrator.errors import UserError

NAME = ".sweep.lock"


def _owner(fd: int) -> str:
    try:
        return os.pread(fd, 64, 0).decode("ascii", "replace").strip()
    except OSError:
        return ""


def _running(pid: str) -> bool:
    try:
        os.kill(int(pid), 0)
    except (ValueError, ProcessLookupError):
        return False
    except PermissionError:
        return True
    return True


@contextmanager
def held(directory: Path) -> Iterator[str]:
    """Hold the folder's lock while the block runs; yields a note ('' or the dead owner taken over
    from). UserError when another process holds it."""
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / NAME
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            owner = _owner(fd)
            os.close(fd)
            raise UserError(
                f"{directory}: another sweep is writing into this folder (process {owner or '?'}, "
                f"{path}); wait for it to end or choose another -o"
            ) from None
        try:
            same = os.stat(path).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)  # its owner removed it as we opened it: lock the file there now
    previous = _owner(fd)
    note = ""
    if previous and previous != str(os.getpid()):
        state = "is no longer running" if not _running(previous) else "no longer holds it"
        note = f"{path}: taken over from process {previous}, which {state} (a sweep that did not finish)"
    os.ftruncate(fd, 0)
    os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
    try:
        yield note
    finally:
        try:
            os.unlink(path)
        finally:
            os.close(fd)
