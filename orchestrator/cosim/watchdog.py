"""The watchdog: a thread that ends a run its main thread cannot end (an FMU call that never returns).

Python runs signal handlers in the main thread, between bytecodes: while the main thread sits
in a C call that never returns, Ctrl-C and SIGTERM only set a flag nobody reads. CPython's
C-level handler also writes the signal's number to the ``signal.set_wakeup_fd`` pipe at once,
which this thread waits on. After a signal the main thread normally stops at the next step
boundary and finishes its log within milliseconds; if the run is still going ``grace`` seconds
after the first signal (30 s while it writes the log; at a second signal, when one FMI call has
been under way for 0.1 s),
the watchdog calls ``give_up`` with status ``interrupted``: the master finishes the logs with
the samples up to the last flush and ends the process.

With a ``step_timeout`` it also polls the ``CallMarker``: an FMI call that is still under way
(the same label at the same step time) after ``step_timeout`` seconds is declared hung and
``give_up`` is called with status ``error``, naming the instance, the call and the time.
"""

from __future__ import annotations

import os
import select
import signal
import threading
import time
from collections.abc import Callable

from orchestrator.cosim.guard import CallMarker
from orchestrator.cosim.status import RunStatus

GRACE_SECONDS = 2.0  # how long the main thread has to stop after Ctrl-C or SIGTERM
_STUCK = 0.1  # a second signal ends the run at once when one FMI call has been under way this long
RECORDING_GRACE = 30.0  # the grace while the main thread writes the log (slow, but not hung)
_STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
_WAKE = b"\0"  # what ``stop`` writes (no signal has number 0)


class Watchdog:
    """Watches one run; ``start`` in the thread that runs it, ``stop`` when it has ended."""

    def __init__(self, marker: CallMarker, give_up: Callable[[RunStatus, str], None],
                 step_timeout: float | None = None, grace: float = GRACE_SECONDS) -> None:
        self.marker, self.give_up, self.step_timeout, self.grace = marker, give_up, step_timeout, grace
        self._thread: threading.Thread | None = None
        self._pipe: tuple[int, int] | None = None
        self._previous_fd: int | None = None
        self._done = threading.Event()

    def start(self, signals: bool) -> None:
        """Start watching (``signals``: also Ctrl-C and SIGTERM; only from the main thread)."""
        if not signals and self.step_timeout is None:
            return
        r, w = os.pipe()
        os.set_blocking(r, False)
        os.set_blocking(w, False)
        self._pipe = (r, w)
        if signals:
            self._previous_fd = signal.set_wakeup_fd(w, warn_on_full_buffer=False)
        self._thread = threading.Thread(target=self._watch, name="frictwin-watchdog", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """The run has ended: stop the thread, give the wakeup fd back."""
        if self._pipe is None:
            return
        self._done.set()
        try:
            os.write(self._pipe[1], _WAKE)
        except OSError:
            pass
        if self._thread is not None:
            self._thread.join(timeout=5)
        if self._previous_fd is not None:
            signal.set_wakeup_fd(self._previous_fd)
            self._previous_fd = None
        for fd in self._pipe:
            os.close(fd)
        self._pipe = None

    # -- the thread ---------------------------------------------------------------------

    def _watch(self) -> None:
        first: float | None = None  # when the first stop signal came
        signals = 0
        seen, since = None, time.monotonic()  # the call under way at the last poll, and since when
        poll = None if self.step_timeout is None else min(0.05, self.step_timeout / 4)
        while not self._done.is_set():
            ready, _, _ = select.select([self._pipe[0]], [], [], poll if first is None else 0.05)
            if ready:
                try:
                    data = os.read(self._pipe[0], 512)
                except BlockingIOError:
                    data = b""
                count = sum(1 for b in data if b in _STOP_SIGNALS)
                if count and first is None:
                    first = time.monotonic()
                signals += count
            if self._done.is_set():
                return
            now = time.monotonic()
            current = (self.marker.current, self.marker.t_cell.value if self.marker.t_cell else 0.0)
            if current != seen:
                seen, since = current, now
            stuck = now - since if self.marker.in_call(current[0]) else 0.0  # in one FMI call for so long
            grace = self.grace if current[0] != self.marker.recording else max(self.grace, RECORDING_GRACE)
            if first is not None and (now - first >= grace or (signals >= 2 and stuck >= _STUCK)):
                self._end(RunStatus.INTERRUPTED, self._interrupted(signals, now - first))
                first, signals = None, 0  # the run was ending after all: watch on
            elif self.step_timeout is not None and stuck >= self.step_timeout:
                self._end(RunStatus.ERROR, f"{self.marker.describe(current[0])} did not return within the "
                                           f"step timeout of {self.step_timeout:g} s: the instance is hung")
                seen = None

    def _interrupted(self, signals: int, waited: float) -> str:
        what = self.marker.describe()
        if self.marker.in_call(self.marker.current):
            when = "when a second signal came" if signals >= 2 else f"{self.grace:g} s after the signal"
            return f"{what} had not returned {when}; the log ends at the last flush"
        when = "when a second signal came" if signals >= 2 else f"{waited:.1f} s after the signal"
        return f"the run had not stopped {when} ({what or 'between FMU calls'}); the log ends at the last flush"

    def _end(self, status: RunStatus, message: str) -> None:
        """``give_up`` ends the process, or returns when the run turned out to be ending by itself."""
        if not self._done.is_set():
            self.give_up(status, message)
