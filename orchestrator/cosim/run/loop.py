"""The execution loop: steps the algorithm, copies each communication point's bus into a batch
buffer, hands full batches (one simulated second) to the observers, stops on request.

Per step it runs the exchange, one copy of the bus and the slaves' steps, no lookups by name;
non-finite values are found per batch, when it is flushed, and the call marker says
``recording`` meanwhile, so no FMU call is blamed for the observers' time. A run the stepping
kernel covers has the same loop run in C (``kernel``), a call per batch, with the same rows,
failures and marker, on the kernel's thread while the observers take the previous batch (a
run of one batch stays in the main thread).
"""

from __future__ import annotations

import logging
import threading

import numpy as np

from orchestrator.cosim.run import kernel
from orchestrator.cosim.run.algorithm import Algorithm, failure
from orchestrator.cosim.run.observers import Observer, Result
from orchestrator.cosim.status import FmiStatus
from orchestrator.cosim.supervision import guard
from orchestrator.cosim.timebase import NS

_log = logging.getLogger(__name__)
#: a run with observers steps on the kernel's worker thread while they take the last batch
OVERLAP = [True]


class NonFinite(Exception):
    """A recorded or exchanged value became NaN or infinite."""


class Execution:
    """Runs an initialised algorithm to the scenario's stop time; ``stop[0]`` set to True (by a
    signal handler) ends it at the next step boundary with KeyboardInterrupt.

    Realtime pacing and run controls are not in this loop: the master replaces the algorithm's
    ``before`` (the exchange of a point) by one that first waits for the point's wall time and
    applies requested parameter changes (``cosim.controls.hooked_exchange``), so a run without
    them costs nothing per step."""

    def __init__(
        self,
        algorithm: Algorithm,
        observers: list[Observer],
        result: Result,
        stop: list[bool],
        batch_ns: int | None = None,
    ) -> None:
        s = algorithm.scenario
        self.algorithm, self.observers, self.result, self.stop = algorithm, observers, result, stop
        # one simulated second per batch, or ``batch_ns`` (a live view at realtime pace wants ~20 ms)
        self.rows = max(1, min(100_000, round((batch_ns or NS) / s.step_ns)))
        self.buf = np.empty((self.rows, len(algorithm.bus_np)))
        self.times = np.empty(self.rows, dtype=np.int64)
        self.row = 0  # rows of the current batch not yet flushed
        self.k = 0  # the communication point being worked on
        # the points it runs; ``resume``: point ``first`` is exchanged already, the bus holds its
        # sample ("record": the first row, "continue": recorded before), the run steps from it
        self.first, self.last, self.resume = 0, s.n_steps, ""
        self.checkpoint = None  # called with k where the loop pauses after point k (``cosim.run.state``)
        self.recording = algorithm.marker.recording
        self.path = ""  # "kernel" or "python", once running
        self._observing = threading.RLock()  # held while observers take a batch beside a stepping kernel

    def run(self) -> None:
        plan = kernel.prepare(self)
        self.path = "python" if plan is None else "kernel"
        _log.debug("stepping: %s%s", self.path, f" ({kernel.why_not(self.algorithm)})" if plan is None else "")
        if plan is not None:
            self._run_kernel(plan)
            return
        a, s = self.algorithm, self.algorithm.scenario
        before, step, after = a.before, a.step, a.after
        bus, buf, times, rows, stop = a.bus_np, self.buf, self.times, self.rows, self.stop
        n, step_ns, checkpoint = self.last, s.step_ns, self.checkpoint
        first = self._resumed(step, after)
        t_ns, row = s.start_ns + first * step_ns, self.row
        for k in range(first, n + 1):
            self.k = k
            t = t_ns / NS
            before(k, t)
            buf[row] = bus
            times[row] = t_ns
            row += 1
            self.row = row
            if row == rows:
                row = self.row = 0
                self.flush(rows)
                if checkpoint is not None and k < n:
                    checkpoint(k)
            if k == n:
                break
            if stop[0]:
                raise KeyboardInterrupt
            step(k, t)
            if after is not None:
                after(k + 1, (t_ns + step_ns) / NS)
            t_ns += step_ns
        self.flush(row)
        self.row = 0

    def _resumed(self, step, after) -> int:
        """A resumed run's first point (its sample recorded as it is, if asked) and the step from
        it; the point whose exchange comes next (``first`` when not resumed)."""
        k = self.k = self.first
        if not self.resume:
            return k
        s = self.algorithm.scenario
        t_ns = s.start_ns + k * s.step_ns
        if self.resume == "record":
            self.sample(t_ns)
        if k == self.last:
            return k + 1
        if self.stop[0]:
            raise KeyboardInterrupt
        step(k, t_ns / NS)
        if after is not None:
            after(k + 1, (t_ns + s.step_ns) / NS)
        return k + 1

    def _kernel_start(self, plan: kernel.Plan) -> bool | None:
        """Where the kernel starts: from point ``first`` (its sample recorded first when resumed
        to record); True to step from it, False to exchange it, None when there is nothing to run."""
        r = plan.run
        r.k, r.last_k = self.first, self.last
        if self.resume == "record":
            self.sample(self.algorithm.scenario.start_ns + self.first * self.algorithm.scenario.step_ns)
        r.row = self.row
        if self.resume and self.first == self.last:
            return None
        return bool(self.resume)

    def _run_kernel(self, plan: kernel.Plan) -> None:
        try:
            if (
                self.observers
                and OVERLAP[0]
                and self.algorithm.scenario.n_steps >= self.rows  # one batch: nothing to overlap
                and threading.current_thread() is threading.main_thread()
                and plan.thread()
            ):
                self._run_overlapped(plan)
            else:
                self._run_serial(plan)
        finally:
            plan.close()

    def _run_serial(self, plan: kernel.Plan) -> None:
        """The loop of ``run`` in C: a call per batch (or per 20 ms), between which Python
        flushes, checks ``stop`` and turns the kernel's failures into the Python path's."""
        r, rows, n, stop = plan.run, self.rows, self.last, self.stop
        from_step = self._kernel_start(plan)
        while from_step is not None:
            code = plan.call(from_step)
            plan.sync(code)
            self.k, self.row = r.k, r.row
            if code != kernel.PAUSE:
                self._kernel_failed(code, r)
            if self.row == rows:
                self.row = r.row = 0
                self.flush(rows)
            if r.k == n:
                break
            if stop[0]:
                raise KeyboardInterrupt
            if self.checkpoint is not None:
                self.checkpoint(r.k)
            from_step = True
        self.flush(self.row)
        self.row = 0

    def _run_overlapped(self, plan: kernel.Plan) -> None:
        """``_run_serial`` with the kernel on its worker thread, two batch buffers: while the
        observers take a full batch, the kernel fills the other buffer. The kernel leaves the
        marker at ``recording`` when it returns (the observers' time is no FMU call's), a flush
        under way while it steps leaves the marker to it, and an FMU that crashes or calls exit()
        on the worker waits for that flush to end (``frictwin_kernel_chain`` and
        ``_exit_after_flush``), so the log keeps every batch flushed before, as without a worker.
        Main thread only: the crash handlers are the process's."""
        r, rows, n, stop = plan.run, self.rows, self.last, self.stop
        spare = np.empty_like(self.buf), np.empty_like(self.times)
        r.rest_label = self.recording
        from_step = self._kernel_start(plan)
        if from_step is None:
            self.flush(self.row)
            self.row = 0
            return
        lib = kernel.library()
        restore = self._exit_after_flush()
        lib.frictwin_kernel_chain(1)
        plan.start(from_step)
        running = True
        try:
            while True:
                code, running = plan.wait(), False
                plan.sync(code)
                self.k, self.row = k, row = r.k, r.row
                if code != kernel.PAUSE:
                    self._kernel_failed(code, r)
                full = (self.buf, self.times) if row == rows else None
                if full is not None:
                    (self.buf, self.times), spare = spare, full
                    r.buf, r.times = self.buf.ctypes.data, self.times.ctypes.data
                    self.row = r.row = 0
                if k == n or stop[0]:
                    if full is not None:
                        self.flush(rows, *full)
                    if k == n:
                        break
                    raise KeyboardInterrupt
                if self.checkpoint is not None:  # the kernel waits: the slaves are at point k
                    self.checkpoint(k)
                if full is None:
                    plan.start(True)
                    running = True
                    continue
                with self._observing:  # held, and the crash hold set, before the kernel starts
                    lib.frictwin_kernel_hold(1)
                    try:
                        plan.start(True)
                        running = True
                        self._hand_over(rows, *full)
                    finally:
                        lib.frictwin_kernel_hold(0)
        finally:
            if running:
                plan.wait()
            lib.frictwin_kernel_chain(0)
            restore()
        self.flush(self.row)
        self.row = 0

    def _exit_after_flush(self):
        """While the kernel runs on its thread, the native guard's exit() callback (the master
        finishing the logs) first waits for a flush under way; returns what restores it."""
        marker = self.algorithm.marker
        lib, original = marker._native, marker._callback
        if lib is None or not original:
            return lambda: None
        lock = self._observing

        def on_exit(code: int) -> None:
            with lock:
                original(code)

        wrapped = guard._EXIT_CALLBACK(on_exit)
        lib.frictwin_guard_on_exit(wrapped)

        def restore() -> None:
            lib.frictwin_guard_on_exit(original)
            wrapped.__class__  # noqa: B018 - kept alive until the guard lets go of it

        return restore

    def _kernel_failed(self, code: int, r: kernel.Run) -> None:
        """Raise what the Python loop raises where the kernel stopped (a non-finite row: the
        flush raises NonFinite)."""
        a, s = self.algorithm, self.algorithm.scenario
        t = (s.start_ns + r.k * s.step_ns) / NS
        if code == kernel.NONFINITE:
            self.row = 0
            self.flush(r.row)
        elif code in (kernel.BEFORE, kernel.AFTER):
            entry = (a._before if code == kernel.BEFORE else a._after)[r.index]
            at = t if code == kernel.BEFORE else (s.start_ns + (r.k + 1) * s.step_ns) / NS
            raise failure(entry.action.slave, "set" if entry.is_set else "get", at, int(r.status))
        elif code == kernel.STEP:
            a._failed(a._steps[r.index].slave, int(r.status), t, r.k)
        elif code == kernel.FLAG:
            a._failed(None, FmiStatus.OK, t, r.k)
        raise RuntimeError(f"stepping kernel: unexpected return {code} at point {r.k}")

    def flush(self, upto: int, buf: np.ndarray | None = None, times: np.ndarray | None = None) -> None:
        """Hand rows [0, upto) (of ``buf``, by default the current batch) to the observers,
        stopping at the first non-finite value."""
        mark = self.algorithm.marker.view
        was, mark[0] = mark[0], self.recording
        try:
            self._hand_over(upto, buf, times)
        finally:
            mark[0] = was

    def _hand_over(self, upto: int, buf: np.ndarray | None = None, times: np.ndarray | None = None) -> None:
        buf, times = (self.buf, self.times) if buf is None else (buf, times)
        finite = np.isfinite(buf[:upto])
        bad = -1 if finite.all() else int(np.argmin(finite.all(axis=1)))  # all() first: batches are finite
        good = upto if bad < 0 else bad
        if good:
            for obs in self.observers:
                obs.samples(times[:good], buf[:good])
            self.result.samples += good
            self.result.end_ns = int(times[good - 1])
        if bad >= 0:
            slot = int(np.argmin(np.isfinite(buf[bad])))
            system = self.algorithm.system
            inst, name = next(key for key, value in system.slot.items() if value == slot)
            raise NonFinite(
                f"instance '{inst}' variable '{name}' is not finite ({buf[bad, slot]}) at t={times[bad] / NS:.9g} s"
            )

    def sample(self, t_ns: int) -> None:
        """Record the bus as one more communication point (the last one of a terminated run)."""
        self.buf[self.row] = self.algorithm.bus_np
        self.times[self.row] = t_ns
        self.row += 1
        if self.row == self.rows:
            self.salvage()

    def salvage(self) -> None:
        """Hand the rows recorded before the run stopped to the observers."""
        upto, self.row = self.row, 0
        self.flush(upto)
