"""An FMU in a child process (``process = "isolated"``): a crash, exit() or hang there fails the run.

``IsolatedSlave`` starts ``isolated_server``, which opens the FMU with our own slave classes
(``loading.open_fmu``), and forwards every call over two pipes: a frame is a little-endian u32
length and a body; a request body starts with its op, a reply's with ``HEADER`` (status, flags).
Float64 gets and sets carry raw doubles, so the bits are those of the FMU in process. When the
child dies, or does not answer within ``call_timeout`` (the run's step timeout, less a margin),
the call returns fmiFatal with one message naming how, and the master ends the run as an error.
The stepping kernel does not cover these instances: their runs take the Python loop.
"""

from __future__ import annotations

import ctypes
import io
import os
import pickle
import select
import signal
import struct
import subprocess
import sys
from pathlib import Path

from orchestrator.cosim.slaves.base import FmiState, Slave, SlaveError
from orchestrator.cosim.slaves.values import Buffer
from orchestrator.cosim.status import FmiStatus
from orchestrator.errors import UserError

CALL, GET, SET, STEP, TGET, TSET = range(6)  # request ops
HEADER = struct.Struct("<iB")  # a reply: the status, flags (STOP_FLAG, UPDATE)
STOP_FLAG, UPDATE = 1, 2  # the FMI 3.0 stop flag is set; a pickled update ends the reply
#: the part of the step timeout the parent waits for a reply before it kills the child, so the
#: run ends with its log finished before the watchdog gives up on it
TIMEOUT_SHARE = 0.8
_LENGTH = struct.Struct("<I")
_ROOT = Path(__file__).resolve().parents[3]  # the folder holding the orchestrator package


def read_frame(fd: int, data: bytes = b"") -> bytes | None:
    """The next frame's body from ``fd`` (``data``: its start, read already), None at end of file."""
    while len(data) < 4:
        more = os.read(fd, 1 << 16)
        if not more:
            return None
        data += more
    n = _LENGTH.unpack_from(data)[0] + 4
    while len(data) < n:
        more = os.read(fd, n - len(data))
        if not more:
            return None
        data += more
    return data[4:]


class _Gone(Exception):
    """The child died or hung; the message says which."""


