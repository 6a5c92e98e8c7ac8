"""Progress on stderr, the one implementation every long command uses: a tqdm bar on a terminal
(gone when done), else a line every few seconds (under CI, nohup or a pipe), nothing with
``frictwin -q``. Over a run's simulated time (``Progress``, an observer of the master) or over a
count of tasks, runs or simulations (``counter``). tqdm is imported only when a bar is made.
"""

from __future__ import annotations

import os
import sys
import threading
import time
from typing import TYPE_CHECKING

from orchestrator.cosim.run.observers import Observer, Result, RunInfo
from orchestrator.cosim.timebase import NS

if TYPE_CHECKING:
    import numpy as np

EVERY = 5.0  # seconds between two lines (``$FRICTWIN_PROGRESS_SECONDS`` changes it)
HEARTBEAT = 6  # a line at least every HEARTBEAT * EVERY seconds, also when nothing advanced
_quiet = False


def configure(quiet: bool) -> None:
    """``frictwin -q``: no bars and no lines in this process (messages written through a bar stay)."""
    global _quiet
    _quiet = quiet


def every() -> float:
    """The seconds between two progress lines."""
    text = os.environ.get("FRICTWIN_PROGRESS_SECONDS", "")
    try:
        value = float(text)
    except ValueError:
        return EVERY
    return value if 0 < value < float("inf") else EVERY


def clock(seconds: float) -> str:
    """``MM:SS``, or ``H:MM:SS`` from an hour on (as tqdm writes times)."""
    m, s = divmod(int(seconds), 60)
    h, m = divmod(m, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m:02d}:{s:02d}"


class Lines:
    """A count as lines on stderr: ``desc: n/total units (p %), MM:SS elapsed, MM:SS remaining;
    postfix``, one every ``every()`` seconds while it advances (at least one every
    ``HEARTBEAT`` of them), from a thread of its own; nothing before the first interval. The
    methods are those of the tqdm bar it stands for (``update``, ``set_postfix_str``, ``write``,
    ``close``). ``show=False``: the same, silent."""

    def __init__(self, desc: str, unit: str, total: float | None = None, show: bool = True, count: str = "") -> None:
        self.desc, self.unit, self.total = desc, unit, total
        self.count = count or ("{n}/{total} {unit}{s}" if total is not None else "{n} {unit}{s}")
        self.n: float = 0
        self.postfix = ""
        self.start = time.monotonic()
        self._lock = threading.Lock()
        self._done = threading.Event()
        self._thread = None
        if show:
            self._thread = threading.Thread(target=self._tick, name="frictwin-progress", daemon=True)
            self._thread.start()

    def line(self, now: float | None = None) -> str:
        """The progress line at ``now`` (a ``time.monotonic()``; default: now)."""
        elapsed = (time.monotonic() if now is None else now) - self.start
        plural = "" if self.n == 1 and self.total is None else "s"  # "1 simulation", "1/4 runs"
        text = f"{self.desc}: {self.count.format(n=self.n, total=self.total, unit=self.unit, s=plural)}"
        if self.total:
            text += f" ({100 * min(self.n / self.total, 1):.0f} %)"
        text += f", {clock(elapsed)} elapsed"
        if self.total and self.n > 0:
            text += f", {clock(elapsed * max(self.total - self.n, 0) / self.n)} remaining"
        return f"{text}; {self.postfix}" if self.postfix else text

    def _tick(self) -> None:
        interval = every()
        shown, quiet = self.n, 0
        while not self._done.wait(interval):
            quiet += 1
            if self.n != shown or quiet >= HEARTBEAT:
                shown, quiet = self.n, 0
                self.write(self.line())

    def update(self, n: float = 1) -> None:
        self.n += n

    def set_postfix_str(self, s: str = "", refresh: bool = True) -> None:
        self.postfix = s

    def write(self, s: str, file=None) -> None:
        with self._lock:
            print(s, file=file or sys.stderr, flush=True)

    def close(self) -> None:
        self._done.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join()

    def __enter__(self) -> Lines:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def counter(desc: str, unit: str, total: float | None = None, show: bool = True, count: str = "", **options):
    """A progress over a count (``update()`` per item): a tqdm bar when stderr is a terminal
    (``options`` are tqdm's: ``bar_format``, ``smoothing``, ``delay``), else ``Lines`` (``count``:
    how they write the count, a format of ``n``, ``total``, ``unit``); silent unless ``show`` and
    not ``-q``."""
    show = show and not _quiet
    if show and sys.stderr.isatty():
        from tqdm import tqdm

        return tqdm(total=total, desc=desc, unit=unit, leave=False, **options)
    return Lines(desc, unit, total, show, count)


class Progress(Observer):
    """A run's progress over simulated time: a bar for runs longer than a second on a terminal,
    else lines (``counter``)."""

    bar = None

    def __init__(self, label: str) -> None:
        self.label = label

    def begin(self, info: RunInfo) -> None:
        s = info.scenario
        self.start_ns = s.start_ns
        self.bar = counter(
            self.label,
            "s",
            round((s.stop_ns - s.start_ns) / NS, 6),
            count="{n:.0f}/{total:.0f} s simulated",
            delay=1.0,
            bar_format="{l_bar}{bar}| {n:.0f}/{total:.0f} s simulated [{elapsed}<{remaining}]",
        )

    def samples(self, times_ns: np.ndarray, values: np.ndarray) -> None:
        if self.bar is not None:
            self.bar.update(round(times_ns[-1] - self.start_ns) / NS - self.bar.n)

    def end(self, result: Result) -> None:
        if self.bar is not None:
            self.bar.close()
