"""The current-call marker, and the native guard that names the FMU call a crash happened in.

``CallMarker`` is what the master writes before every FMI call: ``cells[0]`` is the index of a
label such as ``instance 'sensor' (Sensor): fmi2DoStep in the step from t=`` (0: no call), one
store per call, which a C stepping kernel can make too. The watchdog reads it to name a hung
call. The native guard (``orchestrator/native/guard.c``), while ``arm``-ed, prints one line on a
fatal signal naming it, the call and the time, then lets it kill the process; an FMU calling
``exit()`` is handed to a callback. Without the library, runs go on without crash naming.
"""

from __future__ import annotations

import ctypes
from collections.abc import Callable
from functools import cache

from orchestrator.cosim.timebase import NS
from orchestrator.native import GUARD_LIBRARY as LIBRARY
from orchestrator.native import load

_INTERFACE_VERSION = 3  # frictwin_guard_version() of the sources this module speaks to

#: how a label is followed by the time: not at all, the time of the step under way (the
#: master's t cell), or the communication point after it (t + h: the exchange at that point)
NO_TIME, STEP_TIME, POINT_TIME = 0, 1, 2
IDLE = 0  # cells[0] when no FMU call is under way
MISSING_NOTE = (
    "the native guard is not built (run 'frictwin build'), so a crashing FMU is not named; runs work as before"
)
_EXIT_CALLBACK = ctypes.CFUNCTYPE(None, ctypes.c_int)


@cache
def native() -> ctypes.CDLL | None:
    """The loaded native guard, or None when it is not built (or cannot be loaded)."""
    lib = load(LIBRARY, _INTERFACE_VERSION)
    if lib is None:
        return None
    lib.frictwin_guard_install.restype = ctypes.c_int
    lib.frictwin_guard_watch.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p]
    lib.frictwin_guard_note.argtypes = [ctypes.c_char_p]
    lib.frictwin_guard_label.argtypes = [ctypes.c_char_p, ctypes.c_int]
    lib.frictwin_guard_label.restype = ctypes.c_int64
    lib.frictwin_guard_on_exit.argtypes = [_EXIT_CALLBACK]
    return lib


def _seconds(t: float) -> str:
    """Seconds as the guard prints them: the nanosecond, trailing zeros dropped."""
    ns = round(t * NS)
    whole, frac = divmod(abs(ns), NS)
    text = f"{'-' if ns < 0 else ''}{whole}" + (f".{frac:09d}".rstrip("0") if frac else "")
    return text


def _text(text: str | Callable[[], str]) -> str:
    return text if isinstance(text, str) else text()


class CallMarker:
    """The call under way: ``view[0] = label`` before each FMI call. ``view`` is a bytearray
    (the cheapest store in the master's loop)
    while there are at most 255 labels, else a memoryview of int64 cells; C reads either
    (``cells``, ``width`` bytes each). ``view`` is made on first use, once the algorithm has
    made its labels. ``t_cell`` and ``h_cell`` are the master's ctypes doubles (the step under
    way and the step size), which time the labels."""

    NARROW = 255  # the most labels a one-byte cell holds

    def __init__(self) -> None:
        self.labels: list[tuple] = [("", NO_TIME, False)]  # (text or its maker, time kind, an FMI call)
        self.t_cell: ctypes.c_double | None = None
        self.h_cell: ctypes.c_double | None = None
        self._view = None
        self._native: ctypes.CDLL | None = None
        self._callback = None
        self.loading = self.label("loading and instantiating the FMUs", call=False)
        self.recording = self.label("recording the log", call=False)
        self.closing = self.label("terminating and freeing the FMUs")

    @property
    def view(self):
        """The cells as the loop writes them (fixed on first use)."""
        if self._view is None:
            if len(self.labels) <= self.NARROW:
                self._view = bytearray(8)
                self.cells, self.width = (ctypes.c_uint8 * 8).from_buffer(self._view), 1
            else:
                self.cells, self.width = (ctypes.c_int64 * 4)(), 8
                self._view = memoryview(self.cells).cast("B").cast("q")
            self._watch()
        return self._view

    def label(self, text: str | Callable[[], str], kind: int = NO_TIME, call: bool = True) -> int:
        """A new label (``call``: an FMI call, which a step timeout applies to); its index. ``text``
        may be a function that makes it, called only when the label is described or handed to the
        native guard (a run in a sweep worker makes its twenty labels and names none). Make every
        label before the loop takes ``view``: one beyond 255 widens the cells anew."""
        if self._view is not None and self.width == 1 and len(self.labels) >= self.NARROW:
            was, self._view = self._view[0], None
            self.labels.append((text, kind, call))
            self.view[0] = was
            self.labels.pop()
        self.labels.append((text, kind, call))
        if self._native is not None:
            self._native.frictwin_guard_label(_text(text).encode(errors="replace"), kind)
        return len(self.labels) - 1

    @property
    def current(self) -> int:
        return self.view[0]

    def in_call(self, index: int) -> bool:
        """Whether label ``index`` is an FMI call (not idle, not recording the log)."""
        return 0 < index < len(self.labels) and self.labels[index][2]

    def describe(self, index: int | None = None) -> str:
        """The label with its time, as the native guard prints it ('' when idle)."""
        index = self.current if index is None else index
        if not 0 < index < len(self.labels):
            return ""
        text, kind, _ = self.labels[index]
        text = _text(text)
        if kind == NO_TIME or self.t_cell is None:
            return text
        t = self.t_cell.value + (self.h_cell.value if kind == POINT_TIME and self.h_cell is not None else 0.0)
        return f"{text}{_seconds(t)} s"

    # -- the native guard -----------------------------------------------------------------

    def arm(self, note: str, on_exit: Callable[[int], None] | None = None) -> bool:
        """Let the native guard watch this marker (crashes print ``note`` too); False without it."""
        lib = native()
        if lib is None or lib.frictwin_guard_install() != 0:
            return False
        self._native = lib
        lib.frictwin_guard_clear_labels()
        for text, kind, _ in self.labels[1:]:
            lib.frictwin_guard_label(_text(text).encode(errors="replace"), kind)
        self._watch()
        self.note(note)
        self._callback = _EXIT_CALLBACK(on_exit) if on_exit is not None else _EXIT_CALLBACK()
        lib.frictwin_guard_on_exit(self._callback)
        return True

    def watch_time(self, t_cell: ctypes.c_double, h_cell: ctypes.c_double) -> None:
        """The cells that time the labels (also for the native guard, if armed)."""
        self.t_cell, self.h_cell = t_cell, h_cell
        self._watch()

    def note(self, text: str) -> None:
        """What a crash message ends with (where the log is)."""
        if self._native is not None:
            self._native.frictwin_guard_note(text.encode(errors="replace"))

    def disarm(self) -> None:
        """Stop watching: the previous signal handlers are back."""
        self.view[0] = IDLE
        lib, self._native = self._native, None
        if lib is not None:
            lib.frictwin_guard_on_exit(_EXIT_CALLBACK())
            self._callback = None  # it holds the master that armed this marker: no cycle left
            lib.frictwin_guard_watch(None, 0, None, None)
            lib.frictwin_guard_clear_labels()
            lib.frictwin_guard_uninstall()

    def _watch(self) -> None:
        if self._native is not None and self._view is not None:
            self._native.frictwin_guard_watch(
                ctypes.addressof(self.cells), self.width, self._address(self.t_cell), self._address(self.h_cell)
            )

    @staticmethod
    def _address(cell: ctypes.c_double | None) -> int | None:
        return ctypes.addressof(cell) if cell is not None else None
