"""MCAP recording of a run: an observer of the master (docs/log-layout.md#mcap-logs).

One topic per instance with recorded signals, one message per communication point, every FMI
type in its JSON form (``orchestrator.logs.layout``),
the run's description as ``frictwin.run``, how it ended as ``frictwin.result``, the scenario as
an attachment. Every batch (one simulated second) is one chunk, flushed at once
(``orchestrator.logs.log_file``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from orchestrator.cosim.interfaces import Observer, Result, RunInfo
from orchestrator.logs import layout
from orchestrator.logs.log_file import LogFile


class McapRecorder(Observer):
    """Records a run of the master (an observer)."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)

    def begin(self, info: RunInfo) -> None:
        signals = info.system.signals()
        channels = [(inst, info.system.slaves[inst].model, signals[inst], [slot for _, slot in cols])
                    for inst, cols in info.columns.items()]
        s = info.scenario
        name = f"{s.path.stem if s.path else s.name}.toml"  # the scenario as TOML (also when read from SSP)
        self.log = LogFile(self.path, channels, {layout.RUN_METADATA: info.metadata},
                           [(name, layout.SCENARIO_MEDIA_TYPE, s.text.encode())],
                           getattr(info.system, "objects", None))

    def samples(self, times_ns: np.ndarray, values: np.ndarray) -> None:
        self.log.write(times_ns, values)

    def end(self, result: Result) -> None:
        self.log.close(layout.result_metadata(result.status, result.message, result.samples,
                                              repr(result.end_ns / 1e9), result.wall_seconds))
