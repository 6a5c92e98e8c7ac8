"""The states a run and an FMI call end in, as enums instead of strings and magic numbers."""

from __future__ import annotations

from enum import IntEnum, StrEnum


class RunStatus(StrEnum):
    """How a run ended; the value is what ``frictwin.result`` records."""

    COMPLETED = "completed"  # reached its stop time
    TERMINATED = "terminated"  # an FMU asked to stop; not an error
    DIVERGED = "diverged"  # a non-finite value or a failing integrator
    ERROR = "error"  # an FMU returned an error status
    INTERRUPTED = "interrupted"  # Ctrl-C or SIGTERM

    @property
    def exit_code(self) -> int:
        """The command line's exit code for a run that ended so."""
        return {RunStatus.COMPLETED: 0, RunStatus.TERMINATED: 0, RunStatus.INTERRUPTED: 130}.get(self, 1)


class FmiStatus(IntEnum):
    """fmi2Status / fmi3Status (the same numbers in both versions)."""

    OK = 0
    WARNING = 1
    DISCARD = 2
    ERROR = 3
    FATAL = 4
    PENDING = 5  # FMI 2 asynchronous doStep only


#: calls returning more than this failed
LAST_SUCCESS = FmiStatus.WARNING
