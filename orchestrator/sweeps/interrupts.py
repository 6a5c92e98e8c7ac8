"""Ctrl-C and SIGTERM of a sweep: the first one ends it, the rows so far kept.

Both are caught also when the sweep was started with SIGINT ignored (``CMD &`` in a shell without
job control), and while the local cluster starts (``installed``). The first raises
KeyboardInterrupt in the main thread, or, while a row is written or the cluster starts
(``held``), as soon as that is done; later ones are noted and ignored, so that
the cluster's shutdown is not cut short and leaves no worker behind.
"""

from __future__ import annotations

import _thread
import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager

SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Interrupts:
    """The sweep's handler of SIGINT and SIGTERM (``installed``)."""

    def __init__(self) -> None:
        self.count = 0  # signals received
        self._held = 0
        self._pending = False
        self._ignoring = False

    def _handle(self, signum, frame) -> None:
        self.count += 1
        if self.count > 1 or self._ignoring:
            return
        if self._held:
            self._pending = True
            return
        raise KeyboardInterrupt

    @contextmanager
    def installed(self) -> Iterator[None]:
        """From the start of the command: SIGINT and SIGTERM blocked in this thread, and so in every
        thread started later (numpy's, Dask's, the watchdog's; none may run before, so ``-q``
        imports no numpy), and taken by one of ours (``sigwait``), which hands them to the main
        thread; SIGINT ignored meanwhile, which the cluster's worker processes keep, so a
        terminal's Ctrl-C to the process group is ours alone, also while the cluster starts."""
        mask = signal.pthread_sigmask(signal.SIG_BLOCK, SIGNALS)
        previous = {signal.SIGINT: signal.signal(signal.SIGINT, signal.SIG_IGN)}
        previous[signal.SIGTERM] = signal.signal(signal.SIGTERM, self._handle)
        threading.Thread(target=_forward, name="frictwin-sweep-signals", daemon=True).start()
        try:
            yield
        finally:
            for sig, handler in previous.items():
                signal.signal(sig, handler)
            signal.pthread_sigmask(signal.SIG_SETMASK, mask)

    @contextmanager
    def held(self) -> Iterator[None]:
        """The first signal, should it come in the block, raised when the block has ended."""
        self._held += 1
        try:
            yield
        finally:
            self._held -= 1
        self.check()

    def check(self) -> None:
        """KeyboardInterrupt if a signal came while held."""
        if self._pending and not self._held:
            self._pending = False
            raise KeyboardInterrupt

    def ignore(self) -> None:
        """Signals from now on change nothing (the sweep is ending)."""
        self._ignoring, self._pending = True, False


def _forward() -> None:
    """Each SIGINT or SIGTERM as a SIGTERM to the main thread's handler (``Interrupts._handle``, or
    the master's while a probe runs)."""
    while True:
        signal.sigwait(SIGNALS)
        _thread.interrupt_main(signal.SIGTERM)