class IsolatedSlave(Slave):
    """The slave ``open_fmu`` would make, in a child process; the variables are the child's."""

    isolated = True
    call_timeout: float | None = None  # seconds a reply may take (``Master`` sets the step timeout)

    def __init__(
        self,
        name: str,
        path: Path,
        where: str,
        fmi_version: int | None = None,
        interface: str | None = None,
        tolerance: float | None = None,
        validate: bool = True,
    ) -> None:
        super().__init__(name)
        self.path = str(path)
        self._dead = ""  # how the child ended, once it has
        self._proc: subprocess.Popen | None = None
        self.state = FmiState.LOADED
        self._start()
        options = {k: v for k, v in (("interface", interface), ("tolerance", tolerance)) if v is not None}
        try:
            info = self._call("open", name, str(path), where, fmi_version, {**options, "validate": validate})
        except BaseException:
            self._stop()
            raise
        self.FUNCTIONS = info.pop("FUNCTIONS")
        self._described = info.pop("described")
        if info["validation"] is None:
            del info["validation"]
        for key, value in info.items():
            setattr(self, key, value)

    # -- the child ----------------------------------------------------------------------

    def _start(self) -> None:
        req_r, self._w = os.pipe()
        self._r, rep_w = os.pipe()
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join(p for p in (str(_ROOT), env.get("PYTHONPATH", "")) if p)
        try:
            self._proc = subprocess.Popen(
                [sys.executable, "-m", "orchestrator.cosim.slaves.isolated_server", str(req_r), str(rep_w)],
                stdin=subprocess.DEVNULL,
                stdout=sys.__stderr__.fileno() if sys.__stderr__ else subprocess.DEVNULL,
                pass_fds=(req_r, rep_w),
                env=env,
            )
        finally:
            os.close(req_r)
            os.close(rep_w)
        self._rbuf = (ctypes.c_char * (1 << 16))()
        self._raddr = ctypes.addressof(self._rbuf)

    def _how(self) -> str:
        """How the child ended (it has, or is killed now)."""
        proc = self._proc
        try:
            code = proc.wait(timeout=2.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            code = proc.wait()
        if code < 0:
            try:
                return f"died of {signal.Signals(-code).name}"
            except ValueError:
                return f"died of signal {-code}"
        return f"ended with exit({code})"

    def _gone(self, why: str = "") -> int:
        """The child is gone (or hung: ``why``): one message, fmiFatal from now on."""
        if not self._dead:
            if why:
                self._proc.kill()
                self._proc.wait()
            self._dead = why or self._how()
            self.messages.append(f"its isolated process {self._dead}")
            self.worst = int(FmiStatus.FATAL)
            self._close_pipes()
        return FmiStatus.FATAL

    def _close_pipes(self) -> None:
        for fd in (self._w, self._r):
            try:
                os.close(fd)
            except OSError:
                pass
        self._w = self._r = -1

    def _send(self, data: bytes) -> None:
        try:
            while data:
                data = data[os.write(self._w, data) :]
        except OSError:
            raise _Gone() from None

    def _reply(self) -> int:
        """Read one reply into ``_rbuf``; its length. _Gone when the child died or hung."""
        r, rbuf = self._r, self._rbuf
        if self.call_timeout is not None and not select.select([r], [], [], self.call_timeout)[0]:
            raise _Gone(f"did not answer within {self.call_timeout:g} s (hung) and was killed")
        try:
            got = os.readv(r, [rbuf])
            if got < 4 or (n := _LENGTH.unpack_from(rbuf)[0] + 4) > got:
                return self._rest(got)
        except OSError:
            raise _Gone() from None
        return n

    def _rest(self, got: int) -> int:
        """The slow end of ``_reply``: a reply in pieces, or larger than the buffer."""
        data = bytes(self._rbuf[:got])
        while len(data) < 4 or len(data) < _LENGTH.unpack_from(data)[0] + 4:
            more = os.read(self._r, 1 << 16)
            if not more:
                raise _Gone()
            data += more
        if len(data) > len(self._rbuf):
            self._rbuf = (ctypes.c_char * len(data))()
            self._raddr = ctypes.addressof(self._rbuf)
        ctypes.memmove(self._rbuf, data, len(data))
        return len(data)

    def _load(self, start: int, n: int) -> tuple[object, int]:
        """The object pickled in the reply from ``start``, and where its pickle ends."""
        f = io.BytesIO(self._rbuf[start:n])
        return pickle.load(f), start + f.tell()

    def _news(self, start: int, n: int) -> None:
        """Apply the update in the reply's bytes from ``start`` to ``n``."""
        messages, self.diverged, self.terminated, self.terminated_at, worst = pickle.loads(self._rbuf[start:n])
        self.messages.extend(messages)
        self.worst = max(self.worst, worst)

    def _call(self, name: str, *args):
        """Call ``do_<name>`` in the child; its result, or its exception raised again here."""
        if self._dead:
            raise SlaveError(f"instance '{self.name}': its isolated process {self._dead}")
        body = bytes([CALL]) + pickle.dumps((name, args))
        try:
            self._send(_LENGTH.pack(len(body)) + body)
            n = self._reply()
        except _Gone as exc:
            self._gone(str(exc))
            raise SlaveError(f"instance '{self.name}': its isolated process {self._dead}") from None
        flags = HEADER.unpack_from(self._rbuf, 4)[1]
        (ok, result), end = self._load(4 + HEADER.size, n)
        if flags & UPDATE:
            self._news(end, n)
        if ok:
            return result
        kind, message, diverged = result
        if kind == "user":
            raise UserError(message)
        raise SlaveError(message, diverged=diverged)

    def _stop(self) -> None:
        """End the child: the pipes closed, it exits (killed if it does not within a second)."""
        if self._proc is None:
            return
        self._close_pipes()
        try:
            self._proc.wait(timeout=1.0)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            self._proc.wait()
        self._proc = None

    # -- the per-step calls -------------------------------------------------------------

    def _exchange(self, request: bytes, out, nbytes: int) -> int:
        """One get (``out`` the bus view to fill, ``nbytes`` long) or set (``out`` None)."""
        try:
            self._send(request)
            n = self._reply()
        except _Gone as exc:
            return self._gone(str(exc))
        status, flags = HEADER.unpack_from(self._rbuf, 4)
        if out is not None:
            ctypes.memmove(out, self._raddr + 4 + HEADER.size, nbytes)
        if flags & UPDATE:
            self._news(4 + HEADER.size + nbytes, n)
        return status

    def getter(self, names, out):
        handle = self._call("getter", names, len(out))
        body = struct.pack("<BI", GET, handle)
        return self._exchange, (_LENGTH.pack(len(body)) + body, out, 8 * len(out))

    def setter(self, names, values):
        handle = self._call("setter", names, len(values))
        nbytes = 8 * len(values)
        head = _LENGTH.pack(5 + nbytes) + struct.pack("<BI", SET, handle)
        addr = ctypes.addressof(values)

        def put() -> int:
            return self._exchange(head + ctypes.string_at(addr, nbytes), None, 0)

        return put, ()

    def stepper(self, t, h):
        if self._call("stepper"):
            self.stop_flag = ctypes.c_bool()
        head, pack = _LENGTH.pack(17) + bytes([STEP]), struct.Struct("<dd").pack

        def step() -> int:
            status = self._exchange(head + pack(t.value, h.value), None, 0)
            if self.stop_flag is not None:
                self.stop_flag.value = bool(self._rbuf[8][0] & STOP_FLAG) and not self._dead
            return status

        return step, ()

    def buffer(self, vtype: str, n: int) -> Buffer:
        return Buffer(None, n)

    def _typed(self, vtype: str, names: list[str], buf: Buffer, setter: bool):
        handle = self._call("typed", vtype, names, len(buf), setter)
        op = TSET if setter else TGET
        values = buf.array

        def call() -> int:
            body = struct.pack("<BI", op, handle) + (pickle.dumps(values) if setter else b"")
            try:
                self._send(_LENGTH.pack(len(body)) + body)
                n = self._reply()
            except _Gone as exc:
                return self._gone(str(exc))
            status, flags = HEADER.unpack_from(self._rbuf, 4)
            end = 4 + HEADER.size
            if not setter:
                got, end = self._load(end, n)
                values[: len(got)] = got
            if flags & UPDATE:
                self._news(end, n)
            return status

        return call, ()

    def typed_getter(self, vtype, names, buf):
        return self._typed(vtype, names, buf, False)

    def typed_setter(self, vtype, names, buf):
        return self._typed(vtype, names, buf, True)

    # -- the rest of the slave interface, forwarded ------------------------------------

    def describe(self) -> dict[str, str]:
        return {**self._described, "process": "isolated"}

    def instantiate(self) -> None:
        self._call("instantiate")
        self.state = FmiState.INSTANTIATED

    def configure(self, values: dict[str, object]) -> None:
        self._call("configure", values)

    def start(self, start_time: float, parameters: dict[str, object]) -> None:
        self._call("start", start_time, parameters)
        self.state = FmiState.INITIALIZING

    def exit_initialization(self) -> None:
        self._call("exit_initialization")
        self.state = FmiState.RUNNING

    def stop_requested(self) -> float | None:
        if self._dead:
            return None
        return self._call("stop_requested")

    def reset(self) -> None:
        self._call("reset")
        self._forget()
        self.terminated, self.terminated_at = False, None
        self.__dict__.pop("stop_flag", None)

    def end_run(self) -> None:
        if not self._dead:
            try:
                self._call("end_run")
            except Exception:  # noqa: BLE001 - never raises
                pass

    def close(self) -> None:
        if self._proc is not None and not self._dead:
            try:
                self._call("close")
            except Exception:  # noqa: BLE001 - never raises
                pass
        self._stop()
        self.state = FmiState.LOADED
