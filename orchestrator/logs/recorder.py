"""MCAP recording of a run: an observer of the master (docs/log-format.md#mcap-logs).

One topic per instance, one message per communication point (``logs.layout``), the run as
``frictwin.run``, how it ended as ``frictwin.result`` (with a paced run's statistics), the
scenario as an attachment. Every batch is one chunk, written at once (``logs.log_file``: a
locked ``.part``; a run that did not complete goes beside an existing log). A log that cannot be
written stops the run: ``end`` raises ``OutputError`` saying where the samples are. With
``events=True`` every parameter change applied (``changed``) goes to ``/frictwin/events`` after
the batch holding it, the channel added with the first change.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from orchestrator.cosim.run.observers import Observer, Result, RunInfo
from orchestrator.cosim.timebase import NS
from orchestrator.logs import layout
from orchestrator.logs.log_file import LogFile, OutputError


def _seconds(ns: int | None) -> str:
    return f"{(ns or 0) / NS:.9g}"


class McapRecorder(Observer):
    """Records a run of the master (an observer). ``stale``: what to do with a ``.part`` left by
    a run that died ("refuse", or "replace" for runs that can simply be repeated). After the
    run ``where`` is the log's path (``None`` if nothing was written). ``encoding``: "json", or
    "cdr" for ROS 2 CDR channels where the signals allow (``LogFile``)."""

    def __init__(self, path: Path, stale: str = "refuse", events: bool = False, encoding: str = "json") -> None:
        self.path = Path(path)
        self.encoding = encoding
        self.stale = stale
        self.events = events
        self._due: list[tuple[int, bytes]] = []  # changes not written yet: (time, message)
        self.log: LogFile | None = None
        self.where: Path | None = None
        self._failure: tuple[str, int] | None = None  # (what went wrong, the time of the batch at hand)

    def begin(self, info: RunInfo) -> None:
        signals = info.system.signals()
        channels = [
            (inst, info.system.slaves[inst].model, signals[inst], [slot for _, slot in cols])
            for inst, cols in info.columns.items()
        ]
        s = info.scenario
        name = f"{s.path.stem if s.path else s.name}.toml"  # the scenario as TOML (also when read from SSP)
        self.log = LogFile(
            self.path,
            channels,
            {layout.RUN_METADATA: info.metadata},
            [(name, layout.SCENARIO_MEDIA_TYPE, s.text.encode())],
            getattr(info.system, "objects", None),
            stale=self.stale,
            encoding=self.encoding,
        )
        self.events_channel: int | None = None

    def crash_note(self) -> str:
        """Where the samples are if the process dies (the native guard prints it)."""
        part = self.log.part
        return f"the unfinished log {part} holds the samples up to the last flush ('frictwin logs recover {part}')"

    def samples(self, times_ns: np.ndarray, values: np.ndarray) -> None:
        try:
            self.log.write(times_ns, values)
            if self._due:
                self._write_events(int(times_ns[-1]))
        except OutputError as exc:
            self._failure = (str(exc), int(times_ns[-1]))
            raise

    def changed(self, change) -> None:
        """A parameter change the master applied (``cosim.controls.Change``); a refused one
        changed nothing and is not recorded."""
        if self.events and not change.error:
            self._due.append(
                (
                    change.t_ns,
                    layout.event_message(change.t_ns, change.name, change.old, change.new, change.received_ns),
                )
            )

    def _write_events(self, upto_ns: float) -> None:
        due = [e for e in self._due if e[0] <= upto_ns]
        if due:
            self._due = self._due[len(due) :]
            if self.events_channel is None:
                self.events_channel = self.log.add_channel(
                    layout.EVENTS_TOPIC, layout.EVENTS_SCHEMA_NAME, layout.events_schema()
                )
            self.log.write_messages(self.events_channel, [t for t, _ in due], [m for _, m in due])

    def end(self, result: Result) -> None:
        if self.log is None:
            return
        try:
            self._close(result)
        except OutputError as exc:
            cause, at = self._failure or (str(exc), None)
            stopped = f"; the run stopped at t={_seconds(at)} s" if at is not None else ""
            raise OutputError(
                f"{cause}{stopped}; the unfinished log {self.where} holds {self.log.rows} samples up "
                f"to t={_seconds(self.log.last_ns)} s (recover them with 'frictwin logs recover "
                f"{self.where}')"
            ) from None
        if self._failure is not None:
            cause, at = self._failure
            raise OutputError(
                f"{cause}; the run stopped at t={_seconds(at)} s: its log {self.where} holds "
                f"{self.log.rows} samples up to t={_seconds(self.log.last_ns)} s (status "
                f"{result.status})"
            )

    def abandon(self, result: Result) -> str | None:
        """Finish the log from another thread with what was written (the master gives up a run
        whose main thread is stuck); where it is, or None when there is no log."""
        if self.log is None:
            return None
        try:
            self._close(result)
        except OutputError as exc:
            return f"not finished: {exc}"
        return self.kept()

    def kept(self) -> str:
        """What the log holds and where it is, in words (after the run)."""
        if self.log is None:
            return "no log"
        text = f"{self.log.rows} samples up to t={_seconds(self.log.last_ns)} s in {self.where}"
        if self.where is not None and self.where != self.path:
            text += f" (beside the finished log {self.path}, which is left as it was)"
        return text

    def _close(self, result: Result) -> None:
        log = self.log
        if self._due:
            self._write_events(float("inf"))
        meta = layout.result_metadata(
            result.status, result.message, log.rows, repr((log.last_ns or 0) / NS), result.wall_seconds
        )
        meta.update(
            {key: f"{value:.9g}" if isinstance(value, float) else str(value) for key, value in result.timing.items()}
        )  # a paced run's statistics
        try:
            self.where = log.close(meta, complete=result.status.exit_code == 0)
        finally:
            self.where = log.where
