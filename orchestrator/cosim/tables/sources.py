"""Where input tables come from beyond CSV files: the reader of MCAP logs, installed from outside.

``cosim`` may not import the ``logs`` room, which builds on it; ``orchestrator/__init__`` (run
before any module of the package) installs ``orchestrator.logs.reader`` here, so every table
instance reads logs the one way the rest of frictwin does. No imports: ``import orchestrator``
stays light.
"""

from __future__ import annotations

from collections.abc import Callable

#: f(path, topic) -> one topic of an MCAP log, as ``orchestrator.logs.reader.Topic`` (``name``,
#: ``times_ns``, ``fields``, ``specs``, ``schema``); UserError for an unreadable log or no such topic
_LOG_READER: list[Callable] = []


def register_log_reader(reader: Callable) -> None:
    """Install the function that reads one topic of an MCAP log."""
    _LOG_READER[:] = [reader]


def log_reader() -> Callable | None:
    return _LOG_READER[0] if _LOG_READER else None
