"""Ctrl-C and SIGTERM of the command line (``CommandLine``): the first ends the command with
KeyboardInterrupt (exit 130); every later one is ignored until the process exits. So is the
repeat of one a run's handler took (the master's, which calls ``taken`` and gives this one back
when the run has ended). Ignored means SIG_IGN: it lasts through the interpreter's shutdown,
which sets a Python handler back to SIG_DFL, so that a late Ctrl-C would kill the process.
"""

from __future__ import annotations

import signal

_STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
_TAKEN = [False]  # a run of this command stopped for a signal: its repeats end nothing more


def taken() -> None:
    """A run's own handler took Ctrl-C or SIGTERM (a signal handler may call it)."""
    _TAKEN[0] = True


class CommandLine:
    """The handler of both signals from its making (in the main thread) to ``end``; one that
    is ignored already (``CMD &`` in a shell without job control) stays ignored."""

    def __init__(self) -> None:
        self.ended = False
        _TAKEN[0] = False
        for sig in _STOP_SIGNALS:
            if signal.getsignal(sig) in (signal.default_int_handler, signal.SIG_DFL):
                signal.signal(sig, self)

    def __call__(self, signum: int, frame: object) -> None:
        if self.ended:
            return
        self.end()
        if not _TAKEN[0]:
            raise KeyboardInterrupt

    def end(self) -> None:
        """The command has ended: both signals ignored until the process exits."""
        self.ended = True  # first: ``signal.signal`` runs the handlers of the signals pending
        for sig in _STOP_SIGNALS:
            signal.signal(sig, signal.SIG_IGN)
