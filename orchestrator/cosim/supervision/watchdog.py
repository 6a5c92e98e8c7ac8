"""The watchdog: a thread that ends a run its main thread cannot end (an FMU call that never returns).

Python runs signal handlers in the main thread between bytecodes, so while it sits in a C call
Ctrl-C and SIGTERM only set a flag; this thread waits on the ``signal.set_wakeup_fd`` pipe, which
CPython writes at once. If the run is still going ``grace`` seconds after a signal, or a call
outlasts ``step_timeout`` (polled on the ``CallMarker``), it calls ``give_up``: the master
finishes the logs up to the last flush and ends the process. The threads are made once and wait
idle between runs, since starting and waking one per run costs time a sweep's short runs notice.
"""

from __future__ import annotations

import os
import select
import signal
import threading
import time
from collections.abc import Callable

from orchestrator.cosim.status import RunStatus
from orchestrator.cosim.supervision.guard import CallMarker

GRACE_SECONDS = 2.0  # how long the main thread has to stop after Ctrl-C or SIGTERM
_STUCK = 0.1  # a second signal ends the run at once when one FMI call has been under way this long
RECORDING_GRACE = 30.0  # the grace while the main thread writes the log (slow, but not hung)
_STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
_WAKE = b"\0"  # what ``start`` writes for a run with a step timeout (no signal has number 0)


class Watchdog:
    """Watches one run; ``start`` in the thread that runs it, ``stop`` when it has ended."""

    def __init__(
        self,
        marker: CallMarker,
        give_up: Callable[[RunStatus, str], None],
        step_timeout: float | None = None,
        grace: float = GRACE_SECONDS,
    ) -> None:
        self.marker, self.give_up, self.step_timeout, self.grace = marker, give_up, step_timeout, grace
        self._watcher: _Watcher | None = None

    def start(self, signals: bool) -> None:
        """Start watching (``signals``: also Ctrl-C and SIGTERM; only from the main thread)."""
        if not signals and self.step_timeout is None:
            return
        with _POOL_LOCK:
            watcher = _IDLE.pop() if _IDLE else None
        self._watcher = watcher or _Watcher()
        self._watcher.watch(self, signals)

    def stop(self) -> None:
        """The run has ended: ``give_up`` is not called for it once this returns (or it was,
        and returned); the wakeup fd is given back."""
        watcher, self._watcher = self._watcher, None
        if watcher is None:
            return
        watcher.release()
        self.give_up = None  # the thread may hold this Watchdog until its next wake-up: not the master
        with _POOL_LOCK:
            if watcher.pid == os.getpid():
                _IDLE.append(watcher)


class _Watcher:
    """A thread with its pipe that watches one ``Watchdog``'s run at a time."""

    def __init__(self) -> None:
        r, w = os.pipe()
        os.set_blocking(r, False)
        os.set_blocking(w, False)
        self.r, self.w, self.pid = r, w, os.getpid()
        self._lock = threading.Condition()  # held to change the run watched, and to end it
        self._dog: Watchdog | None = None
        self._previous_fd: int | None = None
        threading.Thread(target=self._loop, name="frictwin-watchdog", daemon=True).start()

    def watch(self, dog: Watchdog, signals: bool) -> None:
        with self._lock:
            self._drain()  # what came before this run is not its signals
            if signals:
                self._previous_fd = signal.set_wakeup_fd(self.w, warn_on_full_buffer=False)
            self._dog = dog
            self._lock.notify()
        if dog.step_timeout is not None:  # the thread may sit in a select without timeout: let it poll
            self._wake()

    def release(self) -> None:
        """The thread is not woken (waking it per run costs a GIL hand-over): it sees the run gone
        at its next wake-up, a byte in the pipe or its next poll."""
        with self._lock:  # not while the thread decides to end the run (or ends it)
            self._dog = None
            if self._previous_fd is not None:
                signal.set_wakeup_fd(self._previous_fd)
                self._previous_fd = None

    def _wake(self) -> None:
        try:
            os.write(self.w, _WAKE)
        except OSError:
            pass

    def _drain(self) -> bytes:
        data = b""
        try:
            while chunk := os.read(self.r, 512):
                data += chunk
        except BlockingIOError:
            pass
        return data

    # -- the thread ---------------------------------------------------------------------

    def _loop(self) -> None:
        while True:
            with self._lock:
                while self._dog is None:
                    self._lock.wait()
                dog = self._dog
            self._watch(dog)

    def _watch(self, dog: Watchdog) -> None:
        """Watch ``dog``'s run until it is released: the bytes read while it is watched are its own."""
        marker = dog.marker
        first: float | None = None  # when the first stop signal came
        signals = 0
        seen, since = None, time.monotonic()  # the call under way at the last poll, and since when
        poll = None if dog.step_timeout is None else min(0.05, dog.step_timeout / 4)
        while True:
            select.select([self.r], [], [], poll if first is None else 0.05)
            with self._lock:
                if self._dog is not dog:
                    return
                count = sum(1 for b in self._drain() if b in _STOP_SIGNALS)
                if count and first is None:
                    first = time.monotonic()
                signals += count
                now = time.monotonic()
                current = (marker.current, marker.t_cell.value if marker.t_cell else 0.0)
                if current != seen:
                    seen, since = current, now
                stuck = now - since if marker.in_call(current[0]) else 0.0  # in one FMI call for so long
                grace = dog.grace if current[0] != marker.recording else max(dog.grace, RECORDING_GRACE)
                if first is not None and (now - first >= grace or (signals >= 2 and stuck >= _STUCK)):
                    dog.give_up(RunStatus.INTERRUPTED, _interrupted(dog, signals, now - first))
                    first, signals = None, 0  # the run was ending after all: watch on
                elif dog.step_timeout is not None and stuck >= dog.step_timeout:
                    dog.give_up(
                        RunStatus.ERROR,
                        f"{marker.describe(current[0])} did not return within the "
                        f"step timeout of {dog.step_timeout:g} s: the instance is hung",
                    )
                    seen = None


def _interrupted(dog: Watchdog, signals: int, waited: float) -> str:
    marker = dog.marker
    what = marker.describe()
    if marker.in_call(marker.current):
        when = "when a second signal came" if signals >= 2 else f"{dog.grace:g} s after the signal"
        return f"{what} had not returned {when}; the log ends at the last flush"
    when = "when a second signal came" if signals >= 2 else f"{waited:.1f} s after the signal"
    return f"the run had not stopped {when} ({what or 'between FMU calls'}); the log ends at the last flush"


_POOL_LOCK = threading.Lock()
_IDLE: list[_Watcher] = []  # watchers of this process waiting for a run


def _forget_after_fork() -> None:
    """A forked child has none of its parent's threads: it makes its own watchers."""
    global _POOL_LOCK
    _POOL_LOCK = threading.Lock()
    for watcher in _IDLE:
        for fd in (watcher.r, watcher.w):
            try:
                os.close(fd)
            except OSError:
                pass
    _IDLE.clear()


os.register_at_fork(after_in_child=_forget_after_fork)
