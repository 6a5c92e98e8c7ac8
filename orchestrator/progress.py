"""Progress bars, on stderr when it is a terminal and gone when done: over a run's simulated
time (``Progress``, an observer of the master) or over a count of tasks, runs or simulations
(``counter``). tqdm draws them; it is imported only when a bar is made."""

from __future__ import annotations

import sys
from typing import TYPE_CHECKING

import numpy as np

from orchestrator.cosim.run.observers import Observer, Result, RunInfo
from orchestrator.cosim.timebase import NS

if TYPE_CHECKING:
    from tqdm import tqdm


class Progress(Observer):
    """A bar over simulated time, shown only for runs longer than a second on a terminal."""

    bar = None

    def __init__(self, label: str) -> None:
        self.label = label

    def begin(self, info: RunInfo) -> None:
        if not sys.stderr.isatty():  # as tqdm's disable=None decides, without importing it
            return
        from tqdm import tqdm

        s = info.scenario
        self.bar = tqdm(
            total=round((s.stop_ns - s.start_ns) / NS, 6),
            desc=self.label,
            unit="s",
            delay=1.0,
            disable=None,
            leave=False,
            bar_format="{l_bar}{bar}| {n:.0f}/{total:.0f} s simulated [{elapsed}<{remaining}]",
        )
        self.start_ns = s.start_ns

    def samples(self, times_ns: np.ndarray, values: np.ndarray) -> None:
        if self.bar is not None:
            self.bar.update(round(times_ns[-1] - self.start_ns) / NS - self.bar.n)

    def end(self, result: Result) -> None:
        if self.bar is not None:
            self.bar.close()


def counter(desc: str, unit: str, total: int | None = None, show: bool = True, **options) -> tqdm:
    """A bar over a count (``update()`` per item), shown when ``show`` and stderr is a terminal;
    ``options`` are tqdm's (``bar_format``, ``smoothing``)."""
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit=unit, disable=None if show else True, leave=False, **options)
