"""The watchdog's watchers are made once and reused: a run's step timeout still fires, only for
that run, and never after its ``stop`` (the signal side: tests/cosim/test_run_signals.py)."""

from __future__ import annotations

import signal
import threading
import time

from orchestrator.cosim.status import RunStatus
from orchestrator.cosim.supervision.guard import CallMarker
from orchestrator.cosim.supervision.watchdog import Watchdog


def _threads() -> int:
    return sum(t.name == "frictwin-watchdog" for t in threading.enumerate())


def _stuck() -> CallMarker:
    """A marker whose run sits in one FMI call."""
    marker = CallMarker()
    marker.view[0] = marker.label("fmi2DoStep of a hung instance")
    return marker


def _wait(calls: list, timeout: float = 5.0) -> None:
    deadline = time.monotonic() + timeout
    while not calls and time.monotonic() < deadline:
        time.sleep(0.01)


def test_consecutive_runs_share_one_watcher_and_each_times_out_on_its_own():
    before, watchers = _threads(), set()
    for i in range(5):
        calls: list = []

        def give_up(status, message, calls=calls):
            watchers.add(threading.current_thread())
            calls.append((status, message))

        dog = Watchdog(_stuck(), give_up, 0.05)
        dog.start(signals=False)
        _wait(calls)
        dog.stop()
        assert calls and calls[0][0] == RunStatus.ERROR, i
        assert "fmi2DoStep of a hung instance did not return within the step timeout of 0.05 s" in calls[0][1]
    assert len(watchers) == 1 and _threads() - before <= 1


def test_no_give_up_after_stop_nor_for_the_next_run():
    first: list = []
    dog = Watchdog(_stuck(), lambda *a: first.append(a), 0.2)
    dog.start(signals=False)
    dog.stop()
    second: list = []
    idle = CallMarker()  # between FMU calls: nothing is hung
    nxt = Watchdog(idle, lambda *a: second.append(a), 0.05)
    nxt.start(signals=False)
    time.sleep(0.5)
    nxt.stop()
    assert first == [] and second == []


def test_runs_in_two_threads_at_once_are_watched_each():
    calls: dict[int, list] = {0: [], 1: []}
    dogs = [Watchdog(_stuck(), lambda *a, i=i: calls[i].append(a), 0.05) for i in (0, 1)]
    threads = [threading.Thread(target=d.start, args=(False,)) for d in dogs]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    _wait(calls[0])
    _wait(calls[1])
    for d in dogs:
        d.stop()
    assert calls[0] and calls[1]


def test_a_signal_counts_for_the_run_it_came_in_only():
    previous = signal.signal(signal.SIGINT, lambda signum, frame: None)  # the master's handler sets a flag
    try:
        first: list = []
        dog = Watchdog(_stuck(), lambda *a: first.append(a), grace=0.3)
        dog.start(signals=True)
        signal.raise_signal(signal.SIGINT)  # this run's signal; the run ends before its grace
        dog.stop()
        calls: list = []
        nxt = Watchdog(_stuck(), lambda *a: calls.append(a), grace=0.3)
        nxt.start(signals=True)
        time.sleep(0.6)
        assert calls == []  # the signal of the run before is not this one's
        signal.raise_signal(signal.SIGINT)
        _wait(calls)
        nxt.stop()
    finally:
        signal.signal(signal.SIGINT, previous)
    assert first == []
    assert calls[0][0] == RunStatus.INTERRUPTED and "had not returned 0.3 s after the signal" in calls[0][1]
