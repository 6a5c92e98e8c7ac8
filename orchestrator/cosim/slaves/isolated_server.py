"""The child process of an isolated instance: one FMU slave of ours served over two pipes.

Started by ``isolated.IsolatedSlave`` as ``python -m orchestrator.cosim.slaves.isolated_server
R W`` (the fds it reads requests from and writes replies to); the frames are ``isolated``'s. It
dies with its parent (PR_SET_PDEATHSIG), ignores Ctrl-C and SIGTERM (the parent stops the run),
writes no core file, and exits when the request pipe closes.
"""

from __future__ import annotations

import ctypes
import os
import pickle
import signal
import struct
import sys

from orchestrator.cosim.slaves.isolated import (
    CALL,
    GET,
    HEADER,
    SET,
    STEP,
    STOP_FLAG,
    TGET,
    TSET,
    UPDATE,
    read_frame,
)
from orchestrator.cosim.status import LAST_SUCCESS

_PR_SET_PDEATHSIG = 1
_LENGTH, _FRAME = struct.Struct("<I"), struct.Struct("<IiB")  # a frame's length; length and HEADER
_HANDLE, _TIMES = struct.Struct("<I"), struct.Struct("<dd")  # a bound call's handle; a step's t and h
_FORWARDED = ("instantiate", "start", "exit_initialization", "stop_requested", "end_run")


def _detach() -> None:
    """Die with the parent, leave Ctrl-C and SIGTERM to it (it stops the run), write no core file."""
    import resource

    try:
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
    except (OSError, AttributeError):
        pass
    if os.getppid() == 1:
        sys.exit(0)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_CORE, (0, 0))


