"""The files commands read and write, checked before anything is read or written.

An input is a regular file of at most a given size, opened without blocking (a FIFO never hangs a
command) and read through a stream that stops at that size (a file that grows while it is read).
An output is a regular file or nothing yet: a folder, a FIFO, a device, a socket or an empty name
is refused in one line, so a log is never renamed over a device node; an output folder is a
folder or nothing yet. A scratch folder in the temporary folder carries its process's id, so
what a killed process left there is removed by the next one that makes such a folder.
"""

from __future__ import annotations

import contextlib
import io
import os
import shutil
import stat
import tempfile
from collections.abc import Iterator
from pathlib import Path

from orchestrator.errors import UserError

_KINDS = (
    (stat.S_ISDIR, "a folder"),
    (stat.S_ISFIFO, "a FIFO (named pipe)"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
    (stat.S_ISSOCK, "a socket"),
)


def kind(mode: int) -> str:
    """What a file of this ``st_mode`` is, in words ("a regular file", "a FIFO (named pipe)")."""
    return next((name for test, name in _KINDS if test(mode)), "a regular file" if stat.S_ISREG(mode) else "no file")


def size_text(n: int) -> str:
    return f"{n / 2**30:.1f} GiB" if n >= 2**30 else f"{n / 2**20:.1f} MiB" if n >= 2**20 else f"{n:,} bytes"


class _Bounded(io.RawIOBase):
    """A file descriptor read up to ``limit`` bytes: reading more is a UserError."""

    def __init__(self, fd: int, limit: int, label: str) -> None:
        self.fd, self.limit, self.label, self.count = fd, limit, label, 0

    def readable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return True

    def seek(self, offset: int, whence: int = os.SEEK_SET) -> int:
        self.count = os.lseek(self.fd, offset, whence)
        return self.count

    def tell(self) -> int:
        return self.count

    def readinto(self, buffer) -> int:
        n = os.readv(self.fd, [buffer])
        self.count += n
        if self.count > self.limit:
            raise UserError(f"{self.label}: grew beyond {size_text(self.limit)} while it was read; refused")
        return n

    def close(self) -> None:
        if not self.closed:
            os.close(self.fd)
        super().close()


def open_input(path: Path | str, what: str, limit: int, where: str = "") -> io.BufferedReader:
    """The regular file ``path`` open for reading (binary, buffered); UserError, prefixed with
    ``where``, for a missing or unreadable file, anything but a regular file, or more than
    ``limit`` bytes (``what`` names it in the message: "an input table")."""
    label = f"{where}: {path}" if where else str(path)
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except FileNotFoundError:
        raise UserError(f"{label}: no such file") from None
    except IsADirectoryError:
        raise UserError(f"{label}: is a folder, not a regular file") from None
    except OSError as exc:
        try:
            mode = os.stat(path).st_mode
        except OSError:
            mode = stat.S_IFREG
        if not stat.S_ISREG(mode):  # a socket: ENXIO
            raise UserError(f"{label}: is {kind(mode)}, not a regular file") from None
        raise UserError(f"{label}: cannot read ({exc.strerror or exc})") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise UserError(f"{label}: is {kind(st.st_mode)}, not a regular file")
        if st.st_size > limit:
            raise UserError(
                f"{label}: {size_text(st.st_size)}, more than the {size_text(limit)} frictwin reads as {what}; refused"
            )
        os.set_blocking(fd, True)
    except BaseException:
        os.close(fd)
        raise
    return io.BufferedReader(_Bounded(fd, limit, label), 1 << 16)


def _existing(path: Path) -> int | None:
    try:
        return os.stat(path).st_mode
    except (FileNotFoundError, NotADirectoryError):
        return None
    except OSError as exc:
        raise UserError(f"{path}: cannot check the output ({exc.strerror or exc})") from None


def output_file(value: str | os.PathLike | None, option: str = "-o", what: str = "file") -> Path | None:
    """The output file ``value`` (None: the command's default), checked: a regular file or
    nothing yet; UserError naming ``option`` for an empty name, a folder, a FIFO, a device."""
    if value is None:
        return None
    label = f"{option} {value}" if option else str(value)
    if str(value) == "":
        raise UserError(f'{option} "": an empty name; give the {what} to write')
    mode = _existing(Path(value))
    if mode is not None and not stat.S_ISREG(mode):
        raise UserError(f"{label}: is {kind(mode)}, not a {what} (frictwin writes regular files only)")
    return Path(value)


def output_folder(value: str | os.PathLike | None, option: str = "-o") -> Path | None:
    """The output folder ``value`` (None: the command's default), checked: a folder or nothing
    yet; UserError naming ``option`` for an empty name or anything else."""
    if value is None:
        return None
    if str(value) == "":
        raise UserError(f'{option} "": an empty name; give the folder to write into')
    mode = _existing(Path(value))
    if mode is not None and not stat.S_ISDIR(mode):
        raise UserError(f"{option} {value}: is {kind(mode)}, not a folder")
    return Path(value)


def alive(pid: int) -> bool:
    """Whether a process ``pid`` runs (one of another user's counts; a zombie does not)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:
        return True
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            return f.read().rpartition(b")")[2].split()[0] != b"Z"
    except (OSError, IndexError):
        return True


def scratch_folder(prefix: str) -> Path:
    """A new folder ``frictwin-<prefix>.<pid>.<random>`` in the temporary folder, made after
    removing every such folder that a process now gone left (ours only, never a link)."""
    top = Path(tempfile.gettempdir())
    for stale in top.glob("frictwin-*.*.*"):
        parts = stale.name.split(".")
        with contextlib.suppress(OSError):
            st = stale.lstat()
            if len(parts) == 3 and parts[1].isdigit() and stat.S_ISDIR(st.st_mode) and st.st_uid == os.geteuid():
                if not alive(int(parts[1])):
                    shutil.rmtree(stale, ignore_errors=True)
    return Path(tempfile.mkdtemp(prefix=f"frictwin-{prefix}.{os.getpid()}.", dir=top))


@contextlib.contextmanager
def scratch(prefix: str) -> Iterator[Path]:
    """A ``scratch_folder`` removed when the block ends."""
    folder = scratch_folder(prefix)
    try:
        yield folder
    finally:
        shutil.rmtree(folder, ignore_errors=True)