class Server:
    """The slave and its bound calls by handle; ``serve`` answers until the pipe closes."""

    def __init__(self, r: int, w: int) -> None:
        self.r, self.w = r, w
        self.slave = None
        self.calls: list[tuple] = []  # handle -> (f, args, buffer, bytes or elements)
        self.step: tuple | None = None  # (f, args, t cell, h cell, stop flag)
        self.seen = (0, False, False)  # (messages sent, diverged, terminated) as the parent knows them

    def _update(self) -> bytes:
        """The slave's news since the last reply (messages, divergence, termination), or b""."""
        s = self.slave
        now = (len(s.messages), s.diverged, s.terminated)
        if now == self.seen:
            return b""
        sent = self.seen[0] if now[0] >= self.seen[0] else 0
        self.seen = now
        return pickle.dumps((s.messages[sent:], s.diverged, s.terminated, s.terminated_at, s.worst))

    def _send(self, status: int, payload: bytes = b"", flag: int = 0) -> None:
        update = self._update() if self.slave is not None else b""
        if update:
            flag |= UPDATE
        data = _FRAME.pack(HEADER.size + len(payload) + len(update), status, flag) + payload + update
        while data:
            data = data[os.write(self.w, data) :]

    def serve(self) -> None:
        rbuf = bytearray(1 << 16)
        view = memoryview(rbuf)
        handlers = {CALL: self._call, GET: self._get, SET: self._set, STEP: self._step, TGET: self._typed}
        handlers[TSET] = self._typed
        while True:
            got = os.readv(self.r, [rbuf])
            if got >= 4 and _LENGTH.unpack_from(rbuf)[0] + 4 == got:
                body = view[4:got]
            else:  # in pieces, or longer than the buffer
                body = read_frame(self.r, bytes(view[:got]))
                if body is None:
                    return
            if handlers[body[0]](body):
                return

    def _step(self, body) -> None:
        f, args, t, h, flag = self.step
        t.value, h.value = _TIMES.unpack_from(body, 1)
        if (status := f(*args)) > LAST_SUCCESS:
            self.slave.note_status(status)
        self._send(status, b"", STOP_FLAG if flag is not None and flag.value else 0)

    def _get(self, body) -> None:
        f, args, buf, n = self.calls[_HANDLE.unpack_from(body, 1)[0]]
        if (status := f(*args)) > LAST_SUCCESS:
            self.slave.note_status(status)
        self._send(status, ctypes.string_at(buf, n))

    def _set(self, body) -> None:
        f, args, buf, n = self.calls[_HANDLE.unpack_from(body, 1)[0]]
        ctypes.memmove(buf, bytes(body[5:]), n)
        if (status := f(*args)) > LAST_SUCCESS:
            self.slave.note_status(status)
        self._send(status)

    def _typed(self, body) -> None:
        f, args, buf, n = self.calls[_HANDLE.unpack_from(body, 1)[0]]
        setter = body[0] == TSET
        if setter:
            for i, value in enumerate(pickle.loads(body[5:])):  # noqa: S301 - from our own parent
                buf[i] = value
        if (status := f(*args)) > LAST_SUCCESS:
            self.slave.note_status(status)
        values = [buf[i] for i in range(n)] if not setter and status <= LAST_SUCCESS else []
        self._send(status, b"" if setter else pickle.dumps(values))

    def _call(self, body) -> bool:
        """A call by name (``do_<name>``); True after ``close`` (the server ends)."""
        name, args = pickle.loads(body[1:])  # noqa: S301 - from our own parent
        try:
            result = (True, getattr(self, f"do_{name}")(*args))
        except Exception as exc:  # noqa: BLE001 - every failure goes back to the parent
            result = (False, _error(exc))
        self._send(0, pickle.dumps(result))
        return name == "close"

    # -- the calls the parent makes by name ---------------------------------------------

    def do_open(self, name: str, path: str, where: str, fmi_version, options: dict) -> dict:
        from pathlib import Path

        from orchestrator.cosim.slaves.loading import open_fmu

        s = self.slave = open_fmu(name, Path(path), where, fmi_version, **options)
        return {
            "variables": s.variables,
            "model": s.model,
            "path": s.path,
            "token": s.token,
            "kind": s.kind,
            "interface": s.interface,
            "tolerance": s.tolerance,
            "initialized_to_read": s.initialized_to_read,
            "FUNCTIONS": getattr(s, "FUNCTIONS", {}),
            "notes": list(getattr(s, "notes", ())),
            "validation": getattr(s, "validation", None),
            "described": s.describe(),
        }

    def do_configure(self, values: dict) -> None:
        from orchestrator.cosim.fmi.variables import resolve_shapes

        self.slave.configure(values)
        resolve_shapes(self.slave.variables, values, f"instances.{self.slave.name}")

    def _bind(self, entry: tuple) -> int:
        self.calls.append(entry)
        return len(self.calls) - 1

    def do_getter(self, names: list[str], n: int) -> int:
        buf = (ctypes.c_double * max(1, n))()
        return self._bind((*self.slave.getter(names, buf), buf, 8 * n))

    def do_setter(self, names: list[str], n: int) -> int:
        buf = (ctypes.c_double * max(1, n))()
        return self._bind((*self.slave.setter(names, buf), buf, 8 * n))

    def do_typed(self, vtype: str, names: list[str], n: int, setter: bool) -> int:
        buf = self.slave.buffer(vtype, n)
        bind = self.slave.typed_setter if setter else self.slave.typed_getter
        return self._bind((*bind(vtype, names, buf), buf, n))

    def do_stepper(self) -> bool:
        t, h = ctypes.c_double(), ctypes.c_double()
        f, args = self.slave.stepper(t, h)
        self.step = (f, args, t, h, self.slave.stop_flag)
        return self.slave.stop_flag is not None

    def do_reset(self) -> None:
        self.slave.reset()
        self.calls.clear()
        self.seen = (0, False, False)

    def do_close(self) -> None:
        self.slave.close()

    def __getattr__(self, name: str):
        """do_instantiate, do_start, ...: the slave's own method."""
        if name.startswith("do_") and name[3:] in _FORWARDED:
            return getattr(self.slave, name[3:])
        raise AttributeError(name)


def _error(exc: Exception) -> tuple[str, str, bool]:
    """(kind, message, diverged) of an exception, for the parent to raise again."""
    from orchestrator.cosim.slaves.base import SlaveError
    from orchestrator.errors import UserError

    kind = "user" if isinstance(exc, UserError) else "slave" if isinstance(exc, SlaveError) else "other"
    message = str(exc) if kind != "other" else f"{type(exc).__name__}: {exc}"
    return kind, message, bool(getattr(exc, "diverged", False))


def main() -> None:
    r, w = int(sys.argv[1]), int(sys.argv[2])
    _detach()
    Server(r, w).serve()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)  # the slave is closed: nothing left that the interpreter's teardown would do


if __name__ == "__main__":
    main()
